//! The engine's invariants (docs/testing.md, model.md section 7) on random small scenes:
//! radii 1:5, random positions, contact rules, laws, integrators, domains (bounded
//! specimens and periodic cells) and loads, many steps each. Asserted every step:
//!
//! - every dashpot finite and positive; every position and velocity finite;
//! - the scheme's discrete energy identity through the public observer: explicit
//!   `KE_new - KE_old = dt (P - D) + |dV|_M^2 / 2` to 1e-9, backward Euler
//!   `KE_new - KE_old = dt (P - D) - |dV|_M^2 / 2` and inertia-free `P = D + D_reg` to the
//!   tolerance the integrator states ([`Integrator::energy_identity`]);
//! - a symmetric Love-Weber stress (central forces) to 1e-12;
//! - with no external load, linear and angular momentum conserved to 1e-10;
//! - the uniaxial loads balanced: zero net force and (row forces) zero net torque;
//! - periodic cells: the stress of an imposed-stress component equals the imposed one.
//!
//! A run may also end in a clear error that its scene explains (a disconnected loaded
//! part, a row too narrow to balance), never in a NaN or a panic.
//!
//! And results unchanged when the particles are renumbered.

use glam::DVec2;
use proptest::prelude::*;
use viscodem::contact::{ContactLaw, ContactList, ContactRule, Corrected, Exact, Raw};
use viscodem::fabric::PsiPolicy;
use viscodem::integrate::{
    BackwardEuler, EnergyIdentity, Explicit, InertiaFree, Integrator, StepControl,
};
use viscodem::loading::{
    Gravity, GroupMotion, LoadContext, Loading, StrainRate, Transmission, UniaxialStress,
};
use viscodem::periodic::{MacroControl, PeriodicIntegrator, PeriodicSimulation};
use viscodem::scene::periodic_packing;
use viscodem::scene::{disordered_packing, PackingParams, Specimen};
use viscodem::{Error, Group, ParticleStorage, Particles, Simulation};

/// Radii uniform in `a (1 +- 2/3)`: a 1:5 size ratio.
const POLY_1_TO_5: f64 = 2.0 / 3.0;

fn specimen(n: usize, seed: u64) -> Specimen {
    disordered_packing(&PackingParams {
        n,
        seed,
        stages: 4,
        sweeps: 60,
        polydispersity: POLY_1_TO_5,
        ..PackingParams::default()
    })
    .unwrap()
}

fn law(k: u8) -> Box<dyn ContactLaw> {
    match k {
        0 => Box::new(Raw::constant(1.0).unwrap()),
        1 => Box::new(
            Corrected::new(1.0)
                .unwrap()
                .with_policy(PsiPolicy::Floor(0.2))
                .unwrap(),
        ),
        _ => Box::new(Exact::new(1.0).unwrap()),
    }
}

fn rule(k: u8) -> ContactRule {
    match k {
        0 => ContactRule::bonded(),
        1 => ContactRule::default(),
        _ => ContactRule {
            break_ratio: Some(0.05),
            ..ContactRule::default()
        },
    }
}

fn integrator(k: u8, dt: f64) -> Box<dyn Integrator> {
    match k {
        0 => Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()),
        1 => Box::new(BackwardEuler::new(dt).unwrap()),
        _ => Box::new(InertiaFree::new(StepControl::Time(dt)).unwrap()),
    }
}

/// 0 none, 1 uniaxial stress on platens, 2 row forces, 3 gravity, 4 strain rate.
fn loading(k: u8, s: f64) -> Option<Box<dyn Loading>> {
    match k {
        0 => None,
        1 => Some(Box::new(
            UniaxialStress::new(s, Transmission::Platens).unwrap(),
        )),
        2 => Some(Box::new(
            UniaxialStress::new(s, Transmission::RowForces).unwrap(),
        )),
        3 => Some(Box::new(Gravity::new(DVec2::new(0.0, -s)).unwrap())),
        _ => Some(Box::new(StrainRate::new(s).unwrap())),
    }
}

