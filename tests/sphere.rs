//! The contact density of spheres (model.md section 6): real spherical harmonics of
//! degrees 0, 2, 4, the 50-node sphere rule, eq. 4 analytic in 3D, the estimator and the
//! positivity policy over the whole sphere.

use glam::{DMat3, DVec3};
use proptest::prelude::*;
use std::f64::consts::PI;
use viscodem::fabric::{
    eq4_analytic, real_harmonics, sphere_rule, ContactDensity, DashpotRule, PackingState,
    PsiPolicy, SphericalPsi,
};
use viscodem::{Error, Tensor4, D3};

/// A small deterministic generator (64-bit LCG) for reproducible random cases.
fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

/// A uniformly distributed unit vector.
fn unit(s: &mut u64) -> DVec3 {
    let z = 2.0 * lcg(s) - 1.0;
    let phi = 2.0 * PI * lcg(s);
    let r = (1.0 - z * z).sqrt();
    DVec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// `integral x^a y^b z^c dOmega` over the unit sphere in closed form:
/// `2 G((a+1)/2) G((b+1)/2) G((c+1)/2) / G((a+b+c+3)/2)` when all three are even, else 0.
fn monomial(a: u32, b: u32, c: u32) -> f64 {
    if a % 2 == 1 || b % 2 == 1 || c % 2 == 1 {
        return 0.0;
    }
    // Gamma at half-integers k/2, k >= 1: G(1/2) = sqrt(pi), G(1) = 1, G(x + 1) = x G(x).
    let gamma_half = |k: u32| -> f64 {
        let (mut x, mut g) = if k % 2 == 1 {
            (0.5, PI.sqrt())
        } else {
            (1.0, 1.0)
        };
        while x < k as f64 / 2.0 - 1e-12 {
            g *= x;
            x += 1.0;
        }
        g
    };
    2.0 * gamma_half(a + 1) * gamma_half(b + 1) * gamma_half(c + 1) / gamma_half(a + b + c + 3)
}

/// The brute-force quadrature the 50-node rule is checked against: composite Simpson in
/// `z` (400 intervals, error `O(h^4)`, below 1e-6 relative for the degree-8 integrands
/// here) times the midpoint rule in `phi` (800 azimuths, exact for every trigonometric
/// term of order below 800).
fn brute_force(f: impl Fn(DVec3) -> f64) -> f64 {
    let (nz, np) = (400, 800);
    let (dz, dp) = (2.0 / nz as f64, 2.0 * PI / np as f64);
    let mut s = 0.0;
    for i in 0..=nz {
        let z = -1.0 + i as f64 * dz;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let simpson = if i == 0 || i == nz {
            1.0
        } else if i % 2 == 1 {
            4.0
        } else {
            2.0
        };
        let ring: f64 = (0..np)
            .map(|j| {
                let p = (j as f64 + 0.5) * dp;
                f(DVec3::new(r * p.cos(), r * p.sin(), z))
            })
            .sum();
        s += simpson * ring;
    }
    s * dz / 3.0 * dp
}

/// The 50-node rule integrates every monomial of degree <= 9 exactly (to round-off), and
/// its weights sum to `4 pi`; degree 10 is where it stops.
#[test]
fn sphere_rule_is_exact_to_degree_nine() {
    let q = sphere_rule();
    assert_eq!(q.len(), 50);
    let total: f64 = q.iter().map(|(_, w)| w).sum();
    approx::assert_relative_eq!(total, 4.0 * PI, max_relative = 1e-14);
    for (n, _) in &q {
        approx::assert_relative_eq!(n.length(), 1.0, max_relative = 1e-15);
    }
    for deg in 0..=9u32 {
        for a in 0..=deg {
            for b in 0..=deg - a {
                let c = deg - a - b;
                let got: f64 = q
                    .iter()
                    .map(|(n, w)| w * n.x.powi(a as i32) * n.y.powi(b as i32) * n.z.powi(c as i32))
                    .sum();
                let want = monomial(a, b, c);
                assert!(
                    (got - want).abs() < 1e-14 * 4.0 * PI,
                    "x^{a} y^{b} z^{c}: {got} vs {want}"
                );
            }
        }
    }
    let z10: f64 = q.iter().map(|(n, w)| w * n.z.powi(10)).sum();
    assert!(
        (z10 - monomial(0, 0, 10)).abs() > 1e-6,
        "degree 10 is not exact"
    );
}

/// The 14 harmonics are orthonormal on the sphere and orthogonal to the constant (their
/// products are of degree <= 8, which the rule integrates exactly); the closed-form
/// monomial integrals confirm the rule, the brute-force sum confirms both.
#[test]
fn harmonics_are_orthonormal() {
    let q = sphere_rule();
    for a in 0..14 {
        let mean: f64 = q.iter().map(|(n, w)| w * real_harmonics(*n)[a]).sum();
        assert!(mean.abs() < 1e-14, "harmonic {a} integrates to {mean}");
        for b in 0..14 {
            let g: f64 = q
                .iter()
                .map(|(n, w)| {
                    let y = real_harmonics(*n);
                    w * y[a] * y[b]
                })
                .sum();
            let want = if a == b { 1.0 } else { 0.0 };
            assert!((g - want).abs() < 1e-13, "<Y{a}, Y{b}> = {g}");
        }
    }
    for a in [2, 9, 13] {
        let g = brute_force(|n| real_harmonics(n)[a].powi(2));
        assert!((g - 1.0).abs() < 1e-6, "|Y{a}|^2 = {g}");
    }
    let g = brute_force(|n| real_harmonics(n)[5] * real_harmonics(n)[13]);
    assert!(g.abs() < 1e-6, "{g}");
}

/// The degree-2 and degree-4 harmonics each span a rotation-invariant space: the
/// estimate from rotated normals is the rotated estimate, `psi_R(R n) = psi(n)`, to
/// round-off (a wrong normalisation of one harmonic breaks this).
#[test]
fn the_estimate_rotates_with_the_normals() {
    let mut s = 3u64;
    let normals: Vec<DVec3> = (0..500)
        .map(|_| {
            let n = unit(&mut s);
            // An anisotropic fabric: directions squeezed towards the z axis.
            DVec3::new(n.x, n.y, 2.0 * n.z).normalize()
        })
        .collect();
    let r = DMat3::from_euler(glam::EulerRot::ZYX, 0.7, -0.4, 1.9);
    let rotated: Vec<DVec3> = normals.iter().map(|n| r * *n).collect();
    let p = SphericalPsi::fit_unit_normals(&normals, 2, 6.0).unwrap();
    let pr = SphericalPsi::fit_unit_normals(&rotated, 2, 6.0).unwrap();
    assert!(p.coefficients().iter().any(|c| c.abs() > 0.1), "{p:?}");
    for _ in 0..50 {
        let n = unit(&mut s);
        approx::assert_relative_eq!(pr.value_at(r * n), p.value_at(n), max_relative = 1e-12);
    }
}

/// The estimator recovers a known density: 200,000 directions drawn from a density with
/// degree-2 and degree-4 content (rejection sampling) give back its coefficients within
/// five standard errors (`sqrt(4 pi / N)` per coefficient, 0.04 here), and `Z` exactly.
#[test]
fn the_estimator_recovers_a_known_density() {
    let mut c = [0.0; 14];
    c[2] = 0.8; // Y_20: more contacts along z
    c[4] = -0.5; // Y_22
    c[9] = 0.4; // Y_40
    c[13] = 0.3; // Y_44
    let psi = SphericalPsi::new(6.0, &c).unwrap();
    let (_, min) = psi.minimum();
    assert!(min > 0.0);
    let max = 3.0 * psi.value_at(DVec3::Z);
    let mut s = 11u64;
    let mut normals = Vec::with_capacity(200_000);
    while normals.len() < 200_000 {
        let n = unit(&mut s);
        if lcg(&mut s) * max < psi.value_at(n) {
            normals.push(n);
        }
    }
    let fit = SphericalPsi::fit_unit_normals(&normals, 2, 6.0).unwrap();
    assert_eq!(fit.z(), 6.0);
    let tol = 5.0 * (4.0 * PI / normals.len() as f64).sqrt();
    for (k, (a, b)) in fit.coefficients().iter().zip(&c).enumerate() {
        assert!((a - b).abs() < tol, "c[{k}] = {a} vs {b} (tolerance {tol})");
    }
    let order1 = SphericalPsi::fit_unit_normals(&normals, 1, 6.0).unwrap();
    assert_eq!(order1.coefficients().len(), 5);
    assert_eq!(order1.coefficients(), &fit.coefficients()[..5]);
}

fn state() -> PackingState {
    PackingState {
        gamma: 0.6,
        a: 0.5,
        rho: 1.0,
        r: 1.0,
    }
}

fn random_psi(s: &mut u64, amplitude: f64) -> SphericalPsi {
    let c: Vec<f64> = (0..14).map(|_| amplitude * (2.0 * lcg(s) - 1.0)).collect();
    SphericalPsi::new(6.0, &c).unwrap()
}

/// Raw eq. 4 in 3D, `gamma/(2m) integral n^4 r^2 psi eta_hat dOmega`, from the 50-node
/// rule equals a brute-force quadrature of the same integrand (degree 8) for densities
/// with degree-2 and degree-4 content.
#[test]
fn raw_eq4_matches_brute_force_quadrature() {
    let mut s = 5u64;
    let st = state();
    let m = 4.0 / 3.0 * PI * st.a.powi(3) * st.rho;
    for _ in 0..3 {
        let psi = random_psi(&mut s, 0.15);
        let t = eq4_analytic::<D3, _>(
            &psi,
            PsiPolicy::Error,
            &st,
            DashpotRule::Raw { eta_hat: 2.0 },
        )
        .unwrap();
        for (i, j, k, l) in [
            (0, 0, 0, 0),
            (0, 0, 1, 1),
            (2, 2, 2, 2),
            (0, 1, 2, 2),
            (0, 0, 0, 2),
        ] {
            let want = st.gamma / (2.0 * m)
                * brute_force(|n| n[i] * n[j] * n[k] * n[l] * st.r * st.r * psi.value_at(n) * 2.0);
            let scale = t[(0, 0, 0, 0)];
            assert!(
                (t[(i, j, k, l)] - want).abs() < 1e-6 * scale,
                "({i}{j}{k}{l}): {} vs {want}",
                t[(i, j, k, l)]
            );
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Eq. 9 in 3D makes eq. 4 the isotropic eq. 8 with `nu = 1/4` (and viscosity `eta`)
    /// for any positive density with degree-2 and degree-4 content, to round-off; the
    /// raw tensor of the same density is anisotropic and has every symmetry of eq. 4.
    #[test]
    fn corrected_eq4_is_eq8_in_3d(c in proptest::collection::vec(-0.25f64..0.25, 14), eta in 0.1f64..10.0) {
        let psi = SphericalPsi::new(6.0, &c).unwrap();
        prop_assume!(psi.minimum().1 > 0.0);
        let st = state();
        let t = eq4_analytic::<D3, _>(&psi, PsiPolicy::Error, &st, DashpotRule::Eq9 { eta }).unwrap();
        let eq8 = Tensor4::<D3>::eq8(eta, 0.25).unwrap();
        prop_assert!(t.relative_difference(&eq8) < 1e-12, "{}", t.relative_difference(&eq8));
        let raw = eq4_analytic::<D3, _>(&psi, PsiPolicy::Error, &st, DashpotRule::Raw { eta_hat: 1.0 }).unwrap();
        prop_assert!(raw.major_symmetry_error() < 1e-14 * raw[(0, 0, 0, 0)]);
        for (i, j, k, l) in Tensor4::<D3>::indices() {
            prop_assert!((raw[(i, j, k, l)] - raw[(i, k, j, l)]).abs() < 1e-14 * raw[(0, 0, 0, 0)]);
        }
    }
}

/// `SphericalPsi::minimum` is the minimum over the whole sphere: never above a scan of
/// 160,000 directions of the upper hemisphere (beyond round-off), and a local minimum to
/// round-off (no direction within 1e-4 rad of it is lower).
#[test]
fn minimum_is_global() {
    let mut s = 17u64;
    for case in 0..20 {
        let psi = random_psi(&mut s, 0.6);
        let (n, v) = psi.minimum();
        approx::assert_relative_eq!(n.length(), 1.0, max_relative = 1e-12);
        assert_eq!(v, psi.value_at(n));
        let (nt, np) = (200, 800);
        let mut scan = f64::INFINITY;
        for i in 0..=nt {
            let t = 0.5 * PI * i as f64 / nt as f64;
            for j in 0..np {
                let p = 2.0 * PI * j as f64 / np as f64;
                let d = DVec3::new(t.sin() * p.cos(), t.sin() * p.sin(), t.cos());
                scan = scan.min(psi.value_at(d));
            }
        }
        assert!(
            v <= scan + 1e-12,
            "case {case}: {v} above the scan's {scan}"
        );
        let (a, b) = (n.any_orthonormal_pair().0, n.any_orthonormal_pair().1);
        for k in 0..16 {
            let phi = 2.0 * PI * k as f64 / 16.0;
            let d = (n + 1e-4 * (a * phi.cos() + b * phi.sin())).normalize();
            assert!(psi.value_at(d) >= v - 1e-13, "case {case}: lower at {d}");
        }
    }
}

/// The error policy refuses a density that is positive at every quadrature node but
/// negative between them (the integral sees `psi` everywhere); a floor lifts it to
/// `f Z / (4 pi)` and eq. 9 then gives eq. 8 again. Found by search among random
/// densities (deterministic).
#[test]
fn positivity_is_checked_between_the_nodes() {
    let nodes = sphere_rule();
    let mut s = 23u64;
    let psi = (0..100_000)
        .map(|_| random_psi(&mut s, 1.2))
        .find(|p| nodes.iter().all(|(n, _)| p.value_at(*n) > 0.0) && p.minimum().1 < 0.0)
        .expect("a density negative only between the nodes");
    let st = state();
    assert!(matches!(
        eq4_analytic::<D3, _>(&psi, PsiPolicy::Error, &st, DashpotRule::Eq9 { eta: 1.0 }),
        Err(Error::PsiNotPositive { .. })
    ));
    let floor = 0.5;
    let iso = 6.0 / (4.0 * PI);
    let (n, _) = psi.minimum();
    approx::assert_relative_eq!(
        psi.density_checked(n, PsiPolicy::Floor(floor)).unwrap(),
        floor * iso,
        max_relative = 1e-15
    );
    let t = eq4_analytic::<D3, _>(
        &psi,
        PsiPolicy::Floor(floor),
        &st,
        DashpotRule::Eq9 { eta: 1.0 },
    )
    .unwrap();
    let eq8 = Tensor4::<D3>::eq8(1.0, 0.25).unwrap();
    assert!(t.relative_difference(&eq8) < 1e-12);
}

/// Refusals: an order above 2, no normals, a non-finite normal or coefficient, a wrong
/// coefficient count, a non-positive `Z`; order 0 is the isotropic `Z / (4 pi)`.
#[test]
fn refusals_and_the_isotropic_density() {
    assert!(matches!(
        SphericalPsi::fit_unit_normals(&[DVec3::X], 3, 6.0),
        Err(Error::InvalidCount { value: 3, .. })
    ));
    assert!(matches!(
        SphericalPsi::fit_unit_normals(&[], 2, 6.0),
        Err(Error::Empty { .. })
    ));
    assert!(matches!(
        SphericalPsi::fit_unit_normals(&[DVec3::new(f64::NAN, 0.0, 0.0)], 2, 6.0),
        Err(Error::NonFinite { .. })
    ));
    assert!(SphericalPsi::fit_unit_normals(&[DVec3::X], 2, 0.0).is_err());
    assert!(matches!(
        SphericalPsi::new(6.0, &[0.1; 4]),
        Err(Error::LengthMismatch { got: 4, .. })
    ));
    assert!(SphericalPsi::new(6.0, &[f64::INFINITY; 5]).is_err());
    let iso = SphericalPsi::fit_unit_normals(&[DVec3::X, DVec3::Y], 0, 6.0).unwrap();
    assert_eq!(iso.order(), 0);
    assert!(iso.coefficients().is_empty());
    for n in [DVec3::X, DVec3::new(0.6, 0.0, 0.8)] {
        approx::assert_relative_eq!(iso.density(n), 6.0 / (4.0 * PI), max_relative = 1e-15);
    }
    assert_eq!(iso.minimum().1, iso.density(DVec3::Z));
}

/// The exact weights in 3D (`solve_isotropic_weights_3d_into`): on an anisotropic set of
/// directions (squeezed towards the z axis) the weighted fourth moment
/// `sum_c w_c n n n n / sum_c w_c` is the isotropic `(d d + d d + d d) / 15` to
/// round-off, with the requested mean weight; directions missing from a cone need
/// negative weights there, which the clip policy floors while the other weights, solved
/// again, keep the tensor isotropic, and which the error policy refuses; directions in
/// one plane, or too few left free by the clipping, do not span the 15 harmonics
/// ([`Error::Singular`], the failure mode reported).
#[test]
fn exact_weights_in_3d() {
    use viscodem::fabric::{harmonics_3d, solve_isotropic_weights_3d_into, WeightPolicy};
    let mut s = 31u64;
    let normals: Vec<DVec3> = (0..3000)
        .map(|_| {
            let n = unit(&mut s);
            DVec3::new(n.x, 1.3 * n.y, 2.0 * n.z).normalize()
        })
        .collect();
    let mean = 4.0 * PI / 6.0;
    let mut w = vec![0.0; normals.len()];
    let clip = WeightPolicy::Clip { floor: 0.1 };
    let rep = solve_isotropic_weights_3d_into(&normals, None, mean, None, clip, &mut w).unwrap();
    assert_eq!(rep.clipped, 0, "{rep:?}");
    assert!(rep.residual < 1e-12, "{rep:?}");
    approx::assert_relative_eq!(
        w.iter().sum::<f64>() / w.len() as f64,
        mean,
        max_relative = 1e-12
    );
    let total: f64 = w.iter().sum();
    let mut t = Tensor4::<D3>::zero();
    for (n, wc) in normals.iter().zip(&w) {
        t.add_n4(*n, wc / total);
    }
    let iso = Tensor4::<D3>::eq8(1.0, 0.25).unwrap();
    // eq. 8 with nu = 1/4 is proportional to the isotropic fourth moment.
    let iso = iso.scaled(t[(0, 0, 0, 0)] / iso[(0, 0, 0, 0)]);
    assert!(
        t.relative_difference(&iso) < 1e-12,
        "{}",
        t.relative_difference(&iso)
    );
    approx::assert_relative_eq!(t[(0, 0, 0, 0)], 3.0 / 15.0, max_relative = 1e-12);
    // Each weight is the fitted function of its direction.
    for (n, wc) in normals.iter().zip(&w).take(20) {
        let v: f64 = rep
            .coefficients
            .iter()
            .zip(harmonics_3d(*n))
            .map(|(a, h)| a * h)
            .sum();
        approx::assert_relative_eq!(v, *wc, max_relative = 1e-12);
    }
    // No directions within 37 degrees of the z axis: the weights would go negative there;
    // clipped to the floor, the others re-solved keep the tensor isotropic.
    let capped: Vec<DVec3> = normals
        .iter()
        .copied()
        .filter(|n| n.z.abs() < 0.8)
        .collect();
    let mut w = vec![0.0; capped.len()];
    let rep = solve_isotropic_weights_3d_into(&capped, None, mean, None, clip, &mut w).unwrap();
    assert!(rep.min_unconstrained < 0.1, "{rep:?}");
    assert!(rep.clipped > 0, "{rep:?}");
    assert!(w.iter().all(|&v| v >= 0.1 * mean * (1.0 - 1e-12)));
    assert!(rep.residual < 1e-12, "{rep:?}");
    assert!(matches!(
        solve_isotropic_weights_3d_into(
            &capped,
            None,
            mean,
            None,
            WeightPolicy::Error { floor: 0.1 },
            &mut w
        ),
        Err(Error::WeightsNotPositive { .. })
    ));
    let planar: Vec<DVec3> = (0..50)
        .map(|k| {
            let a = 0.37 * k as f64;
            DVec3::new(a.cos(), a.sin(), 0.0)
        })
        .collect();
    let mut w = vec![0.0; planar.len()];
    assert!(matches!(
        solve_isotropic_weights_3d_into(&planar, None, mean, None, clip, &mut w),
        Err(Error::Singular { .. })
    ));
}

/// Steinhardt's `Q6` (`fabric::bond_order`): the known crystal values (simple cubic
/// `sqrt(2)/4 = 0.35355`, BCC 0.62854, FCC 0.57452), the addition-theorem form
/// `Q_l^2 = 1/N^2 sum_kl P_l(n_k . n_l)` on random directions, and about `1/sqrt(N)` for
/// isotropic ones; rotation invariant.
#[test]
fn bond_order_of_crystals_and_random_directions() {
    use viscodem::fabric::bond_order;
    let sc: Vec<DVec3> = [
        DVec3::X,
        DVec3::Y,
        DVec3::Z,
        -DVec3::X,
        -DVec3::Y,
        -DVec3::Z,
    ]
    .to_vec();
    let mut bcc = vec![];
    let mut fcc = vec![];
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            bcc.push(DVec3::new(sx, sy, 1.0).normalize());
            bcc.push(DVec3::new(sx, sy, -1.0).normalize());
            fcc.push(DVec3::new(sx, sy, 0.0).normalize());
            fcc.push(DVec3::new(sx, 0.0, sy).normalize());
            fcc.push(DVec3::new(0.0, sx, sy).normalize());
        }
    }
    approx::assert_relative_eq!(
        bond_order(&sc, 6).unwrap(),
        2f64.sqrt() / 4.0,
        max_relative = 1e-12
    );
    approx::assert_relative_eq!(bond_order(&bcc, 6).unwrap(), 0.628539, max_relative = 1e-5);
    approx::assert_relative_eq!(bond_order(&fcc, 6).unwrap(), 0.574524, max_relative = 1e-5);
    let r = DMat3::from_euler(glam::EulerRot::XYZ, 0.3, 1.1, -0.8);
    let rotated: Vec<DVec3> = fcc.iter().map(|n| r * *n).collect();
    approx::assert_relative_eq!(
        bond_order(&rotated, 6).unwrap(),
        bond_order(&fcc, 6).unwrap(),
        max_relative = 1e-12
    );
    let mut s = 41u64;
    let few: Vec<DVec3> = (0..200).map(|_| unit(&mut s)).collect();
    for l in [2, 4, 6] {
        let p = |x: f64| match l {
            2 => (3.0 * x * x - 1.0) / 2.0,
            4 => (35.0 * x.powi(4) - 30.0 * x * x + 3.0) / 8.0,
            _ => (231.0 * x.powi(6) - 315.0 * x.powi(4) + 105.0 * x * x - 5.0) / 16.0,
        };
        let sum: f64 = few
            .iter()
            .flat_map(|a| few.iter().map(move |b| p(a.dot(*b))))
            .sum();
        let want = (sum / (few.len() * few.len()) as f64).sqrt();
        approx::assert_relative_eq!(bond_order(&few, l).unwrap(), want, max_relative = 1e-10);
    }
    let many: Vec<DVec3> = (0..20_000).map(|_| unit(&mut s)).collect();
    let q6 = bond_order(&many, 6).unwrap();
    assert!(q6 < 3.0 / (many.len() as f64).sqrt(), "{q6}");
    assert!(matches!(bond_order(&[], 6), Err(Error::Empty { .. })));
}

/// The disordered sphere packing (`scene::sphere_packing`): deterministic from its seed,
/// at the nominal packing fraction it was asked for, jammed and bonded (`Z` above the
/// isostatic 6 with the bond gap), amorphous (`Q6` far below FCC's 0.575), tagged rows
/// top and bottom along z, and the exact law makes its affine tensor eq. 8 with
/// `nu = 1/4` to round-off.
#[test]
fn sphere_packing_is_dense_amorphous_and_reproducible() {
    use viscodem::contact::Exact;
    use viscodem::fabric::{love_weber_iter, ContactSample};
    use viscodem::integrate::Explicit;
    use viscodem::scene::{sphere_packing, PackingParams};
    use viscodem::{Group, ParticleStorage, Simulation};
    let params = PackingParams {
        n: 500,
        phi: 0.66,
        seed: 3,
        stages: 20,
        sweeps: 150,
        ..PackingParams::default()
    };
    let s = sphere_packing(&params).unwrap();
    let again = sphere_packing(&params).unwrap();
    assert_eq!(s.particles.positions(), again.particles.positions());
    let other = sphere_packing(&PackingParams { seed: 4, ..params }).unwrap();
    assert_ne!(s.particles.positions(), other.particles.positions());
    let rep = s.report().unwrap();
    assert_eq!(rep.n, 500);
    approx::assert_relative_eq!(rep.phi, 0.66, max_relative = 1e-12);
    assert!(rep.z > 6.0 && rep.z < 10.0, "{rep:?}");
    assert!(rep.q6 < 0.1, "{rep:?}");
    assert!(rep.rattlers < rep.n / 5, "{rep:?}");
    assert!(rep.top > 0 && rep.bottom > 0, "{rep:?}");
    let x = s.particles.positions();
    for (q, g) in x.iter().zip(s.particles.groups()) {
        assert!(
            q.z > 0.0 && q.z < s.height && q.x > 0.0 && q.x < s.width,
            "{q}"
        );
        match g {
            Group::Top => assert!(q.z >= s.height - 2.0 * s.a),
            Group::Bottom => assert!(q.z <= 2.0 * s.a),
            _ => {}
        }
    }
    let mut sim = Simulation::builder(s.particles.clone())
        .contacts(s.bonds.clone())
        .law(Exact::new(1.0).unwrap())
        .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
        .build()
        .unwrap();
    sim.step().unwrap();
    let gamma = sim.assembly_state().gamma.unwrap();
    let volume = s.particles.masses().iter().sum::<f64>() / gamma;
    let c = sim.contacts();
    let t = love_weber_iter(
        (0..c.len()).map(|k| ContactSample {
            normal: c.normals()[k],
            length: c.lengths()[k],
            eta_hat: c.eta_hat()[k],
        }),
        volume,
    )
    .unwrap();
    let eq8 = Tensor4::<D3>::eq8(1.0, 0.25).unwrap();
    assert!(
        t.relative_difference(&eq8) < 1e-12,
        "{}",
        t.relative_difference(&eq8)
    );
}

/// The paper's experiment in 3D through the one `run_uniaxial` (a 300-sphere packing to
/// 5 % strain, inertia-free): with the exact law the affine response of the current
/// contacts is `eta` itself at every record (eq. 8 with `nu = 1/4` read along z) to
/// round-off, with eq. 9 of order 2 within the estimate's truncation (2 %); the measured
/// response lies below the affine one (non-affine relaxation) and the power balance
/// closes to round-off; the relaxed law measures nearer `eta`.
#[test]
fn the_uniaxial_test_in_3d() {
    use viscodem::experiment::{run_uniaxial, LawChoice, UniaxialCase};
    use viscodem::scene::{sphere_packing, PackingParams};
    let spec = sphere_packing(&PackingParams {
        n: 300,
        phi: 0.66,
        seed: 5,
        stages: 20,
        sweeps: 150,
        ..PackingParams::default()
    })
    .unwrap();
    let mut corrected = vec![];
    for (law, tol) in [(LawChoice::Exact, 1e-9), (LawChoice::Corrected, 0.02)] {
        for tension in [true, false] {
            let case = UniaxialCase {
                max_strain: 0.05,
                ..UniaxialCase::paper(law, tension)
            };
            let run = run_uniaxial(&spec, &case, |_, _| {}).unwrap();
            assert_eq!(run.points.len(), 5);
            for p in &run.points {
                assert!((p.eta_affine - 1.0).abs() < tol, "{law:?} {p:?}");
                assert!(
                    p.eta_meas < p.eta_affine && p.eta_meas > 0.5,
                    "{law:?} {p:?}"
                );
                assert!(p.lateral_ratio > 0.1 && p.lateral_ratio < 0.5, "{p:?}");
                assert!(p.power_residual < 1e-9, "{p:?}");
                assert_eq!(p.strain > 0.0, tension);
            }
            if law == LawChoice::Corrected {
                corrected.push(run);
            }
        }
    }
    // The relaxed law (eq. 9 recalibrated on the interior's relaxed tensor every 1 %
    // strain, `periodic::SphereCalibrator`) brings the measured response nearer `eta`
    // than eq. 9 at every record, and its affine response above it.
    for (k, tension) in [true, false].into_iter().enumerate() {
        let case = UniaxialCase {
            max_strain: 0.05,
            ..UniaxialCase::paper(
                LawChoice::Relaxed {
                    layer: 1.0,
                    every: 10,
                },
                tension,
            )
        };
        let run = run_uniaxial(&spec, &case, |_, _| {}).unwrap();
        for (p, c) in run.points.iter().zip(&corrected[k].points) {
            assert!(
                (p.eta_meas - 1.0).abs() < (c.eta_meas - 1.0).abs(),
                "relaxed {p:?} against corrected {c:?}"
            );
            assert!(p.eta_affine > 1.0 && p.power_residual < 1e-9, "{p:?}");
        }
    }
}

/// The FCC lattice of the 3D peer scene (`scene::fcc_lattice`, `peer_fcc`): `4 nx ny nz`
/// spheres, every interior sphere bonded to its 12 overlapping neighbours, the first and
/// last layers along z tagged, `Q6` of the bonds the FCC value; bad sizes refused.
#[test]
fn fcc_lattice_of_the_peer_scene() {
    use viscodem::scene::{fcc_lattice, peer_fcc};
    use viscodem::{Group, ParticleStorage};
    let s = fcc_lattice(4, 4, 4, 0.5, 0.98, 1.0, 0.002, 1).unwrap();
    assert_eq!(s.particles.len(), 256);
    let z = s.bonds.coordination(256);
    assert_eq!(*z.iter().max().unwrap(), 12);
    let interior = s
        .particles
        .positions()
        .iter()
        .zip(&z)
        .filter(|(q, _)| {
            let m = 1.0;
            (0..3).all(|k| q[k] > m && q[k] < 4.0 * 0.98 * 2f64.sqrt() - 1.5)
        })
        .map(|(_, &k)| k)
        .collect::<Vec<_>>();
    assert!(
        !interior.is_empty() && interior.iter().all(|&k| k == 12),
        "{interior:?}"
    );
    let g = s.particles.groups();
    let layer = 4 * 4 * 2; // a z layer of the cubic cells holds two spheres per cell
    assert_eq!(g.iter().filter(|&&x| x == Group::Bottom).count(), layer);
    assert_eq!(g.iter().filter(|&&x| x == Group::Top).count(), layer);
    let rep = s.report().unwrap();
    approx::assert_relative_eq!(rep.q6, 0.574524, max_relative = 2e-3);
    assert!(fcc_lattice(0, 4, 4, 0.5, 0.98, 1.0, 0.0, 1).is_err());
    assert!(fcc_lattice(4, 4, 4, 0.5, 1.0, 1.0, 0.0, 1).is_err());
    assert!(fcc_lattice(4, 4, 4, 0.5, 0.98, 1.0, 0.01, 1).is_err());
    assert!(peer_fcc(1000).is_err());
}

/// The periodic sphere packing (`scene::periodic_sphere_packing`): fractional
/// coordinates in the unit cube, the requested packing fraction, bonded above the
/// isostatic `Z = 6`, deterministic; its relaxed tensor (equal dashpots) lies below the
/// affine one in bulk and shear and is positive (a rigid network), and the 2D generator
/// is unchanged (the golden values of tests/golden.rs hold it bit for bit).
#[test]
fn periodic_sphere_packing_relaxes_below_affine() {
    use viscodem::periodic::{homogenise, Moduli};
    use viscodem::scene::periodic_sphere_packing;
    use viscodem::scene::PackingParams;
    let p = PackingParams {
        n: 300,
        phi: 0.66,
        seed: 2,
        stages: 20,
        sweeps: 150,
        ..PackingParams::default()
    };
    let asm = periodic_sphere_packing(&p).unwrap();
    assert_eq!(asm.len(), 300);
    assert!(asm
        .fractional()
        .iter()
        .all(|s| (0..3).all(|k| (0.0..1.0).contains(&s[k]))));
    approx::assert_relative_eq!(asm.packing_fraction(), 0.66, max_relative = 1e-12);
    assert!(asm.coordination() > 6.0, "{}", asm.coordination());
    let again = periodic_sphere_packing(&p).unwrap();
    assert_eq!(asm.fractional(), again.fractional());
    let h = homogenise(&asm, &vec![1.0; asm.contacts().len()], 0.0).unwrap();
    let (r, a) = (
        Moduli::of(&h.relaxed).unwrap(),
        Moduli::of(&h.affine).unwrap(),
    );
    assert!(r.bulk > 0.0 && r.bulk < a.bulk, "{r:?} {a:?}");
    assert!(r.shear > 0.0 && r.shear < a.shear, "{r:?} {a:?}");
    assert!(r.uniaxial < a.uniaxial);
}

/// The simple cubic lattice of `6^3` spheres of radius `a` (spacing `2 a`, mass `m`) in a
/// periodic cell, each bonded to its 26 neighbours (the `<100>`, `<110>` and `<111>`
/// shells): relaxed = affine (every site a centre of inversion), and its 13 bond directions
/// take three values of the cubic degree-4 harmonic, so the weights can isotropise it.
fn cubic_26_cell(a: f64, m: f64) -> viscodem::periodic::PeriodicAssembly<D3> {
    use viscodem::periodic::{Cell, PeriodicAssembly};
    let k = 6;
    let x: Vec<DVec3> = (0..k * k * k)
        .map(|i| {
            (DVec3::new((i % k) as f64, ((i / k) % k) as f64, (i / (k * k)) as f64) + 0.1) * 2.0 * a
        })
        .collect();
    let n = x.len();
    let cell = Cell::from_matrix(DMat3::from_diagonal(DVec3::splat(k as f64 * 2.0 * a))).unwrap();
    let mut sc = PeriodicAssembly::new(cell, &x, vec![a; n], vec![m; n]).unwrap();
    sc.bond_within(1.75).unwrap();
    sc
}

/// The 3D relaxed calibration (`periodic::SphereCalibrator`). On a simple cubic cell
/// bonded to its 26 neighbours (the `<100>`, `<110>` and `<111>` shells) the relaxed
/// tensor is the affine one for any even coefficients (every site is a centre of
/// inversion), and equal coefficients give a cubic tensor (`sum n_x^4 = 44/9` against
/// `3 sum n_x^2 n_y^2 = 17/3`): the cubic degree-4 harmonic, which takes different values
/// on the three shells, makes it exactly isotropic, so the calibration reaches anisotropy
/// 1e-10 with the uniaxial response `eta` and the lateral ratio 1/4 of eq. 8. (On FCC
/// no weight can: its 12 bond directions are all equivalent under the cubic group.) On a
/// disordered cell the 6 non-fully-symmetric components of the relaxed tensor are out of
/// the weights' reach: the anisotropy falls and stops at a stationary point, the uniaxial
/// response is `eta` to round-off.
#[test]
fn sphere_calibration_isotropises_the_relaxed_tensor() {
    use viscodem::periodic::{
        homogenise, CellCalibration, DampingSystem, Moduli, SphereCalibrator,
    };
    use viscodem::scene::periodic_sphere_packing;
    use viscodem::scene::PackingParams;
    let eta = 2.0;
    let sc = cubic_26_cell(0.5, 1.0);
    let n = sc.len();
    assert_eq!(sc.contacts().len(), 13 * n, "26 neighbours per site");
    let base = vec![1.0; sc.contacts().len()];
    let before = homogenise(&sc, &base, 0.0).unwrap();
    assert!(before.relaxed.relative_difference(&before.affine) < 1e-12);
    assert!(
        before.relaxed.anisotropy() > 0.02,
        "{}",
        before.relaxed.anisotropy()
    );
    let mut cal = SphereCalibrator::new(eta, 1).unwrap();
    let mut sys = DampingSystem::default();
    let rep = cal.calibrate(&mut sys, &sc, &base).unwrap();
    assert!(rep.converged && rep.residual < 1e-10, "{rep:?}");
    assert!(rep.min_factor >= 0.1);
    approx::assert_relative_eq!(rep.relaxed.uniaxial, eta, max_relative = 1e-12);
    approx::assert_relative_eq!(rep.relaxed.lateral_ratio, 0.25, epsilon = 1e-9);
    // The cubic fabric needs no degree-2 weight.
    assert!(
        cal.weights()[..5].iter().all(|w| w.abs() < 1e-9),
        "{:?}",
        cal.weights()
    );
    // The multipliers applied: the homogenised tensor is eq. 8 with nu = 1/4.
    let c = sc.contacts();
    let calibrated: Vec<f64> = (0..c.len())
        .map(|k| cal.multiplier(c.normals()[k]))
        .collect();
    let after = homogenise(&sc, &calibrated, 0.0).unwrap();
    let eq8 = Tensor4::<D3>::eq8(eta, 0.25).unwrap();
    assert!(after.relaxed.relative_difference(&eq8) < 1e-9);

    let dis = periodic_sphere_packing(&PackingParams {
        n: 300,
        phi: 0.66,
        seed: 2,
        stages: 20,
        sweeps: 150,
        ..PackingParams::default()
    })
    .unwrap();
    let base = vec![1.0; dis.contacts().len()];
    let a0 = Moduli::of(&homogenise(&dis, &base, 0.0).unwrap().relaxed)
        .unwrap()
        .anisotropy;
    let mut cal = SphereCalibrator::new(eta, 1).unwrap();
    let rep = cal.calibrate(&mut sys, &dis, &base).unwrap();
    eprintln!(
        "disordered cell: anisotropy {a0:.4} -> {:.4} in {} iterations, lateral {:.3}",
        rep.residual, rep.iterations, rep.relaxed.lateral_ratio
    );
    assert!(rep.residual < 0.6 * a0, "{a0} -> {rep:?}");
    assert!(rep.converged, "{rep:?}");
    approx::assert_relative_eq!(rep.relaxed.uniaxial, eta, max_relative = 1e-12);
    // A second calibration of the same configuration starts at the optimum.
    let again = cal.calibrate(&mut sys, &dis, &base).unwrap();
    assert!(again.residual <= rep.residual * (1.0 + 1e-9));
}

/// The experiment's law choices in 3D: raw, corrected, exact and relaxed build; the local
/// laws and the calibrated tangential ratio are refused with a typed error.
#[test]
fn law_choices_in_3d() {
    use viscodem::experiment::LawChoice;
    for law in [
        LawChoice::Raw,
        LawChoice::Corrected,
        LawChoice::Exact,
        LawChoice::Relaxed {
            layer: 1.0,
            every: 2,
        },
    ] {
        assert!(law.build_in::<D3>(1.0).is_ok(), "{law:?}");
    }
    for law in [
        LawChoice::Local {
            radius: 3.0,
            exact: false,
        },
        LawChoice::RelaxedTangential {
            layer: 1.0,
            every: 2,
            beta0: 0.5,
        },
    ] {
        assert!(
            matches!(
                law.build_in::<D3>(1.0),
                Err(Error::UnsupportedEffect { .. })
            ),
            "{law:?}"
        );
    }
    assert!(matches!(
        LawChoice::Relaxed {
            layer: 1.0,
            every: 0
        }
        .build_in::<D3>(1.0),
        Err(Error::InvalidCount { .. })
    ));
}

/// Vector components by their bits.
fn bits(v: &[DVec3]) -> Vec<u64> {
    v.iter()
        .flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
        .collect()
}

/// Results are bitwise identical for 1, 2 and 3 threads in 3D (explicit integrator, raw
/// and corrected law, the platens loaded, contacts forming on touch, an observer): an FCC
/// block of 20,808 spheres, above the serial threshold (16,384) and several parallel
/// chunks of particles and contacts.
#[test]
fn bitwise_identical_across_thread_counts_3d() {
    use viscodem::contact::{ContactRule, Corrected, Raw};
    use viscodem::integrate::Explicit;
    use viscodem::loading::{Transmission, UniaxialStress};
    use viscodem::scene::fcc_lattice;
    use viscodem::{ParticleStorage, Simulation};
    let spec = fcc_lattice(17, 17, 18, 0.5, 0.98, 1.0, 0.002, 3).unwrap();
    assert_eq!(spec.particles.len(), 20_808);
    let run = |threads: usize, corrected: bool| {
        let b = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .rule(ContactRule::default())
            .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
            .loading(UniaxialStress::new(-1e-2, Transmission::Platens).unwrap())
            .threads(threads);
        let mut sim = if corrected {
            b.law(Corrected::new(1.0).unwrap()).build().unwrap()
        } else {
            b.law(Raw::constant(1.0).unwrap()).build().unwrap()
        };
        for _ in 0..60 {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        (
            bits(sim.particles().positions()),
            bits(sim.particles().velocities()),
            o.eta_meas.to_bits(),
            sim.contacts().len(),
        )
    };
    for corrected in [false, true] {
        let one = run(1, corrected);
        for t in [2, 3] {
            assert!(
                one == run(t, corrected),
                "{t} threads, corrected {corrected}"
            );
        }
    }
}

/// Tangential dashpots in 3D (docs/theory.md, "Tangential dashpots"): with
/// `eta_t = beta eta_hat` over a fabric whose `eta_hat r^2` moments are isotropic with the
/// fourth moment of eq. 8 (`nu = 1/4`, `lambda0 = 2 eta / 5`), the affine tensor is Lame
/// `lambda = (1 - beta) lambda0`, `mu = (1 + 3 beta / 2) lambda0`, so the uniaxial response
/// is `2 eta (2 + 3 beta) / (4 + beta)` and the lateral ratio `(1 - beta) / (4 + beta)`
/// (at `beta = 0`: `eta` and 1/4). Checked to round-off on a disordered periodic sphere
/// cell with the exact law, and on the simple cubic lattice with 26 neighbours with the
/// coefficients of its relaxed calibration (the exact law's 15 x 15 system is singular
/// there: 13 bond directions do not span the 15 harmonics, and it says so).
#[test]
fn tangential_dashpots_affine_tensor_in_3d() {
    use viscodem::contact::{Exact, Tangential};
    use viscodem::integrate::{InertiaFree, StepControl};
    use viscodem::periodic::{
        homogenise, CellCalibration, DampingSystem, Homogenised, MacroControl, PeriodicSimulation,
        SphereCalibrator,
    };
    use viscodem::scene::periodic_sphere_packing;
    use viscodem::scene::PackingParams;
    let (eta, l0) = (1.3, 0.4 * 1.3);
    let check = |h: &Homogenised<D3>, beta: f64| {
        let lame = Tensor4::<D3>::lame((1.0 - beta) * l0, (1.0 + 1.5 * beta) * l0);
        assert!(h.affine.relative_difference(&lame) < 1e-11, "beta {beta}");
        let a = h.affine_moduli().unwrap();
        approx::assert_relative_eq!(
            a.uniaxial,
            2.0 * eta * (2.0 + 3.0 * beta) / (4.0 + beta),
            max_relative = 1e-11
        );
        approx::assert_relative_eq!(
            a.lateral_ratio,
            (1.0 - beta) / (4.0 + beta),
            epsilon = 1e-11
        );
    };
    let disordered = periodic_sphere_packing(&PackingParams {
        n: 300,
        phi: 0.66,
        seed: 4,
        stages: 20,
        sweeps: 150,
        ..PackingParams::default()
    })
    .unwrap();
    let sc = cubic_26_cell(0.5, 1.0);
    let ones = vec![1.0; sc.contacts().len()];
    let mut cal = SphereCalibrator::new(eta, 1).unwrap();
    cal.calibrate(&mut DampingSystem::default(), &sc, &ones)
        .unwrap();
    let c = sc.contacts();
    let coefficients: Vec<f64> = (0..c.len())
        .map(|k| cal.multiplier(c.normals()[k]))
        .collect();
    let build = |beta: f64| {
        PeriodicSimulation::builder(disordered.clone())
            .law(Tangential::new(Exact::new(eta).unwrap(), beta).unwrap())
            .control(MacroControl::uniaxial_stress(1e-4))
            .integrator(InertiaFree::new(StepControl::Time(1.0)).unwrap())
            .build_periodic()
    };
    for beta in [0.0, 0.4, 1.5] {
        check(&build(beta).unwrap().homogenise().unwrap(), beta);
        check(&homogenise(&sc, &coefficients, beta).unwrap(), beta);
    }
    let exact_on_sc = PeriodicSimulation::builder(sc.clone())
        .law(Exact::new(eta).unwrap())
        .control(MacroControl::uniaxial_stress(1e-4))
        .integrator(InertiaFree::new(StepControl::Time(1.0)).unwrap())
        .build_periodic()
        .and_then(|mut s| s.homogenise());
    assert!(
        matches!(exact_on_sc, Err(Error::Singular { .. })),
        "{exact_on_sc:?}"
    );
}

/// Snow in 3D: the oedometric mapping. A laterally confined assembly whose tensor is eq. 8
/// with `nu = 1/4` (the 26-neighbour cubic cell, relaxed = affine, with the 3D relaxed
/// calibration on every step) settles under the overburden `p` at the rate
/// `p / (1.2 eta)`, so `eta = eta_compaction / 1.2` (`snow::assembly_viscosity_3d`) makes
/// its compaction viscosity Crocus's, to round-off; the lateral stress is
/// `nu / (1 - nu) = 1/3` of the vertical one (the coefficient of earth pressure at rest).
#[test]
fn oedometric_settlement_matches_the_closed_form() {
    use viscodem::contact::Raw;
    use viscodem::integrate::{InertiaFree, StepControl};
    use viscodem::periodic::{MacroControl, PeriodicSimulation, SphereCalibrator};
    use viscodem::snow::{assembly_viscosity_3d, crocus_viscosity};
    // 1 cm elements of the continuum.
    let sc = cubic_26_cell(5e-3, 1e-4);
    let eta_c = crocus_viscosity(250.0, 268.15).unwrap();
    let eta = assembly_viscosity_3d(eta_c).unwrap();
    let p = 1.0e3;
    let mut sim = PeriodicSimulation::builder(sc)
        .law(Raw::constant(1.0).unwrap())
        .calibration(SphereCalibrator::new(eta, 1).unwrap())
        .control(MacroControl::oedometric(-p))
        .integrator(InertiaFree::new(StepControl::Time(900.0)).unwrap())
        .build_periodic()
        .unwrap();
    let s = sim.step().unwrap();
    approx::assert_relative_eq!(s.rate[2], -p / eta_c, max_relative = 1e-9);
    approx::assert_relative_eq!(s.stress[2], -p, max_relative = 1e-12);
    for k in [0, 1, 3, 4, 5] {
        assert!(
            s.rate[k].abs() < 1e-12 * p / eta_c,
            "rate {k}: {}",
            s.rate[k]
        );
    }
    for k in [0, 1] {
        approx::assert_relative_eq!(s.stress[k], -p / 3.0, max_relative = 1e-9);
    }
}

/// The iterative solver (conjugate gradients, `damping::pcg`, preconditioned by block
/// Jacobi or by aggregation multigrid, `damping::amg`) splits its products and reductions
/// into fixed chunks of rows: 1, 2 and 3 threads give the same bits, on 1,600 spheres
/// (about 4,700 unknowns: three chunks) in uniaxial compression with contacts forming,
/// with normal dashpots and with tangential ones (spin blocks). The multigrid has coarse
/// levels here and needs fewer iterations than block Jacobi.
#[test]
fn iterative_solver_is_bitwise_identical_across_thread_counts() {
    use viscodem::contact::{ContactRule, Corrected, Tangential};
    use viscodem::integrate::{InertiaFree, StepControl};
    use viscodem::loading::{Transmission, UniaxialStress};
    use viscodem::scene::{sphere_packing, PackingParams};
    use viscodem::{ParticleStorage, Simulation};
    let spec = sphere_packing(&PackingParams {
        n: 1600,
        phi: 0.66,
        stages: 8,
        sweeps: 60,
        ..PackingParams::default()
    })
    .unwrap();
    let run = |threads: usize, tangential: bool, multigrid: bool| {
        let integ = InertiaFree::new(StepControl::Strain(5e-3)).unwrap();
        let integ = if multigrid {
            integ.with_multigrid_solver(1e-9, 20_000)
        } else {
            integ.with_iterative_solver(1e-9, 20_000)
        };
        let b = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .rule(ContactRule::default())
            .integrator(integ.unwrap())
            .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
            .threads(threads);
        let mut sim = if tangential {
            b.law(Tangential::new(Corrected::new(1.0).unwrap(), 0.3).unwrap())
                .build()
                .unwrap()
        } else {
            b.law(Corrected::new(1.0).unwrap()).build().unwrap()
        };
        for _ in 0..4 {
            sim.step().unwrap();
        }
        let s = sim.solver_stats().unwrap();
        assert!(s.unknowns > 4096 && s.iterative_solves == 4, "{s:?}");
        assert_eq!(s.multigrid_levels >= 2, multigrid, "{s:?}");
        // An iteration streams at least the matrix (about 100 bytes per unknown here);
        // a V-cycle several times that.
        assert!(s.bytes_per_iteration > 100 * s.unknowns, "{s:?}");
        // The last solve's condition estimate: a real number above 1, the same bits on
        // any thread count (it comes from the iteration's coefficients).
        assert!(s.cg_condition > 1.0 && s.cg_condition.is_finite(), "{s:?}");
        (
            bits(sim.particles().positions()),
            bits(sim.particles().velocities()),
            s.cg_iterations,
            s.cg_condition.to_bits(),
        )
    };
    for tangential in [false, true] {
        let mut iterations = vec![];
        for multigrid in [false, true] {
            let one = run(1, tangential, multigrid);
            for t in [2, 3] {
                assert!(
                    one == run(t, tangential, multigrid),
                    "{t} threads, tangential {tangential}, multigrid {multigrid}"
                );
            }
            iterations.push(one.2);
        }
        assert!(
            iterations[1] < iterations[0],
            "multigrid {} against block Jacobi {} iterations",
            iterations[1],
            iterations[0]
        );
    }
}
