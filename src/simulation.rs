//! `Simulation<T>`: the step pipeline over a particle storage `T`.
//!
//! One step, as data flows (each optional stage runs only when the scene declared
//! something that needs it; [`Counters`] record which ran):
//!
//! 1. contact geometry (normals, lengths) from the positions: always;
//! 2. contacts break: only if the [`ContactRule`] has a break ratio;
//! 3. contacts form: only if the rule forms contacts on touch (Verlet-skin neighbour
//!    search, rebuilt only when a particle moved half the skin);
//! 4. assembly state: the `psi` estimate and `gamma`, only if the law's [`Needs`] say so;
//! 5. dashpot coefficients: the [`ContactLaw`]'s batch call;
//! 6. external loads: only the [`Loading`]s declared;
//! 7. velocities and positions: the [`Integrator`].
//!
//! Observers ([`Simulation::observe`]) run only when called.

use crate::contact::{
    break_contacts_images, AssemblyState, ContactLaw, ContactList, ContactRule, Needs,
    NeighbourSearch, Periods,
};
use crate::counters::Counters;
use crate::domain::Domain;
use crate::error::{Error, Result};
use crate::fabric::{love_weber_iter, love_weber_tangential_iter, ContactSample, DensityEstimate};
use crate::integrate::{Explicit, Integrator, SpinSystem, StepInfo, StepSystem};
use crate::loading::{GroupMotion, GroupMotions, LoadContext, Loading};
use crate::measure::{affine_fit, platen_height, Extent, Observation};
use crate::particles::{check_separation, validate_storage, Group, ParticleStorage, Particles};
use crate::periodic::domain::CellState;
use crate::periodic::{
    CalibrationReport, CellCalibration, Homogenised, MacroControl, PeriodicAssembly,
};
use crate::space::{LinearMap, Matrix, Space, Vector, D2};
use std::sync::Arc;

/// Builds a [`Simulation`]: particles, domain, contact rule, law, integrator, loadings
/// (bounded domains) or the macroscopic control and calibration (a periodic cell).
pub struct SimulationBuilder<T: ParticleStorage<S>, S: Space = D2> {
    particles: T,
    rule: ContactRule,
    law: Option<Box<dyn ContactLaw<S>>>,
    integrator: Option<Box<dyn Integrator<S>>>,
    loadings: Vec<Box<dyn Loading<S>>>,
    contacts: Option<ContactList<S>>,
    threads: usize,
    domain: Domain<S>,
    control: Option<MacroControl<S>>,
    calibration: Option<Box<dyn CellCalibration<S>>>,
    /// A periodic assembly's own fractional coordinates ([`Simulation::periodic`]).
    fractional: Option<Vec<S::Vector>>,
}

impl<S: Space, T: ParticleStorage<S>> SimulationBuilder<T, S> {
    /// The domain (default [`Domain::Bounded`]). In [`Domain::PeriodicX`] the builder
    /// wraps the positions into `[0, W)`, gives given contacts the image of their nearest
    /// pair (minimum image) and detects the default contacts through the images; the
    /// period must exceed twice the search distance `2 (2 a_max + skin)`
    /// ([`Error::CellTooNarrow`]). In [`Domain::Periodic`] it wraps the positions into the
    /// cell, gives given contacts their minimum image and detects the default contacts
    /// through the images (the cell at least three contact distances wide); the
    /// velocities are the fluctuations, and loadings are refused (the control imposes the
    /// cell's rates and stresses).
    pub fn domain(mut self, domain: Domain<S>) -> Self {
        self.domain = domain;
        self
    }
    /// The macroscopic control of a periodic cell (default: every component stress-free);
    /// refused in another domain ([`Error::UnsupportedEffect`]).
    pub fn control(mut self, control: MacroControl<S>) -> Self {
        self.control = Some(control);
        self
    }
    /// The relaxed calibration of a periodic cell ([`crate::periodic::Calibrator`] in
    /// 2D); refused in another domain ([`Error::UnsupportedEffect`]).
    pub fn calibration(mut self, calibration: impl CellCalibration<S> + 'static) -> Self {
        self.calibration = Some(Box::new(calibration));
        self
    }
    /// [`Self::calibration`], already boxed.
    pub fn calibration_boxed(mut self, calibration: Box<dyn CellCalibration<S>>) -> Self {
        self.calibration = Some(calibration);
        self
    }
    /// Worker threads (default 1). Results are bitwise identical for any count; 0 is
    /// refused by [`Self::build`] ([`Error::InvalidCount`]).
    pub fn threads(mut self, threads: usize) -> Self {
        self.threads = threads;
        self
    }
    /// The contact rule (default: [`ContactRule::default`], bonds never break, new
    /// contacts on touch).
    pub fn rule(mut self, rule: ContactRule) -> Self {
        self.rule = rule;
        self
    }
    /// The contact law (required).
    pub fn law(mut self, law: impl ContactLaw<S> + 'static) -> Self {
        self.law = Some(Box::new(law));
        self
    }
    /// The contact law, already boxed (to choose a law at run time).
    pub fn law_boxed(mut self, law: Box<dyn ContactLaw<S>>) -> Self {
        self.law = Some(law);
        self
    }
    /// The integrator (default: explicit, adaptive at half the stability bound).
    pub fn integrator(mut self, integrator: impl Integrator<S> + 'static) -> Self {
        self.integrator = Some(Box::new(integrator));
        self
    }
    /// The integrator, already boxed.
    pub fn integrator_boxed(mut self, integrator: Box<dyn Integrator<S>>) -> Self {
        self.integrator = Some(integrator);
        self
    }
    /// Adds a loading.
    pub fn loading(mut self, loading: impl Loading<S> + 'static) -> Self {
        self.loadings.push(Box::new(loading));
        self
    }
    /// Adds a loading, already boxed (to choose loadings at run time).
    pub fn loading_boxed(mut self, loading: Box<dyn Loading<S>>) -> Self {
        self.loadings.push(loading);
        self
    }
    /// Initial contacts (default: every touching pair, `|r| <= a_i + a_j`).
    pub fn contacts(mut self, contacts: ContactList<S>) -> Self {
        self.contacts = Some(contacts);
        self
    }

    /// The periodic cell's state, in [`Domain::Periodic`]: the fractional coordinates
    /// (wrapped) and the positions rewritten as `h s`. Refuses a control, a calibration
    /// or loadings elsewhere or there.
    fn cell_state(
        domain: Domain<S>,
        control: Option<MacroControl<S>>,
        calibration: Option<Box<dyn CellCalibration<S>>>,
        loadings: usize,
        fractional: Option<Vec<S::Vector>>,
        particles: &mut T,
    ) -> Result<Option<CellState<S>>> {
        let Some(c) = domain.cell() else {
            let what = if control.is_some() {
                Some("a macroscopic control")
            } else if calibration.is_some() {
                Some("a relaxed calibration")
            } else {
                None
            };
            return match what {
                Some(effect) => Err(Error::UnsupportedEffect {
                    effect,
                    engine: "a domain that is not a periodic cell",
                    hint: "declare Domain::Periodic(cell) for a cell under macroscopic control",
                }),
                None => Ok(None),
            };
        };
        if loadings > 0 {
            return Err(Error::UnsupportedEffect {
                effect: "loadings",
                engine: "a periodic cell",
                hint: "the cell's MacroControl imposes its rates and stresses",
            });
        }
        let s = match fractional {
            Some(s) => s,
            None => CellState::<S>::fractional_of(&c.h, particles.positions()),
        };
        let control = control.unwrap_or_else(MacroControl::stress_free);
        control.validate()?;
        let mut state = CellState::new(c, s, control);
        state.calibration = calibration;
        state.positions_into(particles.split_mut().x);
        Ok(Some(state))
    }

