//! Hard cases (model.md section 7): each stays stable or fails with a clear error.
//! Everything here runs in the default `cargo test` (a few seconds in the optimised test
//! profile).

use glam::DVec2;
use viscodem::contact::{ContactList, ContactRule, Corrected, Raw};
use viscodem::fabric::{FourierPsi, PsiPolicy};
use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, StepControl};
use viscodem::loading::{Gravity, StrainRate, Transmission, UniaxialStress};
use viscodem::scene::{disordered_packing, PackingParams, Specimen};
use viscodem::{Error, Group, ParticleStorage, Particles, Simulation};

fn small() -> Specimen {
    disordered_packing(&PackingParams {
        n: 200,
        sweeps: 150,
        ..PackingParams::default()
    })
    .unwrap()
}

fn pair(v: f64, m: f64) -> Particles {
    Particles::new(
        vec![DVec2::ZERO, DVec2::new(0.98, 0.0)],
        vec![DVec2::ZERO, DVec2::new(v, 0.0)],
        vec![0.5; 2],
        vec![m; 2],
        vec![Group::Free; 2],
    )
    .unwrap()
}

/// Stiff dashpots, `dt eta_hat / m` from 1 to 1e12: backward Euler gives the exact
/// discrete decay `u0 / (1 + k dt)^n` of the relative velocity, finite and never growing;
/// inertia-free under load gives a velocity that scales exactly as `1 / eta_hat`.
#[test]
fn stiff_dashpots_implicit() {
    let (m, dt, u0) = (1.0, 1.0, 0.3);
    for exp in [0, 3, 6, 9, 12] {
        let eta = 10f64.powi(exp) * m / dt;
        let k = 2.0 * eta / m;
        let mut sim = Simulation::builder(pair(u0, m))
            .rule(ContactRule::bonded())
            .law(Raw::constant(eta).unwrap())
            .integrator(BackwardEuler::new(dt).unwrap())
            .build()
            .unwrap();
        let mut expected = u0;
        for _ in 0..5 {
            sim.step().unwrap();
            expected /= 1.0 + k * dt;
            let v = sim.particles().velocities();
            let u = (v[1] - v[0]).x;
            assert!(u.is_finite() && u.abs() <= u0);
            // Cholesky is backward stable: the error is round-off times the condition.
            assert!(
                (u - expected).abs() <= 1e-14 * (1.0 + k * dt) * u0,
                "dt eta/m = 1e{exp}: {u} vs {expected}"
            );
            // Momentum is conserved to the round-off of a system of condition 1 + 2 k dt.
            assert!(((v[0] + v[1]).x - u0).abs() <= 1e-15 * (1.0 + k * dt) * u0);
        }
    }
    let spec = small();
    let mut rate = vec![];
    for exp in [0, 4, 8, 12] {
        let eta = 10f64.powi(exp);
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .law(Raw::constant(eta).unwrap())
            .integrator(InertiaFree::new(StepControl::Strain(1e-3)).unwrap())
            .loading(UniaxialStress::new(-1.0, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        for _ in 0..3 {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        assert!(o.dissipation >= 0.0 && o.strain_rate.is_finite());
        rate.push(o.strain_rate * eta);
    }
    for r in &rate {
        assert!(
            (r / rate[0] - 1.0).abs() < 1e-6,
            "strain rate x eta_hat: {rate:?}"
        );
    }
}

/// The specimen's bonds without those within `deg` degrees of the x axis (plus, if
/// `keep_one`, the removed one nearest to where the estimate is lowest), and the order-2
/// psi estimate of what is left.
fn without_sector(spec: &Specimen, deg: f64, keep_one: bool) -> (ContactList, FourierPsi) {
    let p = &spec.particles;
    let all = &spec.bonds;
    let lim = deg.to_radians();
    let pi = std::f64::consts::PI;
    let dir = |k: usize| {
        (p.positions()[all.second()[k] as usize] - p.positions()[all.first()[k] as usize])
            .normalize()
    };
    let ang = |k: usize| dir(k).y.atan2(dir(k).x).rem_euclid(pi);
    let (kept, removed): (Vec<usize>, Vec<usize>) =
        (0..all.len()).partition(|&k| ang(k).min(pi - ang(k)) > lim);
    let fit = |ks: &[usize]| {
        let normals: Vec<DVec2> = ks.iter().map(|&k| dir(k)).collect();
        FourierPsi::fit_unit_normals(&normals, 2, 2.0 * ks.len() as f64 / p.len() as f64).unwrap()
    };
    let mut ks = kept;
    if keep_one {
        let t = fit(&ks).minimum().0;
        let gap = |k: usize| {
            let d = (ang(k) - t).rem_euclid(pi);
            d.min(pi - d)
        };
        let best = removed
            .iter()
            .copied()
            .min_by(|&a, &b| gap(a).total_cmp(&gap(b)))
            .unwrap();
        ks.push(best);
    }
    let mut bonds = ContactList::default();
    for &k in &ks {
        bonds
            .push(
                all.first()[k] as usize,
                all.second()[k] as usize,
                all.touching()[k],
            )
            .unwrap();
    }
    let psi = fit(&ks);
    (bonds, psi)
}

/// psi near zero in a sector. Removing the contacts within 30 degrees of the x axis leaves
/// an order-2 estimate whose minimum is below 10 % of the isotropic value (measured 9.6 %
/// of `Z / 2 pi`, still positive): both policies run, every dashpot finite, positive and,
/// under the floor, bounded by it. Removing 50 degrees makes the estimate negative
/// (measured -16 % of `Z / 2 pi`; 40 degrees still leaves +1.3 %); with one contact kept
/// near the axis, where psi is negative, the error policy refuses with `PsiNotPositive`
/// (the policy applies at contacts: a negative value where no contact lies harms no
/// dashpot), and the floor policy runs.
#[test]
fn psi_near_zero_in_a_sector() {
    let spec = small();
    let p = &spec.particles;
    let build = |bonds: &ContactList, policy| {
        Simulation::builder(spec.particles.clone())
            .contacts(bonds.clone())
            .rule(ContactRule::bonded())
            .law(Corrected::new(1.0).unwrap().with_policy(policy).unwrap())
            // Without the contacts near the x axis the network is a mechanism in x: the
            // inertia-free limit is undefined (FloppyLoad), backward Euler is not.
            .integrator(BackwardEuler::new(1.0).unwrap())
            .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
            .build()
            .unwrap()
    };
    let f = 0.2;
    let check = |sim: &mut Simulation<Particles>, bonds: &ContactList, floor: Option<f64>| {
        for _ in 0..20 {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        let z = 2.0 * bonds.len() as f64 / p.len() as f64;
        let mean_mass = p.masses().iter().sum::<f64>() / p.len() as f64;
        let k = 2.0 * mean_mass * 8.0 / (5.0 * std::f64::consts::PI) / o.gamma;
        let c = sim.contacts();
        for (e, (l, t)) in c.eta_hat().iter().zip(c.lengths().iter().zip(c.touching())) {
            assert!(e.is_finite() && *e > 0.0);
            if let Some(f) = floor {
                let r = l.max(0.05 * t);
                assert!(*e <= 1.0001 * k / (r * r * f * z / (2.0 * std::f64::consts::PI)));
            }
        }
        assert!(o.dissipation > 0.0 && o.eta_meas.is_finite() && o.eta_meas > 0.0);
    };
    let (b30, psi30) = without_sector(&spec, 30.0, false);
    let iso = psi30.z() / (2.0 * std::f64::consts::PI);
    let min30 = psi30.minimum().1;
    assert!(
        min30 > 0.0 && min30 < 0.1 * iso,
        "min psi {min30} of iso {iso}"
    );
    check(&mut build(&b30, PsiPolicy::Error), &b30, None);
    check(&mut build(&b30, PsiPolicy::Floor(f)), &b30, Some(f));
    let (b50, psi50) = without_sector(&spec, 50.0, true);
    assert!(psi50.minimum().1 < 0.0);
    assert!(
        matches!(build(&b50, PsiPolicy::Error).step(), Err(Error::PsiNotPositive { value, .. }) if value <= 0.0)
    );
    check(&mut build(&b50, PsiPolicy::Floor(f)), &b50, Some(f));
}

/// 50 % compression: overlaps grow without bound (no springs), yet the `1/r^2` dashpots
/// keep every pair apart and the run finite, dissipation non-negative, `P = D`.
#[test]
fn half_compression_heavy_overlap() {
    let spec = small();
    let mut sim = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .law(
            Corrected::new(1.0)
                .unwrap()
                .with_policy(PsiPolicy::Floor(0.1))
                .unwrap(),
        )
        .integrator(InertiaFree::new(StepControl::Strain(5e-3)).unwrap())
        .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
        .build()
        .unwrap();
    while sim.strain() > -0.5 {
        sim.step().unwrap();
        assert!(sim.counters().steps < 1000);
    }
    let o = sim.observe().unwrap();
    let c = sim.contacts();
    let min_ratio = c
        .lengths()
        .iter()
        .zip(c.touching())
        .map(|(l, t)| l / t)
        .fold(f64::INFINITY, f64::min);
    assert!(
        min_ratio > 0.05,
        "closest pair at {min_ratio} of contact distance"
    );
    assert!(min_ratio < 0.8, "heavy overlap reached: {min_ratio}");
    assert!(
        o.dissipation >= 0.0 && ((o.external_power - o.dissipation) / o.dissipation).abs() < 0.02
    );
    assert!(o.eta_meas.is_finite() && o.eta_meas > 0.0);
}

/// Tension with a finite break ratio (2 %, no new contacts): bonds break until the
/// specimen tears; the inertia-free run then ends with `FloppyLoad` (measured: at 18.3 %
/// strain, when the torn network first sends 0.12 % of the power into the regularisation
/// drag) or `DisconnectedLoad` (it separated at 23 % before the floppy check existed),
/// never with an infinite velocity. (With new contacts on touch the
/// creeping specimen re-bonds as it necks and does not separate by 50 %.)
#[test]
fn tension_with_breaking_bonds_separates() {
    let spec = small();
    let mut sim = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .rule(ContactRule {
            break_ratio: Some(0.02),
            form_on_touch: false,
            ..ContactRule::default()
        })
        .law(Raw::constant(1.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Strain(1e-3)).unwrap())
        .loading(UniaxialStress::new(1e-4, Transmission::Platens).unwrap())
        .build()
        .unwrap();
    let err = loop {
        match sim.step() {
            Ok(_) => {
                assert!(sim.particles().velocities().iter().all(|v| v.is_finite()));
                assert!(sim.strain() < 0.3, "specimen did not separate by 30 %");
            }
            Err(e) => break e,
        }
    };
    assert!(sim.strain() > 0.15, "tore at {}", sim.strain());
    assert!(
        matches!(
            err,
            Error::DisconnectedLoad { .. } | Error::FloppyLoad { .. }
        ),
        "{err:?}"
    );
    assert!(sim.counters().contacts_broken > 0);
}

/// Polydisperse radii 1:5 run with all three integrators; the corrected affine tensor is
/// still within a few percent of 16/15 eta.
#[test]
fn polydisperse_one_to_five() {
    let spec = disordered_packing(&PackingParams {
        n: 200,
        sweeps: 150,
        polydispersity: 2.0 / 3.0,
        ..PackingParams::default()
    })
    .unwrap();
    let r = spec.particles.radii();
    let ratio =
        r.iter().cloned().fold(0.0, f64::max) / r.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(ratio > 4.0 && ratio <= 5.0, "radius ratio {ratio}");
    for which in 0..3 {
        let b = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .law(
                Corrected::new(1.0)
                    .unwrap()
                    .with_policy(PsiPolicy::Floor(0.1))
                    .unwrap(),
            )
            .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap());
        let mut sim = match which {
            0 => b
                .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
                .build()
                .unwrap(),
            1 => b
                .integrator(BackwardEuler::new(1.0).unwrap())
                .build()
                .unwrap(),
            _ => b
                .integrator(InertiaFree::new(StepControl::Strain(1e-3)).unwrap())
                .build()
                .unwrap(),
        };
        for _ in 0..200 {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        assert!(o.dissipation >= 0.0 && o.eta_meas.is_finite());
        assert!(
            (o.eta_affine * 15.0 / 16.0 - 1.0).abs() < 0.05,
            "eta_affine {}",
            o.eta_affine
        );
    }
}

/// An isolated particle and rattlers: unloaded ones stay at rest in the inertia-free
/// solve; an isolated particle that carries a load is a clear error.
#[test]
fn isolated_particles_and_rattlers() {
    let spec = small();
    let p = &spec.particles;
    let far = DVec2::new(1e3, 1e3);
    let extend = |g: Group| {
        let mut x = p.positions().to_vec();
        x.push(far);
        let mut v = p.velocities().to_vec();
        v.push(DVec2::ZERO);
        let mut r = p.radii().to_vec();
        r.push(0.5);
        let mut m = p.masses().to_vec();
        m.push(1.0);
        let mut gr = p.groups().to_vec();
        gr.push(g);
        Particles::new(x, v, r, m, gr).unwrap()
    };
    let mut sim = Simulation::builder(extend(Group::Free))
        .contacts(spec.bonds.clone())
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Strain(1e-3)).unwrap())
        .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
        .build()
        .unwrap();
    for _ in 0..10 {
        sim.step().unwrap();
    }
    assert_eq!(*sim.particles().velocities().last().unwrap(), DVec2::ZERO);
    // Row forces load the row's rattlers one by one: a loaded mechanism, refused.
    let mut rows = Simulation::builder(extend(Group::Free))
        .contacts(spec.bonds.clone())
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Strain(1e-3)).unwrap())
        .loading(UniaxialStress::new(-1e-4, Transmission::RowForces).unwrap())
        .build()
        .unwrap();
    assert!(matches!(rows.step(), Err(Error::FloppyLoad { fraction }) if fraction > 0.99));
    let o = sim.observe().unwrap();
    assert!(o.rattlers >= 1);
    // Under gravity with the platens held (zero strain rate) the specimen is supported,
    // but the isolated particle is loaded and unsupported: DisconnectedLoad.
    let mut sim = Simulation::builder(extend(Group::Free))
        .contacts(spec.bonds.clone())
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Time(1.0)).unwrap())
        .loading(StrainRate::new(0.0).unwrap())
        .loading(Gravity::new(DVec2::new(0.0, -1e-3)).unwrap())
        .build()
        .unwrap();
    assert!(
        matches!(sim.step(), Err(Error::DisconnectedLoad { particle, size: 1, .. }) if particle == p.len())
    );
}