/// An error a random scene may legitimately end in.
fn explained(e: &Error) -> bool {
    matches!(
        e,
        Error::DisconnectedLoad { .. } | Error::UnbalancedLoad { .. } | Error::FloppyLoad { .. }
    )
}

fn kinetic(p: &Particles) -> f64 {
    p.velocities()
        .iter()
        .zip(p.masses())
        .map(|(v, m)| 0.5 * m * v.length_squared())
        .sum()
}

fn momenta(p: &Particles) -> (DVec2, f64, f64, f64) {
    let (mut lin, mut ang, mut s, mut sl) = (DVec2::ZERO, 0.0, 0.0, 0.0);
    for ((x, v), m) in p.positions().iter().zip(p.velocities()).zip(p.masses()) {
        lin += *v * *m;
        ang += m * x.perp_dot(*v);
        s += m * v.length();
        sl += m * x.length() * v.length();
    }
    (lin, ang, s, sl)
}

/// Net force and torque (about the origin) of a loading's forces at the current state.
fn load_balance(l: &mut dyn Loading, p: &Particles) -> viscodem::Result<(DVec2, f64, f64)> {
    let mut f = vec![DVec2::ZERO; p.len()];
    let mut m = [GroupMotion::Free; 3];
    let ctx = LoadContext {
        positions: p.positions(),
        velocities: p.velocities(),
        radii: p.radii(),
        masses: p.masses(),
        groups: p.groups(),
        time: 0.0,
        period_x: None,
        period_y: None,
    };
    l.apply(&ctx, &mut f, &mut m)?;
    let net: DVec2 = f.iter().copied().sum();
    let torque: f64 = p
        .positions()
        .iter()
        .zip(&f)
        .map(|(x, g)| x.perp_dot(*g))
        .sum();
    let scale: f64 = p
        .positions()
        .iter()
        .zip(&f)
        .map(|(x, g)| g.length() * (1.0 + x.length()))
        .sum();
    Ok((net, torque, scale))
}