    /// Validates everything and builds the simulation.
    pub fn build(mut self) -> Result<Simulation<T, S>> {
        let mut particles = self.particles;
        if self.threads == 0 {
            return Err(Error::InvalidCount {
                what: "worker threads",
                value: 0,
                requirement: ">= 1",
            });
        }
        validate_storage(&particles)?;
        check_separation(&particles, crate::particles::COINCIDENT_FRACTION)?;
        self.rule.validate()?;
        let n = particles.len();
        if n == 0 {
            return Err(Error::Empty { what: "particles" });
        }
        let mean_radius = particles.radii().iter().sum::<f64>() / n as f64;
        let mut cell = Self::cell_state(
            self.domain,
            self.control.take(),
            self.calibration.take(),
            self.loadings.len(),
            self.fractional.take(),
            &mut particles,
        )?;
        let period = self.domain.lateral_periods()?;
        if let Some(p) = period {
            let rmax = particles.radii().iter().cloned().fold(0.0, f64::max);
            let cut = 2.0 * rmax + self.rule.skin * mean_radius;
            for w in p.0.into_iter().flatten() {
                if w <= 2.0 * cut {
                    return Err(Error::CellTooNarrow { width: w, cut });
                }
            }
            for x in particles.split_mut().x.iter_mut() {
                wrap_into::<S>(x, p);
            }
        }
        let mut contacts = match (self.contacts, cell.as_ref()) {
            (Some(mut c), None) => {
                c.check_indices(n)?;
                if let Some(p) = period {
                    c.set_periods(particles.positions(), p);
                }
                c
            }
            (Some(mut c), Some(cell)) => {
                c.check_indices(n)?;
                if c.periodic != crate::contact::Periodicity::Cell {
                    c.set_cell_minimum_image(&cell.s);
                }
                c
            }
            (None, None) => match period {
                None => ContactList::<S>::detect(particles.positions(), particles.radii())?,
                Some(p) => detect_periodic::<S>(particles.positions(), particles.radii(), p),
            },
            (None, Some(cell)) => cell.detect(particles.radii())?,
        };
        match cell.as_mut() {
            None => contacts.update_geometry(particles.positions())?,
            Some(cell) => {
                cell.geometry(&mut contacts)?;
                if contacts.is_empty() {
                    return Err(Error::Empty {
                        what: "contacts of the periodic assembly",
                    });
                }
            }
        }
        let search = (self.rule.form_on_touch && cell.is_none()).then(|| {
            let s = NeighbourSearch::new(self.rule.skin * mean_radius);
            match period {
                Some(p) => s.with_periods(p),
                None => s,
            }
        });
        let law = self.law.ok_or(Error::MissingLaw)?;
        // Tangential dashpots are an effect the law declares: the scene gets particle
        // spins (one rotational unknown per particle) and pays nothing for them otherwise.
        let rot = law.tangential_ratio().map(|beta| Rotation {
            omega: vec![S::Spin::ZERO; n],
            angle: vec![S::Spin::ZERO; n],
            inertia: particles
                .masses()
                .iter()
                .zip(particles.radii())
                .map(|(m, a)| S::INERTIA_FACTOR * m * a * a)
                .collect(),
            beta,
        });
        let mut integrator = match self.integrator {
            Some(i) => i,
            None => Box::new(Explicit::adaptive(0.5, f64::INFINITY)?),
        };
        let pool = thread_pool(self.threads)?;
        integrator.set_thread_pool(pool.clone());
        let total_mass = particles.masses().iter().sum::<f64>();
        let forces_needed = self.loadings.iter().any(|l| l.adds_forces());
        let mut sim = Simulation {
            needs: law.needs(),
            law,
            integrator,
            forces_needed,
            f_ext: if forces_needed {
                vec![S::Vector::ZERO; n]
            } else {
                vec![]
            },
            loadings: self.loadings,
            motions: [GroupMotion::Free; 3],
            state: AssemblyState {
                psi: None,
                gamma: None,
                mean_mass: total_mass / n as f64,
                particles: n,
                periods: self.domain.periods(),
            },
            total_mass,
            h0: 0.0,
            time: 0.0,
            last: StepInfo::default(),
            counters: Counters::default(),
            pool,
            law_topology: None,
            power_of_last_step: false,
            step_power: None,
            particles,
            contacts,
            rule: self.rule,
            search,
            rot,
            last_observation: None,
            domain: self.domain,
            cell: cell.map(Box::new),
        };
        let init = sim.law.initial_needs();
        sim.compute_state(init)?;
        let p = &sim.particles;
        let (g, _) = sim
            .contacts
            .split_for_law(p.positions(), p.radii(), p.masses());
        sim.law.init(g, &sim.state)?;
        sim.h0 = sim.height().0;
        sim.counters = Counters::default();
        Ok(sim)
    }
}

/// A DEM simulation of a viscous particle assembly over the particle storage `T`, in the
/// [`Space`] `S` (disks by default: `Simulation<Particles>` is
/// `Simulation<Particles<D2>, D2>`).
pub struct Simulation<T: ParticleStorage<S>, S: Space = D2> {
    particles: T,
    contacts: ContactList<S>,
    rule: ContactRule,
    search: Option<NeighbourSearch<S>>,
    law: Box<dyn ContactLaw<S>>,
    needs: Needs,
    integrator: Box<dyn Integrator<S>>,
    loadings: Vec<Box<dyn Loading<S>>>,
    forces_needed: bool,
    f_ext: Vec<S::Vector>,
    motions: GroupMotions<S>,
    state: AssemblyState<S>,
    total_mass: f64,
    h0: f64,
    time: f64,
    last: StepInfo,
    counters: Counters,
    pool: Option<Arc<rayon::ThreadPool>>,
    /// Contact topology the coefficients of a constant law were computed for.
    law_topology: Option<(u64, usize)>,
    /// True from the end of a step of an implicit scheme (one that stored the geometry it
    /// solved with) until an observer or a modification refreshes the contacts: their
    /// normals, coefficients, the external forces and the group motions are still those
    /// the step's velocities were solved with.
    power_of_last_step: bool,
    /// `(external power, dissipation, regularisation dissipation)` of the last step, once
    /// an observer computed it.
    step_power: Option<(f64, f64, f64)>,
    /// Particle spins, when the law declares tangential dashpots.
    rot: Option<Rotation<S>>,
    /// The last observation, for observer callbacks that hold the simulation shared.
    last_observation: Option<Observation<S>>,
    domain: Domain<S>,
    /// The periodic cell's state, in [`Domain::Periodic`].
    cell: Option<Box<CellState<S>>>,
}

/// The rotational state of a scene with tangential dashpots.
#[derive(Debug, Clone)]
struct Rotation<S: Space> {
    /// Angular velocities (rad/s).
    omega: Vec<S::Spin>,
    /// Orientations (rad; accumulated `dt omega`).
    angle: Vec<S::Spin>,
    /// Moments of inertia (kg m^2 per unit thickness).
    inertia: Vec<f64>,
    /// Tangential ratio `eta_t / eta_hat`.
    beta: f64,
}

/// `I |w|^2 / 2` of one spin, summed over its components in order.
#[inline]
fn spin_energy<W: Vector>(inertia: f64, w: W) -> f64 {
    (1..W::DIM).fold(0.5 * inertia * w.get(0) * w.get(0), |e, q| {
        e + 0.5 * inertia * w.get(q) * w.get(q)
    })
}

impl<S: Space> Rotation<S> {
    fn system(&mut self) -> SpinSystem<'_, S> {
        SpinSystem {
            omega: &mut self.omega,
            angle: &mut self.angle,
            inertia: &self.inertia,
            beta: self.beta,
        }
    }
}

impl<S: Space> Simulation<Particles<S>, S> {
    /// Starts a builder over a periodic assembly: its particles (positions `h s`,
    /// fluctuation velocities), its contacts with their image shifts and its cell as the
    /// domain ([`Domain::Periodic`]); the rest as [`Simulation::builder`] (the macroscopic
    /// control defaults to every component stress-free).
    pub fn periodic(asm: PeriodicAssembly<S>) -> SimulationBuilder<Particles<S>, S> {
        let PeriodicAssembly {
            cell,
            s,
            u,
            radii,
            masses,
            contacts,
        } = asm;
        let x = s.iter().map(|p| cell.to_cartesian(*p)).collect();
        let n = s.len();
        let particles = Particles::from_parts_unchecked(x, u, radii, masses, vec![Group::Free; n]);
        let mut b = Simulation::builder(particles)
            .domain(Domain::Periodic(cell))
            .contacts(contacts);
        b.fractional = Some(s);
        b
    }

    /// The periodic assembly now (a copy: cell, fractional coordinates, fluctuation
    /// velocities, contacts with their images), in [`Domain::Periodic`].
    pub fn periodic_assembly(&self) -> Option<PeriodicAssembly<S>> {
        let cell = self.cell.as_ref()?;
        let p = &self.particles;
        Some(PeriodicAssembly {
            cell: cell.cell(),
            s: cell.s.clone(),
            u: p.velocities().to_vec(),
            radii: p.radii().to_vec(),
            masses: p.masses().to_vec(),
            contacts: self.contacts.clone(),
        })
    }
}

impl<S: Space, T: ParticleStorage<S>> std::fmt::Debug for Simulation<T, S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Simulation")
            .field("particles", &self.particles.len())
            .field("contacts", &self.contacts.len())
            .field("rule", &self.rule)
            .field("law", &self.law.name())
            .field("integrator", &self.integrator.name())
            .field(
                "loadings",
                &self.loadings.iter().map(|l| l.name()).collect::<Vec<_>>(),
            )
            .field("spins", &self.rot.is_some())
            .field("time", &self.time)
            .field("steps", &self.counters.steps)
            .field(
                "threads",
                &self.pool.as_ref().map_or(1, |p| p.current_num_threads()),
            )
            .finish_non_exhaustive()
    }
}

