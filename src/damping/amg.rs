//! Aggregation algebraic multigrid with the rigid motions as its near-null space: the
//! preconditioner of conjugate gradients whose iteration count grows far more slowly with
//! the specimen than block Jacobi's (which grows like its size, `super::pcg`).
//!
//! ## The maths
//!
//! A damping matrix `C` of dashpots between particles is, like a stiffness matrix of
//! springs, nearly singular on the rigid motions: a translation or a rotation
//! (`v = Omega x (x - x0)`, spins `omega = Omega`) stretches no dashpot, so only the
//! `eps diag(C)` regularisation and the platens resist it. Block Jacobi damps the errors
//! that vary from particle to particle and leaves the smooth ones, which look locally like
//! rigid motions; multigrid removes those on coarser levels.
//!
//! Each level `l` (level 0 is `C` in the operator's numbering) is built anew for every
//! solve from the current values, so the preconditioner holds no state between solves
//! (a restart continues with the same bits). Keeping a hierarchy for later steps was
//! measured and lost: on 30,000 spheres in compression (contacts forming every step) a
//! hierarchy refreshed every 3rd or 10th step took 146 or 211 iterations a step
//! against 80 (docs/performance.md, "The V-cycle's cost"):
//!
//! 1. **Strength and aggregation.** Nodes are the preconditioner blocks (a particle's
//!    translations, its spins, a platen unknown). Nodes `i, j` are strongly coupled when
//!    `|C_ij|_F >= theta sqrt(|C_ii|_F |C_jj|_F)`, `theta =` [`THETA`]. Aggregates are
//!    grown greedily in the operator's nested-dissection order (Vanek, Mandel and Brezina
//!    1996): a node whose strong neighbours are all free starts an aggregate with them;
//!    the nodes left join the aggregate of a strong neighbour; what remains forms
//!    aggregates with its free neighbours. A node without strong neighbours is left to
//!    the smoother (block Jacobi solves its own block exactly); a platen unknown, coupled
//!    to a whole face of particles, is an aggregate of its own on every level.
//! 2. **Prolongator.** The near-null space `B` on level 0 holds, per dof, the `DIM`
//!    translations and the rotations (3 in 3D, 1 in 2D) about the particles' centroid. On
//!    each aggregate `B_a = Q_a R_a` (modified Gram-Schmidt, twice, dropping a column whose
//!    remainder is below `1e-8` of its norm: a single particle carries no rotation, two
//!    carry none about their common axis); the prolongator `P` has the blocks `Q_a`, the
//!    next level's `B` is `R_a`, so that `P B_(l+1) = B_l` exactly: every level
//!    represents the rigid motions of every aggregate.
//! 3. **Coarse operator** `C_(l+1) = P^T C_l P` (symmetric positive definite). This is
//!    plain aggregation: smoothing `P` by a Jacobi step (`(I - omega D^-1 C) P`, smoothed
//!    aggregation) halved the iterations on an FCC lattice (36 to 19 at 94,000 unknowns)
//!    but widened the 3D coarse stencils until the coarse operators held 1.7 times the
//!    entries of `C`, and the setup took 19 times longer: it lost (docs/performance.md).
//! 4. Coarsening stops at [`COARSE_MAX`] unknowns (or when a level keeps more than 80 % of
//!    the unknowns): the last level is solved by a dense Cholesky factorisation.
//! 5. **Storage for the cycle.** Each coarse operator is kept by dense node blocks and
//!    each prolongator by aggregate rows (`super::blocks`, `super::transfer`), which the cycle streams; the
//!    compressed rows the set-up formed stay for the next level's set-up.
//!
//! The V-cycle smooths each level with a Chebyshev polynomial of degree
//! [`CHEBYSHEV_DEGREE`] in the block-Jacobi operator `D^-1 C_l` (`chebyshev`), tuned to
//! damp its eigenvalues in `[rho / 30, rho]` (`rho` the largest, by [`LANCZOS_STEPS`]
//! Lanczos steps, times 1.1), before and after the coarse correction; the same
//! polynomial on both sides makes the cycle a symmetric positive definite operator, so
//! it preconditions conjugate gradients. A polynomial smoother needs only products, so
//! it runs on row chunks like the rest, the same bits on any number of threads. Against
//! the one damped block-Jacobi sweep it replaced (`omega = 4 / (3 rho)`, the degree-1
//! member of the family), degree 3 cut the iterations at 1e4 / 3e4 / 1e5 spheres from
//! 61 / 89 / 172 to 32 / 41 / 67; an iteration streams 2.3 times the bytes, so the time
//! per solve stayed within the noise at 1e4 and 3e4 and fell 22 % at 1e5
//! (docs/performance.md, "A polynomial smoother"). (Its
//! matrices stay in double precision: rounded to single precision, `C` loses the
//! `1e-9` regularisation of its nearly rigid modes and is no longer positive definite.)
//! Every product runs over row chunks on the
//! simulation's threads, each row summed in one order, and the aggregation is serial: the
//! same bits on any number of threads.
//!
//! **What an iteration costs.** One V-cycle makes two products with each level's
//! operator, two passes over its inverted blocks and one with `P` and `P^T`; with the
//! outer product, an iteration streams about four times the bytes of a block-Jacobi
//! iteration ([`Multigrid::cycle_bytes`], `SolverStats::bytes_per_iteration`), and both
//! run at this machine's memory bandwidth, so the multigrid pays only where it needs
//! fewer than about a quarter of block Jacobi's iterations (docs/performance.md).

