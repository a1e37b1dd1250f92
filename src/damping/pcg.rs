//! Conjugate gradients on the assembled damping system, preconditioned by its diagonal
//! (Jacobi), warm-started from the last solution: the iterative alternative to the sparse
//! Cholesky factorisation for systems whose factor does not fit or costs too much.
//!
//! ## The maths
//!
//! `C` is symmetric positive definite (with the `eps diag(C)` regularisation of the
//! inertia-free step), so conjugate gradients on `D^-1/2 C D^-1/2` (`D = diag C`) converge;
//! each iteration is one product with the stored lower triangle (`y_i += a v_j`,
//! `y_j += a v_i` per off-diagonal entry) and five vector operations, in memory of order the
//! matrix's entries, where the factor of a 3D network grows like `N^(4/3)`. The iteration
//! stops at the relative residual `|b - C x| <= tol |b|`. In the creeping limit the
//! velocities change little from step to step, so starting from the last solution saves
//! the iterations the first decades of the residual would cost. Nearly floppy parts
//! (eigenvalues near `eps`) converge slowly: the count is reported
//! ([`super::SolverStats::cg_iterations`]) and a solve that does not reach the tolerance
//! within its iteration budget is an error, never a silently inexact velocity.

/// `y = A v` from the lower triangle of a symmetric CSC matrix (also the product of the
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

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Jacobi-preconditioned conjugate gradients for `A x = b`, `A` the lower triangle
/// `(col_ptr, row_idx, values)` with diagonal entries at `diag`; `x` holds the starting
/// guess on entry and the solution on return. `work` is reused scratch. Returns the
/// iterations and whether `|b - A x| <= tol |b|` was reached within `max_iter`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn jacobi_cg(
    col_ptr: &[usize],
    row_idx: &[usize],
    values: &[f64],
    diag: &[usize],
    b: &[f64],
    x: &mut [f64],
    tol: f64,
    max_iter: usize,
    work: &mut [Vec<f64>; 4],
) -> (usize, bool) {
    let n = b.len();
    let [r, z, p, q] = work;
    for v in [&mut *r, &mut *z, &mut *p, &mut *q] {
        v.clear();
        v.resize(n, 0.0);
    }
    let bnorm = dot(b, b).sqrt();
    if bnorm == 0.0 {
        x.iter_mut().for_each(|e| *e = 0.0);
        return (0, true);
    }
    sym_matvec(col_ptr, row_idx, values, x, q);
    for k in 0..n {
        r[k] = b[k] - q[k];
    }
    let inv: Vec<f64> = diag.iter().map(|&d| 1.0 / values[d]).collect();
    let mut rnorm = dot(r, r).sqrt();
    if rnorm <= tol * bnorm {
        return (0, true);
    }
    for k in 0..n {
        z[k] = inv[k] * r[k];
    }
    p.copy_from_slice(z);
    let mut rz = dot(r, z);
    for it in 1..=max_iter {
        sym_matvec(col_ptr, row_idx, values, p, q);
        let pq = dot(p, q);
        if pq.is_nan() || pq <= 0.0 {
            return (it, false);
        }
        let alpha = rz / pq;
        for k in 0..n {
            x[k] += alpha * p[k];
            r[k] -= alpha * q[k];
        }
        rnorm = dot(r, r).sqrt();
        if rnorm <= tol * bnorm {
            // The recursive residual drifts from the true one by round-off: confirm.
            sym_matvec(col_ptr, row_idx, values, x, q);
            let true_r: f64 = b
                .iter()
                .zip(q.iter())
                .map(|(bb, qq)| (bb - qq) * (bb - qq))
                .sum::<f64>()
                .sqrt();
            if true_r <= tol * bnorm {
                return (it, true);
            }
            for k in 0..n {
                r[k] = b[k] - q[k];
            }
        }
        for k in 0..n {
            z[k] = inv[k] * r[k];
        }
        let rz_new = dot(r, z);
        let beta = rz_new / rz;
        rz = rz_new;
        for k in 0..n {
            p[k] = z[k] + beta * p[k];
        }
    }
    (max_iter, false)
}
