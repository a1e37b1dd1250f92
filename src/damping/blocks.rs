//! The multigrid's coarse operators as its V-cycle reads them: by dense node blocks
//! ([`NodeBlocks`]). The set-up (`super::amg`) builds them from compressed rows; the
//! cycle's products stream only these (its transfers: `super::transfer`).
//!
//! ## The maths
//!
//! A coarse unknown is one rigid mode of one aggregate, so a coarse operator's rows come
//! in blocks of up to 6 (3 in 2D) that couple to whole blocks of the neighbouring
//! aggregates: storing each coupling as one dense `m_a x m_b` block with one index costs
//! `8 + 4 / (m_a m_b)` bytes per entry, against 12 for compressed rows, and a `6 x 6`
//! block's product unrolls. The stored operator is made exactly symmetric (each upper
//! block is the transpose of its lower one), so the V-cycle is a symmetric operator to
//! the last bit. Every row's sum runs in a fixed order (its blocks in order, within a
//! block its columns in order): the same bits on any number of threads.
//!
//! Single-precision storage of these values and of the transfers' (accumulating in
//! `f64`) was measured and dropped: it cut the coarse levels' share of a cycle by a
//! quarter but the iterations rose by about the same share (docs/performance.md, "The
//! V-cycle's cost").

/// A symmetric matrix by dense node blocks (module docs): block row `b` couples to the
/// blocks `nb[nb_at[b]..nb_at[b + 1]]` (ascending, `b` itself among them), whose dense
/// `m_b x m_c` blocks (row-major) follow one another from `val_at[b]`.
#[derive(Debug, Clone, Default)]
pub(crate) struct NodeBlocks {
    nb_at: Vec<usize>,
    nb: Vec<u32>,
    val_at: Vec<usize>,
    val: Vec<f64>,
}

impl NodeBlocks {
    /// The blocks of the compressed rows `(row_ptr, col, val)` whose unknowns form the
    /// blocks `block_start`, made exactly symmetric from their lower blocks (the diagonal
    /// blocks from their lower triangles).
    pub fn from_rows(row_ptr: &[usize], col: &[u32], val: &[f64], block_start: &[u32]) -> Self {
        let nblocks = block_start.len() - 1;
        let n = block_start.last().copied().unwrap_or(0) as usize;
        let mut node = vec![0u32; n];
        for (b, w) in block_start.windows(2).enumerate() {
            node[w[0] as usize..w[1] as usize].fill(b as u32);
        }
        let size = |b: usize| (block_start[b + 1] - block_start[b]) as usize;
        let (mut nb_at, mut nb, mut val_at) = (vec![0usize], vec![], vec![]);
        let mut vals: Vec<f64> = vec![];
        let mut slot = vec![usize::MAX; nblocks];
        for b in 0..nblocks {
            let (s, m) = (block_start[b] as usize, size(b));
            let first = nb.len();
            for r in s..s + m {
                for &c in &col[row_ptr[r]..row_ptr[r + 1]] {
                    let cb = node[c as usize];
                    if slot[cb as usize] == usize::MAX {
                        slot[cb as usize] = 0;
                        nb.push(cb);
                    }
                }
            }
            nb[first..].sort_unstable();
            val_at.push(vals.len());
            for &cb in &nb[first..] {
                slot[cb as usize] = vals.len();
                vals.resize(vals.len() + m * size(cb as usize), 0.0);
            }
            for r in s..s + m {
                for e in row_ptr[r]..row_ptr[r + 1] {
                    let c = col[e] as usize;
                    let cb = node[c] as usize;
                    let mc = size(cb);
                    vals[slot[cb] + (r - s) * mc + (c - block_start[cb] as usize)] = val[e];
                }
            }
            for &cb in &nb[first..] {
                slot[cb as usize] = usize::MAX;
            }
            nb_at.push(nb.len());
        }
        // Exact symmetry: each upper block (b, c), c > b, becomes the transpose of the
        // lower block (c, b); each diagonal block's upper triangle its lower one.
        let position = |b: usize, c: u32, nb: &[u32]| -> Option<usize> {
            let list = &nb[nb_at[b]..nb_at[b + 1]];
            let k = list.binary_search(&c).ok()?;
            let mut off = val_at[b];
            for &d in &list[..k] {
                off += size(b) * size(d as usize);
            }
            Some(off)
        };
        for b in 0..nblocks {
            let m = size(b);
            let mut off = val_at[b];
            for e in nb_at[b]..nb_at[b + 1] {
                let c = nb[e] as usize;
                let mc = size(c);
                if c == b {
                    for r in 0..m {
                        for t in r + 1..m {
                            vals[off + r * m + t] = vals[off + t * m + r];
                        }
                    }
                } else if c > b {
                    match position(c, b as u32, &nb) {
                        Some(low) => {
                            for r in 0..m {
                                for t in 0..mc {
                                    vals[off + r * mc + t] = vals[low + t * m + r];
                                }
                            }
                        }
                        // A pattern that is not symmetric: the block's mirror is zero.
                        None => vals[off..off + m * mc].fill(0.0),
                    }
                }
                off += m * mc;
            }
        }
        Self {
            nb_at,
            nb,
            val_at,
            val: vals,
        }
    }

    /// Bytes a product streams (values and block indices).
    pub fn bytes(&self) -> usize {
        8 * self.val.len() + 4 * self.nb.len() + 8 * (self.nb_at.len() + self.val_at.len())
    }

