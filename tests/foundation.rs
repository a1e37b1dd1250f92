//! Property checks of the foundation (model.md sections 2-5): eq. 4 analytic and discrete,
//! the eq. 6/9 correction against eq. 7/8, symmetry, rotation, isotropy and the Fourier fit.

use proptest::prelude::*;
use std::f64::consts::PI;
use viscodem::fabric::{
    dashpot_eq6, dashpot_eq9, eq4_analytic, love_weber, ContactDensity, ContactSample, DashpotRule,
    FourierPsi, PackingState, PsiPolicy,
};
use viscodem::{Error, Space, Tensor4, D2};

/// Relative tolerance for "equal to round-off": a sum of at most a few dozen terms of
/// order one, each carrying a few ulps (~1e-16), lands far below 1e-12.
const ROUND_OFF: f64 = 1e-12;

/// A random positive order-2 density: amplitudes sum below 0.95, so
/// `1 + sum a cos + b sin >= 0.05 > 0` everywhere; then rotated by a random angle.
fn positive_psi() -> impl Strategy<Value = FourierPsi> {
    (
        2.0f64..7.0,
        0.0f64..0.95,
        0.0f64..1.0,
        0.0..PI,
        0.0..PI,
        0.0..PI,
    )
        .prop_map(|(z, total, split, ph2, ph4, rot)| {
            let (r2, r4) = (total * split, total * (1.0 - split));
            let p = FourierPsi::new(
                z,
                vec![r2 * ph2.cos(), r4 * ph4.cos()],
                vec![r2 * ph2.sin(), r4 * ph4.sin()],
            )
            .unwrap();
            p.rotated(rot)
        })
}

fn packing() -> impl Strategy<Value = PackingState> {
    (0.1f64..2.0, 1e-4f64..1e-2, 100.0f64..1000.0, 0.9f64..1.05).prop_map(|(phi, a, rho, rr)| {
        PackingState {
            gamma: phi * rho,
            a,
            rho,
            r: 2.0 * a * rr,
        }
    })
}

fn config() -> ProptestConfig {
    ProptestConfig::with_cases(300)
}

