//! The one registry of named choices: the only place where a name becomes a contact law,
//! an integrator, a loading, a specimen generator or a domain. Scene files (`[law]`,
//! `[integrator]`, `[[loading]]`, `[experiment] laws`, `[specimen] generator`, `[domain]
//! kind`), the command line's `check` and `describe` and the Python bindings all go
//! through it, so a name means one thing everywhere.
//!
//! Each [`Entry`] has its name, a one-line summary, the dimensions it runs in and its
//! parameters ([`Param`]: key, unit, default, range, meaning). A front end collects what
//! the user wrote into [`Args`] (key, value) and calls [`law`], [`integrator`],
//! [`loading`] or [`law_choice`]; the constructor reads each parameter through `Args`,
//! which checks it against its [`Param`] (type, range, default filled in and recorded),
//! then runs the library's own constructor, and finally refuses any key it did not read
//! ([`Args::finish`]): a key valid only for another law or integrator is an error, never
//! silently dropped. Errors are [`Error::Argument`], naming the key; a scene file adds
//! its line.
//!
//! A new law needs an entry in [`LAWS`] and an arm in [`law`] (and in [`law_choice`] if a
//! uniaxial series should run it): nothing else in the crate, the scene reader, the
//! command line or Python names laws.

use crate::contact::{ContactLaw, Raw};
use crate::error::{Error, Result};
use crate::experiment::{IntegratorChoice, LawChoice};
use crate::integrate::{BackwardEuler, InertiaFree, Integrator, StepControl};
use crate::loading::{
    Gravity, GroupForce, GroupVelocity, Loading, StrainRate, Transmission, UniaxialStress,
};
use crate::particles::Group;
use crate::space::{Space, Vector};

/// What a parameter defaults to when it is not given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Default {
    /// It must be given.
    Required,
    /// Absent means "not used" (e.g. the inertia-free step by time).
    Absent,
    /// This number.
    Number(f64),
    /// This count.
    Count(u64),
}

/// The values a parameter accepts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Range {
    /// Any finite number.
    Finite,
    /// Finite and strictly positive.
    Positive,
    /// In `(0, 1]`.
    Fraction,
    /// A whole number of at least this.
    AtLeast(u64),
    /// One number per axis (2 in 2D, 3 in 3D), each finite.
    PerAxis,
    /// One of these words.
    OneOf(&'static [&'static str]),
    /// Any non-empty text (a path).
    Text,
}

/// One parameter of an [`Entry`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Param {
    /// Its key (scene key and Python keyword).
    pub key: &'static str,
    /// Its unit (`""` for a pure number).
    pub unit: &'static str,
    /// Its default.
    pub default: Default,
    /// What it accepts.
    pub range: Range,
    /// What it means.
    pub doc: &'static str,
}

/// A named choice: a law, an integrator or a loading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Entry {
    /// Its name (`kind = "..."` in a scene file, the string in Python).
    pub name: &'static str,
    /// One line saying what it is, with the paper's equation where it implements one.
    pub summary: &'static str,
    /// The dimensions it runs in.
    pub dims: &'static [usize],
    /// Its parameters.
    pub params: &'static [Param],
}

impl Entry {
    /// The parameter named `key`.
    pub fn param(&self, key: &str) -> Option<&'static Param> {
        self.params.iter().find(|p| p.key == key)
    }
}

const fn p(
    key: &'static str,
    unit: &'static str,
    default: Default,
    range: Range,
    doc: &'static str,
) -> Param {
    Param {
        key,
        unit,
        default,
        range,
        doc,
    }
}

const ETA: Param = p(
    "eta",
    "Pa s",
    Default::Required,
    Range::Positive,
    "target viscosity of the assembly",
);
const LAYER: Param = p(
    "layer",
    "mean diameters",
    Default::Number(1.0),
    Range::Positive,
    "surface layer held at the affine velocity",
);
const EVERY: Param = p(
    "every",
    "law evaluations",
    Default::Count(10),
    Range::AtLeast(1),
    "evaluations between calibrations",
);
const RADIUS: Param = p(
    "radius",
    "mean diameters",
    Default::Required,
    Range::Positive,
    "support of the kernel estimates",
);
const GROUP: Param = p(
    "group",
    "",
    Default::Required,
    Range::OneOf(&["top", "bottom", "free"]),
    "the particles it acts on",
);

/// The contact laws (`[law] kind`, `[experiment] laws`, Python `law=`).
pub const LAWS: &[Entry] = &[
    Entry {
        name: "raw",
        summary: "constant dashpots, the constant eq. 9 gives in the initial mean state (the paper's raw law)",
        dims: &[2, 3],
        params: &[ETA],
    },
    Entry {
        name: "raw-constant",
        summary: "constant dashpots of a given coefficient (eq. 1 with eta_hat fixed)",
        dims: &[2, 3],
        params: &[p(
            "eta_hat",
            "N s/m (per unit thickness in 2D)",
            Default::Required,
            Range::Positive,
            "the dashpot coefficient",
        )],
    },
    Entry {
        name: "corrected",
        summary: "each dashpot corrected by 1/(r^2 psi gamma) (eqs. 6 and 9): isotropic, Poisson ratio 1/4 (eq. 7)",
        dims: &[2, 3],
        params: &[ETA],
    },
    Entry {
        name: "exact",
        summary: "harmonic weights instead of 1/psi, so that eq. 7 holds to round-off",
        dims: &[2, 3],
        params: &[ETA],
    },
    Entry {
        name: "local",
        summary: "eq. 9 with kernel (Lucy) estimates of psi and gamma around each contact",
        dims: &[2],
        params: &[ETA, RADIUS],
    },
    Entry {
        name: "local-exact",
        summary: "local exact weights (ridge 0.1) around each contact",
        dims: &[2],
        params: &[ETA, RADIUS],
    },
    Entry {
        name: "relaxed",
        summary: "eq. 9 recalibrated on the relaxed tensor of the specimen's interior",
        dims: &[2, 3],
        params: &[ETA, LAYER, EVERY],
    },
    Entry {
        name: "relaxed-tangential",
        summary: "the relaxed law with tangential dashpots whose ratio is calibrated to the lateral ratio 1/3",
        dims: &[2],
        params: &[
            ETA,
            LAYER,
            EVERY,
            p(
                "beta0",
                "",
                Default::Required,
                Range::Positive,
                "starting tangential ratio",
            ),
        ],
    },
];