use super::blocks::NodeBlocks;
use super::level::{cholesky_solve, each, Level, View};
use super::transfer::Transfer;

/// Strength-of-connection threshold of the aggregation (Vanek et al.'s 0.08 for
/// elasticity).
pub(crate) const THETA: f64 = 0.08;
/// Unknowns of the coarsest level, solved by a dense factorisation.
pub(crate) const COARSE_MAX: usize = 600;
/// Lanczos steps of the spectral-radius estimate.
pub(crate) const LANCZOS_STEPS: usize = 12;
/// Degree of the Chebyshev smoother (products with the level's operator per sweep).
pub(crate) const CHEBYSHEV_DEGREE: usize = 3;
/// The Chebyshev smoother damps the eigenvalues of `D^-1 C` in `[rho / CHEBYSHEV_RATIO,
/// rho]` (`rho` the largest, estimated); the coarse levels take the rest.
pub(crate) const CHEBYSHEV_RATIO: f64 = 30.0;
/// Unknowns of the last level beyond which it is smoothed rather than factorised (the
/// coarsening stalled).
const DENSE_MAX: usize = 3000;
/// Levels at most.
const MAX_LEVELS: usize = 12;

/// Per dof of level 0 (in the operator's numbering): what it is in the near-null space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum DofKind {
    /// Translation component `c` of a particle at `x` (m, relative to the centroid).
    Translation { c: u8, x: [f64; 3] },
    /// Spin component `c` (one in 2D, about z).
    Spin { c: u8 },
    /// A platen unknown (an aggregate of its own).
    Shared,
}

/// Compressed rows.
#[derive(Debug, Default, Clone)]
struct Csr {
    ptr: Vec<usize>,
    col: Vec<u32>,
    val: Vec<f64>,
}

/// One coarse level: the transfer from the level above and this level's operator.
#[derive(Debug, Clone)]
struct Coarse {
    /// Prolongator (rows: the finer level's unknowns), which the cycle applies and
    /// transposes.
    transfer: Transfer,
    op: Level,
    /// Largest eigenvalue estimate of `D^-1 C` of the finer level (times 1.1).
    rho_fine: f64,
}

/// The hierarchy (module docs): built by [`Multigrid::setup`] for the current values.
#[derive(Debug, Clone, Default)]
pub(crate) struct Multigrid {
    /// Level 0's dofs.
    kinds: Vec<DofKind>,
    levels: Vec<Coarse>,
    /// Dense Cholesky factor of the last level (row-major lower triangle, n x n), with
    /// the pivots dropped as null (0 on the diagonal).
    chol: Vec<f64>,
    chol_n: usize,
    /// Largest eigenvalue estimate of the last level when it is too large for the dense
    /// solve.
    last_rho: f64,
    /// Near-null vectors per dof (3 in 2D, 6 in 3D).
    k: usize,
    /// Scratch per level: `b`, `x`, `r`, and the smoother's two.
    scratch: Vec<[Vec<f64>; 5]>,
}

/// Rigid modes per dof of level 0 in dimension `dim`.
fn rigid_rows(kind: DofKind, dim: usize, out: &mut [f64]) {
    out.iter_mut().for_each(|e| *e = 0.0);
    match kind {
        DofKind::Translation { c, x } => {
            let c = c as usize;
            out[c] = 1.0;
            if dim == 2 {
                // Rotation about z: v = (-y, x).
                out[2] = [-x[1], x[0]][c];
            } else {
                // Rotation about axis m: v = e_m x x.
                let rot = [[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]];
                for m in 0..3 {
                    out[3 + m] = rot[m][c];
                }
            }
        }
        DofKind::Spin { c } => {
            out[dim + c as usize] = 1.0;
        }
        DofKind::Shared => {}
    }
}

impl Multigrid {
    /// The level-0 description: per dof of the operator (its numbering), its kind, in
    /// dimension `dim`.
    pub fn new(kinds: Vec<DofKind>, dim: usize) -> Self {
        Self {
            kinds,
            k: if dim == 2 { 3 } else { 6 },
            ..Default::default()
        }
    }

    /// Levels below level 0.
    pub fn depth(&self) -> usize {
        self.levels.len()
    }

    /// Unknowns of each level, level 0 (`fine` unknowns) first.
    #[cfg(test)]
    pub fn sizes(&self, fine: usize) -> Vec<usize> {
        let mut v = vec![fine];
        v.extend(
            self.levels
                .iter()
                .map(|l| l.op.block_start.last().copied().unwrap_or(0) as usize),
        );
        v
    }

