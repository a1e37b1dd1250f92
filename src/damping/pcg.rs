//! Conjugate gradients on the assembled damping system, preconditioned by its diagonal
//! blocks (block Jacobi) or by one multigrid V-cycle (`super::amg`), warm-started from the
//! last solution: the iterative alternative to the sparse Cholesky factorisation for
//! systems whose factor does not fit or costs too much.
//!
//! ## The maths
//!
//! `C` is symmetric positive definite (with the `eps diag(C)` regularisation of the
//! inertia-free step), so conjugate gradients preconditioned by any symmetric positive
//! definite `M^-1` converge. `M` is the block diagonal of `C`: each particle's own
//! `DIM x DIM` block (of its translational unknowns; a shared platen unknown, or a spin, its
//! own 1 x 1 block), inverted once per solve by Cholesky. With normal dashpots a particle's
//! block is `sum_c eta_c n_c n_c^T`: strongly anisotropic for a particle with few or
//! coplanar contacts, which the scalar diagonal does not see. Each iteration is one
//! product with `C` and two fused vector passes, in memory of order the matrix's entries,
//! where the factor of a 3D network grows like `N^(4/3)`.
//!
//! ## The operator
//!
//! [`CgOperator`] holds `C` in full (both triangles) by block rows ([`BlockRows`](super::level::BlockRows): the
//! rows of one preconditioner block share their 32-bit column indices, their values side
//! by side), its unknowns renumbered by the geometric nested dissection of the particles
//! (neighbours get nearby numbers: the product reads `v` from cache), each entry a copy of
//! one entry of the assembled lower triangle (refreshed every solve, the pattern only
//! when the contacts change; a column whose entries in a block are all zero now, a pair
//! of the pattern near contact but not in it, is left out: the same bits for a fifth
//! fewer entries; compressed rows are built as well for the multigrid). A coupling of two
//! spheres by one dashpot, `-eta_hat n n^T`, is kept as `w = sqrt(eta_hat) n` recovered
//! from its assembled block (to the assembly's own rounding), its product `-w (w . v)`:
//! at 1e5 spheres the block rows shrink from 77.5 to 34.5 MB. Row products and
//! every reduction run over fixed chunks of [`CHUNK`](super::level::CHUNK) rows, the partial sums added in
//! chunk order, so a solve gives the same bits on any number of threads (and serially).
//! The iteration stops at the relative residual `|b - C x| <= tol |b|`. In the creeping
//! limit the velocities change little from step to step, so starting from the last
//! solution saves the iterations the first decades of the residual would cost. Nearly
//! floppy parts (eigenvalues near `eps`) converge slowly: the count is reported
//! ([`super::SolverStats::cg_iterations`]) and a solve that does not reach the tolerance
//! within its iteration budget is an error, never a silently inexact velocity.

use super::level::{each, rank_one, split, Level, View};

/// The damping matrix for conjugate gradients (module docs): full compressed rows in the
/// nested-dissection numbering, with the block-Jacobi preconditioner.
#[derive(Debug, Default)]
pub(crate) struct CgOperator {
    /// `fwd[new] = old` unknown.
    fwd: Vec<u32>,
    /// The pattern by block rows (new numbers): per preconditioner block, the union of
    /// its rows' pattern columns (`ucols[ucol_at[b]..ucol_at[b + 1]]`, in order) and, per
    /// such column and row of the block, the entry's position in the assembled lower
    /// triangle (`NO_ENTRY` where the row has none): `usrc[usrc_at[b] + m k + i]`.
    ucol_at: Vec<usize>,
    ucols: Vec<u32>,
    usrc_at: Vec<usize>,
    usrc: Vec<u32>,
    /// Per unknown (new numbers): whether it starts a block of three (a sphere's
    /// translations), whose couplings to a sphere's rows may be of rank one
    /// ([`BlockRows`](super::level::BlockRows)).
    sphere: Vec<bool>,
    /// The pattern's entries whose current value is not zero (the operator's matrix).
    level: Level,
}

/// A block row's column that one of its rows does not have.
const NO_ENTRY: u32 = u32::MAX;

