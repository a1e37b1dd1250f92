//! Python bindings of viscodem (module `viscodem`): a simulation built from numpy arrays
//! (disks from `(N, 2)` positions, spheres from `(N, 3)`), stepped one step at a time or
//! run to a condition with the GIL released, observed, its state read back as arrays,
//! checkpointed and restored; scene files run from Python; the library's errors as typed
//! Python exceptions (`viscodem.ViscodemError` and its subclasses).

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use pyo3::types::{PyList, PyTuple};
use viscodem::contact::{ContactList, ContactRule};
use viscodem::registry::{self, Args, Value};
use viscodem::{Error, Group, ParticleStorage, Particles, Simulation, Space, Vector, D2, D3};

create_exception!(
    viscodem,
    ViscodemError,
    PyException,
    "Any error of viscodem."
);
create_exception!(
    viscodem,
    InvalidInput,
    ViscodemError,
    "A value, array or combination that viscodem refuses."
);
create_exception!(
    viscodem,
    ParseError,
    ViscodemError,
    "A scene or particle file that cannot be read (names the line and key)."
);
create_exception!(
    viscodem,
    CheckpointError,
    ViscodemError,
    "A checkpoint that is truncated, corrupted, foreign, newer or of another simulation."
);
create_exception!(
    viscodem,
    NumericalError,
    ViscodemError,
    "A step that cannot be taken (floppy or disconnected load, no convergence, non-finite state)."
);

/// The library's error as its Python exception.
fn py_err(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Parse { .. } | Error::Io(_) => ParseError::new_err(msg),
        Error::Checkpoint { .. } => CheckpointError::new_err(msg),
        Error::FloppyLoad { .. }
        | Error::DisconnectedLoad { .. }
        | Error::NotConverged { .. }
        | Error::SolverBreakdown { .. }
        | Error::NonFiniteState { .. }
        | Error::NotPositiveDefinite { .. }
        | Error::Singular { .. } => NumericalError::new_err(msg),
        _ => InvalidInput::new_err(msg),
    }
}

/// The library's error in a named argument (`law`, `integrator`, `loading`), as its Python
/// exception with the argument named.
fn py_err_in(what: &str, e: Error) -> PyErr {
    match e {
        Error::Argument { key, message } => invalid(format!("{what}: `{key}`: {message}")),
        other => py_err(other),
    }
}

fn invalid(msg: impl Into<String>) -> PyErr {
    InvalidInput::new_err(msg.into())
}

fn vectors<S: Space>(a: &PyReadonlyArray2<'_, f64>, what: &str) -> PyResult<Vec<S::Vector>> {
    let v = a.as_array();
    if v.ncols() != S::DIM {
        return Err(invalid(format!(
            "{what}: {} columns, expected {}",
            v.ncols(),
            S::DIM
        )));
    }
    Ok(v.rows()
        .into_iter()
        .map(|r| {
            let mut p = S::Vector::ZERO;
            for (k, &x) in r.iter().enumerate() {
                p.set(k, x);
            }
            p
        })
        .collect())
}

fn group(name: &str) -> PyResult<Group> {
    Group::from_name(name).ok_or_else(|| invalid(format!("group `{name}`: free, bottom or top")))
}

/// A contact list's pairs as an `(M, 2)` integer array.
fn pairs<'py, S: Space>(
    py: Python<'py>,
    c: &ContactList<S>,
) -> PyResult<Bound<'py, PyArray2<i64>>> {
    let flat: Vec<i64> = c
        .first()
        .iter()
        .zip(c.second())
        .flat_map(|(&i, &j)| [i as i64, j as i64])
        .collect();
    PyArray1::from_vec(py, flat).reshape([c.len(), 2])
}

/// A Python value as a registry value: a bool, an int, a float, a str, or a sequence of
/// numbers.
fn value(key: &str, v: &Bound<'_, PyAny>) -> PyResult<Value> {
    if let Ok(b) = v.extract::<bool>() {
        if v.is_instance_of::<pyo3::types::PyBool>() {
            return Ok(Value::Bool(b));
        }
    }
    if v.is_instance_of::<pyo3::types::PyInt>() {
        return Ok(Value::Integer(v.extract()?));
    }
    if let Ok(x) = v.extract::<f64>() {
        return Ok(Value::Number(x));
    }
    if let Ok(t) = v.extract::<String>() {
        return Ok(Value::Text(t));
    }
    if let Ok(x) = v.extract::<Vec<f64>>() {
        return Ok(Value::Numbers(x));
    }
    Err(invalid(format!(
        "`{key}`: wrong type: a number, a str or a sequence of numbers"
    )))
}