const TIME_STEP: Param = p(
    "time_step",
    "s",
    Default::Required,
    Range::Positive,
    "time step",
);

const SOLVER: Param = p(
    "solver",
    "",
    Default::Absent,
    Range::OneOf(&["direct", "block-jacobi", "multigrid"]),
    "the linear solver of each step: direct (sparse Cholesky, the default), block-jacobi or multigrid (preconditioned conjugate gradients, for 3D above a few thousand spheres)",
);
const TOLERANCE: Param = p(
    "tolerance",
    "",
    Default::Absent,
    Range::Fraction,
    "relative residual of an iterative solver (below 1; 1e-8 when absent)",
);
const BUDGET: Param = p(
    "budget",
    "",
    Default::Absent,
    Range::AtLeast(1),
    "iterations of an iterative solver per step (100000 when absent)",
);
/// The iterative solvers' tolerance and budget when a scene names neither.
const ITERATIVE_DEFAULTS: (f64, usize) = (1e-8, 100_000);

/// The integrators (`[integrator] kind`, Python `integrator=`).
pub const INTEGRATORS: &[Entry] = &[
    Entry {
        name: "explicit",
        summary: "symplectic Euler, adaptive at a fraction of the rigorous stability bound",
        dims: &[2, 3],
        params: &[p(
            "fraction",
            "",
            Default::Number(0.5),
            Range::Fraction,
            "fraction of the stability bound",
        )],
    },
    Entry {
        name: "backward-euler",
        summary: "implicit backward Euler with inertia (one solve of M/dt + C a step)",
        dims: &[2, 3],
        params: &[TIME_STEP, SOLVER, TOLERANCE, BUDGET],
    },
    Entry {
        name: "inertia-free",
        summary: "the creeping limit C v = f, stepped by platen strain or by time",
        dims: &[2, 3],
        params: &[
            p(
                "strain_step",
                "",
                Default::Number(1e-3),
                Range::Positive,
                "platen strain per step (the default when time_step is absent)",
            ),
            p(
                "time_step",
                "s",
                Default::Absent,
                Range::Positive,
                "time step instead of a strain step",
            ),
            SOLVER,
            TOLERANCE,
            BUDGET,
        ],
    },
];

/// The loadings (`[[loading]] kind`, Python `loadings=`).
pub const LOADINGS: &[Entry] = &[
    Entry {
        name: "uniaxial-stress",
        summary: "constant stress on rigid frictionless platens (the paper's test)",
        dims: &[2, 3],
        params: &[p(
            "stress",
            "Pa (Pa m in 2D)",
            Default::Required,
            Range::Finite,
            "stress, positive in tension",
        )],
    },
    Entry {
        name: "gravity",
        summary: "a uniform body force per unit mass",
        dims: &[2, 3],
        params: &[p(
            "g",
            "m/s^2",
            Default::Required,
            Range::PerAxis,
            "acceleration, one component per axis",
        )],
    },
    Entry {
        name: "group-velocity",
        summary: "a group's velocity prescribed (a wall)",
        dims: &[2, 3],
        params: &[
            GROUP,
            p(
                "velocity",
                "m/s",
                Default::Required,
                Range::PerAxis,
                "velocity, one component per axis",
            ),
        ],
    },
    Entry {
        name: "group-force",
        summary: "a force on every particle of a group",
        dims: &[2, 3],
        params: &[
            GROUP,
            p(
                "force",
                "N (N/m in 2D)",
                Default::Required,
                Range::PerAxis,
                "force per particle, one component per axis",
            ),
        ],
    },
    Entry {
        name: "strain-rate",
        summary: "the platens moved apart at a constant engineering strain rate",
        dims: &[2, 3],
        params: &[p(
            "rate",
            "1/s",
            Default::Required,
            Range::Finite,
            "strain rate, positive in tension",
        )],
    },
];

/// The packing generator's defaults ([`crate::scene::PackingParams::DEFAULT`]).
const PACKING: crate::scene::PackingParams = crate::scene::PackingParams::DEFAULT;

/// The specimen generators (`[specimen] generator`, Python `specimen(generator, ...)`).
pub const SPECIMENS: &[Entry] = &[
    Entry {
        name: "paper",
        summary: "the paper's specimen: 1056 disks, bonded, top and bottom rows as platens",
        dims: &[2],
        params: &[],
    },
    Entry {
        name: "packing",
        summary: "a disordered packing of disks or spheres compressed to `phi`, bonds across small gaps, top and bottom rows as platens",
        dims: &[2, 3],
        params: &[
            p("n", "", Default::Required, Range::AtLeast(16), "number of particles"),
            p("phi", "", Default::Required, Range::Fraction, "nominal packing fraction (overlaps counted twice), in (0.5, 1)"),
            p("seed", "", Default::Count(PACKING.seed), Range::AtLeast(0), "random seed"),
            p("a", "m", Default::Number(PACKING.a), Range::Positive, "mean radius"),
            p("rho", "kg/m^3", Default::Number(PACKING.rho), Range::Positive, "material density (per unit thickness in 2D)"),
            p("polydispersity", "", Default::Number(PACKING.polydispersity), Range::Finite, "radii uniform in `a (1 +- polydispersity)`, in [0, 0.9)"),
            p("bond_gap", "", Default::Number(PACKING.bond_gap), Range::Finite, "pairs within `(a_i + a_j)(1 + bond_gap)` bonded initially, in [0, 0.5)"),
            p("aspect", "", Default::Number(PACKING.aspect), Range::Positive, "box width / height"),
            p("stages", "", Default::Count(PACKING.stages as u64), Range::AtLeast(1), "compression stages"),
            p("sweeps", "", Default::Count(PACKING.sweeps as u64), Range::AtLeast(1), "relaxation sweeps per stage"),
        ],
    },
    Entry {
        name: "file",
        summary: "particles read from a CSV or LAMMPS data file (relative to the scene file's folder)",
        dims: &[2, 3],
        params: &[
            p("path", "", Default::Required, Range::Text, "the file"),
            p("format", "", Default::Required, Range::OneOf(&["csv", "lammps"]), "its format"),
            p("density", "kg/m^3", Default::Absent, Range::Positive, "material density of a CSV file's particles (default ice, 917; a LAMMPS file carries its own)"),
        ],
    },
];

