//! Implicit integrators: backward Euler and the inertia-free (creeping-flow) limit.
//!
//! Both solve one sparse symmetric positive definite system per step with faer's sparse
//! Cholesky factorisation:
//!
//! - backward Euler: `(M/dt + C) V_new = (M/dt) V_old + F_ext`, then `x += dt V_new`;
//! - inertia-free: `(C + eps diag(C)) V = F_ext`, then `x += dt V`,
//!
//! with `C` the damping matrix assembled from the contacts' `eta_hat n n^T` blocks
//! (model.md section 7). Rigid platens are reduced degrees of freedom: all members of a
//! [`GroupMotion::RigidAxial`] group share one axial unknown, the axial velocity of a
//! [`GroupMotion::PrescribedAxial`] group is known and moves to the right-hand side. The
//! symbolic analysis (pattern, fill-reducing ordering, elimination tree) is kept while the
//! contact pattern and the group motions are unchanged, and redone when contacts form or
//! break; in the steady state a step allocates nothing.

use super::{
    contact_forces, contact_forces_spin, CellScheme, CellStep, EnergyIdentity, Integrator, Scratch,
    StepInfo, StepSystem,
};
use crate::damping::{lever_arms, Dof, DofMap, OrderingPolicy, SolverStats, SparseSystem};
use crate::error::{positive, Error, Result};
use crate::grid::CellGrid;
use crate::loading::GroupMotion;
use crate::measure::platen_height;
use crate::space::{Space, Vector};
use std::collections::HashSet;

/// The reduced damping system of a bounded specimen and its factorisation, reused
/// between steps: the dof map of the group motions on the one damping layer
/// ([`crate::damping`]). Written once for every [`Space`]; its force buffers are those of
/// the dimension last stepped.
#[derive(Default)]
struct DampingSolver {
    /// Particle count, group-motion kinds, spins and dimension of the dof map.
    dof_key: Option<(usize, [u8; 3], bool, usize)>,
    /// Contact topology the slots were computed for.
    contact_key: Option<(u64, usize)>,
    /// Particle pairs the sparsity pattern covers (a superset of the contacts).
    pattern_pairs: HashSet<(u32, u32)>,
    /// The positions the pattern and its ordering were built from, flattened (a
    /// checkpoint rebuilds the same symbolic analysis from them).
    pattern_x: Vec<f64>,
    /// A checkpoint's solver state, applied at the next step (it needs that step's system).
    pending: Option<PendingState>,
    dofs: DofMap,
    sys: SparseSystem,
    rhs: Vec<f64>,
    /// The right-hand side of an inertia-free iterative solve, kept for the diagnosis of
    /// one that spends its budget (the solve overwrites `rhs` with its iterate).
    rhs_kept: Vec<f64>,
    /// Forces and torques ([`SolverForces`]).
    scratch: Scratch,
    load: Vec<f64>,
    load_rot: Vec<f64>,
    /// Dissipation of the dashpots at the last step's velocities (W per unit thickness).
    dissipation: f64,
    /// Solves so far, and where to write the system of one of them
    /// ([`InertiaFree::with_system_export`]).
    solves: u64,
    export: Option<(std::path::PathBuf, u64)>,
}

/// The per-dimension buffers of [`DampingSolver::finish`].
#[derive(Debug, Default)]
struct SolverForces<S: Space> {
    f: Vec<S::Vector>,
    torque: Vec<S::Spin>,
}

fn kind<S: Space>(m: GroupMotion<S>) -> u8 {
    match m {
        GroupMotion::Free => 0,
        GroupMotion::RigidAxial => 1,
        GroupMotion::PrescribedAxial(_) => 2,
        GroupMotion::Prescribed(_) => 3,
    }
}

/// A checkpoint's damping-solver state (see [`DampingSolver::save_state`]).
#[derive(Debug, Clone)]
struct PendingState {
    dof_key: (usize, [u8; 3], bool, usize),
    contact_key: (u64, usize),
    pairs: Vec<(u32, u32)>,
    x: Vec<f64>,
    factor: Option<(Vec<f64>, bool)>,
    warm: Vec<f64>,
}

impl DampingSolver {
    /// Writes the pattern (its pairs in order and the positions its ordering came from),
    /// the keys that keep it, the reused factor and the iterative solver's starting guess.
    fn save_state(&self, w: &mut crate::checkpoint::StateWriter) {
        let pending = self.pending.clone();
        let state = pending.or_else(|| {
            let (Some(dof_key), Some(contact_key)) = (self.dof_key, self.contact_key) else {
                return None;
            };
            let mut pairs: Vec<(u32, u32)> = self.pattern_pairs.iter().copied().collect();
            pairs.sort_unstable();
            Some(PendingState {
                dof_key,
                contact_key,
                pairs,
                x: self.pattern_x.clone(),
                factor: self.sys.factor_state(),
                warm: self.sys.warm().to_vec(),
            })
        });
        w.bool(state.is_some());
        let Some(s) = state else { return };
        let (n, k, spins, dim) = s.dof_key;
        w.u64s(&[
            n as u64,
            k[0] as u64,
            k[1] as u64,
            k[2] as u64,
            spins as u64,
            dim as u64,
        ]);
        w.u64s(&[s.contact_key.0, s.contact_key.1 as u64]);
        w.u64s(
            &s.pairs
                .iter()
                .flat_map(|&(i, j)| [i as u64, j as u64])
                .collect::<Vec<_>>(),
        );
        w.f64s(&s.x);
        w.bool(s.factor.is_some());
        if let Some((l, valid)) = &s.factor {
            w.f64s(l);
            w.bool(*valid);
        }
        w.f64s(&s.warm);
    }

    /// Reads what [`Self::save_state`] wrote; the next step rebuilds the same pattern.
    fn restore_state(&mut self, r: &mut crate::checkpoint::StateReader<'_>) -> Result<()> {
        let bad = |what: &str| Error::Checkpoint {
            what: format!("damping solver state: {what}"),
        };
        self.dof_key = None;
        self.contact_key = None;
        self.pending = None;
        if !r.bool()? {
            return Ok(());
        }
        let k = r.u64s()?;
        let c = r.u64s()?;
        let flat = r.u64s()?;
        if k.len() != 6 || c.len() != 2 || flat.len() % 2 != 0 {
            return Err(bad("malformed keys"));
        }
        let byte = |v: u64| u8::try_from(v).map_err(|_| bad("a motion kind out of range"));
        let pairs = flat
            .chunks(2)
            .map(|p| {
                Ok((
                    u32::try_from(p[0]).map_err(|_| bad("pair index"))?,
                    u32::try_from(p[1]).map_err(|_| bad("pair index"))?,
                ))
            })
            .collect::<Result<Vec<_>>>()?;
        let x = r.f64s()?;
        let factor = if r.bool()? {
            let l = r.f64s()?;
            Some((l, r.bool()?))
        } else {
            None
        };
        let warm = r.f64s()?;
        self.pending = Some(PendingState {
            dof_key: (
                k[0] as usize,
                [byte(k[1])?, byte(k[2])?, byte(k[3])?],
                k[4] != 0,
                k[5] as usize,
            ),
            contact_key: (c[0], c[1] as usize),
            pairs,
            x,
            factor,
            warm,
        });
        Ok(())
    }

