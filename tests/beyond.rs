//! Beyond the paper (docs/beyond.md): exact isotropisation, local estimates, the periodic
//! cell and its relaxed tensor, relaxed calibration, tangential dashpots.
// Small fixed-size matrices read best with index loops.
#![allow(clippy::needless_range_loop)]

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
    // A fixed seed and no persistence, as for tests/invariants.rs: with fresh seeds a rare
    // sample clips so many of its contacts that the free ones no longer span the five
    // harmonics (`Error::Singular`, the documented failure mode; seen once).
    #![proptest_config(ProptestConfig {
        cases: 200,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x00be_704d),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]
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
        Err(Error::Singular { .. })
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

// ---------------------------------------------------------------- periodic cell

use viscodem::contact::{ContactLaw, Raw, Tangential};
use viscodem::periodic::{
    homogenise, Calibrator, Cell, MacroControl, PeriodicAssembly, PeriodicIntegrator,
    PeriodicSimulation,
};
use viscodem::scene::{periodic_hex_lattice, periodic_packing};

fn small_cell(n: usize, phi: f64, seed: u64) -> PeriodicAssembly {
    periodic_packing(&PackingParams {
        n,
        phi,
        seed,
        sweeps: 150,
        stages: 20,
        ..PackingParams::default()
    })
    .unwrap()
}

fn sim(
    asm: &PeriodicAssembly,
    law: Box<dyn ContactLaw>,
    control: MacroControl,
) -> PeriodicSimulation {
    PeriodicSimulation::new(
        asm.clone(),
        law,
        control,
        PeriodicIntegrator::InertiaFreeStrain { increment: 1e-3 },
    )
    .unwrap()
}

/// A Bravais lattice deforms affinely: relaxed = affine to round-off, and the affine
/// tensor of the six-fold lattice with unit dashpots is isotropic with
/// `lambda = mu = (3/8) d^2 / ((sqrt 3 / 2) d^2) = sqrt(3)/4`.
#[test]
fn lattice_relaxed_equals_affine() {
    let lat = periodic_hex_lattice(8, 6, 0.5, 1.0, 1.0).unwrap();
    assert_eq!(lat.coordination(), 6.0);
    let h = homogenise(&lat, &vec![1.0; lat.contacts().len()], 0.0).unwrap();
    let l0 = 3f64.sqrt() / 4.0;
    assert!(h.affine.relative_difference(&Tensor4::lame(l0, l0)) < 1e-13);
    assert!(h.relaxed.relative_difference(&h.affine) < 1e-12);
    let (a, r) = (h.affine_moduli().unwrap(), h.relaxed_moduli().unwrap());
    assert!((r.uniaxial / a.uniaxial - 1.0).abs() < 1e-12);
    assert!((r.bulk / a.bulk - 1.0).abs() < 1e-12 && (r.shear / a.shear - 1.0).abs() < 1e-12);
    // Also with tangential dashpots: Lame (1 - beta) l0, (1 + beta) l0, still affine.
    let beta = 0.3;
    let h = homogenise(&lat, &vec![1.0; lat.contacts().len()], beta).unwrap();
    assert!(
        h.affine
            .relative_difference(&Tensor4::lame((1.0 - beta) * l0, (1.0 + beta) * l0))
            < 1e-13
    );
    assert!(h.relaxed.relative_difference(&h.affine) < 1e-12);
}

/// The exact law on a disordered periodic packing: the affine tensor is eq. 7 to
/// round-off, the relaxed one is softer (non-affine relaxation), more in shear than in
/// bulk; a uniform translation of the particles (wrapped back into the cell) changes
/// nothing.
#[test]
fn disordered_cell_relaxes_and_exact_law_stays_eq7() {
    let asm = small_cell(300, 0.92, 3);
    let eta = 1.5;
    let mut s = sim(
        &asm,
        Box::new(Exact::new(eta).unwrap()),
        MacroControl::uniaxial_stress(1e-4),
    );
    let h = s.homogenise().unwrap();
    assert!(
        h.affine
            .relative_difference(&Tensor4::eq8(eta, 0.25).unwrap())
            < 1e-12
    );
    let (a, r) = (h.affine_moduli().unwrap(), h.relaxed_moduli().unwrap());
    assert!((a.uniaxial / (16.0 / 15.0 * eta) - 1.0).abs() < 1e-12);
    let ratio = r.uniaxial / a.uniaxial;
    assert!(
        ratio > 0.5 && ratio < 0.95,
        "relaxed/affine uniaxial {ratio}"
    );
    assert!(r.shear / a.shear < r.bulk / a.bulk);
    assert!(r.lateral_ratio > 1.0 / 3.0);
    // Translation invariance.
    let mut moved = asm.clone();
    moved
        .translate(moved.cell().matrix() * DVec2::new(0.37, 0.81))
        .unwrap();
    let mut s2 = sim(
        &moved,
        Box::new(Exact::new(eta).unwrap()),
        MacroControl::uniaxial_stress(1e-4),
    );
    let h2 = s2.homogenise().unwrap();
    assert!(h2.relaxed.relative_difference(&h.relaxed) < 1e-9);
}

