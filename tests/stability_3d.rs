//! Hard cases in 3D (model.md section 7, the spheres issue): each stays stable or fails
//! with a clear error, as tests/stability.rs checks in 2D, plus the two that spheres
//! bring: a nearly floppy surface sphere (the step control bounds every particle's
//! displacement) and a stray sphere (it does not set the envelope behind the stress).

use glam::DVec3;
use viscodem::contact::{ContactList, ContactRule, Corrected, Raw};
use viscodem::fabric::{PsiPolicy, SphericalPsi};
use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, StepControl};
use viscodem::loading::{Gravity, StrainRate, Transmission, UniaxialStress};
use viscodem::scene::{fcc_lattice, sphere_packing, PackingParams, Specimen};
use viscodem::{Error, Group, ParticleStorage, Particles, Simulation, D3};

fn small() -> Specimen<D3> {
    sphere_packing(&PackingParams {
        n: 300,
        phi: 0.66,
        stages: 20,
        sweeps: 150,
        ..PackingParams::default()
    })
    .unwrap()
}

fn pair(v: f64, m: f64) -> Particles<D3> {
    Particles::new(
        vec![DVec3::ZERO, DVec3::new(0.0, 0.0, 0.98)],
        vec![DVec3::ZERO, DVec3::new(0.0, 0.0, v)],
        vec![0.5; 2],
        vec![m; 2],
        vec![Group::Free; 2],
    )
    .unwrap()
}