impl CgOperator {
    /// The operator of the lower-triangle pattern `(col_ptr, row_idx)` numbered by `fwd`
    /// (`fwd[new] = old`), with preconditioner blocks given as runs of new numbers:
    /// `block_of_old[d]` names the block of unknown `d` (unknowns of one block must be
    /// consecutive in `fwd`).
    pub fn new(col_ptr: &[usize], row_idx: &[usize], fwd: &[usize], block_of_old: &[u64]) -> Self {
        let n = fwd.len();
        let mut inv = vec![0u32; n];
        for (k, &d) in fwd.iter().enumerate() {
            inv[d] = k as u32;
        }
        let mut count = vec![0usize; n + 1];
        for j in 0..n {
            for &i in &row_idx[col_ptr[j]..col_ptr[j + 1]] {
                count[inv[i] as usize + 1] += 1;
                if i != j {
                    count[inv[j] as usize + 1] += 1;
                }
            }
        }
        for r in 0..n {
            count[r + 1] += count[r];
        }
        let row_ptr = count.clone();
        let nnz = row_ptr[n];
        let mut fill = count;
        let (mut col, mut src) = (vec![0u32; nnz], vec![0u32; nnz]);
        for j in 0..n {
            for e in col_ptr[j]..col_ptr[j + 1] {
                let i = row_idx[e];
                let (ni, nj) = (inv[i] as usize, inv[j] as usize);
                col[fill[ni]] = nj as u32;
                src[fill[ni]] = e as u32;
                fill[ni] += 1;
                if i != j {
                    col[fill[nj]] = ni as u32;
                    src[fill[nj]] = e as u32;
                    fill[nj] += 1;
                }
            }
        }
        // Columns in order within each row.
        for r in 0..n {
            let (a, b) = (row_ptr[r], row_ptr[r + 1]);
            let mut row: Vec<(u32, u32)> = col[a..b]
                .iter()
                .copied()
                .zip(src[a..b].iter().copied())
                .collect();
            row.sort_unstable();
            for (k, (c, e)) in row.into_iter().enumerate() {
                col[a + k] = c;
                src[a + k] = e;
            }
        }
        let mut block_start = vec![];
        for k in 0..n {
            if k == 0 || block_of_old[fwd[k]] != block_of_old[fwd[k - 1]] {
                block_start.push(k as u32);
            }
        }
        block_start.push(n as u32);
        let (mut ucol_at, mut ucols, mut usrc_at, mut usrc) = (vec![0], vec![], vec![0], vec![]);
        let (mut merged, mut at): (Vec<u32>, Vec<usize>) = (vec![], vec![]);
        for w in block_start.windows(2) {
            let (s0, m) = (w[0] as usize, (w[1] - w[0]) as usize);
            merged.clear();
            merged.extend_from_slice(&col[row_ptr[s0]..row_ptr[s0 + m]]);
            merged.sort_unstable();
            merged.dedup();
            // Each row's columns are in order: one pointer per row walks along the union.
            at.clear();
            at.extend((0..m).map(|i| row_ptr[s0 + i]));
            for &c in &merged {
                for (i, e) in at.iter_mut().enumerate() {
                    if *e < row_ptr[s0 + i + 1] && col[*e] == c {
                        usrc.push(src[*e]);
                        *e += 1;
                    } else {
                        usrc.push(NO_ENTRY);
                    }
                }
            }
            ucols.extend_from_slice(&merged);
            ucol_at.push(ucols.len());
            usrc_at.push(usrc.len());
        }
        let mut sphere = vec![false; n];
        for w in block_start.windows(2) {
            if w[1] - w[0] == 3 {
                sphere[w[0] as usize] = true;
            }
        }
        Self {
            fwd: fwd.iter().map(|&d| d as u32).collect(),
            ucol_at,
            ucols,
            usrc_at,
            usrc,
            sphere,
            level: Level::new(vec![0; n + 1], vec![], vec![], block_start),
        }
    }

    /// Unknowns.
    pub fn len(&self) -> usize {
        self.fwd.len()
    }

    /// `fwd[new] = old` unknown.
    pub fn fwd(&self) -> &[u32] {
        &self.fwd
    }