    /// `f(row, (A v)_row)` for the rows of blocks `blocks` (of `block_start`), in order.
    #[inline]
    pub fn rows(
        &self,
        block_start: &[u32],
        blocks: std::ops::Range<usize>,
        v: &[f64],
        mut f: impl FnMut(usize, f64),
    ) {
        let a = &self.val;
        let size = |b: usize| (block_start[b + 1] - block_start[b]) as usize;
        for b in blocks {
            let (s, m) = (block_start[b] as usize, size(b));
            let mut y = [0.0f64; 6];
            let mut off = self.val_at[b];
            for &c in &self.nb[self.nb_at[b]..self.nb_at[b + 1]] {
                let (cs, mc) = (block_start[c as usize] as usize, size(c as usize));
                let x = &v[cs..cs + mc];
                if let (6, Ok(x)) = (m, <&[f64; 6]>::try_from(x)) {
                    let blk = &a[off..off + 36];
                    for (r, yr) in y.iter_mut().enumerate() {
                        let row = &blk[6 * r..6 * r + 6];
                        let mut t = 0.0;
                        for q in 0..6 {
                            t += row[q] * x[q];
                        }
                        *yr += t;
                    }
                } else {
                    for (r, yr) in y[..m].iter_mut().enumerate() {
                        let row = &a[off + r * mc..off + (r + 1) * mc];
                        let mut t = 0.0;
                        for (q, &xq) in row.iter().zip(x) {
                            t += q * xq;
                        }
                        *yr += t;
                    }
                }
                off += m * mc;
            }
            for (r, &yr) in y[..m].iter().enumerate() {
                f(s + r, yr);
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::super::pcg::tests::lcg;
    use super::*;

    /// A pseudo-random number in `[-1, 1)`.
    pub(crate) fn next(state: &mut u64) -> f64 {
        2.0 * lcg(state) - 1.0
    }

    /// Compressed rows of a random block-sparse matrix on blocks of sizes `sizes` (each
    /// block row coupled to its own block and a few others), nearly but not exactly
    /// symmetric (the upper entries perturbed by `1e-9`).
    fn random_rows(sizes: &[u32], state: &mut u64) -> (Vec<usize>, Vec<u32>, Vec<f64>, Vec<u32>) {
        let mut start = vec![0u32];
        for &m in sizes {
            start.push(start.last().copied().unwrap_or(0) + m);
        }
        let nb = sizes.len();
        let n = start[nb] as usize;
        let mut dense = vec![0.0; n * n];
        for b in 0..nb {
            for c in 0..=b {
                if c != b && (b * 7 + c * 3) % 4 != 0 {
                    continue;
                }
                for r in start[b]..start[b + 1] {
                    for t in start[c]..start[c + 1] {
                        let v = next(state);
                        dense[r as usize * n + t as usize] = v;
                        dense[t as usize * n + r as usize] = v + 1e-9 * next(state);
                    }
                }
            }
        }
        let (mut ptr, mut col, mut val) = (vec![0usize], vec![], vec![]);
        for r in 0..n {
            for t in 0..n {
                if dense[r * n + t] != 0.0 {
                    col.push(t as u32);
                    val.push(dense[r * n + t]);
                }
            }
            ptr.push(col.len());
        }
        (ptr, col, val, start)
    }

    /// `A v` of compressed rows with each upper entry replaced by its lower mirror.
    fn lower_product(ptr: &[usize], col: &[u32], val: &[f64], v: &[f64]) -> Vec<f64> {
        let n = ptr.len() - 1;
        let mut dense = vec![0.0; n * n];
        for r in 0..n {
            for e in ptr[r]..ptr[r + 1] {
                dense[r * n + col[e] as usize] = val[e];
            }
        }
        (0..n)
            .map(|r| {
                (0..n)
                    .map(|t| {
                        let a = if t <= r {
                            dense[r * n + t]
                        } else {
                            dense[t * n + r]
                        };
                        a * v[t]
                    })
                    .sum()
            })
            .collect()
    }

    #[test]
    fn node_blocks_are_the_symmetrised_matrix() {
        let mut state = 7;
        let sizes = [6, 6, 3, 6, 1, 6, 2, 6, 6, 1];
        let (ptr, col, val, start) = random_rows(&sizes, &mut state);
        let nb = NodeBlocks::from_rows(&ptr, &col, &val, &start);
        let n = start[sizes.len()] as usize;
        let v: Vec<f64> = (0..n).map(|_| next(&mut state)).collect();
        let mut y = vec![f64::NAN; n];
        nb.rows(&start, 0..sizes.len(), &v, |r, s| y[r] = s);
        let want = lower_product(&ptr, &col, &val, &v);
        for (a, b) in y.iter().zip(&want) {
            // Sums of at most 47 terms of size 1 in another order.
            assert!((a - b).abs() <= 1e-13, "{a} against {b}");
        }
        // Exactly symmetric: u . A v = v . A u to the rounding of the two sums.
        let u: Vec<f64> = (0..n).map(|_| next(&mut state)).collect();
        let mut au = vec![0.0; n];
        nb.rows(&start, 0..sizes.len(), &u, |r, s| au[r] = s);
        let uav: f64 = u.iter().zip(&y).map(|(a, b)| a * b).sum();
        let vau: f64 = v.iter().zip(&au).map(|(a, b)| a * b).sum();
        assert!(
            (uav - vau).abs() <= 1e-12 * uav.abs().max(1.0),
            "{uav} {vau}"
        );
        assert!(nb.bytes() > 0);
    }
}