impl<S: Space, T: ParticleStorage<S>> std::fmt::Debug for SimulationBuilder<T, S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimulationBuilder")
            .field("particles", &self.particles.len())
            .field("rule", &self.rule)
            .field("law", &self.law.as_ref().map(|l| l.name()))
            .field("integrator", &self.integrator.as_ref().map(|i| i.name()))
            .field(
                "loadings",
                &self.loadings.iter().map(|l| l.name()).collect::<Vec<_>>(),
            )
            .field("contacts", &self.contacts.as_ref().map(|c| c.len()))
            .field("threads", &self.threads)
            .finish()
    }
}

impl<S: Space, T: ParticleStorage<S>> Simulation<T, S> {
    /// Starts a builder over `particles`.
    pub fn builder(particles: T) -> SimulationBuilder<T, S> {
        SimulationBuilder {
            particles,
            rule: ContactRule::default(),
            law: None,
            integrator: None,
            loadings: vec![],
            contacts: None,
            threads: 1,
            domain: Domain::Bounded,
            control: None,
            calibration: None,
            fractional: None,
        }
    }

    /// The domain (as declared: a periodic cell's matrix at the start).
    pub fn domain(&self) -> Domain<S> {
        self.domain
    }

    /// The periodic cell now (after the steps so far), in [`Domain::Periodic`].
    pub fn cell(&self) -> Option<crate::periodic::Cell<S>> {
        self.cell.as_ref().map(|c| c.cell())
    }
    /// The fractional coordinates `s` (positions are `h s`), in [`Domain::Periodic`].
    pub fn fractional(&self) -> Option<&[S::Vector]> {
        self.cell.as_ref().map(|c| c.s.as_slice())
    }
    /// The cell's deformation gradient since the start, `F = h h0^-1`, in
    /// [`Domain::Periodic`].
    pub fn deformation(&self) -> Option<S::CellMatrix> {
        self.cell.as_ref().map(|c| c.h * c.h0.inverse())
    }
    /// What the last step's macroscopic closure found (rates, stress, tensors), in
    /// [`Domain::Periodic`].
    pub fn last_cell_step(&self) -> Option<&crate::integrate::CellResult<S>> {
        self.cell.as_ref().map(|c| &c.result)
    }
    /// The relaxed calibration, if the cell declares one.
    pub fn calibration(&self) -> Option<&dyn CellCalibration<S>> {
        self.cell.as_ref().and_then(|c| c.calibration.as_deref())
    }
    /// The tangential ratio `eta_t / eta_hat` in use (the law's or the calibration's; 0
    /// without tangential dashpots).
    pub fn tangential_ratio(&self) -> f64 {
        self.rot.as_ref().map_or(0.0, |r| r.beta)
    }
    /// The tensors the last step found (moved out) and the calibration report of that
    /// step, if it recalibrated.
    pub(crate) fn take_cell_report(
        &mut self,
    ) -> (Option<Homogenised<S>>, Option<CalibrationReport>) {
        match self.cell.as_mut() {
            Some(c) => (c.result.tensors.take(), c.report.take()),
            None => (None, None),
        }
    }

    /// The relaxed and affine tensors of a periodic cell's current configuration with the
    /// current coefficients (one factorisation, `VOIGT` solves; contacts neither formed
    /// nor broken).
    ///
    /// Errors: [`Error::UnsupportedEffect`] outside [`Domain::Periodic`] (a bounded
    /// specimen has no macroscopic fluctuation problem), the law's errors, a singular
    /// damping matrix.
    pub fn homogenise(&mut self) -> Result<Homogenised<S>> {
        if self.cell.is_none() {
            return Err(Error::UnsupportedEffect {
                effect: "homogenisation (the relaxed tensor)",
                engine: "a domain that is not a periodic cell",
                hint: "declare Domain::Periodic(cell), or use periodic::homogenise",
            });
        }
        let step_power = self.pending_step_power();
        self.prepare(false)?;
        self.power_of_last_step = false;
        self.step_power = step_power;
        let beta = self.tangential_ratio();
        let cell = self.cell.as_mut().expect("a periodic cell");
        let p = &self.particles;
        cell.homogenise(&self.contacts, p.radii(), p.masses(), beta)
    }

    /// A periodic cell's contact rule, changed after the build (the cell has no
    /// neighbour search to rebuild).
    pub(crate) fn set_cell_rule(&mut self, rule: ContactRule) -> Result<()> {
        rule.validate()?;
        self.rule = rule;
        Ok(())
    }

    /// A periodic cell's calibration, declared after the build.
    pub(crate) fn set_cell_calibration(&mut self, calibration: Box<dyn CellCalibration<S>>) {
        if let Some(cell) = self.cell.as_mut() {
            cell.calibration = Some(calibration);
        }
    }

    /// A new pool of `threads` worker threads for the integrator (1: none).
    pub(crate) fn set_threads(&mut self, threads: usize) -> Result<()> {
        self.pool = thread_pool(threads)?;
        self.integrator.set_thread_pool(self.pool.clone());
        Ok(())
    }

    /// Sets the tangential ratio (a calibration's): spins appear with the first positive
    /// ratio.
    fn set_tangential_ratio(&mut self, beta: f64) {
        match self.rot.as_mut() {
            Some(r) => r.beta = beta,
            None if beta > 0.0 => {
                let n = self.particles.len();
                let p = &self.particles;
                self.rot = Some(Rotation {
                    omega: vec![S::Spin::ZERO; n],
                    angle: vec![S::Spin::ZERO; n],
                    inertia: p
                        .masses()
                        .iter()
                        .zip(p.radii())
                        .map(|(m, a)| S::INERTIA_FACTOR * m * a * a)
                        .collect(),
                    beta,
                });
            }
            None => {}
        }
    }

    /// The power balance of the last step, while the stored state is still the one its
    /// velocities were solved with.
    fn pending_step_power(&self) -> Option<(f64, f64, f64)> {
        match self.step_power {
            Some(pd) => Some(pd),
            None if self.power_of_last_step => {
                let (p, d) = self.power_balance();
                Some((p, d, self.last.regularisation_power))
            }
            None => None,
        }
    }

    /// The relative velocity of contact `k`'s centres, `v_j - v_i`, plus the affine part
    /// `L r` of the last step's rate in a periodic cell (whose velocities are the
    /// fluctuations).
    #[inline]
    fn relative_velocity(&self, k: usize) -> S::Vector {
        let v = self.particles.velocities();
        let c = &self.contacts;
        let d = v[c.second()[k] as usize] - v[c.first()[k] as usize];
        match self.cell.as_ref() {
            None => d,
            Some(cell) => d + cell.affine_velocity(cell.branches[k]),
        }
    }

    /// Area of the assembly (m^2 per unit thickness; volume in 3D): the envelope's, or in
    /// a domain periodic along x (and y) the same with the periods for those extents.
    fn area(&self) -> f64 {
        if let Some(cell) = self.cell.as_ref() {
            return cell.area();
        }
        let p = &self.particles;
        crate::measure::envelope_area_in::<S>(p.positions(), p.radii(), &self.domain.periods())
    }

    /// Wraps the positions back into `[0, W)` along each periodic axis (domains periodic
    /// along x or x and y), keeping every branch.
    fn wrap(&mut self) {
        let Ok(Some(p)) = self.domain.lateral_periods() else {
            return;
        };
        let x = self.particles.split_mut().x;
        let inside = |q: &S::Vector| {
            (p.0.iter().enumerate()).all(|(a, w)| w.is_none_or(|w| (0.0..w).contains(&q.get(a))))
        };
        if x.iter().all(inside) {
            return;
        }
        let wrapped: Vec<S::Image> = x.iter_mut().map(|q| wrap_into::<S>(q, p)).collect();
        self.contacts.rewrap(&wrapped);
    }

    /// What the builder fixed, hashed: dimension, radii, masses, groups, the rule, the
    /// law's, the integrator's and the loadings' names, the domain. A checkpoint restores
    /// only into a simulation with the same fingerprint.
    fn fingerprint(&self) -> u64 {
        use crate::checkpoint::StateWriter;
        let mut w = StateWriter::default();
        let p = &self.particles;
        w.u64(S::DIM as u64);
        w.f64s(p.radii());
        w.f64s(p.masses());
        w.u64s(
            &p.groups()
                .iter()
                .map(|g| g.index() as u64)
                .collect::<Vec<_>>(),
        );
        w.str(&format!("{:?}", self.rule));
        w.str(self.law.name());
        w.str(self.integrator.name());
        for l in &self.loadings {
            w.str(l.name());
        }
        w.str(&format!("{:?}", self.domain));
        w.bool(self.rot.is_some());
        // A cell's control and calibration interval (nothing for other domains, so the
        // fingerprints of bounded scenes are those of format version 1).
        if let Some(c) = &self.cell {
            w.str(&format!("{:?}", c.control));
            w.u64(c.calibration.as_ref().map_or(0, |k| k.every() as u64));
        }
        crate::checkpoint::fnv1a(&w.into_bytes())
    }