/// A named choice from Python: a str (its `kind`) with `extra` keyword values, or a dict
/// with `"kind"` and the scene file's keys.
fn named(
    what: &str,
    spec: &Bound<'_, PyAny>,
    extra: &[(&str, Option<Value>)],
) -> PyResult<(String, Args)> {
    let mut args = Args::new();
    let kind = if let Ok(d) = spec.downcast::<PyDict>() {
        let mut kind = None;
        for (k, v) in d.iter() {
            let k: String = k
                .extract()
                .map_err(|_| invalid(format!("{what}: keys are str")))?;
            if k == "kind" {
                kind = Some(
                    v.extract::<String>()
                        .map_err(|_| invalid(format!("{what}: `kind` is a str")))?,
                );
            } else {
                args.set(&k, value(&k, &v)?)
                    .map_err(|e| py_err_in(what, e))?;
            }
        }
        kind.ok_or_else(|| invalid(format!("{what}: a dict needs `kind`")))?
    } else {
        spec.extract::<String>()
            .map_err(|_| invalid(format!("{what}: a str or a dict with `kind`")))?
    };
    for (k, v) in extra {
        if let Some(v) = v {
            args.set(k, v.clone()).map_err(|e| py_err_in(what, e))?;
        }
    }
    Ok((kind, args))
}

/// One loading from Python: a dict (`{"kind": "uniaxial-stress", "stress": -1e-4}`, the
/// scene file's keys) or a tuple of its kind and its parameters in the registry's order
/// (`("uniaxial-stress", -1e-4)`, `("gravity", [0, -9.81])`,
/// `("group-velocity", "top", [0, -1e-3])`, `("group-force", "top", [0, 5e-7])`,
/// `("strain-rate", 1e-4)`).
fn loading<S: Space>(spec: &Bound<'_, PyAny>) -> PyResult<Box<dyn viscodem::loading::Loading<S>>> {
    let (kind, mut args) = if spec.is_instance_of::<PyTuple>() || spec.is_instance_of::<PyList>() {
        let items: Vec<Bound<'_, PyAny>> = spec.try_iter()?.collect::<PyResult<_>>()?;
        let Some((first, rest)) = items.split_first() else {
            return Err(invalid("loading: an empty tuple (give its kind first)"));
        };
        let kind: String = first
            .extract()
            .map_err(|_| invalid("loading: the first item is its kind (a str)"))?;
        let entry = registry::entry(registry::LOADINGS, &kind, S::DIM)
            .map_err(|e| py_err_in("loading", e))?;
        if rest.len() != entry.params.len() {
            let keys: Vec<&str> = entry.params.iter().map(|p| p.key).collect();
            return Err(invalid(format!(
                "loading `{kind}`: {} values given, it takes {} ({})",
                rest.len(),
                keys.len(),
                keys.join(", ")
            )));
        }
        let mut args = Args::new();
        for (p, v) in entry.params.iter().zip(rest) {
            args.set(p.key, value(p.key, v)?)
                .map_err(|e| py_err_in("loading", e))?;
        }
        (kind, args)
    } else {
        named("loading", spec, &[])?
    };
    registry::loading::<S>(&kind, &mut args).map_err(|e| py_err_in("loading", e))
}

/// The parameters of a simulation, as given from Python.
struct Spec<'a, 'py> {
    positions: PyReadonlyArray2<'py, f64>,
    radii: PyReadonlyArray1<'py, f64>,
    masses: PyReadonlyArray1<'py, f64>,
    groups: Option<Vec<String>>,
    bonds: Option<PyReadonlyArray2<'py, i64>>,
    law: &'a Bound<'py, PyAny>,
    eta: Option<f64>,
    integrator: &'a Bound<'py, PyAny>,
    fraction: Option<f64>,
    strain_step: Option<f64>,
    time_step: Option<f64>,
    loadings: Vec<Bound<'py, PyAny>>,
    form_on_touch: bool,
    break_ratio: Option<f64>,
    threads: usize,
}

