//! The damping matrix as conjugate gradients and the multigrid read it: a [`Level`] (a
//! symmetric matrix in full, by block rows ([`BlockRows`]) or compressed rows, with its
//! inverted diagonal blocks and fixed row chunks) and its products, the symmetric product
//! of factor reuse ([`sym_matvec`]), and the chunked parallel helpers ([`split`],
//! [`each`]) that give every product and reduction the same bits on any number of
//! threads. Shared by `super::pcg` (the fine level) and `super::amg` (every coarse one).
//!
//! ## The maths
//!
//! A level's rows are processed in fixed chunks of [`CHUNK`] rows, each chunk's partial
//! result computed alone and the chunks combined in order, so the sums never depend on
//! the thread count. A preconditioner block `B` (a particle's `DIM x DIM` translational
//! block, or a `1 x 1` shared or spin unknown) is inverted by Cholesky, `B^-1 = L^-T L^-1`
//! ([`invert_spd`]); a block that is not positive definite is reported, never used.

use rayon::prelude::*;

/// Rows per chunk of the products and reductions (fixed, so that the sums are the same on
/// any number of threads).
pub(crate) const CHUNK: usize = 2048;

/// `y = A v` from the lower triangle of a symmetric CSC matrix (the product of the
/// factor-reuse iteration, `super::SparseSystem::solve`).
pub(crate) fn sym_matvec(
    col_ptr: &[usize],
    row_idx: &[usize],
    values: &[f64],
    v: &[f64],
    y: &mut [f64],
) {
    y.iter_mut().for_each(|e| *e = 0.0);
    for j in 0..v.len() {
        for e in col_ptr[j]..col_ptr[j + 1] {
            let (i, a) = (row_idx[e], values[e]);
            y[i] += a * v[j];
            if i != j {
                y[j] += a * v[i];
            }
        }
    }
}

/// A level's matrix (full compressed rows) and inverted diagonal blocks, with its row
/// chunks: the operator of conjugate gradients, and each level of the multigrid
/// preconditioner (`super::amg`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct View<'a> {
    pub row_ptr: &'a [usize],
    pub col: &'a [u32],
    pub val: &'a [f64],
    /// Block `b` covers unknowns `block_start[b]..block_start[b + 1]`; its inverse is
    /// `block_inv[inv_at[b]..]` (row-major).
    pub block_start: &'a [u32],
    pub inv_at: &'a [usize],
    pub block_inv: &'a [f64],
    /// Chunk boundaries (rows, at block boundaries) and the first block of each chunk.
    pub bounds: &'a [usize],
    pub chunk_blocks: &'a [usize],
    /// The same matrix by block rows, where the level has them (the conjugate-gradient
    /// operator's): the products use them.
    pub rows: Option<&'a BlockRows>,
    /// The same matrix by dense node blocks, where the level has them (the multigrid's
    /// coarse levels, `super::blocks`): the products use them.
    pub nodes: Option<&'a super::blocks::NodeBlocks>,
}

/// A matrix stored by block rows (the rows of one preconditioner block together): per
/// block, the columns any of its rows has a nonzero in (once for the block's rows, in
/// order) and, per column, the block's rows' values side by side (zeros where a row has
/// none). Against compressed rows this reads each column index once per block instead of
/// once per row: 8.4 instead of 12 bytes per entry of a 3 x 3 block, the product's memory
/// traffic. Each row's sum still runs over its columns in order, and the zeros it gains
/// add exact zeros (a sum from `+0` never reaches `-0`), so the products are the same bits.
///
/// A sphere's block row keeps each coupling to another sphere's three unknowns that is
/// a single dashpot's `-eta_hat n n^T` (every such block of the normal-dashpot laws) as
/// the vector `w = sqrt(eta_hat) n` instead of nine values: its product is `-w (w . v)`,
/// 28 bytes instead of 84 per pair. `w` is recovered from the assembled block and kept
/// only when `w w^T` reproduces it to `16 eps` of its largest entry (the rounding of the
/// assembly itself; blocks with tangential dashpots or spins are not of rank one and stay
/// full). These products differ from the full ones in the last bits.
#[derive(Debug, Default, Clone)]
pub(crate) struct BlockRows {
    /// Block `b`'s columns are `cols[col_at[b]..col_at[b + 1]]`.
    pub(super) col_at: Vec<usize>,
    pub(super) cols: Vec<u32>,
    /// Block `b`'s values from `val_at[b]`: column `k`'s `m` values at `m k..m (k + 1)`.
    pub(super) val_at: Vec<usize>,
    pub(super) val: Vec<f64>,
    /// Block `b`'s rank-one couplings are `r1_cols[r1_at[b]..r1_at[b + 1]]` (the first of
    /// three consecutive columns) with their `r1_w`.
    pub(super) r1_at: Vec<usize>,
    pub(super) r1_cols: Vec<u32>,
    pub(super) r1_w: Vec<[f64; 3]>,
}

