//! The damping system: one layer, on faer's sparse Cholesky, for every implicit
//! integrator and for the homogenisation of periodic cells.
//!
//! ## The maths
//!
//! Each contact `c` between particles `i` and `j` dissipates
//! `W_c = 1/2 eta_n (g_n . V)^2 + 1/2 eta_t (g_t . V)^2` in the generalised velocities
//! `V` (per particle `v_x, v_y` and, where the scene declares tangential dashpots, the spin
//! `omega`). `g_n` picks the normal relative velocity `n . (v_j - v_i)`; `g_t` the
//! tangential relative velocity of the contact point,
//! `t . (v_j - v_i) - (l_i omega_i + l_j omega_j)` with `t` the normal turned by +90 degrees
//! and lever arms `l_i = |r| a_i / (a_i + a_j)`, `l_j = |r| a_j / (a_i + a_j)` that add up to
//! the branch length, so that a rigid rotation (`v = Omega x perp`, `omega = Omega`) gives
//! `g_t . V = 0`: the dashpot is objective. The damping matrix is
//! `C = sum_c eta_n g_n g_n^T + eta_t g_t g_t^T` ([`block`]): with normal dashpots only it
//! is the weighted Laplacian `sum eta_hat n n^T` of model.md section 7.
//!
//! ## The layer
//!
//! - [`DofMap`]: which particle component is an unknown, which is prescribed (a platen
//!   velocity), which unknowns several particles share (a rigid platen), and the mass
//!   (or moment of inertia) on each unknown;
//! - [`SparseSystem`]: the lower-triangle pattern of a set of particle pairs (a superset
//!   of the contacts keeps the symbolic analysis while contacts form nearby), the
//!   fill-reducing ordering (geometric nested dissection or AMD, the sparser kept, or AMD
//!   alone), each contact's precomputed entry positions, assembly of contact blocks,
//!   numeric factorisation, solves with any number of right-hand sides, and conjugate
//!   gradients preconditioned with an older factor (factor reuse).
//!
//! Callers: `integrate::BackwardEuler` and `integrate::InertiaFree` (bounded domains, with
//! platen unknowns), `periodic::DampingSystem` (homogenisation, periodic steps).
// Small fixed-size blocks read best with index loops.
#![allow(clippy::needless_range_loop)]

pub(crate) mod ordering;
mod system;

pub use system::SolverStats;
pub(crate) use system::{OrderingPolicy, SparseSystem};

use glam::DVec2;

/// One component of one particle in the damping system.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Dof {
    /// An unknown (its index).
    Free(u32),
    /// A prescribed velocity (m/s or rad/s): it moves to the right-hand side.
    Fixed(f64),
}

/// Which unknown each particle component is: `comps` components per particle (2: the
/// velocity; 3: velocity and spin), `dof[comps i + p]` for component `p` of particle `i`.
#[derive(Debug, Clone, Default)]
pub(crate) struct DofMap {
    pub comps: usize,
    pub dof: Vec<Dof>,
    /// Unknowns.
    pub ndof: usize,
    /// Mass (kg per unit thickness) or moment of inertia (kg m^2 per unit thickness) on
    /// each unknown: the sum over the particles that share it.
    pub mass: Vec<f64>,
    /// How many particle components share each unknown.
    pub share: Vec<u32>,
}

impl DofMap {
    /// Component `p` of particle `i`.
    #[inline]
    pub fn get(&self, i: usize, p: usize) -> Dof {
        self.dof[self.comps * i + p]
    }

    /// Fills `mass` and `share` from the per-particle masses and (with spins) moments of
    /// inertia, in particle order.
    pub fn finish(&mut self, masses: &[f64], inertia: Option<&[f64]>) {
        self.mass.clear();
        self.mass.resize(self.ndof, 0.0);
        self.share.clear();
        self.share.resize(self.ndof, 0);
        for i in 0..masses.len() {
            for p in 0..self.comps {
                if let Dof::Free(d) = self.get(i, p) {
                    let m = if p < 2 {
                        masses[i]
                    } else {
                        inertia.map_or(0.0, |s| s[i])
                    };
                    self.mass[d as usize] += m;
                    self.share[d as usize] += 1;
                }
            }
        }
    }
}

/// The generalised damping block of one contact, row-major over `(a, p), (b, q)` (`a, b`:
/// the contact's first and second particle, `p, q < comps`), with normal `n` (unit, from
/// the first particle to the second), normal coefficient `eta_n`, tangential coefficient
/// `eta_t` and lever arms `l = [l_i, l_j]` (module docs). Without spins (`comps == 2`)
/// `eta_t` must be 0 and the entries are `+-eta_n n_p n_q`, computed in that order (with
/// `mirror`, the `(y, x)` entries repeat the `(x, y)` ones: `eta_n n_x n_y`); tangential
/// dashpots come with spins (`comps == 3`), the only objective form.
#[inline]
pub(crate) fn block(
    comps: usize,
    n: DVec2,
    eta_n: f64,
    eta_t: f64,
    l: [f64; 2],
    mirror: bool,
    out: &mut [f64; 36],
) {
    let w = 2 * comps;
    let nv = [n.x, n.y];
    if comps == 2 {
        debug_assert!(eta_t == 0.0, "tangential dashpots need spins");
        for a in 0..2 {
            for p in 0..2 {
                for b in 0..2 {
                    for q in 0..2 {
                        let s = if a == b { 1.0 } else { -1.0 };
                        let (u, v) = if mirror { (p.min(q), p.max(q)) } else { (p, q) };
                        out[(a * 2 + p) * w + b * 2 + q] = s * (eta_n * nv[u] * nv[v]);
                    }
                }
            }
        }
        return;
    }
    debug_assert!(comps == 3, "tangential dashpots need spins (3 components)");
    // g_n and g_t over the 2 comps entries.
    let t = [-n.y, n.x];
    let mut gn = [0.0; 6];
    let mut gt = [0.0; 6];
    for p in 0..2 {
        gn[p] = -nv[p];
        gn[comps + p] = nv[p];
        gt[p] = -t[p];
        gt[comps + p] = t[p];
    }
    if comps == 3 {
        gt[2] = -l[0];
        gt[5] = -l[1];
    }
    for r in 0..w {
        for c in 0..w {
            out[r * w + c] = eta_n * gn[r] * gn[c] + eta_t * gt[r] * gt[c];
        }
    }
}

