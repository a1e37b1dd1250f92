//! Tangential dashpots in bounded specimens: objective (particle spins), in all three
//! integrators, and the affine response of docs/theory.md on a lattice.

use glam::DVec2;
use viscodem::contact::{ContactLaw, Raw, Tangential};
use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, Integrator, StepControl};
use viscodem::loading::{Transmission, UniaxialStress};
use viscodem::scene::{disordered_packing, hex_lattice, PackingParams};
use viscodem::{Error, ParticleStorage, Simulation};

fn tangential(beta: f64) -> Tangential<Raw> {
    Tangential::new(Raw::constant(1.0).unwrap(), beta).unwrap()
}

fn packing() -> viscodem::scene::Specimen {
    disordered_packing(&PackingParams {
        n: 200,
        sweeps: 100,
        ..PackingParams::default()
    })
    .unwrap()
}

/// A rigid rotation of the whole assembly, `v = Omega perp(x - c)` with every spin at
/// `Omega`, produces no contact force: the observed dissipation and stress are zero to
/// round-off, and explicit and backward Euler steps keep the rotation (no force changes
/// any velocity or spin). With the spins left at zero the same translational field
/// dissipates: the test would catch a non-objective dashpot.
#[test]
fn rigid_rotation_produces_no_force() {
    let spec = packing();
    let omega = 0.7;
    let centre = DVec2::new(3.0, -1.0);
    let integrators: Vec<(&str, Box<dyn Integrator>)> = vec![
        ("explicit", Box::new(Explicit::fixed(1e-4).unwrap())),
        (
            "backward Euler",
            Box::new(BackwardEuler::new(1e-2).unwrap()),
        ),
    ];
    for (name, integ) in integrators {
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .law(tangential(0.5))
            .integrator_boxed(integ)
            .build()
            .unwrap();
        assert!(sim.spins().is_some());
        sim.modify_particles(|p| {
            let k = p.split_mut();
            for (v, x) in k.v.iter_mut().zip(k.x.iter()) {
                *v = (*x - centre).perp() * omega;
            }
        })
        .unwrap();
        // Spins at zero: the translational field alone shears every contact.
        let o = sim.observe().unwrap();
        let speed2 = o.kinetic_energy;
        assert!(o.dissipation > 1e-3 * speed2, "{name}: {}", o.dissipation);
        sim.modify_spins(|w| w.fill(omega)).unwrap();
        let o = sim.observe().unwrap();
        let scale: f64 = sim.contacts().eta_hat().iter().sum::<f64>() * omega * omega * 100.0;
        assert!(
            o.dissipation.abs() < 1e-13 * scale,
            "{name}: {}",
            o.dissipation
        );
        for s in o.stress.iter().flatten() {
            assert!(s.abs() < 1e-13 * omega * 10.0, "{name}: stress {s}");
        }
        // One step: both schemes evaluate the dashpots at the start configuration, where
        // the field is rigid, so no velocity or spin changes. (Later steps see the
        // positions advanced along straight lines, which stretches the assembly by
        // `O(Omega dt)^2`: that is the scheme, not the dashpots.)
        let v0 = sim.particles().velocities().to_vec();
        sim.step().unwrap();
        let mut worst: f64 = 0.0;
        for (v, v0) in sim.particles().velocities().iter().zip(&v0) {
            worst = worst.max((*v - *v0).length());
        }
        assert!(worst < 1e-12, "{name}: velocities changed by {worst}");
        for w in sim.spins().unwrap() {
            assert!((w - omega).abs() < 1e-12, "{name}: spin {w}");
        }
    }
    // A scene without tangential dashpots has no spins.
    let mut plain = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .law(Raw::constant(1.0).unwrap())
        .build()
        .unwrap();
    assert!(plain.spins().is_none());
    assert!(matches!(
        plain.modify_spins(|w| w.fill(1.0)),
        Err(Error::UnsupportedEffect { .. })
    ));
}

fn lattice_run(beta: Option<f64>, integ: Box<dyn Integrator>, steps: usize) -> (f64, f64) {
    let spec = hex_lattice(20, 24, 0.5, 0.98, 1.0, 0.0, 1).unwrap();
    let law: Box<dyn ContactLaw> = match beta {
        None => Box::new(Raw::constant(1.0).unwrap()),
        Some(b) => Box::new(tangential(b)),
    };
    let mut sim = Simulation::builder(spec.particles.clone())
        .law_boxed(law)
        .integrator_boxed(integ)
        .loading(UniaxialStress::new(1e-6, Transmission::Platens).unwrap())
        .build()
        .unwrap();
    for _ in 0..steps {
        sim.step().unwrap();
    }
    let o = sim.observe().unwrap();
    assert!(o.strain.abs() < 1e-3, "{}", o.strain);
    (o.eta_meas, o.lateral_ratio)
}

