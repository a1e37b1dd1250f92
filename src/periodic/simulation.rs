//! Time stepping in a periodic cell under a macroscopic velocity gradient, imposed or
//! stress-controlled, inertia-free or backward Euler, with optional relaxed calibration.
// Small fixed-size matrices read best with index loops.
#![allow(clippy::needless_range_loop)]

use super::calibrate::{CalibrationReport, Calibrator, CellCalibration};
use super::cell::PeriodicAssembly;
use super::homogenise::{apply_k, modes_into, DampingSystem, Homogenised};
use crate::contact::{ContactLaw, ContactRule};
use crate::counters::Counters;
use crate::damping::lever_arms;
use crate::error::{Error, Result};
use crate::integrate::{
    BackwardEuler, CellClosure, CellResult, CellScheme, CellStep, InertiaFree, Integrator,
    StepControl, StepInfo, StepSystem,
};
use crate::particles::Particles;
use crate::simulation::Simulation;
use crate::space::{
    voigt_at, voigt_get, voigt_zero, LinearMap, Space, Vector, VoigtMatrix, VoigtVector, D2,
};

/// One component of the macroscopic control.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum Macro {
    /// Imposed Voigt rate (1/s): `L_xx`, `L_yy` or the engineering shear rate `2 L_xy`.
    Rate(f64),
    /// Imposed stress (Pa m, force per length in 2D): `sigma_xx`, `sigma_yy`, `sigma_xy`.
    Stress(f64),
}

/// Macroscopic control of the cell: per Voigt component ([`Space::VOIGT_PAIRS`]: `xx`,
/// `yy`, `xy` in 2D; `xx`, `yy`, `zz`, `yz`, `xz`, `xy` in 3D) an imposed rate or an
/// imposed stress. The spin is zero (the cell does not rotate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MacroControl<S: Space = D2> {
    /// The components, in Voigt order.
    pub components: S::Voigt<Macro>,
}

impl<S: Space> MacroControl<S> {
    /// Uniaxial stress `sigma_aa = s` along the loading axis ([`Space::AXIS`]: y in 2D,
    /// z in 3D), lateral and shear stress free.
    pub fn uniaxial_stress(s: f64) -> Self {
        let mut components = S::voigt_splat(Macro::Stress(0.0));
        components.as_mut()[S::AXIS] = Macro::Stress(s);
        Self { components }
    }
    /// Oedometric (laterally confined) loading: stress `sigma_aa = s` along the loading
    /// axis, every other Voigt rate (the lateral normal rates and the shear rates) held at
    /// zero, as in a column of snow that settles without spreading.
    pub fn oedometric(s: f64) -> Self {
        let mut components = S::voigt_splat(Macro::Rate(0.0));
        components.as_mut()[S::AXIS] = Macro::Stress(s);
        Self { components }
    }
    /// Every component stress-free.
    pub fn stress_free() -> Self {
        Self {
            components: S::voigt_splat(Macro::Stress(0.0)),
        }
    }
    /// A fully imposed velocity gradient (Voigt rates, engineering shear: `L_xx, L_yy,
    /// 2 L_xy` in 2D).
    pub fn strain_rate(e: S::Voigt<f64>) -> Self {
        let mut components = S::voigt_splat(Macro::Rate(0.0));
        for (c, v) in components.as_mut().iter_mut().zip(e.as_ref()) {
            *c = Macro::Rate(*v);
        }
        Self { components }
    }
    pub(crate) fn validate(&self) -> Result<()> {
        for &c in self.components.as_ref() {
            let (Macro::Rate(v) | Macro::Stress(v)) = c;
            crate::error::finite("macroscopic control", v)?;
        }
        Ok(())
    }
}

/// The integrators of the periodic cell by name (each stands for an [`Integrator`], see
/// [`PeriodicIntegrator::into_integrator`]; [`PeriodicSimulation::with_integrator`] takes any).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PeriodicIntegrator {
    /// Creeping flow: `C u = -B e` with the control closing the three macroscopic
    /// equations; the step is `dt` (s).
    InertiaFree {
        /// Time step (s).
        dt: f64,
    },
    /// Creeping flow with the step chosen so that the largest Voigt rate moves by
    /// `increment` per step.
    InertiaFreeStrain {
        /// Strain increment per step.
        increment: f64,
    },
    /// Backward Euler on the fluctuation velocities: `(M/dt + C) u = (M/dt) u_old - B e`
    /// (the peculiar-velocity equation of a homogeneously deforming cell, neglecting the
    /// acceleration of the affine field).
    BackwardEuler {
        /// Time step (s).
        dt: f64,
    },
}

