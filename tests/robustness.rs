//! Nothing lost, nothing contradictory: a failed step leaves the simulation as it was, a
//! checkpoint whose checksum holds but whose state does not is refused, a failed
//! checkpoint write leaves no temporary file, and two loadings that set one group's motion
//! are refused when the simulation is built.

use viscodem::contact::Corrected;
use viscodem::integrate::{Explicit, InertiaFree, Integrator, StepControl, StepInfo, StepSystem};
use viscodem::loading::{GroupVelocity, StrainRate, Transmission, UniaxialStress};
use viscodem::scene::paper_specimen;
use viscodem::{Error, Group, ParticleStorage, Particles, Simulation};

type Sim = Simulation<Particles>;

fn paper(integrator: Explicit) -> Sim {
    let spec = paper_specimen().unwrap();
    Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .law(Corrected::new(1.0).unwrap())
        .integrator(integrator)
        .loading(UniaxialStress::new(1e-4, Transmission::Platens).unwrap())
        .build()
        .unwrap()
}

fn bits(v: &[glam::DVec2]) -> Vec<(u64, u64)> {
    v.iter().map(|p| (p.x.to_bits(), p.y.to_bits())).collect()
}

/// A user integrator that runs the explicit step, then, at step `fail_at`, spoils the
/// state it has written: a NaN position (the step returns `Ok`), or half-written
/// positions and an error of its own.
struct Faulty {
    inner: Explicit,
    steps: usize,
    fail_at: usize,
    returns_error: bool,
}

impl Integrator for Faulty {
    fn name(&self) -> &'static str {
        "faulty"
    }
    fn step(&mut self, sys: StepSystem<'_>) -> viscodem::Result<StepInfo> {
        self.steps += 1;
        let n = sys.x.len();
        if self.steps != self.fail_at {
            return self.inner.step(sys);
        }
        let x = sys.x;
        if self.returns_error {
            for p in x.iter_mut().take(n / 2) {
                p.x += 1e-3;
            }
            Err(Error::NotConverged {
                what: "a user integrator",
                tolerance: 1e-9,
                iterations: 1,
            })
        } else {
            x[7].y = f64::NAN;
            Ok(StepInfo::default())
        }
    }
}

