//! Integrators: advance velocities and positions by one step.
//!
//! The equations (paper eq. 1 with external forces and platen constraints) are the
//! stiff linear ODE `M dV/dt = -C(x) V + F_ext` (model.md section 7), `C` the damping
//! matrix assembled from the contacts' `eta_hat n n^T` blocks. [`Explicit`] is symplectic
//! Euler. The trait hands an integrator the whole contact list, so an implicit
//! integrator can assemble `C` and solve `(M/dt + C) V = M V_old / dt + F_ext`.

mod implicit;

pub use crate::damping::SolverStats;
pub use implicit::{BackwardEuler, InertiaFree, StepControl, FLOPPY_FRACTION};

use crate::contact::ContactList;
use crate::error::{positive, Error, Result};
use crate::loading::{GroupMotion, GroupMotions};
use crate::particles::Group;
use glam::DVec2;
use rayon::prelude::*;
use std::sync::Arc;

/// What an integrator advances: the particles' kinematics, under the contacts' dashpots,
/// the external forces and the group motions.
#[derive(Debug)]
pub struct StepSystem<'a> {
    /// Positions (m), advanced in place.
    pub x: &'a mut [DVec2],
    /// Velocities (m/s), advanced in place.
    pub v: &'a mut [DVec2],
    /// Masses (kg per unit thickness).
    pub masses: &'a [f64],
    /// Radii (m).
    pub radii: &'a [f64],
    /// Groups.
    pub groups: &'a [Group],
    /// Contacts with current geometry and coefficients.
    pub contacts: &'a ContactList,
    /// External forces (N per unit thickness); empty when the scene has none.
    pub f_ext: &'a [DVec2],
    /// Vertical motion of each group.
    pub motions: &'a GroupMotions,
    /// Whether the contacts' normals and lengths are up to date for `x`. When false (the
    /// simulation skipped the geometry stage because nothing but this integrator needs
    /// it, see [`Integrator::needs_geometry`]) the integrator computes the normals itself.
    /// Always true when `spins` is `Some`.
    pub geometry_fresh: bool,
    /// Particle spins, present when the scene declares tangential dashpots
    /// ([`crate::contact::ContactLaw::tangential_ratio`]).
    pub spins: Option<SpinSystem<'a>>,
    /// The macroscopic part of a periodic cell, present in a periodic domain. There `v`
    /// holds the fluctuation velocities `u` (the velocity is `L x + u`), a contact's
    /// relative velocity is `u_j - u_i + L r` with `r` its branch vector through the
    /// images, and the integrator does not move `x`: the cell's owner advances the cell
    /// and the fractional positions from the step's `u`, `L` and `dt`.
    pub cell: Option<CellSystem<'a>>,
}

/// The macroscopic part of a periodic cell's step (docs/theory.md, the periodic cell):
/// what the integrator closes the macroscopic equations with, and where it reports them.
#[derive(Debug)]
pub struct CellSystem<'a> {
    /// Branch vectors of the contacts through their images, `h (s_j + k - s_i)` (m).
    pub branches: &'a [DVec2],
    /// Cell area (m^2).
    pub area: f64,
    /// Per Voigt component an imposed rate or an imposed stress.
    pub control: &'a crate::periodic::MacroControl,
    /// What the step found.
    pub result: &'a mut CellResult,
}

/// What an integrator found for a periodic cell's step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CellResult {
    /// Voigt rates `(L_xx, L_yy, 2 L_xy)` (1/s).
    pub rate: [f64; 3],
    /// Voigt stress `(sigma_xx, sigma_yy, sigma_xy)` (Pa m) from the contact forces.
    pub stress: [f64; 3],
    /// Affine and relaxed tensors of the configuration, where the step's factorisation
    /// gives them (inertia-free steps).
    pub tensors: Option<crate::periodic::Homogenised>,
}

/// The rotational part of a [`StepSystem`]: one spin unknown per particle, driven by the
/// torques of objective tangential dashpots (`crate::damping` module docs).
#[derive(Debug)]
pub struct SpinSystem<'a> {
    /// Angular velocities (rad/s, counter-clockwise), advanced in place.
    pub omega: &'a mut [f64],
    /// Orientation angles (rad), advanced in place (`+= dt omega`).
    pub angle: &'a mut [f64],
    /// Moments of inertia (kg m^2 per unit thickness; `m a^2 / 2` for a disk).
    pub inertia: &'a [f64],
    /// Tangential ratio `beta`: `eta_t = beta eta_hat` on every contact.
    pub beta: f64,
}