    /// Rebuilds the checkpoint's pattern from its pairs and positions, then its factor and
    /// starting guess.
    fn apply_pending<S: Space>(&mut self, sys: &StepSystem<'_, S>, p: PendingState) -> Result<()> {
        let bad = |what: &str| Error::Checkpoint {
            what: format!("damping solver state: {what}"),
        };
        if p.x.len() != sys.x.len() * S::DIM || p.dof_key.0 != sys.x.len() || p.dof_key.3 != S::DIM
        {
            return Err(bad("built for another particle count or dimension"));
        }
        self.build_dofs(sys);
        let x: Vec<S::Vector> = crate::checkpoint::unflatten(&p.x);
        self.pattern_pairs = p.pairs.iter().copied().collect();
        let ordering = if self.sys.iterative.is_some() {
            OrderingPolicy::PatternOnly
        } else {
            OrderingPolicy::BestOfNestedDissectionAndAmd
        };
        self.sys.build(&self.dofs, &p.pairs, ordering, &x)?;
        self.pattern_x = p.x;
        self.rhs.resize(self.dofs.ndof, 0.0);
        self.dof_key = Some(p.dof_key);
        // Contacts that formed or broke after the checkpointed solve are left to `prepare`,
        // as the uninterrupted run leaves them.
        self.contact_key = Some(p.contact_key);
        if (sys.contacts.topology_version(), sys.contacts.len()) == p.contact_key {
            self.compute_slots(sys);
        }
        if let Some((l, valid)) = p.factor {
            self.sys
                .restore_factor(l, valid)
                .map_err(|_| bad("a factor of another size"))?;
        }
        self.sys.set_warm(p.warm);
        Ok(())
    }

    /// Rebuilds the dof map and the symbolic analysis if the pattern changed; refreshes
    /// the prescribed velocities in any case.
    fn prepare<S: Space>(&mut self, sys: &StepSystem<'_, S>) -> Result<()> {
        if let Some(p) = self.pending.take() {
            self.apply_pending(sys, p)?;
        }
        let n = sys.x.len();
        let kinds = [
            kind(sys.motions[0]),
            kind(sys.motions[1]),
            kind(sys.motions[2]),
        ];
        let key = (n, kinds, sys.spins.is_some(), S::DIM);
        if self.dof_key != Some(key) {
            self.build_dofs(sys);
            self.build_pattern(sys)?;
            self.dof_key = Some(key);
        }
        let ckey = (sys.contacts.topology_version(), sys.contacts.len());
        if self.contact_key != Some(ckey) {
            let c = sys.contacts;
            let covered = (0..c.len()).all(|k| {
                let (i, j) = (c.first()[k], c.second()[k]);
                self.pattern_pairs.contains(&(i.min(j), i.max(j)))
            });
            // A new pattern comes with its slots; else only the contacts that changed
            // are looked up.
            if !covered || !self.update_slots(sys) {
                self.build_pattern(sys)?;
            }
            self.contact_key = Some(ckey);
        }
        let c = self.dofs.comps;
        for i in 0..n {
            let m = sys.motions[sys.groups[i].index()];
            if let (Dof::Fixed(_), Some(v)) = (self.dofs.get(i, S::AXIS), m.prescribed_axial()) {
                self.dofs.dof[c * i + S::AXIS] = Dof::Fixed(v);
            }
            for k in (0..S::DIM).filter(|&k| k != S::AXIS) {
                if let (Dof::Fixed(_), Some(v)) = (self.dofs.get(i, k), m.prescribed_component(k)) {
                    self.dofs.dof[c * i + k] = Dof::Fixed(v);
                }
            }
        }
        Ok(())
    }

    /// Unknowns: every particle's velocity along each lateral axis in turn (`0..N` for x
    /// when no wall prescribes them), then in particle order the axial velocity of each
    /// free particle and one per rigid group, then (with spins) every particle's spin
    /// components.
    fn build_dofs<S: Space>(&mut self, sys: &StepSystem<'_, S>) {
        let n = sys.x.len();
        let d = &mut self.dofs;
        let spins = sys.spins.is_some();
        let dim = S::DIM;
        let sd = <S::Spin as Vector>::DIM;
        d.dim = dim;
        d.comps = if spins { dim + sd } else { dim };
        let c = d.comps;
        d.dof.clear();
        d.dof.resize(n * c, Dof::Fixed(0.0));
        let mut next = 0u32;
        let mut fresh = || {
            next += 1;
            next - 1
        };
        for k in (0..dim).filter(|&k| k != S::AXIS) {
            for i in 0..n {
                d.dof[c * i + k] = match sys.motions[sys.groups[i].index()].prescribed_component(k)
                {
                    Some(v) => Dof::Fixed(v),
                    None => Dof::Free(fresh()),
                };
            }
        }
        let mut group_dof = [None::<u32>; 3];
        for i in 0..n {
            let g = sys.groups[i].index();
            d.dof[c * i + S::AXIS] = match sys.motions[g] {
                GroupMotion::Free => Dof::Free(fresh()),
                GroupMotion::RigidAxial => Dof::Free(*group_dof[g].get_or_insert_with(&mut fresh)),
                GroupMotion::PrescribedAxial(v) => Dof::Fixed(v),
                GroupMotion::Prescribed(v) => Dof::Fixed(v.get(S::AXIS)),
            };
        }
        if spins {
            for i in 0..n {
                for q in 0..sd {
                    d.dof[c * i + dim + q] = Dof::Free(fresh());
                }
            }
        }
        d.ndof = fresh() as usize;
        d.finish(sys.masses, sys.spins.as_ref().map(|s| s.inertia));
    }

