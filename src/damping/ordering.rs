//! Geometric nested dissection: a fill-reducing ordering of the damping system from the
//! particles' positions.
//!
//! The particles are split recursively at the median of the longer axis of their bounding
//! box; the particles of the lower half that touch the upper half (in the contact graph)
//! form the separator, ordered after both halves. Below `LEAF` particles the natural order
//! is kept. On the regular peer lattice it gives 25-35 % less fill than approximate minimum
//! degree; on disordered packings with near-neighbour patterns AMD can do better, so the
//! solver computes both and keeps the sparser (docs/performance.md).

use crate::space::Vector;
#[cfg(test)]
use glam::DVec2;

const LEAF: usize = 16;

/// Particle elimination order (old indices, first eliminated first) for the graph with
/// adjacency lists `adj` (CSR: `start`, `nbr`).
pub(crate) fn nested_dissection<V: Vector>(x: &[V], start: &[usize], nbr: &[u32]) -> Vec<u32> {
    let n = x.len();
    let mut order = Vec::with_capacity(n);
    // side[i]: the recursion id a particle currently belongs to (to test "in the other half").
    let mut side = vec![0u32; n];
    let mut next_id = 1u32;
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
        let mid = keyed.len() / 2;
        keyed.select_nth_unstable_by(mid, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let (id_a, id_b) = (next_id, next_id + 1);
        next_id += 2;
        for (k, &(_, i)) in keyed.iter().enumerate() {
            side[i as usize] = if k < mid { id_a } else { id_b };
        }
        let (mut a, mut b, mut sep) = (vec![], vec![], vec![]);
        for &(_, i) in &keyed {
            let iu = i as usize;
            if side[iu] == id_a
                && nbr[start[iu]..start[iu + 1]]
                    .iter()
                    .any(|&j| side[j as usize] == id_b)
            {
                sep.push(i);
            } else if side[iu] == id_a {
                a.push(i);
            } else {
                b.push(i);
            }
        }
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
}