    /// The matrix and its blocks.
    pub fn view(&self) -> View<'_> {
        self.level.view()
    }

    /// Copies the assembled lower-triangle `values` into the operator, leaving out the
    /// pattern's entries that are zero now, and inverts the preconditioner's blocks.
    ///
    /// The pattern holds every pair within a margin of contact (so that contacts forming
    /// nearby keep it), a fifth of its entries at 4,000 spheres; a zero entry adds an exact
    /// `0.0` to a row's sum, so leaving it out gives the same bits for less memory traffic.
    ///
    /// The products read the matrix by block rows ([`BlockRows`](super::level::BlockRows): a column is left out of
    /// a block when all its rows' entries are zero); `csr` also keeps the compressed rows,
    /// which the multigrid's set-up reads.
    ///
    /// Returns false when a block is not positive definite (it cannot be: the matrix is).
    pub fn refresh(&mut self, values: &[f64], csr: bool) -> bool {
        let lv = &mut self.level;
        lv.row_ptr.clear();
        lv.col.clear();
        lv.val.clear();
        lv.row_ptr.push(0);
        if csr {
            // Row `i` of block `b`: the block's columns where the row has a nonzero entry.
            for (b, w) in lv.block_start.windows(2).enumerate() {
                let m = (w[1] - w[0]) as usize;
                let cols = &self.ucols[self.ucol_at[b]..self.ucol_at[b + 1]];
                let srcs = &self.usrc[self.usrc_at[b]..self.usrc_at[b + 1]];
                for i in 0..m {
                    for (&c, src) in cols.iter().zip(srcs.chunks_exact(m)) {
                        if src[i] != NO_ENTRY && values[src[i] as usize] != 0.0 {
                            lv.col.push(c);
                            lv.val.push(values[src[i] as usize]);
                        }
                    }
                    lv.row_ptr.push(lv.col.len());
                }
            }
        }
        let mut br = lv.rows.take().unwrap_or_default();
        br.col_at.clear();
        br.cols.clear();
        br.val_at.clear();
        br.val.clear();
        br.r1_at.clear();
        br.r1_cols.clear();
        br.r1_w.clear();
        br.col_at.push(0);
        br.r1_at.push(0);
        let value = |e: u32| {
            if e == NO_ENTRY {
                0.0
            } else {
                values[e as usize]
            }
        };
        for (b, w) in lv.block_start.windows(2).enumerate() {
            let (s, m) = (w[0] as usize, (w[1] - w[0]) as usize);
            br.val_at.push(br.val.len());
            let cols = &self.ucols[self.ucol_at[b]..self.ucol_at[b + 1]];
            let srcs = &self.usrc[self.usrc_at[b]..self.usrc_at[b + 1]];
            let mut k = 0;
            while k < cols.len() {
                let c = cols[k] as usize;
                // Another sphere's three unknowns, from a sphere's rows: one dashpot's block?
                if m == 3 && c != s && self.sphere[c] && cols.get(k + 2) == Some(&(c as u32 + 2)) {
                    let mut a = [[0.0; 3]; 3];
                    for (l, src) in srcs[3 * k..3 * k + 9].chunks_exact(3).enumerate() {
                        for r in 0..3 {
                            a[r][l] = value(src[r]);
                        }
                    }
                    if a.iter().flatten().all(|&v| v == 0.0) {
                        k += 3;
                        continue;
                    }
                    if let Some(w) = rank_one(&a) {
                        br.r1_cols.push(c as u32);
                        br.r1_w.push(w);
                        k += 3;
                        continue;
                    }
                }
                let at = br.val.len();
                br.val
                    .extend(srcs[m * k..m * (k + 1)].iter().map(|&e| value(e)));
                if br.val[at..].iter().all(|&v| v == 0.0) {
                    br.val.truncate(at);
                } else {
                    br.cols.push(c as u32);
                }
                k += 1;
            }
            br.col_at.push(br.cols.len());
            br.r1_at.push(br.r1_cols.len());
        }
        lv.rows = Some(br);
        lv.invert_blocks()
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn add2(v: Vec<(f64, f64)>) -> (f64, f64) {
    v.into_iter()
        .fold((0.0, 0.0), |(a, b), (c, d)| (a + c, b + d))
}

/// What a conjugate-gradient solve did ([`preconditioned_cg`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CgOutcome {
    /// Iterations run.
    pub iterations: usize,
    /// How the iteration ended.
    pub ending: Ending,
    /// Lanczos estimate of the preconditioned condition number `kappa(M^-1 A)` from the
    /// iteration's coefficients ([`lanczos_condition`]; 0 without an iteration).
    pub condition: f64,
}

/// Preconditioned conjugate gradients for `A x = b` on `op` (refreshed with the current
/// values): block Jacobi, or one V-cycle of `mg` (set up for these values) per
/// iteration. `x_old` holds the starting guess on entry and the solution on return (both
/// in the assembled numbering). `work` is reused scratch (the last two vectors keep the
/// step lengths `alpha` and the ratios `beta` for the condition estimate). Returns the
/// iterations, whether `|b - A x| <= tol |b|` was reached within `max_iter`, and the
/// condition estimate. The same bits on any number of threads.
#[allow(clippy::too_many_arguments)]
pub(crate) fn preconditioned_cg(
    op: &CgOperator,
    mg: Option<&mut super::amg::Multigrid>,
    pool: Option<&rayon::ThreadPool>,
    b_old: &[f64],
    x_old: &mut [f64],
    tol: f64,
    max_iter: usize,
    work: &mut [Vec<f64>; 8],
) -> CgOutcome {
    let [vectors @ .., alphas, betas] = work;
    alphas.clear();
    betas.clear();
    let (iterations, ending) = cg_iterations(
        op, mg, pool, b_old, x_old, tol, max_iter, vectors, alphas, betas,
    );
    CgOutcome {
        iterations,
        ending,
        condition: lanczos_condition(alphas, betas),
    }
}