proptest! {
    #![proptest_config(config())]

    /// Eq. 9 makes eq. 4 equal to eq. 8 with nu = 1/4, and eq. 6 makes it eq. 7, to
    /// round-off, for any positive psi, gamma, a, rho, r, eta.
    #[test]
    fn corrected_is_eq7(psi in positive_psi(), s in packing(), eta in 1e-3f64..1e11) {
        let t9 = eq4_analytic::<D2, _>(&psi, PsiPolicy::Error, &s, DashpotRule::Eq9 { eta }).unwrap();
        let t8 = Tensor4::<D2>::eq8(eta, 0.25).unwrap();
        prop_assert!(t9.relative_difference(&t8) < ROUND_OFF, "eq9 vs eq8: {}", t9.relative_difference(&t8));
        let c = 0.37 * eta;
        let t6 = eq4_analytic::<D2, _>(&psi, PsiPolicy::Error, &s, DashpotRule::Eq6 { c }).unwrap();
        let t7 = Tensor4::<D2>::eq7(c);
        prop_assert!(t6.relative_difference(&t7) < ROUND_OFF);
        // And eq. 7 with C = 8 eta/(5 pi) is eq. 8 with nu = 1/4.
        prop_assert!(Tensor4::<D2>::eq7(8.0 * eta / (5.0 * PI)).relative_difference(&t8) < ROUND_OFF);
        prop_assert!(t9.anisotropy() < ROUND_OFF);
    }

    /// The eq. 9 coefficient is the 2D closed form `16 a^2 rho eta / (5 r^2 psi gamma)`
    /// and eq. 6 with `C = 8 eta/(5 pi)`.
    #[test]
    fn eq9_closed_form(s in packing(), eta in 1e-3f64..1e11, psi in 0.01f64..3.0) {
        let e9 = dashpot_eq9::<D2>(s.a, s.rho, eta, s.r, psi, s.gamma).unwrap();
        let closed = 16.0 * s.a * s.a * s.rho * eta / (5.0 * s.r * s.r * psi * s.gamma);
        prop_assert!((e9 - closed).abs() <= ROUND_OFF * closed);
        let e6 = dashpot_eq6::<D2>(s.a, s.rho, 8.0 * eta / (5.0 * PI), s.r, psi, s.gamma).unwrap();
        prop_assert!((e6 - closed).abs() <= ROUND_OFF * closed);
    }

    /// Every tensor built has full symmetry (ijkl = jikl = ijlk = klij).
    #[test]
    fn full_symmetry(psi in positive_psi(), s in packing(), eta_hat in 0.1f64..10.0) {
        for rule in [DashpotRule::Raw { eta_hat }, DashpotRule::Eq9 { eta: eta_hat }] {
            let t = eq4_analytic::<D2, _>(&psi, PsiPolicy::Error, &s, rule).unwrap();
            prop_assert!(t.has_full_symmetry(1e-14), "minor {} major {}", t.minor_symmetry_error(), t.major_symmetry_error());
        }
        prop_assert!(Tensor4::<D2>::eq8(eta_hat, 0.1).unwrap().has_full_symmetry(0.0));
    }

    /// Rotating psi by an angle rotates the (raw) tensor by the same angle.
    #[test]
    fn rotation_covariance(psi in positive_psi(), s in packing(), phi in -PI..PI) {
        let rule = DashpotRule::Raw { eta_hat: 2.0 };
        let t = eq4_analytic::<D2, _>(&psi, PsiPolicy::Error, &s, rule).unwrap();
        let tr = eq4_analytic::<D2, _>(&psi.rotated(phi), PsiPolicy::Error, &s, rule).unwrap();
        prop_assert!(tr.relative_difference(&t.rotated_by(phi)) < ROUND_OFF);
        // The anisotropy measure is rotation invariant.
        prop_assert!((tr.anisotropy() - t.anisotropy()).abs() < 1e-12);
    }

    /// The raw tensor of an isotropic psi is isotropic; with a 2nd harmonic of amplitude
    /// e it is not, and its anisotropy grows with e.
    #[test]
    fn raw_anisotropy_grows(z in 2.0f64..7.0, e1 in 0.01f64..0.9, de in 0.01f64..0.09,
                            phase in 0.0..PI, s in packing()) {
        let rule = DashpotRule::Raw { eta_hat: 1.0 };
        let iso = eq4_analytic::<D2, _>(&FourierPsi::isotropic(z).unwrap(), PsiPolicy::Error, &s, rule).unwrap();
        prop_assert!(iso.anisotropy() < ROUND_OFF);
        let make = |e: f64| FourierPsi::new(z, vec![e * phase.cos(), 0.0], vec![e * phase.sin(), 0.0]).unwrap();
        let a1 = eq4_analytic::<D2, _>(&make(e1), PsiPolicy::Error, &s, rule).unwrap().anisotropy();
        let a2 = eq4_analytic::<D2, _>(&make(e1 + de), PsiPolicy::Error, &s, rule).unwrap().anisotropy();
        prop_assert!(a1 > 1e-3 * e1, "anisotropy {a1} for amplitude {e1}");
        prop_assert!(a2 > a1);
    }

    /// Love-Weber over contacts placed at the quadrature nodes of psi, each carrying the
    /// node's share of contacts per particle (`psi_q w_q / 2`, a contact belongs to two
    /// particles), over the area of one particle (`m / gamma`), is the analytic tensor.
    #[test]
    fn discrete_equals_analytic(psi in positive_psi(), s in packing(), eta in 0.1f64..10.0) {
        for rule in [DashpotRule::Raw { eta_hat: eta }, DashpotRule::Eq9 { eta }] {
            let analytic = eq4_analytic::<D2, _>(&psi, PsiPolicy::Error, &s, rule).unwrap();
            let contacts: Vec<ContactSample<D2>> = ContactDensity::<D2>::quadrature(&psi)
                .into_iter()
                .map(|(n, w)| {
                    let p = psi.density(n);
                    ContactSample { normal: n, length: s.r, eta_hat: rule.eta_hat::<D2>(&s, p).unwrap() * p * w / 2.0 }
                })
                .collect();
            let area = s.particle_mass::<D2>() / s.gamma;
            let discrete = love_weber(&contacts, area).unwrap();
            prop_assert!(discrete.relative_difference(&analytic) < ROUND_OFF);
        }
    }

    /// Eq. 8 in 2D under uniaxial stress: 16/15 eta with lateral ratio 1/3 at nu = 1/4.
    #[test]
    fn uniaxial_sixteen_fifteenths(eta in 1e-3f64..1e11) {
        let u = Tensor4::<D2>::eq8(eta, 0.25).unwrap().uniaxial(1).unwrap();
        prop_assert!((u.viscosity / eta - 16.0 / 15.0).abs() < 1e-14);
        prop_assert!((u.lateral_ratio - 1.0 / 3.0).abs() < 1e-14);
    }
}