/// Dense, monolithic solve of the stress-controlled system built here from the contacts
/// (translation removed by pinning particle 0): the same strain rates as the
/// simulation's factorise-and-eliminate step, and its stress from the contact forces is
/// the imposed one.
#[test]
fn stress_controlled_step_matches_a_dense_monolithic_solve() {
    let asm = small_cell(60, 0.9, 5);
    let law = Exact::new(1.0).unwrap();
    let s0 = 2e-4;
    let mut s = sim(&asm, Box::new(law), MacroControl::uniaxial_stress(s0));
    let h = s.homogenise().unwrap();
    let eta = s.coefficients().to_vec();
    let a = s.assembly().clone();
    let step = s.step().unwrap();
    assert!(
        (step.stress[1] / s0 - 1.0).abs() < 1e-10,
        "{:?}",
        step.stress
    );
    assert!(step.stress[0].abs() < 1e-10 * s0 && step.stress[2].abs() < 1e-10 * s0);
    // Unknowns: u of particles 1..n (2 each), then e (3).
    let n = a.len();
    let nu = 2 * (n - 1);
    let dim = nu + 3;
    let mut m = vec![vec![0.0; dim]; dim];
    let mut rhs = vec![0.0; dim];
    let area = a.cell().area();
    rhs[nu + 1] = area * s0;
    for c in 0..a.contacts().len() {
        let (i, j) = (
            a.contacts().first()[c] as usize,
            a.contacts().second()[c] as usize,
        );
        let r = a.branch(c);
        let nn = r.normalize();
        // dv = u_j - u_i + G e, G columns: (r_x,0), (0,r_y), (r_y/2, r_x/2).
        let mut row = vec![vec![0.0; dim]; 2];
        for comp in 0..2 {
            if j > 0 {
                row[comp][2 * (j - 1) + comp] += 1.0;
            }
            if i > 0 {
                row[comp][2 * (i - 1) + comp] -= 1.0;
            }
        }
        row[0][nu] += r.x;
        row[1][nu + 1] += r.y;
        row[0][nu + 2] += 0.5 * r.y;
        row[1][nu + 2] += 0.5 * r.x;
        // dv.n as a row: W = 1/2 eta (dv.n)^2.
        let dn: Vec<f64> = (0..dim)
            .map(|k| row[0][k] * nn.x + row[1][k] * nn.y)
            .collect();
        for p in 0..dim {
            if dn[p] != 0.0 {
                for q in 0..dim {
                    m[p][q] += eta[c] * dn[p] * dn[q];
                }
            }
        }
    }
    // Gaussian elimination with partial pivoting.
    for col in 0..dim {
        let piv = (col..dim)
            .max_by(|&p, &q| m[p][col].abs().total_cmp(&m[q][col].abs()))
            .unwrap();
        m.swap(col, piv);
        rhs.swap(col, piv);
        for r in col + 1..dim {
            let f = m[r][col] / m[col][col];
            if f != 0.0 {
                for c in col..dim {
                    m[r][c] -= f * m[col][c];
                }
                rhs[r] -= f * rhs[col];
            }
        }
    }
    let mut x = vec![0.0; dim];
    for r in (0..dim).rev() {
        let s: f64 = (r + 1..dim).map(|c| m[r][c] * x[c]).sum();
        x[r] = (rhs[r] - s) / m[r][r];
    }
    for k in 0..3 {
        assert!(
            (x[nu + k] - step.rate[k]).abs() < 1e-6 * step.rate[1].abs(),
            "{k}: {} vs {}",
            x[nu + k],
            step.rate[k]
        );
    }
    // And the uniaxial response of the relaxed tensor is what the step measured.
    let r = h.relaxed_moduli().unwrap();
    assert!((step.eta_meas() / r.uniaxial - 1.0).abs() < 1e-8);
    assert!((step.lateral_ratio() / r.lateral_ratio - 1.0).abs() < 1e-8);
}

