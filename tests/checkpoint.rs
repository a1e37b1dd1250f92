//! Restart files (`viscodem::checkpoint`): a run stopped at step k and continued from its
//! checkpoint is bit-identical to the uninterrupted run, for every integrator, bounded
//! and periodic-along-x domains, 1 and 2 threads, with the checkpoint taken while
//! contacts form, with a reused factor, with the iterative solver's warm start and after
//! particles have wrapped through the seam; bad files are refused with what is wrong.

use glam::DVec2;
use viscodem::contact::{ContactRule, Corrected, Exact, Raw, Tangential};
use viscodem::experiment::LawChoice;
use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, Integrator, StepControl};
use viscodem::loading::{GroupVelocity, Transmission, UniaxialStress};
use viscodem::scene::{shear_layer, PackingParams};
use viscodem::space::{LinearMap, Space, Vector};
use viscodem::{Domain, Error, Group, ParticleStorage, Particles, Simulation};

type Sim = Simulation<Particles>;

/// Implicit steps before and after the checkpoint (contacts form in between:
/// `contacts_form_across_the_checkpoint`).
const IMPLICIT: (usize, usize) = (8, 4);

/// Platen strain per inertia-free step.
const STRAIN_STEP: f64 = 5e-3;

/// Positions, velocities, contact pairs, coefficients (bits), time (bits), steps, and a
/// periodic cell's matrix and fractional coordinates (bits).
type State = (
    Vec<u64>,
    Vec<u64>,
    Vec<(u32, u32)>,
    Vec<u64>,
    u64,
    u64,
    Vec<u64>,
);