/// What one step measured (at the configuration the step started from).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize),
    serde(bound(
        serialize = "VoigtVector<S>: serde::Serialize, Homogenised<S>: serde::Serialize"
    ))
)]
pub struct PeriodicStep<S: Space = D2> {
    /// Time step taken (s).
    pub dt: f64,
    /// Voigt rates (2D: `(L_xx, L_yy, 2 L_xy)`) (1/s).
    pub rate: VoigtVector<S>,
    /// Voigt stress (2D: `(sigma_xx, sigma_yy, sigma_xy)`, Pa m; Pa in 3D), from the
    /// contact forces.
    pub stress: VoigtVector<S>,
    /// Affine and relaxed tensors of the configuration, which an inertia-free step gets
    /// from the factorisation it solves with (the relaxed tensor is what the step
    /// followed). `None` for backward Euler, whose factorisation includes the mass term:
    /// [`PeriodicSimulation::homogenise`] gives the creeping tensors at one more
    /// factorisation.
    pub tensors: Option<Homogenised<S>>,
    /// Calibration report, on steps that recalibrated.
    pub calibration: Option<CalibrationReport>,
}

impl<S: Space> PeriodicStep<S> {
    /// `sigma_aa / L_aa` along the loading axis (Pa s): the viscosity a uniaxial test
    /// measures (y in 2D, z in 3D).
    pub fn eta_meas(&self) -> f64 {
        self.stress.as_ref()[S::AXIS] / self.rate.as_ref()[S::AXIS]
    }
    /// `-L_xx / L_aa` (the first lateral axis over the loading axis).
    pub fn lateral_ratio(&self) -> f64 {
        -self.rate.as_ref()[0] / self.rate.as_ref()[S::AXIS]
    }
}

/// A periodic-cell simulation (disks by default, spheres as `PeriodicSimulation<D3>`): a
/// [`Simulation`] in [`crate::Domain::Periodic`] (the one step pipeline: geometry through
/// the images, topology, the law and the calibration, the integrator with the cell's
/// macroscopic closure, the cell's advance) that reports each step as a
/// [`PeriodicStep`] and keeps the API of the periodic cell. Any [`Integrator`]
/// (explicit, backward Euler, inertia-free) steps it.
pub struct PeriodicSimulation<S: Space = D2> {
    sim: Simulation<Particles<S>, S>,
    /// The assembly of the current state, built when asked for.
    snapshot: std::cell::OnceCell<PeriodicAssembly<S>>,
}

impl<S: Space> std::fmt::Debug for PeriodicSimulation<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PeriodicSimulation")
            .field("simulation", &self.sim)
            .finish_non_exhaustive()
    }
}

/// Builds a [`PeriodicSimulation`], in the idiom of [`crate::SimulationBuilder`]: the
/// assembly, then the law (required), the macroscopic control (default: every component
/// stress-free), the integrator (default: explicit, adaptive at half the stability
/// bound), the contact rule (default: bonded), the calibration and the worker threads.
pub struct PeriodicBuilder<S: Space = D2> {
    asm: PeriodicAssembly<S>,
    law: Option<Box<dyn ContactLaw<S>>>,
    control: MacroControl<S>,
    integrator: Option<Box<dyn Integrator<S>>>,
    rule: ContactRule,
    calibrator: Option<Box<dyn CellCalibration<S>>>,
    threads: usize,
}

impl<S: Space> std::fmt::Debug for PeriodicBuilder<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PeriodicBuilder")
            .field("particles", &self.asm.len())
            .field("law", &self.law.as_ref().map(|l| l.name()))
            .field("control", &self.control)
            .field("integrator", &self.integrator.as_ref().map(|i| i.name()))
            .field("rule", &self.rule)
            .field("calibrated", &self.calibrator.is_some())
            .field("threads", &self.threads)
            .finish()
    }
}