/// `w` with `w w^T = -a` to `16 eps` of `a`'s largest diagonal entry (the 3 x 3 block of
/// one dashpot, `a = -eta_hat n n^T`), if there is one.
pub(super) fn rank_one(a: &[[f64; 3]; 3]) -> Option<[f64; 3]> {
    let k = (0..3).max_by(|&p, &q| (-a[p][p]).total_cmp(&-a[q][q]))?;
    let d = -a[k][k];
    if !(d > 0.0 && d.is_finite()) {
        return None;
    }
    let wk = d.sqrt();
    let mut w = [-a[k][0] / wk, -a[k][1] / wk, -a[k][2] / wk];
    w[k] = wk;
    let tol = 16.0 * f64::EPSILON * d;
    for (r, row) in a.iter().enumerate() {
        for (l, &v) in row.iter().enumerate() {
            let err = (v + w[r] * w[l]).abs();
            if err > tol || err.is_nan() {
                return None;
            }
        }
    }
    Some(w)
}

impl BlockRows {
    /// Bytes a product streams (indices and values).
    pub(super) fn bytes(&self) -> usize {
        4 * (self.cols.len() + self.r1_cols.len())
            + 8 * self.val.len()
            + 24 * self.r1_w.len()
            + 8 * (self.col_at.len() + self.val_at.len() + self.r1_at.len())
    }

    /// Block `b`'s columns and values.
    #[inline]
    fn block(&self, b: usize) -> (&[u32], &[f64]) {
        let cols = &self.cols[self.col_at[b]..self.col_at[b + 1]];
        (cols, &self.val[self.val_at[b]..])
    }

    /// The `m` rows of block `b` times `v` into `y` (`m` values).
    #[inline]
    fn product(&self, b: usize, m: usize, v: &[f64], y: &mut [f64]) {
        let (cols, val) = self.block(b);
        match m {
            3 => {
                let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
                for (&c, a) in cols.iter().zip(val.chunks_exact(3)) {
                    let x = v[c as usize];
                    s0 += a[0] * x;
                    s1 += a[1] * x;
                    s2 += a[2] * x;
                }
                let (a, e) = (self.r1_at[b], self.r1_at[b + 1]);
                for (&c, w) in self.r1_cols[a..e].iter().zip(&self.r1_w[a..e]) {
                    let x = &v[c as usize..c as usize + 3];
                    let t = w[0] * x[0] + w[1] * x[1] + w[2] * x[2];
                    s0 -= t * w[0];
                    s1 -= t * w[1];
                    s2 -= t * w[2];
                }
                y[..3].copy_from_slice(&[s0, s1, s2]);
            }
            1 => {
                let mut s = 0.0;
                for (&c, &a) in cols.iter().zip(val) {
                    s += a * v[c as usize];
                }
                y[0] = s;
            }
            _ => {
                let y = &mut y[..m];
                y.iter_mut().for_each(|e| *e = 0.0);
                for (&c, a) in cols.iter().zip(val.chunks_exact(m)) {
                    let x = v[c as usize];
                    for (e, &a) in y.iter_mut().zip(a) {
                        *e += a * x;
                    }
                }
            }
        }
    }
}