    /// Sparsity pattern and symbolic analysis for the current contacts plus every pair
    /// within `(a_i + a_j)(1 + PATTERN_MARGIN)`, so that contacts forming nearby keep the
    /// symbolic analysis valid.
    fn build_pattern<S: Space>(&mut self, sys: &StepSystem<'_, S>) -> Result<()> {
        const PATTERN_MARGIN: f64 = 0.25;
        let t = std::time::Instant::now();
        let c = sys.contacts;
        self.pattern_pairs.clear();
        for k in 0..c.len() {
            let (i, j) = (c.first()[k], c.second()[k]);
            self.pattern_pairs.insert((i.min(j), i.max(j)));
        }
        let rmax = sys.radii.iter().cloned().fold(0.0, f64::max);
        let grid = CellGrid::<S>::build(sys.x, 2.0 * rmax * (1.0 + PATTERN_MARGIN));
        let pp = &mut self.pattern_pairs;
        grid.for_each_pair(sys.x, |i, j, d2| {
            let reach = (sys.radii[i] + sys.radii[j]) * (1.0 + PATTERN_MARGIN);
            if d2 <= reach * reach {
                pp.insert((i.min(j) as u32, i.max(j) as u32));
            }
        });
        let mut pairs: Vec<(u32, u32)> = self.pattern_pairs.iter().copied().collect();
        // In a fixed order (the set's is per process), which a checkpoint can repeat.
        pairs.sort_unstable();
        self.pattern_x.clear();
        self.pattern_x
            .extend(sys.x.iter().flat_map(|p| (0..S::DIM).map(|k| p.get(k))));
        self.sys.stats.symbolic_s += t.elapsed().as_secs_f64();
        let ordering = if self.sys.iterative.is_some() {
            OrderingPolicy::PatternOnly
        } else {
            OrderingPolicy::BestOfNestedDissectionAndAmd
        };
        self.sys.build(&self.dofs, &pairs, ordering, sys.x)?;
        self.rhs.resize(self.dofs.ndof, 0.0);
        self.compute_slots(sys);
        Ok(())
    }

    fn compute_slots<S: Space>(&mut self, sys: &StepSystem<'_, S>) {
        let c = sys.contacts;
        self.sys.compute_slots(
            &self.dofs,
            (0..c.len()).map(|k| (c.first()[k] as usize, c.second()[k] as usize)),
        );
    }

    /// [`SparseSystem::update_slots`] for the current contacts; false when one is outside
    /// the pattern.
    fn update_slots<S: Space>(&mut self, sys: &StepSystem<'_, S>) -> bool {
        let c = sys.contacts;
        self.sys.update_slots(
            &self.dofs,
            (0..c.len()).map(|k| (c.first()[k] as usize, c.second()[k] as usize)),
        )
    }

    /// Assembles `mass_scale M + C` and the right-hand side
    /// `mass_scale M V_old + F_ext - C_free,fixed V_fixed`.
    fn assemble<S: Space>(&mut self, sys: &StepSystem<'_, S>, mass_scale: f64) {
        let t = std::time::Instant::now();
        self.assemble_inner(sys, mass_scale);
        self.sys.stats.assemble_s += t.elapsed().as_secs_f64();
    }

    fn assemble_inner<S: Space>(&mut self, sys: &StepSystem<'_, S>, mass_scale: f64) {
        let s = &mut self.sys;
        s.values.fill(0.0);
        self.rhs.fill(0.0);
        for d in 0..self.dofs.ndof {
            s.values[s.diag[d]] += mass_scale * self.dofs.mass[d];
        }
        let c = sys.contacts;
        let comps = self.dofs.comps;
        let ww = 4 * comps * comps;
        let mut b = [0.0; 144];
        match sys.spins.as_ref() {
            None => {
                for k in 0..c.len() {
                    let pair = (c.first()[k] as usize, c.second()[k] as usize);
                    S::block(
                        comps,
                        c.normals()[k],
                        c.eta_hat()[k],
                        0.0,
                        [0.0; 2],
                        false,
                        &mut b,
                    );
                    s.add_block(&self.dofs, k, pair, &b[..ww], &mut self.rhs);
                }
            }
            Some(sp) => {
                for k in 0..c.len() {
                    let (i, j) = (c.first()[k] as usize, c.second()[k] as usize);
                    let (en, l) = (c.eta_hat()[k], c.lengths()[k]);
                    let arms = lever_arms(l, sys.radii[i], sys.radii[j]);
                    S::block(comps, c.normals()[k], en, sp.beta * en, arms, false, &mut b);
                    s.add_block(&self.dofs, k, (i, j), &b[..ww], &mut self.rhs);
                }
                for i in 0..sys.x.len() {
                    for q in 0..<S::Spin as Vector>::DIM {
                        if let Dof::Free(d) = self.dofs.get(i, S::DIM + q) {
                            self.rhs[d as usize] += mass_scale * sp.inertia[i] * sp.omega[i].get(q);
                        }
                    }
                }
            }
        }
        for i in 0..sys.x.len() {
            let m = sys.masses[i] * mass_scale;
            let fe = sys.f_ext.get(i).copied().unwrap_or(S::Vector::ZERO);
            for k in 0..S::DIM {
                if let Dof::Free(d) = self.dofs.get(i, k) {
                    self.rhs[d as usize] += m * sys.v[i].get(k) + fe.get(k);
                }
            }
        }
    }

    /// Writes the system of solve number `solve` to `dir` (`with_system_export`).
    fn export_at(&mut self, dir: std::path::PathBuf, solve: u64) -> Result<()> {
        crate::error::at_least_one("exported solve (1 = the first)", solve as usize)?;
        self.export = Some((dir, solve));
        Ok(())
    }

    /// Solves the assembled system (factor reuse where enabled); the solution is in `rhs`.
    /// The solve [`InertiaFree::with_system_export`] names first writes its system, its
    /// right-hand side and the rigid modes at positions `x` ([`crate::damping::market`]).
    fn solve<S: Space>(&mut self, x: &[S::Vector]) -> Result<()> {
        self.solves += 1;
        if let Some((dir, _)) = self.export.as_ref().filter(|e| e.1 == self.solves) {
            let lower = self.sys.lower().ok_or(Error::NotFactorised {
                what: "system export before the pattern is built",
            })?;
            crate::damping::market::write_system::<S>(dir, lower, &self.rhs, &self.dofs, x)?;
        }
        self.sys.solve(&mut self.rhs)
    }

    /// Component `p` of particle `i` from the solution in `rhs` (prescribed ones as given).
    fn solved(&self, i: usize, p: usize) -> f64 {
        match self.dofs.get(i, p) {
            Dof::Free(d) => self.rhs[d as usize],
            Dof::Fixed(v) => v,
        }
    }