fn build<S: Space>(s: &Spec<'_, '_>) -> PyResult<Simulation<Particles<S>, S>> {
    let x = vectors::<S>(&s.positions, "positions")?;
    let n = x.len();
    // Any memory layout (a strided view is read as it is).
    let r: Vec<f64> = s.radii.as_array().iter().copied().collect();
    let m: Vec<f64> = s.masses.as_array().iter().copied().collect();
    let g = match &s.groups {
        Some(g) => g.iter().map(|n| group(n)).collect::<PyResult<Vec<_>>>()?,
        None => vec![Group::Free; n],
    };
    let p = Particles::new(x, vec![S::Vector::ZERO; n], r.clone(), m, g).map_err(py_err)?;
    // Laws and integrators by the registry's names and keys, as in a scene file.
    let (kind, mut args) = named("law", s.law, &[("eta", s.eta.map(Value::Number))])?;
    let law = registry::law::<S>(&kind, &mut args).map_err(|e| py_err_in("law", e))?;
    let (kind, mut args) = named(
        "integrator",
        s.integrator,
        &[
            ("fraction", s.fraction.map(Value::Number)),
            ("strain_step", s.strain_step.map(Value::Number)),
            ("time_step", s.time_step.map(Value::Number)),
        ],
    )?;
    let integrator =
        registry::integrator::<S>(&kind, &mut args).map_err(|e| py_err_in("integrator", e))?;
    let mut b = Simulation::builder(p)
        .rule(ContactRule {
            form_on_touch: s.form_on_touch,
            break_ratio: s.break_ratio,
            ..ContactRule::default()
        })
        .threads(s.threads)
        .law_boxed(law)
        .integrator_boxed(integrator);
    if let Some(bonds) = &s.bonds {
        let a = bonds.as_array();
        if a.ncols() != 2 {
            return Err(invalid("bonds: an (M, 2) array of particle indices"));
        }
        let mut c = ContactList::<S>::empty();
        for row in a.rows() {
            let (i, j) = (row[0], row[1]);
            if i < 0 || j < 0 || i as usize >= n || j as usize >= n {
                return Err(invalid(format!("bond ({i}, {j}): indices in 0..{n}")));
            }
            let (i, j) = (i as usize, j as usize);
            c.push(i, j, r[i] + r[j]).map_err(py_err)?;
        }
        b = b.contacts(c);
    }
    for l in &s.loadings {
        b = b.loading_boxed(loading::<S>(l)?);
    }
    b.build().map_err(py_err)
}

/// Contact pairs `(M, 2)`, lengths and coefficients `(M,)`.
type Contacts<'py> = (
    Bound<'py, PyArray2<i64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
);

enum Any {
    D2(Box<Simulation<Particles<D2>, D2>>),
    D3(Box<Simulation<Particles<D3>, D3>>),
}

macro_rules! each {
    ($self:expr, $s:ident => $body:expr) => {
        match $self {
            Any::D2($s) => $body,
            Any::D3($s) => $body,
        }
    };
}

/// A simulation of disks (positions `(N, 2)`) or spheres (`(N, 3)`).
///
/// `Simulation(positions, radii, masses, groups=None, bonds=None, law="corrected",
/// eta=None, integrator="inertia-free", fraction=None, strain_step=None, time_step=None,
/// loadings=(), form_on_touch=True, break_ratio=None, threads=1)`: the names and keys are
/// the scene file's (the library's registry): `law` a name (with `eta`, Pa s) or a dict
/// such as `{"kind": "relaxed", "eta": 1.0, "layer": 1.0}`; `integrator` a name (with
/// `fraction`, `strain_step` or `time_step`) or a dict; `groups` a list of "free" /
/// "bottom" / "top"; `bonds` an `(M, 2)` integer array (default: every touching pair);
/// `loadings` dicts of a `kind` and its keys, or tuples of the kind and its values in
/// order, such as `("uniaxial-stress", -1e-4)` (Pa in 3D, Pa m in 2D),
/// `("gravity", [0, -9.81])`, `("group-velocity", "top", [0, -1e-3])`,
/// `("group-force", "top", [0, 5e-7])`, `("strain-rate", 1e-4)`.
#[pyclass(module = "viscodem")]
struct PySimulation {
    // A lock makes the simulation shareable between Python threads (one steps it at a
    // time) and lets a long run release the GIL.
    sim: std::sync::Mutex<Any>,
}