    /// The complete state of the run as checkpoint bytes ([`crate::checkpoint`]: what is
    /// saved, the file's layout).
    ///
    /// Errors: [`Error::UnsupportedEffect`] for a law or a cell calibration that keeps
    /// state it cannot save ([`ContactLaw::checkpointable`],
    /// [`CellCalibration::checkpointable`]: a user's own that does not declare it).
    pub fn checkpoint_bytes(&mut self) -> Result<Vec<u8>> {
        use crate::checkpoint::StateWriter;
        if !self.law.checkpointable() {
            return Err(Error::UnsupportedEffect {
                effect: "a checkpoint of a law with state it cannot save",
                engine: self.law.name(),
                hint: "implement ContactLaw::checkpointable, save_state and restore_state",
            });
        }
        if let Some(cal) = self.cell.as_ref().and_then(|c| c.calibration.as_ref()) {
            if !cal.checkpointable() {
                return Err(Error::UnsupportedEffect {
                    effect: "a checkpoint of a cell calibration with state it cannot save",
                    engine: "a periodic cell",
                    hint: "implement CellCalibration::checkpointable, save_state and restore_state",
                });
            }
        }
        let mut w = StateWriter::default();
        w.u64(self.fingerprint());
        w.vectors(self.particles.positions());
        w.vectors(self.particles.velocities());
        w.f64(self.time);
        w.f64(self.h0);
        let l = &self.last;
        w.f64s(&[l.dt, l.stable_dt, l.regularisation_power]);
        w.f64s(&l.reaction);
        w.f64s(&l.reaction_x);
        w.f64s(&l.reaction_y);
        w.bool(l.displacement_limited);
        let c = &self.counters;
        w.u64s(&[
            c.steps,
            c.psi_estimates,
            c.gamma_estimates,
            c.geometry_updates,
            c.external_force_assemblies,
            c.contact_formation_checks,
            c.neighbour_searches,
            c.break_checks,
            c.law_evaluations,
            c.load_evaluations,
            c.stress_evaluations,
            c.contacts_formed,
            c.contacts_broken,
            c.displacement_limited_steps,
        ]);
        w.bool(self.law_topology.is_some());
        if let Some((v, n)) = self.law_topology {
            w.u64s(&[v, n as u64]);
        }
        w.bool(self.power_of_last_step);
        w.bool(self.step_power.is_some());
        if let Some((a, b, d)) = self.step_power {
            w.f64s(&[a, b, d]);
        }
        w.bool(self.rot.is_some());
        if let Some(r) = &self.rot {
            w.vectors(&r.omega);
            w.vectors(&r.angle);
            w.f64(r.beta);
        }
        let k = &self.contacts;
        w.u64s(&k.i.iter().map(|&v| v as u64).collect::<Vec<_>>());
        w.u64s(&k.j.iter().map(|&v| v as u64).collect::<Vec<_>>());
        w.f64s(&k.touch);
        w.vectors(&k.normal);
        w.f64s(&k.length);
        w.f64s(&k.eta_hat);
        w.u64(k.version);
        w.u64s(
            &k.image
                .iter()
                .flat_map(|im| {
                    im.as_ref()
                        .iter()
                        .map(|&v| v as i64 as u64)
                        .collect::<Vec<_>>()
                })
                .collect::<Vec<_>>(),
        );
        w.bool(self.search.is_some());
        if let Some(s) = &self.search {
            s.save_state(&mut w);
        }
        // Format version 2: the last load evaluation (external forces and group motions,
        // which the observation's power balance reads), the periodic cell's state, the
        // integrator's, the law's (version 1 had the integrator's alone).
        w.vectors(&self.f_ext);
        for m in &self.motions {
            let (tag, v): (u64, Vec<f64>) = match m {
                GroupMotion::Free => (0, vec![]),
                GroupMotion::RigidAxial => (1, vec![]),
                GroupMotion::PrescribedAxial(vy) => (2, vec![*vy]),
                GroupMotion::Prescribed(u) => (3, (0..S::DIM).map(|k| u.get(k)).collect()),
            };
            w.u64(tag);
            w.f64s(&v);
        }
        w.bool(self.cell.is_some());
        if let Some(c) = &self.cell {
            c.save_state(&mut w);
        }
        self.integrator.save_state(&mut w);
        self.law.save_state(&mut w);
        Ok(crate::checkpoint::frame(&w.into_bytes()))
    }

    /// Writes [`Self::checkpoint_bytes`] to `path` atomically (a temporary file in the
    /// same folder, flushed to disk, renamed over `path`: a crash while writing keeps the
    /// previous checkpoint whole).
    ///
    /// Errors: those of [`Self::checkpoint_bytes`], [`Error::Io`].
    pub fn checkpoint(&mut self, path: impl AsRef<std::path::Path>) -> Result<()> {
        let bytes = self.checkpoint_bytes()?;
        crate::checkpoint::write_atomic(path.as_ref(), &bytes)
    }

    /// Continues the run a checkpoint saved, in this simulation, which must be built as
    /// the checkpointed one was (same particles' radii, masses and groups, rule, law,
    /// integrator, loadings and domain): the steps that follow are bit-identical to those
    /// of the uninterrupted run. On an error the simulation is unchanged.
    ///
    /// Errors: [`Error::Checkpoint`] for a file that is truncated, corrupted, not a
    /// checkpoint, of a newer format, or of a simulation built otherwise.
    pub fn restore_bytes(&mut self, bytes: &[u8]) -> Result<()>
    where
        T: Clone,
    {
        use crate::checkpoint::StateReader;
        let (format, payload) = crate::checkpoint::unframe(bytes)?;
        let mut r = StateReader::new(payload);
        let bad = |what: String| Error::Checkpoint { what };
        if r.u64()? != self.fingerprint() {
            return Err(bad(
                "it was taken from a simulation built otherwise (particles, rule, law, integrator, loadings or domain differ)".into(),
            ));
        }
        let n = self.particles.len();
        let x: Vec<S::Vector> = r.vectors("positions", n)?;
        let v: Vec<S::Vector> = r.vectors("velocities", n)?;
        let time = r.f64()?;
        let h0 = r.f64()?;
        let l3 = r.f64s()?;
        let (ra, rx, ry) = (r.f64s()?, r.f64s()?, r.f64s()?);
        let limited = r.bool()?;
        let arr3 = |a: &[f64]| -> Result<[f64; 3]> {
            a.try_into()
                .map_err(|_| bad("a reaction of other than 3 groups".into()))
        };
        if l3.len() != 3 {
            return Err(bad("the last step's record".into()));
        }
        let last = StepInfo {
            dt: l3[0],
            stable_dt: l3[1],
            regularisation_power: l3[2],
            reaction: arr3(&ra)?,
            reaction_x: arr3(&rx)?,
            reaction_y: arr3(&ry)?,
            displacement_limited: limited,
        };
        let cs = r.u64s()?;
        if cs.len() != 14 {
            return Err(bad(format!("{} counters, 14 expected", cs.len())));
        }
        let counters = Counters {
            steps: cs[0],
            psi_estimates: cs[1],
            gamma_estimates: cs[2],
            geometry_updates: cs[3],
            external_force_assemblies: cs[4],
            contact_formation_checks: cs[5],
            neighbour_searches: cs[6],
            break_checks: cs[7],
            law_evaluations: cs[8],
            load_evaluations: cs[9],
            stress_evaluations: cs[10],
            contacts_formed: cs[11],
            contacts_broken: cs[12],
            displacement_limited_steps: cs[13],
        };
        let law_topology = if r.bool()? {
            let t = r.u64s()?;
            if t.len() != 2 {
                return Err(bad("the law's topology key".into()));
            }
            Some((t[0], t[1] as usize))
        } else {
            None
        };
        let power_of_last_step = r.bool()?;
        let step_power = if r.bool()? {
            let p = r.f64s()?;
            if p.len() != 3 {
                return Err(bad("the last step's power".into()));
            }
            Some((p[0], p[1], p[2]))
        } else {
            None
        };
        let rot = if r.bool()? {
            let omega: Vec<S::Spin> = r.vectors("angular velocities", n)?;
            let angle: Vec<S::Spin> = r.vectors("orientations", n)?;
            Some((omega, angle, r.f64()?))
        } else {
            None
        };
        if rot.is_some() != self.rot.is_some() {
            return Err(bad(
                "spins saved where the scene has none, or the reverse".into()
            ));
        }
        let idx = |w: Vec<u64>| -> Result<Vec<u32>> {
            w.into_iter()
                .map(|i| {
                    u32::try_from(i)
                        .ok()
                        .filter(|&i| (i as usize) < n)
                        .ok_or_else(|| bad(format!("contact names particle {i} of {n}")))
                })
                .collect()
        };
        let (ci, cj) = (idx(r.u64s()?)?, idx(r.u64s()?)?);
        let m = ci.len();
        let touch = r.f64s()?;
        let normal: Vec<S::Vector> = r.vectors("contact normals", m)?;
        let length = r.f64s()?;
        let eta_hat = r.f64s()?;
        let version = r.u64()?;
        let img = r.u64s()?;
        let di = <S::Image as Default>::default().as_ref().len();
        let periodic = self.contacts.periodic != crate::contact::Periodicity::None;
        if cj.len() != m
            || touch.len() != m
            || length.len() != m
            || eta_hat.len() != m
            || img.len() != if periodic { m * di } else { 0 }
        {
            return Err(bad("the contact list's arrays differ in length".into()));
        }
        let image: Vec<S::Image> = img
            .chunks(di.max(1))
            .map(|c| {
                let mut k = S::Image::default();
                for (a, &q) in k.as_mut().iter_mut().zip(c) {
                    *a = q as i64 as i32;
                }
                k
            })
            .collect();
        let search = if r.bool()? {
            let mut s = self
                .search
                .clone()
                .ok_or_else(|| bad("a neighbour search saved where the scene has none".into()))?;
            s.restore_state(&mut r, n)?;
            Some(s)
        } else {
            None
        };
        if search.is_some() != self.search.is_some() {
            return Err(bad(
                "the scene has a neighbour search the checkpoint lacks".into()
            ));
        }
        // The last load evaluation (format version 2 on; a version-1 file restores none:
        // the first observation before a step then lacks the last step's load power).
        let mut f_ext = vec![S::Vector::ZERO; self.f_ext.len()];
        let mut motions = [GroupMotion::Free; 3];
        if format >= 2 {
            f_ext = r.vectors("external forces", self.f_ext.len())?;
            for m in motions.iter_mut() {
                let tag = r.u64()?;
                let v = r.f64s()?;
                *m = match (tag, v.len()) {
                    (0, 0) => GroupMotion::Free,
                    (1, 0) => GroupMotion::RigidAxial,
                    (2, 1) => GroupMotion::PrescribedAxial(v[0]),
                    (3, d) if d == S::DIM => {
                        let mut u = S::Vector::ZERO;
                        for (k, &q) in v.iter().enumerate() {
                            u.set(k, q);
                        }
                        GroupMotion::Prescribed(u)
                    }
                    _ => return Err(bad(format!("a group motion of kind {tag}"))),
                };
            }
        }
        // A periodic cell's state (format version 2 on; version 1 held none).
        let cell = if format >= 2 && r.bool()? {
            let c = self
                .cell
                .as_mut()
                .ok_or_else(|| bad("a periodic cell saved where the scene has none".into()))?;
            Some(c.read_state(&mut r, n)?)
        } else {
            None
        };
        if cell.is_some() != self.cell.is_some() {
            return Err(bad(
                "the scene is a periodic cell and the checkpoint holds none".into(),
            ));
        }
        // The cell's calibration (in `read_state` above), the integrator and the law put
        // back their own state in place, each reading all of it before it changes
        // anything; the integrator's is applied at the next step.
        self.integrator.restore_state(&mut r)?;
        if format >= 2 {
            self.law.restore_state(&mut r)?;
        }
        r.finish()?;
        // Everything read: commit.
        {
            let p = self.particles.split_mut();
            p.x.copy_from_slice(&x);
            p.v.copy_from_slice(&v);
        }
        self.time = time;
        self.h0 = h0;
        self.last = last;
        self.counters = counters;
        self.law_topology = law_topology;
        self.power_of_last_step = power_of_last_step;
        self.step_power = step_power;
        if let (Some(dst), Some((omega, angle, beta))) = (self.rot.as_mut(), rot) {
            dst.omega = omega;
            dst.angle = angle;
            dst.beta = beta;
        }
        let k = &mut self.contacts;
        k.i = ci;
        k.j = cj;
        k.touch = touch;
        k.normal = normal;
        k.length = length;
        k.eta_hat = eta_hat;
        k.version = version;
        k.image = image;
        self.search = search;
        self.f_ext = f_ext;
        self.motions = motions;
        if let (Some(dst), Some(src)) = (self.cell.as_mut(), cell) {
            dst.commit(src);
        }
        self.last_observation = None;
        Ok(())
    }