/// A step that returns an error leaves positions, velocities, time and step count exactly
/// as they were before it (whether the integrator returned an error after writing half
/// its positions or the simulation found a non-finite value it wrote), and the run goes
/// on from there.
#[test]
fn a_failed_step_leaves_the_simulation_as_it_was() {
    for returns_error in [false, true] {
        let spec = paper_specimen().unwrap();
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .law(Corrected::new(1.0).unwrap())
            .integrator(Faulty {
                inner: Explicit::adaptive(0.5, f64::INFINITY).unwrap(),
                steps: 0,
                fail_at: 4,
                returns_error,
            })
            .loading(UniaxialStress::new(1e-4, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        for _ in 0..3 {
            sim.step().unwrap();
        }
        let state = |sim: &Sim| {
            (
                bits(sim.particles().positions()),
                bits(sim.particles().velocities()),
                sim.time().to_bits(),
                sim.counters().steps,
            )
        };
        let before = state(&sim);
        let e = sim.step().unwrap_err();
        if returns_error {
            assert!(matches!(e, Error::NotConverged { .. }), "{e}");
        } else {
            assert!(
                matches!(
                    e,
                    Error::NonFiniteState {
                        what: "position",
                        index: 7,
                        step: 4
                    }
                ),
                "{e}"
            );
        }
        assert_eq!(state(&sim), before, "the failed step changed the state");
        // The caller goes on: the next step (the integrator's fifth) is an ordinary one.
        sim.step().unwrap();
        assert_eq!(sim.counters().steps, 4);
    }
}

/// FNV-1a 64 (the restart file's checksum, docs of `viscodem::checkpoint`).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// `bytes` with the first occurrence of `from` replaced by `to` and the checksum redone.
fn forge(bytes: &[u8], from: f64, to: f64) -> Vec<u8> {
    let head = b"VISCODEM-CHECKPOINT".len() + 4 + 8;
    let mut out = bytes.to_vec();
    let payload_end = out.len() - 8;
    let pat = from.to_le_bytes();
    let at = out[head..payload_end]
        .windows(8)
        .position(|w| w == pat)
        .expect("the value is in the payload")
        + head;
    out[at..at + 8].copy_from_slice(&to.to_le_bytes());
    let sum = fnv1a(&out[head..payload_end]);
    out[payload_end..].copy_from_slice(&sum.to_le_bytes());
    out
}

#[test]
fn restore_refuses_a_valid_checksum_over_an_invalid_state() {
    let mut sim = paper(Explicit::adaptive(0.5, f64::INFINITY).unwrap());
    for _ in 0..3 {
        sim.step().unwrap();
    }
    let bytes = sim.checkpoint_bytes().unwrap();
    // Untouched, it restores.
    let mut other = paper(Explicit::adaptive(0.5, f64::INFINITY).unwrap());
    other.restore_bytes(&bytes).unwrap();
    let x0 = sim.particles().positions()[17].x;
    // A velocity that is not 0 (whose bits stand in many places).
    let v0 = sim
        .particles()
        .velocities()
        .iter()
        .map(|v| v.y)
        .fold(0.0, |a: f64, b| if b.abs() > a.abs() { b } else { a });
    assert!(v0 != 0.0);
    let t = sim.time();
    let h0 = sim.initial_height();
    for (what, from, to) in [
        ("position", x0, f64::NAN),
        ("position", x0, f64::INFINITY),
        ("velocity", v0, f64::NAN),
        ("time", t, f64::INFINITY),
        ("time", t, -1.0),
        ("height", h0, -h0),
        ("height", h0, f64::NAN),
    ] {
        let forged = forge(&bytes, from, to);
        let mut other = paper(Explicit::adaptive(0.5, f64::INFINITY).unwrap());
        let before = bits(other.particles().positions());
        let e = match other.restore_bytes(&forged) {
            Err(e) => e,
            Ok(()) => panic!("{what} {from} -> {to}: restored"),
        };
        assert!(
            matches!(&e, Error::Checkpoint { what: w } if w.contains(what)),
            "{what} {to}: {e}"
        );
        // Refused whole: the simulation is as it was.
        assert_eq!(bits(other.particles().positions()), before);
    }
}

#[test]
fn a_failed_checkpoint_write_leaves_no_temporary_file() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/robustness-ckpt");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("taken.ckpt")).unwrap();
    let mut sim = paper(Explicit::adaptive(0.5, f64::INFINITY).unwrap());
    // The target is a directory: the rename over it fails after the temporary is written.
    let e = sim.checkpoint(dir.join("taken.ckpt")).unwrap_err();
    assert!(
        matches!(&e, Error::Io(m) if m.contains("taken.ckpt")),
        "{e}"
    );
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(left, vec!["taken.ckpt".to_string()], "{left:?}");
    // A missing file to restore from names its path.
    let e = sim.restore(dir.join("absent.ckpt")).unwrap_err();
    assert!(
        matches!(&e, Error::Io(m) if m.contains("absent.ckpt")),
        "{e}"
    );
}

#[test]
fn two_loadings_moving_one_group_are_refused() {
    let spec = paper_specimen().unwrap();
    let build = |a: Box<dyn viscodem::loading::Loading>, b: Box<dyn viscodem::loading::Loading>| {
        Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .law(Corrected::new(1.0).unwrap())
            .integrator(InertiaFree::new(StepControl::Strain(1e-3)).unwrap())
            .loading_boxed(a)
            .loading_boxed(b)
            .build()
    };
    let stress = || Box::new(UniaxialStress::new(1e-4, Transmission::Platens).unwrap());
    let e = build(stress(), Box::new(StrainRate::new(1e-3).unwrap())).unwrap_err();
    assert!(
        matches!(
            e,
            Error::ConflictingLoadings {
                group: "top",
                first: "uniaxial stress",
                ..
            }
        ),
        "{e}"
    );
    let wall = |g| Box::new(GroupVelocity::new(g, glam::DVec2::new(0.0, -1e-3)).unwrap());
    assert!(matches!(
        build(stress(), wall(Group::Bottom)),
        Err(Error::ConflictingLoadings {
            group: "bottom",
            ..
        })
    ));
    // Different groups, or row forces (which move no group), are fine.
    build(wall(Group::Top), wall(Group::Bottom)).unwrap();
    build(
        Box::new(UniaxialStress::new(1e-4, Transmission::RowForces).unwrap()),
        wall(Group::Free),
    )
    .unwrap();
}