impl PySimulation {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, Any>> {
        self.sim
            .lock()
            .map_err(|_| NumericalError::new_err("the simulation panicked in another thread"))
    }
}

fn observation<S: Space>(
    py: Python<'_>,
    o: &viscodem::measure::Observation<S>,
) -> PyResult<Py<PyDict>> {
    let d = PyDict::new(py);
    for (name, v) in OBSERVED.iter().zip(scalars(o)) {
        d.set_item(*name, v)?;
    }
    // The counts as ints (in the same places).
    d.set_item("step", o.step)?;
    d.set_item("rattlers", o.rattlers)?;
    Ok(d.unbind())
}

/// The scalar fields of an observation, as [`OBSERVED`] names them.
const OBSERVED: [&str; 15] = [
    "time",
    "step",
    "height",
    "width",
    "area",
    "strain",
    "strain_rate",
    "axial_stress",
    "eta_meas",
    "eta_affine",
    "lateral_ratio",
    "affine_lateral_ratio",
    "coordination",
    "rattlers",
    "gamma",
];

/// An observation's scalars in the order of [`OBSERVED`] (counts as floats).
fn scalars<S: Space>(o: &viscodem::measure::Observation<S>) -> [f64; 15] {
    [
        o.time,
        o.step as f64,
        o.height,
        o.width,
        o.area,
        o.strain,
        o.strain_rate,
        o.axial_stress,
        o.eta_meas,
        o.eta_affine,
        o.lateral_ratio,
        o.affine_lateral_ratio,
        o.coordination,
        o.rattlers as f64,
        o.gamma,
    ]
}

/// Columns as a dict of 1-D numpy arrays, `float64` where every field of a column is a
/// number, else a list of str.
fn columns_dict<'a, 'py>(
    py: Python<'py>,
    columns: impl IntoIterator<Item = (&'a str, Vec<&'a str>)>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, fields) in columns {
        let numbers: Option<Vec<f64>> = fields.iter().map(|f| f.parse().ok()).collect();
        match numbers {
            Some(v) => d.set_item(name, PyArray1::from_vec(py, v))?,
            None => d.set_item(name, fields)?,
        }
    }
    Ok(d)
}

/// When a run stops: after `steps` more steps, at the platen strain magnitude `strain`
/// or at the time `time` (s), whichever comes first.
#[derive(Clone, Copy)]
struct Until {
    steps: Option<u64>,
    strain: Option<f64>,
    time: Option<f64>,
}

impl Until {
    fn new(steps: Option<u64>, strain: Option<f64>, time: Option<f64>) -> PyResult<Self> {
        if steps.is_none() && strain.is_none() && time.is_none() {
            return Err(invalid("run: give steps, strain or time"));
        }
        for (what, v) in [("strain", strain), ("time", time)] {
            if v.is_some_and(|x| !x.is_finite()) {
                return Err(invalid(format!("run: `{what}` must be finite")));
            }
        }
        Ok(Self {
            steps,
            strain,
            time,
        })
    }
}

/// Steps `s` until `until`, with the GIL released, calling `each` after every step with
/// the steps taken; every 0.1 s it takes the GIL back to check for signals (Ctrl-C raises
/// `KeyboardInterrupt`, the simulation left at the last completed step) and to call
/// `progress` with a dict of `steps`, `time` and `strain`. Returns the steps taken.
fn drive<S: Space>(
    py: Python<'_>,
    s: &mut Simulation<Particles<S>, S>,
    until: Until,
    progress: Option<&PyObject>,
    mut each: impl FnMut(&mut Simulation<Particles<S>, S>, u64) -> PyResult<()> + Send,
) -> PyResult<u64> {
    py.allow_threads(|| {
        let start = s.counters().steps;
        let mut last = std::time::Instant::now();
        loop {
            let taken = s.counters().steps - start;
            let done = until.steps.is_some_and(|n| taken >= n)
                || until.strain.is_some_and(|e| s.strain().abs() >= e)
                || until.time.is_some_and(|t| s.time() >= t);
            if done {
                break Ok(taken);
            }
            s.step().map_err(py_err)?;
            each(s, taken + 1)?;
            if last.elapsed() >= std::time::Duration::from_millis(100) {
                last = std::time::Instant::now();
                let (n, t, e) = (s.counters().steps - start, s.time(), s.strain());
                Python::with_gil(|py| -> PyResult<()> {
                    py.check_signals()?;
                    if let Some(f) = progress {
                        let d = PyDict::new(py);
                        d.set_item("steps", n)?;
                        d.set_item("time", t)?;
                        d.set_item("strain", e)?;
                        f.call1(py, (d,))?;
                    }
                    Ok(())
                })?;
            }
        }
    })
}

