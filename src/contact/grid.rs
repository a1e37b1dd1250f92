//! A uniform cell grid for pair searches (`O(N)` per build).

use glam::DVec2;

/// Particles binned into square cells of side `h`; pairs closer than `h` lie in the same
/// or adjacent cells.
#[derive(Debug, Clone, Default)]
pub struct CellGrid {
    h: f64,
    origin: DVec2,
    nx: usize,
    ny: usize,
    start: Vec<u32>,
    sorted: Vec<u32>,
}

impl CellGrid {
    /// Bins `x` into cells of side at least `h` (enlarged if the box would need more than
    /// `4 N + 16` cells, which bounds memory for sparse or spread-out scenes).
    pub fn build(x: &[DVec2], h: f64) -> Self {
        let mut g = CellGrid::default();
        g.rebuild(x, h);
        g
    }

    /// Rebuilds in place, reusing the allocations.
    pub fn rebuild(&mut self, x: &[DVec2], h: f64) {
        let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        for p in x {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        if x.is_empty() {
            lo = DVec2::ZERO;
            hi = DVec2::ZERO;
        }
        let ext = hi - lo;
        let mut h = h.max(1e-300);
        let cap = (4 * x.len() + 16) as f64;
        while ((ext.x / h).floor() + 1.0) * ((ext.y / h).floor() + 1.0) > cap {
            h *= 1.5;
        }
        self.h = h;
        self.origin = lo;
        self.nx = (ext.x / h) as usize + 1;
        self.ny = (ext.y / h) as usize + 1;
        let nc = self.nx * self.ny;
        self.start.clear();
        self.start.resize(nc + 1, 0);
        for p in x {
            let c = self.cell(*p);
            self.start[c + 1] += 1;
        }
        for c in 0..nc {
            self.start[c + 1] += self.start[c];
        }
        self.sorted.clear();
        self.sorted.resize(x.len(), 0);
        let mut fill = self.start.clone();
        for (i, p) in x.iter().enumerate() {
            let c = self.cell(*p);
            self.sorted[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
    }

    /// Cell side actually used (m).
    pub fn cell_size(&self) -> f64 {
        self.h
    }

    fn cell_xy(&self, p: DVec2) -> (usize, usize) {
        let q = (p - self.origin) / self.h;
        (
            (q.x.max(0.0) as usize).min(self.nx - 1),
            (q.y.max(0.0) as usize).min(self.ny - 1),
        )
    }

    fn cell(&self, p: DVec2) -> usize {
        let (cx, cy) = self.cell_xy(p);
        cy * self.nx + cx
    }

    /// Calls `f(i, j, |x_i - x_j|^2)` once for every unordered pair closer than the cell
    /// size (`i != j`, no order guaranteed).
    pub fn for_each_pair(&self, x: &[DVec2], mut f: impl FnMut(usize, usize, f64)) {
        let h2 = self.h * self.h;
        for cy in 0..self.ny {
            for cx in 0..self.nx {
                let c = cy * self.nx + cx;
                let cell = &self.sorted[self.start[c] as usize..self.start[c + 1] as usize];
                // Half of the neighbour stencil: self, east, and the three cells above.
                let stencil: [(isize, isize); 4] = [(1, 0), (-1, 1), (0, 1), (1, 1)];
                for (a, &i) in cell.iter().enumerate() {
                    for &j in &cell[a + 1..] {
                        let d2 = x[i as usize].distance_squared(x[j as usize]);
                        if d2 <= h2 {
                            f(i as usize, j as usize, d2);
                        }
                    }
                }
                for (dx, dy) in stencil {
                    let (ox, oy) = (cx as isize + dx, cy as isize + dy);
                    if ox < 0 || oy < 0 || ox >= self.nx as isize || oy >= self.ny as isize {
                        continue;
                    }
                    let o = oy as usize * self.nx + ox as usize;
                    let other = &self.sorted[self.start[o] as usize..self.start[o + 1] as usize];
                    for &i in cell {
                        for &j in other {
                            let d2 = x[i as usize].distance_squared(x[j as usize]);
                            if d2 <= h2 {
                                f(i as usize, j as usize, d2);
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

    #[test]
    fn finds_the_same_pairs_as_brute_force() {
        let mut s = 12345u64;
        let mut rnd = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let x: Vec<DVec2> = (0..400)
            .map(|_| DVec2::new(rnd() * 20.0, rnd() * 7.0))
            .collect();
        let h = 1.1;
        let mut brute = vec![];
        for i in 0..x.len() {
            for j in i + 1..x.len() {
                if x[i].distance_squared(x[j]) <= h * h {
                    brute.push((i, j));
                }
            }
        }
        let mut got = vec![];
        CellGrid::build(&x, h).for_each_pair(&x, |i, j, _| got.push((i.min(j), i.max(j))));
        got.sort();
        assert_eq!(got, brute);
    }
}