/// What a step did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInfo {
    /// Time step taken (s).
    pub dt: f64,
    /// Explicit stability bound of this step, `min_i m_i / sum_{c at i} eta_hat_c` (s);
    /// infinite for a particle with no contacts.
    pub stable_dt: f64,
    /// Vertical force (N per unit thickness) the constraint exerts on each group with
    /// prescribed motion (zero for the others), from the force balance of the step.
    pub reaction: [f64; 3],
    /// Horizontal force (N per unit thickness) the constraint exerts on each group whose
    /// horizontal velocity is prescribed ([`GroupMotion::Prescribed`]; zero for the
    /// others).
    pub reaction_x: [f64; 3],
    /// Power dissipated by the inertia-free regularisation drag `eps diag(C)`,
    /// `V^T eps diag(C) V` (W per unit thickness); zero for the other integrators. A
    /// sizeable fraction of the external power here means a loaded part of the network is
    /// (nearly) floppy and the drag, not the dashpots, carries it.
    pub regularisation_power: f64,
}

/// The exact discrete energy identity of an integration scheme (model.md section 7), with
/// `P = F_ext . V + sum_g R_g V_g` the external power and `D = sum_c eta_hat ((V_j -
/// V_i) . n)^2` the dissipation, `dV = V_new - V_old`, `|dV|_M^2 = sum m |dV|^2`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EnergyIdentity {
    /// Symplectic Euler: `KE_new - KE_old = dt (P - D) + |dV|_M^2 / 2`, with `P`, `D` of
    /// the step's start state (geometry and velocities `V_old`): observers pair the
    /// velocities with the current positions. Holds to round-off.
    Explicit,
    /// Backward Euler: `KE_new - KE_old = dt (P - D) - |dV|_M^2 / 2`, with `P`, `D` of
    /// the new velocities at the step's start geometry: observers pair the velocities
    /// with the geometry they were solved at. Holds to `tol` (relative to the terms).
    BackwardEuler {
        /// Relative tolerance (the linear solve's).
        tol: f64,
    },
    /// Creeping flow: `P = D` at the geometry the velocities were solved at (observers
    /// pair them so), to `tol` relative to `P`: the regularisation `eps diag(C)` adds
    /// `eps V^T diag(C) V` to `P`.
    InertiaFree {
        /// Relative tolerance.
        tol: f64,
    },
    /// Not stated: observers pair the velocities with the current positions and nothing
    /// is checked.
    Unknown,
}

impl EnergyIdentity {
    /// Whether observers pair the velocities with the geometry of the step that solved
    /// them (implicit schemes) rather than with the current positions.
    pub fn pairs_step_geometry(self) -> bool {
        matches!(
            self,
            EnergyIdentity::BackwardEuler { .. } | EnergyIdentity::InertiaFree { .. }
        )
    }
}

/// An integrator. It is handed the whole system, so it may assemble and solve.
pub trait Integrator: Send {
    /// Short name.
    fn name(&self) -> &'static str;
    /// Lends the integrator the simulation's thread pool (`None`: one thread). An
    /// integrator that uses it must give bitwise the same result for any thread count.
    fn set_thread_pool(&mut self, _pool: Option<Arc<rayon::ThreadPool>>) {}
    /// Whether the integrator needs the contacts' stored normals and lengths. An
    /// integrator that returns false must handle [`StepSystem::geometry_fresh`] == false by
    /// computing the normals from the positions. Default true.
    fn needs_geometry(&self) -> bool {
        true
    }
    /// The discrete energy identity the scheme satisfies, which fixes how observers pair
    /// the velocities with a geometry for the power balance (see [`EnergyIdentity`]);
    /// debug builds check it after every step. Default [`EnergyIdentity::Unknown`].
    fn energy_identity(&self) -> EnergyIdentity {
        EnergyIdentity::Unknown
    }
    /// Linear-algebra counters and timings, for integrators that solve.
    fn solver_stats(&self) -> Option<SolverStats> {
        None
    }
    /// Advances the system by one step.
    fn step(&mut self, sys: StepSystem<'_>) -> Result<StepInfo>;
}

/// How the explicit step is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepSize {
    /// A fixed `dt` (s); a step above the stability bound is an error.
    Fixed(f64),
    /// `dt = fraction * bound` each step (`0 < fraction <= 1`), capped at `max` (s).
    Adaptive {
        /// Fraction of the bound.
        fraction: f64,
        /// Largest step (s).
        max: f64,
    },
}

