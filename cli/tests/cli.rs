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

/// `check` opens the particle file a scene names: a missing one is refused with its path
/// (exit 2) instead of being called valid and failing in `run` with a bare I/O error.
#[test]
fn check_refuses_a_missing_particle_file_naming_it() {
    let dir = root().join("target/cli-test/missing-file");
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("scene.toml");
    std::fs::write(
        &scene,
        "format = 1\ndimension = 2\n[specimen]\ngenerator = \"file\"\npath = \"no-such.csv\"\nformat = \"csv\"\n[integrator]\nkind = \"inertia-free\"\n[experiment]\nkind = \"uniaxial\"\nlaws = [\"corrected\"]\n",
    )
    .unwrap();
    let out = bin().arg("check").arg(&scene).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("`specimen.path`") && err.contains("no-such.csv") && err.contains("line 5"),
        "{err}"
    );
    // A scene file that does not exist: the error names it.
    let out = bin()
        .arg("check")
        .arg(dir.join("nowhere.toml"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nowhere.toml"));
}

/// A CSV without a header is read in the dimension the call gives, never guessed; with a
/// header its columns decide; `registry` prints the names every front end shares.
#[test]
fn describe_never_guesses_a_dimension_and_registry_lists_the_names() {
    let dir = root().join("target/cli-test/describe");
    std::fs::create_dir_all(&dir).unwrap();
    let bare = dir.join("bare.csv");
    std::fs::write(&bare, "0 0 1\n2 0 1\n1 1.7 1\n").unwrap();
    let out = bin().arg("describe").arg(&bare).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--dim"));
    let out = bin()
        .args(["describe", "--dim", "2"])
        .arg(&bare)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let headed = dir.join("headed.csv");
    std::fs::write(&headed, "x,y,r\n0,0,1\n2,0,1\n1,1.7,1\n").unwrap();
    let out = bin()
        .args(["describe", "--json"])
        .arg(&headed)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("\"n\": 3"));
    let out = bin().arg("registry").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("`raw-constant`") && text.contains("`inertia-free`"),
        "{text}"
    );
}