    /// Velocity of particle `i` from the solution in `rhs`.
    fn solved_velocity<V: Vector>(&self, i: usize) -> V {
        V::from_fn(|p| self.solved(i, p))
    }

    /// Spin of particle `i` from the solution in `rhs` (scenes with spins).
    fn solved_spin<S: Space>(&self, i: usize) -> S::Spin {
        S::Spin::from_fn(|q| self.solved(i, S::DIM + q))
    }

    /// Writes the solution into the velocities, advances the positions, and returns the
    /// report (explicit bound of the new state and the reactions of prescribed groups).
    fn finish<S: Space>(
        &mut self,
        mut sys: StepSystem<'_, S>,
        dt: f64,
        mass_scale: f64,
    ) -> Result<StepInfo> {
        let mut scratch = std::mem::take(&mut self.scratch);
        let r = self.finish_with(scratch.get::<SolverForces<S>>(), &mut sys, dt, mass_scale);
        self.scratch = scratch;
        r
    }

    fn finish_with<S: Space>(
        &mut self,
        bufs: &mut SolverForces<S>,
        sys: &mut StepSystem<'_, S>,
        dt: f64,
        mass_scale: f64,
    ) -> Result<StepInfo> {
        let n = sys.x.len();
        let ax = S::AXIS;
        let mut v_old = [S::Vector::ZERO; 3];
        let mut my = [0.0; 3];
        for i in 0..n {
            let g = sys.groups[i].index();
            for k in 0..S::DIM {
                v_old[g].set(k, v_old[g].get(k) + sys.masses[i] * sys.v[i].get(k));
            }
            my[g] += sys.masses[i];
        }
        // The solution is checked before anything is written: a step that fails leaves
        // the velocities, spins and positions as they were.
        if let Some(i) = (0..n).find(|&i| !self.solved_velocity::<S::Vector>(i).is_finite()) {
            return Err(Error::NonFiniteState {
                what: "velocity (implicit solve)",
                index: i,
                step: 0,
            });
        }
        if sys.spins.is_some() {
            if let Some(i) = (0..n).find(|&i| !self.solved_spin::<S>(i).is_finite()) {
                return Err(Error::NonFiniteState {
                    what: "spin (implicit solve)",
                    index: i,
                    step: 0,
                });
            }
        }
        for i in 0..n {
            sys.v[i] = self.solved_velocity(i);
        }
        bufs.f.resize(n, S::Vector::ZERO);
        self.load.resize(n, 0.0);
        let mut bound = f64::INFINITY;
        if let Some(sp) = sys.spins.as_mut() {
            for i in 0..n {
                sp.omega[i] = self.solved_spin::<S>(i);
            }
            bufs.torque.resize(n, S::Spin::ZERO);
            self.load_rot.resize(n, 0.0);
            contact_forces_spin(
                sys.contacts,
                sys.radii,
                sys.v,
                sp.omega,
                sp.beta,
                &mut bufs.f,
                &mut bufs.torque,
                &mut self.load,
                &mut self.load_rot,
            );
            let rot: f64 = bufs
                .torque
                .iter()
                .zip(sp.omega.iter())
                .map(|(t, w)| t.dot(*w))
                .sum();
            for i in 0..n {
                if self.load_rot[i] > 0.0 {
                    bound = bound.min(sp.inertia[i] / self.load_rot[i]);
                }
                sp.angle[i] += sp.omega[i] * dt;
            }
            self.dissipation = -rot;
        } else {
            contact_forces(sys.contacts, sys.v, &mut bufs.f, &mut self.load);
            self.dissipation = 0.0;
        }
        // Power of the contact forces on the particles: minus the dissipation.
        self.dissipation -= bufs
            .f
            .iter()
            .zip(sys.v.iter())
            .map(|(f, v)| f.dot(*v))
            .sum::<f64>();
        let mut info = StepInfo {
            dt,
            ..StepInfo::default()
        };
        let mut fsum = [S::Vector::ZERO; 3];
        for i in 0..n {
            if self.load[i] > 0.0 {
                bound = bound.min(sys.masses[i] / self.load[i]);
            }
            let g = sys.groups[i].index();
            let fe = sys.f_ext.get(i).copied().unwrap_or(S::Vector::ZERO);
            let fi = bufs.f[i];
            // The axial sum first, then the lateral ones (each its own running sum).
            fsum[g].set(ax, fsum[g].get(ax) + (fi.get(ax) + fe.get(ax)));
            for k in (0..S::DIM).filter(|&k| k != ax) {
                fsum[g].set(k, fsum[g].get(k) + (fi.get(k) + fe.get(k)));
            }
        }
        for g in 0..3 {
            for k in 0..S::DIM {
                if let Some(v) = sys.motions[g].prescribed_component(k) {
                    // M dV/dt = F + R for the group (M/dt -> 0 in the inertia-free limit).
                    *info.reaction_mut::<S>(k, g) =
                        mass_scale * (my[g] * v - v_old[g].get(k)) - fsum[g].get(k);
                }
            }
        }
        for (x, v) in sys.x.iter_mut().zip(sys.v.iter()) {
            *x += *v * dt;
        }
        info.stable_dt = bound;
        Ok(info)
    }
}

/// Backward (implicit) Euler: `(M/dt + C) V_new = (M/dt) V_old + F_ext`,
/// `x += dt V_new`. Unconditionally stable for any `dt * eta_hat / m`; first-order
/// accurate in time. With `dt` much larger than the inertial time `m / (Z eta_hat)` it
/// tends to the inertia-free solution.
pub struct BackwardEuler {
    dt: f64,
    solver: DampingSolver,
}

impl DampingSolver {
    /// The iterative solver's settings, checked (`InertiaFree::with_iterative_solver`).
    fn set_iterative(&mut self, tol: f64, budget: usize, multigrid: bool) -> Result<()> {
        if !(tol > 0.0 && tol < 1.0) {
            return Err(Error::OutOfRange {
                what: "conjugate-gradient tolerance (relative residual)",
                value: tol,
                range: "(0, 1)",
            });
        }
        crate::error::at_least_one("conjugate-gradient iteration budget", budget)?;
        self.sys.iterative = Some((tol, budget));
        self.sys.multigrid = multigrid;
        Ok(())
    }

    /// A periodic cell's step closes its macroscopic unknowns through a Schur complement
    /// over one factorisation (`periodic::closure`): the iterative solvers do not serve
    /// it, and a cell given one refuses rather than ignoring the setting.
    fn check_cell(&self) -> Result<()> {
        match self.sys.iterative {
            Some(_) => Err(Error::UnsupportedEffect {
                effect: "the iterative solver",
                engine: "a periodic cell's implicit step (its macroscopic closure is solved through one factorisation)",
                hint: "leave the solver at its default (the sparse Cholesky factorisation) for periodic cells",
            }),
            None => Ok(()),
        }
    }

