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
        self.rebuild_if_moved(x, h);
    }

    /// Rebuilds in place unless the rebuild would bin `x` exactly as the grid already is
    /// (the same cell side, cell counts and cell of every particle: then
    /// [`CellGrid::for_each_pair`] visits the same candidates in the same order);
    /// returns whether it rebuilt.
    #[allow(clippy::needless_range_loop)]
    pub fn rebuild_if_moved(&mut self, x: &[S::Vector], h: f64) -> bool {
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
        let mut n = [1; 3];
        for k in 0..S::DIM {
            n[k] = (ext.get(k) / h) as usize + 1;
        }
        let (h_old, n_old) = (self.h, self.n);
        self.h = h;
        self.origin = lo;
        self.n = n;
        if h == h_old
            && n == n_old
            && self.cell_of.len() == x.len()
            && x.iter()
                .zip(&self.cell_of)
                .all(|(p, &c)| self.cell(*p) as u32 == c)
        {
            return false;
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
        true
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
        // The positions in cell order, so that the inner loops read them one after the
        // other (the same values: the same distances, bit for bit, in the same order).
        let xs: Vec<S::Vector> = self.sorted.iter().map(|&i| x[i as usize]).collect();
        self.for_each_candidate(|a, others| {
            let xi = xs[a];
            let i = self.sorted[a] as usize;
            for (&xj, &j) in xs[others.clone()].iter().zip(&self.sorted[others]) {
                let d2 = (xi - xj).length_squared();
                if d2 <= h2 {
                    f(i, j as usize, d2);
                }
            }
        });
    }

    /// The candidates of [`CellGrid::for_each_pair`], in its order: `f(a, b)` for each
    /// slot `a` of [`CellGrid::sorted`] and the range `b` of slots it is paired with (the
    /// later slots of its own cell, then each forward neighbour cell's).
    fn for_each_candidate(&self, mut f: impl FnMut(usize, std::ops::Range<usize>)) {
        let stencil = Self::stencil();
        let range = |c: usize| self.start[c] as usize..self.start[c + 1] as usize;
        for cz in 0..self.n[2] {
            for cy in 0..self.n[1] {
                for cx in 0..self.n[0] {
                    let cell = range(self.linear([cx, cy, cz]));
                    if cell.is_empty() {
                        continue;
                    }
                    for a in cell.clone() {
                        f(a, a + 1..cell.end);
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
                            f(a, other.clone());
                        }
                    }
                }
            }
        }
    }

    /// The candidates of [`CellGrid::for_each_pair`] with each row of adjacent forward
    /// cells merged: `f(a, b)` for each slot `a` of a cell and the slots `b` first of the
    /// later slots of its own cell (for every `a` of the cell), then, row by row of the
    /// forward stencil (2D: east; the row above. 3D: east; the row above; the three rows of
    /// the layer above), of the row's cells, which are consecutive in slot order. Each
    /// particle meets its candidates in the order [`CellGrid::for_each_pair`] gives them
    /// (a particle's calls come from its own cell's walk, in stencil order, and from the
    /// walks of the cells behind it, by slot); only calls of different particles
    /// interleave otherwise. Three or more times fewer, longer runs than the cell-by-cell
    /// walk.
    fn for_each_candidate_by_rows(&self, mut f: impl FnMut(usize, std::ops::Range<usize>)) {
        let range = |c: usize| self.start[c] as usize..self.start[c + 1] as usize;
        // The rows of the forward stencil as (dy, dz, dx_lo): dx runs dx_lo..=1.
        let rows: &[(isize, isize, isize)] = if S::DIM == 2 {
            &[(0, 0, 1), (1, 0, -1)]
        } else {
            &[(0, 0, 1), (1, 0, -1), (-1, 1, -1), (0, 1, -1), (1, 1, -1)]
        };
        let [nx, ny, nz] = self.n;
        for cz in 0..nz {
            for cy in 0..ny {
                for cx in 0..nx {
                    let cell = range(self.linear([cx, cy, cz]));
                    if cell.is_empty() {
                        continue;
                    }
                    for a in cell.clone() {
                        f(a, a + 1..cell.end);
                    }
                    for &(dy, dz, dx_lo) in rows {
                        let (oy, oz) = (cy as isize + dy, cz as isize + dz);
                        if oy < 0 || oy >= ny as isize || oz < 0 || oz >= nz as isize {
                            continue;
                        }
                        let x_lo = (cx as isize + dx_lo).max(0) as usize;
                        let x_hi = (cx + 1).min(nx - 1);
                        if x_lo > x_hi {
                            continue;
                        }
                        let (oy, oz) = (oy as usize, oz as usize);
                        let other = self.start[self.linear([x_lo, oy, oz])] as usize
                            ..self.start[self.linear([x_hi, oy, oz]) + 1] as usize;
                        if other.is_empty() {
                            continue;
                        }
                        for a in cell.clone() {
                            f(a, other.clone());
                        }
                    }
                }
            }
        }
    }
}