    /// Builds the hierarchy for `fine` (level 0 with current values and inverted blocks).
    /// False when a coarse block or the coarsest level is not positive definite or finite.
    pub fn setup(&mut self, pool: Option<&rayon::ThreadPool>, fine: View<'_>) -> bool {
        let n0 = fine.n();
        let k = self.k;
        let dim = if k == 3 { 2 } else { 3 };
        self.levels.clear();
        let mut b = vec![0.0; n0 * k];
        for d in 0..n0 {
            rigid_rows(self.kinds[d], dim, &mut b[d * k..(d + 1) * k]);
        }
        let mut special: Vec<bool> = fine
            .block_start
            .windows(2)
            .map(|w| matches!(self.kinds[w[0] as usize], DofKind::Shared))
            .collect();
        let mut ok = true;
        for _ in 0..MAX_LEVELS {
            let view = match self.levels.last() {
                Some(l) => l.op.view(),
                None => fine,
            };
            let n = view.n();
            if n <= COARSE_MAX {
                break;
            }
            let rho_fine = spectral_radius(pool, view);
            let agg = aggregate(view, &special);
            let (p, b_next, special_next, coarse_blocks) = tentative(view, &agg, &b, k, &special);
            let nc = coarse_blocks.last().copied().unwrap_or(0) as usize;
            if nc == 0 || nc as f64 > 0.8 * n as f64 {
                break;
            }
            let pt = transpose(&p, nc);
            let ap = spgemm(pool, (view.row_ptr, view.col, view.val), &p, nc);
            let ac = spgemm(pool, (&pt.ptr, &pt.col, &pt.val), &ap, nc);
            ok &= ac.val.iter().all(|v| v.is_finite());
            let mut op = Level::new(ac.ptr, ac.col, ac.val, coarse_blocks);
            ok &= op.invert_blocks();
            op.nodes = Some(NodeBlocks::from_rows(
                &op.row_ptr,
                &op.col,
                &op.val,
                &op.block_start,
            ));
            let transfer = Transfer::from_rows(&p.ptr, &p.col, &p.val, k, &op.block_start);
            self.levels.push(Coarse {
                transfer,
                op,
                rho_fine,
            });
            b = b_next;
            special = special_next;
        }
        let last = match self.levels.last() {
            Some(l) => l.op.view(),
            None => fine,
        };
        let n = last.n();
        self.scratch = (0..=self.levels.len())
            .map(|_| Default::default())
            .collect();
        if n > DENSE_MAX {
            // Coarsening stalled: the last level is smoothed, not solved.
            self.last_rho = spectral_radius(pool, last);
            self.chol_n = 0;
            self.chol.clear();
        } else {
            // The coarsest level: dense Cholesky.
            self.chol_n = n;
            self.chol.clear();
            self.chol.resize(n * n, 0.0);
            for r in 0..n {
                for e in last.row_ptr[r]..last.row_ptr[r + 1] {
                    let c = last.col[e] as usize;
                    if c <= r {
                        self.chol[r * n + c] = last.val[e];
                    }
                }
            }
            ok &= crate::damping::level::cholesky_in_place(&mut self.chol, n, true);
        }
        ok
    }

    /// Bytes one V-cycle on `fine` streams (an estimate from the stored sizes): per level
    /// `2 k` products with its matrix and `2 k` passes over its inverted blocks (`k =`
    /// [`CHEBYSHEV_DEGREE`]), `P` and `P^T`, and about `10 + 12 (k - 1)` vector passes;
    /// the coarsest level's factor twice.
    pub fn cycle_bytes(&self, fine: View<'_>) -> usize {
        let k = CHEBYSHEV_DEGREE;
        let level = |v: View<'_>| {
            2 * k * (v.matrix_bytes() + v.inverse_bytes()) + 8 * (10 + 12 * (k - 1)) * v.n()
        };
        let mut total = level(fine);
        for l in &self.levels {
            total += level(l.op.view()) + l.transfer.bytes();
        }
        total + 8 * self.chol_n * self.chol_n
    }

    /// `z = M^-1 r`: one V-cycle from zero on level 0 (`fine`: the operator `setup` saw).
    pub fn apply(
        &mut self,
        pool: Option<&rayon::ThreadPool>,
        fine: View<'_>,
        r: &[f64],
        z: &mut [f64],
    ) {
        let mut scratch = std::mem::take(&mut self.scratch);
        self.cycle(pool, 0, fine, r, z, &mut scratch);
        self.scratch = scratch;
    }

    fn cycle(
        &self,
        pool: Option<&rayon::ThreadPool>,
        l: usize,
        a: View<'_>,
        b: &[f64],
        x: &mut [f64],
        scratch: &mut [[Vec<f64>; 5]],
    ) {
        let n = a.n();
        let (head, tail) = scratch.split_at_mut(1);
        let [rb, xc, r, d, t] = &mut head[0];
        // Sized once: every entry is written before it is read (residuals, block sweeps).
        for v in [&mut *r, &mut *d, &mut *t] {
            v.resize(n, 0.0);
        }
        if l == self.levels.len() {
            if self.chol_n == a.n() {
                x.copy_from_slice(b);
                cholesky_solve(&self.chol, self.chol_n, x);
            } else {
                chebyshev(pool, a, b, x, [r, d, t], self.last_rho, true);
            }
            return;
        }
        let lev = &self.levels[l];
        let rho = lev.rho_fine;
        // Pre-smoothing from x = 0; then r = b - A x, restricted.
        chebyshev(pool, a, b, x, [r, d, t], rho, true);
        a.residual(pool, b, x, r);
        let coarse = lev.op.view();
        let nc = coarse.n();
        rb.clear();
        rb.resize(nc, 0.0);
        lev.transfer
            .restrict(pool, (&lev.op.bounds, &lev.op.chunk_blocks), r, rb);
        xc.clear();
        xc.resize(nc, 0.0);
        self.cycle(pool, l + 1, coarse, rb, xc, tail);
        // x += P xc, then post-smoothing.
        lev.transfer.prolong_add(pool, a.bounds, xc, x);
        a.residual(pool, b, x, r);
        chebyshev(pool, a, b, x, [r, d, t], rho, false);
    }
}