impl View<'_> {
    /// Bytes one product with the matrix streams, in the form the products use (node
    /// blocks, block rows, else compressed rows).
    pub fn matrix_bytes(&self) -> usize {
        match (self.nodes, self.rows) {
            (Some(nb), _) => nb.bytes(),
            (None, Some(br)) => br.bytes(),
            _ => 12 * self.val.len() + 8 * self.row_ptr.len(),
        }
    }

    /// Bytes one pass over the inverted diagonal blocks streams.
    pub fn inverse_bytes(&self) -> usize {
        8 * (self.block_inv.len() + self.inv_at.len())
    }

    /// Unknowns.
    pub fn n(&self) -> usize {
        self.block_start.last().map_or(0, |&n| n as usize)
    }

    /// Row `r` of `A` times `v`.
    #[inline]
    fn row(&self, r: usize, v: &[f64]) -> f64 {
        let mut s = 0.0;
        for e in self.row_ptr[r]..self.row_ptr[r + 1] {
            s += self.val[e] * v[self.col[e] as usize];
        }
        s
    }

    /// `f(row, (A v)_row)` for each row of chunk `c`, in order.
    #[inline]
    fn chunk_rows(&self, c: usize, v: &[f64], mut f: impl FnMut(usize, f64)) {
        if let Some(nodes) = self.nodes {
            let blocks = self.chunk_blocks[c]..self.chunk_blocks[c + 1];
            nodes.rows(self.block_start, blocks, v, f);
            return;
        }
        match self.rows {
            Some(br) => {
                let mut y = [0.0; 6];
                for k in self.chunk_blocks[c]..self.chunk_blocks[c + 1] {
                    let s = self.block_start[k] as usize;
                    let m = self.block_start[k + 1] as usize - s;
                    br.product(k, m, v, &mut y);
                    for (i, &yi) in y[..m].iter().enumerate() {
                        f(s + i, yi);
                    }
                }
            }
            None => {
                for r in self.bounds[c]..self.bounds[c + 1] {
                    f(r, self.row(r, v));
                }
            }
        }
    }

    /// `y = A v`.
    pub fn spmv(&self, pool: Option<&rayon::ThreadPool>, v: &[f64], y: &mut [f64]) {
        let b = self.bounds;
        each(pool, split(y, b), |c, ys| {
            self.chunk_rows(c, v, |r, s| ys[r - b[c]] = s);
        });
    }

    /// `y = A v` and `v . y` (the partial sums added in chunk order).
    pub fn apply_dot(&self, pool: Option<&rayon::ThreadPool>, v: &[f64], y: &mut [f64]) -> f64 {
        let b = self.bounds;
        each(pool, split(y, b), |c, ys| {
            let mut dot = 0.0;
            self.chunk_rows(c, v, |r, s| {
                ys[r - b[c]] = s;
                dot += v[r] * s;
            });
            dot
        })
        .into_iter()
        .sum()
    }

    /// `r = b - A x`.
    pub fn residual(&self, pool: Option<&rayon::ThreadPool>, b: &[f64], x: &[f64], r: &mut [f64]) {
        let bd = self.bounds;
        each(pool, split(r, bd), |c, rs| {
            self.chunk_rows(c, x, |row, s| rs[row - bd[c]] = b[row] - s);
        });
    }

    /// `z = w D^-1 r` on the blocks of chunk `c`; `z` is
    /// the chunk's slice, `r` starts at row `r_off` (0: the whole vector; the chunk's
    /// first row: the chunk's slice).
    fn blocks(&self, c: usize, r: &[f64], r_off: usize, z: &mut [f64], w: f64) {
        let r0 = self.bounds[c];
        for k in self.chunk_blocks[c]..self.chunk_blocks[c + 1] {
            let (s, e) = (
                self.block_start[k] as usize,
                self.block_start[k + 1] as usize,
            );
            let m = e - s;
            let inv = &self.block_inv[self.inv_at[k]..self.inv_at[k] + m * m];
            let (rb, zb) = (&r[s - r_off..e - r_off], &mut z[s - r0..e - r0]);
            // Each row summed from zero in column order, as the general loop below does
            // (the same bits): a sphere's 3 x 3 block written out.
            let mut acc = [0.0; 6];
            if let ([r0, r1, r2], [a0, a1, a2, a3, a4, a5, a6, a7, a8]) = (rb, inv) {
                acc[0] = 0.0 + a0 * r0 + a1 * r1 + a2 * r2;
                acc[1] = 0.0 + a3 * r0 + a4 * r1 + a5 * r2;
                acc[2] = 0.0 + a6 * r0 + a7 * r1 + a8 * r2;
            } else {
                for (i, a) in acc[..m].iter_mut().enumerate() {
                    for j in 0..m {
                        *a += inv[i * m + j] * rb[j];
                    }
                }
            }
            for (zi, &a) in zb.iter_mut().zip(&acc[..m]) {
                *zi = w * a;
            }
        }
    }

    /// `z = M^-1 r` (block Jacobi) on chunk `c`, both the chunk's slices, and the chunk's
    /// `(r . r, r . z)`.
    pub fn precondition(&self, c: usize, r: &[f64], z: &mut [f64]) -> (f64, f64) {
        self.blocks(c, r, self.bounds[c], z, 1.0);
        r.iter()
            .zip(z.iter())
            .fold((0.0, 0.0), |(rr, rz), (a, b)| (rr + a * a, rz + a * b))
    }

    /// `x = w D^-1 b` (a damped block-Jacobi sweep from zero).
    pub fn jacobi_from_zero(
        &self,
        pool: Option<&rayon::ThreadPool>,
        b: &[f64],
        x: &mut [f64],
        w: f64,
    ) {
        each(pool, split(x, self.bounds), |c, xs| {
            self.blocks(c, b, 0, xs, w)
        });
    }
}