/// One random bounded scene, stepped `steps` times with every invariant asserted.
#[allow(clippy::too_many_arguments)]
fn run_bounded(
    n: usize,
    seed: u64,
    law_k: u8,
    rule_k: u8,
    int_k: u8,
    load_k: u8,
    dt: f64,
    load: f64,
    steps: usize,
) -> Result<(), TestCaseError> {
    let spec = specimen(n, seed);
    let mut b = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .rule(rule(rule_k))
        .law_boxed(law(law_k))
        .integrator_boxed(integrator(int_k, dt));
    let identity = integrator(int_k, dt).energy_identity();
    if let Some(l) = loading(load_k, load) {
        b = b.loading_boxed(l);
    }
    let mut sim = match b.build() {
        Ok(s) => s,
        Err(e) => return Err(TestCaseError::fail(format!("build: {e}"))),
    };
    let mut probe = loading(load_k, load);
    for step in 0..steps {
        let before = match sim.observe() {
            Ok(o) => o,
            Err(e) if explained(&e) => return Ok(()),
            Err(e) => return Err(TestCaseError::fail(format!("observe {step}: {e}"))),
        };
        let v0 = sim.particles().velocities().to_vec();
        let ke0 = kinetic(sim.particles());
        let mom0 = momenta(sim.particles());
        if load_k == 1 || load_k == 2 {
            let (net, torque, scale) =
                load_balance(probe.as_deref_mut().unwrap(), sim.particles()).unwrap();
            prop_assert!(net.length() <= 1e-12 * scale, "net load {net}");
            if load_k == 2 {
                prop_assert!(torque.abs() <= 1e-9 * scale, "net torque {torque}");
            }
        }
        let topology = sim.contacts().topology_version();
        let info = match sim.step() {
            Ok(i) => i,
            Err(e) if explained(&e) => {
                eprintln!("scene ended at step {step}: {e}");
                return Ok(());
            }
            Err(e) => return Err(TestCaseError::fail(format!("step {step}: {e}"))),
        };
        let p = sim.particles();
        prop_assert!(p.positions().iter().all(|x| x.is_finite()));
        prop_assert!(p.velocities().iter().all(|v| v.is_finite()));
        prop_assert!(sim
            .contacts()
            .eta_hat()
            .iter()
            .all(|e| e.is_finite() && *e > 0.0));
        let ke1 = kinetic(p);
        let dv2: f64 = p
            .velocities()
            .iter()
            .zip(&v0)
            .zip(p.masses())
            .map(|((v, w), m)| 0.5 * m * (*v - *w).length_squared())
            .sum();
        let mom1 = momenta(p);
        let after = match sim.observe() {
            Ok(o) => o,
            Err(e) if explained(&e) => return Ok(()),
            Err(e) => return Err(TestCaseError::fail(format!("observe {step}: {e}"))),
        };
        let dt = info.dt;
        match identity {
            // The explicit identity pairs the step with the state observed before it: only
            // when the step neither formed nor broke a contact (the observer does not) and
            // no platen motion is prescribed (its reaction is the step's own).
            EnergyIdentity::Explicit
                if load_k != 4 && sim.contacts().topology_version() == topology =>
            {
                let lhs = ke1 - ke0;
                let rhs = dt * (before.external_power - before.dissipation) + dv2;
                let scale = dt * (before.external_power.abs() + before.dissipation) + dv2;
                prop_assert!(
                    (lhs - rhs).abs() <= 1e-9 * scale + 1e-300,
                    "explicit {lhs} {rhs}"
                );
            }
            EnergyIdentity::BackwardEuler { tol } => {
                let kappa = 1.0 + dt / info.stable_dt;
                let lhs = ke1 - ke0;
                let rhs = dt * (after.external_power - after.dissipation) - dv2;
                let scale = dt * (after.external_power.abs() + after.dissipation) + dv2 + ke0 + ke1;
                prop_assert!(
                    (lhs - rhs).abs() <= tol.max(1e-13 * kappa) * scale + 1e-300,
                    "backward Euler {lhs} {rhs}"
                );
            }
            EnergyIdentity::InertiaFree { tol } => {
                let d = after.dissipation + after.regularisation_dissipation;
                let pw = after.external_power;
                prop_assert!(
                    (pw - d).abs() <= tol * (pw.abs() + d) + 1e-300,
                    "creep {pw} {d}"
                );
            }
            _ => {}
        }
        let s = after.stress;
        let smax = s.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        prop_assert!(
            (s[0][1] - s[1][0]).abs() <= 1e-12 * smax + 1e-300,
            "stress {s:?}"
        );
        if load_k == 0 && int_k < 2 {
            let kappa = if int_k == 1 {
                1.0 + dt / info.stable_dt
            } else {
                1.0
            };
            prop_assert!((mom1.0 - mom0.0).length() <= 1e-10 * kappa * mom0.2.max(mom1.2) + 1e-300);
            prop_assert!((mom1.1 - mom0.1).abs() <= 1e-10 * kappa * mom0.3.max(mom1.3) + 1e-300);
        }
    }
    Ok(())
}

/// A fixed seed: the same scenes on every run (CI reproducible); change the seed to
/// explore others.
fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5eed_d0e5),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config(64))]

    /// Random bounded scenes, 40 steps each, every invariant every step.
    #[test]
    fn bounded_scenes_keep_their_invariants(
        n in 16usize..40,
        seed in 0u64..1000,
        law_k in 0u8..3,
        rule_k in 0u8..3,
        int_k in 0u8..3,
        load_k in 0u8..5,
        dt in prop_oneof![Just(0.05), Just(1.0), Just(50.0)],
        tension in any::<bool>(),
        strain_step in prop_oneof![Just(1e-4), Just(2e-3)],
    ) {
        // Loads sized so that a step strains the specimen by about `strain_step`
        // (stress ~ eta strain rate, eta ~ 1): 40 steps go to at most 8 % strain.
        let load = if tension { 1.0 } else { -1.0 } * strain_step / dt;
        run_bounded(n, seed, law_k, rule_k, int_k, load_k, dt, load, 40)?;
    }
}