/// Chebyshev smoothing of `A x = b` by block Jacobi: `x += s(D^-1 A) D^-1 (b - A x)`,
/// from `x = 0` (`zero`) or from `x` with `r = b - A x` given; `r`, `d` and `t` are
/// scratch of the level's size.
///
/// The polynomial `s` of degree `k - 1` (`k =` [`CHEBYSHEV_DEGREE`]) is the one whose
/// error polynomial `q(l) = 1 - l s(l)` is the scaled Chebyshev polynomial
/// `T_k((theta - l) / delta) / T_k(theta / delta)` on `[lo, hi] = [rho / CHEBYSHEV_RATIO,
/// rho]` (`theta`, `delta` its centre and half-width), which is the smallest possible
/// (`1 / T_k(sigma)`, `sigma = theta / delta`) over that interval. It runs as the
/// three-term recurrence (Saad, *Iterative methods for sparse linear systems*, alg. 12.1):
///
/// ```text
/// d_0 = D^-1 r_0 / theta,   rho_0 = 1 / sigma,
/// rho_j = 1 / (2 sigma - rho_(j-1)),
/// d_j = rho_j rho_(j-1) d_(j-1) + (2 rho_j / delta) D^-1 (b - A x_j),   x_(j+1) = x_j + d_j.
/// ```
///
/// `s` is a fixed polynomial, so the same sweep before and after the coarse correction
/// leaves the cycle symmetric; `|q| <= 1` on `[0, hi]`, so the sweep is convergent while
/// the true largest eigenvalue stays below about `1.03 hi` (for `k = 3` and the ratio 30),
/// which the Lanczos estimate's 10 % boost covers.
fn chebyshev(
    pool: Option<&rayon::ThreadPool>,
    a: View<'_>,
    b: &[f64],
    x: &mut [f64],
    [r, d, t]: [&mut Vec<f64>; 3],
    rho: f64,
    zero: bool,
) {
    let (hi, lo) = (rho, rho / CHEBYSHEV_RATIO);
    let (theta, delta) = (0.5 * (hi + lo), 0.5 * (hi - lo));
    let sigma = theta / delta;
    if zero {
        a.jacobi_from_zero(pool, b, d, 1.0 / theta);
        x.copy_from_slice(d);
    } else {
        a.jacobi_from_zero(pool, r, d, 1.0 / theta);
        for (xi, di) in x.iter_mut().zip(d.iter()) {
            *xi += di;
        }
    }
    let mut rk = 1.0 / sigma;
    for _ in 1..CHEBYSHEV_DEGREE {
        a.residual(pool, b, x, r);
        let rn = 1.0 / (2.0 * sigma - rk);
        a.jacobi_from_zero(pool, r, t, 2.0 * rn / delta);
        for ((xi, di), ti) in x.iter_mut().zip(d.iter_mut()).zip(t.iter()) {
            *di = rn * rk * *di + ti;
            *xi += *di;
        }
        rk = rn;
    }
}

/// Largest eigenvalue of `D^-1 A`, times 1.1: the largest Ritz value of [`LANCZOS_STEPS`]
/// Lanczos steps in the `D` inner product (from a fixed vector), found by Sturm bisection
/// on the tridiagonal matrix (`pcg::tridiagonal_extremes`, as for CG's condition
/// estimate). A Ritz value lies inside the spectrum, so this bounds the
/// largest eigenvalue from below; twelve steps come within 1-2 % of it on the sphere
/// packings (30,000 spheres: 2.055 against 2.068 by 200 power steps, where 8 power steps
/// read 1.909), so the boost puts the estimate 8-9 % above, inside the margin the
/// Chebyshev smoother needs (module docs).
fn spectral_radius(pool: Option<&rayon::ThreadPool>, a: View<'_>) -> f64 {
    let steps = LANCZOS_STEPS;
    let n = a.n();
    let dot = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(a, b)| a * b).sum::<f64>();
    let mut q: Vec<f64> = (0..n)
        .map(|i| 1.0 + ((i * 7919) % 13) as f64 / 13.0)
        .collect();
    let mut z = vec![0.0; n];
    a.jacobi_from_zero(pool, &q, &mut z, 1.0);
    let beta0 = dot(&q, &z).sqrt();
    q.iter_mut().for_each(|x| *x /= beta0);
    z.iter_mut().for_each(|x| *x /= beta0);
    let (mut q_prev, mut w) = (vec![0.0; n], vec![0.0; n]);
    let (mut alpha, mut beta) = (Vec::new(), Vec::new());
    let mut b_prev = 0.0;
    for _ in 0..steps {
        a.spmv(pool, &z, &mut w);
        let al = dot(&z, &w);
        for i in 0..n {
            w[i] -= al * q[i] + b_prev * q_prev[i];
        }
        alpha.push(al);
        a.jacobi_from_zero(pool, &w, &mut z, 1.0);
        let b = dot(&w, &z);
        if !(b > 1e-300 && b.is_finite()) {
            break;
        }
        let b = b.sqrt();
        beta.push(b);
        std::mem::swap(&mut q_prev, &mut q);
        for i in 0..n {
            q[i] = w[i] / b;
            z[i] /= b;
        }
        b_prev = b;
    }
    // The coupling after the last step is not part of the tridiagonal matrix.
    let k = alpha.len();
    1.1 * super::pcg::tridiagonal_extremes(&alpha, &beta[..k - 1]).1
}

