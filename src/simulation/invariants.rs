//! Debug builds: the invariants `Simulation::step` checks after every step (positive
//! dashpots, the scheme's discrete energy identity, momenta without load; docs/testing.md).

use super::*;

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
pub(super) struct DebugBefore<S: Space> {
    v: Vec<S::Vector>,
    omega: Option<Vec<S::Spin>>,
    kinetic: f64,
    start_power: Option<(f64, f64)>,
    free: bool,
    momentum: (S::Vector, S::Spin, f64, f64),
}

impl<S: Space, T: ParticleStorage<S>> Simulation<T, S> {
    /// Debug builds: what the invariants after the step compare with.
    #[cfg(debug_assertions)]
    pub(super) fn debug_before_step(&self, geometry_fresh: bool) -> DebugBefore<S> {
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
    pub(super) fn debug_after_step(&self, before: DebugBefore<S>) {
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
}