/// Deterministic directions from a known psi by inverse CDF on a fine grid: stratified
/// quantiles `u = (i + 1/2)/N` on `[0, pi)` (psi is pi-periodic).
fn sample_directions(psi: &FourierPsi, n: usize) -> Vec<f64> {
    let grid = 200_000;
    let h = PI / grid as f64;
    let mut cdf = Vec::with_capacity(grid + 1);
    cdf.push(0.0);
    for g in 0..grid {
        // midpoint rule per cell
        let v = psi.value((g as f64 + 0.5) * h);
        cdf.push(cdf[g] + v * h);
    }
    let total = cdf[grid];
    let mut out = Vec::with_capacity(n);
    let mut g = 0;
    for i in 0..n {
        let u = (i as f64 + 0.5) / n as f64 * total;
        while cdf[g + 1] < u {
            g += 1;
        }
        let frac = (u - cdf[g]) / (cdf[g + 1] - cdf[g]);
        out.push((g as f64 + frac) * h);
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// A fit of 4000 directions drawn from a known order-2 psi recovers its coefficients.
    /// Stratified inverse-CDF sampling integrates the smooth moments with an error of
    /// order `max|psi'| / (N^2 psi_min)`, below 1e-5 here; the tolerance 1e-4 leaves room
    /// for the grid's own interpolation error (~1e-10).
    #[test]
    fn fit_recovers_coefficients(psi in positive_psi()) {
        let angles = sample_directions(&psi, 4000);
        let fit = FourierPsi::fit(&angles, None, 2, psi.z()).unwrap();
        for k in 0..2 {
            prop_assert!((fit.cos_coefficients()[k] - psi.cos_coefficients()[k]).abs() < 1e-4);
            prop_assert!((fit.sin_coefficients()[k] - psi.sin_coefficients()[k]).abs() < 1e-4);
        }
    }
}

/// Weighted fit: directions on a uniform grid weighted by psi recover it exactly
/// (the grid is a quadrature exact for the moments).
#[test]
fn weighted_fit_is_exact_on_a_grid() {
    let psi = FourierPsi::new(5.0, vec![0.2, -0.1], vec![0.15, 0.05]).unwrap();
    let n = 64;
    let angles: Vec<f64> = (0..n).map(|q| q as f64 * PI / n as f64).collect();
    let w: Vec<f64> = angles.iter().map(|&t| psi.value(t)).collect();
    let fit = FourierPsi::fit(&angles, Some(&w), 2, 5.0).unwrap();
    for k in 0..2 {
        assert!((fit.cos_coefficients()[k] - psi.cos_coefficients()[k]).abs() < 1e-13);
        assert!((fit.sin_coefficients()[k] - psi.sin_coefficients()[k]).abs() < 1e-13);
    }
}

#[test]
fn bad_input_is_an_error() {
    let psi = FourierPsi::isotropic(5.0).unwrap();
    let good = PackingState {
        gamma: 0.9,
        a: 0.5,
        rho: 1.0,
        r: 1.0,
    };
    let rule = DashpotRule::Eq9 { eta: 1.0 };
    let bad = |s: PackingState| eq4_analytic::<D2, _>(&psi, PsiPolicy::Error, &s, rule);
    for v in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(bad(PackingState { gamma: v, ..good }).is_err());
        assert!(bad(PackingState { a: v, ..good }).is_err());
        assert!(bad(PackingState { rho: v, ..good }).is_err());
        assert!(bad(PackingState { r: v, ..good }).is_err());
        assert!(
            eq4_analytic::<D2, _>(&psi, PsiPolicy::Error, &good, DashpotRule::Eq9 { eta: v })
                .is_err()
        );
        assert!(eq4_analytic::<D2, _>(
            &psi,
            PsiPolicy::Error,
            &good,
            DashpotRule::Raw { eta_hat: v }
        )
        .is_err());
        assert!(dashpot_eq9::<D2>(0.5, 1.0, 1.0, 1.0, v, 1.0).is_err());
        assert!(dashpot_eq9::<D2>(v, 1.0, 1.0, 1.0, 1.0, 1.0).is_err());
        assert!(dashpot_eq6::<D2>(0.5, 1.0, v, 1.0, 1.0, 1.0).is_err());
    }
    assert!(bad(good).is_ok());
    for nu in [0.5, 0.7, -1.0, -2.0, f64::NAN] {
        assert!(matches!(
            Tensor4::<D2>::eq8(1.0, nu),
            Err(Error::OutOfRange { .. })
        ));
    }
    // psi not positive at a node under the error policy: PsiNotPositive with the value.
    let neg = FourierPsi::new(5.0, vec![1.4, 0.0], vec![0.0, 0.0]).unwrap();
    match eq4_analytic::<D2, _>(&neg, PsiPolicy::Error, &good, rule) {
        Err(Error::PsiNotPositive { value, .. }) => assert!(value <= 0.0),
        other => panic!("expected PsiNotPositive, got {other:?}"),
    }
    // Under a floor it is accepted and the corrected tensor is still eq. 8 (nu = 1/4).
    let t = eq4_analytic::<D2, _>(&neg, PsiPolicy::Floor(0.1), &good, rule).unwrap();
    assert!(t.relative_difference(&Tensor4::<D2>::eq8(1.0, 0.25).unwrap()) < ROUND_OFF);
    // Love-Weber input.
    let c = ContactSample::<D2> {
        normal: glam::DVec2::ZERO,
        length: 1.0,
        eta_hat: 1.0,
    };
    assert!(matches!(
        love_weber(&[c], 1.0),
        Err(Error::DegenerateDirection { index: 0 })
    ));
    let c = ContactSample::<D2> {
        normal: glam::DVec2::X,
        length: -1.0,
        eta_hat: 1.0,
    };
    assert!(love_weber(&[c], 1.0).is_err());
    assert!(love_weber::<D2>(&[], 0.0).is_err());
    assert_eq!(D2::DIM, 2);
}
