//! Scene files (feature `scene`): every scene in scenes/ parses and runs, the paper scene
//! reproduces the published rows, and every file in tests/scenes/invalid is refused
//! with the key it names and its line.
#![cfg(feature = "scene")]

use std::path::Path;
use viscodem::scenefile::SceneFile;
use viscodem::Error;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn text(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap()
}

/// Every scene in scenes/ parses, and describes what it computes.
#[test]
fn every_scene_parses_and_describes() {
    let mut n = 0;
    for entry in std::fs::read_dir(root().join("scenes")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let s = SceneFile::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let d = s.describe();
        assert!(d.iter().any(|l| l.starts_with("computes:")), "{d:?}");
        assert!(d.iter().any(|l| l.starts_with("effects:")), "{d:?}");
        n += 1;
    }
    assert!(n >= 3, "{n} scenes");
}

/// scenes/paper.toml runs the main job: its raw, corrected and exact rows are the
/// published ones (tests/data/uniaxial-2d.csv, the main example's output before the
/// redesign), byte for byte, under the provenance line.
#[test]
fn paper_scene_reproduces_the_published_rows() {
    let scene = text("scenes/paper.toml")
        .replace(
            r#"laws = ["raw", "corrected", "exact", "relaxed"]"#,
            r#"laws = ["raw", "corrected", "exact"]"#,
        )
        .replace("target/scene/paper", "target/scene-test/paper");
    let s = SceneFile::parse(&scene).unwrap();
    let out = s.run(root(), |_| {}).unwrap();
    assert_eq!(out.runs, 6);
    let published = text("tests/data/uniaxial-2d.csv");
    assert_eq!(out.csv.to_csv(), published);
    let written = std::fs::read_to_string("target/scene-test/paper.csv").unwrap();
    let (first, rest) = written.split_once('\n').unwrap();
    assert_eq!(
        first,
        format!(
            "# viscodem {}, scene fnv1a {:016x}",
            env!("CARGO_PKG_VERSION"),
            s.hash()
        )
    );
    assert_eq!(rest, published);
}

/// scenes/snow-creep.toml runs: one day in 96 steps of 15 min under 1 kPa, compacting.
#[test]
fn snow_creep_scene_runs() {
    let scene = text("scenes/snow-creep.toml").replace("target/scene/", "target/scene-test/");
    let out = SceneFile::parse(&scene)
        .unwrap()
        .run(root(), |_| {})
        .unwrap();
    assert_eq!(out.steps, 96);
    let csv = out.csv.to_csv();
    let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    let (time, strain, stress): (f64, f64, f64) = (
        last[1].parse().unwrap(),
        last[2].parse().unwrap(),
        last[4].parse().unwrap(),
    );
    assert!((time - 86_400.0).abs() < 1e-6);
    assert!(strain < -0.01 && strain > -0.1, "{strain}");
    assert!((stress + 1000.0).abs() < 1e-6, "{stress}");
}

/// A single 3D run with each solver of the implicit integrators (`solver`, `tolerance`,
/// `budget` in `[integrator]`): the same rows to the tolerance, the direct solver's
/// published behaviour unchanged.
#[test]
fn a_scene_chooses_the_linear_solver() {
    let scene = |solver: &str| {
        format!(
            "format = 1\ndimension = 3\n[specimen]\ngenerator = \"packing\"\nn = 300\nphi = 0.66\nstages = 10\nsweeps = 80\n[law]\nkind = \"corrected\"\neta = 1.0\n[[loading]]\nkind = \"uniaxial-stress\"\nstress = -1e-4\n[integrator]\nkind = \"inertia-free\"\nstrain_step = 2e-3\n{solver}[stop]\nsteps = 3\n"
        )
    };
    let eta = |solver: &str| {
        let out = SceneFile::parse(&scene(solver))
            .unwrap()
            .run(root(), |_| {})
            .unwrap();
        assert_eq!(out.steps, 3);
        let csv = out.csv.to_csv();
        let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
        last[5].parse::<f64>().unwrap()
    };
    let direct = eta("");
    for solver in [
        "solver = \"block-jacobi\"\ntolerance = 1e-10\n",
        "solver = \"multigrid\"\ntolerance = 1e-10\nbudget = 5000\n",
    ] {
        let e = eta(solver);
        assert!(
            (e / direct - 1.0).abs() < 1e-6,
            "{solver}: {e} against {direct}"
        );
    }
    assert_eq!(eta("solver = \"direct\"\n"), direct);
}