fn array2<'py, S: Space>(py: Python<'py>, v: &[S::Vector]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let flat: Vec<f64> = v
        .iter()
        .flat_map(|p| (0..S::DIM).map(|k| p.get(k)))
        .collect();
    PyArray1::from_vec(py, flat).reshape([v.len(), S::DIM])
}

#[pymethods]
impl PySimulation {
    #[new]
    #[pyo3(signature = (positions, radii, masses, groups=None, bonds=None, law=None, eta=None, integrator=None, fraction=None, strain_step=None, time_step=None, loadings=Vec::new(), form_on_touch=true, break_ratio=None, threads=1))]
    #[allow(clippy::too_many_arguments)]
    fn new<'py>(
        positions: PyReadonlyArray2<'py, f64>,
        radii: PyReadonlyArray1<'py, f64>,
        masses: PyReadonlyArray1<'py, f64>,
        groups: Option<Vec<String>>,
        bonds: Option<PyReadonlyArray2<'py, i64>>,
        law: Option<Bound<'py, PyAny>>,
        eta: Option<f64>,
        integrator: Option<Bound<'py, PyAny>>,
        fraction: Option<f64>,
        strain_step: Option<f64>,
        time_step: Option<f64>,
        loadings: Vec<Bound<'py, PyAny>>,
        form_on_touch: bool,
        break_ratio: Option<f64>,
        threads: usize,
    ) -> PyResult<Self> {
        let dim = positions.as_array().ncols();
        let py = positions.py();
        let law = law.unwrap_or_else(|| pyo3::types::PyString::new(py, "corrected").into_any());
        let integrator =
            integrator.unwrap_or_else(|| pyo3::types::PyString::new(py, "inertia-free").into_any());
        let s = Spec {
            positions,
            radii,
            masses,
            groups,
            bonds,
            law: &law,
            eta,
            integrator: &integrator,
            fraction,
            strain_step,
            time_step,
            loadings,
            form_on_touch,
            break_ratio,
            threads,
        };
        let sim = match dim {
            2 => Any::D2(Box::new(build::<D2>(&s)?)),
            3 => Any::D3(Box::new(build::<D3>(&s)?)),
            d => {
                return Err(invalid(format!(
                    "positions: {d} columns; 2 (disks) or 3 (spheres)"
                )))
            }
        };
        Ok(Self {
            sim: std::sync::Mutex::new(sim),
        })
    }

    /// `Simulation.from_scene(scene)`: the single run a scene declares (a path or a dict
    /// of the scene file's tables: specimen, domain with a periodic cell's control and
    /// calibration, rule, law, integrator, loadings), before its first step, to step from
    /// Python; the same simulation `run_scene` steps.
    #[staticmethod]
    fn from_scene(scene: &Bound<'_, PyAny>) -> PyResult<Self> {
        let (s, base) = scene_of(scene)?;
        let sim = match s.dimension {
            2 => Any::D2(Box::new(s.simulation::<D2>(&base).map_err(py_err)?)),
            _ => Any::D3(Box::new(s.simulation::<D3>(&base).map_err(py_err)?)),
        };
        Ok(Self {
            sim: std::sync::Mutex::new(sim),
        })
    }

    /// The dimension (2 or 3).
    #[getter]
    fn dimension(&self) -> usize {
        match self.lock().as_deref() {
            Ok(Any::D3(_)) => 3,
            _ => 2,
        }
    }

    /// One step; returns its time step (s).
    fn step(&self) -> PyResult<f64> {
        each!(&mut *self.lock()?, s => s.step().map(|i| i.dt).map_err(py_err))
    }

    /// Steps until `steps` more steps, the platen strain magnitude `strain` or the time
    /// `time` (s), whichever comes first, with the GIL released; returns the steps taken.
    ///
    /// Every 0.1 s of stepping it takes the GIL back for a moment: to call `progress`
    /// (if given) with a dict of `steps`, `time` and `strain`, and to check for signals,
    /// so that Ctrl-C raises `KeyboardInterrupt` within a step and 0.1 s, leaving the
    /// simulation at the last completed step (it can go on with another `run`).
    #[pyo3(signature = (steps=None, strain=None, time=None, progress=None))]
    fn run(
        &self,
        py: Python<'_>,
        steps: Option<u64>,
        strain: Option<f64>,
        time: Option<f64>,
        progress: Option<PyObject>,
    ) -> PyResult<u64> {
        let until = Until::new(steps, strain, time)?;
        each!(&mut *self.lock()?, s => drive(py, s, until, progress.as_ref(), |_, _| Ok(())))
    }

    /// `run` that records: the observation before the first step and after every `every`
    /// steps (and after the last), returned as a dict of 1-D `float64` numpy arrays with
    /// the keys of `observe()` (`time`, `step`, `strain`, `eta_meas`, ...). Same stops,
    /// progress callback and Ctrl-C as `run`; an interrupted run raises and keeps the
    /// simulation at the last completed step.
    #[pyo3(signature = (steps=None, strain=None, time=None, every=1, progress=None))]
    fn record<'py>(
        &self,
        py: Python<'py>,
        steps: Option<u64>,
        strain: Option<f64>,
        time: Option<f64>,
        every: u64,
        progress: Option<PyObject>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let until = Until::new(steps, strain, time)?;
        if every == 0 {
            return Err(invalid("`every`: at least 1 step between records"));
        }
        let mut rows: Vec<[f64; 15]> = vec![];
        each!(&mut *self.lock()?, s => {
            rows.push(scalars(&s.observe().map_err(py_err)?));
            let mut at = 0;
            let taken = drive(py, s, until, progress.as_ref(), |s, n| {
                if n % every == 0 {
                    rows.push(scalars(&s.observe().map_err(py_err)?));
                    at = n;
                }
                Ok(())
            })?;
            if taken != at {
                rows.push(scalars(&s.observe().map_err(py_err)?));
            }
        });
        let d = PyDict::new(py);
        for (k, name) in OBSERVED.iter().enumerate() {
            d.set_item(*name, PyArray1::from_iter(py, rows.iter().map(|r| r[k])))?;
        }
        Ok(d)
    }

    /// The observation now (eq. 10 and the tensors' responses), as a dict.
    fn observe(&self, py: Python<'_>) -> PyResult<Py<PyDict>> {
        each!(&mut *self.lock()?, s => {
            let o = s.observe().map_err(py_err)?;
            observation(py, &o)
        })
    }

    /// Positions `(N, d)` (m).
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        match &*self.lock()? {
            Any::D2(s) => array2::<D2>(py, s.particles().positions()),
            Any::D3(s) => array2::<D3>(py, s.particles().positions()),
        }
    }

    /// Velocities `(N, d)` (m/s).
    #[getter]
    fn velocities<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        match &*self.lock()? {
            Any::D2(s) => array2::<D2>(py, s.particles().velocities()),
            Any::D3(s) => array2::<D3>(py, s.particles().velocities()),
        }
    }

    /// The contacts: `(pairs (M, 2) of indices, lengths (M,) in m, eta_hat (M,))`.
    fn contacts<'py>(&self, py: Python<'py>) -> PyResult<Contacts<'py>> {
        each!(&*self.lock()?, s => {
            let c = s.contacts();
            Ok((
                pairs(py, c)?,
                PyArray1::from_vec(py, c.lengths().to_vec()),
                PyArray1::from_vec(py, c.eta_hat().to_vec()),
            ))
        })
    }

    /// Time (s).
    #[getter]
    fn time(&self) -> PyResult<f64> {
        Ok(each!(&*self.lock()?, s => s.time()))
    }

    /// Steps taken.
    #[getter]
    fn steps(&self) -> PyResult<u64> {
        Ok(each!(&*self.lock()?, s => s.counters().steps))
    }

    /// Platen strain (positive in tension).
    #[getter]
    fn strain(&self) -> PyResult<f64> {
        Ok(each!(&*self.lock()?, s => s.strain()))
    }

    /// Writes a checkpoint (atomically) to `path`.
    fn checkpoint(&self, path: &str) -> PyResult<()> {
        each!(&mut *self.lock()?, s => s.checkpoint(path).map_err(py_err))
    }

    /// Continues the run of a checkpoint (this simulation built the same way).
    fn restore(&self, path: &str) -> PyResult<()> {
        each!(&mut *self.lock()?, s => s.restore(path).map_err(py_err))
    }
}