impl<S: Space> PeriodicBuilder<S> {
    /// The contact law (required).
    pub fn law(mut self, law: impl ContactLaw<S> + 'static) -> Self {
        self.law = Some(Box::new(law));
        self
    }
    /// The contact law, already boxed.
    pub fn law_boxed(mut self, law: Box<dyn ContactLaw<S>>) -> Self {
        self.law = Some(law);
        self
    }
    /// The macroscopic control.
    pub fn control(mut self, control: MacroControl<S>) -> Self {
        self.control = control;
        self
    }
    /// The integrator.
    pub fn integrator(mut self, integrator: impl Integrator<S> + 'static) -> Self {
        self.integrator = Some(Box::new(integrator));
        self
    }
    /// The integrator, already boxed.
    pub fn integrator_boxed(mut self, integrator: Box<dyn Integrator<S>>) -> Self {
        self.integrator = Some(integrator);
        self
    }
    /// The contact rule.
    pub fn rule(mut self, rule: ContactRule) -> Self {
        self.rule = rule;
        self
    }
    /// Relaxed calibration ([`Calibrator`] in 2D, or any [`CellCalibration`]).
    pub fn calibration(mut self, calibrator: impl CellCalibration<S> + 'static) -> Self {
        self.calibrator = Some(Box::new(calibrator));
        self
    }
    /// Worker threads (default 1; results are bitwise the same for any count).
    pub fn threads(mut self, threads: usize) -> Self {
        self.threads = threads;
        self
    }
    /// Validates everything and builds the simulation.
    ///
    /// Errors: [`Error::MissingLaw`], and those of [`PeriodicSimulation::with_integrator`],
    /// [`PeriodicSimulation::with_rule`] and [`PeriodicSimulation::with_threads`].
    pub fn build(self) -> Result<PeriodicSimulation<S>> {
        let law = self.law.ok_or(Error::MissingLaw)?;
        let mut b = Simulation::periodic(self.asm)
            .law_boxed(law)
            .control(self.control)
            .rule(self.rule)
            .threads(self.threads);
        if let Some(i) = self.integrator {
            b = b.integrator_boxed(i);
        }
        if let Some(c) = self.calibrator {
            b = b.calibration_boxed(c);
        }
        Ok(PeriodicSimulation::wrap(b.build()?))
    }
}

impl PeriodicIntegrator {
    /// The [`Integrator`] this stands for: [`InertiaFree`] with a fixed step or a strain
    /// increment (the largest Voigt rate), or [`BackwardEuler`].
    ///
    /// Errors: a step or increment that is not finite and positive.
    pub fn into_integrator<S: Space>(self) -> Result<Box<dyn Integrator<S>>> {
        Ok(match self {
            PeriodicIntegrator::InertiaFree { dt } => {
                Box::new(InertiaFree::new(StepControl::Time(dt))?)
            }
            PeriodicIntegrator::InertiaFreeStrain { increment } => {
                Box::new(InertiaFree::new(StepControl::Strain(increment))?)
            }
            PeriodicIntegrator::BackwardEuler { dt } => Box::new(BackwardEuler::new(dt)?),
        })
    }
}

impl<S: Space> PeriodicSimulation<S> {
    /// Starts a builder over `asm` ([`PeriodicBuilder`]).
    pub fn builder(asm: PeriodicAssembly<S>) -> PeriodicBuilder<S> {
        PeriodicBuilder {
            asm,
            law: None,
            control: MacroControl::stress_free(),
            integrator: None,
            rule: ContactRule::bonded(),
            calibrator: None,
            threads: 1,
        }
    }

    fn wrap(sim: Simulation<Particles<S>, S>) -> Self {
        Self {
            sim,
            snapshot: std::cell::OnceCell::new(),
        }
    }

    /// A simulation of `asm` under `law` and `control`. Tangential dashpots
    /// (`eta_t = beta eta_hat`) come from the law's
    /// [`ContactLaw::tangential_ratio`] and are off unless the law declares them.
    ///
    /// Errors: invalid control or integrator parameters, an empty contact set, or the
    /// law's own errors on the initial state.
    pub fn new(
        asm: PeriodicAssembly<S>,
        law: Box<dyn ContactLaw<S>>,
        control: MacroControl<S>,
        integrator: PeriodicIntegrator,
    ) -> Result<Self> {
        control.validate()?;
        let integrator = integrator.into_integrator()?;
        Self::with_integrator(asm, law, control, integrator)
    }

    /// [`Self::new`] with any [`Integrator`]: [`crate::integrate::Explicit`],
    /// [`BackwardEuler`] or [`InertiaFree`] (its step control: `Time(dt)`, or
    /// `Strain(increment)` of the largest Voigt rate; adaptive control is for bounded
    /// specimens).
    ///
    /// Errors: as [`Self::new`].
    pub fn with_integrator(
        asm: PeriodicAssembly<S>,
        law: Box<dyn ContactLaw<S>>,
        control: MacroControl<S>,
        integrator: Box<dyn Integrator<S>>,
    ) -> Result<Self> {
        Self::builder(asm)
            .law_boxed(law)
            .control(control)
            .integrator_boxed(integrator)
            .build()
    }

