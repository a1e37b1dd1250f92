//! Geometric nested dissection: a fill-reducing ordering of the damping system from the
//! particles' positions.
//!
//! The particles are split recursively across the longest axis of their bounding box; the
//! separator, ordered after both halves, is a minimum vertex cover of the graph's edges
//! that cross the cut (König's theorem: from a maximum matching of the bipartite cut
//! graph), which is never larger than the particles of one side that touch the other.
//! Of the cuts at the [`CUTS`] quantiles along the axis, the one with the smallest
//! separator is taken. Below `LEAF` particles the natural order is kept. On the regular
//! peer lattice it gives 25-35 % less fill than approximate minimum degree; on disordered
//! packings with near-neighbour patterns AMD can do better, so the solver computes both
//! and keeps the sparser (docs/performance.md).

use crate::space::Vector;
#[cfg(test)]
use glam::DVec2;

const LEAF: usize = 16;

/// The cut positions tried at each split, as quantiles of the particles along the axis
/// (ties go to the earlier: the median first). On the 4,000-sphere packing of the 3D
/// experiment the vertex-cover separators take the factorisation from 2.03e9 to 1.67e9
/// flops at the median alone and to 1.60e9 with these five cuts (docs/performance.md).
const CUTS: [f64; 5] = [0.5, 0.46, 0.54, 0.42, 0.58];

/// `u32::MAX`: no index.
const NO: u32 = u32::MAX;

/// Particle elimination order (old indices, first eliminated first) for the graph with
/// adjacency lists `adj` (CSR: `start`, `nbr`).
pub(crate) fn nested_dissection<V: Vector>(x: &[V], start: &[usize], nbr: &[u32]) -> Vec<u32> {
    let n = x.len();
    let mut order = Vec::with_capacity(n);
    // side[i]: the recursion id a particle currently belongs to (to test "in the other half").
    let mut side = vec![0u32; n];
    let mut next_id = 1u32;
    let mut scratch = CoverScratch::new(n);
    let mut stack: Vec<(Vec<u32>, bool)> = vec![((0..n as u32).collect(), false)];
    // Depth-first; a `true` entry is a separator to emit once its halves are done.
    while let Some((set, is_sep)) = stack.pop() {
        if is_sep {
            order.extend_from_slice(&set);
            continue;
        }
        if set.len() <= LEAF {
            order.extend_from_slice(&set);
            continue;
        }
        let (mut lo, mut hi) = (V::splat(f64::INFINITY), V::splat(f64::NEG_INFINITY));
        for &i in &set {
            lo = lo.min(x[i as usize]);
            hi = hi.max(x[i as usize]);
        }
        // The longest axis (the first of equal ones).
        let mut axis = 0;
        for k in 1..V::DIM {
            if hi.get(k) - lo.get(k) > hi.get(axis) - lo.get(axis) {
                axis = k;
            }
        }
        let mut keyed: Vec<(f64, u32)> =
            set.iter().map(|&i| (x[i as usize].get(axis), i)).collect();
        keyed.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut best: Option<(Vec<u32>, Vec<u32>, Vec<u32>)> = None;
        for q in CUTS {
            let mid = ((keyed.len() as f64 * q) as usize).clamp(1, keyed.len() - 1);
            let (id_a, id_b) = (next_id, next_id + 1);
            next_id += 2;
            for (k, &(_, i)) in keyed.iter().enumerate() {
                side[i as usize] = if k < mid { id_a } else { id_b };
            }
            let split = cover_split(&keyed, &side, (id_a, id_b), start, nbr, &mut scratch);
            if best.as_ref().is_none_or(|b| split.2.len() < b.2.len()) {
                best = Some(split);
            }
        }
        let Some((mut a, mut b, mut sep)) = best else {
            unreachable!("CUTS is not empty")
        };
        a.sort_unstable();
        b.sort_unstable();
        sep.sort_unstable();
        // Emit order: a, b, sep. The stack is LIFO: push sep, then b, then a.
        stack.push((sep, true));
        stack.push((b, false));
        stack.push((a, false));
    }
    order
}

/// Scratch of [`cover_split`], indexed by particle, left cleared after each call.
struct CoverScratch {
    /// A boundary particle's index among the boundary particles of its side, or [`NO`].
    at: Vec<u32>,
    /// Whether a particle is in the separator.
    cover: Vec<bool>,
}

impl CoverScratch {
    fn new(n: usize) -> Self {
        CoverScratch {
            at: vec![NO; n],
            cover: vec![false; n],
        }
    }
}