/// scenes/paper-3d.toml runs (shortened here: 300 spheres to 2 %; the whole scene is
/// `viscodem run scenes/paper-3d.toml`, about three minutes).
#[test]
fn paper_3d_scene_runs_shortened() {
    let scene = text("scenes/paper-3d.toml")
        .replace("n = 4000", "n = 300")
        .replace(
            "[experiment]\nkind = \"uniaxial\"",
            "[experiment]\nkind = \"uniaxial\"\nmax_strain = 0.02",
        )
        .replace(
            r#"laws = ["raw", "corrected", "exact", "relaxed"]"#,
            r#"laws = ["corrected"]"#,
        )
        // The relaxed law's interval: with no relaxed law it would be read and dropped,
        // which a scene refuses.
        .replace("every = 2 ", "# every = 2 ")
        .replace("target/scene/", "target/scene-test/");
    let out = SceneFile::parse(&scene)
        .unwrap()
        .run(root(), |_| {})
        .unwrap();
    assert_eq!(out.runs, 2);
    let csv = out.csv.to_csv();
    assert!(csv
        .starts_with("law,mode,strain,eta_meas,eta_affine,lateral_ratio,coordination,gamma,dim\n"));
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let affine: f64 = f[4].parse().unwrap();
        // eq. 9 in 3D: the affine response is eta within the estimate's error.
        assert!((affine - 1.0).abs() < 0.1, "{line}");
        assert_eq!(f[8], "3");
    }
}

/// Every file in tests/scenes/invalid (at least 25, of the five kinds its first line
/// names: unknown key, wrong type, missing value, out of range, inconsistent) is refused
/// with [`Error::Parse`] naming its key; where the key is written in the file, the error's
/// line is that key's line.
#[test]
fn invalid_scenes_are_refused_with_key_and_line() {
    let mut kinds = std::collections::BTreeMap::new();
    for entry in std::fs::read_dir(root().join("tests/scenes/invalid")).unwrap() {
        let path = entry.unwrap().path();
        let t = std::fs::read_to_string(&path).unwrap();
        let first = t.lines().next().unwrap();
        let spec = first.strip_prefix("# expect: ").unwrap();
        let (kind, key) = spec.split_once(": ").unwrap();
        let key = key.trim_matches('`');
        *kinds.entry(kind.to_string()).or_insert(0) += 1;
        let err = SceneFile::parse(&t).err();
        let Some(Error::Parse {
            kind: "scene",
            line,
            message,
        }) = err
        else {
            panic!("{}: {err:?}", path.display())
        };
        assert!(
            message.contains(&format!("`{key}`"))
                || message.contains(&format!(".{key}`"))
                || message.contains(&format!("`{key}.")),
            "{}: {message}",
            path.display()
        );
        // The table the message names (`table.key` or `loading[i].key`), then the key's
        // line within it.
        let named = message.split('`').nth(1).unwrap_or("");
        let table = named
            .rsplit_once('.')
            .map(|(t, _)| t.split('[').next().unwrap_or(t).to_string());
        let mut inside = table.is_none();
        let mut written = None;
        for (k, l) in t.lines().enumerate() {
            let l = l.trim();
            if l.starts_with('[') {
                let name = l.trim_matches(|c| c == '[' || c == ']');
                inside = table.as_deref() == Some(name);
                if l == format!("[{key}]") || l == format!("[[{key}]]") {
                    written.get_or_insert(k);
                }
                continue;
            }
            if inside && l.split('=').next().map(str::trim) == Some(key) {
                written.get_or_insert(k);
            }
        }
        if let Some(k) = written {
            if kind != "missing value" {
                assert_eq!(line, k + 1, "{}: {message}", path.display());
            }
        }
    }
    let total: usize = kinds.values().sum();
    assert!(total >= 25, "{total}");
    assert_eq!(kinds.len(), 5, "{kinds:?}");
}

/// A single run's CSV rows as numbers (the header left out).
fn numeric_rows(out: &viscodem::scenefile::SceneOutcome) -> Vec<Vec<f64>> {
    out.csv
        .to_csv()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect()
}

/// Runs `s` and interrupts it (as SIGINT does in the tool) once `step` steps are done.
fn interrupt_at(s: &SceneFile, step: u64) -> viscodem::scenefile::SceneOutcome {
    use std::sync::atomic::{AtomicBool, Ordering};
    let stop = AtomicBool::new(false);
    s.run_controlled(
        root(),
        |p| {
            if p.steps == step {
                stop.store(true, Ordering::SeqCst);
            }
        },
        Some(&stop),
    )
    .unwrap()
}

