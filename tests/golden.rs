//! Golden values (docs/testing.md): per contact law and per integrator, reference
//! coefficients, velocities and positions after a few steps, observed stresses and
//! tensors of fixed small scenes, bounded and periodic, stored in `tests/golden/*.txt`
//! and compared normwise to 1e-12 (as LAMMPS compares its pair styles' reference
//! forces), so that no refactoring moves a number unnoticed.
//!
//! Each file holds lines `key n v_1 ... v_n` (17 significant digits). A test compares
//! every key's vector: `|a - b| / |b| <= 1e-12` (absolute 1e-300 for an all-zero
//! reference). To regenerate after a deliberate change of a number, run
//! `VISCODEM_BLESS=1 cargo test --test golden` and say in the commit why it moved.

use glam::DVec2;
use std::collections::BTreeMap;
use std::path::PathBuf;
use viscodem::contact::{ContactLaw, ContactRule, Corrected, Exact, Local, Raw, Tangential};
use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, Integrator, StepControl};
use viscodem::loading::{Transmission, UniaxialStress};
use viscodem::periodic::{
    homogenise, MacroControl, PeriodicAssembly, PeriodicIntegrator, PeriodicSimulation,
};
use viscodem::scene::periodic_packing;
use viscodem::scene::{disordered_packing, PackingParams, Specimen};
use viscodem::{ParticleStorage, Simulation};

const TOL: f64 = 1e-12;

type Record = BTreeMap<String, Vec<f64>>;

fn path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(format!("{name}.txt"))
}

fn write(name: &str, r: &Record) {
    let mut s = String::from(
        "# viscodem golden values; regenerate: VISCODEM_BLESS=1 cargo test --test golden\n",
    );
    for (k, v) in r {
        s.push_str(&format!("{k} {}", v.len()));
        for x in v {
            s.push_str(&format!(" {x:.16e}"));
        }
        s.push('\n');
    }
    std::fs::create_dir_all(path(name).parent().unwrap()).unwrap();
    std::fs::write(path(name), s).unwrap();
}

fn read(name: &str) -> Record {
    let text = std::fs::read_to_string(path(name))
        .unwrap_or_else(|e| panic!("{}: {e} (VISCODEM_BLESS=1 writes it)", path(name).display()));
    let mut r = Record::new();
    for line in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
    {
        let mut it = line.split_whitespace();
        let key = it.next().unwrap().to_string();
        let n: usize = it.next().unwrap().parse().unwrap();
        let v: Vec<f64> = it.map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), n, "{name}: {key}");
        r.insert(key, v);
    }
    r
}

/// Compares `got` with the stored file (or writes it under `VISCODEM_BLESS=1`).
fn check(name: &str, got: Record) {
    if std::env::var_os("VISCODEM_BLESS").is_some() {
        write(name, &got);
        return;
    }
    let want = read(name);
    assert_eq!(
        want.keys().collect::<Vec<_>>(),
        got.keys().collect::<Vec<_>>(),
        "{name}: keys"
    );
    for (k, w) in &want {
        let g = &got[k];
        assert_eq!(g.len(), w.len(), "{name}: {k} length");
        let diff = g
            .iter()
            .zip(w)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        let norm = w.iter().map(|b| b * b).sum::<f64>().sqrt();
        assert!(
            g.iter().all(|x| x.is_finite()) && diff <= TOL * norm + 1e-300,
            "{name}: {k} moved by {:e} relative",
            diff / norm.max(1e-300)
        );
    }
}

fn flat(v: &[DVec2]) -> Vec<f64> {
    v.iter().flat_map(|p| [p.x, p.y]).collect()
}

fn voigt(t: &viscodem::Tensor4<viscodem::D2>) -> Vec<f64> {
    let v = t.voigt();
    (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| v.m[i][j])
        .collect()
}

fn specimen() -> Specimen {
    disordered_packing(&PackingParams {
        n: 48,
        seed: 11,
        stages: 6,
        sweeps: 80,
        ..PackingParams::default()
    })
    .unwrap()
}