/// The FCC block of 3 x 3 x 4 cells (144 spheres) with one more sphere on its +x face,
/// bonded only to three face sites around it, `delta` outside their plane: its three
/// bonds are nearly coplanar, so it is nearly floppy along x. Returns the specimen and
/// the sphere's index.
fn block_with_floppy_sphere(delta: f64) -> (Particles<D3>, ContactList<D3>, usize) {
    let spec = fcc_lattice(3, 3, 4, 0.5, 0.98, 1.0, 0.0, 1).unwrap();
    let p = &spec.particles;
    let x = p.positions();
    let xmax = x.iter().map(|q| q.x).fold(f64::NEG_INFINITY, f64::max);
    let face: Vec<usize> = (0..x.len()).filter(|&i| x[i].x > xmax - 1e-9).collect();
    let (yc, zc) = (
        face.iter().map(|&i| x[i].y).sum::<f64>() / face.len() as f64,
        face.iter().map(|&i| x[i].z).sum::<f64>() / face.len() as f64,
    );
    // Three face sites around the face's centre, about 1.4 from it, 120 degrees apart.
    let mut tri = vec![];
    for k in 0..3 {
        let t = 2.0 * std::f64::consts::PI * k as f64 / 3.0;
        let target = (yc + 1.4 * t.cos(), zc + 1.4 * t.sin());
        let best = *face
            .iter()
            .min_by(|&&a, &&b| {
                let d = |i: usize| (x[i].y - target.0).hypot(x[i].z - target.1);
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        tri.push(best);
    }
    let c = tri.iter().fold(DVec3::ZERO, |s, &i| s + x[i]) / 3.0;
    let s = c + DVec3::new(delta, 0.0, 0.0);
    let mut xs = x.to_vec();
    xs.push(s);
    let mut v = p.velocities().to_vec();
    v.push(DVec3::ZERO);
    let mut r = p.radii().to_vec();
    r.push(0.5);
    let mut m = p.masses().to_vec();
    m.push(p.masses()[0]);
    let mut g = p.groups().to_vec();
    g.push(Group::Free);
    let k = xs.len() - 1;
    let mut bonds = spec.bonds.clone();
    for &i in &tri {
        bonds.push(i, k, 1.0).unwrap();
    }
    (Particles::new(xs, v, r, m, g).unwrap(), bonds, k)
}

/// A nearly floppy surface sphere (three nearly coplanar bonds) moves far faster than
/// the platens in an inertia-free step. With the step chosen from the platen strain alone
/// (the bound off) it moves 32 times faster than the platens and jumps 1.5 radii in one
/// step (measured); with the default bound
/// ([`viscodem::integrate::DISPLACEMENT_BOUND`], half a radius) no particle moves
/// more than that, the step is counted as limited, and the platens still advance.
#[test]
fn nearly_floppy_surface_sphere_is_bounded() {
    let (p, bonds, k) = block_with_floppy_sphere(0.001);
    let build = |integ: InertiaFree| {
        Simulation::builder(p.clone())
            .contacts(bonds.clone())
            .rule(ContactRule::bonded())
            .law(Raw::constant(1.0).unwrap())
            .integrator(integ)
            .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
            .build()
            .unwrap()
    };
    let de = 5e-3;
    let control = || InertiaFree::new(StepControl::Strain(de)).unwrap();
    let mut free = build(control().with_displacement_bound(f64::INFINITY).unwrap());
    let x0 = free.particles().positions().to_vec();
    free.step().unwrap();
    let o = free.observe().unwrap();
    let v = free.particles().velocities();
    let platen = (o.strain_rate * o.height).abs();
    let ratio = v[k].length() / platen;
    let jump = (free.particles().positions()[k] - x0[k]).length() / 0.5;
    eprintln!("floppy sphere: {ratio:.0} x the platen speed, jump {jump:.2} radii");
    assert!(ratio > 20.0, "{ratio}");
    assert!(jump > 1.0, "{jump}");
    assert_eq!(free.counters().displacement_limited_steps, 0);

    let mut bounded = build(control());
    for step in 0..5 {
        let limited = bounded.counters().displacement_limited_steps;
        let before = bounded.particles().positions().to_vec();
        let h0 = bounded.observe().unwrap().height;
        bounded.step().unwrap();
        let after = bounded.particles().positions();
        let largest = before
            .iter()
            .zip(after)
            .map(|(a, b)| (*b - *a).length() / 0.5)
            .fold(0.0, f64::max);
        assert!(
            largest <= 0.5 * (1.0 + 1e-12),
            "step {step}: {largest} radii"
        );
        let h1 = bounded.observe().unwrap().height;
        assert!(h1 < h0, "the platens advance");
        assert_eq!(
            bounded.last_step().displacement_limited,
            bounded.counters().displacement_limited_steps > limited
        );
    }
    // The first step is limited; by then the sphere has left the plane of its bonds
    // (half a radius against `delta` = 0.001) and moves with the block.
    assert_eq!(bounded.counters().displacement_limited_steps, 1);
    assert!(matches!(
        InertiaFree::new(StepControl::Strain(de))
            .unwrap()
            .with_displacement_bound(0.0),
        Err(Error::OutOfRange { .. })
    ));
}

/// A stray sphere does not set the envelope: the floppy sphere of the test above, moved
/// 10 diameters off the face, leaves the width, the cross-section, `gamma` and so the
/// applied force and `eta_meas` of the block as they are without it.
#[test]
fn stray_sphere_does_not_set_the_envelope() {
    let (p, bonds, k) = block_with_floppy_sphere(0.01);
    let mut xs = p.positions().to_vec();
    let without = viscodem::measure::Extent::<D3>::of(&xs[..k], &p.radii()[..k]);
    xs[k].x += 10.0;
    let p = Particles::new(
        xs,
        p.velocities().to_vec(),
        p.radii().to_vec(),
        p.masses().to_vec(),
        p.groups().to_vec(),
    )
    .unwrap();
    let mut sim = Simulation::builder(p.clone())
        .contacts(bonds)
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Strain(1e-3)).unwrap())
        .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
        .build()
        .unwrap();
    let o = sim.observe().unwrap();
    assert_eq!(o.width, without.width());
    approx::assert_relative_eq!(o.area, without.area(), max_relative = 1e-15);
    let bounding = viscodem::measure::Extent::<D3>::bounding(p.positions(), p.radii());
    assert!(bounding.area() > 3.0 * o.area);
    sim.step().unwrap();
    let o = sim.observe().unwrap();
    assert!(o.eta_meas.is_finite() && o.eta_meas > 0.0);
}