/// An integrator factory, by name.
type Factory = (&'static str, Box<dyn Fn() -> Box<dyn Integrator>>);

/// Vector components by their bits.
fn bits<V: Vector>(v: &[V]) -> Vec<u64> {
    v.iter()
        .flat_map(|p| (0..V::DIM).map(|k| p.get(k).to_bits()))
        .collect()
}

/// Everything a step can change, by bits.
fn state<S: Space>(sim: &Simulation<Particles<S>, S>) -> State {
    let c = sim.contacts();
    let mut cell = sim.fractional().map(bits).unwrap_or_default();
    if let Some(f) = sim.deformation() {
        cell.extend((0..S::DIM * S::DIM).map(|k| f.entry(k / S::DIM, k % S::DIM).to_bits()));
    }
    (
        bits(sim.particles().positions()),
        bits(sim.particles().velocities()),
        c.first()
            .iter()
            .copied()
            .zip(c.second().iter().copied())
            .collect(),
        c.eta_hat().iter().map(|v| v.to_bits()).collect(),
        sim.time().to_bits(),
        sim.counters().steps,
        cell,
    )
}

/// Runs `build` for `k + m` steps uninterrupted, and for `k` steps, a checkpoint, a fresh
/// build restored from it and `m` more: the two end states must be identical bits, and so
/// must the observations.
fn restart_is_exact<S: Space>(
    name: &str,
    build: &dyn Fn() -> Simulation<Particles<S>, S>,
    k: usize,
    m: usize,
) {
    let mut whole = build();
    for _ in 0..k + m {
        whole.step().unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    let mut first = build();
    for _ in 0..k {
        first.step().unwrap();
    }
    let bytes = first
        .checkpoint_bytes()
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    // The run that took the checkpoint goes on unchanged, too.
    let mut resumed = build();
    resumed
        .restore_bytes(&bytes)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    assert!(
        state(&resumed) == state(&first),
        "{name}: the restored state differs from the saved one"
    );
    // The observation right after a restore is that of the run it was taken from
    // (the power balance of the last step included). Observed on copies: observing
    // evaluates the law, which the relaxed law counts towards its next calibration.
    let mut witness = build();
    for _ in 0..k {
        witness.step().unwrap();
    }
    let mut probe = build();
    probe.restore_bytes(&bytes).unwrap();
    let (o1, o2) = (witness.observe().unwrap(), probe.observe().unwrap());
    assert_eq!(
        (
            o1.eta_meas.to_bits(),
            o1.external_power.to_bits(),
            o1.dissipation.to_bits()
        ),
        (
            o2.eta_meas.to_bits(),
            o2.external_power.to_bits(),
            o2.dissipation.to_bits()
        ),
        "{name}: the observation right after the restore"
    );
    for _ in 0..m {
        first.step().unwrap();
        resumed.step().unwrap();
    }
    let (a, b, c) = (state(&whole), state(&resumed), state(&first));
    assert!(
        a == b,
        "{name}: the resumed run differs from the uninterrupted one"
    );
    assert!(a == c, "{name}: taking a checkpoint changed the run");
    let (oa, ob) = (whole.observe().unwrap(), resumed.observe().unwrap());
    assert_eq!(oa.eta_meas.to_bits(), ob.eta_meas.to_bits(), "{name}");
    assert_eq!(whole.counters(), resumed.counters(), "{name}");
    if let (Some(x), Some(y)) = (whole.last_cell_step(), resumed.last_cell_step()) {
        let b = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(b(x.stress.as_ref()), b(y.stress.as_ref()), "{name}");
    }
}

/// A 300-disk specimen (the paper's recipe) in compression with new contacts forming on
/// touch: the checkpoint is taken in the middle of the contact formation.
fn paper(integ: &dyn Fn() -> Box<dyn Integrator>, threads: usize, law: &str) -> Sim {
    static SPEC: std::sync::OnceLock<viscodem::scene::Specimen> = std::sync::OnceLock::new();
    let spec = SPEC.get_or_init(|| {
        viscodem::scene::disordered_packing(&PackingParams {
            n: 300,
            stages: 20,
            sweeps: 150,
            ..PackingParams::default()
        })
        .unwrap()
    });
    let b = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .rule(ContactRule::default())
        .threads(threads)
        .integrator_boxed(integ())
        .loading(UniaxialStress::new(-1e-3, Transmission::Platens).unwrap());
    match law {
        "raw" => b.law(Raw::matching_eq9(1.0).unwrap()),
        "exact" => b.law(Exact::new(1.0).unwrap()),
        "tangential" => b.law(Tangential::new(Corrected::new(1.0).unwrap(), 0.3).unwrap()),
        "relaxed" => b.law_boxed(
            LawChoice::Relaxed {
                layer: 1.0,
                every: 3,
            }
            .build(1.0)
            .unwrap(),
        ),
        "relaxed-tangential" => b.law_boxed(
            LawChoice::RelaxedTangential {
                layer: 1.0,
                every: 3,
                beta0: 0.2,
            }
            .build(1.0)
            .unwrap(),
        ),
        _ => b.law(Corrected::new(1.0).unwrap()),
    }
    .build()
    .unwrap()
}

#[test]
fn restart_is_bit_identical_for_every_integrator_and_thread_count() {
    let integrators: Vec<Factory> = vec![
        (
            "explicit",
            Box::new(|| Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap())),
        ),
        (
            "backward Euler",
            Box::new(|| Box::new(BackwardEuler::new(20.0).unwrap())),
        ),
        (
            "inertia-free",
            Box::new(|| Box::new(InertiaFree::new(StepControl::Strain(STRAIN_STEP)).unwrap())),
        ),
        (
            "inertia-free, reused factor",
            Box::new(|| {
                Box::new(
                    InertiaFree::new(StepControl::Strain(STRAIN_STEP))
                        .unwrap()
                        .with_factor_reuse(1e-10)
                        .unwrap(),
                )
            }),
        ),
        (
            "inertia-free, iterative",
            Box::new(|| {
                Box::new(
                    InertiaFree::new(StepControl::Strain(STRAIN_STEP))
                        .unwrap()
                        .with_iterative_solver(1e-10, 5000)
                        .unwrap(),
                )
            }),
        ),
        (
            "inertia-free, multigrid",
            Box::new(|| {
                Box::new(
                    InertiaFree::new(StepControl::Strain(STRAIN_STEP))
                        .unwrap()
                        .with_multigrid_solver(1e-10, 5000)
                        .unwrap(),
                )
            }),
        ),
    ];
    for (name, integ) in &integrators {
        let steps = if name.starts_with("explicit") {
            (200, 50)
        } else {
            (12, 6)
        };
        for threads in [1, 2] {
            restart_is_exact(
                &format!("{name}, {threads} thread(s)"),
                &|| paper(integ.as_ref(), threads, "corrected"),
                steps.0,
                steps.1,
            );
        }
    }
    let inertia_free: &dyn Fn() -> Box<dyn Integrator> =
        &|| Box::new(InertiaFree::new(StepControl::Strain(STRAIN_STEP)).unwrap());
    for law in ["raw", "exact", "tangential"] {
        restart_is_exact(law, &|| paper(inertia_free, 1, law), IMPLICIT.0, IMPLICIT.1);
    }
}

/// The reused factor and the iterative solver are in use across the checkpoint (else the
/// test above would not test them).
#[test]
fn factor_reuse_and_warm_starts_are_exercised() {
    let reuse: &dyn Fn() -> Box<dyn Integrator> = &|| {
        Box::new(
            InertiaFree::new(StepControl::Strain(STRAIN_STEP))
                .unwrap()
                .with_factor_reuse(1e-10)
                .unwrap(),
        )
    };
    let iterative: &dyn Fn() -> Box<dyn Integrator> = &|| {
        Box::new(
            InertiaFree::new(StepControl::Strain(STRAIN_STEP))
                .unwrap()
                .with_iterative_solver(1e-10, 5000)
                .unwrap(),
        )
    };
    for (integ, reused) in [(reuse, true), (iterative, false)] {
        let mut sim = paper(integ, 1, "corrected");
        for _ in 0..IMPLICIT.0 + IMPLICIT.1 {
            sim.step().unwrap();
        }
        let s = sim.solver_stats().unwrap();
        if reused {
            assert!(s.reused_factor_solves > 0, "{s:?}");
        } else {
            assert!(s.iterative_solves > 0, "{s:?}");
        }
    }
}

/// Contacts do form across the checkpoint (else the test above would not test that).
#[test]
fn contacts_form_across_the_checkpoint() {
    let integ: &dyn Fn() -> Box<dyn Integrator> =
        &|| Box::new(InertiaFree::new(StepControl::Strain(STRAIN_STEP)).unwrap());
    let mut sim = paper(integ, 1, "corrected");
    for _ in 0..IMPLICIT.0 {
        sim.step().unwrap();
    }
    let before = sim.counters().contacts_formed;
    for _ in 0..IMPLICIT.1 {
        sim.step().unwrap();
    }
    assert!(before > 0 && sim.counters().contacts_formed > before);
}

/// A shear layer periodic along x whose top wall drifts by more than a period: the
/// checkpoint is taken after particles have wrapped through the seam.
#[test]
fn restart_is_bit_identical_across_the_seam() {
    let layer = shear_layer(
        &PackingParams {
            n: 300,
            phi: 0.88,
            stages: 20,
            sweeps: 150,
            ..PackingParams::default()
        },
        1.5,
    )
    .unwrap();
    let w = layer.width;
    let build = || {
        Simulation::builder(layer.particles.clone())
            .domain(Domain::periodic_x(w).unwrap())
            .contacts(layer.bonds.clone())
            .law(Corrected::new(1.0).unwrap())
            .integrator(InertiaFree::new(StepControl::Time(1.0)).unwrap())
            .loading(GroupVelocity::new(Group::Top, DVec2::new(0.2 * w, 0.0)).unwrap())
            .loading(GroupVelocity::new(Group::Bottom, DVec2::ZERO).unwrap())
            .build()
            .unwrap()
    };
    let mut probe = build();
    for _ in 0..8 {
        probe.step().unwrap();
    }
    let top = probe
        .particles()
        .groups()
        .iter()
        .position(|&g| g == Group::Top)
        .unwrap();
    assert!(
        probe.particles().positions()[top].x < layer.particles.positions()[top].x,
        "the top has wrapped through the seam"
    );
    restart_is_exact("periodic along x", &build, 8, 4);
}

/// Bad files: truncated, a flipped byte, a foreign file, a newer version, an empty file,
/// and a checkpoint of a simulation built otherwise; each refused with what is wrong,
/// the simulation unchanged. A file written with `checkpoint` reads back.
#[test]
fn bad_checkpoints_are_refused() {
    let integ: &dyn Fn() -> Box<dyn Integrator> =
        &|| Box::new(InertiaFree::new(StepControl::Strain(STRAIN_STEP)).unwrap());
    let mut sim = paper(integ, 1, "corrected");
    for _ in 0..3 {
        sim.step().unwrap();
    }
    let good = sim.checkpoint_bytes().unwrap();
    let mut target = paper(integ, 1, "corrected");
    let before = state(&target);
    let says = |bytes: &[u8], want: &str, target: &mut Sim| match target.restore_bytes(bytes) {
        Err(Error::Checkpoint { what }) => assert!(what.contains(want), "{what}"),
        other => panic!("{want}: {other:?}"),
    };
    says(&good[..good.len() / 2], "truncated", &mut target);
    says(&good[..10], "not a viscodem checkpoint", &mut target);
    let mut flipped = good.clone();
    let k = flipped.len() / 2;
    flipped[k] ^= 0x10;
    says(&flipped, "checksum", &mut target);
    says(
        b"# viscodem scene\nformat = 1\n",
        "not a viscodem checkpoint",
        &mut target,
    );
    says(&[], "not a viscodem checkpoint", &mut target);
    let mut newer = good.clone();
    newer[19] = 9; // the version, after the 19 magic bytes
    says(&newer, "newer", &mut target);
    let mut extra = good.clone();
    extra.push(0);
    says(&extra, "after the checksum", &mut target);
    let mut other = paper(integ, 1, "exact");
    says(&good, "built otherwise", &mut other);
    assert!(
        state(&target) == before,
        "a refused restore changes nothing"
    );

    let dir = std::env::temp_dir().join(format!("viscodem-ckpt-{}", std::process::id()));
    let path = dir.join("run.ckpt");
    sim.checkpoint(&path).unwrap();
    sim.checkpoint(&path).unwrap(); // over the previous one
    target.restore(&path).unwrap();
    assert!(state(&target) == state(&sim));
    let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
    assert_eq!(left.len(), 1, "no temporary file left behind");
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(matches!(
        target.restore(dir.join("missing")),
        Err(Error::Io(_))
    ));
}

/// The relaxed law keeps its calibrated weights, its count to the next calibration and
/// its last report between steps: saved, so a run resumed between two calibrations
/// (every 3 evaluations) is bit-identical, with normal dashpots and with a calibrated
/// tangential ratio (spins).
#[test]
fn relaxed_law_restart_is_exact() {
    let integ: &dyn Fn() -> Box<dyn Integrator> =
        &|| Box::new(InertiaFree::new(StepControl::Strain(STRAIN_STEP)).unwrap());
    for law in ["relaxed", "relaxed-tangential"] {
        restart_is_exact(law, &|| paper(integ, 1, law), 4, 5);
    }
}

/// A disordered periodic cell of 300 disks in simple shear through its Lees-Edwards
/// images, contacts forming on touch: the fluctuations carry disks across the sheared
/// boundary (their fractional `s_y` wraps and their contacts' image shifts change) after
/// the checkpoint, and the resumed run is bit-identical for every integrator and 1 and 2
/// threads; with a relaxed calibration of the cell (every 2 steps) too.
#[test]
fn periodic_cell_restart_is_exact_across_a_lees_edwards_wrap() {
    use viscodem::periodic::{Calibrator, MacroControl};
    use viscodem::scene::periodic_packing;
    let asm = periodic_packing(&PackingParams {
        n: 300,
        phi: 0.88,
        seed: 3,
        stages: 20,
        sweeps: 150,
        ..PackingParams::default()
    })
    .unwrap();
    let rate = [0.0, 0.0, 2e-2];
    let build = |integ: &dyn Fn() -> Box<dyn Integrator>, threads: usize, calibrated: bool| {
        let b = Simulation::periodic(asm.clone())
            .control(MacroControl::strain_rate(rate))
            .rule(ContactRule::default())
            .law(Corrected::new(1.0).unwrap())
            .integrator_boxed(integ())
            .threads(threads);
        let b = if calibrated {
            b.calibration(Calibrator::new(1.0, 2).unwrap())
        } else {
            b
        };
        b.build().unwrap()
    };
    let implicit: Vec<Factory> = vec![
        (
            "backward Euler",
            Box::new(|| Box::new(BackwardEuler::new(5.0).unwrap())),
        ),
        (
            "inertia-free",
            Box::new(|| Box::new(InertiaFree::new(StepControl::Time(1.0)).unwrap())),
        ),
    ];
    let (k, m) = (6, 6);
    // The wrap happens after the checkpoint, in the inertia-free run.
    let mut probe = build(implicit[1].1.as_ref(), 1, false);
    for _ in 0..k {
        probe.step().unwrap();
    }
    let s0 = probe.fractional().unwrap().to_vec();
    let images0 = probe.contacts().len();
    let formed0 = probe.counters().contacts_formed;
    for _ in 0..m {
        probe.step().unwrap();
    }
    let wrapped = s0
        .iter()
        .zip(probe.fractional().unwrap())
        .filter(|(a, b)| (a.y - b.y).abs() > 0.5)
        .count();
    assert!(wrapped > 0, "a disk wraps across the sheared boundary");
    assert!(
        probe.counters().contacts_formed > formed0 && images0 > 0,
        "contacts form after the checkpoint"
    );
    let shear = probe.deformation().unwrap().x_axis.y + probe.deformation().unwrap().y_axis.x;
    assert!(shear.abs() > 0.2, "the cell is sheared: {shear}");
    for (name, integ) in &implicit {
        for threads in [1, 2] {
            restart_is_exact(
                &format!("cell, {name}, {threads} thread(s)"),
                &|| build(integ.as_ref(), threads, false),
                k,
                m,
            );
        }
        restart_is_exact(
            &format!("calibrated cell, {name}"),
            &|| build(integ.as_ref(), 1, true),
            k - 1,
            m,
        );
    }
    let explicit: &dyn Fn() -> Box<dyn Integrator> =
        &|| Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap());
    restart_is_exact("cell, explicit", &|| build(explicit, 2, false), 100, 50);
}