fn periodic() -> PeriodicAssembly {
    let mut a = periodic_packing(&PackingParams {
        n: 48,
        seed: 5,
        stages: 6,
        sweeps: 80,
        ..PackingParams::default()
    })
    .unwrap();
    a.bond_within(1.05).unwrap();
    a
}

fn laws() -> Vec<(&'static str, Box<dyn ContactLaw>)> {
    vec![
        ("raw", Box::new(Raw::constant(1.3).unwrap())),
        ("raw_eq9", Box::new(Raw::matching_eq9(1.0).unwrap())),
        ("corrected", Box::new(Corrected::new(1.0).unwrap())),
        ("exact", Box::new(Exact::new(1.0).unwrap())),
        ("local", Box::new(Local::fourier(1.0, 3.0).unwrap())),
        (
            "local_exact",
            Box::new(Local::exact(1.0, 3.0, 0.1).unwrap()),
        ),
    ]
}

/// Per law: the dashpot coefficients of the initial state and after 5 inertia-free
/// compression steps, and the observed affine tensor, stress and `eta_meas`.
#[test]
fn golden_contact_laws() {
    let spec = specimen();
    for (name, law) in laws() {
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .law_boxed(law)
            .integrator(InertiaFree::new(StepControl::Strain(2e-3)).unwrap())
            .loading(UniaxialStress::new(-1e-3, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        let mut r = Record::new();
        let o0 = sim.observe().unwrap();
        r.insert("eta_hat_initial".into(), sim.contacts().eta_hat().to_vec());
        r.insert("eta_tensor_initial".into(), voigt(&o0.eta_tensor));
        for _ in 0..5 {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        r.insert("eta_hat_after_5".into(), sim.contacts().eta_hat().to_vec());
        r.insert("eta_tensor_after_5".into(), voigt(&o.eta_tensor));
        r.insert(
            "stress_after_5".into(),
            o.stress.iter().flatten().copied().collect(),
        );
        r.insert(
            "measures_after_5".into(),
            vec![
                o.eta_meas,
                o.lateral_ratio,
                o.strain,
                o.external_power,
                o.dissipation,
            ],
        );
        check(&format!("law_{name}"), r);
    }
}

/// Per integrator: velocities and positions after a few steps of a corrected-law
/// specimen in tension, the step sizes, and the platen reactions.
#[test]
fn golden_integrators() {
    let spec = specimen();
    let cases: Vec<(&str, Box<dyn Integrator>, usize)> = vec![
        (
            "explicit",
            Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()),
            200,
        ),
        (
            "explicit_fixed",
            Box::new(Explicit::fixed(0.01).unwrap()),
            200,
        ),
        (
            "backward_euler",
            Box::new(BackwardEuler::new(2.0).unwrap()),
            6,
        ),
        (
            "backward_euler_reuse",
            Box::new(
                BackwardEuler::new(2.0)
                    .unwrap()
                    .with_factor_reuse(1e-12)
                    .unwrap(),
            ),
            6,
        ),
        (
            "inertia_free_strain",
            Box::new(InertiaFree::new(StepControl::Strain(1e-3)).unwrap()),
            6,
        ),
        (
            "inertia_free_adaptive",
            Box::new(
                InertiaFree::new(StepControl::Adaptive {
                    tol: 1e-3,
                    initial: 1e-3,
                    min: 1e-5,
                    max: 1e-2,
                })
                .unwrap(),
            ),
            6,
        ),
    ];
    for (name, integ, steps) in cases {
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .rule(ContactRule::default())
            .law(Corrected::new(1.0).unwrap())
            .integrator_boxed(integ)
            .loading(UniaxialStress::new(1e-3, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        let mut dts = vec![];
        for _ in 0..steps {
            dts.push(sim.step().unwrap().dt);
        }
        let mut r = Record::new();
        r.insert("dt".into(), dts);
        r.insert("velocities".into(), flat(sim.particles().velocities()));
        r.insert("positions".into(), flat(sim.particles().positions()));
        r.insert("reaction".into(), sim.last_step().reaction.to_vec());
        let o = sim.observe().unwrap();
        r.insert(
            "eta_meas".into(),
            vec![o.eta_meas, o.lateral_ratio, o.kinetic_energy],
        );
        check(&format!("integrator_{name}"), r);
    }
}

/// Periodic cells: the affine and relaxed tensors of fixed coefficients (normal and
/// tangential), and a few stress- and rate-controlled steps of each periodic integrator.
#[test]
fn golden_periodic() {
    let asm = periodic();
    let eta: Vec<f64> = (0..asm.contacts().len())
        .map(|c| 1.0 + 0.5 * ((c * 7919) % 13) as f64 / 13.0)
        .collect();
    let mut r = Record::new();
    for (key, beta) in [("normal", 0.0), ("tangential", 0.2)] {
        let h = homogenise(&asm, &eta, beta).unwrap();
        r.insert(format!("affine_{key}"), voigt(&h.affine));
        r.insert(format!("relaxed_{key}"), voigt(&h.relaxed));
    }
    check("periodic_tensors", r);
    let cases: Vec<(&str, Box<dyn ContactLaw>, MacroControl, PeriodicIntegrator)> = vec![
        (
            "if_stress_exact",
            Box::new(Exact::new(1.0).unwrap()),
            MacroControl::uniaxial_stress(-1e-3),
            PeriodicIntegrator::InertiaFree { dt: 1.0 },
        ),
        (
            "if_strain_corrected",
            Box::new(Corrected::new(1.0).unwrap()),
            MacroControl::uniaxial_stress(1e-3),
            PeriodicIntegrator::InertiaFreeStrain { increment: 2e-3 },
        ),
        (
            "be_rate_raw",
            Box::new(Raw::constant(1.0).unwrap()),
            MacroControl::strain_rate([0.0, 1e-3, 0.0]),
            PeriodicIntegrator::BackwardEuler { dt: 1.0 },
        ),
        (
            "if_stress_tangential",
            Box::new(Tangential::new(Exact::new(1.0).unwrap(), 0.1).unwrap()),
            MacroControl::uniaxial_stress(1e-3),
            PeriodicIntegrator::InertiaFree { dt: 1.0 },
        ),
    ];
    for (name, law, control, integ) in cases {
        let mut sim = PeriodicSimulation::new(periodic(), law, control, integ).unwrap();
        let mut r = Record::new();
        let (mut rates, mut stresses) = (vec![], vec![]);
        for _ in 0..4 {
            let s = sim.step().unwrap();
            rates.extend(s.rate);
            stresses.extend(s.stress);
        }
        r.insert("rates".into(), rates);
        r.insert("stresses".into(), stresses);
        r.insert("coefficients".into(), sim.coefficients().to_vec());
        r.insert("positions".into(), flat(&sim.assembly().positions()));
        let d = sim.deformation();
        r.insert("deformation".into(), d.to_cols_array().to_vec());
        check(&format!("periodic_{name}"), r);
    }
    let _ = ParticleStorage::len(&specimen().particles);
}

/// The golden values in 3D: per law (raw, eq. 9, exact, relaxed with the spherical
/// calibration) the coefficients and observed tensor after 3 inertia-free steps of a
/// small sphere packing; per integrator the velocities and positions; a periodic sphere
/// cell's affine and relaxed tensors (normal and tangential) and its relaxed calibration.
#[test]
fn golden_3d() {
    use glam::DVec3;
    use viscodem::periodic::Relaxed;
    use viscodem::periodic::{DampingSystem, SphereCalibrator};
    use viscodem::scene::periodic_sphere_packing;
    use viscodem::scene::sphere_packing;
    use viscodem::D3;
    let flat3 = |v: &[DVec3]| v.iter().flat_map(|p| [p.x, p.y, p.z]).collect::<Vec<f64>>();
    let voigt3 = |t: &viscodem::Tensor4<D3>| {
        let v = t.voigt();
        (0..6)
            .flat_map(|i| (0..6).map(move |j| (i, j)))
            .map(|(i, j)| v.m[i][j])
            .collect::<Vec<f64>>()
    };
    let params = PackingParams {
        n: 80,
        phi: 0.66,
        seed: 11,
        stages: 6,
        sweeps: 80,
        ..PackingParams::default()
    };
    let spec = sphere_packing(&params).unwrap();
    let laws: Vec<(&str, Box<dyn ContactLaw<D3>>)> = vec![
        ("raw_eq9", Box::new(Raw::matching_eq9(1.0).unwrap())),
        ("corrected", Box::new(Corrected::new(1.0).unwrap())),
        ("exact", Box::new(Exact::new(1.0).unwrap())),
        (
            "relaxed",
            Box::new(
                Relaxed::new(
                    Corrected::new(1.0).unwrap(),
                    SphereCalibrator::new(1.0, 2).unwrap(),
                    1.0,
                )
                .unwrap(),
            ),
        ),
    ];
    for (name, law) in laws {
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .law_boxed(law)
            .integrator(InertiaFree::new(StepControl::Strain(2e-3)).unwrap())
            .loading(UniaxialStress::new(-1e-3, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        for _ in 0..3 {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        let mut r = Record::new();
        r.insert("eta_hat_after_3".into(), sim.contacts().eta_hat().to_vec());
        r.insert("eta_tensor_after_3".into(), voigt3(&o.eta_tensor));
        r.insert(
            "measures_after_3".into(),
            vec![o.eta_meas, o.lateral_ratio, o.strain, o.dissipation],
        );
        check(&format!("3d_law_{name}"), r);
    }
    let cases: Vec<(&str, Box<dyn Integrator<D3>>, usize)> = vec![
        (
            "explicit",
            Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()),
            100,
        ),
        (
            "backward_euler",
            Box::new(BackwardEuler::new(2.0).unwrap()),
            4,
        ),
        (
            "inertia_free",
            Box::new(InertiaFree::new(StepControl::Strain(1e-3)).unwrap()),
            4,
        ),
    ];
    for (name, integ, steps) in cases {
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .rule(ContactRule::default())
            .law(Corrected::new(1.0).unwrap())
            .integrator_boxed(integ)
            .loading(UniaxialStress::new(1e-3, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        let mut dts = vec![];
        for _ in 0..steps {
            dts.push(sim.step().unwrap().dt);
        }
        let mut r = Record::new();
        r.insert("dt".into(), dts);
        r.insert("velocities".into(), flat3(sim.particles().velocities()));
        r.insert("positions".into(), flat3(sim.particles().positions()));
        r.insert("reaction".into(), sim.last_step().reaction.to_vec());
        check(&format!("3d_integrator_{name}"), r);
    }
    let cell = periodic_sphere_packing(&PackingParams {
        n: 80,
        seed: 5,
        ..params
    })
    .unwrap();
    let eta: Vec<f64> = (0..cell.contacts().len())
        .map(|c| 1.0 + 0.5 * ((c * 7919) % 13) as f64 / 13.0)
        .collect();
    let mut r = Record::new();
    for (key, beta) in [("normal", 0.0), ("tangential", 0.2)] {
        let h = homogenise(&cell, &eta, beta).unwrap();
        r.insert(format!("affine_{key}"), voigt3(&h.affine));
        r.insert(format!("relaxed_{key}"), voigt3(&h.relaxed));
    }
    let mut cal = SphereCalibrator::new(1.0, 1).unwrap();
    let rep = cal
        .calibrate(&mut DampingSystem::default(), &cell, &eta)
        .unwrap();
    let mut w = cal.weights().to_vec();
    w.push(cal.scale());
    r.insert("calibration_weights_scale".into(), w);
    r.insert(
        "calibration_relaxed".into(),
        vec![
            rep.residual,
            rep.relaxed.uniaxial,
            rep.relaxed.lateral_ratio,
        ],
    );
    check("3d_periodic", r);
}