/// Stiff dashpots in 3D, `dt eta_hat / m` from 1 to 1e12: backward Euler gives the exact
/// discrete decay `u0 / (1 + k dt)^n` of the relative velocity of a sphere pair; the
/// inertia-free strain rate of a sphere packing scales exactly as `1 / eta_hat`.
#[test]
fn stiff_dashpots_implicit_3d() {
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
            let u = (v[1] - v[0]).z;
            assert!(u.is_finite() && u.abs() <= u0);
            assert!(
                (u - expected).abs() <= 1e-14 * (1.0 + k * dt) * u0,
                "dt eta/m = 1e{exp}: {u} vs {expected}"
            );
            assert!(((v[0] + v[1]).z - u0).abs() <= 1e-15 * (1.0 + k * dt) * u0);
            assert!((v[0] + v[1]).x.abs() + (v[0] + v[1]).y.abs() == 0.0);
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

/// The bonds of `spec` without those within `deg` degrees of the x axis (plus, with
/// `keep_one`, the removed one nearest to where the estimate is lowest), and the order-2
/// spherical-harmonic estimate of what is left.
fn without_cone(spec: &Specimen<D3>, deg: f64, keep_one: bool) -> (ContactList<D3>, SphericalPsi) {
    let p = &spec.particles;
    let all = &spec.bonds;
    let cos_lim = deg.to_radians().cos();
    let dir = |k: usize| {
        (p.positions()[all.second()[k] as usize] - p.positions()[all.first()[k] as usize])
            .normalize()
    };
    let (kept, removed): (Vec<usize>, Vec<usize>) =
        (0..all.len()).partition(|&k| dir(k).x.abs() < cos_lim);
    let fit = |ks: &[usize]| {
        let normals: Vec<DVec3> = ks.iter().map(|&k| dir(k)).collect();
        SphericalPsi::fit_unit_normals(&normals, 2, 2.0 * ks.len() as f64 / p.len() as f64).unwrap()
    };
    let mut ks = kept;
    if keep_one {
        let t = fit(&ks).minimum().0;
        let best = removed
            .iter()
            .copied()
            .max_by(|&a, &b| dir(a).dot(t).abs().total_cmp(&dir(b).dot(t).abs()))
            .unwrap();
        ks.push(best);
    }
    let mut bonds = ContactList::<D3>::empty();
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

/// psi near zero in a cone: without the bonds within 25 degrees of the x axis the
/// order-2 estimate's minimum over the whole sphere is 12.5 % of the isotropic `Z / 4 pi`
/// (measured; 30 degrees already make it negative, -6 %); both policies run, every
/// dashpot finite and positive, and the floor caps the largest. Without those within 50
/// degrees the estimate is negative along x (-11 %); with one bond kept there the error
/// policy refuses with `PsiNotPositive` and the floor policy runs.
#[test]
fn psi_near_zero_in_a_cone() {
    let spec = small();
    let build = |bonds: &ContactList<D3>, policy| {
        Simulation::builder(spec.particles.clone())
            .contacts(bonds.clone())
            .rule(ContactRule::bonded())
            .law(Corrected::new(1.0).unwrap().with_policy(policy).unwrap())
            // Without the bonds near the x axis the network is nearly a mechanism in x:
            // backward Euler, whose mass term keeps it defined.
            .integrator(BackwardEuler::new(1.0).unwrap())
            .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
            .build()
            .unwrap()
    };
    let check = |sim: &mut Simulation<Particles<D3>, D3>| {
        for _ in 0..10 {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        let c = sim.contacts();
        assert!(c.eta_hat().iter().all(|e| e.is_finite() && *e > 0.0));
        assert!(o.dissipation > 0.0 && o.eta_meas.is_finite() && o.eta_meas > 0.0);
        c.eta_hat().iter().cloned().fold(0.0, f64::max)
    };
    let (b30, psi30) = without_cone(&spec, 25.0, false);
    let iso = psi30.z() / (4.0 * std::f64::consts::PI);
    let min30 = psi30.minimum().1;
    eprintln!("25 degrees: min psi {:.3} of iso", min30 / iso);
    assert!(
        min30 > 0.0 && min30 < 0.2 * iso,
        "min psi {min30} of iso {iso}"
    );
    let e_err = check(&mut build(&b30, PsiPolicy::Error));
    let e_floor = check(&mut build(&b30, PsiPolicy::Floor(0.6)));
    assert!(
        e_floor < e_err,
        "the floor caps the largest dashpot: {e_floor} {e_err}"
    );
    let (b50, psi50) = without_cone(&spec, 50.0, true);
    eprintln!("50 degrees: min psi {:.3} of iso", psi50.minimum().1 / iso);
    assert!(psi50.minimum().1 < 0.0);
    assert!(matches!(
        build(&b50, PsiPolicy::Error).step(),
        Err(Error::PsiNotPositive { value, .. }) if value <= 0.0
    ));
    check(&mut build(&b50, PsiPolicy::Floor(0.2)));
}

/// 50 % compression of a sphere packing: overlaps grow without bound (no springs), yet
/// the `1/r^2` dashpots keep every pair apart (measured: the closest pair at 0.56 of its
/// contact distance, `Z` from 7.6 to 9.7) and the run finite, `P = D + R` to round-off.
#[test]
fn half_compression_heavy_overlap_3d() {
    let spec = small();
    let mut sim = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .law(
            Corrected::new(1.0)
                .unwrap()
                .with_policy(PsiPolicy::Floor(0.1))
                .unwrap(),
        )
        .integrator(InertiaFree::new(StepControl::Strain(1e-2)).unwrap())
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
    eprintln!(
        "closest pair at {min_ratio:.3} of the contact distance, Z = {:.2}",
        o.coordination
    );
    assert!(min_ratio > 0.05, "closest pair at {min_ratio}");
    assert!(min_ratio < 0.8, "heavy overlap reached: {min_ratio}");
    assert!(
        ((o.external_power - o.dissipation - o.regularisation_dissipation) / o.dissipation).abs()
            < 1e-6
    );
    assert!(o.eta_meas.is_finite() && o.eta_meas > 0.0);
}

/// Tension with a finite break ratio (2 %, no new contacts): bonds break until the
/// packing tears, and the inertia-free run ends with `FloppyLoad` or `DisconnectedLoad`,
/// never with an infinite velocity (measured: `FloppyLoad` at 25.3 % strain, 0.2 % of the
/// power in the regularisation drag).
#[test]
fn tension_with_breaking_bonds_separates_3d() {
    let spec = small();
    let mut sim = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .rule(ContactRule {
            break_ratio: Some(0.02),
            form_on_touch: false,
            ..ContactRule::default()
        })
        .law(Raw::constant(1.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Strain(2e-3)).unwrap())
        .loading(UniaxialStress::new(1e-4, Transmission::Platens).unwrap())
        .build()
        .unwrap();
    let err = loop {
        match sim.step() {
            Ok(_) => {
                assert!(sim.particles().velocities().iter().all(|v| v.is_finite()));
                assert!(sim.strain() < 0.5, "did not separate by 50 %");
            }
            Err(e) => break e,
        }
    };
    eprintln!("tore at {:.3} strain: {err:?}", sim.strain());
    assert!(sim.strain() > 0.02, "tore at {}", sim.strain());
    assert!(
        matches!(
            err,
            Error::DisconnectedLoad { .. } | Error::FloppyLoad { .. }
        ),
        "{err:?}"
    );
    assert!(sim.counters().contacts_broken > 0);
}

/// Radii 1:5 with all three integrators: the corrected affine response stays within a
/// few percent of `eta` (eq. 8 with `nu = 1/4` in 3D).
#[test]
fn polydisperse_one_to_five_3d() {
    let spec = sphere_packing(&PackingParams {
        n: 300,
        phi: 0.62,
        stages: 20,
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
                .build(),
            1 => b.integrator(BackwardEuler::new(1.0).unwrap()).build(),
            _ => b
                .integrator(InertiaFree::new(StepControl::Strain(1e-3)).unwrap())
                .build(),
        }
        .unwrap();
        for _ in 0..100 {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        assert!(o.dissipation >= 0.0 && o.eta_meas.is_finite());
        assert!(
            (o.eta_affine - 1.0).abs() < 0.05,
            "eta_affine {}",
            o.eta_affine
        );
    }
}

/// An isolated sphere and rattlers: unloaded ones stay at rest in the inertia-free
/// solve; an isolated sphere under gravity is a clear error.
#[test]
fn isolated_spheres_and_rattlers() {
    let spec = small();
    let p = &spec.particles;
    let far = DVec3::splat(1e3);
    let mut x = p.positions().to_vec();
    x.push(far);
    let mut v = p.velocities().to_vec();
    v.push(DVec3::ZERO);
    let mut r = p.radii().to_vec();
    r.push(0.5);
    let mut m = p.masses().to_vec();
    m.push(1.0);
    let mut g = p.groups().to_vec();
    g.push(Group::Free);
    let extended = Particles::new(x, v, r, m, g).unwrap();
    let mut sim = Simulation::builder(extended.clone())
        .contacts(spec.bonds.clone())
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Strain(1e-3)).unwrap())
        .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
        .build()
        .unwrap();
    for _ in 0..5 {
        sim.step().unwrap();
    }
    assert_eq!(*sim.particles().velocities().last().unwrap(), DVec3::ZERO);
    assert!(sim.observe().unwrap().rattlers >= 1);
    let mut sim = Simulation::builder(extended)
        .contacts(spec.bonds.clone())
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Time(1.0)).unwrap())
        .loading(StrainRate::new(0.0).unwrap())
        .loading(Gravity::new(DVec3::new(0.0, 0.0, -1e-3)).unwrap())
        .build()
        .unwrap();
    assert!(matches!(
        sim.step(),
        Err(Error::DisconnectedLoad { particle, size: 1, .. }) if particle == p.len()
    ));
}