/// A single run interrupted at step 13 writes its checkpoint and its rows so far;
/// `SceneFile::resume` continues it, and the CSV it ends with is the uninterrupted run's,
/// byte for byte (the restart guarantee through the scene layer). A periodic checkpoint
/// (`checkpoint_every`) resumes the same way.
#[test]
fn interrupted_scene_resumes_bit_identically() {
    let dir = "target/scene-test/resume";
    let scene = format!(
        r#"format = 1
dimension = 2

[specimen]
generator = "packing"
n = 200
phi = 0.9
stages = 20
sweeps = 100

[law]
kind = "corrected"
eta = 1.0

[integrator]
kind = "inertia-free"
strain_step = 4e-3

[[loading]]
kind = "uniaxial-stress"
stress = -1e-4

[stop]
steps = 30

[output]
csv = "{dir}/run.csv"
checkpoint = "{dir}/run.ckpt"
every = 2
"#
    );
    let s = SceneFile::parse(&scene).unwrap();
    let whole = s.run(root(), |_| {}).unwrap();
    assert!(!whole.interrupted);
    let expected = std::fs::read_to_string(format!("{dir}/run.csv")).unwrap();
    let _ = std::fs::remove_file(format!("{dir}/run.ckpt"));

    let cut = interrupt_at(&s, 13);
    assert!(cut.interrupted);
    assert_eq!(cut.steps, 13);
    let partial = std::fs::read_to_string(format!("{dir}/run.csv")).unwrap();
    assert!(partial.lines().count() < expected.lines().count());
    let (_, resumed) = SceneFile::resume(format!("{dir}/run.ckpt"), |_| {}, None).unwrap();
    assert_eq!(resumed.steps, 30);
    assert_eq!(
        std::fs::read_to_string(format!("{dir}/run.csv")).unwrap(),
        expected
    );

    // Every 10 steps: stopped at step 21, the file is step 21's (an interrupt writes one);
    // resumed from it.
    let periodic = scene.replace("every = 2", "every = 2\ncheckpoint_every = 10");
    let s = SceneFile::parse(&periodic).unwrap();
    interrupt_at(&s, 21);
    let (_, r) = SceneFile::resume(format!("{dir}/run.ckpt"), |_| {}, None).unwrap();
    assert_eq!(r.steps, 30);
    // The rows; the provenance line carries this scene's own hash.
    let rows = |t: &str| t.split_once('\n').unwrap().1.to_string();
    assert_eq!(
        rows(&std::fs::read_to_string(format!("{dir}/run.csv")).unwrap()),
        rows(&expected)
    );
    // A simulation's checkpoint is not a scene run's.
    let bad = format!("{dir}/foreign.ckpt");
    std::fs::write(&bad, b"not a checkpoint").unwrap();
    assert!(matches!(
        SceneFile::resume(&bad, |_| {}, None),
        Err(Error::Checkpoint { .. })
    ));
}

/// scenes/periodic-calibration.toml runs: a periodic cell of 400 disks under uniaxial
/// stress with the relaxed calibration (weights, scale and tangential ratio) every 2
/// steps. On the steps that recalibrate, the step's measured response is eq. 8 with
/// `nu = 1/4`: `eta_meas = 16/15 eta` and lateral ratio 1/3, to 1e-6 (the calibration
/// converges to a relative residual of 1e-8 and the step follows the relaxed tensor it
/// calibrated; the CSV prints 10 and 6 significant digits); between them the response
/// drifts with the packing by under 1 %. The VTU series indexes the start, every 4th step
/// and the last.
#[test]
fn periodic_calibration_scene_runs() {
    let scene =
        text("scenes/periodic-calibration.toml").replace("target/scene/", "target/scene-test/");
    let out = SceneFile::parse(&scene)
        .unwrap()
        .run(root(), |_| {})
        .unwrap();
    let rows = numeric_rows(&out);
    assert!(rows.len() >= 10, "{}", rows.len());
    assert!(rows.last().unwrap()[2] >= 0.10);
    for r in &rows {
        let (step, stress, eta, lateral) = (r[0] as u64, r[4], r[5], r[7]);
        assert!((stress / 1e-4 - 1.0).abs() < 1e-9, "step {step}: {stress}");
        if step % 2 == 1 {
            // This step began at steps = step - 1, a multiple of `every`.
            assert!(
                (eta / (16.0 / 15.0) - 1.0).abs() < 1e-6,
                "step {step}: {eta}"
            );
            assert!((lateral - 1.0 / 3.0).abs() < 1e-6, "step {step}: {lateral}");
        } else {
            assert!(
                (eta / (16.0 / 15.0) - 1.0).abs() < 0.01,
                "step {step}: {eta}"
            );
            assert!((lateral - 1.0 / 3.0).abs() < 0.01, "step {step}: {lateral}");
        }
    }
    let pvd = std::fs::read_to_string(root().join("target/scene-test/cell.pvd")).unwrap();
    let snapshots = pvd.matches("<DataSet").count();
    let steps = rows.len();
    assert_eq!(
        snapshots,
        1 + steps / 4 + usize::from(!steps.is_multiple_of(4)),
        "{pvd}"
    );
    assert!(root().join("target/scene-test/cell_00001.vtu").exists());
    let svg =
        std::fs::read_to_string(root().join("target/scene-test/periodic-calibration.svg")).unwrap();
    assert!(
        svg.contains("eta_meas / eta (measured)") && svg.contains("<polyline"),
        "{svg}"
    );
}