/// How a conjugate-gradient solve ended ([`CgOutcome::ending`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Ending {
    /// `|b - A x| <= tol |b|` within the budget.
    Converged,
    /// The budget ran out first.
    Budget,
    /// It broke down: the matrix's curvature `p . A p` or the preconditioner's
    /// `r . M^-1 r` was not positive and finite (neither can be for symmetric positive
    /// definite `A` and `M`); the cause named.
    Breakdown(&'static str),
}

/// The curvature `p . A p` was not positive (the matrix is not positive definite).
const MATRIX_BREAKDOWN: &str = "the matrix's curvature p . A p was not positive and finite";
/// `r . M^-1 r` was not positive (the preconditioner is not positive definite).
const PRECONDITIONER_BREAKDOWN: &str =
    "the preconditioned residual r . M^-1 r was not positive and finite";

/// The iterations of [`preconditioned_cg`], recording each `alpha` and `beta`.
#[allow(clippy::too_many_arguments)]
fn cg_iterations(
    op: &CgOperator,
    mut mg: Option<&mut super::amg::Multigrid>,
    pool: Option<&rayon::ThreadPool>,
    b_old: &[f64],
    x_old: &mut [f64],
    tol: f64,
    max_iter: usize,
    work: &mut [Vec<f64>; 6],
    alphas: &mut Vec<f64>,
    betas: &mut Vec<f64>,
) -> (usize, Ending) {
    let n = op.len();
    let view = op.view();
    let bd = view.bounds;
    let [b, x, r, z, p, q] = work;
    for v in [&mut *b, &mut *x, &mut *r, &mut *z, &mut *p, &mut *q] {
        v.clear();
        v.resize(n, 0.0);
    }
    for k in 0..n {
        b[k] = b_old[op.fwd[k] as usize];
        x[k] = x_old[op.fwd[k] as usize];
    }
    let b: &[f64] = b;
    let chunk_dot = |u: &[f64], v: &[f64]| -> f64 {
        each(pool, (0..bd.len() - 1).collect(), |_, c: usize| {
            dot(&u[bd[c]..bd[c + 1]], &v[bd[c]..bd[c + 1]])
        })
        .into_iter()
        .sum::<f64>()
    };
    let bnorm = chunk_dot(b, b).sqrt();
    if bnorm == 0.0 {
        x_old.iter_mut().for_each(|e| *e = 0.0);
        return (0, Ending::Converged);
    }
    let write_back = |x: &[f64], x_old: &mut [f64]| {
        for (k, &v) in x.iter().enumerate() {
            x_old[op.fwd[k] as usize] = v;
        }
    };
    let multigrid = mg.is_some();
    // z = M^-1 r for the multigrid (block Jacobi is fused into the vector passes);
    // returns r . z.
    let mut vcycle = |r: &[f64], z: &mut [f64]| -> f64 {
        if let Some(m) = mg.as_deref_mut() {
            m.apply(pool, view, r, z);
        }
        chunk_dot(r, z)
    };
    // r = b - A x, z = M^-1 r; returns (r . r, r . z).
    // (z only for block Jacobi: the caller applies the V-cycle.)
    let residual = |x: &[f64], q: &mut [f64], r: &mut [f64], z: &mut [f64]| -> (f64, f64) {
        view.apply_dot(pool, x, q);
        let q: &[f64] = q;
        let items: Vec<_> = split(r, bd).into_iter().zip(split(z, bd)).collect();
        let (rr, rz) = add2(each(pool, items, |c, (rs, zs)| {
            let a = bd[c];
            for (k, rv) in rs.iter_mut().enumerate() {
                *rv = b[a + k] - q[a + k];
            }
            if multigrid {
                (dot(rs, rs), 0.0)
            } else {
                view.precondition(c, rs, zs)
            }
        }));
        (rr, rz)
    };
    let (rr, mut rz) = residual(x, q, r, z);
    if multigrid {
        rz = vcycle(r, z);
    }
    if rr.sqrt() <= tol * bnorm {
        write_back(x, x_old);
        return (0, Ending::Converged);
    }
    if !(rz > 0.0 && rz.is_finite()) {
        return (0, Ending::Breakdown(PRECONDITIONER_BREAKDOWN));
    }
    p.copy_from_slice(z);
    for it in 1..=max_iter {
        let pq = view.apply_dot(pool, p, q);
        if !(pq > 0.0 && pq.is_finite()) {
            return (it, Ending::Breakdown(MATRIX_BREAKDOWN));
        }
        let alpha = rz / pq;
        alphas.push(alpha);
        let (pr, qr): (&[f64], &[f64]) = (p, q);
        let items: Vec<_> = split(x, bd)
            .into_iter()
            .zip(split(r, bd))
            .zip(split(z, bd))
            .collect();
        let (rr, rz_fused) = add2(each(pool, items, |c, ((xs, rs), zs)| {
            let a = bd[c];
            for k in 0..xs.len() {
                xs[k] += alpha * pr[a + k];
                rs[k] -= alpha * qr[a + k];
            }
            if multigrid {
                (dot(rs, rs), 0.0)
            } else {
                view.precondition(c, rs, zs)
            }
        }));
        let converged = rr.sqrt() <= tol * bnorm;
        let mut rz_new = rz_fused;
        if converged {
            // The recursive residual drifts from the true one by round-off: confirm.
            let (true_rr, true_rz) = residual(x, q, r, z);
            if true_rr.sqrt() <= tol * bnorm {
                write_back(x, x_old);
                return (it, Ending::Converged);
            }
            rz_new = if multigrid { vcycle(r, z) } else { true_rz };
        } else if multigrid {
            rz_new = vcycle(r, z);
        }
        if !(rz_new > 0.0 && rz_new.is_finite()) {
            return (it, Ending::Breakdown(PRECONDITIONER_BREAKDOWN));
        }
        let beta = rz_new / rz;
        betas.push(beta);
        rz = rz_new;
        let zr: &[f64] = z;
        each(pool, split(p, bd), |c, ps| {
            let a = bd[c];
            for (k, pv) in ps.iter_mut().enumerate() {
                *pv = zr[a + k] + beta * *pv;
            }
        });
    }
    (max_iter, Ending::Budget)
}