/// Coincident sphere centres are refused; nearly coincident ones run, the corrected
/// law's floor on `r` keeping their dashpot finite.
#[test]
fn coincident_and_nearly_coincident_centres_3d() {
    let mk = |d: f64| {
        Particles::new(
            vec![DVec3::ZERO, DVec3::new(0.0, 0.0, d)],
            vec![DVec3::ZERO; 2],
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
    let mut sim = Simulation::builder(mk(1e-5).unwrap())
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

/// Non-finite input is refused with the offending sphere.
#[test]
fn non_finite_input_3d() {
    let spec = small();
    assert!(matches!(
        Particles::new(
            vec![DVec3::new(0.0, f64::NAN, 0.0)],
            vec![DVec3::ZERO],
            vec![0.5],
            vec![1.0],
            vec![Group::Free]
        ),
        Err(Error::InvalidParticle { index: 0, .. })
    ));
    let mut sim = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .law(Raw::constant(1.0).unwrap())
        .build()
        .unwrap();
    sim.step().unwrap();
    let bad = 17;
    let r = sim.modify_particles(|p| {
        p.split_mut().v[bad].z = f64::INFINITY;
    });
    assert!(matches!(r, Err(Error::InvalidParticle { index, .. }) if index == bad));
    let r = sim.modify_particles(|p| {
        p.split_mut().x[bad].x = f64::NAN;
    });
    assert!(matches!(r, Err(Error::InvalidParticle { index, .. }) if index == bad));
}

/// The iterative solver (Jacobi-preconditioned conjugate gradients, no factorisation)
/// gives the direct solution to its tolerance (`eta_meas` to 1e-8, the velocities but
/// for the rigid-body zero modes to 1e-4), never factorises, warm-starts (later steps
/// take fewer iterations than the first), and a budget too small to converge is a clear
/// error, not an inexact velocity.
#[test]
fn iterative_solver_matches_the_direct_one() {
    let spec = small();
    let run = |iterative: Option<usize>| {
        let mut integ = InertiaFree::new(StepControl::Strain(2e-3)).unwrap();
        if let Some(budget) = iterative {
            integ = integ.with_iterative_solver(1e-10, budget).unwrap();
        }
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .law(Corrected::new(1.0).unwrap())
            .integrator(integ)
            .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        let mut iterations = vec![];
        for _ in 0..10 {
            sim.step()?;
            iterations.push(sim.solver_stats().unwrap().cg_iterations);
        }
        Ok::<_, Error>((
            sim.observe().unwrap().eta_meas,
            sim.particles().velocities().to_vec(),
            sim.solver_stats().unwrap(),
            iterations,
        ))
    };
    let (direct, vd, sd, _) = run(None).unwrap();
    let (iter, vi, si, its) = run(Some(10_000)).unwrap();
    assert_eq!(
        (si.numeric, si.factor_entries, si.iterative_solves),
        (0, 0, 10)
    );
    assert!(sd.numeric >= 10);
    assert!((iter / direct - 1.0).abs() < 1e-8, "{iter} vs {direct}");
    // Velocities: the residual bounds the error in the energy norm; a nearly floppy
    // sphere's velocity (its stiffness near the 1e-9 regularisation) is set to a looser
    // relative accuracy, the bulk's to the tolerance.
    let rms = |v: &mut dyn Iterator<Item = f64>| {
        let (s, n) = v.fold((0.0, 0.0), |(s, n), x| (s + x * x, n + 1.0));
        (s / n).sqrt()
    };
    let scale = rms(&mut vd.iter().map(|v| v.length()));
    // Less the rigid-body part of the difference: the specimen's translations across
    // the platens and its rotation about z are zero modes held only by the 1e-9
    // regularisation, which no load excites and the residual does not see; they drift
    // within the tolerance and change no relative velocity.
    let x = spec.particles.positions();
    let d: Vec<DVec3> = vd.iter().zip(&vi).map(|(a, b)| *a - *b).collect();
    let l = viscodem::measure::affine_fit(x, &d);
    let w = |p: DVec3| {
        DVec3::new(
            0.5 * ((l[0][1] - l[1][0]) * p.y + (l[0][2] - l[2][0]) * p.z),
            0.5 * ((l[1][0] - l[0][1]) * p.x + (l[1][2] - l[2][1]) * p.z),
            0.5 * ((l[2][0] - l[0][2]) * p.x + (l[2][1] - l[1][2]) * p.y),
        )
    };
    let rigid: Vec<DVec3> = x.iter().map(|p| w(*p)).collect();
    let mean = d
        .iter()
        .zip(&rigid)
        .fold(DVec3::ZERO, |m, (a, r)| m + (*a - *r))
        / d.len() as f64;
    let mut errs: Vec<f64> = d
        .iter()
        .zip(&rigid)
        .map(|(a, r)| (*a - *r - mean).length())
        .collect();
    let e_rms = rms(&mut errs.iter().copied());
    errs.sort_by(f64::total_cmp);
    let median = errs[errs.len() / 2];
    eprintln!(
        "velocity error: rms {:.1e}, median {:.1e}, largest {:.1e} of rms {scale:.1e}",
        e_rms,
        median,
        errs[errs.len() - 1]
    );
    // The residual 1e-10 times the network's condition number (order 1e5 for 300
    // spheres): measured rms 4.5e-5 of the velocities, largest 3.2e-4.
    assert!(
        e_rms < 2e-4 * scale && errs[errs.len() - 1] < 2e-3 * scale,
        "{e_rms} of {scale}"
    );
    let first = its[0];
    let later = (its[9] - its[8]).max(its[8] - its[7]);
    assert!(later < first, "warm start: first {first}, later {later}");
    assert!(matches!(
        run(Some(2)),
        Err(Error::NotConverged { iterations: 2, .. })
    ));
    assert!(matches!(
        InertiaFree::new(StepControl::Strain(1e-3))
            .unwrap()
            .with_iterative_solver(1.0, 10),
        Err(Error::OutOfRange { .. })
    ));
    assert!(matches!(
        InertiaFree::new(StepControl::Strain(1e-3))
            .unwrap()
            .with_iterative_solver(1e-8, 0),
        Err(Error::InvalidCount { .. })
    ));
}