    /// [`Self::restore_bytes`] of a checkpoint file.
    ///
    /// Errors: [`Error::Io`], and those of [`Self::restore_bytes`].
    pub fn restore(&mut self, path: impl AsRef<std::path::Path>) -> Result<()>
    where
        T: Clone,
    {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(crate::error::io_at(path))?;
        self.restore_bytes(&bytes)
    }

    /// The particles.
    pub fn particles(&self) -> &T {
        &self.particles
    }
    /// Modifies the particles' positions and velocities, then re-validates them (finite
    /// kinematics, no coincident centres). A change that fails validation is rolled back
    /// and reported: the simulation is exactly as before the call and can be stepped on.
    /// The particle count, radii, masses and groups are fixed for the life of a simulation
    /// (contacts, laws and loadings are built on them): changing one is rolled back with
    /// [`Error::FixedPropertyChanged`].
    pub fn modify_particles(&mut self, f: impl FnOnce(&mut T)) -> Result<()>
    where
        T: Clone,
    {
        let backup = self.particles.clone();
        f(&mut self.particles);
        if let Err(e) = self.check_modified(&backup) {
            self.particles = backup;
            return Err(e);
        }
        if let Some(cell) = self.cell.as_mut() {
            cell.moved(self.particles.split_mut().x, &mut self.contacts);
        }
        self.step_power = None;
        self.power_of_last_step = false;
        Ok(())
    }