impl StepSize {
    /// The step for the stability bound `bound` (s): the fixed step, refused above the
    /// bound ([`Error::StepAboveStabilityLimit`]), or the fraction of the bound, capped.
    #[inline]
    pub(crate) fn dt(self, bound: f64) -> Result<f64> {
        match self {
            StepSize::Fixed(dt) => {
                if dt > bound {
                    return Err(Error::StepAboveStabilityLimit { dt, limit: bound });
                }
                Ok(dt)
            }
            StepSize::Adaptive { fraction, max } => Ok((fraction * bound).min(max)),
        }
    }
}

/// Symplectic (semi-implicit) Euler: `V += dt M^-1 (F_contact(V) + F_ext)`, then
/// `x += dt V`.
///
/// For the dashpot system this is forward Euler on `V`, stable while
/// `dt <= 2 / lambda_max(M^-1 C)`. Since `V^T C V = sum_c eta_hat ((V_j - V_i).n)^2
/// <= 2 sum_i (sum_{c at i} eta_hat) |V_i|^2`, the bound `dt <= min_i m_i / sum_{c at i}
/// eta_hat` (Gershgorin-like, about half the true limit) guarantees stability; it is
/// checked every step.
#[derive(Debug, Clone)]
pub struct Explicit {
    step: StepSize,
    f: Vec<DVec2>,
    load: Vec<f64>,
    pool: Option<Arc<rayon::ThreadPool>>,
    /// Per-contact forces and the particle -> contact adjacency, for the threaded gather.
    fc: Vec<DVec2>,
    adj_start: Vec<u32>,
    adj: Vec<u32>,
    adj_key: Option<(u64, usize, usize)>,
    /// Torques and rotational stability sums (scenes with spins).
    torque: Vec<f64>,
    load_rot: Vec<f64>,
}

/// Contacts or particles per parallel task: fixed, so that the work split never depends
/// on the thread count.
const CHUNK: usize = 4096;

/// Below this many particles the threaded path costs more than it saves (measured: 1056
/// disks, 23 us per step on one thread, 99 us on two); the serial path gives the same bits.
const PARALLEL_MIN: usize = 16_384;

impl Explicit {
    /// Fixed step `dt` (s).
    pub fn fixed(dt: f64) -> Result<Self> {
        positive("time step dt", dt)?;
        Ok(Self::with_step(StepSize::Fixed(dt)))
    }

    fn with_step(step: StepSize) -> Self {
        Self {
            step,
            f: vec![],
            load: vec![],
            pool: None,
            fc: vec![],
            adj_start: vec![],
            adj: vec![],
            adj_key: None,
            torque: vec![],
            load_rot: vec![],
        }
    }

    /// Adaptive step: `fraction` of the stability bound, at most `max` s (`f64::INFINITY`
    /// for no cap).
    pub fn adaptive(fraction: f64, max: f64) -> Result<Self> {
        if !(fraction > 0.0 && fraction <= 1.0) {
            return Err(Error::OutOfRange {
                what: "step fraction of the stability bound",
                value: fraction,
                range: "(0, 1]",
            });
        }
        if max.is_nan() {
            return Err(Error::NonFinite {
                what: "largest time step (may be infinite)",
                value: max,
            });
        }
        if max <= 0.0 {
            return Err(Error::NonPositive {
                what: "largest time step (may be infinite)",
                value: max,
            });
        }
        Ok(Self::with_step(StepSize::Adaptive { fraction, max }))
    }

    /// The step policy.
    pub fn step_size(&self) -> StepSize {
        self.step
    }
}