proptest! {
    #![proptest_config(config(16))]

    /// Random periodic cells under an imposed uniaxial stress or strain rate: the stress
    /// of every stress-controlled component equals the imposed one, the rates and
    /// dashpots stay finite, the relaxed tensor stays symmetric.
    #[test]
    fn periodic_cells_keep_their_invariants(
        seed in 0u64..1000,
        law_k in 0u8..3,
        be in any::<bool>(),
        stress_control in any::<bool>(),
        s in prop_oneof![Just(1e-2), Just(-1e-2)],
    ) {
        let mut asm = periodic_packing(&PackingParams {
            n: 40,
            seed,
            stages: 4,
            sweeps: 80,
            polydispersity: POLY_1_TO_5,
            ..PackingParams::default()
        })
        .unwrap();
        asm.bond_within(1.05).unwrap();
        let control = if stress_control {
            MacroControl::uniaxial_stress(s)
        } else {
            MacroControl::strain_rate([0.0, s, 0.0])
        };
        let integ = if be {
            PeriodicIntegrator::BackwardEuler { dt: 0.5 }
        } else {
            PeriodicIntegrator::InertiaFree { dt: 0.5 }
        };
        let mut sim = match PeriodicSimulation::new(asm, law(law_k), control, integ) {
            Ok(sim) => sim,
            Err(e) => return Err(TestCaseError::fail(format!("build: {e}"))),
        };
        for step in 0..20 {
            let r = match sim.step() {
                Ok(r) => r,
                Err(e @ Error::Singular { .. }) => {
                    // A cell whose bonds cannot carry the imposed stress says so.
                    prop_assert!(stress_control, "{e}");
                    return Ok(());
                }
                Err(e) => return Err(TestCaseError::fail(format!("step {step}: {e}"))),
            };
            prop_assert!(r.rate.iter().all(|v| v.is_finite()));
            prop_assert!(sim.coefficients().iter().all(|e| e.is_finite() && *e > 0.0));
            if stress_control {
                for (k, want) in [0.0, s, 0.0].into_iter().enumerate() {
                    prop_assert!((r.stress[k] - want).abs() <= 1e-8 * s.abs(), "component {k}: {} vs {want}", r.stress[k]);
                }
            }
            if let Some(t) = &r.tensors {
                prop_assert!(t.relaxed.major_symmetry_error() <= 1e-10 * t.relaxed.norm());
            }
        }
    }
}