    fn check_modified(&self, before: &T) -> Result<()> {
        let p = &self.particles;
        if p.len() != before.len() {
            return Err(Error::FixedPropertyChanged {
                what: "particle count",
            });
        }
        if p.radii() != before.radii() {
            return Err(Error::FixedPropertyChanged { what: "radius" });
        }
        if p.masses() != before.masses() {
            return Err(Error::FixedPropertyChanged { what: "mass" });
        }
        if p.groups() != before.groups() {
            return Err(Error::FixedPropertyChanged { what: "group" });
        }
        validate_storage(p)?;
        check_separation(p, crate::particles::COINCIDENT_FRACTION)
    }
    /// The contacts (geometry and coefficients as of the last step).
    pub fn contacts(&self) -> &ContactList<S> {
        &self.contacts
    }
    /// Time (s).
    pub fn time(&self) -> f64 {
        self.time
    }
    /// Work counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }
    /// The last step's report.
    pub fn last_step(&self) -> &StepInfo {
        &self.last
    }
    /// The contact law's name.
    pub fn law_name(&self) -> &'static str {
        self.law.name()
    }
    /// The integrator's linear-algebra counters and timings (implicit integrators).
    pub fn solver_stats(&self) -> Option<crate::integrate::SolverStats> {
        self.integrator.solver_stats()
    }
    /// The integrator's name.
    pub fn integrator_name(&self) -> &'static str {
        self.integrator.name()
    }
    /// The assembly state of the last law evaluation (only what the law asked for).
    pub fn assembly_state(&self) -> &AssemblyState<S> {
        &self.state
    }
    /// Initial specimen height `h0` (m).
    pub fn initial_height(&self) -> f64 {
        self.h0
    }

    /// Engineering strain `h / h0 - 1` of the specimen height (cheap: one pass over the
    /// particles; positive in tension).
    pub fn strain(&self) -> f64 {
        if let Some(cell) = self.cell.as_ref() {
            return cell.strain_along(S::AXIS);
        }
        self.height().0 / self.h0 - 1.0
    }

    /// Specimen height and its rate: mean top minus mean bottom (group) heights, or the
    /// envelope when there are no groups.
    fn height(&self) -> (f64, f64) {
        let p = &self.particles;
        platen_height::<S>(p.positions(), p.velocities(), p.masses(), p.groups())
            .unwrap_or_else(|| (Extent::<S>::of(p.positions(), p.radii()).height(), f64::NAN))
    }

    fn compute_state(&mut self, needs: Needs) -> Result<()> {
        let n = self.particles.len();
        if let Some(cell) = self.cell.as_ref() {
            let w = S::cell_widths(&cell.h);
            for k in 0..S::DIM {
                self.state.periods[k] = Some(w.get(k));
            }
        }
        if let Some(order) = needs.psi_order {
            if self.contacts.is_empty() {
                return Err(Error::Empty {
                    what: "contacts (psi estimate)",
                });
            }
            let z = 2.0 * self.contacts.len() as f64 / n as f64;
            match self.state.psi.as_mut() {
                Some(psi) => psi.refit_unit_normals(self.contacts.normals(), order, z)?,
                None => {
                    self.state.psi = Some(S::Density::fit_unit_normals(
                        self.contacts.normals(),
                        order,
                        z,
                    )?)
                }
            }
            self.counters.psi_estimates += 1;
        }
        if needs.gamma {
            let area = self.area();
            self.state.gamma = Some(self.total_mass / area);
            self.counters.gamma_estimates += 1;
        }
        Ok(())
    }

    /// True when no stage but the integrator reads the contact geometry on a step, and the
    /// integrator computes it itself.
    fn geometry_skippable(&self) -> bool {
        self.rot.is_none()
            && self.domain == Domain::Bounded
            && !self.integrator.needs_geometry()
            && self.law.is_constant()
            && self.needs == Needs::NONE
            && self.rule.break_ratio.is_none()
    }

    /// Stages 1-6 of the pipeline; `topology`: also form and break contacts.
    fn prepare(&mut self, topology: bool) -> Result<()> {
        // On a step the geometry stage runs only if something needs it; an observer always
        // refreshes it.
        if let Some(cell) = self.cell.as_mut() {
            cell.geometry(&mut self.contacts)?;
            self.counters.geometry_updates += 1;
        } else if !(topology && self.geometry_skippable()) {
            self.contacts
                .update_geometry_in(self.particles.positions(), self.pool.as_deref())?;
            self.counters.geometry_updates += 1;
        }
        if topology {
            let mut changed = false;
            if let Some(b) = self.rule.break_ratio {
                self.counters.break_checks += 1;
                let search = &mut self.search;
                let broken = break_contacts_images(&mut self.contacts, b, |i, j, k| {
                    if let Some(s) = search.as_mut() {
                        s.readmit_image(i, j, k.as_ref());
                    }
                })?;
                self.counters.contacts_broken += broken as u64;
                changed = broken > 0 && self.cell.is_some();
            }
            if let (Some(cell), true) = (self.cell.as_mut(), self.rule.form_on_touch) {
                self.counters.contact_formation_checks += 1;
                let formed = cell.form_touching(self.particles.radii(), &mut self.contacts)?;
                self.counters.contacts_formed += formed as u64;
            }
            if let Some(search) = self.search.as_mut() {
                self.counters.contact_formation_checks += 1;
                let formed = search.form(
                    self.particles.positions(),
                    self.particles.radii(),
                    &mut self.contacts,
                );
                self.counters.neighbour_searches = search.rebuilds();
                self.counters.contacts_formed += formed as u64;
                changed = formed > 0;
            }
            match self.cell.as_mut() {
                Some(cell) => {
                    if changed {
                        // Broken contacts left the list: the branches follow.
                        cell.geometry(&mut self.contacts)?;
                        self.counters.geometry_updates += 1;
                    }
                    if self.contacts.is_empty() {
                        return Err(Error::Empty {
                            what: "contacts of the periodic assembly",
                        });
                    }
                }
                None => {
                    if changed && !self.geometry_skippable() {
                        self.contacts.update_geometry(self.particles.positions())?;
                        self.counters.geometry_updates += 1;
                    }
                }
            }
        }
        self.compute_state(self.needs)?;
        let topo = (self.contacts.topology_version(), self.contacts.len());
        // A calibration multiplies the law's coefficients in place: the law runs anew.
        let calibrated = self.cell.as_ref().is_some_and(|c| c.calibration.is_some());
        if calibrated || !(self.law.is_constant() && self.law_topology == Some(topo)) {
            let p = &self.particles;
            let (g, eta) = self
                .contacts
                .split_for_law(p.positions(), p.radii(), p.masses());
            self.law.dashpots(g, &self.state, eta)?;
            self.counters.law_evaluations += 1;
            self.law_topology = Some(topo);
            if let Some(&bad) = self
                .contacts
                .eta_hat()
                .iter()
                .find(|e| !(e.is_finite() && **e > 0.0))
            {
                self.law_topology = None;
                return Err(Error::NonPositive {
                    what: "dashpot coefficient from the contact law",
                    value: bad,
                });
            }
        }
        // A law whose tangential ratio moves (a calibrated one) is followed.
        if let (Some(beta), Some(r)) = (self.law.tangential_ratio(), self.rot.as_mut()) {
            r.beta = beta;
        }
        if let (true, Some(cell)) = (calibrated, self.cell.as_mut()) {
            let due = topology
                && cell
                    .calibration
                    .as_ref()
                    .is_some_and(|c| self.counters.steps.is_multiple_of(c.every() as u64));
            let p = &self.particles;
            let beta = cell.calibrate(&mut self.contacts, p.radii(), p.masses(), due)?;
            if let Some(beta) = beta {
                self.set_tangential_ratio(beta);
            }
        }
        if !self.loadings.is_empty() {
            self.motions = [GroupMotion::Free; 3];
            if self.forces_needed {
                self.f_ext.fill(S::Vector::ZERO);
                self.counters.external_force_assemblies += 1;
            }
            let p = &self.particles;
            let ctx = LoadContext {
                positions: p.positions(),
                velocities: p.velocities(),
                radii: p.radii(),
                masses: p.masses(),
                groups: p.groups(),
                time: self.time,
                period_x: self.domain.periods()[0],
                period_y: self.domain.periods()[1],
            };
            for l in self.loadings.iter_mut() {
                l.apply(&ctx, &mut self.f_ext, &mut self.motions)?;
                self.counters.load_evaluations += 1;
            }
        }
        Ok(())
    }

    /// Advances by one step (the pipeline of the module docs).
    pub fn step(&mut self) -> Result<StepInfo> {
        self.prepare(true)?;
        let geometry_fresh = !self.geometry_skippable();
        #[cfg(debug_assertions)]
        let before = self.debug_before_step(geometry_fresh);
        let p = self.particles.split_mut();
        let mut closure = self.cell.as_mut().map(|c| c.closure());
        let info = self.integrator.step(StepSystem {
            x: p.x,
            v: p.v,
            masses: p.masses,
            radii: p.radii,
            groups: p.groups,
            contacts: &self.contacts,
            f_ext: &self.f_ext,
            motions: &self.motions,
            geometry_fresh,
            spins: self.rot.as_mut().map(Rotation::system),
            cell: closure
                .as_mut()
                .map(|c| c as &mut dyn crate::integrate::CellClosure<S>),
        })?;
        if let Some(cell) = self.cell.as_mut() {
            // Stage 8 of a cell: h, s and the positions advance, the images follow.
            let p = self.particles.split_mut();
            cell.advance(info.dt, p.v, p.x, &mut self.contacts)?;
        }
        self.counters.steps += 1;
        let (xs, vs) = (self.particles.positions(), self.particles.velocities());
        let first_bad = first_non_finite(xs, vs, self.pool.as_deref());
        if let Some(i) = first_bad {
            let what = if vs[i].is_finite() {
                "position"
            } else {
                "velocity"
            };
            return Err(Error::NonFiniteState {
                what,
                index: i,
                step: self.counters.steps,
            });
        }
        if let Some(i) = self
            .rot
            .as_ref()
            .and_then(|r| r.omega.iter().position(|w| !w.is_finite()))
        {
            return Err(Error::NonFiniteState {
                what: "spin",
                index: i,
                step: self.counters.steps,
            });
        }
        self.wrap();
        self.time += info.dt;
        self.counters.displacement_limited_steps += u64::from(info.displacement_limited);
        self.last = info;
        #[cfg(debug_assertions)]
        self.debug_after_step(before);
        self.power_of_last_step =
            geometry_fresh && self.integrator.energy_identity().pairs_step_geometry();
        self.step_power = None;
        Ok(info)
    }

    /// Debug builds: what the invariants after the step compare with.
    #[cfg(debug_assertions)]
    fn debug_before_step(&self, geometry_fresh: bool) -> DebugBefore<S> {
        let p = &self.particles;
        let v = p.velocities().to_vec();
        let identity = self.integrator.energy_identity();
        let prescribed = self.motions.iter().any(|m| {
            matches!(
                m,
                GroupMotion::PrescribedAxial(_) | GroupMotion::Prescribed(_)
            )
        });
        // The explicit identity needs the start state's power, whose reactions are
        // those of this step: checked when no group motion is prescribed.
        let start_power = (identity == crate::integrate::EnergyIdentity::Explicit
            && geometry_fresh
            && !prescribed
            && self.cell.is_none())
        .then(|| self.power_balance());
        for (k, e) in self.contacts.eta_hat().iter().enumerate() {
            debug_assert!(
                e.is_finite() && *e > 0.0,
                "invariant: dashpot {k} is {e} before the step"
            );
        }
        DebugBefore {
            kinetic: self.kinetic(),
            v,
            omega: self.rot.as_ref().map(|r| r.omega.clone()),
            start_power,
            free: self.loadings.is_empty(),
            momentum: self.momenta(),
        }
    }

    /// Debug builds: the invariants of model.md section 7 after every step. A failure is
    /// a defect of the crate, never of the input (inputs are refused with an error).
    #[cfg(debug_assertions)]
    fn debug_after_step(&self, before: DebugBefore<S>) {
        use crate::integrate::EnergyIdentity as E;
        if self.cell.is_some() {
            // A cell's velocities are fluctuations under the macroscopic closure: its
            // balance is that of the closure (tests/domains.rs), not the particles'.
            return;
        }
        let p = &self.particles;
        let (v, m) = (p.velocities(), p.masses());
        let dt = self.last.dt;
        let kinetic = self.kinetic();
        let mut dv2: f64 = v
            .iter()
            .zip(&before.v)
            .zip(m)
            .map(|((a, b), mi)| 0.5 * mi * (*a - *b).length_squared())
            .sum();
        if let (Some(r), Some(w0)) = (self.rot.as_ref(), before.omega.as_ref()) {
            dv2 += r
                .omega
                .iter()
                .zip(w0)
                .zip(&r.inertia)
                .map(|((a, b), i)| spin_energy(*i, *a - *b))
                .sum::<f64>();
        }
        // Round-off of an implicit solve grows with the condition number of M/dt + C,
        // about 1 + dt / (m / sum eta_hat).
        let kappa = match self.integrator.energy_identity() {
            E::BackwardEuler { .. } => 1.0 + dt / self.last.stable_dt,
            _ => 1.0,
        };
        let (lhs, rhs, scale, tol) = match self.integrator.energy_identity() {
            E::Explicit => match before.start_power {
                // `KE_new - KE_old` carries the round-off of the kinetic energies
                // themselves (a fast-moving assembly with weak dashpots): 1e-12 of them.
                Some((pw, d)) => (
                    kinetic - before.kinetic,
                    dt * (pw - d) + dv2,
                    dt * (pw.abs() + d) + dv2 + 1e-3 * (kinetic + before.kinetic),
                    1e-9,
                ),
                None => (0.0, 0.0, 0.0, 0.0),
            },
            E::BackwardEuler { tol } => {
                let (pw, d) = self.power_balance();
                (
                    kinetic - before.kinetic,
                    dt * (pw - d) - dv2,
                    dt * (pw.abs() + d) + dv2 + kinetic + before.kinetic,
                    tol.max(1e-13 * kappa),
                )
            }
            E::InertiaFree { tol } => {
                let (pw, d) = self.power_balance();
                let r = self.last.regularisation_power;
                (pw, d + r, pw.abs() + d + r, tol)
            }
            E::Unknown => (0.0, 0.0, 0.0, 0.0),
        };
        debug_assert!(
            (lhs - rhs).abs() <= tol * scale + 1e-300,
            "invariant: energy identity of {} at step {}: {lhs} vs {rhs} (scale {scale})",
            self.integrator.name(),
            self.counters.steps
        );
        if before.free && self.integrator.energy_identity() != E::Unknown {
            // No external load: linear and angular momentum are conserved (central
            // pairwise forces, model.md section 1), to round-off of their magnitudes.
            let (p0, l0, s0, sl0) = before.momentum;
            let (p1, l1, s1, sl1) = self.momenta();
            debug_assert!(
                (p1 - p0).length() <= 1e-10 * kappa * s0.max(s1) + 1e-300,
                "invariant: linear momentum {p0:?} -> {p1:?} with no load"
            );
            // Periodic images carry angular momentum across the seam: bounded only.
            debug_assert!(
                self.domain != Domain::Bounded
                    || (l1 - l0).length() <= 1e-10 * kappa * sl0.max(sl1) + 1e-300,
                "invariant: angular momentum {l0:?} -> {l1:?} with no load"
            );
        }
    }

    /// Kinetic energy, translational plus (with spins) rotational (J per unit thickness).
    fn kinetic(&self) -> f64 {
        let p = &self.particles;
        let mut e = kinetic_energy(p.masses(), p.velocities());
        if let Some(r) = self.rot.as_ref() {
            e += r
                .omega
                .iter()
                .zip(&r.inertia)
                .map(|(w, i)| spin_energy(*i, *w))
                .sum::<f64>();
        }
        e
    }

    /// The dashpot of contact `k` (stored geometry) with the spins (`crate::damping`).
    fn dashpot(&self, r: &Rotation<S>, k: usize) -> crate::space::Dashpot<S> {
        let a = self.particles.radii();
        let c = &self.contacts;
        let (i, j) = (c.first()[k] as usize, c.second()[k] as usize);
        let e = c.eta_hat()[k];
        let l = crate::damping::lever_arms(c.lengths()[k], a[i], a[j]);
        S::dashpot(
            c.normals()[k],
            e,
            r.beta * e,
            l,
            self.relative_velocity(k),
            [r.omega[i], r.omega[j]],
        )
    }

    /// Linear momentum, angular momentum about the origin (orbital plus spin), and their
    /// scales.
    #[cfg(debug_assertions)]
    fn momenta(&self) -> (S::Vector, S::Spin, f64, f64) {
        let p = &self.particles;
        let (lin, mut ang, s, mut sl) = momenta::<S>(p.positions(), p.velocities(), p.masses());
        if let Some(r) = self.rot.as_ref() {
            for (w, i) in r.omega.iter().zip(&r.inertia) {
                ang += *w * *i;
                sl += (*w * *i).length();
            }
        }
        (lin, ang, s, sl)
    }

    /// Angular velocities (rad/s; counter-clockwise in 2D) of the particles, when the
    /// scene has spins (its law declares tangential dashpots); `None` otherwise.
    pub fn spins(&self) -> Option<&[S::Spin]> {
        self.rot.as_ref().map(|r| r.omega.as_slice())
    }

    /// Orientations (rad) integrated from the spins (the angle in 2D; the accumulated
    /// rotation vector `sum dt omega` in 3D), when the scene has spins.
    pub fn angles(&self) -> Option<&[S::Spin]> {
        self.rot.as_ref().map(|r| r.angle.as_slice())
    }

    /// Modifies the angular velocities (rad/s). A change to a non-finite value is rolled
    /// back with [`Error::NonFinite`]; a scene without spins refuses with
    /// [`Error::UnsupportedEffect`].
    pub fn modify_spins(&mut self, f: impl FnOnce(&mut [S::Spin])) -> Result<()> {
        let Some(r) = self.rot.as_mut() else {
            return Err(Error::UnsupportedEffect {
                effect: "particle spins",
                engine: "a scene without tangential dashpots",
                hint: "declare tangential dashpots (contact::Tangential) to get spins",
            });
        };
        let backup = r.omega.clone();
        f(&mut r.omega);
        if let Some(&w) = r.omega.iter().find(|w| !w.is_finite()) {
            r.omega = backup;
            return Err(Error::NonFinite {
                what: "angular velocity",
                value: w.first_bad(),
            });
        }
        self.step_power = None;
        self.power_of_last_step = false;
        Ok(())
    }

    /// `(external power, dissipation)` of the velocities now held, from the stored
    /// normals, coefficients, loads and reactions: those of the last step while
    /// `power_of_last_step` holds, else the ones the caller refreshed.
    fn power_balance(&self) -> (f64, f64) {
        let v = self.particles.velocities();
        let c = &self.contacts;
        let mut dissipation = 0.0;
        // A periodic cell's macroscopic power: the contact forces on the affine velocities.
        let mut cell_power = 0.0;
        match self.rot.as_ref() {
            None => {
                for k in 0..c.len() {
                    let rel = self.relative_velocity(k).dot(c.normals()[k]);
                    dissipation += c.eta_hat()[k] * rel * rel;
                    if let Some(cell) = self.cell.as_ref() {
                        let lr = cell.affine_velocity(cell.branches[k]);
                        cell_power += c.eta_hat()[k] * rel * c.normals()[k].dot(lr);
                    }
                }
            }
            Some(r) => {
                for k in 0..c.len() {
                    let e = c.eta_hat()[k];
                    let d = self.dashpot(r, k);
                    dissipation += e * d.vn * d.vn + r.beta * e * d.slip * d.slip;
                    if let Some(cell) = self.cell.as_ref() {
                        cell_power += d.force.dot(cell.affine_velocity(cell.branches[k]));
                    }
                }
            }
        }
        let mut external_power: f64 = self.f_ext.iter().zip(v).map(|(f, u)| f.dot(*u)).sum();
        external_power += cell_power;
        for g in Group::ALL {
            let (gi, m) = (g.index(), self.motions[g.index()]);
            if let Some(vy) = m.prescribed_axial() {
                external_power += self.last.reaction[gi] * vy;
            }
            for k in (0..S::DIM).filter(|&k| k != S::AXIS) {
                if let Some(vk) = m.prescribed_component(k) {
                    external_power += self.last.reaction_along::<S>(k, gi) * vk;
                }
            }
        }
        (external_power, dissipation)
    }

    /// Computes every observer at the current state (contact coefficients and loads
    /// refreshed for the current positions, contacts neither formed nor broken).
    ///
    /// The power balance (`external_power`, `dissipation`) pairs the velocities with the
    /// geometry, coefficients and loads they were solved with (those of the last step), so
    /// that in the inertia-free limit it closes to the solver's regularisation (model.md
    /// section 7); every other field is of the current positions.
    pub fn observe(&mut self) -> Result<Observation<S>> {
        let step_power = self.pending_step_power();
        self.prepare(false)?;
        self.power_of_last_step = false;
        let (external_power, dissipation, regularisation_dissipation) = match step_power {
            Some(pd) => pd,
            None => {
                let (p, d) = self.power_balance();
                (p, d, 0.0)
            }
        };
        self.step_power = step_power;
        self.counters.stress_evaluations += 1;
        let p = &self.particles;
        let (x, v, r) = (p.positions(), p.velocities(), p.radii());
        let ext = Extent::<S>::of(x, r);
        let area = self.area();
        let (width, h, strain_rate, strain) = match self.cell.as_ref() {
            // A cell: its widths across the faces, the last step's rate and the strain
            // of its deformation gradient along the loading axis.
            Some(cell) => {
                let w = S::cell_widths(&cell.h);
                let rate = cell.rate_along(S::AXIS);
                (w.get(0), w.get(S::AXIS), rate, cell.strain_along(S::AXIS))
            }
            None => {
                let width = self.domain.periods()[0].unwrap_or(ext.width());
                let (h, hdot) = self.height();
                (width, h, hdot / h, h / self.h0 - 1.0)
            }
        };
        let c = &self.contacts;
        let mut stress = S::Matrix::default();
        for k in 0..c.len() {
            let n = c.normals()[k];
            let f = match self.rot.as_ref() {
                None => {
                    let rel = self.relative_velocity(k).dot(n);
                    n * (c.eta_hat()[k] * rel) // force on i
                }
                Some(r) => self.dashpot(r, k).force,
            };
            let rv = n * c.lengths()[k]; // the branch, through its image
            for a in 0..S::DIM {
                for b in 0..S::DIM {
                    *stress.at(a, b) += f.get(a) * rv.get(b);
                }
            }
        }
        for a in 0..S::DIM {
            for b in 0..S::DIM {
                *stress.at(a, b) /= area;
            }
        }
        let samples = (0..c.len()).map(|k| ContactSample::<S> {
            normal: c.normals()[k],
            length: c.lengths()[k],
            eta_hat: c.eta_hat()[k],
        });
        let eta_tensor = match self.rot.as_ref() {
            None => love_weber_iter(samples, area)?,
            Some(r) => love_weber_tangential_iter(samples, r.beta, area)?,
        };
        let (eta_affine, affine_lateral_ratio) = match eta_tensor.uniaxial(S::AXIS) {
            Ok(u) => (u.viscosity, u.lateral_ratio),
            Err(_) => (f64::NAN, f64::NAN),
        };
        let axial_stress = self
            .loadings
            .iter()
            .find_map(|l| l.axial_stress())
            .unwrap_or(stress.get(S::AXIS, S::AXIS));
        let l = match self.cell.as_ref() {
            // A cell's velocities are the fluctuations: its gradient is the step's rate.
            Some(cell) => {
                let mut m = S::Matrix::default();
                for k in 0..S::DIM {
                    *m.at(k, k) = cell.rate_along(k);
                }
                m
            }
            None => affine_fit::<S::Vector>(x, v),
        };
        // The mean of the lateral diagonal components of L (L_xx in 2D).
        let mut lateral = (0..S::DIM).filter(|&k| k != S::AXIS);
        let first = lateral.next().map_or(0.0, |k| l.get(k, k));
        let (sum, count) = lateral.fold((first, 1.0), |(s, c), k| (s + l.get(k, k), c + 1.0));
        let l_lateral = sum / count;
        let zc = c.coordination(x.len());
        let obs = Observation {
            time: self.time,
            step: self.counters.steps,
            height: h,
            width,
            area,
            strain,
            strain_rate,
            axial_stress,
            eta_meas: axial_stress / strain_rate,
            // A domain periodic along x (and y) keeps its width: no lateral strain.
            lateral_ratio: match self.domain {
                Domain::Bounded | Domain::Periodic(_) => -l_lateral / strain_rate,
                Domain::PeriodicX { .. } | Domain::PeriodicXY { .. } => 0.0,
            },
            coordination: 2.0 * c.len() as f64 / x.len() as f64,
            rattlers: zc.iter().filter(|&&z| z < 3).count(),
            gamma: self.total_mass / area,
            stress,
            eta_tensor,
            eta_affine,
            affine_lateral_ratio,
            dissipation,
            regularisation_dissipation,
            external_power,
            kinetic_energy: self.kinetic(),
        };
        self.last_observation = Some(obs.clone());
        Ok(obs)
    }

    /// The observation [`Self::observe`] last returned (`None` before the first): what a
    /// callback that holds the simulation shared, such as the `on_record` of
    /// [`crate::experiment::run_uniaxial`], reads of the record it is called for.
    pub fn last_observation(&self) -> Option<&Observation<S>> {
        self.last_observation.as_ref()
    }
}