/// The domains (`[domain] kind`).
pub const DOMAINS: &[Entry] = &[
    Entry {
        name: "bounded",
        summary: "free lateral surfaces (the paper's test)",
        dims: &[2, 3],
        params: &[],
    },
    Entry {
        name: "periodic-x",
        summary: "periodic along x, bounded along the loading axis",
        dims: &[2, 3],
        params: &[p("width", "m", Default::Required, Range::Positive, "period along x")],
    },
    Entry {
        name: "periodic-xy",
        summary: "periodic along x and y (spheres), bounded along z",
        dims: &[3],
        params: &[
            p("width", "m", Default::Required, Range::Positive, "period along x"),
            p("width_y", "m", Default::Required, Range::Positive, "period along y"),
        ],
    },
    Entry {
        name: "periodic-cell",
        summary: "periodic along every axis, a deformable cell under `[control]` (generated as a periodic packing)",
        dims: &[2, 3],
        params: &[],
    },
];

/// A family of entries: what it names, the key that names an entry, its entries.
pub const FAMILIES: &[(&str, &str, &[Entry])] = &[
    ("law", "kind", LAWS),
    ("integrator", "kind", INTEGRATORS),
    ("loading", "kind", LOADINGS),
    ("specimen", "generator", SPECIMENS),
    ("domain", "kind", DOMAINS),
];

/// Where a specimen comes from: the registry's reading of a `[specimen]` table.
#[derive(Debug, Clone, PartialEq)]
pub enum SpecimenSource {
    /// The paper's 1056-disk specimen ([`crate::scene::paper_specimen`]).
    Paper,
    /// A disordered packing ([`crate::scene::disordered_packing`] in 2D,
    /// [`crate::scene::sphere_packing`] in 3D, the periodic ones for a periodic cell).
    Packing(crate::scene::PackingParams),
    /// A particle file.
    File {
        /// Its path, as written.
        path: String,
        /// `"csv"` or `"lammps"`.
        format: String,
        /// A CSV file's material density (kg/m^3), if given.
        density: Option<f64>,
    },
}

/// The specimen generator `name` with `args`, in dimension `dim` (checked against the
/// memory there is before anything is allocated, [`crate::Error::MemoryLimit`] at `n`).
///
/// Errors: [`Error::Argument`] naming the key (the generator's own checks at the key they
/// concern); the name's errors at `generator`.
pub fn specimen_source(name: &str, args: &mut Args, dim: usize) -> Result<SpecimenSource> {
    let e = entry(SPECIMENS, name, dim).map_err(|e| rename(e, "kind", "generator"))?;
    args.admit(SPECIMENS, e)?;
    let source = match name {
        "paper" => SpecimenSource::Paper,
        "packing" => {
            let n = args.count(param(e, "n"))? as usize;
            crate::memory::check_particles("a packing", n, dim)
                .map_err(|err| arg("n", format!("out of range: {err}")))?;
            let phi = args.required_number(param(e, "phi"))?;
            let seed = args.count(param(e, "seed"))?;
            let mut number = |key| args.required_number(param(e, key));
            let (a, rho, polydispersity) =
                (number("a")?, number("rho")?, number("polydispersity")?);
            let (bond_gap, aspect) = (number("bond_gap")?, number("aspect")?);
            let stages = args.count(param(e, "stages"))? as usize;
            let sweeps = args.count(param(e, "sweeps"))? as usize;
            let p = crate::scene::PackingParams {
                n,
                a,
                rho,
                aspect,
                phi,
                seed,
                stages,
                sweeps,
                polydispersity,
                bond_gap,
            };
            p.validate()
                .map_err(|err| arg(packing_key(&err), format!("out of range: {err}")))?;
            SpecimenSource::Packing(p)
        }
        _ => {
            let path = args.word(param(e, "path"))?;
            let format = args.word(param(e, "format"))?;
            let density = args.number(param(e, "density"))?;
            if format == "lammps" && density.is_some() {
                return Err(arg(
                    "density",
                    "inconsistent: a LAMMPS file carries its densities",
                ));
            }
            SpecimenSource::File {
                path,
                format,
                density,
            }
        }
    };
    args.finish(SPECIMENS, name)?;
    Ok(source)
}

/// The key of a packing's parameter that its check `e` concerns.
fn packing_key(e: &Error) -> &'static str {
    let what = match e {
        Error::OutOfRange { what, .. } | Error::InvalidCount { what, .. } => *what,
        _ => "",
    };
    [
        ("packing fraction", "phi"),
        ("polydispersity", "polydispersity"),
        ("bond gap", "bond_gap"),
        ("sweeps", "sweeps"),
        ("stages", "stages"),
        ("particles", "n"),
        ("aspect", "aspect"),
        ("radius", "a"),
        ("density", "rho"),
    ]
    .iter()
    .find(|(w, _)| what.contains(w))
    .map_or("generator", |&(_, k)| k)
}

/// A domain, as the registry reads a `[domain]` table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DomainKind {
    /// Free lateral surfaces.
    Bounded,
    /// Periodic along x with this period (m).
    PeriodicX(f64),
    /// Periodic along x and y with these periods (m).
    PeriodicXY(f64, f64),
    /// A periodic cell.
    PeriodicCell,
}

impl DomainKind {
    /// The [`crate::Domain`] of a bounded or laterally periodic kind (`None` for a cell).
    pub fn domain<S: Space>(self) -> Result<Option<crate::Domain<S>>> {
        Ok(Some(match self {
            DomainKind::Bounded => crate::Domain::Bounded,
            DomainKind::PeriodicX(w) => crate::Domain::periodic_along_x(w)?,
            DomainKind::PeriodicXY(width_x, width_y) => {
                crate::Domain::PeriodicXY { width_x, width_y }
            }
            DomainKind::PeriodicCell => return Ok(None),
        }))
    }
}