/// Node of each unknown, for the block structure `block_start`.
fn node_of(block_start: &[u32]) -> Vec<u32> {
    let n = block_start.last().copied().unwrap_or(0) as usize;
    let mut out = vec![0u32; n];
    for (b, w) in block_start.windows(2).enumerate() {
        for d in w[0]..w[1] {
            out[d as usize] = b as u32;
        }
    }
    out
}

const NONE: u32 = u32::MAX;

/// Aggregate of each node (or [`NONE`]: left to the smoother). Module docs, step 1.
fn aggregate(a: View<'_>, special: &[bool]) -> Vec<u32> {
    let nodes = a.block_start.len() - 1;
    let of = node_of(a.block_start);
    // Frobenius norms of the node blocks: the diagonal ones, then per node its strong
    // neighbours.
    let mut diag = vec![0.0f64; nodes];
    let mut sq = vec![0.0f64; nodes];
    let mut touched: Vec<u32> = vec![];
    let mut strong_ptr = vec![0usize; nodes + 1];
    let mut strong: Vec<u32> = vec![];
    for i in 0..nodes {
        let (s, e) = (a.block_start[i] as usize, a.block_start[i + 1] as usize);
        for r in s..e {
            for t in a.row_ptr[r]..a.row_ptr[r + 1] {
                if of[a.col[t] as usize] as usize == i {
                    diag[i] += a.val[t] * a.val[t];
                }
            }
        }
        diag[i] = diag[i].sqrt();
    }
    for i in 0..nodes {
        let (s, e) = (a.block_start[i] as usize, a.block_start[i + 1] as usize);
        if !special[i] {
            for r in s..e {
                for t in a.row_ptr[r]..a.row_ptr[r + 1] {
                    let j = of[a.col[t] as usize] as usize;
                    if j != i && !special[j] {
                        if sq[j] == 0.0 {
                            touched.push(j as u32);
                        }
                        sq[j] += a.val[t] * a.val[t];
                    }
                }
            }
            touched.sort_unstable();
            for &j in &touched {
                let j = j as usize;
                if sq[j] > 0.0 && sq[j] >= THETA * THETA * diag[i] * diag[j] {
                    strong.push(j as u32);
                }
            }
        }
        for &j in &touched {
            sq[j as usize] = 0.0;
        }
        touched.clear();
        strong_ptr[i + 1] = strong.len();
    }
    let nbrs = |i: usize| &strong[strong_ptr[i]..strong_ptr[i + 1]];
    let mut agg = vec![NONE; nodes];
    let mut count = 0u32;
    // Platen unknowns: aggregates of their own.
    for i in 0..nodes {
        if special[i] {
            agg[i] = count;
            count += 1;
        }
    }
    // Phase 1: a node whose strong neighbours are all free, with them.
    for i in 0..nodes {
        if agg[i] != NONE || nbrs(i).is_empty() {
            continue;
        }
        if nbrs(i).iter().all(|&j| agg[j as usize] == NONE) {
            agg[i] = count;
            for &j in nbrs(i) {
                agg[j as usize] = count;
            }
            count += 1;
        }
    }
    // Phase 2: join the aggregate of a strong neighbour from phase 1.
    let phase1 = agg.clone();
    for i in 0..nodes {
        if agg[i] != NONE {
            continue;
        }
        if let Some(&j) = nbrs(i)
            .iter()
            .find(|&&j| phase1[j as usize] != NONE && !special[j as usize])
        {
            agg[i] = phase1[j as usize];
        }
    }
    // Phase 3: the rest, with their free neighbours.
    for i in 0..nodes {
        if agg[i] != NONE || nbrs(i).is_empty() {
            continue;
        }
        agg[i] = count;
        for &j in nbrs(i) {
            if agg[j as usize] == NONE {
                agg[j as usize] = count;
            }
        }
        count += 1;
    }
    agg
}

