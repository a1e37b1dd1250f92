//! Integrators: advance velocities and positions by one step.
//!
//! The equations (paper eq. 1 with external forces and platen constraints) are the
//! stiff linear ODE `M dV/dt = -C(x) V + F_ext` (model.md section 7), `C` the damping
//! matrix assembled from the contacts' `eta_hat n n^T` blocks. [`Explicit`] is symplectic
//! Euler. The trait hands an integrator the whole contact list, so an implicit
//! integrator can assemble `C` and solve `(M/dt + C) V = M V_old / dt + F_ext`.

mod implicit;

pub use crate::damping::SolverStats;
pub use implicit::{BackwardEuler, InertiaFree, StepControl, DISPLACEMENT_BOUND, FLOPPY_FRACTION};

use crate::contact::ContactList;
use crate::error::{positive, Error, Result};
use crate::loading::{GroupMotion, GroupMotions};
use crate::particles::Group;
use crate::space::{Space, Vector, D2};
use rayon::prelude::*;
use std::sync::Arc;

mod scratch;
pub(crate) use scratch::Scratch;

/// What an integrator advances: the particles' kinematics, under the contacts' dashpots,
/// the external forces and the group motions.
#[derive(Debug)]
pub struct StepSystem<'a, S: Space = D2> {
    /// Positions (m), advanced in place.
    pub x: &'a mut [S::Vector],
    /// Velocities (m/s), advanced in place.
    pub v: &'a mut [S::Vector],
    /// Masses (kg per unit thickness).
    pub masses: &'a [f64],
    /// Radii (m).
    pub radii: &'a [f64],
    /// Groups.
    pub groups: &'a [Group],
    /// Contacts with current geometry and coefficients.
    pub contacts: &'a ContactList<S>,
    /// External forces (N per unit thickness); empty when the scene has none.
    pub f_ext: &'a [S::Vector],
    /// Motion of each group.
    pub motions: &'a GroupMotions<S>,
    /// Whether the contacts' normals and lengths are up to date for `x`. When false (the
    /// simulation skipped the geometry stage because nothing but this integrator needs
    /// it, see [`Integrator::needs_geometry`]) the integrator computes the normals itself.
    /// Always true when `spins` is `Some`.
    pub geometry_fresh: bool,
    /// Particle spins, present when the scene declares tangential dashpots
    /// ([`crate::contact::ContactLaw::tangential_ratio`]).
    pub spins: Option<SpinSystem<'a, S>>,
    /// The macroscopic closure of a periodic cell, present in a periodic domain. There
    /// `v` holds the fluctuation velocities `u` (the velocity is `L x + u`), a contact's
    /// relative velocity is `u_j - u_i + L r` with `r` its branch vector through the
    /// images, and the integrator hands the whole step to the closure with its scheme
    /// ([`CellScheme`]): the closure solves the macroscopic equations with the particle
    /// ones (the Schur complement of the implicit schemes, the instantaneous stress of the
    /// explicit one) and its owner advances the cell and the fractional positions.
    pub cell: Option<&'a mut dyn CellClosure<S>>,
}

/// A domain's macroscopic closure: the part of a periodic cell's step that couples the
/// particle unknowns to the cell's rate `L` under mixed rate/stress control
/// (docs/theory.md, the periodic cell). Implemented by the periodic domain; every
/// integrator hands it its steps through [`StepSystem::cell`].
pub trait CellClosure<S: Space = D2>: Send + std::fmt::Debug {
    /// Advances `sys` (whose `cell` is `None`) by one step of `scheme`.
    fn step(&mut self, sys: StepSystem<'_, S>, scheme: CellScheme) -> Result<StepInfo>;
}

/// The integration scheme a [`CellClosure`] steps with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CellScheme {
    /// Symplectic Euler with this step policy.
    Explicit(StepSize),
    /// Backward Euler (`mass_over_dt = 1 / dt`) or inertia-free (`mass_over_dt = 0`).
    Implicit {
        /// `1 / dt` (1/s), or 0 for creeping flow.
        mass_over_dt: f64,
        /// How the step is chosen.
        step: CellStep,
    },
}