/// One contact's dashpot in velocity form (module docs): what [`dashpot`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Dashpot {
    /// Normal relative velocity `n . dv` (m/s).
    pub vn: f64,
    /// Tangential slip of the contact point `t . dv - (l_i w_i + l_j w_j)` (m/s).
    pub s: f64,
    /// Force on the first particle, `eta_n vn n + eta_t s t` (minus it on the second).
    pub force: DVec2,
    /// Torques on the two particles, `eta_t s l_i` and `eta_t s l_j`.
    pub torque: [f64; 2],
}

/// The objective dashpot of a contact with normal `n`, coefficients `eta_n`, `eta_t`,
/// lever arms `l`, relative velocity of the centres `dv` (`v_j - v_i`, plus `L r` in a
/// periodic cell) and spins `w = [w_i, w_j]`: the one place where the tangential force
/// and torques of docs/theory.md are written (the matrix form is [`block`]).
#[inline]
pub(crate) fn dashpot(
    n: DVec2,
    eta_n: f64,
    eta_t: f64,
    l: [f64; 2],
    dv: DVec2,
    w: [f64; 2],
) -> Dashpot {
    let t = n.perp();
    let vn = dv.dot(n);
    let s = t.dot(dv) - (l[0] * w[0] + l[1] * w[1]);
    let ts = eta_t * s;
    Dashpot {
        vn,
        s,
        force: n * (eta_n * vn) + t * ts,
        torque: [ts * l[0], ts * l[1]],
    }
}

/// Lever arms `[l_i, l_j]` of a contact of branch length `length` between radii `a_i`,
/// `a_j`: the contact point divides the branch in the ratio of the radii.
#[inline]
pub(crate) fn lever_arms(length: f64, a_i: f64, a_j: f64) -> [f64; 2] {
    let s = length / (a_i + a_j);
    [a_i * s, a_j * s]
}

/// Compressed-column pattern of a lower triangle from its `(column, row)` entries
/// (sorted and deduplicated in place): `(col_ptr, row_idx)`, rows ascending within each
/// column, for faer's symbolic Cholesky.
pub(crate) fn lower_csc(pairs: &mut Vec<(u32, u32)>, n: usize) -> (Vec<usize>, Vec<usize>) {
    pairs.sort_unstable();
    pairs.dedup();
    let mut col_ptr = vec![0usize; n + 1];
    for &(col, _) in pairs.iter() {
        col_ptr[col as usize + 1] += 1;
    }
    for j in 0..n {
        col_ptr[j + 1] += col_ptr[j];
    }
    let row_idx = pairs.iter().map(|&(_, r)| r as usize).collect();
    (col_ptr, row_idx)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rigid rotation gives no force: `C V = 0` for `v_i = Omega perp(x_i)`,
    /// `omega_i = Omega`, whatever the radii and the gap.
    #[test]
    fn block_is_objective() {
        let (xi, xj) = (DVec2::new(0.3, -0.2), DVec2::new(1.4, 0.5));
        let (ai, aj) = (0.45, 0.7);
        let r = xj - xi;
        let n = r / r.length();
        let l = lever_arms(r.length(), ai, aj);
        let mut b = [0.0; 36];
        block(3, n, 2.0, 0.7, l, false, &mut b);
        let om = 1.3;
        let v = [-om * xi.y, om * xi.x, om, -om * xj.y, om * xj.x, om];
        for row in 0..6 {
            let f: f64 = (0..6).map(|c| b[row * 6 + c] * v[c]).sum();
            assert!(f.abs() < 1e-14, "row {row}: {f}");
        }
        // A translation too.
        let v = [0.4, -0.9, 0.0, 0.4, -0.9, 0.0];
        for row in 0..6 {
            let f: f64 = (0..6).map(|c| b[row * 6 + c] * v[c]).sum();
            assert!(f.abs() < 1e-14);
        }
        // The normal part alone is the Laplacian block.
        let mut b2 = [0.0; 36];
        block(2, n, 2.0, 0.0, l, false, &mut b2);
        assert_eq!(b2[0], 2.0 * n.x * n.x);
        assert_eq!(b2[2], -(2.0 * n.x * n.x));
        block(3, n, 2.0, 0.0, l, false, &mut b);
        for (a, p) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            for (c, q) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                let x = b[(3 * a + p) * 6 + 3 * c + q];
                let y = b2[(2 * a + p) * 4 + 2 * c + q];
                assert!((x - y).abs() < 1e-15);
            }
        }
    }
}
