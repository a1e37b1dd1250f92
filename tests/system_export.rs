//! The damping system of one inertia-free solve written as Matrix Market files
//! (`InertiaFree::with_system_export`, `viscodem::damping::market`): the files hold the
//! very system the crate solves (its entry count, its right-hand side, symmetric lower
//! triangle) and rigid modes that the matrix annihilates where the loading leaves them
//! free; bad arguments and unwritable folders are typed errors.

use std::path::{Path, PathBuf};
use viscodem::contact::{ContactRule, Raw};
use viscodem::integrate::{InertiaFree, StepControl};
use viscodem::loading::{Transmission, UniaxialStress};
use viscodem::scene::paper_specimen;
use viscodem::{Error, Simulation};

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A paper-specimen run in tension whose solve `solve` is written to `dir`; the
/// simulation after `steps` steps.
fn run(dir: &Path, solve: u64, steps: usize) -> viscodem::Result<Simulation<viscodem::Particles>> {
    let spec = paper_specimen()?;
    let integ = InertiaFree::new(StepControl::Strain(1e-3))?
        .with_system_export(dir.to_path_buf(), solve)?;
    let mut sim = Simulation::builder(spec.particles)
        .rule(ContactRule::default())
        .contacts(spec.bonds)
        .law(Raw::matching_eq9(1.0)?)
        .integrator(integ)
        .loading(UniaxialStress::new(1e-4, Transmission::Platens)?)
        .build()?;
    for _ in 0..steps {
        sim.step()?;
    }
    Ok(sim)
}

/// The data lines of a Matrix Market file, after its header and comments.
fn body(path: &Path) -> (String, Vec<String>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    let data = lines
        .filter(|l| !l.starts_with('%'))
        .map(str::to_string)
        .collect();
    (header, data)
}

#[test]
fn the_written_system_is_the_one_solved_and_annihilates_free_rigid_motions() {
    let dir = scratch("export-paper");
    let sim = run(&dir, 2, 3).unwrap();
    let stats = sim.solver_stats().unwrap();
    let (h, lines) = body(&dir.join("system.mtx"));
    assert_eq!(h, "%%MatrixMarket matrix coordinate real symmetric");
    let dims: Vec<usize> = lines[0].split(' ').map(|v| v.parse().unwrap()).collect();
    let n = stats.unknowns;
    assert_eq!(dims, vec![n, n, stats.nonzeros]);
    let entries: Vec<(usize, usize, f64)> = lines[1..]
        .iter()
        .map(|l| {
            let f: Vec<&str> = l.split(' ').collect();
            (
                f[0].parse().unwrap(),
                f[1].parse().unwrap(),
                f[2].parse().unwrap(),
            )
        })
        .collect();
    assert_eq!(entries.len(), stats.nonzeros);
    // The lower triangle, 1-based, a positive diagonal.
    assert!(entries.iter().all(|&(r, c, _)| r >= c && c >= 1 && r <= n));
    assert!(entries.iter().filter(|e| e.0 == e.1).all(|e| e.2 > 0.0));
    let (h, rhs) = body(&dir.join("rhs.mtx"));
    assert_eq!(h, "%%MatrixMarket matrix array real general");
    assert_eq!(rhs[0], format!("{n} 1"));
    assert_eq!(rhs.len(), n + 1);
    let b: Vec<f64> = rhs[1..].iter().map(|v| v.parse().unwrap()).collect();
    assert!(b.iter().all(|v| v.is_finite()) && b.iter().any(|&v| v != 0.0));
    let (_, modes) = body(&dir.join("modes.mtx"));
    assert_eq!(
        modes[0],
        format!("{n} 3"),
        "2D: two translations and one rotation"
    );
    let m: Vec<f64> = modes[1..].iter().map(|v| v.parse().unwrap()).collect();
    // C t for the two translations: the platens are free laterally and one rigid axial
    // motion each, so both translations are rigid motions of the whole system.
    let product = |col: usize| {
        let mut y = vec![0.0; n];
        for &(r, c, v) in &entries {
            let (r, c) = (r - 1, c - 1);
            y[r] += v * m[col * n + c];
            if r != c {
                y[c] += v * m[col * n + r];
            }
        }
        y
    };
    let diag_max = entries
        .iter()
        .filter(|e| e.0 == e.1)
        .map(|e| e.2)
        .fold(0.0, f64::max);
    // The inertia-free step's regularisation scales the written diagonal by `1 + eps`
    // (eps = 1e-9 by default): what is left of `C t` is `eps / (1 + eps) D_r t_r`, and the
    // rest is the round-off of a sum of a few dashpot blocks per row.
    let eps = 1e-9;
    let mut diag = vec![0.0; n];
    for e in entries.iter().filter(|e| e.0 == e.1) {
        diag[e.0 - 1] = e.2;
    }
    for col in 0..2 {
        let y = product(col);
        let worst = (0..n)
            .map(|r| (y[r] - eps / (1.0 + eps) * diag[r] * m[col * n + r]).abs())
            .fold(0.0f64, f64::max);
        assert!(worst <= 1e-12 * diag_max, "translation {col}: {worst:e}");
    }
    let (_, blocks) = body(&dir.join("blocks.mtx"));
    assert_eq!(blocks.len(), n + 1);
}

#[test]
fn a_solve_that_never_comes_writes_nothing_and_bad_arguments_are_typed() {
    let dir = scratch("export-never");
    run(&dir, 10, 2).unwrap();
    assert!(!dir.exists());
    assert!(matches!(
        InertiaFree::new(StepControl::Strain(1e-3))
            .unwrap()
            .with_system_export("x", 0),
        Err(Error::InvalidCount { .. })
    ));
    // A folder that cannot be made (a file stands there): the step fails with an I/O
    // error naming the path, and the simulation stays where it was.
    let file = scratch("export-blocked");
    std::fs::write(&file, b"not a folder").unwrap();
    let e = run(&file, 1, 1).err().unwrap();
    assert!(
        matches!(&e, Error::Io(m) if m.contains("export-blocked")),
        "{e}"
    );
}