/// How an implicit scheme chooses a periodic cell's step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CellStep {
    /// A fixed step (s).
    Fixed(f64),
    /// The largest macroscopic rate component moves by this per step.
    Strain(f64),
}

/// What an integrator found for a periodic cell's step.
#[derive(Debug, Clone, PartialEq)]
pub struct CellResult<S: Space = D2> {
    /// Voigt rates (2D: `(L_xx, L_yy, 2 L_xy)`, 1/s).
    pub rate: crate::space::VoigtVector<S>,
    /// Voigt stress (2D: `(sigma_xx, sigma_yy, sigma_xy)`, Pa m) from the contact forces.
    pub stress: crate::space::VoigtVector<S>,
    /// Affine and relaxed tensors of the configuration, where the step's factorisation
    /// gives them (inertia-free steps).
    pub tensors: Option<crate::periodic::Homogenised<S>>,
}

impl<S: Space> Default for CellResult<S> {
    fn default() -> Self {
        Self {
            rate: S::voigt_splat(0.0),
            stress: S::voigt_splat(0.0),
            tensors: None,
        }
    }
}

/// The rotational part of a [`StepSystem`]: one spin unknown per particle, driven by the
/// torques of objective tangential dashpots (`crate::damping` module docs).
#[derive(Debug)]
pub struct SpinSystem<'a, S: Space = D2> {
    /// Angular velocities (rad/s; counter-clockwise in 2D), advanced in place.
    pub omega: &'a mut [S::Spin],
    /// Orientations (rad), advanced in place (`+= dt omega`: the angle in 2D, the
    /// accumulated rotation vector in 3D).
    pub angle: &'a mut [S::Spin],
    /// Moments of inertia (kg m^2 per unit thickness; `m a^2 / 2` for a disk).
    pub inertia: &'a [f64],
    /// Tangential ratio `beta`: `eta_t = beta eta_hat` on every contact.
    pub beta: f64,
}

/// What a step did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct StepInfo {
    /// Time step taken (s).
    pub dt: f64,
    /// Explicit stability bound of this step, `min_i m_i / sum_{c at i} eta_hat_c` (s);
    /// infinite for a particle with no contacts.
    pub stable_dt: f64,
    /// Axial force (N per unit thickness; along [`Space::AXIS`]) the constraint exerts on
    /// each group with prescribed motion (zero for the others), from the force balance of
    /// the step.
    pub reaction: [f64; 3],
    /// Force along x (N per unit thickness) the constraint exerts on each group whose
    /// full velocity is prescribed ([`GroupMotion::Prescribed`]; zero for the others).
    pub reaction_x: [f64; 3],
    /// Force along y (N) on each such group in 3D (where y is lateral); zero in 2D, where
    /// the y force is [`Self::reaction`].
    pub reaction_y: [f64; 3],
    /// Power dissipated by the inertia-free regularisation drag `eps diag(C)`,
    /// `V^T eps diag(C) V` (W per unit thickness); zero for the other integrators. A
    /// sizeable fraction of the external power here means a loaded part of the network is
    /// (nearly) floppy and the drag, not the dashpots, carries it.
    pub regularisation_power: f64,
    /// Whether the integrator shortened this step so that no particle moved more than its
    /// displacement bound ([`InertiaFree::with_displacement_bound`]).
    pub displacement_limited: bool,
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

impl StepInfo {
    /// The force the constraint exerts on group `g` along axis `k` (N per unit
    /// thickness in 2D).
    pub fn reaction_along<S: Space>(&self, k: usize, g: usize) -> f64 {
        if k == S::AXIS {
            self.reaction[g]
        } else if k == 0 {
            self.reaction_x[g]
        } else {
            self.reaction_y[g]
        }
    }
    fn reaction_mut<S: Space>(&mut self, k: usize, g: usize) -> &mut f64 {
        if k == S::AXIS {
            &mut self.reaction[g]
        } else if k == 0 {
            &mut self.reaction_x[g]
        } else {
            &mut self.reaction_y[g]
        }
    }
}