    /// Relative tolerance of the energy identity of a step solved here: round-off of a
    /// direct solve, or the conjugate-gradient tolerance when the factor is reused.
    fn identity_tolerance(&self) -> f64 {
        match self.sys.iterative {
            Some((tol, _)) => (1e3 * tol).max(1e-9),
            None => self.sys.reuse_tol.map_or(1e-9, |t| (1e3 * t).max(1e-9)),
        }
    }
}

impl std::fmt::Debug for DampingSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DampingSolver")
            .field("unknowns", &self.dofs.ndof)
            .field("system", &self.sys)
            .finish_non_exhaustive()
    }
}

impl std::fmt::Debug for BackwardEuler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BackwardEuler")
            .field("dt", &self.dt)
            .field("solver", &self.solver)
            .finish()
    }
}

impl std::fmt::Debug for InertiaFree {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InertiaFree")
            .field("control", &self.control)
            .field("regularisation", &self.eps)
            .field("current_increment", &self.current)
            .field("solver", &self.solver)
            .finish_non_exhaustive()
    }
}

impl BackwardEuler {
    /// Fixed step `dt` (s).
    pub fn new(dt: f64) -> Result<Self> {
        positive("time step dt", dt)?;
        Ok(Self {
            dt,
            solver: DampingSolver::default(),
        })
    }
    /// The linear-algebra counters.
    pub fn stats(&self) -> SolverStats {
        self.solver.sys.stats
    }

    /// Reuse the last factorisation as a preconditioner for conjugate gradients (relative
    /// residual `tol`), refactorising when 8 iterations do not reach it.
    pub fn with_factor_reuse(mut self, tol: f64) -> Result<Self> {
        self.solver.sys.reuse_tol = Some(positive("conjugate-gradient tolerance", tol)?);
        Ok(self)
    }

    /// Solve every step's `(M/dt + C) V = ...` by block-Jacobi preconditioned conjugate
    /// gradients instead of a factorisation, as [`InertiaFree::with_iterative_solver`]
    /// (the same settings and errors); the mass term makes the system better conditioned
    /// than the inertia-free one, the more so the shorter `dt`.
    pub fn with_iterative_solver(mut self, tol: f64, budget: usize) -> Result<Self> {
        self.solver.set_iterative(tol, budget, false)?;
        Ok(self)
    }

    /// Same, preconditioned by the aggregation multigrid, as
    /// [`InertiaFree::with_multigrid_solver`].
    pub fn with_multigrid_solver(mut self, tol: f64, budget: usize) -> Result<Self> {
        self.solver.set_iterative(tol, budget, true)?;
        Ok(self)
    }
}

impl<S: Space> Integrator<S> for BackwardEuler {
    /// True: its errors are raised before it writes (the explicit step's bound, an
    /// implicit solve that fails or is not finite), and within the rigorous stability
    /// bound (explicit) or from a finite solve (implicit) its new state is finite.
    fn atomic_steps(&self) -> bool {
        true
    }
    fn name(&self) -> &'static str {
        "backward Euler"
    }
    // The iterative solver's products and reductions run on the pool (the same bits on
    // any thread count); the direct factorisation stays serial (measured faster here).
    fn set_thread_pool(&mut self, pool: Option<std::sync::Arc<rayon::ThreadPool>>) {
        self.solver.sys.pool = pool;
    }
    fn save_state(&mut self, w: &mut crate::checkpoint::StateWriter) {
        self.solver.save_state(w);
    }
    fn restore_state(&mut self, r: &mut crate::checkpoint::StateReader<'_>) -> Result<()> {
        self.solver.restore_state(r)
    }
    fn solver_stats(&self) -> Option<SolverStats> {
        Some(self.solver.sys.stats)
    }
    fn energy_identity(&self) -> EnergyIdentity {
        EnergyIdentity::BackwardEuler {
            tol: self.solver.identity_tolerance(),
        }
    }
    fn step(&mut self, mut sys: StepSystem<'_, S>) -> Result<StepInfo> {
        if let Some(cell) = sys.cell.take() {
            self.solver.check_cell()?;
            let scheme = CellScheme::Implicit {
                mass_over_dt: 1.0 / self.dt,
                step: CellStep::Fixed(self.dt),
            };
            return cell.step(sys, scheme);
        }
        self.solver.prepare(&sys)?;
        let s = 1.0 / self.dt;
        self.solver.assemble(&sys, s);
        self.solver.solve::<S>(sys.x)?;
        self.solver.finish(sys, self.dt, s)
    }
}

/// How the inertia-free integrator chooses its step.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum StepControl {
    /// A fixed time step (s).
    Time(f64),
    /// A fixed increment of the platen strain `|dh / h|` per step (needs Top and Bottom
    /// groups).
    Strain(f64),
    /// Strain increments adapted to a tolerance on the relative local error of the
    /// position update, estimated as `|V_n - V_(n-1)|_M / (2 |V_n|_M)` (the forward-Euler
    /// position update errs by `dt^2 dV/dt / 2`, i.e. half the velocity change of the
    /// step relative to the step's displacement; step doubling estimates the same term).
    /// The next increment is `0.9 sqrt(tol / err)` times the last, within a factor
    /// 0.2-2 and within `[min, max]`.
    Adaptive {
        /// Tolerance on the relative local error.
        tol: f64,
        /// First increment.
        initial: f64,
        /// Smallest increment.
        min: f64,
        /// Largest increment.
        max: f64,
    },
}

/// The creeping-flow limit (no inertia): `C V = F_ext` each step, then `x += dt V`.
///
/// `C` is singular for rigid-body motions, rattlers and floppy parts. The policy:
/// - a regularisation `eps diag(C)` (default `eps = 1e-9`), a drag to the lab frame
///   nine orders of magnitude weaker than the network, which removes the zero modes of
///   unloaded parts (their velocity is zero) and changes loaded motion by a relative
///   `O(eps)`;
/// - unknowns with no contact at all get velocity zero if unloaded;
/// - a part of the network that carries a net external load but touches neither the rest
///   of the specimen nor a prescribed platen ends the run with
///   [`Error::DisconnectedLoad`], never with an infinite velocity.
pub struct InertiaFree {
    control: StepControl,
    eps: f64,
    current: f64,
    /// The previous step's velocities (`Vec` of the dimension last stepped).
    v_prev: Scratch,
    checked_version: Option<(u64, usize)>,
    solver: DampingSolver,
    parent: Vec<usize>,
    /// Largest share of the power the drag may take ([`FLOPPY_FRACTION`]).
    floppy: f64,
    /// Largest displacement of a particle per step, in its radii ([`DISPLACEMENT_BOUND`]).
    displacement: f64,
}