/// A cell grid with its nearby pairs kept from one call to the next: for relaxation loops
/// whose particles move little between calls (the packing generators), where rebinning
/// and walking the cells cost more than the distances. [`PairCache::for_each_near`]
/// makes the calls [`CellGrid::for_each_pair`] makes after a rebuild, bit for bit, and
/// each particle's in the same order (calls of different particles interleave otherwise:
/// a consumer that accumulates per particle, as the packings' pushes do, gets the same
/// bits), among calls for pairs a little farther apart.
///
/// It keeps the grid's candidates (every pair in the same or adjacent cells) that were
/// within `h + skin` of each other at the last walk of the cells, `skin = SKIN h`, and
/// walks them again only when a particle changes cell (the order would change) or has
/// moved `skin / 2` (less a rounding margin) since: a pair left out was more than
/// `h + skin` apart and each of its particles moved less than `skin / 2`, so it is still
/// farther than `h` apart (the Verlet-list argument). The kept pairs are a subsequence of
/// the candidates of `CellGrid::for_each_candidate_by_rows`, so each particle's order is
/// the grid's.
#[derive(Debug, Clone, Default)]
pub(crate) struct PairCache<S: Space = D2> {
    grid: CellGrid<S>,
    /// The candidates within `h + skin` at `x_ref`, in the order of the walk by rows.
    near: Vec<[u32; 2]>,
    /// The positions at the last walk.
    x_ref: Vec<S::Vector>,
    /// Scratch of the walk: the positions in slot order.
    xs: Vec<S::Vector>,
}

/// The skin of [`PairCache`] relative to the cell side.
const SKIN: f64 = 0.1;

impl<S: Space> PairCache<S> {
    /// An empty cache (the first call bins).
    pub fn new() -> Self {
        PairCache {
            grid: CellGrid::build(&[], 1.0),
            near: vec![],
            x_ref: vec![],
            xs: vec![],
        }
    }

    /// Calls `f(i, j, |x_i - x_j|^2)` for every kept pair of a grid of side `h` over `x`:
    /// every pair closer than the cell side (the calls `CellGrid::build(x, h)
    /// .for_each_pair(x, f)` makes, each particle's in the same order) and some farther,
    /// up to `h + skin` apart, among them, for a consumer that tests the distance itself
    /// (no branch here). Returns the cell side (`h`, or larger for a sparse scene).
    pub fn for_each_near(
        &mut self,
        x: &[S::Vector],
        h: f64,
        f: impl FnMut(usize, usize, f64),
    ) -> f64 {
        let h = self.update(x, h);
        self.near_calls(x, f);
        h
    }

    /// `f(i, j, d2)` for each kept pair.
    fn near_calls(&self, x: &[S::Vector], mut f: impl FnMut(usize, usize, f64)) {
        for &[i, j] in &self.near {
            let (i, j) = (i as usize, j as usize);
            f(i, j, (x[i] - x[j]).length_squared());
        }
    }