/// A periodic cell's scene run (calibrated, with VTU snapshots) interrupted at step 5 and
/// resumed: its CSV and its whole VTU series (every snapshot and the .pvd index) are the
/// uninterrupted run's, byte for byte.
#[test]
fn periodic_cell_scene_resumes_with_its_vtu_series() {
    let scene = |dir: &str| {
        format!(
            r#"format = 1
dimension = 2

[specimen]
generator = "packing"
n = 150
phi = 0.88
seed = 4
stages = 20
sweeps = 100

[domain]
kind = "periodic-cell"

[control]
kind = "strain-rate"
rates = [0.0, 0.0, 2e-2]

[law]
kind = "corrected"
eta = 1.0

[calibration]
every = 3

[integrator]
kind = "inertia-free"
time_step = 1.0

[stop]
steps = 12

[output]
csv = "{dir}/run.csv"
checkpoint = "{dir}/run.ckpt"
vtu = "{dir}/snap"
vtu_every = 2
"#
        )
    };
    let files = |dir: &str| -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<_> = std::fs::read_dir(root().join(dir))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "vtu" || x == "pvd"))
            .map(|p| {
                (
                    p.file_name().unwrap().to_string_lossy().into_owned(),
                    std::fs::read(&p).unwrap(),
                )
            })
            .collect();
        v.sort();
        v
    };
    let (a, b) = ("target/scene-test/cell-whole", "target/scene-test/cell-cut");
    for d in [a, b] {
        let _ = std::fs::remove_dir_all(root().join(d));
    }
    SceneFile::parse(&scene(a))
        .unwrap()
        .run(root(), |_| {})
        .unwrap();
    let s = SceneFile::parse(&scene(b)).unwrap();
    let cut = interrupt_at(&s, 5);
    assert!(cut.interrupted);
    let (_, r) = SceneFile::resume(root().join(b).join("run.ckpt"), |_| {}, None).unwrap();
    assert_eq!(r.steps, 12);
    let rows = |d: &str| {
        let t = std::fs::read_to_string(root().join(d).join("run.csv")).unwrap();
        t.split_once('\n').unwrap().1.to_string()
    };
    assert_eq!(rows(a), rows(b));
    let (fa, fb) = (files(a), files(b));
    assert_eq!(
        fa.len(),
        1 + 6 + 1,
        "{:?}",
        fa.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    let names = |f: &[(String, Vec<u8>)]| f.iter().map(|x| x.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(&fa), names(&fb));
    for ((na, ca), (_, cb)) in fa.iter().zip(&fb) {
        // The .pvd index names its snapshots relative to its folder: equal bytes.
        assert!(ca == cb, "{na} differs");
    }
}

/// A periodic cell of spheres in a scene: uniaxial stress with the 3D relaxed calibration
/// every 2 steps. On a calibrating step the relaxed tensor is isotropic with the uniaxial
/// response `eta` (eq. 8 in 3D), so the step measures `eta_meas = eta` to the
/// calibration's tolerance (1e-6 on the anisotropy; checked to 1e-4). Normal dashpots
/// leave the relaxed lateral ratio to the network (near 0.3, above eq. 8's 1/4:
/// docs/theory.md, "Real snow"), checked to lie in (1/4, 0.4).
#[test]
fn sphere_cell_scene_runs() {
    let scene = r#"format = 1
dimension = 3

[specimen]
generator = "packing"
n = 200
phi = 0.66
seed = 3
stages = 10
sweeps = 60

[domain]
kind = "periodic-cell"

[control]
kind = "uniaxial-stress"
stress = -1e-4

[law]
kind = "corrected"
eta = 1.0

[calibration]
every = 2

[integrator]
kind = "inertia-free"
time_step = 10.0

[stop]
steps = 3
"#;
    let s = SceneFile::parse(scene).unwrap();
    assert!(s
        .describe()
        .iter()
        .any(|l| l.contains("relaxed calibration of the cell every 2 steps")));
    let out = s.run(root(), |_| {}).unwrap();
    let rows = numeric_rows(&out);
    assert_eq!(rows.len(), 3);
    for r in rows.iter().filter(|r| r[0] as u64 % 2 == 1) {
        assert!((r[5] - 1.0).abs() < 1e-4, "step {}: {}", r[0], r[5]);
        assert!(r[7] > 0.25 && r[7] < 0.4, "step {}: lateral {}", r[0], r[7]);
    }
}