/// Default largest displacement of any particle in one strain-controlled or adaptive
/// inertia-free step, in units of its own radius
/// ([`InertiaFree::with_displacement_bound`]). A nearly floppy particle (a sphere near the
/// surface held by three or four nearly coplanar bonds) can move far faster than the
/// platens; without the bound a step chosen from the platen strain alone lets it jump
/// through its neighbours. Half a radius: on the 4,000-sphere 3D experiment (steps of
/// `5e-3` strain, the platens moving 0.15 radii a step) a quarter radius stretched the
/// corrected tension run from 53 steps to 146; half a radius binds on one step of 54.
pub const DISPLACEMENT_BOUND: f64 = 0.5;

/// Default largest share of the external power the inertia-free regularisation drag may
/// carry before a step is refused with [`Error::FloppyLoad`]
/// ([`InertiaFree::with_floppy_tolerance`]): in a rigid network it carries `O(eps)`
/// (1e-9 by default).
pub const FLOPPY_FRACTION: f64 = 1e-3;

impl InertiaFree {
    /// With step control `control` and the default regularisation.
    pub fn new(control: StepControl) -> Result<Self> {
        let current = match control {
            StepControl::Time(dt) => positive("time step dt", dt)?,
            StepControl::Strain(de) => positive("strain increment", de)?,
            StepControl::Adaptive {
                tol,
                initial,
                min,
                max,
            } => {
                positive("tolerance", tol)?;
                positive("smallest increment", min)?;
                positive("largest increment", max)?;
                positive("first increment", initial)?;
                if !(min <= initial && initial <= max) {
                    return Err(Error::OutOfRange {
                        what: "first increment",
                        value: initial,
                        range: "[min, max]",
                    });
                }
                initial
            }
        };
        Ok(Self {
            control,
            eps: 1e-9,
            current,
            v_prev: Scratch::default(),
            checked_version: None,
            solver: DampingSolver::default(),
            parent: vec![],
            floppy: FLOPPY_FRACTION,
            displacement: DISPLACEMENT_BOUND,
        })
    }

    /// Same, with no particle moving more than `radii` of its own radius in one step
    /// under strain or adaptive control (`> 0`; default [`DISPLACEMENT_BOUND`]; infinity
    /// turns the bound off). A step the bound shortens advances the platens by less than
    /// the increment; a fixed time step ([`StepControl::Time`]) is never changed.
    pub fn with_displacement_bound(mut self, radii: f64) -> Result<Self> {
        if radii.is_nan() || radii <= 0.0 {
            return Err(Error::OutOfRange {
                what: "displacement bound (radii per step)",
                value: radii,
                range: "(0, inf]",
            });
        }
        self.displacement = radii;
        Ok(self)
    }

    /// Reuse the last factorisation as a preconditioner for conjugate gradients (relative
    /// residual `tol`, e.g. `1e-10`), refactorising when 8 iterations do not reach it. The
    /// damping matrix changes little from step to step, so a few iterations (each one
    /// triangular solve and one product with `C`) replace a numeric factorisation.
    pub fn with_factor_reuse(mut self, tol: f64) -> Result<Self> {
        self.solver.sys.reuse_tol = Some(positive("conjugate-gradient tolerance", tol)?);
        Ok(self)
    }

    /// Writes the damping system of solve number `solve` (1 = the first step's) to `dir`
    /// as Matrix Market files, `system.mtx`, `rhs.mtx` and `modes.mtx` (the matrix's lower
    /// triangle, the right-hand side and the assembly's rigid-body motions as unknowns:
    /// [`crate::damping::market`]), just before it is solved, so that an outside solver
    /// can be measured on the very systems the crate solves. The step then goes on as
    /// usual; a write that fails ends the step with [`Error::Io`] naming the path.
    ///
    /// Errors: `solve` 0 ([`Error::InvalidCount`]).
    pub fn with_system_export(
        mut self,
        dir: impl Into<std::path::PathBuf>,
        solve: u64,
    ) -> Result<Self> {
        self.solver.export_at(dir.into(), solve)?;
        Ok(self)
    }

    /// Solve every step by block-Jacobi preconditioned conjugate gradients instead of a
    /// sparse Cholesky factorisation, to the relative residual `tol` (`0 < tol < 1`, e.g.
    /// `1e-8`) within `budget` iterations (`>= 1`), each step starting from the last
    /// step's velocities, on the simulation's threads (the same bits on any count). Memory
    /// of order the matrix's entries (no factor, no symbolic analysis): the solver for 3D
    /// systems whose factor does not fit (docs/performance.md). A step that does not
    /// converge ends with [`Error::NotConverged`], or with [`Error::FloppyLoad`] where the
    /// regularisation drag already takes more than the floppy tolerance of the power its
    /// last iterate draws (a loaded mechanism, whose velocity lies `1 / eps` out).
    ///
    /// A periodic cell's step does not take it: its first step ends with
    /// [`Error::UnsupportedEffect`].
    pub fn with_iterative_solver(mut self, tol: f64, budget: usize) -> Result<Self> {
        self.solver.set_iterative(tol, budget, false)?;
        Ok(self)
    }

    /// Solve every step by conjugate gradients preconditioned with aggregation algebraic
    /// multigrid (the rigid motions as its near-null space, Chebyshev smoothing;
    /// `damping::amg`'s docs give the construction), to the relative residual `tol`
    /// (`0 < tol < 1`) within `budget` iterations (`>= 1`), from the last step's
    /// velocities, on the simulation's threads (the same bits on any count). The
    /// hierarchy is built anew every step from the current matrix, so a restart continues
    /// with the same bits. Its iteration count grows far more slowly with the specimen
    /// than block Jacobi's ([`Self::with_iterative_solver`]): 32 / 41 / 67 against
    /// 246 / 343 / 543 iterations a step at 1e4 / 3e4 / 1e5 spheres (docs/performance.md,
    /// "A polynomial smoother"). A step that does not converge ends with
    /// [`Error::NotConverged`] (or [`Error::FloppyLoad`], as the block-Jacobi solver).
    pub fn with_multigrid_solver(mut self, tol: f64, budget: usize) -> Result<Self> {
        self.solver.set_iterative(tol, budget, true)?;
        Ok(self)
    }