/// The domain `name` with `args` (keys of [`DOMAINS`]' entry), in dimension `dim`.
///
/// Errors: [`Error::Argument`] naming the key.
pub fn domain(name: &str, args: &mut Args, dim: usize) -> Result<DomainKind> {
    let e = entry(DOMAINS, name, dim)?;
    args.admit(DOMAINS, e)?;
    let mut width = |key| args.required_number(param(e, key));
    let kind = match name {
        "bounded" => DomainKind::Bounded,
        "periodic-x" => DomainKind::PeriodicX(width("width")?),
        "periodic-xy" => DomainKind::PeriodicXY(width("width")?, width("width_y")?),
        _ => DomainKind::PeriodicCell,
    };
    args.finish(DOMAINS, name)?;
    Ok(kind)
}

/// `e` with an [`Error::Argument`] at `from` moved to `to`.
fn rename(e: Error, from: &str, to: &str) -> Error {
    match e {
        Error::Argument { key, message } if key == from => Error::Argument {
            key: to.to_string(),
            message,
        },
        other => other,
    }
}

/// A value a front end gives.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A number.
    Number(f64),
    /// A whole number.
    Integer(i64),
    /// A flag.
    Bool(bool),
    /// A word.
    Text(String),
    /// Numbers.
    Numbers(Vec<f64>),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Number(x) => write!(f, "{x}"),
            Value::Integer(x) => write!(f, "{x}"),
            Value::Bool(x) => write!(f, "{x}"),
            Value::Text(x) => write!(f, "\"{x}\""),
            Value::Numbers(x) => write!(f, "{x:?}"),
        }
    }
}

/// The keys and values a front end gives one entry, as they were written; what the
/// entry's constructor read, and the defaults it filled in, are recorded
/// ([`Args::resolved`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Args {
    given: Vec<(String, Value)>,
    used: Vec<bool>,
    resolved: Vec<(String, String, bool)>,
}

impl Args {
    /// No values yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `key = value`. Errors: [`Error::Argument`] when `key` was given already.
    pub fn set(&mut self, key: &str, value: Value) -> Result<()> {
        if self.given.iter().any(|(k, _)| k == key) {
            return Err(arg(key, "given twice"));
        }
        self.given.push((key.to_string(), value));
        self.used.push(false);
        Ok(())
    }

    /// [`Args::set`], consuming and returning `self`.
    pub fn with(mut self, key: &str, value: Value) -> Result<Self> {
        self.set(key, value)?;
        Ok(self)
    }

    /// Whether `key` was given.
    pub fn has(&self, key: &str) -> bool {
        self.given.iter().any(|(k, _)| k == key)
    }

    /// The keys given, in order.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.given.iter().map(|(k, _)| k.as_str())
    }

    /// What the constructor read: `(key, value, filled in as the default)`, in reading
    /// order.
    pub fn resolved(&self) -> &[(String, String, bool)] {
        &self.resolved
    }

    fn take(&mut self, key: &str) -> Option<Value> {
        let k = self.given.iter().position(|(k, _)| k == key)?;
        self.used[k] = true;
        Some(self.given[k].1.clone())
    }

    fn record(&mut self, key: &str, value: String, filled: bool) {
        self.resolved.push((key.to_string(), value, filled));
    }

    /// The number `p` (given, or its default), checked against its range; `None` when
    /// absent and its default is [`Default::Absent`].
    pub fn number(&mut self, p: &Param) -> Result<Option<f64>> {
        let v = match self.take(p.key) {
            Some(Value::Number(x)) => x,
            Some(Value::Integer(x)) => x as f64,
            Some(other) => return Err(arg(p.key, format!("wrong type: {other} is not a number"))),
            None => match p.default {
                Default::Required => return Err(arg(p.key, "missing: required")),
                Default::Absent => return Ok(None),
                Default::Number(x) => {
                    self.record(p.key, x.to_string(), true);
                    return Ok(Some(x));
                }
                Default::Count(n) => {
                    self.record(p.key, n.to_string(), true);
                    return Ok(Some(n as f64));
                }
            },
        };
        check_number(p, v)?;
        self.record(p.key, v.to_string(), false);
        Ok(Some(v))
    }

    /// [`Args::number`] of a parameter that always has a value.
    pub fn required_number(&mut self, p: &Param) -> Result<f64> {
        self.number(p)?
            .ok_or_else(|| arg(p.key, "missing: required"))
    }

    /// The count `p` (given or its default), checked against its range.
    pub fn count(&mut self, p: &Param) -> Result<u64> {
        let v = match self.take(p.key) {
            Some(Value::Integer(x)) if x >= 0 => x as u64,
            Some(other) => {
                return Err(arg(
                    p.key,
                    format!("wrong type: {other} is not a whole number of at least 0"),
                ))
            }
            None => match p.default {
                Default::Count(n) => {
                    self.record(p.key, n.to_string(), true);
                    return Ok(n);
                }
                _ => return Err(arg(p.key, "missing: required")),
            },
        };
        if let Range::AtLeast(min) = p.range {
            if v < min {
                return Err(arg(p.key, format!("{v} is out of range: at least {min}")));
            }
        }
        self.record(p.key, v.to_string(), false);
        Ok(v)
    }

    /// The word `p`, one of its range's words.
    pub fn word(&mut self, p: &Param) -> Result<String> {
        let v = match self.take(p.key) {
            Some(Value::Text(x)) => x,
            Some(other) => return Err(arg(p.key, format!("wrong type: {other} is not a word"))),
            None => return Err(arg(p.key, "missing: required")),
        };
        if p.range == Range::Text && v.is_empty() {
            return Err(arg(p.key, "out of range: empty"));
        }
        if let Range::OneOf(words) = p.range {
            if !words.contains(&v.as_str()) {
                return Err(arg(
                    p.key,
                    format!("`{v}` is out of range: one of {}", words.join(", ")),
                ));
            }
        }
        self.record(p.key, format!("\"{v}\""), false);
        Ok(v)
    }

    /// The vector `p` of dimension `S`, each component finite.
    pub fn vector<S: Space>(&mut self, p: &Param) -> Result<S::Vector> {
        let v = match self.take(p.key) {
            Some(Value::Numbers(x)) => x,
            Some(other) => {
                return Err(arg(
                    p.key,
                    format!("wrong type: {other} is not a list of numbers"),
                ))
            }
            None => return Err(arg(p.key, "missing: required")),
        };
        if v.len() != S::DIM {
            return Err(arg(
                p.key,
                format!(
                    "{} components: inconsistent with dimension = {}",
                    v.len(),
                    S::DIM
                ),
            ));
        }
        let mut out = S::Vector::ZERO;
        for (k, &x) in v.iter().enumerate() {
            if !x.is_finite() {
                return Err(arg(p.key, format!("{x} is out of range: must be finite")));
            }
            out.set(k, x);
        }
        self.record(p.key, format!("{v:?}"), false);
        Ok(out)
    }

    /// Refuses every key that `e` does not take, before any is read (so that a misspelt
    /// key is reported as unknown, not as the missing one it was meant to be), naming the
    /// first and the entries of its family that take it.
    pub fn admit(&self, family: &[Entry], e: &Entry) -> Result<()> {
        self.refuse(family, e.name, |key, _| e.param(key).is_none())
    }

    /// Refuses every key the constructor did not read, as [`Args::admit`] does.
    pub fn finish(&self, family: &[Entry], name: &str) -> Result<()> {
        self.refuse(family, name, |_, used| !used)
    }

    fn refuse(&self, family: &[Entry], name: &str, bad: impl Fn(&str, bool) -> bool) -> Result<()> {
        for ((key, _), &used) in self.given.iter().zip(&self.used) {
            if bad(key, used) {
                let takers: Vec<&str> = family
                    .iter()
                    .filter(|e| e.param(key).is_some())
                    .map(|e| e.name)
                    .collect();
                return Err(arg(
                    key,
                    if takers.is_empty() {
                        format!("unknown key: `{name}` does not take it")
                    } else {
                        format!(
                            "inconsistent: `{name}` does not take it (only {} {})",
                            takers.join(", "),
                            if takers.len() == 1 {
                                "takes it"
                            } else {
                                "take it"
                            }
                        )
                    },
                ));
            }
        }
        Ok(())
    }
}