/// Imposed rate: the stress is the relaxed tensor times the rate; backward Euler with a
/// long step converges to the inertia-free response, with a short one the inertia of the
/// fluctuations lags behind (stiffer).
#[test]
fn imposed_rate_and_backward_euler() {
    let asm = small_cell(150, 0.9, 7);
    let e = [2e-4, -1e-4, 5e-5];
    let mut s = sim(
        &asm,
        Box::new(Exact::new(1.0).unwrap()),
        MacroControl::strain_rate(e),
    );
    let h = s.homogenise().unwrap();
    let st = s.step().unwrap();
    for (i, row) in h.relaxed_voigt.iter().enumerate() {
        let expect: f64 = row.iter().zip(&e).map(|(m, v)| m * v).sum();
        assert!((st.stress[i] - expect).abs() < 1e-10 * 2e-4, "{i}");
    }
    let run = |dt: f64, steps: usize| {
        let mut b = PeriodicSimulation::new(
            asm.clone(),
            Box::new(Exact::new(1.0).unwrap()),
            MacroControl::uniaxial_stress(1e-8),
            PeriodicIntegrator::BackwardEuler { dt },
        )
        .unwrap();
        let mut last = None;
        for _ in 0..steps {
            last = Some(b.step().unwrap());
        }
        last.unwrap().eta_meas()
    };
    let target = h.relaxed_moduli().unwrap().uniaxial;
    let long = run(1e4, 3);
    assert!((long / target - 1.0).abs() < 2e-3, "{long} vs {target}");
    let short = run(1e-2, 1);
    assert!(short > 1.05 * target, "{short} vs {target}");
}

/// Relaxed calibration: isotropic relaxed tensor with uniaxial response `16/15 eta` to
/// the Newton tolerance; with normal dashpots only the lateral ratio stays above 1/3;
/// with a calibrated tangential ratio it reaches 1/3 (eq. 8 with `nu = 1/4`).
#[test]
fn relaxed_calibration_and_its_limit() {
    let asm = small_cell(200, 0.92, 11);
    let eta = 1.0;
    for tangential in [false, true] {
        let mut cal = Calibrator::new(eta, 1).unwrap();
        if tangential {
            cal = cal.with_tangential(0.0).unwrap();
        }
        let mut s = sim(
            &asm,
            Box::new(Exact::new(eta).unwrap()),
            MacroControl::uniaxial_stress(1e-4),
        )
        .with_calibration(cal);
        let st = s.step().unwrap();
        let rep = st.calibration.unwrap();
        assert!(rep.converged, "{rep:?}");
        assert!(rep.min_factor > 0.1);
        assert!(
            (st.eta_meas() / (16.0 / 15.0 * eta) - 1.0).abs() < 1e-6,
            "{}",
            st.eta_meas()
        );
        assert!(rep.relaxed.anisotropy < 1e-6);
        if tangential {
            assert!((st.lateral_ratio() - 1.0 / 3.0).abs() < 1e-6);
            assert!(rep.beta > 0.0 && rep.beta < 1.0);
            assert!(s.beta() > 0.0);
        } else {
            assert!(st.lateral_ratio() > 0.37, "{}", st.lateral_ratio());
        }
    }
}

