//! The damping system of one solve written to Matrix Market files, for outside solvers to
//! read the very matrices the crate solves (scipy's `mmread`, pyamg, PETSc, MATLAB).
//!
//! Three files in a folder:
//!
//! - `system.mtx`: `C`, `coordinate real symmetric`, its lower triangle (row >= column),
//!   1-based indices, `n` the unknowns of the solve (free velocity components, spins and
//!   the platens' shared axial velocities, in the crate's numbering);
//! - `rhs.mtx`: the right-hand side `b` of `C v = b`, `array real general`, `n x 1`;
//! - `modes.mtx`: the rigid-body motions of the whole assembly as unknowns,
//!   `array real general`, `n x m` column by column: `d` translations and the rotations
//!   about the centroid (1 in 2D, 3 in 3D), `v_i = Omega x (x_i - x_c)` with the spin
//!   unknowns equal to `Omega`; an unknown shared by a group (a rigid platen's axial
//!   velocity) takes the mean over its members. These are the near-null space a
//!   smoothed-aggregation multigrid wants as its `B` (pyamg's `B=`, PETSc's
//!   `MatNullSpaceCreateRigidBody`).
//! - `blocks.mtx`: the block of each unknown for a block-Jacobi preconditioner as the
//!   crate's iterative solver forms it, `array integer general`, `n x 1`: `2 i` for the
//!   translations of particle `i`, `2 i + 1` for its spin, `2 N + u` for an unknown `u`
//!   shared by a group (alone in its block); its comment line ends with the particle
//!   count `N`.
//!
//! Values are written with 17 significant digits, so the files read back to the bits.

use super::{Dof, DofMap};
use crate::error::{io_at, Result};
use crate::space::{Space, Vector};
use std::fmt::Write as _;
use std::path::Path;

/// Writes `system.mtx`, `rhs.mtx` and `modes.mtx` into `dir` (created if missing): the
/// lower triangle `(col_ptr, row_idx, values)` in compressed columns of the `n x n`
/// system, its right-hand side `rhs` and the rigid modes of `dofs` at positions `x` (m).
pub(crate) fn write_system<S: Space>(
    dir: &Path,
    (col_ptr, row_idx, values): (&[usize], &[usize], &[f64]),
    rhs: &[f64],
    dofs: &DofMap,
    x: &[S::Vector],
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(io_at(dir))?;
    let n = rhs.len();
    let mut text = String::with_capacity(32 * values.len() + 128);
    text.push_str("%%MatrixMarket matrix coordinate real symmetric\n");
    text.push_str("% viscodem damping matrix C (N s/m), lower triangle\n");
    let _ = writeln!(text, "{n} {n} {}", values.len());
    for col in 0..n {
        for k in col_ptr[col]..col_ptr[col + 1] {
            let _ = writeln!(text, "{} {} {:.16e}", row_idx[k] + 1, col + 1, values[k]);
        }
    }
    write(&dir.join("system.mtx"), &text)?;
    write(
        &dir.join("rhs.mtx"),
        &array("right-hand side b (N)", n, 1, rhs),
    )?;
    let modes = rigid_modes::<S>(dofs, x, n);
    let m = modes.len() / n.max(1);
    write(
        &dir.join("modes.mtx"),
        &array("rigid-body modes (translations, rotations)", n, m, &modes),
    )?;
    // The solver's block ids, a shared unknown `u` (`u64::MAX - u` there) as `2 N + u`.
    let shared = 2 * x.len() as u64;
    let blocks = dofs.blocks().into_iter().map(|b| {
        if b >= shared {
            shared + (u64::MAX - b)
        } else {
            b
        }
    });
    let mut text = String::with_capacity(12 * n + 96);
    text.push_str("%%MatrixMarket matrix array integer general\n");
    let _ = writeln!(
        text,
        "% viscodem block of each unknown (block Jacobi), particles {}",
        x.len()
    );
    let _ = writeln!(text, "{n} 1");
    for b in blocks {
        let _ = writeln!(text, "{b}");
    }
    write(&dir.join("blocks.mtx"), &text)
}

/// The `n x m` column-major array as Matrix Market text.
fn array(what: &str, n: usize, m: usize, data: &[f64]) -> String {
    let mut text = String::with_capacity(25 * data.len() + 96);
    text.push_str("%%MatrixMarket matrix array real general\n");
    let _ = writeln!(text, "% viscodem {what}");
    let _ = writeln!(text, "{n} {m}");
    for v in data {
        let _ = writeln!(text, "{v:.16e}");
    }
    text
}

fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(io_at(path))
}

/// The rigid-body motions as unknowns, column-major `n x m` (module docs).
fn rigid_modes<S: Space>(dofs: &DofMap, x: &[S::Vector], n: usize) -> Vec<f64> {
    let d = dofs.dim;
    let rotations = if d == 3 { 3 } else { 1 };
    let m = d + rotations;
    let mut modes = vec![0.0; n * m];
    let centre = x.iter().fold(S::Vector::ZERO, |a, &p| a + p) * (1.0 / x.len().max(1) as f64);
    for (i, &xi) in x.iter().enumerate() {
        let r = xi - centre;
        let r = |k: usize| r.get(k);
        for p in 0..dofs.comps {
            let Dof::Free(u) = dofs.get(i, p) else {
                continue;
            };
            let u = u as usize;
            let w = 1.0 / f64::from(dofs.share[u].max(1));
            if p < d {
                modes[p * n + u] += w;
                // Rotation about axis a: v = e_a x r.
                for a in 0..rotations {
                    let axis = if d == 3 { a } else { 2 };
                    let v = match (axis, p) {
                        (0, 1) => -r(2),
                        (0, 2) => r(1),
                        (1, 0) => r(2),
                        (1, 2) => -r(0),
                        (2, 0) => -r(1),
                        (2, 1) => r(0),
                        _ => 0.0,
                    };
                    modes[(d + a) * n + u] += w * v;
                }
            } else {
                // A spin component: equal to the rotation's angular velocity.
                let a = p - d;
                modes[(d + a) * n + u] += w;
            }
        }
    }
    modes
}