/// A pool of `threads` worker threads (none for 1).
///
/// Errors: [`Error::InvalidCount`] for 0, [`Error::ThreadPool`] when the pool cannot
/// start.
fn thread_pool(threads: usize) -> Result<Option<Arc<rayon::ThreadPool>>> {
    match threads {
        0 => Err(Error::InvalidCount {
            what: "worker threads",
            value: 0,
            requirement: ">= 1",
        }),
        1 => Ok(None),
        n => Ok(Some(Arc::new(
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| Error::ThreadPool {
                    reason: e.to_string(),
                })?,
        ))),
    }
}

/// The first particle whose position or velocity is not finite (threaded in fixed order
/// above 16,384 particles: the same answer for any thread count). Kept out of line: the
/// step's own loops then keep their registers.
#[inline(never)]
fn first_non_finite<V: Vector>(
    xs: &[V],
    vs: &[V],
    pool: Option<&rayon::ThreadPool>,
) -> Option<usize> {
    let bad = |(i, (x, v)): (usize, (&V, &V))| (!(x.is_finite() && v.is_finite())).then_some(i);
    match pool.filter(|_| xs.len() >= 16_384) {
        Some(pool) => pool.install(|| {
            use rayon::prelude::*;
            xs.par_iter()
                .zip(vs.par_iter())
                .enumerate()
                .filter_map(bad)
                .min()
        }),
        None => xs.iter().zip(vs).enumerate().find_map(bad),
    }
}