/// A 3D periodic cell of spheres under oedometric compression with the 3D relaxed
/// calibration (every 2 steps): bit-identical restart.
#[test]
fn sphere_cell_restart_is_exact() {
    use viscodem::periodic::{MacroControl, SphereCalibrator};
    use viscodem::scene::periodic_sphere_packing;
    use viscodem::D3;
    let asm = periodic_sphere_packing(&PackingParams {
        n: 250,
        phi: 0.66,
        seed: 5,
        stages: 20,
        sweeps: 100,
        ..PackingParams::default()
    })
    .unwrap();
    let build = || -> Simulation<Particles<D3>, D3> {
        Simulation::periodic(asm.clone())
            .control(MacroControl::oedometric(-1e-3))
            .rule(ContactRule::default())
            .law(Corrected::new(1.0).unwrap())
            .calibration(SphereCalibrator::new(1.0, 2).unwrap())
            .integrator(InertiaFree::new(StepControl::Time(1.0)).unwrap())
            .build()
            .unwrap()
    };
    restart_is_exact("sphere cell, calibrated", &build, 3, 4);
}

/// A checkpoint of format version 1 (tests/data/checkpoint-v1.ckpt, written by the
/// version-1 writer from the 300-disk compression below after 3 inertia-free steps)
/// still loads, and the run continues as the uninterrupted one.
#[test]
fn previous_format_version_loads() {
    let integ: &dyn Fn() -> Box<dyn Integrator> =
        &|| Box::new(InertiaFree::new(StepControl::Strain(STRAIN_STEP)).unwrap());
    let v1 = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/checkpoint-v1.ckpt"
    ))
    .unwrap();
    assert_eq!(v1[19], 1, "the fixture is of format version 1");
    let mut whole = paper(integ, 1, "corrected");
    for _ in 0..3 {
        whole.step().unwrap();
    }
    let mut resumed = paper(integ, 1, "corrected");
    resumed.restore_bytes(&v1).unwrap();
    assert!(state(&resumed) == state(&whole), "the version-1 state");
    for _ in 0..4 {
        whole.step().unwrap();
        resumed.step().unwrap();
    }
    assert!(state(&resumed) == state(&whole), "the continued run");
    // What this version writes is version 2.
    assert_eq!(whole.checkpoint_bytes().unwrap()[19], 2);
}