    /// Same, refusing a step when the regularisation drag takes more than `fraction` of
    /// the external power (`0 < fraction <= 1`; default [`FLOPPY_FRACTION`]; 1 never
    /// refuses, for timing a scene whose loads drive a mechanism).
    pub fn with_floppy_tolerance(mut self, fraction: f64) -> Result<Self> {
        if !(fraction > 0.0 && fraction <= 1.0) {
            return Err(Error::OutOfRange {
                what: "floppy tolerance (share of the external power)",
                value: fraction,
                range: "(0, 1]",
            });
        }
        self.floppy = fraction;
        Ok(self)
    }

    /// Same, with regularisation `eps` (relative to the diagonal of `C`, `> 0`).
    pub fn with_regularisation(mut self, eps: f64) -> Result<Self> {
        self.eps = positive("regularisation", eps)?;
        Ok(self)
    }

    /// The linear-algebra counters.
    pub fn stats(&self) -> SolverStats {
        self.solver.sys.stats
    }

    /// The current strain increment (adaptive and strain control) or time step.
    pub fn current_increment(&self) -> f64 {
        self.current
    }

    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }

    /// Refuses a loaded part of the network that has no support.
    fn check_connected<S: Space>(&mut self, sys: &StepSystem<'_, S>) -> Result<()> {
        let key = (sys.contacts.topology_version(), sys.contacts.len());
        if self.checked_version == Some(key) || sys.f_ext.is_empty() {
            return Ok(());
        }
        let n = sys.x.len();
        self.parent.clear();
        self.parent.extend(0..n);
        let p = &mut self.parent;
        let c = sys.contacts;
        for k in 0..c.len() {
            let (a, b) = (
                Self::find(p, c.first()[k] as usize),
                Self::find(p, c.second()[k] as usize),
            );
            p[a] = b;
        }
        // Rigid and prescribed groups tie their members together.
        let mut rep = [None::<usize>; 3];
        for i in 0..n {
            let g = sys.groups[i].index();
            if sys.motions[g] != GroupMotion::Free {
                match rep[g] {
                    None => rep[g] = Some(i),
                    Some(r) => {
                        let (a, b) = (Self::find(p, i), Self::find(p, r));
                        p[a] = b;
                    }
                }
            }
        }
        let mut net = vec![S::Vector::ZERO; n];
        let mut size = vec![0usize; n];
        let mut anchored = vec![false; n];
        let mut scale = 0.0;
        for i in 0..n {
            let r = Self::find(p, i);
            net[r] += sys.f_ext[i];
            size[r] += 1;
            scale += sys.f_ext[i].length();
            if matches!(
                sys.motions[sys.groups[i].index()],
                GroupMotion::PrescribedAxial(_) | GroupMotion::Prescribed(_)
            ) {
                anchored[r] = true;
            }
        }
        for i in 0..n {
            let r = Self::find(p, i);
            if !anchored[r] && net[r].length() > 1e-9 * scale && sys.f_ext[i] != S::Vector::ZERO {
                return Err(Error::DisconnectedLoad {
                    particle: i,
                    size: size[r],
                    net: net[r].length(),
                });
            }
        }
        self.checked_version = Some(key);
        Ok(())
    }
}