    /// Rebins and re-walks where needed (type docs); returns the cell side.
    fn update(&mut self, x: &[S::Vector], h: f64) -> f64 {
        let rebinned = self.grid.rebuild_if_moved(x, h);
        let h = self.grid.h;
        let skin = SKIN * h;
        // Half the skin, less a margin for the rounding of the distances.
        let half = 0.49 * skin;
        if rebinned
            || self.x_ref.len() != x.len()
            || x.iter()
                .zip(&self.x_ref)
                .any(|(p, q)| (*p - *q).length_squared() > half * half)
        {
            self.x_ref.clear();
            self.x_ref.extend_from_slice(x);
            let (grid, near, xs) = (&self.grid, &mut self.near, &mut self.xs);
            let reach = (h + skin) * (h + skin);
            xs.clear();
            xs.extend(grid.sorted.iter().map(|&i| x[i as usize]));
            // Written without a branch: every candidate is stored at `len`, which advances
            // only for those within reach (the buffer grows ahead of it).
            let mut len = 0;
            grid.for_each_candidate_by_rows(|a, others| {
                if near.len() < len + others.len() {
                    near.resize((len + others.len()).max(2 * near.len()), [0, 0]);
                }
                let (i, xi) = (grid.sorted[a], xs[a]);
                for (&xj, &j) in xs[others.clone()].iter().zip(&grid.sorted[others]) {
                    near[len] = [i, j];
                    len += ((xi - xj).length_squared() <= reach) as usize;
                }
            });
            near.truncate(len);
        }
        h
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

    /// Each particle's calls in order: `(other, d2 bits)` from the calls `(i, j, d2)`.
    fn per_particle(n: usize, calls: &[(usize, usize, u64)]) -> Vec<Vec<(usize, u64)>> {
        let mut out = vec![vec![]; n];
        for &(i, j, d2) in calls {
            out[i].push((j, d2));
            out[j].push((i, d2));
        }
        out
    }

    /// `PairCache` makes the calls a fresh grid makes, each particle's in the same order,
    /// bit for bit, over a random walk
    /// of `n` points whose steps (of size `step` each axis) cross cells and the skin now
    /// and then; returns how many of the calls reused the walk (neither rebinned nor
    /// re-walked).
    fn cache_against_fresh_grid<S: Space>(n: usize, sides: &[f64], h: f64, step: f64) -> usize {
        let mut seed = 0x9e3779b97f4a7c15u64;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut x: Vec<S::Vector> = (0..n)
            .map(|_| S::Vector::from_fn(|k| rnd() * sides[k]))
            .collect();
        let mut cache = PairCache::<S>::new();
        let mut reused = 0;
        for round in 0..200 {
            let mut fresh = vec![];
            CellGrid::<S>::build(&x, h)
                .for_each_pair(&x, |i, j, d2| fresh.push((i, j, d2.to_bits())));
            let mut got = vec![];
            let before = cache.x_ref.first().copied();
            let binned = cache.grid.cell_of.clone();
            cache.for_each_near(&x, h, |i, j, d2| {
                if d2 <= h * h {
                    got.push((i, j, d2.to_bits()))
                }
            });
            assert_eq!(got.len(), fresh.len(), "round {round}");
            assert_eq!(
                per_particle(n, &got),
                per_particle(n, &fresh),
                "round {round}"
            );
            if before.is_some()
                && cache.x_ref.first().copied() == before
                && cache.grid.cell_of == binned
            {
                reused += 1;
            }
            // Every tenth round one point jumps (a rebin), the others creep.
            for (k, q) in x.iter_mut().enumerate() {
                let s = if round % 10 == 9 && k == round % n {
                    30.0 * step
                } else {
                    step
                };
                *q += S::Vector::from_fn(|_| s * (2.0 * rnd() - 1.0));
            }
        }
        reused
    }

    #[test]
    fn the_pair_cache_calls_as_a_fresh_grid_does() {
        let reused = cache_against_fresh_grid::<D2>(300, &[15.0, 6.0], 1.1, 2e-5);
        assert!(reused > 50, "{reused}");
        let reused = cache_against_fresh_grid::<crate::D3>(300, &[6.0, 5.0, 4.0], 1.2, 2e-5);
        assert!(reused > 50, "{reused}");
        // Steps of a tenth of the skin: re-walked every few calls, never a missed pair.
        cache_against_fresh_grid::<crate::D3>(300, &[6.0, 5.0, 4.0], 1.2, 1.2e-2);
    }

    /// Two spheres that approach each other from 1.9 h to 0.1 h without leaving their cells
    /// (corner anchors fix the grid): the cache must re-walk on their displacement alone.
    #[test]
    fn the_pair_cache_rewalks_on_displacement_within_cells() {
        use glam::DVec3;
        let h = 1.0;
        // Two planes of fixed points 1.1 apart (no pairs among them), at z = 0 and 5.5:
        // enough points that the grid keeps cells of side h, and a fixed bounding box.
        let planes: Vec<DVec3> = (0..72)
            .map(|k| {
                DVec3::new(
                    (k % 6) as f64 * 1.1,
                    (k / 6 % 6) as f64 * 1.1,
                    (k / 36) as f64 * 5.5,
                )
            })
            .collect();
        let at = |t: f64| {
            let mut x = planes.clone();
            x.push(DVec3::new(1.05 + t, 1.5, 1.5));
            x.push(DVec3::new(2.95 - t, 1.5, 1.5));
            x
        };
        let mut cache = PairCache::<crate::D3>::new();
        let mut seen = 0;
        assert_eq!(CellGrid::<crate::D3>::build(&at(0.0), h).cell_size(), h);
        for k in 0..=45 {
            let x = at(0.02 * k as f64);
            let mut fresh = vec![];
            CellGrid::<crate::D3>::build(&x, h)
                .for_each_pair(&x, |i, j, d2| fresh.push((i, j, d2.to_bits())));
            let mut got = vec![];
            cache.for_each_near(&x, h, |i, j, d2| {
                if d2 <= h * h {
                    got.push((i, j, d2.to_bits()))
                }
            });
            assert_eq!(per_particle(x.len(), &got), per_particle(x.len(), &fresh));
            seen += got.len();
        }
        assert!(seen > 10);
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
