//! `SimulationBuilder`: particles, domain, contact rule, law, integrator, loadings and
//! threads, validated together by [`SimulationBuilder::build`]; one builder for every
//! domain (a periodic cell is declared on it with `control` and `calibration`).

use super::*;

/// Builds a [`Simulation`]: particles, domain, contact rule, law, integrator, loadings
/// (bounded domains) or the macroscopic control and calibration (a periodic cell).
pub struct SimulationBuilder<T: ParticleStorage<S>, S: Space = D2> {
    pub(super) particles: T,
    pub(super) rule: ContactRule,
    pub(super) law: Option<Box<dyn ContactLaw<S>>>,
    pub(super) integrator: Option<Box<dyn Integrator<S>>>,
    pub(super) loadings: Vec<Box<dyn Loading<S>>>,
    pub(super) contacts: Option<ContactList<S>>,
    pub(super) threads: usize,
    pub(super) domain: Domain<S>,
    pub(super) control: Option<MacroControl<S>>,
    pub(super) calibration: Option<Box<dyn CellCalibration<S>>>,
    /// A periodic assembly's own fractional coordinates ([`Simulation::periodic`]).
    pub(super) fractional: Option<Vec<S::Vector>>,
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
    pub fn law(self, law: impl ContactLaw<S> + 'static) -> Self {
        self.law_boxed(Box::new(law))
    }
    /// The contact law, already boxed (to choose a law at run time).
    pub fn law_boxed(mut self, law: Box<dyn ContactLaw<S>>) -> Self {
        self.law = Some(law);
        self
    }
    /// The integrator (default: explicit, adaptive at half the stability bound).
    pub fn integrator(self, integrator: impl Integrator<S> + 'static) -> Self {
        self.integrator_boxed(Box::new(integrator))
    }
    /// The integrator, already boxed.
    pub fn integrator_boxed(mut self, integrator: Box<dyn Integrator<S>>) -> Self {
        self.integrator = Some(integrator);
        self
    }
    /// Adds a loading.
    pub fn loading(self, loading: impl Loading<S> + 'static) -> Self {
        self.loading_boxed(Box::new(loading))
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
        check_motions(&self.loadings)?;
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
        let rot = law
            .tangential_ratio()
            .map(|beta| Rotation::at_rest(particles.masses(), particles.radii(), beta));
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
            undo: Undo::default(),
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