    /// Sets the contact rule (default: bonded, nothing forms or breaks).
    ///
    /// Errors: an invalid rule ([`ContactRule::validate`]).
    pub fn with_rule(mut self, rule: ContactRule) -> Result<Self> {
        self.sim.set_cell_rule(rule)?;
        Ok(self)
    }

    /// Enables relaxed calibration ([`Calibrator`] in 2D, or any [`CellCalibration`]).
    pub fn with_calibration(mut self, calibrator: impl CellCalibration<S> + 'static) -> Self {
        self.sim.set_cell_calibration(Box::new(calibrator));
        self
    }

    /// Lends the integrator a pool of `threads` worker threads (1: none); results are
    /// bitwise the same for any count.
    ///
    /// Errors: [`Error::InvalidCount`] for 0, [`Error::ThreadPool`] when the pool cannot
    /// start.
    pub fn with_threads(mut self, threads: usize) -> Result<Self> {
        self.sim.set_threads(threads)?;
        Ok(self)
    }

    /// The simulation this cell runs in.
    pub fn simulation(&self) -> &Simulation<Particles<S>, S> {
        &self.sim
    }

    /// The complete state as checkpoint bytes ([`Simulation::checkpoint_bytes`]: the cell,
    /// its calibration and the integrator included).
    ///
    /// Errors: those of [`Simulation::checkpoint_bytes`].
    pub fn checkpoint_bytes(&mut self) -> Result<Vec<u8>> {
        self.sim.checkpoint_bytes()
    }
    /// Writes [`Self::checkpoint_bytes`] to `path` atomically ([`Simulation::checkpoint`]).
    ///
    /// Errors: those of [`Simulation::checkpoint`].
    pub fn checkpoint(&mut self, path: impl AsRef<std::path::Path>) -> Result<()> {
        self.sim.checkpoint(path)
    }
    /// Continues from a checkpoint of a cell built the same way; the steps that follow
    /// are bit-identical to the uninterrupted run's ([`Simulation::restore_bytes`]).
    ///
    /// Errors: those of [`Simulation::restore_bytes`].
    pub fn restore_bytes(&mut self, bytes: &[u8]) -> Result<()> {
        self.snapshot.take();
        self.sim.restore_bytes(bytes)
    }
    /// [`Self::restore_bytes`] of a checkpoint file.
    ///
    /// Errors: [`Error::Io`], and those of [`Self::restore_bytes`].
    pub fn restore(&mut self, path: impl AsRef<std::path::Path>) -> Result<()> {
        self.snapshot.take();
        self.sim.restore(path)
    }
    /// The simulation, owned (to step and observe it as any other).
    pub fn into_simulation(self) -> Simulation<Particles<S>, S> {
        self.sim
    }

    /// The assembly: cell, fractional coordinates, fluctuation velocities, contacts with
    /// their image shifts (of the current state).
    pub fn assembly(&self) -> &PeriodicAssembly<S> {
        self.snapshot.get_or_init(|| {
            self.sim
                .periodic_assembly()
                .expect("a periodic simulation runs in a periodic cell")
        })
    }
    /// Time (s).
    pub fn time(&self) -> f64 {
        self.sim.time()
    }
    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.sim.counters().steps
    }
    /// Work counters (steps, law evaluations, psi estimates, contacts formed and broken).
    pub fn counters(&self) -> &Counters {
        self.sim.counters()
    }
    /// The integrator's name.
    pub fn integrator_name(&self) -> &'static str {
        self.sim.integrator_name()
    }
    /// Deformation gradient of the cell since the start, `F = h h0^-1`.
    pub fn deformation(&self) -> S::CellMatrix {
        self.sim
            .deformation()
            .expect("a periodic simulation runs in a periodic cell")
    }
    /// Engineering strain along the loading axis, `F_aa - 1` (y in 2D, z in 3D).
    pub fn strain_axial(&self) -> f64 {
        self.deformation().entry(S::AXIS, S::AXIS) - 1.0
    }
    /// Tangential ratio in force (law's or calibrated).
    pub fn beta(&self) -> f64 {
        self.sim.tangential_ratio()
    }
    /// Particle spins (rad/s), present with tangential dashpots (objective: they act on
    /// the contact point's relative velocity, `crate::damping` module docs).
    pub fn spins(&self) -> Option<&[S::Spin]> {
        self.sim.spins()
    }
    /// The calibration, if any.
    pub fn calibration(&self) -> Option<&dyn CellCalibration<S>> {
        self.sim.calibration()
    }
    /// The dashpot coefficients in use (N s/m per unit thickness), after calibration.
    pub fn coefficients(&self) -> &[f64] {
        self.sim.contacts().eta_hat()
    }

    /// The relaxed and affine tensors of the current configuration with the current
    /// coefficients (one factorisation, `VOIGT` solves).
    pub fn homogenise(&mut self) -> Result<Homogenised<S>> {
        self.snapshot.take();
        self.sim.homogenise()
    }

    /// Advances one step of the pipeline ([`Simulation::step`] in a periodic cell):
    /// geometry through the images, contact topology, the law (and the calibration), then
    /// the integrator's step with the cell's macroscopic closure, then the cell
    /// `h <- (I + dt L) h` and the fractional positions `s <- s + dt h^-1 u`.
    ///
    /// Errors: the law's errors, a singular macroscopic system (e.g. stress control on a
    /// cell that cannot resist it), non-finite results.
    pub fn step(&mut self) -> Result<PeriodicStep<S>> {
        self.snapshot.take();
        let info = self.sim.step()?;
        let (tensors, calibration) = self.sim.take_cell_report();
        let r = self
            .sim
            .last_cell_step()
            .expect("a periodic simulation runs in a periodic cell");
        Ok(PeriodicStep {
            dt: info.dt,
            rate: r.rate,
            stress: r.stress,
            tensors,
            calibration,
        })
    }
}