/// A specimen's arrays: `dict(positions, radii, masses, groups, bonds)`.
fn specimen_dict<S: Space>(
    py: Python<'_>,
    spec: &viscodem::scene::Specimen<S>,
) -> PyResult<Py<PyDict>> {
    let p = &spec.particles;
    let d = PyDict::new(py);
    d.set_item("positions", array2::<S>(py, p.positions())?)?;
    d.set_item("radii", PyArray1::from_vec(py, p.radii().to_vec()))?;
    d.set_item("masses", PyArray1::from_vec(py, p.masses().to_vec()))?;
    let names: Vec<&str> = p.groups().iter().map(|g| g.name()).collect();
    d.set_item("groups", names)?;
    d.set_item("bonds", pairs(py, &spec.bonds)?)?;
    Ok(d.unbind())
}

/// The paper's 1056-disk specimen as arrays: `dict(positions, radii, masses, groups,
/// bonds)`.
#[pyfunction]
fn paper_specimen(py: Python<'_>) -> PyResult<Py<PyDict>> {
    let spec = viscodem::scene::paper_specimen().map_err(py_err)?;
    specimen_dict(py, &spec)
}

/// `specimen(generator, dimension=2, **keys)`: what a scene file's `[specimen]` table
/// says, with its keys and defaults (docs/scene-format.md), read by the scene reader:
/// `specimen("packing", n=4000, phi=0.66, dimension=3)`, `specimen("paper")`,
/// `specimen("file", path="grains.csv", format="csv", dimension=3, density=917.0)`
/// (a path relative to the working directory). Returns the arrays of
/// [`paper_specimen`]; generates with the GIL released.
#[pyfunction]
#[pyo3(signature = (generator, dimension=2, **keys))]
fn specimen(
    py: Python<'_>,
    generator: &str,
    dimension: i64,
    keys: Option<&Bound<'_, PyDict>>,
) -> PyResult<Py<PyDict>> {
    let mut table = toml::Table::new();
    table.insert("generator".into(), generator.into());
    for (k, v) in keys.into_iter().flat_map(|d| d.iter()) {
        let k: String = k.extract()?;
        let value: toml::Value = if v.is_instance_of::<pyo3::types::PyBool>() {
            v.extract::<bool>()?.into()
        } else if v.is_instance_of::<pyo3::types::PyInt>() {
            v.extract::<i64>()?.into()
        } else if let Ok(x) = v.extract::<f64>() {
            x.into()
        } else if let Ok(t) = v.extract::<String>() {
            t.into()
        } else {
            return Err(invalid(format!(
                "specimen: `{k}`: wrong type: a number or a str"
            )));
        };
        table.insert(k, value);
    }
    let mut scene = toml::Table::new();
    scene.insert("format".into(), 1.into());
    scene.insert("dimension".into(), dimension.into());
    scene.insert("specimen".into(), table.into());
    let text = format!(
        "{}\n[integrator]\nkind = \"inertia-free\"\n[experiment]\nkind = \"uniaxial\"\nlaws = [\"raw\"]\n",
        toml::to_string(&scene).map_err(|e| invalid(e.to_string()))?
    );
    // The scene reader's errors without the line of this generated text.
    let scene_err = |e: Error| match e {
        Error::Parse {
            kind: "scene",
            message,
            ..
        } => invalid(format!("specimen: {message}")),
        other => py_err(other),
    };
    let s = viscodem::scenefile::SceneFile::parse(&text).map_err(scene_err)?;
    let base = std::path::PathBuf::from(".");
    s.check_files(&base).map_err(scene_err)?;
    match dimension {
        2 => {
            let spec = py
                .allow_threads(|| s.specimen::<D2>(&base))
                .map_err(py_err)?;
            specimen_dict(py, &spec)
        }
        _ => {
            let spec = py
                .allow_threads(|| s.specimen::<D3>(&base))
                .map_err(py_err)?;
            specimen_dict(py, &spec)
        }
    }
}

