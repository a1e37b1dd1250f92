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

mod builder;
mod checkpoint;
mod invariants;
mod observe;

pub use builder::SimulationBuilder;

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
    /// What a failed step puts back (buffers kept between steps).
    undo: Undo<S>,
}

/// The state a step changes before it can fail (positions, velocities, spins, the
/// cell's `h` and fractional coordinates), saved before each step of an integrator that
/// does not declare [`Integrator::atomic_steps`] (into buffers kept between steps), and
/// put back when the step returns an error.
struct Undo<S: Space> {
    x: Vec<S::Vector>,
    v: Vec<S::Vector>,
    omega: Vec<S::Spin>,
    angle: Vec<S::Spin>,
    s: Vec<S::Vector>,
    h: Option<S::CellMatrix>,
}

impl<S: Space> Default for Undo<S> {
    fn default() -> Self {
        Self {
            x: Vec::new(),
            v: Vec::new(),
            omega: Vec::new(),
            angle: Vec::new(),
            s: Vec::new(),
            h: None,
        }
    }
}

impl<S: Space> Undo<S> {
    fn save<T: ParticleStorage<S>>(
        &mut self,
        p: &T,
        rot: Option<&Rotation<S>>,
        cell: Option<&CellState<S>>,
    ) {
        fn copy<V: Copy>(to: &mut Vec<V>, from: &[V]) {
            to.clear();
            to.extend_from_slice(from);
        }
        copy(&mut self.x, p.positions());
        copy(&mut self.v, p.velocities());
        if let Some(r) = rot {
            copy(&mut self.omega, &r.omega);
            copy(&mut self.angle, &r.angle);
        }
        self.h = cell.map(|c| {
            copy(&mut self.s, &c.s);
            c.h
        });
    }

    fn restore<T: ParticleStorage<S>>(
        &self,
        p: &mut T,
        rot: Option<&mut Rotation<S>>,
        cell: Option<&mut CellState<S>>,
    ) {
        let k = p.split_mut();
        k.x.copy_from_slice(&self.x);
        k.v.copy_from_slice(&self.v);
        if let Some(r) = rot {
            r.omega.copy_from_slice(&self.omega);
            r.angle.copy_from_slice(&self.angle);
        }
        if let (Some(c), Some(h)) = (cell, self.h) {
            c.h = h;
            c.s.copy_from_slice(&self.s);
        }
    }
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

impl<S: Space> Rotation<S> {
    /// Particles at rest, unrotated, with the moments of inertia of their masses and radii
    /// (`S::INERTIA_FACTOR m a^2`), and tangential ratio `beta`.
    fn at_rest(masses: &[f64], radii: &[f64], beta: f64) -> Self {
        let n = masses.len();
        let inertia = masses.iter().zip(radii);
        Self {
            omega: vec![S::Spin::ZERO; n],
            angle: vec![S::Spin::ZERO; n],
            inertia: inertia
                .map(|(m, a)| S::INERTIA_FACTOR * m * a * a)
                .collect(),
            beta,
        }
    }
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
                self.rot = Some(Rotation::at_rest(
                    self.particles.masses(),
                    self.particles.radii(),
                    beta,
                ))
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
        // A failed step leaves the state as it was, so that the caller may change the
        // step and go on: the crate's integrators check before they write; for any other
        // the state is saved first and put back.
        let atomic = self.integrator.atomic_steps();
        if !atomic {
            self.undo
                .save(&self.particles, self.rot.as_ref(), self.cell.as_deref());
        }
        let info = match self.advance(geometry_fresh) {
            Ok(info) => info,
            Err(e) => {
                if !atomic {
                    self.undo.restore(
                        &mut self.particles,
                        self.rot.as_mut(),
                        self.cell.as_deref_mut(),
                    );
                }
                return Err(e);
            }
        };
        self.counters.steps += 1;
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

    /// Stage 7 and a cell's stage 8 of [`Self::step`]: the integrator's step, the check
    /// that every position, velocity and spin is finite, and the cell's advance.
    fn advance(&mut self, geometry_fresh: bool) -> Result<StepInfo> {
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
        let step = self.counters.steps + 1;
        let (xs, vs) = (self.particles.positions(), self.particles.velocities());
        if let Some(i) = first_non_finite(xs, vs, self.pool.as_deref()) {
            let what = if vs[i].is_finite() {
                "position"
            } else {
                "velocity"
            };
            return Err(Error::NonFiniteState {
                what,
                index: i,
                step,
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
                step,
            });
        }
        if let Some(cell) = self.cell.as_mut() {
            // Stage 8 of a cell: h, s and the positions advance, the images follow (it
            // fails, on a cell that would collapse, before it changes anything).
            let p = self.particles.split_mut();
            cell.advance(info.dt, p.v, p.x, &mut self.contacts)?;
        }
        Ok(info)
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

/// Refuses two loadings that set the motion of the same group
/// ([`Loading::moved_groups`]).
fn check_motions<S: Space>(loadings: &[Box<dyn Loading<S>>]) -> Result<()> {
    let mut owner: [Option<&'static str>; 3] = [None; 3];
    for l in loadings {
        for g in l.moved_groups() {
            if let Some(first) = owner[g.index()] {
                return Err(Error::ConflictingLoadings {
                    group: g.name(),
                    first,
                    second: l.name(),
                });
            }
            owner[g.index()] = Some(l.name());
        }
    }
    Ok(())
}
