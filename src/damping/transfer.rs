//! The multigrid's transfers as its V-cycle reads them: each prolongator `P` by its rows
//! of one aggregate's orthonormal rigid modes ([`Transfer`]), and its transpose from the
//! same values. The set-up (`super::amg`) builds them from compressed rows.
//!
//! ## The maths
//!
//! The prolongator has, per fine unknown, the row of its aggregate's orthonormal basis
//! `Q_a` on that aggregate's consecutive coarse columns: one start column and `width`
//! values per row (against 12 bytes an entry for compressed rows). `P^T` reads the same
//! values, copied in the order of each aggregate's members so that it streams them
//! rather than gathers them, so the two are exact transposes. Every sum runs in a fixed
//! order (a fine row's columns in order, a coarse entry's members in order): the same
//! bits on any number of threads.

use super::level::{each, split};

/// A prolongator `P` by rows (module docs): fine unknown `d`'s row has `width[d]` values
/// `q[k d..k d + width[d]]` on the coarse columns from `col0[d]` (width 0: the unknown
/// is left to the smoother); `P^T` reads them through each coarse block's members.
#[derive(Debug, Clone, Default)]
pub(crate) struct Transfer {
    k: usize,
    col0: Vec<u32>,
    width: Vec<u8>,
    q: Vec<f64>,
    /// Coarse block `b`'s fine unknowns: `members[members_at[b]..members_at[b + 1]]`,
    /// with their first columns and widths again and their values in that order
    /// (`qm`, `k` per member), so that `P^T` streams them rather than gathers them.
    members_at: Vec<usize>,
    members: Vec<u32>,
    col0m: Vec<u32>,
    widthm: Vec<u8>,
    qm: Vec<f64>,
}

impl Transfer {
    /// The prolongator of compressed rows `(ptr, col, val)` (each row's columns
    /// consecutive, at most `k`), onto coarse blocks `coarse_start`.
    pub fn from_rows(
        ptr: &[usize],
        col: &[u32],
        val: &[f64],
        k: usize,
        coarse_start: &[u32],
    ) -> Self {
        let n = ptr.len() - 1;
        let (mut col0, mut width, mut q) = (vec![0u32; n], vec![0u8; n], vec![0.0; n * k]);
        let nc = coarse_start.last().copied().unwrap_or(0) as usize;
        let mut block = vec![0u32; nc];
        for (b, w) in coarse_start.windows(2).enumerate() {
            block[w[0] as usize..w[1] as usize].fill(b as u32);
        }
        let nblocks = coarse_start.len() - 1;
        let mut count = vec![0usize; nblocks + 1];
        for d in 0..n {
            let (a, e) = (ptr[d], ptr[d + 1]);
            if a == e {
                continue;
            }
            col0[d] = col[a];
            width[d] = (e - a) as u8;
            q[k * d..k * d + e - a].copy_from_slice(&val[a..e]);
            count[block[col[a] as usize] as usize + 1] += 1;
        }
        for b in 0..nblocks {
            count[b + 1] += count[b];
        }
        let members_at = count.clone();
        let mut members = vec![0u32; members_at[nblocks]];
        for d in 0..n {
            if width[d] > 0 {
                let b = block[col0[d] as usize] as usize;
                members[count[b]] = d as u32;
                count[b] += 1;
            }
        }
        let mut qm = vec![0.0; members.len() * k];
        for (t, &d) in members.iter().enumerate() {
            qm[k * t..k * (t + 1)].copy_from_slice(&q[k * d as usize..k * (d as usize + 1)]);
        }
        let col0m = members.iter().map(|&d| col0[d as usize]).collect();
        let widthm = members.iter().map(|&d| width[d as usize]).collect();
        Self {
            k,
            col0,
            width,
            q,
            members_at,
            members,
            col0m,
            widthm,
            qm,
        }
    }

    /// Bytes `P` and `P^T` stream together.
    pub fn bytes(&self) -> usize {
        8 * (self.q.len() + self.qm.len())
            + 5 * (self.col0.len() + self.col0m.len())
            + 4 * self.members.len()
    }

    /// `x += P xc` over the fine row chunks `bounds`.
    pub fn prolong_add(
        &self,
        pool: Option<&rayon::ThreadPool>,
        bounds: &[usize],
        xc: &[f64],
        x: &mut [f64],
    ) {
        let (k, q) = (self.k, &self.q);
        each(pool, split(x, bounds), |c, xs| {
            let r0 = bounds[c];
            for (t, xv) in xs.iter_mut().enumerate() {
                let d = r0 + t;
                let (c0, w) = (self.col0[d] as usize, self.width[d] as usize);
                *xv += row_dot(&q[k * d..k * d + w], &xc[c0..c0 + w]);
            }
        });
    }