/// Contact forces `f` and per-particle dashpot sums `load`, from the stored normals.
pub(crate) fn contact_forces(
    contacts: &ContactList,
    v: &[DVec2],
    f: &mut [DVec2],
    load: &mut [f64],
) {
    let nn = contacts.normals();
    let ok: Result<()> = scatter_forces(contacts, v, f, load, |c| Ok(nn[c]));
    debug_assert!(ok.is_ok());
}

/// Contact forces `f`, torques `torque` and the per-particle stability sums with
/// objective tangential dashpots `eta_t = beta eta_hat` (`crate::damping` module docs):
/// `load[i] = sum_c max(eta_hat, 2 eta_t)` and `load_rot[i] = sum_c 2 eta_t l_i^2`, so that
/// `dt <= min_i min(m_i / load_i, I_i / load_rot_i)` bounds the explicit step
/// (docs/theory.md). Uses the stored normals and lengths.
#[allow(clippy::too_many_arguments)]
pub(crate) fn contact_forces_spin(
    contacts: &ContactList,
    radii: &[f64],
    v: &[DVec2],
    omega: &[f64],
    beta: f64,
    f: &mut [DVec2],
    torque: &mut [f64],
    load: &mut [f64],
    load_rot: &mut [f64],
) {
    f.fill(DVec2::ZERO);
    torque.fill(0.0);
    load.fill(0.0);
    load_rot.fill(0.0);
    let (ci, cj, eh) = (contacts.first(), contacts.second(), contacts.eta_hat());
    let (nn, len) = (contacts.normals(), contacts.lengths());
    for c in 0..ci.len() {
        let (i, j) = (ci[c] as usize, cj[c] as usize);
        let (n, en) = (nn[c], eh[c]);
        let et = beta * en;
        let l = crate::damping::lever_arms(len[c], radii[i], radii[j]);
        let d = crate::damping::dashpot(n, en, et, l, v[j] - v[i], [omega[i], omega[j]]);
        f[i] += d.force;
        f[j] -= d.force;
        torque[i] += d.torque[0];
        torque[j] += d.torque[1];
        let lt = en.max(2.0 * et);
        load[i] += lt;
        load[j] += lt;
        load_rot[i] += 2.0 * et * l[0] * l[0];
        load_rot[j] += 2.0 * et * l[1] * l[1];
    }
}

/// The unit normal of contact `k` from the positions, exactly as
/// [`ContactList::update_geometry`] computes it; `None` for coincident centres.
#[inline]
fn normal_from(x: &[DVec2], c: &ContactList, k: usize) -> Option<DVec2> {
    let r = x[c.second()[k] as usize] - x[c.first()[k] as usize];
    let len = r.length();
    (len.is_finite() && len > crate::contact::COINCIDENT_BRANCH * c.touching()[k]).then(|| r / len)
}

/// [`contact_forces`] with the normals computed from `x` in the same loop (no stored
/// geometry read or written). Errors on coincident centres.
fn contact_forces_from_positions(
    contacts: &ContactList,
    x: &[DVec2],
    v: &[DVec2],
    f: &mut [DVec2],
    load: &mut [f64],
) -> Result<()> {
    scatter_forces(contacts, v, f, load, |c| {
        normal_from(x, contacts, c).ok_or_else(|| coincident(contacts, x, c))
    })
}

/// The serial scatter of the dashpot forces of eq. 1 over the contacts in index order
/// (the order the threaded gather reproduces), with each contact's normal from `normal`.
#[inline]
fn scatter_forces(
    contacts: &ContactList,
    v: &[DVec2],
    f: &mut [DVec2],
    load: &mut [f64],
    mut normal: impl FnMut(usize) -> Result<DVec2>,
) -> Result<()> {
    f.fill(DVec2::ZERO);
    load.fill(0.0);
    let (ci, cj, eh) = (contacts.first(), contacts.second(), contacts.eta_hat());
    for c in 0..ci.len() {
        let (i, j) = (ci[c] as usize, cj[c] as usize);
        let n = normal(c)?;
        let fc = n * (eh[c] * (v[j] - v[i]).dot(n));
        f[i] += fc;
        f[j] -= fc;
        load[i] += eh[c];
        load[j] += eh[c];
    }
    Ok(())
}

fn coincident(c: &ContactList, x: &[DVec2], k: usize) -> Error {
    let (i, j) = (c.first()[k] as usize, c.second()[k] as usize);
    Error::CoincidentCentres {
        i,
        j,
        distance: (x[j] - x[i]).length(),
        tolerance: crate::contact::COINCIDENT_BRANCH * c.touching()[k],
    }
}