/// The cell's part of one step, handed to the integrator as the domain's macroscopic
/// closure ([`CellClosure`]): the branches through the images, the area, the control,
/// where the result goes, and the damping system of the implicit steps.
#[derive(Debug)]
pub(crate) struct CellStepData<'a, S: Space = D2> {
    /// Branch vectors of the contacts through their images, `h (s_j + k - s_i)` (m).
    pub branches: &'a [S::Vector],
    /// Cell area (m^2; volume in 3D).
    pub area: f64,
    /// Per Voigt component an imposed rate or an imposed stress.
    pub control: &'a MacroControl<S>,
    /// What the step found.
    pub result: &'a mut CellResult<S>,
    /// The implicit steps' damping system (pattern and factorisation kept).
    pub system: &'a mut DampingSystem<S>,
}

impl<S: Space> CellClosure<S> for CellStepData<'_, S> {
    fn step(&mut self, sys: StepSystem<'_, S>, scheme: CellScheme) -> Result<StepInfo> {
        match scheme {
            CellScheme::Explicit(step) => explicit_cell_step(self, sys, step),
            CellScheme::Implicit { mass_over_dt, step } => {
                implicit_cell_step(self, sys, mass_over_dt, step)
            }
        }
    }
}

/// A Voigt vector from the leading `VOIGT` entries of `v`.
fn to_voigt<S: Space>(v: &[f64; 6]) -> VoigtVector<S> {
    let mut out = S::voigt_splat(0.0);
    out.as_mut().copy_from_slice(&v[..S::VOIGT]);
    out
}

/// The step `step` chooses for the Voigt rates `e`: fixed, or the largest rate
/// (`|L_aa|`, `|L_ab|`) moving by the increment.
fn cell_dt<S: Space>(step: CellStep, e: &[f64; 6]) -> Result<f64> {
    match step {
        CellStep::Fixed(dt) => Ok(dt),
        CellStep::Strain(increment) => {
            let rate = |(k, &(i, j)): (usize, &(usize, usize))| {
                if i == j {
                    e[k].abs()
                } else {
                    0.5 * e[k].abs()
                }
            };
            let mut it = S::VOIGT_PAIRS.iter().enumerate().map(rate);
            let first = it.next().unwrap_or(0.0);
            let emax = it.fold(first, f64::max);
            if !(emax > 0.0 && emax.is_finite()) {
                return Err(Error::NonPositive {
                    what: "macroscopic rate (strain-controlled step)",
                    value: emax,
                });
            }
            Ok(increment / emax)
        }
    }
}