#[test]
fn tangential_law_affine_tensor_and_refusals() {
    // Exact law + tangential: an isotropic fabric gives Lame((1-b) l0, (1+b) l0),
    // l0 = 2 eta / 5; lateral ratio (1 - b)/(3 + b).
    let asm = small_cell(200, 0.9, 13);
    let (eta, beta) = (1.0, 0.4);
    let law = Tangential::new(Exact::new(eta).unwrap(), beta).unwrap();
    let mut s = sim(&asm, Box::new(law), MacroControl::uniaxial_stress(1e-4));
    assert_eq!(s.beta(), beta);
    let h = s.homogenise().unwrap();
    let l0 = 0.4 * eta;
    assert!(
        h.affine
            .relative_difference(&Tensor4::lame((1.0 - beta) * l0, (1.0 + beta) * l0))
            < 1e-12
    );
    let a = h.affine_moduli().unwrap();
    assert!((a.lateral_ratio - (1.0 - beta) / (3.0 + beta)).abs() < 1e-12);
    assert!((a.uniaxial - 8.0 * (1.0 + beta) * l0 / (3.0 + beta)).abs() < 1e-12);
    // Tangential dashpots stiffen the relaxed shear response more than the bulk one.
    let r = h.relaxed_moduli().unwrap();
    let mut s0 = sim(
        &asm,
        Box::new(Exact::new(eta).unwrap()),
        MacroControl::uniaxial_stress(1e-4),
    );
    let r0 = s0.homogenise().unwrap().relaxed_moduli().unwrap();
    assert!(r.lateral_ratio < r0.lateral_ratio);
    // Refusals.
    assert!(Tangential::new(Raw::constant(1.0).unwrap(), -0.1).is_err());
    assert!(Tangential::new(Raw::constant(1.0).unwrap(), f64::NAN).is_err());
    let spec = disordered_packing(&PackingParams {
        n: 100,
        sweeps: 50,
        ..PackingParams::default()
    })
    .unwrap();
    // Bounded specimens take tangential dashpots too: the scene gets particle spins
    // (objective dashpots; tests/tangential.rs).
    let bounded = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .law(Tangential::new(Raw::constant(1.0).unwrap(), 0.2).unwrap())
        .build()
        .unwrap();
    use viscodem::ParticleStorage;
    assert_eq!(bounded.spins().map(|s| s.len()), Some(spec.particles.len()));
}

#[test]
fn periodic_input_errors() {
    let asm = small_cell(60, 0.9, 5);
    let law = || Box::new(Exact::new(1.0).unwrap()) as Box<dyn ContactLaw>;
    let ctl = MacroControl::uniaxial_stress(1e-4);
    for bad in [
        PeriodicIntegrator::InertiaFree { dt: 0.0 },
        PeriodicIntegrator::BackwardEuler { dt: -1.0 },
        PeriodicIntegrator::InertiaFreeStrain {
            increment: f64::NAN,
        },
    ] {
        assert!(PeriodicSimulation::new(asm.clone(), law(), ctl, bad).is_err());
    }
    let nan = MacroControl::uniaxial_stress(f64::NAN);
    assert!(PeriodicSimulation::new(
        asm.clone(),
        law(),
        nan,
        PeriodicIntegrator::InertiaFree { dt: 1.0 }
    )
    .is_err());
    let mut empty = asm.clone();
    empty.clear_contacts();
    assert!(PeriodicSimulation::new(
        empty,
        law(),
        ctl,
        PeriodicIntegrator::InertiaFree { dt: 1.0 }
    )
    .is_err());
    assert!(Calibrator::new(1.0, 0).is_err() && Calibrator::new(-1.0, 1).is_err());
    assert!(Calibrator::new(1.0, 1)
        .unwrap()
        .with_tangential(-1.0)
        .is_err());
    // Bad particles and cells.
    let cell = Cell::rectangle(10.0, 10.0).unwrap();
    assert!(Cell::rectangle(0.0, 1.0).is_err());
    assert!(PeriodicAssembly::new(cell, &[DVec2::ZERO], vec![-1.0], vec![1.0]).is_err());
    assert!(PeriodicAssembly::new(cell, &[DVec2::NAN], vec![1.0], vec![1.0]).is_err());
    assert!(PeriodicAssembly::new(cell, &[DVec2::ZERO], vec![1.0, 1.0], vec![1.0]).is_err());
    // A cell too small for unambiguous images.
    let mut tiny = PeriodicAssembly::new(
        Cell::rectangle(2.0, 2.0).unwrap(),
        &[DVec2::ZERO, DVec2::ONE],
        vec![0.5; 2],
        vec![1.0; 2],
    )
    .unwrap();
    assert!(matches!(
        tiny.bond_within(1.05),
        Err(Error::CellTooNarrow { .. })
    ));
    assert!(periodic_packing(&PackingParams {
        phi: 1.2,
        ..PackingParams::default()
    })
    .is_err());
    assert!(periodic_hex_lattice(8, 5, 0.5, 1.0, 1.0).is_err());
}