/// A bounded hexagonal lattice (20 x 24 disks, bonds to touching neighbours) with
/// tangential dashpots `beta = 0.4` under uniaxial stress between platens, with each
/// integrator. A lattice relaxes affinely and its 4th-order fabric is isotropic, so by
/// docs/theory.md the response relative to normal dashpots alone is
/// `3 (1 + beta) / (3 + beta)` in viscosity and `3 (1 - beta) / (3 + beta)` in lateral
/// ratio. The free surfaces lower both responses alike (measured: -5.4 % against the
/// interior value `8 lambda0 / 3` at this size, -1.4 % at 80 x 96 disks, for either
/// `beta`), so the ratios hold to 0.5 % (measured: 0.37 % and 0.24 %). Explicit and
/// backward Euler, run into the creeping regime (10,000 steps; 5 steps of 100 s), agree with
/// the inertia-free step to 0.5 % (measured: 0.04 % and 0.1 %; the residue is the strain
/// they accumulate on the way, 3e-4).
#[test]
fn lattice_with_tangential_dashpots_relaxes_affinely() {
    let beta = 0.4;
    let if_step = || Box::new(InertiaFree::new(StepControl::Strain(1e-5)).unwrap());
    let (eta0, lat0) = lattice_run(None, if_step(), 1);
    let (eta, lat) = lattice_run(Some(beta), if_step(), 1);
    let want_eta = 3.0 * (1.0 + beta) / (3.0 + beta);
    let want_lat = 3.0 * (1.0 - beta) / (3.0 + beta);
    assert!(
        ((eta / eta0) / want_eta - 1.0).abs() < 5e-3,
        "{}",
        eta / eta0
    );
    assert!(
        ((lat / lat0) / want_lat - 1.0).abs() < 5e-3,
        "{}",
        lat / lat0
    );
    // Against the interior value: the surface effect of normal dashpots alone.
    let interior = 8.0 / 3.0 * 3f64.sqrt() / 4.0;
    assert!((eta0 / interior - 1.0).abs() < 0.06, "{eta0}");
    for (name, integ, steps) in [
        (
            "explicit",
            Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()) as Box<dyn Integrator>,
            10_000,
        ),
        (
            "backward Euler",
            Box::new(BackwardEuler::new(100.0).unwrap()),
            5,
        ),
    ] {
        let (e, l) = lattice_run(Some(beta), integ, steps);
        assert!((e / eta - 1.0).abs() < 5e-3, "{name}: {e} vs {eta}");
        assert!((l / lat - 1.0).abs() < 5e-3, "{name}: {l} vs {lat}");
    }
}

/// The explicit spin update in closed form: two touching disks at rest, the first spinning
/// at `w`. The contact point slips at `s = -l_0 w`, so after one step of `dt` the spins are
/// `w - dt eta_t l_0^2 w / I_0` and `-dt eta_t l_0 l_1 w / I_1`, and the first disk is pushed
/// along the tangent `t` by `eta_t s dt / m`.
#[test]
fn explicit_spin_update_in_closed_form() {
    use viscodem::{Group, Particles};
    let (a0, a1) = (0.5, 0.3);
    let x = vec![DVec2::new(0.0, 0.0), DVec2::new(a0 + a1, 0.0)];
    let p = Particles::new(
        x,
        vec![DVec2::ZERO; 2],
        vec![a0, a1],
        vec![2.0, 1.5],
        vec![Group::Free; 2],
    )
    .unwrap();
    let (eta, beta, dt, w) = (0.7, 0.4, 1e-3, 2.0);
    let mut sim = Simulation::builder(p)
        .law(Tangential::new(Raw::constant(eta).unwrap(), beta).unwrap())
        .integrator(Explicit::fixed(dt).unwrap())
        .build()
        .unwrap();
    sim.modify_spins(|s| s[0] = w).unwrap();
    sim.step().unwrap();
    let et = beta * eta;
    let (l0, l1) = (a0, a1); // touching: the lever arms are the radii
    let (i0, i1) = (0.5 * 2.0 * a0 * a0, 0.5 * 1.5 * a1 * a1);
    let s = -l0 * w;
    let spins = sim.spins().unwrap();
    approx::assert_relative_eq!(spins[0], w + dt * et * s * l0 / i0, max_relative = 1e-14);
    approx::assert_relative_eq!(spins[1], dt * et * s * l1 / i1, max_relative = 1e-14);
    // t = n perp = (0, 1): the force on the first disk is eta_t s t.
    let v = sim.particles().velocities();
    approx::assert_relative_eq!(v[0].y, dt * et * s / 2.0, max_relative = 1e-14);
    approx::assert_relative_eq!(v[1].y, -dt * et * s / 1.5, max_relative = 1e-14);
    assert_eq!(v[0].x, 0.0);
    // Orientation angles follow the spins.
    approx::assert_relative_eq!(
        sim.angles().unwrap()[0],
        spins[0] * dt,
        max_relative = 1e-14
    );
}