impl Explicit {
    /// Threaded contact forces: per-contact forces in parallel, then a per-particle gather
    /// over the contacts in increasing index order, which adds exactly the same terms in
    /// the same order as the serial scatter of [`contact_forces`] (and `a - b == a + (-b)`
    /// in IEEE arithmetic): the result is bitwise that of one thread.
    /// Also adds the external forces `f_ext` (if any) after the contact sum, as the serial
    /// path does, and returns the stability bound `min m / load`.
    fn contact_forces_threaded(
        &mut self,
        pool: &rayon::ThreadPool,
        c: &ContactList,
        x: Option<&[DVec2]>,
        v: &[DVec2],
        f_ext: &[DVec2],
        masses: &[f64],
    ) -> Result<f64> {
        let n = v.len();
        let key = (c.topology_version(), c.len(), n);
        if self.adj_key != Some(key) {
            self.adj_start.clear();
            self.adj_start.resize(n + 1, 0);
            for k in 0..c.len() {
                self.adj_start[c.first()[k] as usize + 1] += 1;
                self.adj_start[c.second()[k] as usize + 1] += 1;
            }
            for i in 0..n {
                self.adj_start[i + 1] += self.adj_start[i];
            }
            let mut fill: Vec<u32> = self.adj_start[..n].to_vec();
            self.adj.clear();
            self.adj.resize(2 * c.len(), 0);
            // Contacts in increasing index: each particle's list is sorted. The low bit
            // says whether the particle is the contact's second (sign -).
            for k in 0..c.len() {
                for (p, side) in [(c.first()[k], 0u32), (c.second()[k], 1u32)] {
                    let slot = &mut fill[p as usize];
                    self.adj[*slot as usize] = ((k as u32) << 1) | side;
                    *slot += 1;
                }
            }
            self.adj_key = Some(key);
        }
        self.fc.resize(c.len(), DVec2::ZERO);
        let (ci, cj, nn, eh) = (c.first(), c.second(), c.normals(), c.eta_hat());
        let (fc, adj, start) = (&mut self.fc, &self.adj, &self.adj_start);
        let (f, load) = (&mut self.f, &mut self.load);
        pool.install(|| {
            let bad = fc
                .par_chunks_mut(CHUNK)
                .enumerate()
                .filter_map(|(b, out)| {
                    let mut bad = None;
                    for (o, k) in out.iter_mut().zip(b * CHUNK..) {
                        let (i, j) = (ci[k] as usize, cj[k] as usize);
                        let n = match x {
                            None => nn[k],
                            Some(x) => match normal_from(x, c, k) {
                                Some(n) => n,
                                None => {
                                    bad = bad.or(Some(k));
                                    DVec2::ZERO
                                }
                            },
                        };
                        *o = n * (eh[k] * (v[j] - v[i]).dot(n));
                    }
                    bad
                })
                .min();
            if let (Some(k), Some(x)) = (bad, x) {
                return Err(coincident(c, x, k));
            }
            let fc = &*fc;
            Ok(f.par_chunks_mut(CHUNK)
                .zip(load.par_chunks_mut(CHUNK))
                .enumerate()
                .map(|(b, (fo, lo))| {
                    let mut bound = f64::INFINITY;
                    for (q, (fi, li)) in fo.iter_mut().zip(lo.iter_mut()).enumerate() {
                        let i = b * CHUNK + q;
                        let (mut s, mut l) = (DVec2::ZERO, 0.0);
                        for &e in &adj[start[i] as usize..start[i + 1] as usize] {
                            let k = (e >> 1) as usize;
                            if e & 1 == 0 {
                                s += fc[k];
                            } else {
                                s -= fc[k];
                            }
                            l += eh[k];
                        }
                        if let Some(fe) = f_ext.get(i) {
                            s += *fe;
                        }
                        *fi = s;
                        *li = l;
                        if l > 0.0 {
                            bound = bound.min(masses[i] / l);
                        }
                    }
                    bound
                })
                .reduce(|| f64::INFINITY, f64::min))
        })
    }
}