/// A stress-controlled periodic run to 10 % compression with new contacts on touch:
/// every step's stress is the imposed one, positions stay in the cell, the cell area
/// follows the areal rate.
#[test]
fn periodic_compression_run_forms_contacts() {
    let asm = small_cell(200, 0.9, 17);
    let nc0 = asm.contacts().len();
    let mut s = sim(
        &asm,
        Box::new(Exact::new(1.0).unwrap()),
        MacroControl::uniaxial_stress(-1e-4),
    )
    .with_rule(ContactRule::default())
    .unwrap();
    let a0 = s.assembly().cell().area();
    let mut area_rate = 0.0;
    let mut steps = 0;
    while s.strain_yy() > -0.10 {
        steps += 1;
        // Strain increments of 1e-3: about 105 steps (ln 0.9 / 1e-3).
        assert!(
            steps < 1_000,
            "strain {} after {steps} steps",
            s.strain_yy()
        );
        let st = s.step().unwrap();
        assert!((st.stress[1] / -1e-4 - 1.0).abs() < 1e-9);
        area_rate += (st.rate[0] + st.rate[1]) * st.dt;
    }
    assert!(s.assembly().contacts().len() > nc0);
    assert!(s
        .assembly()
        .fractional()
        .iter()
        .all(|q| (0.0..=1.0).contains(&q.x) && (0.0..=1.0).contains(&q.y)));
    // ln(A/A0) = integral of the trace of L, to first order in the step.
    let la = (s.assembly().cell().area() / a0).ln();
    assert!(
        (la - area_rate).abs() < 0.02 * area_rate.abs(),
        "{la} vs {area_rate}"
    );
}

// ---------------------------------------------------------------- local estimates

use viscodem::contact::{lucy, lucy_inside, Corrected, Local, LocalVariant};
use viscodem::fabric::PsiPolicy;
use viscodem::scene::hex_lattice;

#[test]
fn lucy_kernel_and_its_clipped_integral() {
    let h = 2.0;
    // Normalisation by a fine radial rule.
    let n = 20_000;
    let ds = h / n as f64;
    let total: f64 = (0..n)
        .map(|k| {
            let s = (k as f64 + 0.5) * ds;
            lucy(s, h) * 2.0 * PI * s * ds
        })
        .sum();
    assert!((total - 1.0).abs() < 1e-7);
    assert_eq!(lucy(h, h), 0.0);
    let (lo, hi) = (DVec2::ZERO, DVec2::splat(100.0));
    assert_eq!(lucy_inside(DVec2::splat(50.0), h, lo, hi), 1.0);
    // On a straight edge: half; at a corner: a quarter (midpoint rule, 16 x 48 cells).
    assert!((lucy_inside(DVec2::new(50.0, 0.0), h, lo, hi) - 0.5).abs() < 5e-3);
    assert!((lucy_inside(DVec2::ZERO, h, lo, hi) - 0.25).abs() < 5e-3);
}