/// A specimen with one contact: two disks, one in each platen, pulled apart by the
/// stress `s` over the width `w`: the relative velocity is `s w / eta_hat` exactly.
#[test]
fn one_contact_specimen() {
    let p = Particles::new(
        vec![DVec2::ZERO, DVec2::new(0.0, 0.98)],
        vec![DVec2::ZERO; 2],
        vec![0.5; 2],
        vec![1.0; 2],
        vec![Group::Bottom, Group::Top],
    )
    .unwrap();
    let (s, eta) = (0.01, 2.0);
    for platens in [true, false] {
        let t = if platens {
            Transmission::Platens
        } else {
            Transmission::RowForces
        };
        let mut sim = Simulation::builder(p.clone())
            .rule(ContactRule::bonded())
            .law(Raw::constant(eta).unwrap())
            .integrator(InertiaFree::new(StepControl::Time(0.1)).unwrap())
            .loading(UniaxialStress::new(s, t).unwrap())
            .build()
            .unwrap();
        sim.step().unwrap();
        let v = sim.particles().velocities();
        let w = 1.0; // envelope width of two stacked disks of radius 0.5
        approx::assert_relative_eq!((v[1] - v[0]).y, s * w / eta, max_relative = 1e-6);
        // The rigid translation is a zero mode held by the 1e-9 regularisation: it carries
        // round-off amplified by the condition ~1/eps (measured 1.2e-7 of the motion).
        assert!((v[0] + v[1]).length() < 1e-6 * (v[1] - v[0]).length());
    }
}

