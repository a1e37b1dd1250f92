//! Beyond the paper (docs/beyond.md): exact isotropisation, local estimates, the periodic
//! cell and its relaxed tensor, relaxed calibration, tangential dashpots.

use glam::DVec2;
use proptest::prelude::*;
use std::f64::consts::PI;
use viscodem::contact::{ContactRule, Exact};
use viscodem::fabric::{harmonics, solve_isotropic_weights, WeightPolicy};
use viscodem::integrate::{InertiaFree, StepControl};
use viscodem::loading::{Transmission, UniaxialStress};
use viscodem::scene::{disordered_packing, PackingParams};
use viscodem::{Error, Simulation, Tensor4, D2};

fn unit(t: f64) -> DVec2 {
    DVec2::new(t.cos(), t.sin())
}

/// Largest harmonic moment over the zeroth, for weights `w` on directions `n`.
fn anisotropy(n: &[DVec2], w: &[f64]) -> f64 {
    let mut m = [0.0; 5];
    for (d, wi) in n.iter().zip(w) {
        for (k, h) in harmonics(*d).iter().enumerate() {
            m[k] += wi * h;
        }
    }
    (1..5).map(|k| m[k].abs()).fold(0.0, f64::max) / m[0]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    /// Mildly anisotropic random fabrics: the 5x5 weights make every harmonic moment vanish
    /// to round-off, with the requested mean and nothing clipped.
    #[test]
    fn exact_weights_are_isotropic(
        seed_angles in prop::collection::vec(0.0..2.0 * PI, 40..200),
        a2 in -0.3f64..0.3, b4 in -0.2f64..0.2,
    ) {
        // Warp uniform angles by a smooth map: a fabric with harmonics 2 and 4.
        let n: Vec<DVec2> = seed_angles.iter().map(|&t| unit(t + a2 * (2.0 * t).sin() + b4 * (4.0 * t).cos())).collect();
        let (rep, w) = solve_isotropic_weights(&n, None, 1.5, None, WeightPolicy::Clip { floor: 0.01 }).unwrap();
        if rep.clipped == 0 {
            prop_assert!(anisotropy(&n, &w) < 1e-12);
            let mean = w.iter().sum::<f64>() / w.len() as f64;
            prop_assert!((mean / 1.5 - 1.0).abs() < 1e-12);
            prop_assert!(rep.residual < 1e-12);
        }
        prop_assert!(w.iter().all(|&v| v >= 0.01 * 1.5 * (1.0 - 1e-12)));
    }
}

#[test]
fn exact_weights_of_an_isotropic_fabric_are_constant() {
    // Eight equally spaced directions: every harmonic moment of order 2 and 4 vanishes.
    let n: Vec<DVec2> = (0..8).map(|k| unit(k as f64 * PI / 8.0)).collect();
    let (rep, w) = solve_isotropic_weights(&n, None, 2.0, None, WeightPolicy::default()).unwrap();
    for v in w {
        assert!((v - 2.0).abs() < 1e-13);
    }
    assert_eq!(rep.clipped, 0);
}

#[test]
fn exact_weights_refuse_or_clip_a_sparse_sector() {
    // Contacts everywhere except within 40 degrees of the y axis, plus one there: exact
    // isotropy needs a huge weight on the lone contact and negative ones next to the gap.
    let mut n: Vec<DVec2> = (0..180)
        .map(|k| k as f64 * PI / 180.0)
        .filter(|t| (t - PI / 2.0).abs() > 40f64.to_radians())
        .map(unit)
        .collect();
    n.push(unit(PI / 2.0));
    let err = solve_isotropic_weights(&n, None, 1.0, None, WeightPolicy::Error { floor: 0.1 });
    assert!(
        matches!(err, Err(Error::WeightsNotPositive { .. })),
        "{err:?}"
    );
    let (rep, w) =
        solve_isotropic_weights(&n, None, 1.0, None, WeightPolicy::Clip { floor: 0.1 }).unwrap();
    assert!(rep.clipped > 0 && rep.min_unconstrained < 0.1);
    assert!(w.iter().all(|&v| v >= 0.1 - 1e-12 && v.is_finite()));
    // All contacts along one line: the five harmonics are not spanned.
    let line = vec![unit(0.3); 10];
    assert!(matches!(
        solve_isotropic_weights(&line, None, 1.0, None, WeightPolicy::default()),
        Err(Error::DegenerateDirection { .. })
    ));
    assert!(solve_isotropic_weights(&[], None, 1.0, None, WeightPolicy::default()).is_err());
    assert!(solve_isotropic_weights(&n, None, -1.0, None, WeightPolicy::default()).is_err());
    assert!(
        solve_isotropic_weights(&n, None, 1.0, Some(f64::NAN), WeightPolicy::default()).is_err()
    );
    assert!(
        solve_isotropic_weights(&n, None, 1.0, None, WeightPolicy::Clip { floor: 0.0 }).is_err()
    );
}

/// The exact law makes the affine (Love-Weber) tensor of a disordered packing eq. 7 with
/// `C = 8 eta / (5 pi)` to round-off, before and after 10 % of compression (new contacts
/// formed on touch).
#[test]
fn exact_law_gives_eq7_to_round_off_on_a_packing() {
    let spec = disordered_packing(&PackingParams {
        n: 300,
        sweeps: 100,
        ..PackingParams::default()
    })
    .unwrap();
    let eta = 2.5;
    let eq8 = Tensor4::<D2>::eq8(eta, 0.25).unwrap();
    let mut sim = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .rule(ContactRule::default())
        .law(Exact::new(eta).unwrap())
        .integrator(InertiaFree::new(StepControl::Strain(2e-3)).unwrap())
        .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
        .build()
        .unwrap();
    let o = sim.observe().unwrap();
    assert!(
        o.eta_tensor.relative_difference(&eq8) < 1e-12,
        "{}",
        o.eta_tensor.relative_difference(&eq8)
    );
    assert!((o.eta_affine / (16.0 / 15.0 * eta) - 1.0).abs() < 1e-12);
    while sim.strain() > -0.10 {
        sim.step().unwrap();
    }
    let o = sim.observe().unwrap();
    assert!(sim.counters().contacts_formed > 0);
    assert!(o.eta_tensor.relative_difference(&eq8) < 1e-12);
    assert!((o.affine_lateral_ratio - 1.0 / 3.0).abs() < 1e-12);
}