/// Renumbering the particles (and the contacts with them) changes nothing but round-off:
/// positions after 30 steps agree, modulo a rigid sideways drift, to 1e-12 of the
/// specimen size (explicit: the same sums in another order), 1e-9 (backward Euler:
/// another elimination order) and 1e-5 (inertia-free, whose floppy mechanisms are set by
/// round-off over the regularisation; measured 2.2e-7).
#[test]
fn renumbering_changes_nothing() {
    let spec = specimen(60, 7);
    let p = &spec.particles;
    let n = p.len();
    // A fixed pseudo-random permutation: new index of old particle i.
    let mut perm: Vec<usize> = (0..n).collect();
    let mut rng = viscodem::scene::SplitMix64::new(3);
    for i in (1..n).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        perm.swap(i, j);
    }
    let mut inv = vec![0; n];
    for (old, &new) in perm.iter().enumerate() {
        inv[new] = old;
    }
    let take = |v: &[DVec2]| inv.iter().map(|&o| v[o]).collect::<Vec<_>>();
    let q = Particles::new(
        take(p.positions()),
        take(p.velocities()),
        inv.iter().map(|&o| p.radii()[o]).collect(),
        inv.iter().map(|&o| p.masses()[o]).collect(),
        inv.iter().map(|&o| p.groups()[o]).collect(),
    )
    .unwrap();
    let mut bonds = ContactList::default();
    // Contacts in reverse order too.
    for k in (0..spec.bonds.len()).rev() {
        let (i, j) = (
            spec.bonds.first()[k] as usize,
            spec.bonds.second()[k] as usize,
        );
        bonds
            .push(perm[j], perm[i], spec.bonds.touching()[k])
            .unwrap();
    }
    let size = spec.width.max(spec.height);
    // Inertia-free: mechanisms of the network (rattlers, floppy pairs) move as the
    // regularisation and round-off decide, ~1e-16 / eps = 1e-7 per step relative.
    for (int_k, tol) in [(0u8, 1e-12), (1, 1e-9), (2, 1e-5)] {
        let run = |parts: Particles, c: ContactList| {
            let mut sim = Simulation::builder(parts)
                .contacts(c)
                .rule(ContactRule::bonded())
                .law(Corrected::new(1.0).unwrap())
                .integrator_boxed(integrator(int_k, 1.0))
                .loading(UniaxialStress::new(1e-3, Transmission::Platens).unwrap())
                .build()
                .unwrap();
            for _ in 0..30 {
                sim.step().unwrap();
            }
            sim.particles().positions().to_vec()
        };
        let a = run(p.clone(), spec.bonds.clone());
        let b = run(q.clone(), bonds.clone());
        // The platens leave the specimen free to translate (sideways, and up and down
        // under balanced loads): the inertia-free regularisation turns round-off in those
        // neutral directions into a rigid drift of relative size ~1e-8 per step, so the
        // comparison is modulo a translation (the median difference). A particle with a
        // single contact (z = 1) is floppy across it, its sideways motion set by the
        // regularisation alone: only its finiteness is asserted.
        let median = |f: &dyn Fn(DVec2) -> f64| {
            let mut d: Vec<f64> = (0..n).map(|i| f(a[i] - b[perm[i]])).collect();
            d.sort_by(f64::total_cmp);
            d[n / 2]
        };
        let shift = DVec2::new(median(&|d| d.x), median(&|d| d.y));
        assert!(
            shift.length() <= 1e-5 * size,
            "integrator {int_k}: drift {shift}"
        );
        let z = spec.bonds.coordination(n);
        let worst = (0..n)
            .filter(|&i| z[i] >= 2)
            .map(|i| (a[i] - b[perm[i]] - shift).length())
            .fold(0.0, f64::max);
        assert!(worst <= tol * size, "integrator {int_k}: {worst}");
        assert!(a.iter().all(|x| x.is_finite()));
    }
    let _ = Group::Free;
}

/// Under an imposed strain rate (no prescribed stress) the observer's axial stress is the
/// Love-Weber `sigma_yy` of the contact forces, and `eta_meas` is it over the strain rate.
#[test]
fn strain_rate_axial_stress_is_love_weber() {
    let spec = specimen(60, 2);
    let mut sim = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .law(Exact::new(1.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Time(1.0)).unwrap())
        .loading(StrainRate::new(-1e-3).unwrap())
        .build()
        .unwrap();
    for _ in 0..5 {
        sim.step().unwrap();
    }
    let o = sim.observe().unwrap();
    assert!(o.stress[1][1] < 0.0, "compression: {:?}", o.stress);
    assert_eq!(o.axial_stress, o.stress[1][1]);
    assert_eq!(o.eta_meas, o.axial_stress / o.strain_rate);
    assert!(o.eta_meas > 0.3 && o.eta_meas < 1.2, "{}", o.eta_meas);
}