/// The extreme eigenvalues' ratio of the Lanczos tridiagonal matrix of a conjugate-gradient
/// run with step lengths `alphas` and ratios `betas` (`beta_j = (r_(j+1) . z_(j+1)) / (r_j
/// . z_j)`): diagonal `1 / alpha_0` and `1 / alpha_j + beta_(j-1) / alpha_(j-1)`,
/// off-diagonal `sqrt(beta_j) / alpha_j` (Saad, *Iterative methods for sparse linear
/// systems*, section 6.7.3). Its eigenvalues (Ritz values) lie inside the spectrum of
/// `M^-1 A` and converge to its extremes first, so the ratio is a lower bound of
/// `kappa(M^-1 A)` that tightens with the iterations; 0 without an iteration.
fn lanczos_condition(alphas: &[f64], betas: &[f64]) -> f64 {
    let k = alphas.len();
    if k == 0
        || alphas
            .iter()
            .chain(betas)
            .any(|v| !(v.is_finite() && *v > 0.0))
    {
        return 0.0;
    }
    // Every iteration but the last records its `beta` (the last may as well).
    debug_assert!(betas.len() + 1 >= k);
    let diag: Vec<f64> = (0..k)
        .map(|j| {
            let prev = if j == 0 {
                0.0
            } else {
                betas[j - 1] / alphas[j - 1]
            };
            1.0 / alphas[j] + prev
        })
        .collect();
    let off: Vec<f64> = (0..k - 1).map(|j| betas[j].sqrt() / alphas[j]).collect();
    let (lo, hi) = tridiagonal_extremes(&diag, &off);
    if lo > 0.0 {
        hi / lo
    } else {
        f64::INFINITY
    }
}