/// The implicit step of a periodic cell (inertia-free for `mass_over_dt == 0`, backward
/// Euler otherwise): assemble and factorise `C` (+ `M / dt`), `B`, `D` on the one damping
/// layer, solve the affine modes (`X = C^-1 B`, the Schur complement `S = D - B^T X`)
/// and the inertial response `y`, close the macroscopic equations `A sigma = S e + B^T y`
/// for the stress-controlled components, then `u = y - X e` (and the spins with it).
/// Writes `u` into `sys.v`, the spins into `sys.spins`, the rates, stress and (inertia
/// free) tensors into the cell result; `x` is not moved.
fn implicit_cell_step<S: Space>(
    cell: &mut CellStepData<'_, S>,
    mut sys: StepSystem<'_, S>,
    mass_over_dt: f64,
    step: CellStep,
) -> Result<StepInfo> {
    let system = &mut *cell.system;
    let n = sys.v.len();
    let (dim, sd, nv) = (S::DIM, <S::Spin as Vector>::DIM, S::VOIGT);
    let beta = sys.spins.as_ref().map_or(0.0, |s| s.beta);
    let parts = super::homogenise::Parts {
        contacts: sys.contacts,
        branches: cell.branches,
        radii: sys.radii,
        masses: sys.masses,
    };
    let eta = sys.contacts.eta_hat();
    system.assemble_factor_parts(&parts, eta, beta, mass_over_dt)?;
    let s_bare = system.relax()?;
    let nd = system.unknowns();
    let spins = system.has_spins();
    // Backward Euler: the inertial right-hand side and its response y = C'^-1 g.
    let mut y = vec![0.0; nd];
    let mut bty = [0.0; 6];
    if mass_over_dt > 0.0 {
        for (p, (u, m)) in sys.v.iter().zip(sys.masses).enumerate() {
            for a in 0..dim {
                y[dim * p + a] = mass_over_dt * m * u.get(a);
            }
        }
        if let (true, Some(sp)) = (spins, sys.spins.as_ref()) {
            for p in 0..n {
                for q in 0..sd {
                    y[dim * n + sd * p + q] = mass_over_dt * sp.inertia[p] * sp.omega[p].get(q);
                }
            }
        }
        system.solve_in_place(&mut y, 1)?;
        for (a, v) in bty.iter_mut().take(nv).enumerate() {
            *v = system.b[a * nd..(a + 1) * nd]
                .iter()
                .zip(&y)
                .map(|(p, q)| p * q)
                .sum();
        }
    }
    // A sigma = S e + B^T y, with the controlled components closing the system.
    let area = cell.area;
    let e = close_macro(cell.control, area, &s_bare, &bty)?;
    // u = y - X e.
    let mut u = vec![S::Vector::ZERO; n];
    for (p, up) in u.iter_mut().enumerate() {
        let mut v = S::Vector::from_fn(|a| y[dim * p + a]);
        for (k, ek) in e.iter().take(nv).enumerate() {
            for a in 0..dim {
                v.set(a, v.get(a) - system.x[k * nd + dim * p + a] * ek);
            }
        }
        *up = v;
    }
    let mut omega = vec![];
    if spins {
        omega = (0..n)
            .map(|p| {
                let mut w = <S::Spin as Vector>::from_fn(|q| y[dim * n + sd * p + q]);
                for (k, ek) in e.iter().take(nv).enumerate() {
                    for q in 0..sd {
                        w.set(q, w.get(q) - system.x[k * nd + dim * n + sd * p + q] * ek);
                    }
                }
                w
            })
            .collect();
    }
    let sig = cell_stress(&sys, cell.branches, &u, &omega, beta, &e, area);
    let tensors =
        (mass_over_dt == 0.0).then(|| Homogenised::<S>::from_voigt(system.d, s_bare, area));
    let dt = cell_dt::<S>(step, &e)?;
    if !(e.iter().all(|v| v.is_finite())
        && u.iter().all(|v| v.is_finite())
        && omega.iter().all(|w| w.is_finite()))
    {
        return Err(Error::NonFiniteState {
            what: "velocity",
            index: 0,
            step: 0,
        });
    }
    sys.v.copy_from_slice(&u);
    if let Some(sp) = sys.spins.as_mut() {
        if spins {
            sp.omega.copy_from_slice(&omega);
        }
        for (a, w) in sp.angle.iter_mut().zip(sp.omega.iter()) {
            *a += *w * dt;
        }
    }
    cell.result.rate = to_voigt::<S>(&e);
    cell.result.stress = sig;
    cell.result.tensors = tensors;
    Ok(StepInfo {
        dt,
        stable_dt: f64::INFINITY,
        reaction: [0.0; 3],
        reaction_x: [0.0; 3],
        regularisation_power: 0.0,
        reaction_y: [0.0; 3],
        displacement_limited: false,
    })
}