/// Coincident centres are refused; nearly coincident ones (above the tolerance) run, the
/// corrected law's floor on `r` keeping their dashpot finite.
#[test]
fn coincident_and_nearly_coincident_centres() {
    let mk = |d: f64| {
        Particles::new(
            vec![DVec2::ZERO, DVec2::new(d, 0.0)],
            vec![DVec2::ZERO, DVec2::new(0.0, 0.0)],
            vec![0.5; 2],
            vec![1.0; 2],
            vec![Group::Bottom, Group::Top],
        )
    };
    assert!(matches!(
        mk(0.0),
        Err(Error::CoincidentCentres { i: 0, j: 1, .. })
    ));
    assert!(matches!(mk(1e-8), Err(Error::CoincidentCentres { .. })));
    let p = mk(1e-5).unwrap();
    let mut sim = Simulation::builder(p)
        .law(Corrected::new(1.0).unwrap().with_order(0).unwrap())
        .integrator(BackwardEuler::new(1.0).unwrap())
        .loading(UniaxialStress::new(1e-3, Transmission::Platens).unwrap())
        .build()
        .unwrap();
    for _ in 0..10 {
        sim.step().unwrap();
    }
    let e = sim.contacts().eta_hat()[0];
    assert!(e.is_finite() && e > 0.0);
    assert!(sim.particles().velocities().iter().all(|v| v.is_finite()));
}