/// The prolongator `P` (module docs, step 2) for the aggregates `agg` of the nodes
/// of `a`, near-null space `b` (`k` per unknown): `(P0, next b, next specials, next
/// block starts)`. Coarse unknowns are numbered by aggregate.
fn tentative(
    a: View<'_>,
    agg: &[u32],
    b: &[f64],
    k: usize,
    special: &[bool],
) -> (Csr, Vec<f64>, Vec<bool>, Vec<u32>) {
    let n = a.n();
    let naggs = agg
        .iter()
        .filter(|&&g| g != NONE)
        .map(|&g| g as usize + 1)
        .max()
        .unwrap_or(0);
    // Nodes of each aggregate, in node order.
    let mut members: Vec<Vec<usize>> = vec![vec![]; naggs];
    for (i, &g) in agg.iter().enumerate() {
        if g != NONE {
            members[g as usize].push(i);
        }
    }
    let mut rows: Vec<Vec<(u32, f64)>> = vec![vec![]; n];
    let mut b_next = vec![];
    let mut special_next = vec![];
    let mut starts = vec![0u32];
    let mut next = 0u32;
    for nodes in &members {
        let dofs: Vec<usize> = nodes
            .iter()
            .flat_map(|&i| a.block_start[i] as usize..a.block_start[i + 1] as usize)
            .collect();
        let m = dofs.len();
        let is_special = nodes.len() == 1 && special[nodes[0]];
        if is_special {
            // Identity on its own unknowns; its near-null rows carry over.
            for (t, &d) in dofs.iter().enumerate() {
                rows[d].push((next + t as u32, 1.0));
                b_next.extend_from_slice(&b[d * k..(d + 1) * k]);
            }
            next += m as u32;
            starts.push(next);
            special_next.push(true);
            continue;
        }
        // Modified Gram-Schmidt (twice) on the columns of B_a, dropping dependent ones.
        let mut q: Vec<Vec<f64>> = vec![];
        for j in 0..k {
            let mut v: Vec<f64> = dofs.iter().map(|&d| b[d * k + j]).collect();
            let norm0 = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm0 == 0.0 {
                continue;
            }
            for _ in 0..2 {
                for qi in &q {
                    let r: f64 = qi.iter().zip(&v).map(|(x, y)| x * y).sum();
                    for (vi, qv) in v.iter_mut().zip(qi) {
                        *vi -= r * qv;
                    }
                }
            }
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm > 1e-8 * norm0 {
                v.iter_mut().for_each(|x| *x /= norm);
                q.push(v);
            }
        }
        let ka = q.len();
        for (t, &d) in dofs.iter().enumerate() {
            for (c, qc) in q.iter().enumerate() {
                rows[d].push((next + c as u32, qc[t]));
            }
        }
        // R = Q^T B_a (ka x k).
        for qc in &q {
            for j in 0..k {
                let s: f64 = dofs.iter().zip(qc).map(|(&d, qv)| qv * b[d * k + j]).sum();
                b_next.push(s);
            }
        }
        next += ka as u32;
        starts.push(next);
        special_next.push(false);
    }
    let mut p = Csr {
        ptr: vec![0],
        ..Default::default()
    };
    for row in rows {
        for (c, v) in row {
            p.col.push(c);
            p.val.push(v);
        }
        p.ptr.push(p.col.len());
    }
    (p, b_next, special_next, starts)
}

/// The transpose of `p` (`nc` columns), rows sorted.
fn transpose(p: &Csr, nc: usize) -> Csr {
    let mut ptr = vec![0usize; nc + 1];
    for &c in &p.col {
        ptr[c as usize + 1] += 1;
    }
    for c in 0..nc {
        ptr[c + 1] += ptr[c];
    }
    let mut fill = ptr.clone();
    let mut col = vec![0u32; p.col.len()];
    let mut val = vec![0.0; p.col.len()];
    for r in 0..p.ptr.len() - 1 {
        for t in p.ptr[r]..p.ptr[r + 1] {
            let c = p.col[t] as usize;
            col[fill[c]] = r as u32;
            val[fill[c]] = p.val[t];
            fill[c] += 1;
        }
    }
    Csr { ptr, col, val }
}