/// An integrator, in a [`Space`] (disks by default; the integrators of this module work
/// in every one). It is handed the whole system, so it may assemble and solve.
pub trait Integrator<S: Space = D2>: Send {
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
    fn step(&mut self, sys: StepSystem<'_, S>) -> Result<StepInfo>;
    /// Whether a step that returns an error leaves the positions, velocities and spins
    /// as they were, and a step that succeeds on finite inputs writes finite values. The
    /// crate's integrators do (each checks before it writes); for one that does not say
    /// so (the default), [`crate::Simulation::step`] saves the state before every step and
    /// puts it back when the step fails, so that a failed step never leaves a half-written
    /// or non-finite state behind.
    fn atomic_steps(&self) -> bool {
        false
    }
    /// Writes the state the integrator carries from one step to the next (what its
    /// settings do not fix: an adaptive increment, a damping pattern and its ordering, a
    /// reused factor, an iterative solver's starting guess) for a checkpoint
    /// ([`crate::checkpoint`]). Default: none (a stateless scheme).
    fn save_state(&mut self, _w: &mut crate::checkpoint::StateWriter) {}
    /// Reads back what [`Self::save_state`] wrote, so that the next step is bit-identical
    /// to the uninterrupted run's.
    ///
    /// Errors: [`crate::Error::Checkpoint`] for a state that does not fit.
    fn restore_state(&mut self, _r: &mut crate::checkpoint::StateReader<'_>) -> Result<()> {
        Ok(())
    }
}

/// How the explicit step is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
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
    /// Forces, per-contact forces and torques of the dimension last stepped ([`Forces`]).
    scratch: Scratch,
    load: Vec<f64>,
    pool: Option<Arc<rayon::ThreadPool>>,
    /// The particle -> contact adjacency, for the threaded gather.
    adj_start: Vec<u32>,
    adj: Vec<u32>,
    adj_key: Option<(u64, usize, usize)>,
    /// Rotational stability sums (scenes with spins).
    load_rot: Vec<f64>,
}

