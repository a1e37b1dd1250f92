//! Observers of a [`Simulation`]: stress, `eta_meas`, the Love-Weber tensor, dissipation
//! and the power balance (eq. 10), run only when called.

use super::*;

impl<S: Space, T: ParticleStorage<S>> Simulation<T, S> {
    /// `(external power, dissipation)` of the velocities now held, from the stored
    /// normals, coefficients, loads and reactions: those of the last step while
    /// `power_of_last_step` holds, else the ones the caller refreshed.
    pub(super) fn power_balance(&self) -> (f64, f64) {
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