/// The macroscopic rates `e` (leading `VOIGT` entries) that close `A sigma = S e + b` for
/// the stress-controlled components of `control` (the others imposed).
fn close_macro<S: Space>(
    control: &MacroControl<S>,
    area: f64,
    s_bare: &VoigtMatrix<S>,
    b: &[f64; 6],
) -> Result<[f64; 6]> {
    let mut e = [0.0; 6];
    let mut unknown = vec![];
    for (k, c) in control.components.as_ref().iter().enumerate() {
        match *c {
            Macro::Rate(v) => e[k] = v,
            Macro::Stress(_) => unknown.push(k),
        }
    }
    if !unknown.is_empty() {
        let m = unknown.len();
        let mut a = [[0.0; 6]; 6];
        let mut rhs = [0.0; 6];
        for (r, &k) in unknown.iter().enumerate() {
            let Macro::Stress(sig) = control.components.as_ref()[k] else {
                unreachable!()
            };
            rhs[r] = area * sig - b[k];
            for (q, ek) in e.iter().take(S::VOIGT).enumerate() {
                if !unknown.contains(&q) {
                    rhs[r] -= voigt_get::<S>(s_bare, k, q) * ek;
                }
            }
            for (cidx, &q) in unknown.iter().enumerate() {
                a[r][cidx] = voigt_get::<S>(s_bare, k, q);
            }
        }
        let sol = crate::tensor::solve_small(a, rhs, m).ok_or(Error::Singular {
            system: "relaxed cell under the imposed stress",
        })?;
        for (r, &k) in unknown.iter().enumerate() {
            e[k] = sol[r];
        }
    }
    Ok(e)
}

/// Voigt stress from the contact forces (Love-Weber) with fluctuation velocities `u`,
/// spins `omega` (empty without), rates `e`.
fn cell_stress<S: Space>(
    sys: &StepSystem<'_, S>,
    branches: &[S::Vector],
    u: &[S::Vector],
    omega: &[S::Spin],
    beta: f64,
    e: &[f64; 6],
    area: f64,
) -> VoigtVector<S> {
    let c = sys.contacts;
    let lmat = S::rate_matrix(&e[..S::VOIGT]);
    let mut sig = [0.0; 6];
    for k in 0..c.len() {
        let (i, j) = (c.i[k] as usize, c.j[k] as usize);
        let r = branches[k];
        let dv = u[j] - u[i] + lmat.apply(r);
        let nrm = c.normal[k];
        let en = c.eta_hat()[k];
        let f = if omega.is_empty() {
            apply_k(nrm, en, beta * en, dv)
        } else {
            let l = lever_arms(c.length[k], sys.radii[i], sys.radii[j]);
            S::dashpot(nrm, en, beta * en, l, dv, [omega[i], omega[j]]).force
        };
        // Symmetric part of f r^T, Voigt.
        for (a, &(p, q)) in S::VOIGT_PAIRS.iter().enumerate() {
            if p == q {
                sig[a] += f.get(p) * r.get(p);
            } else {
                sig[a] += 0.5 * (f.get(p) * r.get(q) + f.get(q) * r.get(p));
            }
        }
    }
    to_voigt::<S>(&sig.map(|v| v / area))
}