/// The explicit step's per-dimension buffers: forces, per-contact forces (threaded
/// gather) and torques.
#[derive(Debug, Default)]
struct Forces<S: Space> {
    f: Vec<S::Vector>,
    fc: Vec<S::Vector>,
    torque: Vec<S::Spin>,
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
            scratch: Scratch::default(),
            load: vec![],
            pool: None,
            adj_start: vec![],
            adj: vec![],
            adj_key: None,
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
pub(crate) fn contact_forces<S: Space>(
    contacts: &ContactList<S>,
    v: &[S::Vector],
    f: &mut [S::Vector],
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
pub(crate) fn contact_forces_spin<S: Space>(
    contacts: &ContactList<S>,
    radii: &[f64],
    v: &[S::Vector],
    omega: &[S::Spin],
    beta: f64,
    f: &mut [S::Vector],
    torque: &mut [S::Spin],
    load: &mut [f64],
    load_rot: &mut [f64],
) {
    f.fill(S::Vector::ZERO);
    torque.fill(S::Spin::ZERO);
    load.fill(0.0);
    load_rot.fill(0.0);
    let (ci, cj, eh) = (contacts.first(), contacts.second(), contacts.eta_hat());
    let (nn, len) = (contacts.normals(), contacts.lengths());
    for c in 0..ci.len() {
        let (i, j) = (ci[c] as usize, cj[c] as usize);
        let (n, en) = (nn[c], eh[c]);
        let et = beta * en;
        let l = crate::damping::lever_arms(len[c], radii[i], radii[j]);
        let d = S::dashpot(n, en, et, l, v[j] - v[i], [omega[i], omega[j]]);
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
fn normal_from<S: Space>(x: &[S::Vector], c: &ContactList<S>, k: usize) -> Option<S::Vector> {
    let r = x[c.second()[k] as usize] - x[c.first()[k] as usize];
    let len = r.length();
    (len.is_finite() && len > crate::contact::COINCIDENT_BRANCH * c.touching()[k]).then(|| r / len)
}

/// [`contact_forces`] with the normals computed from `x` in the same loop (no stored
/// geometry read or written). Errors on coincident centres.
#[inline(never)]
fn contact_forces_from_positions<S: Space>(
    contacts: &ContactList<S>,
    x: &[S::Vector],
    v: &[S::Vector],
    f: &mut [S::Vector],
    load: &mut [f64],
) -> Result<()> {
    scatter_forces(contacts, v, f, load, |c| {
        normal_from(x, contacts, c).ok_or_else(|| coincident(contacts, x, c))
    })
}

/// The serial scatter of the dashpot forces of eq. 1 over the contacts in index order
/// (the order the threaded gather reproduces), with each contact's normal from `normal`.
#[inline]
fn scatter_forces<S: Space>(
    contacts: &ContactList<S>,
    v: &[S::Vector],
    f: &mut [S::Vector],
    load: &mut [f64],
    mut normal: impl FnMut(usize) -> Result<S::Vector>,
) -> Result<()> {
    f.fill(S::Vector::ZERO);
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

fn coincident<S: Space>(c: &ContactList<S>, x: &[S::Vector], k: usize) -> Error {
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
    #[allow(clippy::too_many_arguments)]
    fn contact_forces_threaded<S: Space>(
        &mut self,
        bufs: &mut Forces<S>,
        pool: &rayon::ThreadPool,
        c: &ContactList<S>,
        x: Option<&[S::Vector]>,
        v: &[S::Vector],
        f_ext: &[S::Vector],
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
        bufs.fc.resize(c.len(), S::Vector::ZERO);
        let (ci, cj, nn, eh) = (c.first(), c.second(), c.normals(), c.eta_hat());
        let (fc, adj, start) = (&mut bufs.fc, &self.adj, &self.adj_start);
        let (f, load) = (&mut bufs.f, &mut self.load);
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
                                    S::Vector::ZERO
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
                        let (mut s, mut l) = (S::Vector::ZERO, 0.0);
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
    fn step_with_spins<S: Space>(
        &mut self,
        bufs: &mut Forces<S>,
        mut sys: StepSystem<'_, S>,
    ) -> Result<StepInfo> {
        let n = sys.x.len();
        let Some(sp) = sys.spins.take() else {
            return Err(Error::NotFactorised {
                what: "spin step without spins",
            });
        };
        bufs.f.resize(n, S::Vector::ZERO);
        self.load.resize(n, 0.0);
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
            for (f, fe) in bufs.f.iter_mut().zip(sys.f_ext) {
                *f += *fe;
            }
        }
        let dt = self.step.dt(bound)?;
        let gs = group_motion(&sys, &bufs.f, dt);
        for i in 0..n {
            let mut vi = sys.v[i] + bufs.f[i] * (dt / sys.masses[i]);
            let g = sys.groups[i].index();
            if sys.motions[g] != GroupMotion::Free {
                vi.set(S::AXIS, gs.vy[g]);
            }
            if let Some(vl) = gs.wall[g] {
                set_lateral::<S>(&mut vi, vl);
            }
            sys.v[i] = vi;
            sys.x[i] += vi * dt;
            sp.omega[i] += bufs.torque[i] * (dt / sp.inertia[i]);
            sp.angle[i] += sp.omega[i] * dt;
        }
        Ok(gs.info(dt, bound))
    }
}

/// Sets the lateral components of `v` to those of `w` (the axial one is kept).
#[inline]
fn set_lateral<S: Space>(v: &mut S::Vector, w: S::Vector) {
    for k in 0..S::DIM {
        if k != S::AXIS {
            v.set(k, w.get(k));
        }
    }
}

/// New axial velocities of the constrained groups and the reactions of the prescribed
/// ones, for symplectic Euler with forces `f` (contact plus external).
#[allow(clippy::needless_range_loop)]
#[inline]
fn group_motion<S: Space>(sys: &StepSystem<'_, S>, f: &[S::Vector], dt: f64) -> GroupStep<S> {
    let ax = S::AXIS;
    let mut fy = [0.0; 3];
    let mut my = [0.0; 3];
    let mut vy = [0.0; 3];
    let (mut fx, mut vx) = ([S::Vector::ZERO; 3], [S::Vector::ZERO; 3]);
    let constrained = sys.motions.iter().any(|m| *m != GroupMotion::Free);
    let walls = sys
        .motions
        .iter()
        .any(|m| matches!(m, GroupMotion::Prescribed(_)));
    if constrained {
        for i in 0..sys.x.len() {
            let g = sys.groups[i].index();
            fy[g] += f[i].get(ax);
            my[g] += sys.masses[i];
            vy[g] += sys.masses[i] * sys.v[i].get(ax);
            if walls {
                for k in (0..S::DIM).filter(|&k| k != ax) {
                    fx[g].set(k, fx[g].get(k) + f[i].get(k));
                    vx[g].set(k, vx[g].get(k) + sys.masses[i] * sys.v[i].get(k));
                }
            }
        }
    }
    let mut out = GroupStep::<S>::default();
    for g in 0..3 {
        match sys.motions[g] {
            GroupMotion::Free => {}
            GroupMotion::RigidAxial => {
                if my[g] > 0.0 {
                    out.vy[g] = vy[g] / my[g] + dt * fy[g] / my[g];
                }
            }
            GroupMotion::PrescribedAxial(v) => {
                out.vy[g] = v;
                // M dV/dt = F + R  =>  R = M (V_new - V_old)/dt - F.
                if my[g] > 0.0 {
                    out.info.reaction[g] = my[g] * (v - vy[g] / my[g]) / dt - fy[g];
                }
            }
            GroupMotion::Prescribed(v) => {
                out.vy[g] = v.get(ax);
                out.wall[g] = Some(v);
                if my[g] > 0.0 {
                    out.info.reaction[g] = my[g] * (v.get(ax) - vy[g] / my[g]) / dt - fy[g];
                    for k in (0..S::DIM).filter(|&k| k != ax) {
                        *out.info.reaction_mut::<S>(k, g) =
                            my[g] * (v.get(k) - vx[g].get(k) / my[g]) / dt - fx[g].get(k);
                    }
                }
            }
        }
    }
    out
}

/// New group velocities and reactions of an explicit step ([`group_motion`]).
#[derive(Debug, Default)]
struct GroupStep<S: Space> {
    /// New axial velocity of each constrained group.
    vy: [f64; 3],
    /// New velocity of each group whose whole velocity is prescribed (a wall; its lateral
    /// components are set).
    wall: [Option<S::Vector>; 3],
    /// The reactions.
    info: StepInfo,
}

impl<S: Space> GroupStep<S> {
    /// The step's report: `dt`, the bound and the reactions.
    fn info(&self, dt: f64, stable_dt: f64) -> StepInfo {
        StepInfo {
            dt,
            stable_dt,
            ..self.info
        }
    }
}

impl<S: Space> Integrator<S> for Explicit {
    /// True: its errors are raised before it writes (the explicit step's bound, an
    /// implicit solve that fails or is not finite), and within the rigorous stability
    /// bound (explicit) or from a finite solve (implicit) its new state is finite.
    fn atomic_steps(&self) -> bool {
        true
    }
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

    fn step(&mut self, mut sys: StepSystem<'_, S>) -> Result<StepInfo> {
        if let Some(cell) = sys.cell.take() {
            return cell.step(sys, CellScheme::Explicit(self.step));
        }
        let mut scratch = std::mem::take(&mut self.scratch);
        let bufs = scratch.get::<Forces<S>>();
        let r = if sys.spins.is_some() {
            self.step_with_spins(bufs, sys)
        } else {
            self.step_normal(bufs, sys)
        };
        self.scratch = scratch;
        r
    }
}

impl Explicit {
    /// The step of a scene with normal dashpots only (threaded above `PARALLEL_MIN`
    /// particles, the same bits for any thread count).
    #[allow(clippy::needless_range_loop)]
    fn step_normal<S: Space>(
        &mut self,
        bufs: &mut Forces<S>,
        sys: StepSystem<'_, S>,
    ) -> Result<StepInfo> {
        let n = sys.x.len();
        bufs.f.resize(n, S::Vector::ZERO);
        self.load.resize(n, 0.0);
        let pool = if n >= PARALLEL_MIN {
            self.pool.clone()
        } else {
            None
        };
        let bound = match pool.clone() {
            Some(pool) => {
                let x = (!sys.geometry_fresh).then_some(&*sys.x);
                self.contact_forces_threaded(
                    bufs,
                    &pool,
                    sys.contacts,
                    x,
                    sys.v,
                    sys.f_ext,
                    sys.masses,
                )?
            }
            None => {
                if sys.geometry_fresh {
                    contact_forces(sys.contacts, sys.v, &mut bufs.f, &mut self.load);
                } else {
                    contact_forces_from_positions(
                        sys.contacts,
                        sys.x,
                        sys.v,
                        &mut bufs.f,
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
                    for (f, fe) in bufs.f.iter_mut().zip(sys.f_ext) {
                        *f += *fe;
                    }
                }
                bound
            }
        };
        let dt = self.step.dt(bound)?;
        // Group sums for rigid and prescribed axial motion.
        let gs = group_motion(&sys, &bufs.f, dt);
        let (new_vy, new_wall) = (gs.vy, gs.wall);
        // Which groups' axial velocity the step sets, decided once (not per particle).
        let set_y = sys.motions.map(|m| m != GroupMotion::Free);
        let update = |x: &mut S::Vector, v: &mut S::Vector, f: S::Vector, m: f64, g: Group| {
            let mut vi = *v + f * (dt / m);
            let g = g.index();
            if set_y[g] {
                vi.set(S::AXIS, new_vy[g]);
                if let Some(vl) = new_wall[g] {
                    set_lateral::<S>(&mut vi, vl);
                }
            }
            *v = vi;
            *x += vi * dt;
        };
        let f = &bufs.f;
        match &pool {
            Some(pool) => pool.install(|| {
                sys.x
                    .par_chunks_mut(CHUNK)
                    .zip(sys.v.par_chunks_mut(CHUNK))
                    .enumerate()
                    .for_each(|(b, (xs, vs))| {
                        for (q, (x, v)) in xs.iter_mut().zip(vs.iter_mut()).enumerate() {
                            let i = b * CHUNK + q;
                            update(x, v, f[i], sys.masses[i], sys.groups[i]);
                        }
                    })
            }),
            None => {
                for i in 0..n {
                    update(
                        &mut sys.x[i],
                        &mut sys.v[i],
                        f[i],
                        sys.masses[i],
                        sys.groups[i],
                    );
                }
            }
        }
        Ok(gs.info(dt, bound))
    }
}

/// serde (feature `serde`): the explicit integrator as its step rule; deserialising runs
/// its constructors' checks.
#[cfg(feature = "serde")]
mod serde_impl {
    use super::*;
    use crate::error::serde_via;
    use serde::{Deserialize, Serialize};

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct ExplicitFields {
        step: StepSize,
    }
    serde_via!(Explicit, via ExplicitFields,
    |l| ExplicitFields { step: l.step },
    |f| match f.step {
        StepSize::Fixed(dt) => Explicit::fixed(dt),
        StepSize::Adaptive { fraction, max } => Explicit::adaptive(fraction, max),
    });
}
