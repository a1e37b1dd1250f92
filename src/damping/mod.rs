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
//! `C = sum_c eta_n g_n g_n^T + eta_t g_t g_t^T` ([`Space::block`](crate::Space::block),
//! per dimension; in 3D the slip has two components): with normal dashpots only it
//! is the weighted Laplacian `sum eta_hat n n^T` of model.md section 7.
//!
//! ## The layer
//!
//! - `DofMap`: which particle component is an unknown, which is prescribed (a platen
//!   velocity), which unknowns several particles share (a rigid platen), and the mass
//!   (or moment of inertia) on each unknown;
//! - `SparseSystem`: the lower-triangle pattern of a set of particle pairs (a superset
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

mod amg;
mod blocks;
mod level;
pub mod market;
pub(crate) mod ordering;
mod pcg;
mod system;
mod transfer;

pub use system::SolverStats;
pub(crate) use system::{OrderingPolicy, SparseSystem};

/// One component of one particle in the damping system.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Dof {
    /// An unknown (its index).
    Free(u32),
    /// A prescribed velocity (m/s or rad/s): it moves to the right-hand side.
    Fixed(f64),
}

/// Which unknown each particle component is: `comps` components per particle (`dim`:
/// the velocity; `dim` + the spin's components: velocity and spin), `dof[comps i + p]` for
/// component `p` of particle `i`.
#[derive(Debug, Clone, Default)]
pub(crate) struct DofMap {
    pub comps: usize,
    /// Translational components per particle (the dimension).
    pub dim: usize,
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

    /// The block of every unknown for block Jacobi: `2 i` for the translations of
    /// particle `i`, `2 i + 1` for its spin, `u64::MAX - u` for an unknown `u` shared by a
    /// group (alone in its block).
    pub fn blocks(&self) -> Vec<u64> {
        let mut block = vec![0u64; self.ndof];
        for p in 0..self.dof.len() / self.comps.max(1) {
            for c in 0..self.comps {
                if let Dof::Free(d) = self.get(p, c) {
                    let d = d as usize;
                    block[d] = if self.share[d] == 1 {
                        2 * p as u64 + u64::from(c >= self.dim)
                    } else {
                        u64::MAX - d as u64
                    };
                }
            }
        }
        block
    }

    /// Fills `mass` and `share` from the per-particle masses and (with spins) moments of
    /// inertia, in particle order.
    pub fn finish(&mut self, masses: &[f64], inertia: Option<&[f64]>) {
        debug_assert!(
            self.dim > 0 && self.dim <= self.comps,
            "dof map without a dimension"
        );
        self.mass.clear();
        self.mass.resize(self.ndof, 0.0);
        self.share.clear();
        self.share.resize(self.ndof, 0);
        for i in 0..masses.len() {
            for p in 0..self.comps {
                if let Dof::Free(d) = self.get(i, p) {
                    let m = if p < self.dim {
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

// The block and the velocity form of one contact's dashpot are per dimension:
// `Space::block` and `Space::dashpot` (crate::space), the one place each is written.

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
    use crate::space::{Space, D2};
    use glam::DVec2;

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
        D2::block(3, n, 2.0, 0.7, l, false, &mut b);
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
        D2::block(2, n, 2.0, 0.0, l, false, &mut b2);
        assert_eq!(b2[0], 2.0 * n.x * n.x);
        assert_eq!(b2[2], -(2.0 * n.x * n.x));
        D2::block(3, n, 2.0, 0.0, l, false, &mut b);
        for (a, p) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            for (c, q) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                let x = b[(3 * a + p) * 6 + 3 * c + q];
                let y = b2[(2 * a + p) * 4 + 2 * c + q];
                assert!((x - y).abs() < 1e-15);
            }
        }
    }
}