/// On a hexagonal lattice (harmonics 2 and 4 of the fabric vanish) the local law gives
/// every contact, at the free surface too, the coefficient of eq. 9 with the lattice's own
/// `Z = 6` and density (boundary-aware kernel normalisation); the global law, whose
/// `gamma` and `Z` include the surface deficit, differs from it by the edge fraction.
#[test]
fn local_law_on_a_lattice_is_uniform_up_to_the_surface() {
    let (a, d, rho) = (0.5, 0.98, 1.0);
    let spec = hex_lattice(30, 30, a, d, rho, 0.0, 1).unwrap();
    let m = PI * a * a * rho;
    let gamma = m / (3f64.sqrt() / 2.0 * d * d);
    let c = 8.0 / (5.0 * PI);
    let expect = 2.0 * m * c / (d * d * (6.0 / (2.0 * PI)) * gamma);
    for law in [
        Local::fourier(1.0, 3.0).unwrap(),
        Local::with_variant(
            1.0,
            5.0,
            LocalVariant::Fourier {
                policy: PsiPolicy::Error,
            },
        )
        .unwrap(),
        Local::exact(1.0, 4.0, 0.1).unwrap(),
    ] {
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .law(law.clone())
            .build()
            .unwrap();
        sim.observe().unwrap();
        let e = sim.contacts().eta_hat();
        let (lo, hi) = e
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, h), &v| (l.min(v), h.max(v)));
        // Surface particles miss contacts (smaller Z_p) and the kernel sums are discrete.
        let mut s = e.to_vec();
        s.sort_by(f64::total_cmp);
        let q = |f: f64| s[((s.len() - 1) as f64 * f) as usize] / expect;
        assert!(
            lo / expect > 0.8 && hi / expect < 2.0,
            "{}: {} - {}",
            law.radius(),
            lo / expect,
            hi / expect
        );
        // The interior (median) contact within 0.5 % of the lattice value; what deviates
        // is the band within R of the surface, where the fabric really is anisotropic.
        assert!((q(0.5) - 1.0).abs() < 5e-3, "median {}", q(0.5));
        assert!(q(0.1) > 0.95);
    }
    let mut glob = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .law(Corrected::new(1.0).unwrap())
        .build()
        .unwrap();
    glob.observe().unwrap();
    let g0 = glob.contacts().eta_hat()[0];
    assert!(
        g0 / expect > 1.02,
        "the global estimate sees the surface deficit: {}",
        g0 / expect
    );
}

#[test]
fn local_law_refuses_bad_parameters() {
    assert!(Local::fourier(1.0, 0.0).is_err());
    assert!(Local::fourier(-1.0, 3.0).is_err());
    assert!(Local::exact(1.0, 3.0, -0.5).is_err());
    assert!(Local::with_variant(
        1.0,
        3.0,
        LocalVariant::Fourier {
            policy: PsiPolicy::Floor(2.0)
        }
    )
    .is_err());
}

/// The local law runs the paper's compression to 5 % on a small specimen with every
/// dashpot finite and positive, and the measured viscosity stays within the band the
/// global laws give.
#[test]
fn local_law_runs_a_uniaxial_test() {
    let spec = disordered_packing(&PackingParams {
        n: 300,
        sweeps: 100,
        ..PackingParams::default()
    })
    .unwrap();
    let mut sim = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .rule(ContactRule::default())
        .law(Local::fourier(1.0, 4.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Strain(2e-3)).unwrap())
        .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
        .build()
        .unwrap();
    while sim.strain() > -0.05 {
        sim.step().unwrap();
    }
    let o = sim.observe().unwrap();
    assert!(sim
        .contacts()
        .eta_hat()
        .iter()
        .all(|e| e.is_finite() && *e > 0.0));
    assert!(o.eta_meas > 0.6 && o.eta_meas < 1.1, "{}", o.eta_meas);
}

/// Simple shear of a Bravais lattice through its Lees-Edwards images: every branch
/// vector follows the cell's deformation gradient exactly (the lattice deforms affinely),
/// and the shear stress is the relaxed (= affine) shear viscosity times the rate.
#[test]
fn simple_shear_of_a_lattice_is_affine_through_the_images() {
    let lat = periodic_hex_lattice(8, 8, 0.5, 1.0, 1.0).unwrap();
    let r0: Vec<DVec2> = (0..lat.contacts().len()).map(|c| lat.branch(c)).collect();
    let gamma_dot = 1e-2;
    let mut s = PeriodicSimulation::new(
        lat.clone(),
        Box::new(Raw::constant(1.0).unwrap()),
        MacroControl::strain_rate([0.0, 0.0, gamma_dot]),
        PeriodicIntegrator::InertiaFree { dt: 1.0 },
    )
    .unwrap();
    let h = homogenise(&lat, &vec![1.0; lat.contacts().len()], 0.0).unwrap();
    let mut first = None;
    for _ in 0..20 {
        let st = s.step().unwrap();
        first.get_or_insert(st.stress[2]);
    }
    assert!((first.unwrap() - h.relaxed_voigt[2][2] * gamma_dot).abs() < 1e-12);
    let f = s.deformation();
    assert!(
        f.x_axis.y.abs() + f.y_axis.x.abs() > 0.1,
        "the cell is sheared: {f:?}"
    );
    let a = s.assembly();
    for (c, r) in r0.iter().enumerate() {
        assert!((a.branch(c) - f * *r).length() < 1e-9, "contact {c}");
    }
}