impl Explicit {
    /// The step of a scene with spins (tangential dashpots): forces and torques from the
    /// stored geometry, serial (the same bits for any thread count), then symplectic Euler
    /// on velocities and spins. Kept out of line: the scenes without spins run the
    /// normal-only step, whose code layout this must not change.
    #[inline(never)]
    fn step_with_spins(&mut self, mut sys: StepSystem<'_>) -> Result<StepInfo> {
        let n = sys.x.len();
        let Some(sp) = sys.spins.take() else {
            return Err(Error::NotFactorised {
                what: "spin step without spins",
            });
        };
        self.f.resize(n, DVec2::ZERO);
        self.load.resize(n, 0.0);
        self.torque.resize(n, 0.0);
        self.load_rot.resize(n, 0.0);
        contact_forces_spin(
            sys.contacts,
            sys.radii,
            sys.v,
            sp.omega,
            sp.beta,
            &mut self.f,
            &mut self.torque,
            &mut self.load,
            &mut self.load_rot,
        );
        let mut bound = f64::INFINITY;
        for i in 0..n {
            if self.load[i] > 0.0 {
                bound = bound.min(sys.masses[i] / self.load[i]);
            }
            if self.load_rot[i] > 0.0 {
                bound = bound.min(sp.inertia[i] / self.load_rot[i]);
            }
        }
        if !sys.f_ext.is_empty() {
            for (f, fe) in self.f.iter_mut().zip(sys.f_ext) {
                *f += *fe;
            }
        }
        let dt = self.step.dt(bound)?;
        let gs = group_motion(&sys, &self.f, dt);
        for i in 0..n {
            let mut vi = sys.v[i] + self.f[i] * (dt / sys.masses[i]);
            let g = sys.groups[i].index();
            if sys.motions[g] != GroupMotion::Free {
                vi.y = gs.vy[g];
            }
            if let Some(vx) = gs.vx[g] {
                vi.x = vx;
            }
            sys.v[i] = vi;
            sys.x[i] += vi * dt;
            sp.omega[i] += self.torque[i] * (dt / sp.inertia[i]);
            sp.angle[i] += sp.omega[i] * dt;
        }
        Ok(StepInfo {
            dt,
            stable_dt: bound,
            reaction: gs.reaction,
            reaction_x: gs.reaction_x,
            regularisation_power: 0.0,
        })
    }
}

/// New vertical velocities of the constrained groups and the reactions of the prescribed
/// ones, for symplectic Euler with forces `f` (contact plus external).
#[allow(clippy::needless_range_loop)]
#[inline]
fn group_motion(sys: &StepSystem<'_>, f: &[DVec2], dt: f64) -> GroupStep {
    let mut fy = [0.0; 3];
    let mut my = [0.0; 3];
    let mut vy = [0.0; 3];
    let (mut fx, mut vx) = ([0.0; 3], [0.0; 3]);
    let constrained = sys.motions.iter().any(|m| *m != GroupMotion::Free);
    let walls = sys
        .motions
        .iter()
        .any(|m| matches!(m, GroupMotion::Prescribed(_)));
    if constrained {
        for i in 0..sys.x.len() {
            let g = sys.groups[i].index();
            fy[g] += f[i].y;
            my[g] += sys.masses[i];
            vy[g] += sys.masses[i] * sys.v[i].y;
            if walls {
                fx[g] += f[i].x;
                vx[g] += sys.masses[i] * sys.v[i].x;
            }
        }
    }
    let mut out = GroupStep::default();
    for g in 0..3 {
        match sys.motions[g] {
            GroupMotion::Free => {}
            GroupMotion::RigidY => {
                if my[g] > 0.0 {
                    out.vy[g] = vy[g] / my[g] + dt * fy[g] / my[g];
                }
            }
            GroupMotion::PrescribedY(v) => {
                out.vy[g] = v;
                // M dV/dt = F + R  =>  R = M (V_new - V_old)/dt - F.
                if my[g] > 0.0 {
                    out.reaction[g] = my[g] * (v - vy[g] / my[g]) / dt - fy[g];
                }
            }
            GroupMotion::Prescribed(v) => {
                out.vy[g] = v.y;
                out.vx[g] = Some(v.x);
                if my[g] > 0.0 {
                    out.reaction[g] = my[g] * (v.y - vy[g] / my[g]) / dt - fy[g];
                    out.reaction_x[g] = my[g] * (v.x - vx[g] / my[g]) / dt - fx[g];
                }
            }
        }
    }
    out
}