/// Kinetic energy `sum m |v|^2 / 2`.
fn kinetic_energy<V: Vector>(m: &[f64], v: &[V]) -> f64 {
    m.iter()
        .zip(v)
        .map(|(mi, u)| 0.5 * mi * u.length_squared())
        .sum()
}

/// Linear momentum, angular momentum about the origin, and their scales `sum m |v|`,
/// `sum m |x| |v|`.
#[cfg(debug_assertions)]
fn momenta<S: Space>(
    x: &[S::Vector],
    v: &[S::Vector],
    m: &[f64],
) -> (S::Vector, S::Spin, f64, f64) {
    let mut p = S::Vector::ZERO;
    let mut l = S::Spin::ZERO;
    let (mut s, mut sl) = (0.0, 0.0);
    for ((xi, vi), mi) in x.iter().zip(v).zip(m) {
        p += *vi * *mi;
        l += S::moment(*xi, *vi) * *mi;
        s += mi * vi.length();
        sl += mi * xi.length() * vi.length();
    }
    (p, l, s, sl)
}

/// Debug builds: the state before a step that the invariants after it compare with.
#[cfg(debug_assertions)]
struct DebugBefore<S: Space> {
    v: Vec<S::Vector>,
    omega: Option<Vec<S::Spin>>,
    kinetic: f64,
    start_power: Option<(f64, f64)>,
    free: bool,
    momentum: (S::Vector, S::Spin, f64, f64),
}

/// Moves `q` into `[0, W)` along each periodic axis of `p`; returns the whole periods it
/// moved by (as an image shift).
fn wrap_into<S: Space>(q: &mut S::Vector, p: Periods) -> S::Image {
    let mut k = [0i32; 2];
    for (a, w) in p.0.iter().enumerate() {
        let Some(w) = *w else { continue };
        let mut v = q.get(a);
        let n = (v / w).floor();
        v -= n * w;
        k[a] = n as i32;
        if v >= w {
            v -= w;
            k[a] += 1;
        }
        q.set(a, v);
    }
    Periods::image::<S>(k)
}

/// Every pair touching through its nearest image in a domain periodic along x (and y).
fn detect_periodic<S: Space>(x: &[S::Vector], radii: &[f64], p: Periods) -> ContactList<S> {
    let rmax = radii.iter().cloned().fold(0.0, f64::max);
    let mut pairs = vec![];
    crate::contact::periodic_pairs::<S>(x, p, 2.0 * rmax, |i, j, k, d2| {
        let t = radii[i as usize] + radii[j as usize];
        if d2 <= t * t {
            pairs.push((i, j, k));
        }
    });
    pairs.sort_unstable();
    let mut list = ContactList {
        periodic: crate::contact::Periodicity::Lateral(p),
        ..ContactList::empty()
    };
    for (i, j, k) in pairs {
        let (i, j) = (i as usize, j as usize);
        list.push_image_unchecked(i, j, radii[i] + radii[j], Periods::image::<S>(k));
    }
    list
}