/// `A M` for compressed rows `a = (ptr, col, val)` and `m` (`nc` columns), rows sorted:
/// rows in pieces on the pool, each row formed alone (the same bits on any count).
fn spgemm(
    pool: Option<&rayon::ThreadPool>,
    a: (&[usize], &[u32], &[f64]),
    m: &Csr,
    nc: usize,
) -> Csr {
    let (ptr, col, val) = a;
    let n = ptr.len() - 1;
    let pieces = pool
        .map_or(1, |p| 4 * p.current_num_threads())
        .min(n.max(1));
    let bounds: Vec<usize> = (0..=pieces).map(|k| k * n / pieces).collect();
    let parts = each(pool, bounds.windows(2).collect(), |_, w: &[usize]| {
        let mut pos = vec![false; nc];
        let mut acc = vec![0.0f64; nc];
        let mut cols: Vec<u32> = vec![];
        let mut out = Csr::default();
        for r in w[0]..w[1] {
            cols.clear();
            for t in ptr[r]..ptr[r + 1] {
                let (d, av) = (col[t] as usize, val[t]);
                for u in m.ptr[d]..m.ptr[d + 1] {
                    let c = m.col[u];
                    if !pos[c as usize] {
                        pos[c as usize] = true;
                        cols.push(c);
                    }
                    acc[c as usize] += av * m.val[u];
                }
            }
            cols.sort_unstable();
            for &c in &cols {
                out.col.push(c);
                out.val.push(acc[c as usize]);
                acc[c as usize] = 0.0;
                pos[c as usize] = false;
            }
            out.ptr.push(out.col.len());
        }
        out
    });
    let mut out = Csr {
        ptr: Vec::with_capacity(n + 1),
        ..Default::default()
    };
    out.ptr.push(0);
    for part in parts {
        let base = out.col.len();
        out.ptr.extend(part.ptr.iter().map(|&e| base + e));
        out.col.extend_from_slice(&part.col);
        out.val.extend_from_slice(&part.val);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::pcg::tests::{chain, lcg, lower_csc};
    use super::super::pcg::{preconditioned_cg, CgOperator, Ending};
    use super::*;

    /// A jittered `g^3` grid of particles joined by normal dashpots to their 18 nearest
    /// grid neighbours (random `eta` in `[0.5, 1.5]`), the bottom layer held by a drag of
    /// `1e-3`, the rest regularised by `1e-9 diag`: the operator, its kinds, the
    /// right-hand side.
    fn network(g: usize) -> (CgOperator, Vec<DofKind>, Vec<f64>) {
        let mut s = 7u64;
        let n = g * g * g;
        let mut x = vec![[0.0; 3]; n];
        for (i, p) in x.iter_mut().enumerate() {
            let (a, b, c) = (i % g, (i / g) % g, i / (g * g));
            *p = [a, b, c].map(|k| k as f64 - (g as f64 - 1.0) / 2.0);
            for e in p.iter_mut() {
                *e += 0.1 * (lcg(&mut s) - 0.5);
            }
        }
        let nd = 3 * n;
        let mut dense = vec![0.0; nd * nd];
        for i in 0..n {
            for j in i + 1..n {
                let r = [0, 1, 2].map(|k| x[j][k] - x[i][k]);
                let len = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                if len > 1.6 {
                    continue;
                }
                let nrm = r.map(|v| v / len);
                let eta = 0.5 + lcg(&mut s);
                for p in 0..3 {
                    for q in 0..3 {
                        let v = eta * nrm[p] * nrm[q];
                        dense[(3 * i + p) * nd + 3 * i + q] += v;
                        dense[(3 * j + p) * nd + 3 * j + q] += v;
                        dense[(3 * i + p) * nd + 3 * j + q] -= v;
                        dense[(3 * j + p) * nd + 3 * i + q] -= v;
                    }
                }
            }
        }
        for d in 0..nd {
            let hold = if d / 3 < g * g { 1e-3 } else { 0.0 };
            dense[d * nd + d] *= 1.0 + 1e-9;
            dense[d * nd + d] += hold;
        }
        let (col_ptr, rows, vals) = lower_csc(&dense, nd, |i, j| dense[i * nd + j] != 0.0);
        let fwd: Vec<usize> = (0..nd).collect();
        let block: Vec<u64> = (0..nd as u64).map(|d| d / 3).collect();
        let mut op = CgOperator::new(&col_ptr, &rows, &fwd, &block);
        assert!(op.refresh(&vals, true));
        let kinds = (0..nd)
            .map(|d| DofKind::Translation {
                c: (d % 3) as u8,
                x: x[d / 3],
            })
            .collect();
        let b = (0..nd).map(|_| lcg(&mut s) - 0.5).collect();
        (op, kinds, b)
    }

    /// The tentative prolongator reproduces the near-null space: `P0 B_(l+1) = B_l`, with
    /// orthonormal columns.
    #[test]
    fn tentative_prolongator_reproduces_rigid_modes() {
        let (op, kinds, _) = network(6);
        let a = op.view();
        let k = 6;
        let mut b = vec![0.0; a.n() * k];
        for d in 0..a.n() {
            rigid_rows(kinds[d], 3, &mut b[d * k..(d + 1) * k]);
        }
        let special = vec![false; a.block_start.len() - 1];
        let agg = aggregate(a, &special);
        assert!(
            agg.iter().all(|&g| g != NONE),
            "every particle is connected"
        );
        let (p0, bc, _, starts) = tentative(a, &agg, &b, k, &special);
        let nc = *starts.last().unwrap() as usize;
        assert!(nc < a.n() / 3, "{nc} coarse unknowns");
        for d in 0..a.n() {
            for j in 0..k {
                let s: f64 = (p0.ptr[d]..p0.ptr[d + 1])
                    .map(|t| p0.val[t] * bc[p0.col[t] as usize * k + j])
                    .sum();
                assert!((s - b[d * k + j]).abs() < 1e-12 * 4.0, "{d} {j}: {s}");
            }
        }
        // Unit columns (orthogonal within an aggregate by construction, across aggregates
        // by their disjoint rows).
        let pt = transpose(&p0, nc);
        for c in 0..nc {
            let norm: f64 = (pt.ptr[c]..pt.ptr[c + 1])
                .map(|t| pt.val[t] * pt.val[t])
                .sum();
            assert!((norm - 1.0).abs() < 1e-12);
        }
    }

    /// The V-cycle is a symmetric positive definite operator (it may precondition
    /// conjugate gradients), and with it conjugate gradients reach the same solution in
    /// far fewer iterations than with block Jacobi.
    #[test]
    fn vcycle_is_symmetric_positive_and_converges_faster() {
        let (op, kinds, rhs) = network(10);
        let n = op.len();
        let mut mg = Multigrid::new(kinds, 3);
        assert!(mg.setup(None, op.view()));
        assert!(mg.depth() >= 1, "{:?}", mg.sizes(n));
        let mut s = 11u64;
        let (mut mu, mut mv) = (vec![0.0; n], vec![0.0; n]);
        for _ in 0..3 {
            let u: Vec<f64> = (0..n).map(|_| lcg(&mut s) - 0.5).collect();
            let v: Vec<f64> = (0..n).map(|_| lcg(&mut s) - 0.5).collect();
            mg.apply(None, op.view(), &u, &mut mu);
            mg.apply(None, op.view(), &v, &mut mv);
            let (umv, vmu) = (
                u.iter().zip(&mv).map(|(a, b)| a * b).sum::<f64>(),
                v.iter().zip(&mu).map(|(a, b)| a * b).sum::<f64>(),
            );
            let scale = u.iter().zip(&mu).map(|(a, b)| a * b).sum::<f64>();
            assert!(scale > 0.0);
            assert!((umv - vmu).abs() <= 1e-10 * scale, "{umv} against {vmu}");
        }
        let mut work = Default::default();
        let (mut x_j, mut x_m) = (vec![0.0; n], vec![0.0; n]);
        let jacobi = preconditioned_cg(&op, None, None, &rhs, &mut x_j, 1e-10, 10_000, &mut work);
        let multigrid = preconditioned_cg(
            &op,
            Some(&mut mg),
            None,
            &rhs,
            &mut x_m,
            1e-10,
            10_000,
            &mut work,
        );
        let (it_j, it_m) = (jacobi.iterations, multigrid.iterations);
        assert!(jacobi.ending == Ending::Converged && multigrid.ending == Ending::Converged);
        assert!(
            2 * it_m < it_j,
            "multigrid {it_m}, block Jacobi {it_j} iterations"
        );
        // Fewer iterations because a smaller condition number (the Lanczos estimates).
        assert!(
            multigrid.condition > 1.0 && 4.0 * multigrid.condition < jacobi.condition,
            "{multigrid:?} against {jacobi:?}"
        );
        let norm = x_j.iter().map(|v| v * v).sum::<f64>().sqrt();
        let diff = x_j
            .iter()
            .zip(&x_m)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        assert!(diff < 1e-6 * norm, "{diff} of {norm}");
    }

    /// The smoother against the known spectrum of a chain (`C = tridiag(-1, 2, -1)` of
    /// `n` particles, each component alike; `D^-1 C` has the eigenvalues `l_k = 1 -
    /// cos(k pi / (n + 1))` with the eigenvectors `sin(j k pi / (n + 1))`): the Lanczos
    /// estimate lies 0-10 % above the largest, and a sweep multiplies each eigenvector
    /// of the error by the scaled Chebyshev polynomial `T_3((theta - l) / delta) /
    /// T_3(sigma)`, from zero and from a start, to round-off.
    #[test]
    fn chebyshev_sweep_is_its_polynomial() {
        let n = 30;
        let nd = 3 * n;
        let op = chain(nd, 2.0);
        let a = op.view();
        let h = std::f64::consts::PI / (n + 1) as f64;
        let l_max = 1.0 + h.cos();
        let rho = spectral_radius(None, a);
        assert!(
            rho >= l_max && rho <= 1.1 * l_max * (1.0 + 1e-12),
            "{rho} against {l_max}"
        );
        let (hi, lo) = (rho, rho / CHEBYSHEV_RATIO);
        let (theta, delta) = (0.5 * (hi + lo), 0.5 * (hi - lo));
        let t3 = |x: f64| 4.0 * x * x * x - 3.0 * x;
        let q = |l: f64| t3((theta - l) / delta) / t3(theta / delta);
        // Eigenvector k on component `c`, and its eigenvalue.
        let mode = |k: usize, c: usize| {
            let mut e = vec![0.0; nd];
            for j in 0..n {
                e[3 * j + c] = ((j + 1) as f64 * k as f64 * h).sin();
            }
            (e, 1.0 - (k as f64 * h).cos())
        };
        let times = |e: &[f64]| {
            let mut y = vec![0.0; nd];
            a.spmv(None, e, &mut y);
            y
        };
        let mut scratch: [Vec<f64>; 3] = [vec![0.0; nd], vec![0.0; nd], vec![0.0; nd]];
        for k in 1..=n {
            // From zero: the error e - x = q(l_k) e.
            let (e, l) = mode(k, k % 3);
            let b = times(&e);
            let mut x = vec![0.0; nd];
            let [r, d, t] = &mut scratch;
            chebyshev(None, a, &b, &mut x, [r, d, t], rho, true);
            let err: f64 = e
                .iter()
                .zip(&x)
                .map(|(ei, xi)| (ei - xi - q(l) * ei).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(err < 1e-13 * (n as f64).sqrt(), "mode {k}: {err}");
            assert!(q(l).abs() <= 1.0, "mode {k}: q = {}", q(l));
            // From a start whose error is two modes on two components.
            let (f, m) = mode(n + 1 - k, (k + 1) % 3);
            let sol: Vec<f64> = e.iter().zip(&f).map(|(a, b)| a + b).collect();
            let x0: Vec<f64> = e.iter().zip(&f).map(|(a, b)| 0.5 * a - b).collect();
            let b = times(&sol);
            let mut x = x0.clone();
            let ax = times(&x);
            r.iter_mut()
                .zip(b.iter().zip(&ax))
                .for_each(|(ri, (bi, ai))| *ri = bi - ai);
            chebyshev(None, a, &b, &mut x, [r, d, t], rho, false);
            // The error sol - x0 = 0.5 e + 2 f goes to 0.5 q(l) e + 2 q(m) f.
            let err: f64 = (0..nd)
                .map(|i| (sol[i] - x[i] - 0.5 * q(l) * e[i] - 2.0 * q(m) * f[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(err < 1e-12 * (n as f64).sqrt(), "mode {k}: {err}");
        }
    }
}