/// A Python value as TOML: dicts as tables, lists and tuples as arrays, bools, ints,
/// floats and strs as themselves.
fn toml_value(what: &str, v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    Ok(if let Ok(d) = v.downcast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, x) in d.iter() {
            let k: String = k
                .extract()
                .map_err(|_| invalid(format!("{what}: keys are str")))?;
            let x = toml_value(&format!("{what}.{k}"), &x)?;
            t.insert(k, x);
        }
        t.into()
    } else if v.is_instance_of::<pyo3::types::PyBool>() {
        v.extract::<bool>()?.into()
    } else if v.is_instance_of::<pyo3::types::PyInt>() {
        v.extract::<i64>()?.into()
    } else if let Ok(x) = v.extract::<f64>() {
        x.into()
    } else if let Ok(x) = v.extract::<String>() {
        x.into()
    } else if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items: Vec<Bound<'_, PyAny>> = v.try_iter()?.collect::<PyResult<_>>()?;
        let values = items
            .iter()
            .map(|x| toml_value(what, x))
            .collect::<PyResult<Vec<_>>>()?;
        toml::Value::Array(values)
    } else {
        return Err(invalid(format!(
            "{what}: wrong type: a dict, list, bool, int, float or str"
        )));
    })
}

/// A scene from a path (a TOML file, relative paths inside it from its folder) or from a
/// dict with the scene file's tables and keys (relative paths from the working directory).
fn scene_of(
    spec: &Bound<'_, PyAny>,
) -> PyResult<(viscodem::scenefile::SceneFile, std::path::PathBuf)> {
    if let Ok(path) = spec.extract::<String>() {
        let scene = viscodem::scenefile::SceneFile::read(&path).map_err(py_err)?;
        let base = std::path::Path::new(&path)
            .parent()
            .map(|p| p.to_path_buf())
            .unwrap_or_default();
        return Ok((scene, base));
    }
    let toml::Value::Table(t) = toml_value("scene", spec)? else {
        return Err(invalid(
            "scene: a path or a dict of the scene file's tables",
        ));
    };
    let text = toml::to_string(&t).map_err(|e| invalid(format!("scene: {e}")))?;
    let scene = viscodem::scenefile::SceneFile::parse(&text).map_err(py_err)?;
    let base = std::path::PathBuf::from(".");
    scene.check_files(&base).map_err(py_err)?;
    Ok((scene, base))
}