/// The split of `keyed` (each particle on side `ids.0` or `ids.1`) into (a, b, separator)
/// with a minimum vertex cover of the edges that cross the cut as the separator: a
/// maximum matching of the bipartite graph of those edges (augmenting paths, searched
/// without recursion), then König's construction: from the unmatched particles of side a
/// along unmatched edges to b and matched edges back, the cover is the boundary of a
/// that the search did not reach and the boundary of b that it did.
fn cover_split(
    keyed: &[(f64, u32)],
    side: &[u32],
    (id_a, id_b): (u32, u32),
    start: &[usize],
    nbr: &[u32],
    scratch: &mut CoverScratch,
) -> (Vec<u32>, Vec<u32>, Vec<u32>) {
    let at = &mut scratch.at;
    // The cut graph: boundary particles of a (`left`), of b (`right`), and for each of
    // `left` its neighbours in `right` (CSR: `row`, `adj`).
    let (mut left, mut right) = (vec![], vec![]);
    let (mut row, mut adj) = (vec![0usize], vec![]);
    for &(_, i) in keyed {
        if side[i as usize] != id_a {
            continue;
        }
        let before = adj.len();
        for &j in &nbr[start[i as usize]..start[i as usize + 1]] {
            if side[j as usize] == id_b {
                if at[j as usize] == NO {
                    at[j as usize] = right.len() as u32;
                    right.push(j);
                }
                adj.push(at[j as usize]);
            }
        }
        if adj.len() > before {
            left.push(i);
            row.push(adj.len());
        }
    }
    let (mut mate_l, mut mate_r) = (vec![NO; left.len()], vec![NO; right.len()]);
    // Phases of augmenting-path searches, each right particle visited once per phase,
    // until a phase finds none.
    let mut seen = vec![false; right.len()];
    let mut stack: Vec<(usize, usize)> = vec![];
    loop {
        seen.fill(false);
        let mut grew = false;
        for u in 0..left.len() {
            if mate_l[u] != NO {
                continue;
            }
            stack.clear();
            stack.push((u, row[u]));
            while let Some(top) = stack.last_mut() {
                let (w, e) = *top;
                if e == row[w + 1] {
                    stack.pop();
                    continue;
                }
                top.1 += 1;
                let v = adj[e] as usize;
                if seen[v] {
                    continue;
                }
                seen[v] = true;
                if mate_r[v] == NO {
                    // Each frame's last edge leads to the next frame's particle (or `v`).
                    for &(w, e) in &stack {
                        let v = adj[e - 1] as usize;
                        mate_l[w] = v as u32;
                        mate_r[v] = w as u32;
                    }
                    grew = true;
                    break;
                }
                let w = mate_r[v] as usize;
                stack.push((w, row[w]));
            }
        }
        if !grew {
            break;
        }
    }
    // König: reach from the unmatched left particles.
    let mut reach_l = vec![false; left.len()];
    let mut reach_r = vec![false; right.len()];
    let mut queue: Vec<usize> = (0..left.len()).filter(|&u| mate_l[u] == NO).collect();
    for &u in &queue {
        reach_l[u] = true;
    }
    while let Some(u) = queue.pop() {
        for &v in &adj[row[u]..row[u + 1]] {
            let v = v as usize;
            if !reach_r[v] {
                reach_r[v] = true;
                let w = mate_r[v];
                if w != NO && !reach_l[w as usize] {
                    reach_l[w as usize] = true;
                    queue.push(w as usize);
                }
            }
        }
    }
    let cover = &mut scratch.cover;
    for (u, &i) in left.iter().enumerate() {
        cover[i as usize] = !reach_l[u];
    }
    for (v, &j) in right.iter().enumerate() {
        cover[j as usize] = reach_r[v];
    }
    let (mut a, mut b, mut sep) = (vec![], vec![], vec![]);
    for &(_, i) in keyed {
        let iu = i as usize;
        if cover[iu] {
            sep.push(i);
        } else if side[iu] == id_a {
            a.push(i);
        } else {
            b.push(i);
        }
    }
    for &j in &right {
        at[j as usize] = NO;
    }
    for &i in left.iter().chain(&right) {
        cover[i as usize] = false;
    }
    (a, b, sep)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn is_a_permutation() {
        let nx = 40;
        let x: Vec<DVec2> = (0..nx * nx)
            .map(|k| DVec2::new((k % nx) as f64, (k / nx) as f64))
            .collect();
        let mut start = vec![0usize];
        let mut nbr = vec![];
        for k in 0..nx * nx {
            let (i, j) = (k % nx, k / nx);
            for (di, dj) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (a, b) = (i as i64 + di, j as i64 + dj);
                if a >= 0 && b >= 0 && a < nx as i64 && b < nx as i64 {
                    nbr.push((b as usize * nx + a as usize) as u32);
                }
            }
            start.push(nbr.len());
        }
        let mut o = nested_dissection(&x, &start, &nbr);
        assert_eq!(o.len(), nx * nx);
        o.sort_unstable();
        assert!(o.iter().enumerate().all(|(k, &v)| v as usize == k));
    }
    /// A random geometric graph of `n` points in the unit square (edges shorter than
    /// `r`) as CSR, deterministic from `seed`.
    fn geometric_graph(n: usize, r: f64, mut seed: u64) -> (Vec<DVec2>, Vec<usize>, Vec<u32>) {
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let x: Vec<DVec2> = (0..n).map(|_| DVec2::new(rnd(), rnd())).collect();
        let (mut start, mut nbr) = (vec![0usize], vec![]);
        for i in 0..n {
            for j in 0..n {
                if i != j && (x[i] - x[j]).length() < r {
                    nbr.push(j as u32);
                }
            }
            start.push(nbr.len());
        }
        (x, start, nbr)
    }

    /// The separator of `cover_split` covers every edge across the cut, is no larger than
    /// either side's particles that touch the other, and is a minimum cover (against
    /// every subset of the boundary on small graphs).
    #[test]
    fn the_separator_is_a_minimum_vertex_cover_of_the_cut() {
        let mut checked = 0;
        for seed in 1..40u64 {
            let n = 24 + (seed as usize % 5) * 4;
            let (x, start, nbr) = geometric_graph(n, 0.3, seed.wrapping_mul(0x9e3779b97f4a7c15));
            let mut keyed: Vec<(f64, u32)> =
                x.iter().enumerate().map(|(i, p)| (p.x, i as u32)).collect();
            keyed.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let mid = n / 2;
            let mut side = vec![0u32; n];
            for (k, &(_, i)) in keyed.iter().enumerate() {
                side[i as usize] = if k < mid { 1 } else { 2 };
            }
            let mut scratch = CoverScratch::new(n);
            let (a, b, sep) = cover_split(&keyed, &side, (1, 2), &start, &nbr, &mut scratch);
            assert!(scratch.at.iter().all(|&v| v == NO) && scratch.cover.iter().all(|&c| !c));
            let mut all: Vec<u32> = a.iter().chain(&b).chain(&sep).copied().collect();
            all.sort_unstable();
            assert_eq!(all, (0..n as u32).collect::<Vec<_>>());
            let adjacent =
                |i: u32, j: u32| nbr[start[i as usize]..start[i as usize + 1]].contains(&j);
            for &i in &a {
                assert_eq!(side[i as usize], 1);
                assert!(
                    b.iter().all(|&j| !adjacent(i, j)),
                    "seed {seed}: edge across"
                );
            }
            let touching = |s: u32, t: u32| {
                (0..n as u32)
                    .filter(|&i| side[i as usize] == s)
                    .filter(|&i| (0..n as u32).any(|j| side[j as usize] == t && adjacent(i, j)))
                    .count()
            };
            assert!(sep.len() <= touching(1, 2).min(touching(2, 1)));
            // Brute force: the smallest set of boundary particles that covers the cut.
            let edges: Vec<(u32, u32)> = (0..n as u32)
                .filter(|&i| side[i as usize] == 1)
                .flat_map(|i| {
                    nbr[start[i as usize]..start[i as usize + 1]]
                        .iter()
                        .filter(|&&j| side[j as usize] == 2)
                        .map(move |&j| (i, j))
                })
                .collect();
            let mut boundary: Vec<u32> = edges.iter().flat_map(|&(i, j)| [i, j]).collect();
            boundary.sort_unstable();
            boundary.dedup();
            if boundary.len() > 18 {
                continue;
            }
            let min = (0u32..1 << boundary.len())
                .filter(|m| {
                    let has = |v: u32| m >> boundary.binary_search(&v).unwrap() & 1 == 1;
                    edges.iter().all(|&(i, j)| has(i) || has(j))
                })
                .map(|m| m.count_ones() as usize)
                .min()
                .unwrap_or(0);
            assert_eq!(sep.len(), min, "seed {seed}");
            checked += 1;
        }
        assert!(checked >= 10, "{checked} graphs checked by brute force");
    }

    /// The ordering of a random geometric graph (vertex-cover splits at every level) is a
    /// permutation.
    #[test]
    fn nested_dissection_orders_a_random_graph() {
        let (x, start, nbr) = geometric_graph(2000, 0.04, 7);
        let mut o = nested_dissection(&x, &start, &nbr);
        assert_eq!(o.len(), 2000);
        o.sort_unstable();
        assert!(o.iter().enumerate().all(|(k, &v)| v as usize == k));
    }
}