/// Smallest and largest eigenvalue of the symmetric tridiagonal matrix with diagonal
/// `d` and off-diagonal `e` (`e.len() = d.len() - 1`), by bisection on the Sturm count
/// (the negative pivots of `T - x I = L D L^T`) inside the Gershgorin interval, each to a
/// relative `1e-12` of itself.
pub(super) fn tridiagonal_extremes(d: &[f64], e: &[f64]) -> (f64, f64) {
    let n = d.len();
    let radius = |i: usize| {
        let left = if i > 0 { e[i - 1].abs() } else { 0.0 };
        let right = if i + 1 < n { e[i].abs() } else { 0.0 };
        left + right
    };
    let lo0 = (0..n)
        .map(|i| d[i] - radius(i))
        .fold(f64::INFINITY, f64::min);
    let hi0 = (0..n)
        .map(|i| d[i] + radius(i))
        .fold(f64::NEG_INFINITY, f64::max);
    let width = (hi0 - lo0).max(f64::MIN_POSITIVE);
    // Eigenvalues below x.
    let below = |x: f64| {
        let mut count = 0;
        let mut q = 1.0;
        for i in 0..n {
            let coupling = if i > 0 { e[i - 1] * e[i - 1] / q } else { 0.0 };
            q = d[i] - x - coupling;
            if q == 0.0 {
                q = -f64::EPSILON * width;
            }
            if q < 0.0 {
                count += 1;
            }
        }
        count
    };
    // The `m`-th eigenvalue (1-based): the least x with `below(x) >= m`.
    let nth = |m: usize| {
        let (mut a, mut b) = (lo0, hi0);
        while b - a > 1e-12 * a.abs().max(b.abs()) {
            let mid = 0.5 * (a + b);
            if mid <= a || mid >= b {
                break;
            }
            if below(mid) >= m {
                b = mid;
            } else {
                a = mid;
            }
        }
        0.5 * (a + b)
    };
    (nth(1), nth(n))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A deterministic uniform number in `[0, 1)` (the damping layer's tests).
    pub(crate) fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The lower triangle of the dense symmetric `nd x nd` matrix as CSC `(col_ptr, rows,
    /// values)`, with the entries `(i >= j)` that `keep` selects.
    pub(crate) fn lower_csc(
        dense: &[f64],
        nd: usize,
        keep: impl Fn(usize, usize) -> bool,
    ) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
        let (mut col_ptr, mut rows, mut vals) = (vec![0usize], vec![], vec![]);
        for j in 0..nd {
            for i in (j..nd).filter(|&i| keep(i, j)) {
                rows.push(i);
                vals.push(dense[i * nd + j]);
            }
            col_ptr.push(rows.len());
        }
        (col_ptr, rows, vals)
    }

    /// A chain of `nd / 3` particles, `diagonal` on the diagonal and `-1` between
    /// unknowns three apart (each component alike), with block Jacobi by particle.
    pub(crate) fn chain(nd: usize, diagonal: f64) -> CgOperator {
        let (mut col_ptr, mut rows, mut vals) = (vec![0usize], vec![], vec![]);
        for j in 0..nd {
            rows.push(j);
            vals.push(diagonal);
            if j + 3 < nd {
                rows.push(j + 3);
                vals.push(-1.0);
            }
            col_ptr.push(rows.len());
        }
        let fwd: Vec<usize> = (0..nd).collect();
        let block: Vec<u64> = (0..nd as u64).map(|d| d / 3).collect();
        let mut op = CgOperator::new(&col_ptr, &rows, &fwd, &block);
        assert!(op.refresh(&vals, false));
        op
    }

    /// The condition estimate from the conjugate-gradient coefficients against the known
    /// spectrum of a chain: `C = tridiag(-1, 2, -1)` of `n` particles (each of its three
    /// components alike), whose block-Jacobi preconditioned eigenvalues are
    /// `1 - cos(k pi / (n + 1))`, `k = 1..n`.
    #[test]
    fn condition_estimate_matches_a_chains_spectrum() {
        let n = 30;
        let nd = 3 * n;
        let op = chain(nd, 2.0);
        let theta = std::f64::consts::PI / (n + 1) as f64;
        let exact = (1.0 + theta.cos()) / (1.0 - theta.cos());
        let mut s = 3u64;
        let b: Vec<f64> = (0..nd).map(|_| lcg(&mut s) - 0.5).collect();
        let mut work = Default::default();
        // A full run: the Lanczos matrix carries every distinct eigenvalue (n of them).
        let mut x = vec![0.0; nd];
        let full = preconditioned_cg(&op, None, None, &b, &mut x, 1e-13, 1000, &mut work);
        assert!(
            full.ending == Ending::Converged && full.iterations >= n / 2,
            "{full:?}"
        );
        assert!(
            (full.condition - exact).abs() <= 1e-8 * exact,
            "{} against {exact}",
            full.condition
        );
        // A short run: its Ritz values lie inside the spectrum, a lower bound.
        let mut x = vec![0.0; nd];
        let short = preconditioned_cg(&op, None, None, &b, &mut x, 1e-13, 5, &mut work);
        assert!(short.ending == Ending::Budget && short.iterations == 5);
        assert!(
            short.condition > 1.0 && short.condition < exact,
            "{} against {exact}",
            short.condition
        );
        // No iteration allowed, no estimate.
        let none = preconditioned_cg(&op, None, None, &b, &mut x.clone(), 1e-13, 0, &mut work);
        assert_eq!((none.iterations, none.condition), (0, 0.0));
    }

    /// An indefinite matrix with positive definite diagonal blocks (so block Jacobi is
    /// built) ends the iteration with a breakdown naming the curvature, never with a
    /// velocity: a chain of `0.5` on the diagonal and `-1` between unknowns three apart,
    /// whose constant vector has curvature `-1.5` in the interior.
    #[test]
    fn negative_curvature_is_a_breakdown() {
        let nd = 60;
        let op = chain(nd, 0.5);
        let b = vec![1.0; nd];
        let mut x = vec![0.0; nd];
        let mut work = Default::default();
        let out = preconditioned_cg(&op, None, None, &b, &mut x, 1e-10, 1000, &mut work);
        assert_eq!(out.ending, Ending::Breakdown(MATRIX_BREAKDOWN));
        assert_eq!(out.iterations, 1);
    }

    /// One dashpot's block `-eta n n^T` is recovered as `w = sqrt(eta) n`; a block of two
    /// dashpots, a skew block and a positive diagonal are not of rank one.
    #[test]
    fn rank_one_blocks_are_recognised() {
        let block = |terms: &[(f64, [f64; 3])]| {
            let mut a = [[0.0; 3]; 3];
            for &(eta, n) in terms {
                for r in 0..3 {
                    for l in 0..3 {
                        a[r][l] -= eta * n[r] * n[l];
                    }
                }
            }
            a
        };
        let n = [0.48, -0.6, 0.64];
        let w = rank_one(&block(&[(2.5, n)])).expect("one dashpot");
        for k in 0..3 {
            assert!((w[k] - 2.5f64.sqrt() * n[k]).abs() <= 4.0 * f64::EPSILON);
        }
        // Along an axis: one nonzero entry.
        assert_eq!(
            rank_one(&block(&[(4.0, [0.0, 1.0, 0.0])])),
            Some([0.0, 2.0, 0.0])
        );
        assert_eq!(rank_one(&block(&[(1.0, n), (1.0, [0.0, 0.0, 1.0])])), None);
        // Off rank one by far less than a second dashpot, far more than round-off.
        let mut near = block(&[(2.5, n)]);
        near[0][1] += 1e-12;
        near[1][0] += 1e-12;
        assert_eq!(rank_one(&near), None);
        let skew = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]];
        assert_eq!(rank_one(&skew), None);
        let mut positive = block(&[(1.0, n)]);
        positive.iter_mut().flatten().for_each(|v| *v = -*v);
        assert_eq!(rank_one(&positive), None);
    }

    /// A network of four spheres and a shared (platen) unknown: the couplings of one
    /// dashpot are kept as rank-one vectors, the pair with two dashpots and the scalar
    /// unknown's couplings in full, and the product is the dense one to round-off.
    #[test]
    fn rank_one_couplings_give_the_dense_product() {
        let nd = 13;
        let mut s = 11u64;
        let mut dense = vec![0.0; nd * nd];
        let couple = |dense: &mut [f64], i: usize, j: usize, terms: &[(f64, [f64; 3])]| {
            for &(eta, n) in terms {
                for r in 0..3 {
                    for l in 0..3 {
                        let v = eta * n[r] * n[l];
                        dense[(3 * i + r) * nd + 3 * j + l] -= v;
                        dense[(3 * j + r) * nd + 3 * i + l] -= v;
                        dense[(3 * i + r) * nd + 3 * i + l] += v;
                        dense[(3 * j + r) * nd + 3 * j + l] += v;
                    }
                }
            }
        };
        let unit = |s: &mut u64| {
            let v = [lcg(s) - 0.5, lcg(s) - 0.5, lcg(s) - 0.5];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            [v[0] / l, v[1] / l, v[2] / l]
        };
        for (i, j) in [(0, 1), (1, 2), (2, 3)] {
            let (eta, n) = (0.5 + lcg(&mut s), unit(&mut s));
            couple(&mut dense, i, j, &[(eta, n)]);
        }
        let two = [(1.0, unit(&mut s)), (0.7, unit(&mut s))];
        couple(&mut dense, 0, 3, &two);
        // The platen unknown 12 with sphere 0's and 3's z.
        for (d, v) in [(2usize, -0.3), (11, -0.4)] {
            dense[12 * nd + d] = v;
            dense[d * nd + 12] = v;
            dense[d * nd + d] += 0.5;
        }
        for d in 0..nd {
            dense[d * nd + d] += 1.0;
        }
        // The diagonal, each sphere's own block, every coupling.
        let (col_ptr, rows, vals) = lower_csc(&dense, nd, |i, j| {
            i == j || (i < 12 && i / 3 == j / 3) || dense[i * nd + j] != 0.0
        });
        let fwd: Vec<usize> = (0..nd).collect();
        let block: Vec<u64> = (0..nd as u64).map(|d| d / 3).collect();
        let mut op = CgOperator::new(&col_ptr, &rows, &fwd, &block);
        assert!(op.refresh(&vals, false));
        let br = op.level.rows.as_ref().unwrap();
        // Three single-dashpot pairs, each from both sides; the two-dashpot pair full.
        assert_eq!(br.r1_cols.len(), 6, "{:?}", br.r1_cols);
        let row_cols = |b: usize| &br.cols[br.col_at[b]..br.col_at[b + 1]];
        assert!(row_cols(0).contains(&9) && row_cols(3).contains(&0));
        let v: Vec<f64> = (0..nd).map(|_| lcg(&mut s) - 0.5).collect();
        let mut y = vec![0.0; nd];
        op.view().spmv(None, &v, &mut y);
        for r in 0..nd {
            let (mut exact, mut scale) = (0.0, 0.0);
            for c in 0..nd {
                exact += dense[r * nd + c] * v[c];
                scale += (dense[r * nd + c] * v[c]).abs();
            }
            assert!(
                (y[r] - exact).abs() <= 64.0 * f64::EPSILON * scale,
                "row {r}: {} against {exact}",
                y[r]
            );
        }
    }

    /// The operator keeps only the pattern's nonzero entries, and its product has the bits
    /// of the product over the whole pattern (zeros included, in the same column order).
    #[test]
    fn zero_entries_are_left_out_with_the_same_product() {
        // Four 3x3 blocks in a chain plus one pair (0, 3) of the pattern with no contact:
        // its block, and some components of the others, are exactly zero.
        let nd = 12;
        let pairs = [(0usize, 1usize), (1, 2), (2, 3), (0, 3)];
        let mut s = 7u64;
        let mut rnd = || lcg(&mut s);
        let (mut col_ptr, mut rows, mut vals) = (vec![0usize], vec![], vec![]);
        for j in 0..nd {
            let (bj, cj) = (j / 3, j % 3);
            for i in j..nd {
                let bi = i / 3;
                let linked = bi == bj || pairs.contains(&(bj, bi));
                if !linked {
                    continue;
                }
                rows.push(i);
                let v = if bi == bj {
                    if i == j {
                        10.0 + rnd()
                    } else {
                        0.1 * rnd()
                    }
                } else if (bj, bi) == (0, 3) || (i % 3 + cj) % 2 == 1 {
                    0.0
                } else {
                    -rnd()
                };
                vals.push(v);
            }
            col_ptr.push(rows.len());
        }
        let fwd: Vec<usize> = (0..nd).rev().collect();
        let block: Vec<u64> = (0..nd as u64).map(|d| d / 3).collect();
        let mut op = CgOperator::new(&col_ptr, &rows, &fwd, &block);
        assert!(op.refresh(&vals, true));
        let zeros = vals.iter().filter(|&&v| v == 0.0).count();
        let lower = vals.len();
        assert!(zeros >= 9, "the test pattern has zero entries ({zeros})");
        // Full pattern: each off-diagonal lower entry twice, the diagonal once.
        let full = 2 * lower - nd;
        assert_eq!(op.usrc.iter().filter(|&&e| e != NO_ENTRY).count(), full);
        assert_eq!(op.view().col.len(), full - 2 * zeros);
        // The reference: each row of the whole matrix in the new numbering, summed over
        // every column in order (an absent entry adds an exact zero).
        let mut inv = vec![0usize; nd];
        for (k, &d) in fwd.iter().enumerate() {
            inv[d] = k;
        }
        let mut dense = vec![0.0; nd * nd];
        for j in 0..nd {
            for e in col_ptr[j]..col_ptr[j + 1] {
                let (a, b) = (inv[rows[e]], inv[j]);
                dense[a * nd + b] = vals[e];
                dense[b * nd + a] = vals[e];
            }
        }
        let v: Vec<f64> = (0..nd).map(|_| rnd() - 0.5).collect();
        let mut y = vec![0.0; nd];
        op.view().spmv(None, &v, &mut y);
        for r in 0..nd {
            let mut s = 0.0;
            for c in 0..nd {
                s += dense[r * nd + c] * v[c];
            }
            assert_eq!(y[r].to_bits(), s.to_bits(), "row {r}");
        }
        // The compressed rows alone (the multigrid's coarse levels' product) give the
        // same bits as the block rows.
        let csr_only = View {
            rows: None,
            ..op.view()
        };
        let mut y_csr = vec![0.0; nd];
        csr_only.spmv(None, &v, &mut y_csr);
        assert_eq!(
            y_csr.iter().map(|e| e.to_bits()).collect::<Vec<_>>(),
            y.iter().map(|e| e.to_bits()).collect::<Vec<_>>()
        );
        // Block rows without the compressed rows: the same product, the same inverse
        // blocks, and the all-zero block (0, 3) left out.
        let inv = op.view().block_inv.to_vec();
        assert!(op.refresh(&vals, false));
        assert!(op.view().col.is_empty());
        let mut y2 = vec![0.0; nd];
        op.view().spmv(None, &v, &mut y2);
        assert_eq!(
            y2.iter().map(|e| e.to_bits()).collect::<Vec<_>>(),
            y.iter().map(|e| e.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(op.view().block_inv, &inv[..]);
        let br = op.level.rows.as_ref().unwrap();
        assert_eq!(
            br.cols.len(),
            op.ucols.len() - 2 * 3,
            "the zero block's columns kept"
        );
    }
}