/// Runs a scene (a path, or a dict of the scene file's tables and keys) with the GIL
/// released and returns its CSV text, or with `records=True` its rows as a dict of
/// columns (1-D `float64` numpy arrays; a column of words, such as `law`, as a list of
/// str). The scene's own outputs are written as `viscodem run` writes them.
#[pyfunction]
#[pyo3(signature = (scene, records=false))]
fn run_scene(py: Python<'_>, scene: &Bound<'_, PyAny>, records: bool) -> PyResult<PyObject> {
    let (scene, base) = scene_of(scene)?;
    let table = py
        .allow_threads(move || scene.run(&base, |_| {}).map(|o| o.csv))
        .map_err(py_err)?;
    if !records {
        return Ok(table.to_csv().into_pyobject(py)?.into_any().unbind());
    }
    let columns = (table.header().iter().enumerate())
        .map(|(k, name)| (name.as_str(), table.column(k).collect()));
    Ok(columns_dict(py, columns)?.into_any().unbind())
}

/// Validates a scene (a path or a dict); returns what it will compute, line by line.
#[pyfunction]
fn check_scene(scene: &Bound<'_, PyAny>) -> PyResult<Vec<String>> {
    Ok(scene_of(scene)?.0.describe())
}

#[pymodule]
#[pyo3(name = "viscodem")]
fn viscodem_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<PySimulation>()?;
    m.add("Simulation", m.getattr("PySimulation")?)?;
    m.add_function(wrap_pyfunction!(paper_specimen, m)?)?;
    m.add_function(wrap_pyfunction!(specimen, m)?)?;
    m.add_function(wrap_pyfunction!(run_scene, m)?)?;
    m.add_function(wrap_pyfunction!(check_scene, m)?)?;
    m.add("ViscodemError", py.get_type::<ViscodemError>())?;
    m.add("InvalidInput", py.get_type::<InvalidInput>())?;
    m.add("ParseError", py.get_type::<ParseError>())?;
    m.add("CheckpointError", py.get_type::<CheckpointError>())?;
    m.add("NumericalError", py.get_type::<NumericalError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