/// `PeriodicSimulation` checkpoints and restores too (the cell's API): its steps after a
/// restore report the same rates and stresses as the uninterrupted run's.
#[test]
fn periodic_simulation_checkpoints() {
    use viscodem::periodic::{MacroControl, PeriodicIntegrator, PeriodicSimulation};
    use viscodem::scene::periodic_packing;
    let asm = periodic_packing(&PackingParams {
        n: 120,
        phi: 0.88,
        stages: 20,
        sweeps: 100,
        ..PackingParams::default()
    })
    .unwrap();
    let build = || {
        PeriodicSimulation::new(
            asm.clone(),
            Box::new(Corrected::new(1.0).unwrap()),
            MacroControl::uniaxial_stress(1e-4),
            PeriodicIntegrator::InertiaFree { dt: 1.0 },
        )
        .unwrap()
    };
    let mut whole = build();
    let mut first = build();
    for _ in 0..3 {
        whole.step().unwrap();
        first.step().unwrap();
    }
    let bytes = first.checkpoint_bytes().unwrap();
    let mut resumed = build();
    resumed.restore_bytes(&bytes).unwrap();
    assert_eq!(resumed.steps(), 3);
    for _ in 0..3 {
        let (a, b) = (whole.step().unwrap(), resumed.step().unwrap());
        assert_eq!(a.stress, b.stress);
        assert_eq!(a.rate, b.rate);
    }
    assert!(state(resumed.simulation()) == state(whole.simulation()));
}
