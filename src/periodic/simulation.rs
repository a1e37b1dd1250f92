//! Time stepping in a periodic cell under a macroscopic velocity gradient, imposed or
//! stress-controlled, inertia-free or backward Euler, with optional relaxed calibration.

use super::calibrate::{CalibrationReport, Calibrator, CellCalibration};
use super::cell::PeriodicAssembly;
use super::closure::MacroControl;
use super::homogenise::Homogenised;
use crate::contact::{ContactLaw, ContactRule};
use crate::counters::Counters;
use crate::error::{Error, Result};
use crate::integrate::{BackwardEuler, InertiaFree, Integrator, StepControl};
use crate::particles::Particles;
use crate::simulation::{Simulation, SimulationBuilder};
use crate::space::{LinearMap, Space, VoigtVector, D2};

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

impl<S: Space> SimulationBuilder<Particles<S>, S> {
    /// Validates everything and builds the simulation as a [`PeriodicSimulation`] (the
    /// builder of [`PeriodicSimulation::builder`] or [`Simulation::periodic`]).
    ///
    /// Errors: those of [`SimulationBuilder::build`]; [`Error::UnsupportedEffect`] when
    /// the domain is not a periodic cell.
    pub fn build_periodic(self) -> Result<PeriodicSimulation<S>> {
        let sim = self.build()?;
        if sim.cell().is_none() {
            return Err(Error::UnsupportedEffect {
                effect: "a periodic-cell view",
                engine: "a simulation whose domain is not a periodic cell",
                hint: "start from Simulation::periodic(assembly) or PeriodicSimulation::builder",
            });
        }
        Ok(PeriodicSimulation::wrap(sim))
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
    /// Starts the one [`SimulationBuilder`] over `asm` ([`Simulation::periodic`]) with a
    /// cell's defaults: bonded contacts (`ContactRule::bonded`), every component
    /// stress-free, the explicit step at half its bound; finish with
    /// [`SimulationBuilder::build_periodic`].
    pub fn builder(asm: PeriodicAssembly<S>) -> SimulationBuilder<Particles<S>, S> {
        Simulation::periodic(asm)
            .rule(ContactRule::bonded())
            .control(MacroControl::stress_free())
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
            .build_periodic()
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