impl<S: Space> Integrator<S> for InertiaFree {
    /// True: its errors are raised before it writes (the explicit step's bound, an
    /// implicit solve that fails or is not finite), and within the rigorous stability
    /// bound (explicit) or from a finite solve (implicit) its new state is finite.
    fn atomic_steps(&self) -> bool {
        true
    }
    fn name(&self) -> &'static str {
        "inertia-free"
    }
    // The iterative solver's products and reductions run on the pool (the same bits on
    // any thread count); the direct factorisation stays serial (measured faster here).
    fn set_thread_pool(&mut self, pool: Option<std::sync::Arc<rayon::ThreadPool>>) {
        self.solver.sys.pool = pool;
    }
    fn save_state(&mut self, w: &mut crate::checkpoint::StateWriter) {
        w.f64(self.current);
        self.solver.save_state(w);
    }
    fn restore_state(&mut self, r: &mut crate::checkpoint::StateReader<'_>) -> Result<()> {
        self.current = r.f64()?;
        self.solver.restore_state(r)
    }
    fn solver_stats(&self) -> Option<SolverStats> {
        Some(self.solver.sys.stats)
    }
    fn energy_identity(&self) -> EnergyIdentity {
        EnergyIdentity::InertiaFree {
            // The regularised system's condition number is bounded by about 1 / eps.
            tol: self
                .solver
                .identity_tolerance()
                .max(10.0 * f64::EPSILON / self.eps),
        }
    }
    fn step(&mut self, mut sys: StepSystem<'_, S>) -> Result<StepInfo> {
        if let Some(cell) = sys.cell.take() {
            self.solver.check_cell()?;
            let step = match self.control {
                StepControl::Time(dt) => CellStep::Fixed(dt),
                StepControl::Strain(de) => CellStep::Strain(de),
                StepControl::Adaptive { .. } => {
                    return Err(Error::UnsupportedEffect {
                        effect: "adaptive step control",
                        engine: "a periodic cell",
                        hint: "use StepControl::Time or StepControl::Strain (largest Voigt rate)",
                    })
                }
            };
            let scheme = CellScheme::Implicit {
                mass_over_dt: 0.0,
                step,
            };
            return cell.step(sys, scheme);
        }
        self.check_connected(&sys)?;
        self.solver.prepare(&sys)?;
        self.solver.assemble(&sys, 0.0);
        let s = &mut self.solver;
        let (m, rhs) = (&mut s.sys, &s.rhs);
        for (d, &r) in rhs.iter().enumerate().take(s.dofs.ndof) {
            let cdd = m.values[m.diag[d]];
            if cdd > 0.0 {
                m.values[m.diag[d]] = cdd * (1.0 + self.eps);
            } else if r == 0.0 {
                // No contact at all and no load: at rest.
                m.values[m.diag[d]] = 1.0;
            } else {
                return Err(Error::DisconnectedLoad {
                    particle: d.min(sys.x.len() - 1),
                    size: 1,
                    net: r.abs(),
                });
            }
        }
        let reg = self.eps / (1.0 + self.eps);
        // The iterative solvers: a budget spent on a loaded floppy mechanism is that
        // mechanism's refusal, judged on the last iterate `x` (the drag's share
        // `x^T eps diag(C) x / x^T F` of the power it draws), not a bare non-convergence.
        let iterative = s.sys.iterative.is_some();
        if iterative {
            s.rhs_kept.clone_from(&s.rhs);
        }
        if let Err(e) = s.solve::<S>(sys.x) {
            if matches!(e, Error::NotConverged { .. }) && iterative {
                let (mut drag, mut power) = (0.0, 0.0);
                for (d, f) in s.rhs_kept.iter().enumerate().take(s.dofs.ndof) {
                    let x = s.rhs[d];
                    drag += reg * s.sys.values[s.sys.diag[d]] * x * x;
                    power += f * x;
                }
                let fraction = drag / power;
                if power > 0.0 && fraction > self.floppy && fraction.is_finite() {
                    return Err(Error::FloppyLoad {
                        fraction: fraction.min(1.0),
                    });
                }
            }
            return Err(e);
        }
        // Power of the regularisation drag, `V^T eps diag(C) V` over the free unknowns
        // (the diagonal now holds `(1 + eps) C_dd`; unknowns without contact are at rest).
        let regularisation_power: f64 = (0..s.dofs.ndof)
            .map(|d| reg * s.sys.values[s.sys.diag[d]] * s.rhs[d] * s.rhs[d])
            .sum();
        // The step: from the new velocities for strain control.
        let n = sys.x.len();
        let mut limited = false;
        let dt = match self.control {
            StepControl::Time(dt) => dt,
            StepControl::Strain(_) | StepControl::Adaptive { .. } => {
                let mut v = std::mem::take(self.v_prev.get::<Vec<S::Vector>>());
                v.clear();
                v.extend((0..n).map(|i| s.solved_velocity::<S::Vector>(i)));
                if let StepControl::Adaptive { tol, min, max, .. } = self.control {
                    // Local error estimate from the change of velocity since the last step.
                    let (mut dv2, mut v2) = (0.0, 0.0);
                    for ((vn, vo), m) in v.iter().zip(sys.v.iter()).zip(sys.masses) {
                        dv2 += m * (*vn - *vo).length_squared();
                        v2 += m * vn.length_squared();
                    }
                    if v2 > 0.0 && sys.v.iter().any(|u| *u != S::Vector::ZERO) {
                        let err = 0.5 * (dv2 / v2).sqrt();
                        let f = if err > 0.0 {
                            (0.9 * (tol / err).sqrt()).clamp(0.2, 2.0)
                        } else {
                            2.0
                        };
                        self.current = (self.current * f).clamp(min, max);
                    }
                }
                let (h, hdot) = platen_height::<S>(sys.x, &v, sys.masses, sys.groups).ok_or({
                    Error::MissingPlatenGroups {
                        needed_by: "strain step control",
                    }
                })?;
                if hdot.is_nan() || hdot == 0.0 {
                    *self.v_prev.get::<Vec<S::Vector>>() = v;
                    return Err(Error::PlatensAtRest { rate: hdot });
                }
                let dt = self.current * h / hdot.abs();
                // No particle moves more than `displacement` of its radius: a nearly
                // floppy particle far faster than the platens sets the step.
                let fastest = v
                    .iter()
                    .zip(sys.radii)
                    .map(|(u, a)| u.length() / a)
                    .fold(0.0, f64::max);
                *self.v_prev.get::<Vec<S::Vector>>() = v;
                if fastest * dt > self.displacement {
                    limited = true;
                    self.displacement / fastest
                } else {
                    dt
                }
            }
        };
        let mut info = self.solver.finish(sys, dt, 0.0)?;
        info.regularisation_power = regularisation_power;
        info.displacement_limited = limited;
        // V^T F = D + R: a loaded mechanism sends its power into the drag instead of the
        // dashpots, and its velocity grows like 1/eps per step.
        let fraction = regularisation_power / (regularisation_power + self.solver.dissipation);
        if fraction > self.floppy {
            return Err(Error::FloppyLoad { fraction });
        }
        Ok(info)
    }
}

/// serde (feature `serde`): the implicit integrators as their settings (step, tolerances,
/// solver choice; not their factorisations or counters); deserialising runs their
/// constructors' checks.
#[cfg(feature = "serde")]
mod serde_impl {
    use super::*;
    use crate::error::serde_via;
    use serde::{Deserialize, Serialize};

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct BackwardEulerFields {
        dt: f64,
        #[serde(default)]
        factor_reuse: Option<f64>,
        #[serde(default)]
        iterative: Option<Iterative>,
    }
    serde_via!(BackwardEuler, via BackwardEulerFields,
    |l| BackwardEulerFields {
        dt: l.dt,
        factor_reuse: l.solver.sys.reuse_tol,
        iterative: iterative(&l.solver.sys),
    },
    |f| {
        let mut b = BackwardEuler::new(f.dt)?;
        if let Some(t) = f.factor_reuse {
            b = b.with_factor_reuse(t)?;
        }
        match f.iterative {
            Some(it) => {
                b.solver.set_iterative(it.tolerance, it.budget, it.multigrid)?;
                Ok(b)
            }
            None => Ok(b),
        }
    });

    /// The iterative solver's settings.
    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Iterative {
        tolerance: f64,
        budget: usize,
        /// Aggregation multigrid instead of block Jacobi.
        #[serde(default)]
        multigrid: bool,
    }

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct InertiaFreeFields {
        control: StepControl,
        regularisation: f64,
        floppy_fraction: f64,
        displacement_bound: f64,
        #[serde(default)]
        factor_reuse: Option<f64>,
        #[serde(default)]
        iterative: Option<Iterative>,
    }
    fn fields(i: &InertiaFree) -> InertiaFreeFields {
        let sys = &i.solver.sys;
        InertiaFreeFields {
            control: i.control,
            regularisation: i.eps,
            floppy_fraction: i.floppy,
            displacement_bound: i.displacement,
            factor_reuse: sys.reuse_tol,
            iterative: iterative(sys),
        }
    }
    fn iterative(sys: &SparseSystem) -> Option<Iterative> {
        sys.iterative.map(|(tolerance, budget)| Iterative {
            tolerance,
            budget,
            multigrid: sys.multigrid,
        })
    }
    fn build(f: InertiaFreeFields) -> Result<InertiaFree> {
        let mut i = InertiaFree::new(f.control)?
            .with_regularisation(f.regularisation)?
            .with_floppy_tolerance(f.floppy_fraction)?
            .with_displacement_bound(f.displacement_bound)?;
        if let Some(t) = f.factor_reuse {
            i = i.with_factor_reuse(t)?;
        }
        if let Some(it) = f.iterative {
            i.solver
                .set_iterative(it.tolerance, it.budget, it.multigrid)?;
        }
        Ok(i)
    }
    serde_via!(InertiaFree, via InertiaFreeFields, |l| fields(l), |f| build(f));
}
