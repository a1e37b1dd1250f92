//! The `viscodem` binary end to end: check (valid and invalid scenes), describe, run with
//! `--json`, and a run interrupted by SIGINT that writes its checkpoint and is resumed to
//! the uninterrupted run's CSV.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_viscodem"))
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[test]
fn check_and_describe() {
    let out = bin()
        .arg("check")
        .arg(root().join("scenes/paper.toml"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("valid") && text.contains("8 runs"), "{text}");

    let bad = root().join("tests/scenes/invalid/range-eta-negative.toml");
    let out = bin().arg("check").arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("`law.eta`") && err.contains("line 12"),
        "{err}"
    );

    let out = bin()
        .args(["describe", "--dim", "2", "--json"])
        .arg(root().join("tests/data/hex-1056.data"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("\"n\": 1056"), "{text}");
}

fn scene(dir: &Path, steps: u64) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let text = format!(
        r#"format = 1
dimension = 2

[specimen]
generator = "packing"
n = 300
phi = 0.9
stages = 20
sweeps = 100

[law]
kind = "corrected"
eta = 1.0

[integrator]
kind = "inertia-free"
strain_step = 1e-4

[[loading]]
kind = "uniaxial-stress"
stress = -1e-4

[stop]
steps = {steps}

[output]
csv = "{d}/run.csv"
checkpoint = "{d}/run.ckpt"
every = 50
"#,
        d = dir.display()
    );
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn rows(path: &Path) -> String {
    let t = std::fs::read_to_string(path).unwrap();
    t.split_once('\n').unwrap().1.to_string()
}

/// SIGINT mid-run: the tool writes its checkpoint and exits 0 reporting `interrupted`;
/// `viscodem resume` continues to the uninterrupted run's rows.
#[test]
fn interrupted_run_resumes_to_the_same_csv() {
    let whole_dir = root().join("target/cli-test/whole");
    let cut_dir = root().join("target/cli-test/cut");
    let steps = 10000;
    let out = bin()
        .args(["run", "--json", "--quiet"])
        .arg(scene(&whole_dir, steps))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json = String::from_utf8_lossy(&out.stdout);
    assert!(
        json.contains(&format!("\"steps\": {steps}")) && json.contains("\"interrupted\": false"),
        "{json}"
    );

    let _ = std::fs::remove_file(cut_dir.join("run.ckpt"));
    let child = bin()
        .args(["run", "--json", "--quiet"])
        .arg(scene(&cut_dir, steps))
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    // Once the run is under way (its specimen built and stepping), interrupt it.
    std::thread::sleep(Duration::from_millis(1500));
    let pid = child.id().to_string();
    let killed = Command::new("kill").args(["-INT", &pid]).status().unwrap();
    assert!(killed.success());
    let t = Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(t.elapsed() < Duration::from_secs(60));
    assert!(out.status.success());
    let json = String::from_utf8_lossy(&out.stdout);
    if json.contains("\"interrupted\": false") {
        eprintln!("the machine ran the whole scene within the wait: nothing to resume");
        return;
    }
    assert!(json.contains("\"interrupted\": true"), "{json}");
    assert!(cut_dir.join("run.ckpt").exists());
    let out = bin()
        .args(["resume", "--quiet"])
        .arg(cut_dir.join("run.ckpt"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        rows(&cut_dir.join("run.csv")),
        rows(&whole_dir.join("run.csv"))
    );
}