/// Non-finite input mid-run is rejected with the offending particle.
#[test]
fn non_finite_input_mid_run() {
    let spec = small();
    let mut sim = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .law(Raw::constant(1.0).unwrap())
        .build()
        .unwrap();
    sim.step().unwrap();
    let bad = 17;
    let r = sim.modify_particles(|p| {
        let v = p.velocities().to_vec();
        let mut v2 = v.clone();
        v2[bad] = DVec2::new(f64::NAN, 0.0);
        *p = Particles::new(
            p.positions().to_vec(),
            v2,
            p.radii().to_vec(),
            p.masses().to_vec(),
            p.groups().to_vec(),
        )
        .unwrap_or_else(|_| p.clone());
    });
    // Particles::new itself refuses the NaN, so the storage is unchanged: still valid.
    assert!(r.is_ok());
    assert!(Particles::new(
        vec![DVec2::new(f64::NAN, 0.0)],
        vec![DVec2::ZERO],
        vec![0.5],
        vec![1.0],
        vec![Group::Free]
    )
    .is_err());
    let r = sim.modify_particles(|p| {
        let (_, v) = {
            let s = p.split_mut();
            (s.x, s.v)
        };
        v[bad].y = f64::INFINITY;
    });
    assert!(matches!(r, Err(Error::InvalidParticle { index, .. }) if index == bad));
}

/// Factor reuse (conjugate gradients preconditioned by an earlier factor) gives the direct
/// solution to the requested tolerance and does replace factorisations.
#[test]
fn factor_reuse_matches_direct_solves() {
    let spec = small();
    let run = |reuse: bool| {
        let integ = InertiaFree::new(StepControl::Strain(1e-3)).unwrap();
        let integ = if reuse {
            integ.with_factor_reuse(1e-10).unwrap()
        } else {
            integ
        };
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .law(Corrected::new(1.0).unwrap())
            .integrator(integ)
            .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        for _ in 0..50 {
            sim.step().unwrap();
        }
        (sim.observe().unwrap().eta_meas, sim.solver_stats().unwrap())
    };
    let (direct, sd) = run(false);
    let (reused, sr) = run(true);
    assert_eq!(sd.reused_factor_solves, 0);
    assert!(
        sr.reused_factor_solves > 0 && sr.numeric < sd.numeric,
        "{sr:?}"
    );
    assert!((reused / direct - 1.0).abs() < 1e-8, "{reused} vs {direct}");
}