    /// `rc = P^T r` over the coarse row chunks `bounds` (first blocks `chunk_blocks`):
    /// each coarse block sums its members in order.
    pub fn restrict(
        &self,
        pool: Option<&rayon::ThreadPool>,
        chunks: (&[usize], &[usize]),
        r: &[f64],
        rc: &mut [f64],
    ) {
        let (bounds, chunk_blocks) = chunks;
        let (k, qm) = (self.k, &self.qm);
        each(pool, split(rc, bounds), |c, rs| {
            let r0 = bounds[c];
            rs.fill(0.0);
            let (t0, t1) = (
                self.members_at[chunk_blocks[c]],
                self.members_at[chunk_blocks[c + 1]],
            );
            for t in t0..t1 {
                let rd = r[self.members[t] as usize];
                let (c0, w) = (self.col0m[t] as usize - r0, self.widthm[t] as usize);
                let qt = &qm[k * t..k * t + w];
                let out = &mut rs[c0..c0 + w];
                if let (Ok(out), Ok(q6)) = (
                    <&mut [f64; 6]>::try_from(&mut *out),
                    <&[f64; 6]>::try_from(qt),
                ) {
                    for i in 0..6 {
                        out[i] += q6[i] * rd;
                    }
                } else {
                    for (o, &qv) in out.iter_mut().zip(qt) {
                        *o += qv * rd;
                    }
                }
            }
        });
    }
}

/// `sum_t q[t] x[t]` in order (six terms unrolled).
#[inline]
fn row_dot(q: &[f64], x: &[f64]) -> f64 {
    if let (Ok(q6), Ok(x6)) = (<&[f64; 6]>::try_from(q), <&[f64; 6]>::try_from(x)) {
        let mut s = 0.0;
        for i in 0..6 {
            s += q6[i] * x6[i];
        }
        s
    } else {
        q.iter().zip(x).map(|(q, x)| q * x).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::super::blocks::tests::next;
    use super::*;

    #[test]
    fn restriction_is_the_exact_transpose_of_prolongation() {
        // Twelve fine unknowns on three coarse blocks (6, 3 and a shared unknown of
        // width 1), two fine unknowns left to the smoother.
        let k = 6;
        let coarse_start = [0u32, 6, 9, 10];
        let rows: Vec<(u32, usize)> = vec![
            (0, 6),
            (0, 6),
            (6, 3),
            (0, 6),
            (0, 0),
            (6, 3),
            (9, 1),
            (0, 6),
            (6, 3),
            (0, 0),
            (0, 6),
            (6, 3),
        ];
        let mut state = 11;
        let (mut ptr, mut col, mut val) = (vec![0usize], vec![], vec![]);
        for &(c0, w) in &rows {
            for t in 0..w {
                col.push(c0 + t as u32);
                val.push(next(&mut state));
            }
            ptr.push(col.len());
        }
        let p = Transfer::from_rows(&ptr, &col, &val, k, &coarse_start);
        let (nf, nc) = (rows.len(), 10);
        let xc: Vec<f64> = (0..nc).map(|_| next(&mut state)).collect();
        let r: Vec<f64> = (0..nf).map(|_| next(&mut state)).collect();
        // P xc against the compressed rows.
        let mut px = vec![0.0; nf];
        p.prolong_add(None, &[0, nf], &xc, &mut px);
        for d in 0..nf {
            let want: f64 = (ptr[d]..ptr[d + 1])
                .map(|e| val[e] * xc[col[e] as usize])
                .sum();
            assert!((px[d] - want).abs() <= 1e-15, "{} {want}", px[d]);
        }
        // P^T r, in two chunks of coarse rows (blocks 0 | 1, 2).
        let mut rc = vec![f64::NAN; nc];
        p.restrict(None, (&[0, 6, 10], &[0, 1, 3]), &r, &mut rc);
        for c in 0..nc {
            let want: f64 = (0..nf)
                .flat_map(|d| (ptr[d]..ptr[d + 1]).map(move |e| (d, e)))
                .filter(|&(_, e)| col[e] as usize == c)
                .map(|(d, e)| val[e] * r[d])
                .sum();
            assert!((rc[c] - want).abs() <= 1e-15, "{} {want}", rc[c]);
        }
        let a: f64 = px.iter().zip(&r).map(|(a, b)| a * b).sum();
        let b: f64 = xc.iter().zip(&rc).map(|(a, b)| a * b).sum();
        assert!((a - b).abs() <= 1e-14);
    }
}