/// Symplectic Euler in a periodic cell: the stress-controlled rates close the macroscopic
/// equations on the instantaneous stress, `A sigma = A sigma(u, omega; e = 0) + D e`
/// (`D` the affine Voigt matrix times the area), then the dashpot forces and torques at
/// `u_j - u_i + L r` advance the fluctuation velocities and spins; `x` is not moved. The
/// step is `step` of the explicit stability bound (docs/theory.md), as in bounded
/// specimens.
#[inline(never)]
fn explicit_cell_step<S: Space>(
    cell: &mut CellStepData<'_, S>,
    mut sys: StepSystem<'_, S>,
    step: crate::integrate::StepSize,
) -> Result<StepInfo> {
    let n = sys.v.len();
    let c = sys.contacts;
    let nv = S::VOIGT;
    let beta = sys.spins.as_ref().map_or(0.0, |s| s.beta);
    let omega: Vec<S::Spin> = sys.spins.as_ref().map_or(vec![], |s| s.omega.to_vec());
    let area = cell.area;
    // D and the stress at e = 0.
    let mut d = voigt_zero::<S>();
    let mut g = [S::Vector::ZERO; 6];
    let mut kg = [S::Vector::ZERO; 6];
    for k in 0..c.len() {
        let nrm = c.normal[k];
        let en = c.eta_hat()[k];
        modes_into::<S>(cell.branches[k], &mut g);
        for m in 0..nv {
            kg[m] = apply_k(nrm, en, beta * en, g[m]);
        }
        for a in 0..nv {
            for b in 0..nv {
                *voigt_at::<S>(&mut d, a, b) += g[a].dot(kg[b]);
            }
        }
    }
    let s0 = cell_stress(&sys, cell.branches, sys.v, &omega, beta, &[0.0; 6], area);
    let mut s0a = [0.0; 6];
    for (a, v) in s0.as_ref().iter().enumerate() {
        s0a[a] = v * area;
    }
    let e = close_macro(cell.control, area, &d, &s0a)?;
    let lmat = S::rate_matrix(&e[..nv]);
    let mut f = vec![S::Vector::ZERO; n];
    let mut torque = vec![<S::Spin as Vector>::ZERO; n];
    let mut load = vec![0.0; n];
    let mut load_rot = vec![0.0; n];
    for k in 0..c.len() {
        let (i, j) = (c.i[k] as usize, c.j[k] as usize);
        let nrm = c.normal[k];
        let en = c.eta_hat()[k];
        let et = beta * en;
        let dv = sys.v[j] - sys.v[i] + lmat.apply(cell.branches[k]);
        let fc = if omega.is_empty() {
            apply_k(nrm, en, et, dv)
        } else {
            let l = lever_arms(c.length[k], sys.radii[i], sys.radii[j]);
            let d = S::dashpot(nrm, en, et, l, dv, [omega[i], omega[j]]);
            torque[i] += d.torque[0];
            torque[j] += d.torque[1];
            load_rot[i] += 2.0 * et * l[0] * l[0];
            load_rot[j] += 2.0 * et * l[1] * l[1];
            d.force
        };
        if i != j {
            f[i] += fc;
            f[j] -= fc;
        }
        let lt = en.max(2.0 * et);
        load[i] += lt;
        load[j] += lt;
    }
    let mut bound = f64::INFINITY;
    let inertia = sys.spins.as_ref().map(|s| s.inertia);
    for i in 0..n {
        if load[i] > 0.0 {
            bound = bound.min(sys.masses[i] / load[i]);
        }
        if let (true, Some(inr)) = (load_rot[i] > 0.0, inertia) {
            bound = bound.min(inr[i] / load_rot[i]);
        }
    }
    let dt = step.dt(bound)?;
    let sig = cell_stress(&sys, cell.branches, sys.v, &omega, beta, &e, area);
    for i in 0..n {
        sys.v[i] += f[i] * (dt / sys.masses[i]);
    }
    if let Some(sp) = sys.spins.as_mut() {
        for i in 0..n {
            sp.omega[i] += torque[i] * (dt / sp.inertia[i]);
            sp.angle[i] += sp.omega[i] * dt;
        }
    }
    if !(e.iter().all(|v| v.is_finite()) && sys.v.iter().all(|v| v.is_finite())) {
        return Err(Error::NonFiniteState {
            what: "velocity",
            index: 0,
            step: 0,
        });
    }
    cell.result.rate = to_voigt::<S>(&e);
    cell.result.stress = sig;
    cell.result.tensors = None;
    Ok(StepInfo {
        dt,
        stable_dt: bound,
        reaction: [0.0; 3],
        reaction_x: [0.0; 3],
        regularisation_power: 0.0,
        reaction_y: [0.0; 3],
        displacement_limited: false,
    })
}

impl PeriodicSimulation<D2> {
    /// Engineering strain along y, `F_yy - 1` ([`Self::strain_axial`] of disks).
    pub fn strain_yy(&self) -> f64 {
        self.strain_axial()
    }
    /// The [`Calibrator`], if the cell calibrates with one.
    pub fn calibrator(&self) -> Option<&Calibrator> {
        self.sim
            .calibration()
            .and_then(|c| c.as_any().downcast_ref::<Calibrator>())
    }
}

/// serde (feature `serde`): a control as its Voigt components (`[{ stress = 0.0 },
/// { rate = 1e-3 }, ...]`, `VOIGT` of them); deserialising checks their count and values.
#[cfg(feature = "serde")]
mod serde_impl {
    use super::*;
    use crate::serde_support::de;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    type R<T, E> = std::result::Result<T, E>;

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct ControlFields {
        components: Vec<Macro>,
    }
    impl<S: Space> Serialize for MacroControl<S> {
        fn serialize<Z: Serializer>(&self, s: Z) -> R<Z::Ok, Z::Error> {
            ControlFields {
                components: self.components.as_ref().to_vec(),
            }
            .serialize(s)
        }
    }
    impl<'de, S: Space> Deserialize<'de> for MacroControl<S> {
        fn deserialize<D: Deserializer<'de>>(d: D) -> R<Self, D::Error> {
            let f = ControlFields::deserialize(d)?;
            if f.components.len() != S::VOIGT {
                return Err(de(Error::LengthMismatch {
                    what: "macroscopic control components",
                    got: f.components.len(),
                    expected: S::VOIGT,
                }));
            }
            let mut components = S::voigt_splat(Macro::Stress(0.0));
            components.as_mut().copy_from_slice(&f.components);
            let c = Self { components };
            c.validate().map_err(de)?;
            Ok(c)
        }
    }
}