/// A matrix in full compressed rows with its inverted diagonal blocks and its row
/// chunks, owned: the conjugate-gradient operator's, and each coarse level's of the
/// multigrid (`super::amg`).
#[derive(Debug, Default, Clone)]
pub(crate) struct Level {
    pub row_ptr: Vec<usize>,
    pub col: Vec<u32>,
    pub val: Vec<f64>,
    /// Block `b` covers unknowns `block_start[b]..block_start[b + 1]` (at most 6).
    pub block_start: Vec<u32>,
    /// The inverse blocks (row-major, `size^2` each), block `b`'s from `inv_at[b]`.
    pub(super) inv_at: Vec<usize>,
    pub(super) block_inv: Vec<f64>,
    /// Chunk boundaries (rows, at block boundaries, about [`CHUNK`] rows each) and the
    /// first block of each chunk.
    pub bounds: Vec<usize>,
    pub(super) chunk_blocks: Vec<usize>,
    /// The matrix by block rows, where kept (the conjugate-gradient operator's); then the
    /// compressed rows may be empty.
    pub(super) rows: Option<BlockRows>,
    /// The matrix by dense node blocks, where kept (a multigrid coarse level).
    pub(super) nodes: Option<super::blocks::NodeBlocks>,
}

impl Level {
    /// The matrix `(row_ptr, col, val)` with blocks `block_start`: its chunks set, its
    /// blocks not yet inverted ([`Self::invert_blocks`]).
    pub fn new(row_ptr: Vec<usize>, col: Vec<u32>, val: Vec<f64>, block_start: Vec<u32>) -> Self {
        let n = block_start.last().copied().unwrap_or(0) as usize;
        let (mut bounds, mut chunk_blocks) = (vec![0usize], vec![0usize]);
        for (k, &st) in block_start.iter().enumerate().skip(1) {
            let st = st as usize;
            if st - bounds[bounds.len() - 1] >= CHUNK || st == n {
                bounds.push(st);
                chunk_blocks.push(k);
            }
        }
        if n == 0 {
            bounds.push(0);
            chunk_blocks.push(0);
        }
        Self {
            row_ptr,
            col,
            val,
            block_start,
            inv_at: vec![],
            block_inv: vec![],
            bounds,
            chunk_blocks,
            rows: None,
            nodes: None,
        }
    }

    /// The matrix and its blocks.
    pub fn view(&self) -> View<'_> {
        View {
            row_ptr: &self.row_ptr,
            col: &self.col,
            val: &self.val,
            block_start: &self.block_start,
            inv_at: &self.inv_at,
            block_inv: &self.block_inv,
            bounds: &self.bounds,
            chunk_blocks: &self.chunk_blocks,
            rows: self.rows.as_ref(),
            nodes: self.nodes.as_ref(),
        }
    }

    /// Inverts the diagonal blocks of the current values; false when one is not positive
    /// definite.
    pub fn invert_blocks(&mut self) -> bool {
        self.inv_at.clear();
        self.block_inv.clear();
        let mut ok = true;
        for (b, w) in self.block_start.windows(2).enumerate() {
            let (s, m) = (w[0] as usize, (w[1] - w[0]) as usize);
            let mut a = [0.0f64; 36];
            match &self.rows {
                Some(br) => {
                    let (cols, val) = br.block(b);
                    for (k, &c) in cols.iter().enumerate() {
                        let c = c as usize;
                        if c >= s && c < s + m {
                            for r in 0..m {
                                a[r * m + (c - s)] = val[k * m + r];
                            }
                        }
                    }
                }
                None => {
                    for r in 0..m {
                        for e in self.row_ptr[s + r]..self.row_ptr[s + r + 1] {
                            let c = self.col[e] as usize;
                            if c >= s && c < s + m {
                                a[r * m + (c - s)] = self.val[e];
                            }
                        }
                    }
                }
            }
            ok &= invert_spd(&mut a[..m * m], m);
            self.inv_at.push(self.block_inv.len());
            self.block_inv.extend_from_slice(&a[..m * m]);
        }
        ok
    }
}

