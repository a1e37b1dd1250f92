//! One vocabulary for every front end (feature `scene`): a name means one law everywhere,
//! nothing a scene gives is accepted and ignored, `check` opens the files a scene names,
//! and a specimen that cannot fit in memory is refused before anything is allocated.
#![cfg(feature = "scene")]

use std::path::{Path, PathBuf};
use viscodem::experiment::{IntegratorChoice, LawChoice};
use viscodem::registry::{self, Args, Value};
use viscodem::scenefile::SceneFile;
use viscodem::Error;

/// A fresh folder under target/ for this test's files.
fn dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("target/front-ends")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A single run on a particle file `path` of `format` (relative to the scene's folder).
fn file_scene(path: &str, format: &str) -> String {
    format!(
        r#"format = 1
dimension = 2

[specimen]
generator = "file"
path = "{path}"
format = "{format}"

[law]
kind = "corrected"
eta = 1.0

[integrator]
kind = "inertia-free"

[[loading]]
kind = "uniaxial-stress"
stress = -1e-4

[stop]
steps = 2
"#
    )
}

/// The message of a scene error at `key`, which must name the key.
fn refused_at(e: Error, key: &str) -> String {
    match e {
        Error::Parse {
            kind: "scene",
            message,
            ..
        } if message.contains(&format!(".{key}`")) => message,
        other => panic!("expected a scene error at `{key}`, got {other:?}"),
    }
}

#[test]
fn check_opens_the_particle_file_and_names_its_path() {
    let d = dir("files");
    let scene = d.join("scene.toml");
    let write_scene = |path: &str, format: &str| {
        std::fs::write(&scene, file_scene(path, format)).unwrap();
    };
    // A file that does not exist: refused by `read` (what `check` runs), naming the path.
    write_scene("missing.csv", "csv");
    let m = refused_at(SceneFile::read(&scene).unwrap_err(), "path");
    assert!(
        m.contains("missing.csv") && m.contains("cannot be read"),
        "{m}"
    );
    // A directory.
    std::fs::create_dir_all(d.join("folder.csv")).unwrap();
    write_scene("folder.csv", "csv");
    let m = refused_at(SceneFile::read(&scene).unwrap_err(), "path");
    assert!(m.contains("folder.csv") && m.contains("directory"), "{m}");
    // An unreadable file (not text).
    std::fs::write(d.join("binary.csv"), [0xff, 0xfe, 0x00, 0x80]).unwrap();
    write_scene("binary.csv", "csv");
    let m = refused_at(SceneFile::read(&scene).unwrap_err(), "path");
    assert!(m.contains("binary.csv"), "{m}");
    // A CSV with a header but no rows.
    std::fs::write(d.join("empty.csv"), "x,y,r\n").unwrap();
    write_scene("empty.csv", "csv");
    let m = refused_at(SceneFile::read(&scene).unwrap_err(), "path");
    assert!(m.contains("empty.csv"), "{m}");
    // A LAMMPS file whose atom count disagrees with its body.
    std::fs::write(
        d.join("short.data"),
        "LAMMPS data\n\n3 atoms\n1 atom types\n\n0 10 xlo xhi\n0 10 ylo yhi\n-1 1 zlo zhi\n\nAtoms # sphere\n\n1 1 1.0 917 1.0 1.0 0.0\n2 1 1.0 917 3.0 1.0 0.0\n",
    )
    .unwrap();
    write_scene("short.data", "lammps");
    let m = refused_at(SceneFile::read(&scene).unwrap_err(), "path");
    assert!(m.contains("short.data"), "{m}");
    // A readable file passes, and the run reads the same file.
    std::fs::write(d.join("two.csv"), "x,y,r\n0.0,0.0,1.0\n2.0,0.0,1.0\n").unwrap();
    write_scene("two.csv", "csv");
    SceneFile::read(&scene).unwrap();
}

#[test]
fn a_packing_that_cannot_fit_is_refused_by_check() {
    let text = |n: &str| {
        format!(
            "format = 1\ndimension = 3\n[specimen]\ngenerator = \"packing\"\nn = {n}\nphi = 0.64\n[integrator]\nkind = \"inertia-free\"\n[experiment]\nkind = \"uniaxial\"\nlaws = [\"corrected\"]\n"
        )
    };
    let e = SceneFile::parse(&text("1_000_000_000_000")).unwrap_err();
    let m = refused_at(e, "n");
    assert!(m.contains("needs at least 768000000000000 bytes"), "{m}");
    // The generator refuses it too, before allocating, with the typed error.
    let p = viscodem::scene::PackingParams {
        n: 1_000_000_000_000,
        ..Default::default()
    };
    assert!(matches!(
        viscodem::scene::sphere_packing(&p),
        Err(Error::MemoryLimit {
            count: 1_000_000_000_000,
            ..
        })
    ));
    assert!(matches!(
        viscodem::scene::periodic_packing(&p),
        Err(Error::MemoryLimit { .. })
    ));
    // Lattices whose count overflows or cannot fit: typed errors, no capacity panic.
    assert!(matches!(
        viscodem::scene::hex_lattice(usize::MAX, 4, 0.5, 1.0, 1.0, 0.0, 1),
        Err(Error::InvalidCount { .. })
    ));
    assert!(matches!(
        viscodem::scene::fcc_lattice(100_000, 100_000, 100_000, 0.5, 0.98, 1.0, 0.0, 1),
        Err(Error::MemoryLimit { .. })
    ));
    assert!(matches!(
        viscodem::scene::periodic_hex_lattice(usize::MAX / 2, 4, 0.5, 1.0, 1.0),
        Err(Error::InvalidCount { .. } | Error::MemoryLimit { .. })
    ));
}

#[test]
fn check_prints_the_step_control_and_every_default_it_filled_in() {
    let series = "format = 1\ndimension = 2\n[specimen]\ngenerator = \"paper\"\n[integrator]\nkind = \"inertia-free\"\n[experiment]\nkind = \"uniaxial\"\nlaws = [\"raw\", \"relaxed\"]\n";
    let d = SceneFile::parse(series).unwrap().describe();
    let has = |s: &str| d.iter().any(|l| l.contains(s));
    assert!(
        has("integrator: inertia-free (strain_step = 0.001 (default))"),
        "{d:?}"
    );
    assert!(has("step control: platen strain 0.001 per step"), "{d:?}");
    assert!(
        has("law: relaxed (layer = 1 (default), every = 10 (default))"),
        "{d:?}"
    );
    assert!(has("eta = 1 (default) Pa s"), "{d:?}");
    // The issue's case: a time step given to a series' inertia-free step was read and
    // dropped (the run used a strain step of 1e-3); now it is refused at its line.
    let e = SceneFile::parse(&series.replace(
        "kind = \"inertia-free\"\n",
        "kind = \"inertia-free\"\ntime_step = 1e-3\n",
    ))
    .unwrap_err();
    let m = refused_at(e, "time_step");
    assert!(m.contains("strain"), "{m}");
    // A single run by time: the step control says so.
    let single = file_scene("x.csv", "csv")
        .replace(
            "generator = \"file\"\npath = \"x.csv\"\nformat = \"csv\"",
            "generator = \"packing\"\nn = 100\nphi = 0.9",
        )
        .replace(
            "kind = \"inertia-free\"\n",
            "kind = \"inertia-free\"\ntime_step = 0.5\n",
        );
    let d = SceneFile::parse(&single).unwrap().describe();
    assert!(
        d.iter().any(|l| l == "step control: time step 0.5 s"),
        "{d:?}"
    );
    assert!(
        d.iter()
            .any(|l| l == "loading: uniaxial-stress (stress = -0.0001)"),
        "{d:?}"
    );
    assert!(d.iter().any(|l| l == "law: corrected (eta = 1)"), "{d:?}");
}

/// The scene, the library and the registry give a name the same meaning and defaults.
#[test]
fn a_name_means_one_thing_in_every_front_end() {
    for (name, choice) in [
        ("raw", LawChoice::Raw),
        ("corrected", LawChoice::Corrected),
        ("exact", LawChoice::Exact),
        (
            "relaxed",
            LawChoice::Relaxed {
                layer: 1.0,
                every: 10,
            },
        ),
    ] {
        let mut a = Args::new();
        assert_eq!(registry::law_choice(name, &mut a, 2).unwrap(), choice);
        assert_eq!(choice.name(), name);
    }
    let mut a = Args::new();
    assert_eq!(
        registry::integrator_choice("inertia-free", &mut a, 2).unwrap(),
        IntegratorChoice::InertiaFree(1e-3)
    );
    assert_eq!(IntegratorChoice::InertiaFree(1e-3).name(), "inertia-free");
    // Every registry name is documented in docs/scene-format.md, generated from the
    // registry: the file holds the registry's own text.
    let doc =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/scene-format.md"))
            .unwrap();
    assert!(
        doc.contains(&registry::markdown()),
        "docs/scene-format.md is out of step with the registry: paste `viscodem registry` into it"
    );
    // Keys given twice in TOML are the TOML reader's error, with the line.
    let twice = "format = 1\ndimension = 2\n[specimen]\ngenerator = \"paper\"\n[integrator]\nkind = \"explicit\"\nfraction = 0.5\nfraction = 0.4\n[experiment]\nkind = \"uniaxial\"\nlaws = [\"raw\"]\n";
    assert!(matches!(
        SceneFile::parse(twice),
        Err(Error::Parse { line: 8, .. })
    ));
    let mut a = Args::new();
    a.set("eta", Value::Number(1.0)).unwrap();
    assert!(matches!(
        a.set("eta", Value::Number(1.0)),
        Err(Error::Argument { .. })
    ));
}
