//! A uniform cell grid for pair searches (`O(N)` per build).

use crate::space::{Space, Vector, D2};

/// Particles binned into square (cubic) cells of side `h`; pairs closer than `h` lie in
/// the same or adjacent cells. Written once for every [`Space`].
#[derive(Debug, Clone, Default)]
pub struct CellGrid<S: Space = D2> {
    h: f64,
    origin: S::Vector,
    /// Cells along each axis (1 beyond `DIM`).
    n: [usize; 3],
    start: Vec<u32>,
    sorted: Vec<u32>,
    /// Scratch of the rebuild: each particle's cell, then each cell's next free slot.
    cell_of: Vec<u32>,
    fill: Vec<u32>,
}

impl<S: Space> CellGrid<S> {
    /// Bins `x` into cells of side at least `h` (enlarged if the box would need more than
    /// `4 N + 16` cells, which bounds memory for sparse or spread-out scenes).
    pub fn build(x: &[S::Vector], h: f64) -> Self {
        let mut g = CellGrid {
            h: 0.0,
            origin: S::Vector::ZERO,
            n: [1; 3],
            start: vec![],
            sorted: vec![],
            cell_of: vec![],
            fill: vec![],
        };
        g.rebuild(x, h);
        g
    }

    /// Rebuilds in place, reusing the allocations.
    pub fn rebuild(&mut self, x: &[S::Vector], h: f64) {
        let (mut lo, mut hi) = (
            S::Vector::splat(f64::INFINITY),
            S::Vector::splat(f64::NEG_INFINITY),
        );
        for p in x {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        if x.is_empty() {
            lo = S::Vector::ZERO;
            hi = S::Vector::ZERO;
        }
        let ext = hi - lo;
        let mut h = h.max(1e-300);
        let cap = (4 * x.len() + 16) as f64;
        let cells = |h: f64| {
            (1..S::DIM).fold((ext.get(0) / h).floor() + 1.0, |p, k| {
                p * ((ext.get(k) / h).floor() + 1.0)
            })
        };
        while cells(h) > cap {
            h *= 1.5;
        }
        self.h = h;
        self.origin = lo;
        self.n = [1; 3];
        for k in 0..S::DIM {
            self.n[k] = (ext.get(k) / h) as usize + 1;
        }
        let nc = self.n[0] * self.n[1] * self.n[2];
        self.start.clear();
        self.start.resize(nc + 1, 0);
        let mut cell_of = std::mem::take(&mut self.cell_of);
        cell_of.clear();
        cell_of.extend(x.iter().map(|p| self.cell(*p) as u32));
        for &c in &cell_of {
            self.start[c as usize + 1] += 1;
        }
        for c in 0..nc {
            self.start[c + 1] += self.start[c];
        }
        self.sorted.clear();
        self.sorted.resize(x.len(), 0);
        self.fill.clear();
        self.fill.extend_from_slice(&self.start);
        for (i, &c) in cell_of.iter().enumerate() {
            let slot = &mut self.fill[c as usize];
            self.sorted[*slot as usize] = i as u32;
            *slot += 1;
        }
        self.cell_of = cell_of;
    }

    /// Cell side actually used (m).
    pub fn cell_size(&self) -> f64 {
        self.h
    }

    /// The cell coordinates of `p`, clamped to the grid.
    #[allow(clippy::needless_range_loop)]
    fn coords(&self, p: S::Vector) -> [usize; 3] {
        let q = (p - self.origin) / self.h;
        let mut c = [0; 3];
        for k in 0..S::DIM {
            c[k] = (q.get(k).max(0.0) as usize).min(self.n[k] - 1);
        }
        c
    }

    fn linear(&self, c: [usize; 3]) -> usize {
        (c[2] * self.n[1] + c[1]) * self.n[0] + c[0]
    }

    fn cell(&self, p: S::Vector) -> usize {
        self.linear(self.coords(p))
    }

    /// The forward half of the neighbour stencil: every offset in `{-1, 0, 1}^DIM` whose
    /// linear index (x fastest) is positive, in increasing order (2D: east, then the three
    /// cells above).
    fn stencil() -> Vec<[isize; 3]> {
        let mut out = vec![];
        let r = |k: usize| if k < S::DIM { -1..=1 } else { 0..=0 };
        for dz in r(2) {
            for dy in r(1) {
                for dx in r(0) {
                    if (dz * 3 + dy) * 3 + dx > 0 {
                        out.push([dx, dy, dz]);
                    }
                }
            }
        }
        out
    }

    /// Calls `f(i, j, |x_i - x_j|^2)` once for every unordered pair closer than the cell
    /// size (`i != j`, no order guaranteed).
    pub fn for_each_pair(&self, x: &[S::Vector], mut f: impl FnMut(usize, usize, f64)) {
        let h2 = self.h * self.h;
        let stencil = Self::stencil();
        // The positions in cell order, so that the inner loops read them one after the
        // other (the same values: the same distances, bit for bit, in the same order).
        let xs: Vec<S::Vector> = self.sorted.iter().map(|&i| x[i as usize]).collect();
        let range = |c: usize| self.start[c] as usize..self.start[c + 1] as usize;
        for cz in 0..self.n[2] {
            for cy in 0..self.n[1] {
                for cx in 0..self.n[0] {
                    let cell = range(self.linear([cx, cy, cz]));
                    if cell.is_empty() {
                        continue;
                    }
                    for a in cell.clone() {
                        let (i, xi) = (self.sorted[a] as usize, xs[a]);
                        let rest = a + 1..cell.end;
                        for (&xj, &j) in xs[rest.clone()].iter().zip(&self.sorted[rest]) {
                            let d2 = (xi - xj).length_squared();
                            if d2 <= h2 {
                                f(i, j as usize, d2);
                            }
                        }
                    }
                    'offsets: for d in &stencil {
                        let mut o = [0usize; 3];
                        for (k, (&ck, &dk)) in [cx, cy, cz].iter().zip(d).enumerate() {
                            let ok = ck as isize + dk;
                            if ok < 0 || ok >= self.n[k] as isize {
                                continue 'offsets;
                            }
                            o[k] = ok as usize;
                        }
                        let other = range(self.linear(o));
                        if other.is_empty() {
                            continue;
                        }
                        for a in cell.clone() {
                            let (i, xi) = (self.sorted[a] as usize, xs[a]);
                            let others = &self.sorted[other.clone()];
                            for (&xj, &j) in xs[other.clone()].iter().zip(others) {
                                let d2 = (xi - xj).length_squared();
                                if d2 <= h2 {
                                    f(i, j as usize, d2);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `for_each_pair` against every pair by brute force, for `n` random points in a box
    /// of the given sides (xorshift seed `seed`); returns the number of pairs.
    fn against_brute_force<S: Space>(n: usize, sides: &[f64], h: f64, mut seed: u64) -> usize {
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let x: Vec<S::Vector> = (0..n)
            .map(|_| S::Vector::from_fn(|k| rnd() * sides[k]))
            .collect();
        let mut brute = vec![];
        for i in 0..x.len() {
            for j in i + 1..x.len() {
                if (x[i] - x[j]).length_squared() <= h * h {
                    brute.push((i, j));
                }
            }
        }
        let mut got = vec![];
        CellGrid::<S>::build(&x, h).for_each_pair(&x, |i, j, _| got.push((i.min(j), i.max(j))));
        got.sort();
        assert_eq!(got, brute);
        brute.len()
    }

    #[test]
    fn finds_the_same_pairs_as_brute_force() {
        assert!(against_brute_force::<D2>(400, &[20.0, 7.0], 1.1, 12345) > 100);
    }

    /// The same in 3D: the 13-cell half stencil finds every pair once.
    #[test]
    fn finds_the_same_pairs_as_brute_force_in_3d() {
        assert_eq!(CellGrid::<crate::D3>::stencil().len(), 13);
        assert!(against_brute_force::<crate::D3>(500, &[8.0, 5.0, 6.0], 1.2, 987654) > 100);
    }
}