/// Cholesky factor `L` (`A = L L^T`) of the symmetric `n x n` matrix `a` (row-major),
/// in place: the lower triangle becomes `L`, the strict upper triangle is left as it was.
/// With `semidefinite`, a pivot at or below `1e-14` of the largest diagonal entry marks a
/// null direction (its column of `L` zeroed: a solve gives 0 there) and the result is
/// false only if an entry is not finite; without it, any pivot that is not positive and
/// finite gives false.
pub(crate) fn cholesky_in_place(a: &mut [f64], n: usize, semidefinite: bool) -> bool {
    let floor = if semidefinite {
        let dmax = (0..n).map(|i| a[i * n + i]).fold(0.0f64, f64::max);
        if !dmax.is_finite() {
            return false;
        }
        1e-14 * dmax
    } else {
        0.0
    };
    for j in 0..n {
        let mut d = a[j * n + j];
        for t in 0..j {
            d -= a[j * n + t] * a[j * n + t];
        }
        if !(d > floor && d.is_finite()) {
            if !semidefinite {
                return false;
            }
            for i in j..n {
                a[i * n + j] = 0.0;
            }
            continue;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for t in 0..j {
                s -= a[i * n + t] * a[j * n + t];
            }
            a[i * n + j] = s / d;
        }
    }
    !semidefinite || a.iter().all(|v| v.is_finite())
}

/// Solves `L L^T x = b` with the factor of [`cholesky_in_place`] in place (`x` holds `b`
/// on entry; the dropped null directions get 0).
pub(crate) fn cholesky_solve(l: &[f64], n: usize, x: &mut [f64]) {
    for i in 0..n {
        let mut s = x[i];
        for t in 0..i {
            s -= l[i * n + t] * x[t];
        }
        x[i] = if l[i * n + i] > 0.0 {
            s / l[i * n + i]
        } else {
            0.0
        };
    }
    for i in (0..n).rev() {
        let mut s = x[i];
        for t in i + 1..n {
            s -= l[t * n + i] * x[t];
        }
        x[i] = if l[i * n + i] > 0.0 {
            s / l[i * n + i]
        } else {
            0.0
        };
    }
}

/// Inverts the symmetric positive definite `m x m` matrix `a` (row-major, `m <= 6`) in
/// place by Cholesky; false if it is not positive definite.
pub(crate) fn invert_spd(a: &mut [f64], m: usize) -> bool {
    if !cholesky_in_place(a, m, false) {
        return false;
    }
    let l = &*a;
    // L^-1, then A^-1 = L^-T L^-1.
    let mut li = [0.0f64; 36];
    for j in 0..m {
        li[j * m + j] = 1.0 / l[j * m + j];
        for i in j + 1..m {
            let mut s = 0.0;
            for k in j..i {
                s -= l[i * m + k] * li[k * m + j];
            }
            li[i * m + j] = s / l[i * m + i];
        }
    }
    for i in 0..m {
        for j in 0..=i {
            let mut s = 0.0;
            for k in i..m {
                s += li[k * m + i] * li[k * m + j];
            }
            a[i * m + j] = s;
            a[j * m + i] = s;
        }
    }
    true
}

/// Splits `v` at `bounds` (`bounds[0] = 0`, last = `v.len()`) into disjoint chunks.
pub(crate) fn split<'a>(mut v: &'a mut [f64], bounds: &[usize]) -> Vec<&'a mut [f64]> {
    let mut out = Vec::with_capacity(bounds.len());
    for w in bounds.windows(2) {
        let (head, tail) = v.split_at_mut(w[1] - w[0]);
        out.push(head);
        v = tail;
    }
    out
}

/// `f(chunk index, item)` for every item, in parallel on `pool` when given, the results
/// in item order.
pub(crate) fn each<T: Send, R: Send>(
    pool: Option<&rayon::ThreadPool>,
    items: Vec<T>,
    f: impl Fn(usize, T) -> R + Sync + Send,
) -> Vec<R> {
    match pool {
        Some(p) if items.len() > 1 => p.install(|| {
            items
                .into_par_iter()
                .enumerate()
                .map(|(c, t)| f(c, t))
                .collect()
        }),
        _ => items
            .into_iter()
            .enumerate()
            .map(|(c, t)| f(c, t))
            .collect(),
    }
}