fn check_number(p: &Param, v: f64) -> Result<()> {
    let bad = match p.range {
        Range::Finite => !v.is_finite(),
        Range::Positive => !(v.is_finite() && v > 0.0),
        Range::Fraction => !(v.is_finite() && v > 0.0 && v <= 1.0),
        _ => false,
    };
    if bad {
        let want = match p.range {
            Range::Finite => "must be finite",
            Range::Positive => "must be finite and positive",
            _ => "(0, 1]",
        };
        return Err(arg(p.key, format!("{v} is out of range: {want}")));
    }
    Ok(())
}

fn arg(key: &str, message: impl Into<String>) -> Error {
    Error::Argument {
        key: key.to_string(),
        message: message.into(),
    }
}

/// The entry `name` of `family`, runnable in dimension `dim`.
///
/// Errors: [`Error::Argument`] at `kind` for an unknown name (listing the known ones) or
/// one that does not run in `dim`.
pub fn entry(family: &'static [Entry], name: &str, dim: usize) -> Result<&'static Entry> {
    let e = family.iter().find(|e| e.name == name).ok_or_else(|| {
        let names: Vec<&str> = family.iter().map(|e| e.name).collect();
        arg(
            "kind",
            format!("`{name}` is out of range: one of {}", names.join(", ")),
        )
    })?;
    if !e.dims.contains(&dim) {
        return Err(arg(
            "kind",
            format!(
                "inconsistent: `{name}` runs in {} only",
                e.dims
                    .iter()
                    .map(|d| format!("{d}D"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ));
    }
    Ok(e)
}

fn param(e: &Entry, key: &str) -> &'static Param {
    e.param(key)
        .unwrap_or_else(|| unreachable!("the registry's constructor reads only its own keys"))
}

/// The law `name` with `args` (keys of [`LAWS`]' entry), in dimension `S`.
///
/// Errors: [`Error::Argument`] naming the key (unknown name, a law not of this
/// dimension, a missing, out-of-range or unread key), or the law constructor's error.
pub fn law<S: Space>(name: &str, args: &mut Args) -> Result<Box<dyn ContactLaw<S>>> {
    let e = entry(LAWS, name, S::DIM)?;
    args.admit(LAWS, e)?;
    let law: Box<dyn ContactLaw<S>> = match name {
        "raw-constant" => Box::new(Raw::constant(args.required_number(param(e, "eta_hat"))?)?),
        _ => {
            let eta = args.required_number(param(e, "eta"))?;
            let choice = choice_args(e, args)?;
            choice.build_in::<S>(eta)?
        }
    };
    args.finish(LAWS, name)?;
    Ok(law)
}

/// The [`LawChoice`] `name` of a uniaxial series (its `eta` is the series'), with the
/// keys of its entry other than `eta`.
///
/// Errors: as [`law`]; `raw-constant` is not a series law (a series matches its raw law
/// to eq. 9).
pub fn law_choice(name: &str, args: &mut Args, dim: usize) -> Result<LawChoice> {
    let e = entry(LAWS, name, dim)?;
    if name == "raw-constant" {
        return Err(arg(
            "laws",
            "`raw-constant` is out of range: a series' raw law matches eq. 9 (\"raw\")",
        ));
    }
    choice_args(e, args)
}

/// The series law of entry `e`, reading every key but `eta`.
fn choice_args(e: &Entry, args: &mut Args) -> Result<LawChoice> {
    let every = |args: &mut Args| args.count(param(e, "every")).map(|v| v as usize);
    Ok(match e.name {
        "raw" => LawChoice::Raw,
        "corrected" => LawChoice::Corrected,
        "exact" => LawChoice::Exact,
        "local" | "local-exact" => LawChoice::Local {
            radius: args.required_number(param(e, "radius"))?,
            exact: e.name == "local-exact",
        },
        "relaxed" => LawChoice::Relaxed {
            layer: args.required_number(param(e, "layer"))?,
            every: every(args)?,
        },
        "relaxed-tangential" => LawChoice::RelaxedTangential {
            layer: args.required_number(param(e, "layer"))?,
            every: every(args)?,
            beta0: args.required_number(param(e, "beta0"))?,
        },
        other => unreachable!("law `{other}` has an entry but no constructor"),
    })
}

/// The integrator `name` with `args` (keys of [`INTEGRATORS`]' entry).
///
/// Errors: [`Error::Argument`] naming the key (unknown name; inertia-free with both
/// `strain_step` and `time_step`; a missing, out-of-range or unread key), or the
/// integrator constructor's error.
pub fn integrator<S: Space>(name: &str, args: &mut Args) -> Result<Box<dyn Integrator<S>>> {
    let e = entry(INTEGRATORS, name, S::DIM)?;
    args.admit(INTEGRATORS, e)?;
    let it: Box<dyn Integrator<S>> = match name {
        "inertia-free" => {
            let control = if args.has("time_step") {
                if args.has("strain_step") {
                    return Err(arg(
                        "strain_step",
                        "inconsistent: give strain_step or time_step, not both",
                    ));
                }
                StepControl::Time(args.required_number(param(e, "time_step"))?)
            } else {
                StepControl::Strain(args.required_number(param(e, "strain_step"))?)
            };
            let i = InertiaFree::new(control)?;
            Box::new(match solver(e, args)? {
                Some((tol, budget, false)) => i.with_iterative_solver(tol, budget)?,
                Some((tol, budget, true)) => i.with_multigrid_solver(tol, budget)?,
                None => i,
            })
        }
        "backward-euler" => {
            let b = BackwardEuler::new(args.required_number(param(e, "time_step"))?)?;
            Box::new(match solver(e, args)? {
                Some((tol, budget, false)) => b.with_iterative_solver(tol, budget)?,
                Some((tol, budget, true)) => b.with_multigrid_solver(tol, budget)?,
                None => b,
            })
        }
        _ => integrator_choice_in(e, args)?.build_in::<S>()?,
    };
    args.finish(INTEGRATORS, name)?;
    Ok(it)
}

/// The implicit integrators' linear solver from `solver`, `tolerance` and `budget`:
/// `None` for the direct one, else `(tolerance, budget, multigrid)`. The iterative
/// solver's keys without an iterative solver are refused, not dropped.
fn solver(e: &Entry, args: &mut Args) -> Result<Option<(f64, usize, bool)>> {
    let kind = if args.has("solver") {
        args.word(param(e, "solver"))?
    } else {
        "direct".to_string()
    };
    if kind == "direct" {
        for key in ["tolerance", "budget"] {
            if args.has(key) {
                return Err(arg(
                    key,
                    "inconsistent: it sets an iterative solver (solver = block-jacobi or multigrid)",
                ));
            }
        }
        return Ok(None);
    }
    let tol = args
        .number(param(e, "tolerance"))?
        .unwrap_or(ITERATIVE_DEFAULTS.0);
    let budget = if args.has("budget") {
        usize::try_from(args.count(param(e, "budget"))?)
            .map_err(|_| arg("budget", "out of range: too large"))?
    } else {
        ITERATIVE_DEFAULTS.1
    };
    Ok(Some((tol, budget, kind == "multigrid")))
}

/// The [`IntegratorChoice`] `name` of a uniaxial series, which steps the inertia-free
/// integrator by strain.
///
/// Errors: as [`integrator`]; `time_step` with the inertia-free integrator (a series'
/// inertia-free step is a strain step).
pub fn integrator_choice(name: &str, args: &mut Args, dim: usize) -> Result<IntegratorChoice> {
    let e = entry(INTEGRATORS, name, dim)?;
    args.admit(INTEGRATORS, e)?;
    if name == "inertia-free" && args.has("time_step") {
        return Err(arg(
            "time_step",
            "inconsistent: a uniaxial series steps the inertia-free integrator by strain (strain_step)",
        ));
    }
    for key in ["solver", "tolerance", "budget"] {
        if args.has(key) {
            return Err(arg(
                key,
                "inconsistent: a uniaxial series solves with the direct solver (a scene's [integrator] takes an iterative one)",
            ));
        }
    }
    let c = integrator_choice_in(e, args)?;
    args.finish(INTEGRATORS, name)?;
    Ok(c)
}

fn integrator_choice_in(e: &Entry, args: &mut Args) -> Result<IntegratorChoice> {
    Ok(match e.name {
        "explicit" => IntegratorChoice::Explicit(args.required_number(param(e, "fraction"))?),
        "backward-euler" => {
            IntegratorChoice::BackwardEuler(args.required_number(param(e, "time_step"))?)
        }
        "inertia-free" => {
            IntegratorChoice::InertiaFree(args.required_number(param(e, "strain_step"))?)
        }
        other => unreachable!("integrator `{other}` has an entry but no constructor"),
    })
}

/// The loading `name` with `args` (keys of [`LOADINGS`]' entry), in dimension `S`.
///
/// Errors: [`Error::Argument`] naming the key, or the loading constructor's error.
pub fn loading<S: Space>(name: &str, args: &mut Args) -> Result<Box<dyn Loading<S>>> {
    let e = entry(LOADINGS, name, S::DIM)?;
    args.admit(LOADINGS, e)?;
    let group = |args: &mut Args| -> Result<Group> {
        let g = args.word(param(e, "group"))?;
        Ok(Group::from_name(&g).unwrap_or(Group::Free))
    };
    let l: Box<dyn Loading<S>> = match name {
        "uniaxial-stress" => Box::new(UniaxialStress::new(
            args.required_number(param(e, "stress"))?,
            Transmission::Platens,
        )?),
        "gravity" => Box::new(Gravity::<S>::new(args.vector::<S>(param(e, "g"))?)?),
        "group-velocity" => {
            let g = group(args)?;
            Box::new(GroupVelocity::<S>::new(
                g,
                args.vector::<S>(param(e, "velocity"))?,
            )?)
        }
        "group-force" => {
            let g = group(args)?;
            Box::new(GroupForce::<S>::new(
                g,
                args.vector::<S>(param(e, "force"))?,
            )?)
        }
        "strain-rate" => Box::new(StrainRate::new(args.required_number(param(e, "rate"))?)?),
        other => unreachable!("loading `{other}` has an entry but no constructor"),
    };
    args.finish(LOADINGS, name)?;
    Ok(l)
}

/// The registry as Markdown: per family a table of entries and their parameters (the
/// command line's `describe --registry`; docs/scene-format.md holds the same text,
/// checked by a test).
pub fn markdown() -> String {
    let mut out = String::new();
    for (what, tag, entries) in FAMILIES {
        out.push_str(&format!(
            "### {what}\n\n| {tag} | what | dimensions | parameters |\n|---|---|---|---|\n"
        ));
        for e in *entries {
            let params: Vec<String> = e.params.iter().map(describe_param).collect();
            let dims: Vec<String> = e.dims.iter().map(|d| format!("{d}D")).collect();
            out.push_str(&format!(
                "| `{}` | {} | {} | {} |\n",
                e.name,
                e.summary,
                dims.join(", "),
                if params.is_empty() {
                    "none".to_string()
                } else {
                    params.join("; ")
                }
            ));
        }
        out.push('\n');
    }
    out
}

/// One parameter in words: `` `key` (unit): doc; range; default ``.
pub(crate) fn describe_param(p: &Param) -> String {
    let unit = if p.unit.is_empty() {
        String::new()
    } else {
        format!(" ({})", p.unit)
    };
    let range = match p.range {
        Range::Finite => "finite".to_string(),
        Range::Positive => "> 0".to_string(),
        Range::Fraction => "in (0, 1]".to_string(),
        Range::AtLeast(n) => format!("whole, >= {n}"),
        Range::PerAxis => "one per axis".to_string(),
        Range::OneOf(w) => format!("one of {}", w.join(", ")),
        Range::Text => "text".to_string(),
    };
    let default = match p.default {
        Default::Required => "required".to_string(),
        Default::Absent => "optional".to_string(),
        Default::Number(x) => format!("default {x}"),
        Default::Count(n) => format!("default {n}"),
    };
    format!("`{}`{unit}: {}; {range}; {default}", p.key, p.doc)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::space::{D2, D3};

    /// Sample arguments that satisfy every required parameter of `e`.
    fn sample(e: &Entry, dim: usize) -> Args {
        let mut a = Args::new();
        for p in e.params {
            if p.default != Default::Required {
                continue;
            }
            let v = match p.range {
                Range::PerAxis => Value::Numbers(vec![0.0; dim]),
                Range::OneOf(w) => Value::Text(w[0].to_string()),
                Range::AtLeast(n) => Value::Integer(n as i64),
                Range::Text => Value::Text("x".into()),
                Range::Fraction => Value::Number(0.8),
                _ => Value::Number(0.5),
            };
            a.set(p.key, v).unwrap();
        }
        a
    }

    /// The implicit integrators' solver keys: an iterative solver with its tolerance and
    /// budget reaches the integrator (its serde form shows them); the iterative keys
    /// without an iterative solver, an unknown solver, or a solver in a uniaxial series
    /// are refused by key.
    #[test]
    fn solver_keys_reach_the_integrator_or_are_refused() {
        for (name, extra) in [
            ("inertia-free", None),
            ("backward-euler", Some("time_step")),
        ] {
            let base = || {
                let a = Args::new();
                match extra {
                    Some(k) => a.with(k, Value::Number(2.0)).unwrap(),
                    None => a,
                }
            };
            for solver in ["direct", "block-jacobi", "multigrid"] {
                let mut a = base().with("solver", Value::Text(solver.into())).unwrap();
                if solver != "direct" {
                    a = a
                        .with("tolerance", Value::Number(1e-9))
                        .unwrap()
                        .with("budget", Value::Integer(500))
                        .unwrap();
                }
                let it = integrator::<D3>(name, &mut a).unwrap();
                let spec = crate::scene::fcc_lattice(3, 3, 4, 0.5, 0.98, 1.0, 0.0, 1).unwrap();
                let mut sim = crate::Simulation::builder(spec.particles)
                    .contacts(spec.bonds)
                    .rule(crate::contact::ContactRule::bonded())
                    .law(Raw::constant(1.0).unwrap())
                    .integrator_boxed(it)
                    .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
                    .build()
                    .unwrap();
                sim.step().unwrap();
                let stats = sim.solver_stats().unwrap();
                assert_eq!(
                    (stats.iterative_solves, stats.numeric),
                    if solver == "direct" { (0, 1) } else { (1, 0) },
                    "{name} {solver}"
                );
                assert_eq!(
                    stats.multigrid_setup_s > 0.0,
                    solver == "multigrid",
                    "{name} {solver}"
                );
            }
            for (key, value) in [
                ("tolerance", Value::Number(1e-9)),
                ("budget", Value::Integer(10)),
            ] {
                let mut a = base().with(key, value).unwrap();
                let e = integrator::<D2>(name, &mut a).err().unwrap();
                assert!(
                    matches!(&e, Error::Argument { key: k, message } if k == key && message.contains("iterative solver")),
                    "{e}"
                );
            }
            let mut a = base().with("solver", Value::Text("lu".into())).unwrap();
            let e = integrator::<D2>(name, &mut a).err().unwrap();
            assert!(
                matches!(&e, Error::Argument { key, .. } if key == "solver"),
                "{e}"
            );
            let mut a = base()
                .with("solver", Value::Text("multigrid".into()))
                .unwrap()
                .with("tolerance", Value::Number(1.0))
                .unwrap();
            assert!(integrator::<D2>(name, &mut a).is_err());
        }
        let mut a = Args::new()
            .with("solver", Value::Text("multigrid".into()))
            .unwrap();
        let e = integrator_choice("inertia-free", &mut a, 3).err().unwrap();
        assert!(
            matches!(&e, Error::Argument { key, .. } if key == "solver"),
            "{e}"
        );
    }

    #[test]
    fn every_entry_constructs_in_its_dimensions_and_only_there() {
        for (family, _, entries) in FAMILIES {
            for e in *entries {
                for dim in [2usize, 3] {
                    let mut a = sample(e, dim);
                    let ok = match (*family, dim) {
                        ("law", 2) => law::<D2>(e.name, &mut a).map(|_| ()),
                        ("law", _) => law::<D3>(e.name, &mut a).map(|_| ()),
                        ("integrator", 2) => integrator::<D2>(e.name, &mut a).map(|_| ()),
                        ("integrator", _) => integrator::<D3>(e.name, &mut a).map(|_| ()),
                        ("loading", 2) => loading::<D2>(e.name, &mut a).map(|_| ()),
                        ("loading", _) => loading::<D3>(e.name, &mut a).map(|_| ()),
                        ("specimen", _) => specimen_source(e.name, &mut a, dim).map(|_| ()),
                        (_, _) => domain(e.name, &mut a, dim).map(|_| ()),
                    };
                    assert_eq!(
                        ok.is_ok(),
                        e.dims.contains(&dim),
                        "{family} {} {dim}D: {ok:?}",
                        e.name
                    );
                    if ok.is_ok() {
                        // Every parameter was read: given, or filled in by its default.
                        let read: Vec<&str> =
                            a.resolved().iter().map(|(k, _, _)| k.as_str()).collect();
                        for p in e.params.iter().filter(|p| p.default != Default::Absent) {
                            assert!(read.contains(&p.key), "{} did not read {}", e.name, p.key);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_key_of_another_entry_is_refused_by_name() {
        let mut a = Args::new()
            .with("eta", Value::Number(1.0))
            .unwrap()
            .with("layer", Value::Number(1.0))
            .unwrap();
        let e = law::<D2>("corrected", &mut a).err().unwrap();
        assert!(
            matches!(&e, Error::Argument { key, message } if key == "layer" && message.contains("relaxed")),
            "{e}"
        );
        let mut a = Args::new().with("time_step", Value::Number(1e-3)).unwrap();
        let e = integrator_choice("inertia-free", &mut a, 2).err().unwrap();
        assert!(
            matches!(&e, Error::Argument { key, .. } if key == "time_step"),
            "{e}"
        );
        let mut a = Args::new()
            .with("time_step", Value::Number(1e-3))
            .unwrap()
            .with("strain_step", Value::Number(1e-3))
            .unwrap();
        assert!(integrator::<D2>("inertia-free", &mut a).is_err());
        // A key of another entry is named before a missing one.
        let mut a = Args::new().with("fraction", Value::Number(0.5)).unwrap();
        let e = integrator::<D2>("backward-euler", &mut a).err().unwrap();
        assert!(
            matches!(&e, Error::Argument { key, message }
                if key == "fraction" && message.contains("only explicit takes it")),
            "{e}"
        );
        let mut a = Args::new();
        let e = integrator::<D2>("backward-euler", &mut a).err().unwrap();
        assert!(
            matches!(&e, Error::Argument { key, .. } if key == "time_step"),
            "{e}"
        );
        let mut a = Args::new().with("bogus", Value::Bool(true)).unwrap();
        let e = integrator::<D2>("explicit", &mut a).err().unwrap();
        assert!(
            matches!(&e, Error::Argument { key, message } if key == "bogus" && message.contains("unknown")),
            "{e}"
        );
    }

    #[test]
    fn values_are_checked_against_their_ranges() {
        let cases: [(&str, &str, Value); 6] = [
            ("explicit", "fraction", Value::Number(1.5)),
            ("explicit", "fraction", Value::Number(f64::NAN)),
            ("backward-euler", "time_step", Value::Number(-1.0)),
            ("backward-euler", "time_step", Value::Text("1".into())),
            ("inertia-free", "strain_step", Value::Number(0.0)),
            ("inertia-free", "strain_step", Value::Number(f64::INFINITY)),
        ];
        for (name, key, v) in cases {
            let mut a = Args::new().with(key, v.clone()).unwrap();
            let e = integrator::<D2>(name, &mut a).err().unwrap();
            assert!(
                matches!(&e, Error::Argument { key: k, .. } if k == key),
                "{name} {v}: {e}"
            );
        }
        let mut a = Args::new()
            .with("eta", Value::Number(1.0))
            .unwrap()
            .with("every", Value::Integer(0))
            .unwrap();
        assert!(law::<D2>("relaxed", &mut a).is_err());
        let mut a = Args::new()
            .with("g", Value::Numbers(vec![0.0, -9.81, 0.0]))
            .unwrap();
        let e = loading::<D2>("gravity", &mut a).err().unwrap();
        assert!(
            matches!(&e, Error::Argument { key, .. } if key == "g"),
            "{e}"
        );
        let mut a = Args::new()
            .with("group", Value::Text("side".into()))
            .unwrap()
            .with("force", Value::Numbers(vec![0.0, 1.0]))
            .unwrap();
        let e = loading::<D2>("group-force", &mut a).err().unwrap();
        assert!(
            matches!(&e, Error::Argument { key, .. } if key == "group"),
            "{e}"
        );
        let mut a = Args::new();
        a.set("eta", Value::Number(1.0)).unwrap();
        assert!(a.set("eta", Value::Number(2.0)).is_err());
    }

    #[test]
    fn defaults_are_recorded_and_raw_means_one_law() {
        let mut a = Args::new().with("eta", Value::Number(2.0)).unwrap();
        law::<D2>("relaxed", &mut a).unwrap();
        assert_eq!(
            a.resolved(),
            &[
                ("eta".to_string(), "2".to_string(), false),
                ("layer".to_string(), "1".to_string(), true),
                ("every".to_string(), "10".to_string(), true),
            ]
        );
        // "raw" is the eq. 9-matched raw law wherever it is named.
        let mut a = Args::new().with("eta", Value::Number(1.0)).unwrap();
        assert_eq!(law_choice("raw", &mut a, 2).unwrap(), LawChoice::Raw);
        assert_eq!(LawChoice::Raw.name(), "raw");
        let mut a = Args::new().with("eta", Value::Number(1.0)).unwrap();
        let l = law::<D2>("raw", &mut a).unwrap();
        let direct: Box<dyn ContactLaw<D2>> = Box::new(Raw::matching_eq9(1.0).unwrap());
        assert_eq!(format!("{:?}", l.name()), format!("{:?}", direct.name()));
    }

    #[test]
    fn unknown_names_list_the_known_ones() {
        let e = law::<D2>("viscous", &mut Args::new()).err().unwrap();
        assert!(e.to_string().contains("corrected"), "{e}");
        let e = law::<D3>("local", &mut Args::new()).err().unwrap();
        assert!(e.to_string().contains("runs in 2D only"), "{e}");
    }
}