/// Two bonded disks driven onto each other until their centres meet: the explicit step,
/// computing the normals itself (constant law, no break rule), refuses with the pair and
/// their distance.
#[test]
fn coincident_centres_during_a_run_are_reported() {
    use viscodem::{Group, Particles};
    let x = vec![DVec2::new(0.0, 0.0), DVec2::new(1.0, 0.0)];
    let v = vec![DVec2::new(0.25, 0.0), DVec2::new(-0.25, 0.0)];
    // Overlapping disks (touching distance 1.2), so that the tolerance's factor shows.
    let p = Particles::new(x, v, vec![0.6, 0.6], vec![1.0, 1.0], vec![Group::Free; 2]).unwrap();
    let mut sim = Simulation::builder(p)
        .rule(viscodem::contact::ContactRule::bonded())
        .law(Raw::constant(1e-30).unwrap())
        .integrator(Explicit::fixed(1.0).unwrap())
        .build()
        .unwrap();
    let mut err = None;
    for _ in 0..4 {
        if let Err(e) = sim.step() {
            err = Some(e);
            break;
        }
    }
    match err {
        Some(Error::CoincidentCentres {
            i,
            j,
            distance,
            tolerance,
        }) => {
            assert_eq!((i, j), (0, 1));
            assert!(distance < 1e-9, "{distance}");
            // The tolerance is COINCIDENT_BRANCH of the touching distance.
            assert_eq!(tolerance, viscodem::contact::COINCIDENT_BRANCH * 1.2);
        }
        other => panic!("{other:?}"),
    }
}

/// The explicit bound with spins, `min_i min(m_i / sum_c max(eta_hat, 2 eta_t),
/// I_i / sum_c 2 eta_t l_i^2)`, on two touching equal disks (`a = 0.5`, `m = 1`,
/// `I = 1/8`, `eta_hat = 1`): with `beta = 10` the rotational term binds
/// (`I / (2 beta l^2) = 0.025` against `m / (2 beta) = 0.05`), with `beta = 0.1` the
/// translational one (`m / eta_hat = 1`).
#[test]
fn explicit_bound_with_spins() {
    use viscodem::{Group, Particles};
    for (beta, want) in [(10.0, 0.025), (0.1, 1.0)] {
        let x = vec![DVec2::new(0.0, 0.0), DVec2::new(1.0, 0.0)];
        let p = Particles::new(
            x,
            vec![DVec2::ZERO; 2],
            vec![0.5, 0.5],
            vec![1.0, 1.0],
            vec![Group::Free; 2],
        )
        .unwrap();
        let mut sim = Simulation::builder(p)
            .law(Tangential::new(Raw::constant(1.0).unwrap(), beta).unwrap())
            .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
            .build()
            .unwrap();
        let info = sim.step().unwrap();
        approx::assert_relative_eq!(info.stable_dt, want, max_relative = 1e-14);
        approx::assert_relative_eq!(info.dt, 0.5 * want, max_relative = 1e-14);
    }
}

/// The affine tensor with tangential dashpots (`love_weber_tangential_iter`) on an isotropic
/// fabric (eight equally spaced directions, unit coefficients and lengths) is Lame
/// `((1 - beta) lambda0, (1 + beta) lambda0)` (docs/theory.md), `beta = 0` gives the plain
/// Love-Weber tensor, and the distance between clearly different tensors is not small.
#[test]
fn affine_tensor_with_tangential_dashpots() {
    use viscodem::fabric::{love_weber_iter, love_weber_tangential_iter, ContactSample};
    use viscodem::{Tensor4, D2};
    let samples = || {
        (0..8).map(|k| {
            let t = k as f64 * std::f64::consts::PI / 4.0;
            ContactSample::<D2> {
                normal: DVec2::new(t.cos(), t.sin()),
                length: 1.0,
                eta_hat: 1.0,
            }
        })
    };
    // sum over the 8 directions of n^4 = 8 (1/8)(dd + dd + dd): lambda0 = 1 per unit area.
    let l0 = 1.0;
    for beta in [0.0, 0.3, 1.5] {
        let t = love_weber_tangential_iter(samples(), beta, 1.0).unwrap();
        let want = Tensor4::<D2>::lame((1.0 - beta) * l0, (1.0 + beta) * l0);
        assert!(t.relative_difference(&want) < 1e-14, "beta {beta}");
    }
    let plain = love_weber_iter(samples(), 1.0).unwrap();
    assert_eq!(
        love_weber_tangential_iter(samples(), 0.0, 1.0).unwrap(),
        plain
    );
    let other = Tensor4::<D2>::lame(2.0, 0.5);
    // Lame(1, 1) against Lame(2, 1/2): largest entry difference 1 (xxyy), largest entry 3.
    approx::assert_relative_eq!(
        plain.relative_difference(&other),
        1.0 / 3.0,
        max_relative = 1e-14
    );
    assert_eq!(plain.relative_difference(&plain), 0.0);
    assert!(love_weber_tangential_iter(samples(), -0.1, 1.0).is_err());
    // A tensor with an infinite entry has no uniaxial response.
    assert!(Tensor4::<D2>::from_fn(|_, _, _, _| f64::INFINITY)
        .uniaxial(1)
        .is_err());
}