/// New group velocities and reactions of an explicit step ([`group_motion`]).
#[derive(Debug, Default)]
struct GroupStep {
    vy: [f64; 3],
    vx: [Option<f64>; 3],
    reaction: [f64; 3],
    reaction_x: [f64; 3],
}

impl Integrator for Explicit {
    fn name(&self) -> &'static str {
        "explicit"
    }

    fn set_thread_pool(&mut self, pool: Option<Arc<rayon::ThreadPool>>) {
        self.pool = pool;
    }

    /// The explicit step computes the normals itself when the simulation skips the
    /// geometry stage (constant law, no break rule): one pass over the contacts instead of
    /// two, and no stored normals and lengths written or read.
    fn needs_geometry(&self) -> bool {
        false
    }

    fn energy_identity(&self) -> EnergyIdentity {
        EnergyIdentity::Explicit
    }

    fn step(&mut self, sys: StepSystem<'_>) -> Result<StepInfo> {
        if sys.cell.is_some() {
            return crate::periodic::explicit_cell_step(sys, self.step);
        }
        if sys.spins.is_some() {
            return self.step_with_spins(sys);
        }
        let n = sys.x.len();
        self.f.resize(n, DVec2::ZERO);
        self.load.resize(n, 0.0);
        let pool = if n >= PARALLEL_MIN {
            self.pool.clone()
        } else {
            None
        };
        let bound = match pool.clone() {
            Some(pool) => {
                let x = (!sys.geometry_fresh).then_some(&*sys.x);
                self.contact_forces_threaded(&pool, sys.contacts, x, sys.v, sys.f_ext, sys.masses)?
            }
            None => {
                if sys.geometry_fresh {
                    contact_forces(sys.contacts, sys.v, &mut self.f, &mut self.load);
                } else {
                    contact_forces_from_positions(
                        sys.contacts,
                        sys.x,
                        sys.v,
                        &mut self.f,
                        &mut self.load,
                    )?;
                }
                let mut bound = f64::INFINITY;
                for i in 0..n {
                    if self.load[i] > 0.0 {
                        bound = bound.min(sys.masses[i] / self.load[i]);
                    }
                }
                if !sys.f_ext.is_empty() {
                    for (f, fe) in self.f.iter_mut().zip(sys.f_ext) {
                        *f += *fe;
                    }
                }
                bound
            }
        };
        let dt = self.step.dt(bound)?;
        // Group sums for rigid and prescribed vertical motion.
        let gs = group_motion(&sys, &self.f, dt);
        let (new_vy, new_vx) = (gs.vy, gs.vx);
        // Which groups' vertical velocity the step sets, decided once (not per particle).
        let set_y = sys.motions.map(|m| m != GroupMotion::Free);
        let update = |x: &mut DVec2, v: &mut DVec2, f: DVec2, m: f64, g: Group| {
            let mut vi = *v + f * (dt / m);
            let g = g.index();
            if set_y[g] {
                vi.y = new_vy[g];
                if let Some(vx) = new_vx[g] {
                    vi.x = vx;
                }
            }
            *v = vi;
            *x += vi * dt;
        };
        match &pool {
            Some(pool) => pool.install(|| {
                sys.x
                    .par_chunks_mut(CHUNK)
                    .zip(sys.v.par_chunks_mut(CHUNK))
                    .enumerate()
                    .for_each(|(b, (xs, vs))| {
                        for (q, (x, v)) in xs.iter_mut().zip(vs.iter_mut()).enumerate() {
                            let i = b * CHUNK + q;
                            update(x, v, self.f[i], sys.masses[i], sys.groups[i]);
                        }
                    })
            }),
            None => {
                for i in 0..n {
                    update(
                        &mut sys.x[i],
                        &mut sys.v[i],
                        self.f[i],
                        sys.masses[i],
                        sys.groups[i],
                    );
                }
            }
        }
        Ok(StepInfo {
            dt,
            stable_dt: bound,
            reaction: gs.reaction,
            reaction_x: gs.reaction_x,
            regularisation_power: 0.0,
        })
    }
}
