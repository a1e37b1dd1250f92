//! Facts the redesign's mutation sample found unasserted (docs/testing.md, "After the
//! one-engine redesign"): each test names the survivor it kills.

use glam::DVec2;
use std::f64::consts::PI;
use viscodem::contact::{ContactRule, Raw};
use viscodem::contact::{Exact, Tangential};
use viscodem::fabric::{harmonics, solve_isotropic_weights, FourierPsi, WeightPolicy};
use viscodem::integrate::Explicit;
use viscodem::periodic::{Calibrator, MacroControl, PeriodicIntegrator, PeriodicSimulation};
use viscodem::scene::periodic_packing;
use viscodem::scene::{disordered_packing, PackingParams};
use viscodem::{Domain, Group, ParticleStorage, Particles, Simulation};

/// `FourierPsi::check_order`: the largest order is accepted, one more is refused.
#[test]
fn fourier_order_boundary() {
    let k = FourierPsi::MAX_ORDER;
    assert_eq!(FourierPsi::check_order(k).unwrap(), k);
    assert!(FourierPsi::check_order(k + 1).is_err());
}

/// `FourierPsi::minimum` refines the grid minimum (golden section): for
/// `psi = Z/(2 pi) (1 + a cos 2t + b sin 2t)` the minimum lies at `2t = atan2(b, a) + pi`
/// with value `Z/(2 pi) (1 - sqrt(a^2 + b^2))`, off the search grid (a grid-only answer
/// errs by 5e-4 rad and 2e-7 in value).
#[test]
fn psi_minimum_is_refined_off_the_grid() {
    let (z, a, b) = (4.0, 0.5, 0.3);
    let p = FourierPsi::new(z, vec![a], vec![b]).unwrap();
    let (t, v) = p.minimum();
    let t_star = ((b.atan2(a) + PI) / 2.0).rem_euclid(PI);
    let v_star = z / (2.0 * PI) * (1.0 - (a * a + b * b).sqrt());
    assert!((t - t_star).abs() < 1e-6, "{t} vs {t_star}");
    assert!((v - v_star).abs() < 1e-12, "{v} vs {v_star}");
}

/// `Calibrator::factor_with` is `1 + w . (h_2c, h_2s, h_4c, h_4s)`; a new calibrator has
/// zero harmonic weights and scale 1.
#[test]
fn calibrator_factor_and_initial_weights() {
    let n = DVec2::new(0.6, 0.8);
    let w = [0.1, -0.2, 0.3, 0.05];
    let h = harmonics(n);
    let want = 1.0 + 0.1 * h[1] - 0.2 * h[2] + 0.3 * h[3] + 0.05 * h[4];
    assert!((Calibrator::factor_with(&w, n) - want).abs() < 1e-15);
    let c = Calibrator::new(1.0, 1).unwrap();
    assert_eq!(c.weights(), [0.0; 4]);
    assert_eq!(c.scale(), 1.0);
    assert_eq!(c.multiplier(n), 1.0);
}

/// `NeighbourSearch::form`: a scene at rest builds its candidate list once, however many
/// steps it takes (a rebuild needs a particle to move half the skin).
#[test]
fn neighbour_search_rebuilds_only_after_half_the_skin() {
    let spec = disordered_packing(&PackingParams {
        n: 120,
        sweeps: 60,
        ..PackingParams::default()
    })
    .unwrap();
    let mut sim = Simulation::builder(spec.particles)
        .contacts(spec.bonds)
        .rule(ContactRule::default())
        .law(Raw::constant(1.0).unwrap())
        .integrator(Explicit::fixed(1e-3).unwrap())
        .build()
        .unwrap();
    for _ in 0..20 {
        sim.step().unwrap();
    }
    assert_eq!(sim.counters().contact_formation_checks, 20);
    assert_eq!(sim.counters().neighbour_searches, 1);
}

/// The search through the seam of a domain periodic along x keeps pairs within
/// `a_i + a_j + skin` (squared distance against the squared reach): large disks
/// (`a = 5`, skin 1.5, reach 11.5) 11 apart through the seam are candidates from the first
/// search and touch after one of them moved 1 (the rebuild after 0.75 keeps them).
#[test]
fn large_disks_form_a_contact_through_the_seam() {
    let (a, w) = (5.0, 30.0);
    let x = vec![DVec2::new(2.0, 0.0), DVec2::new(21.0, 0.0)];
    let mut p = Particles::uniform(x, a, 1.0, vec![Group::Free; 2]).unwrap();
    p = Particles::new(
        p.positions().to_vec(),
        vec![DVec2::new(-1.0, 0.0), DVec2::ZERO],
        p.radii().to_vec(),
        p.masses().to_vec(),
        p.groups().to_vec(),
    )
    .unwrap();
    let mut sim = Simulation::builder(p)
        .domain(Domain::periodic_x(w).unwrap())
        .law(Raw::constant(1.0).unwrap())
        .integrator(Explicit::fixed(1e-2).unwrap())
        .build()
        .unwrap();
    assert_eq!(sim.contacts().len(), 0);
    let mut steps = 0;
    while sim.contacts().is_empty() && steps < 300 {
        sim.step().unwrap();
        steps += 1;
    }
    assert_eq!(sim.contacts().len(), 1, "no contact after {steps} steps");
    assert!((95..=110).contains(&steps), "formed after {steps} steps");
    assert_ne!(sim.contacts().images().unwrap()[0], [0, 0]);
}

/// `periodic_packing` reaches the packing fraction it is asked for (the solid area
/// `sum pi a^2` sizes the cell) in a cell of the aspect ratio asked for (width over
/// height).
#[test]
fn periodic_packing_reaches_its_packing_fraction() {
    for (phi, aspect) in [(0.75, 1.0), (0.84, 2.0)] {
        let asm = periodic_packing(&PackingParams {
            n: 150,
            phi,
            aspect,
            sweeps: 40,
            ..PackingParams::default()
        })
        .unwrap();
        assert!(
            (asm.packing_fraction() - phi).abs() < 1e-9,
            "{} vs {phi}",
            asm.packing_fraction()
        );
        let [lx, ly] = asm.cell().widths();
        assert!((lx / ly / aspect - 1.0).abs() < 1e-12, "{lx} x {ly}");
    }
}

/// The exact weights' active set: clipped weights sit at the floor and the loop re-solves
/// the others until no weight is below it (a strongly anisotropic fabric needs clipping).
#[test]
fn clipped_weights_respect_the_floor() {
    let mut normals = vec![];
    for k in 0..60 {
        let t = -0.2 + 0.4 * k as f64 / 59.0;
        normals.push(DVec2::from_angle(t));
    }
    for t in [0.7, 0.9, 1.4, 1.6, 1.75, 2.3, 2.5] {
        normals.push(DVec2::from_angle(t));
    }
    let mean = 1.0;
    let floor = 0.2;
    let (report, w) =
        solve_isotropic_weights(&normals, None, mean, None, WeightPolicy::Clip { floor }).unwrap();
    assert!(report.clipped > 0, "{report:?}");
    assert!(report.min_unconstrained < floor, "{report:?}");
    let wmin = w.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(
        wmin >= floor * mean * (1.0 - 1e-12),
        "smallest weight {wmin}"
    );
    let m = w.iter().sum::<f64>() / w.len() as f64;
    assert!((m - mean).abs() < 1e-9 * mean, "mean weight {m}");
}

/// The stress of a periodic cell with tangential dashpots and spins (`cell_stress`, its
/// tangential and torque terms) under an imposed rate is the relaxed tensor (with spins)
/// times the rate, as for normal dashpots (tests/beyond.rs).
#[test]
fn stress_of_a_cell_with_spins_is_the_relaxed_tensor_times_the_rate() {
    let asm = periodic_packing(&PackingParams {
        n: 150,
        phi: 0.9,
        seed: 7,
        sweeps: 150,
        stages: 20,
        ..PackingParams::default()
    })
    .unwrap();
    let e = [2e-4, -1e-4, 5e-5];
    let mut s = PeriodicSimulation::new(
        asm,
        Box::new(Tangential::new(Exact::new(1.0).unwrap(), 0.6).unwrap()),
        MacroControl::strain_rate(e),
        PeriodicIntegrator::InertiaFreeStrain { increment: 1e-3 },
    )
    .unwrap();
    let h = s.homogenise().unwrap();
    let st = s.step().unwrap();
    let scale = h.relaxed_voigt[0][0] * 2e-4;
    for (i, row) in h.relaxed_voigt.iter().enumerate() {
        let expect: f64 = row.iter().zip(&e).map(|(m, v)| m * v).sum();
        assert!(
            (st.stress[i] - expect).abs() < 1e-9 * scale,
            "{i}: {} vs {expect}",
            st.stress[i]
        );
    }
}

/// Survivors of the sample at the one-pipeline commit (docs/testing.md, third round).
mod one_pipeline_round {
    use glam::DVec2;
    use viscodem::contact::{ContactRule, Raw};
    use viscodem::integrate::Explicit;
    use viscodem::loading::{GroupVelocity, LoadContext, Transmission, UniaxialStress};
    use viscodem::scene::hex_lattice;
    use viscodem::{Group, ParticleStorage, Simulation, Space, Tensor4, Vector, D2};

    /// `group_motion`: with every group prescribed (the free one too) the walls' sums are
    /// still taken: from rest, a wall's reaction is `M v / dt` (no dashpot is strained by
    /// a uniform motion).
    #[test]
    fn every_group_prescribed_still_reports_reactions() {
        let s = hex_lattice(6, 6, 0.5, 0.98, 1.0, 0.0, 1).unwrap();
        let v = DVec2::new(0.3, -0.2);
        let dt = 0.01;
        let mut sim = Simulation::builder(s.particles.clone())
            .rule(ContactRule::bonded())
            .contacts(s.bonds.clone())
            .law(Raw::constant(1.0).unwrap())
            .integrator(Explicit::fixed(dt).unwrap())
            .loading(GroupVelocity::new(Group::Top, v).unwrap())
            .loading(GroupVelocity::new(Group::Bottom, v).unwrap())
            .loading(GroupVelocity::new(Group::Free, v).unwrap())
            .build()
            .unwrap();
        let info = sim.step().unwrap();
        let p = sim.particles();
        let m_top: f64 = p
            .masses()
            .iter()
            .zip(p.groups())
            .filter(|(_, g)| **g == Group::Top)
            .map(|(m, _)| m)
            .sum();
        let t = Group::Top.index();
        approx::assert_relative_eq!(info.reaction_x[t], m_top * v.x / dt, max_relative = 1e-12);
        approx::assert_relative_eq!(info.reaction[t], m_top * v.y / dt, max_relative = 1e-12);
    }

    /// `group_motion`, rigid platen: from rest the platen's velocity after one explicit
    /// step is `dt F / M`, also when that exceeds 1 m/s per kilogram of platen (the update
    /// is a division, not a remainder).
    #[test]
    fn rigid_platen_velocity_after_one_explicit_step() {
        let s = hex_lattice(6, 6, 0.5, 0.98, 1.0, 0.0, 1).unwrap();
        let sigma = 1e3;
        let dt = 0.01;
        let mut sim = Simulation::builder(s.particles.clone())
            .rule(ContactRule::bonded())
            .contacts(s.bonds.clone())
            .law(Raw::constant(1.0).unwrap())
            .integrator(Explicit::fixed(dt).unwrap())
            .loading(UniaxialStress::new(sigma, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        let width = {
            let p = sim.particles();
            viscodem::measure::Extent::<D2>::of(p.positions(), p.radii()).width()
        };
        sim.step().unwrap();
        let p = sim.particles();
        let top: Vec<usize> = (0..p.len())
            .filter(|&i| p.groups()[i] == Group::Top)
            .collect();
        let m_top: f64 = top.iter().map(|&i| p.masses()[i]).sum();
        let want = dt * sigma * width / m_top;
        assert!(want > 1.0, "the test needs dt F > M: {want}");
        for &i in &top {
            approx::assert_relative_eq!(p.velocities()[i].y, want, max_relative = 1e-12);
        }
    }

    /// `LoadContext::width`: the envelope's width, or the period along x.
    #[test]
    fn load_context_width() {
        let x = [DVec2::new(0.0, 0.0), DVec2::new(3.0, 1.0)];
        let r = [0.5, 0.25];
        let m = [1.0, 1.0];
        let g = [Group::Free; 2];
        let mut ctx = LoadContext::<D2> {
            positions: &x,
            velocities: &x,
            radii: &r,
            masses: &m,
            groups: &g,
            time: 0.0,
            period_x: None,
            period_y: None,
        };
        assert_eq!(ctx.width(), 3.25 + 0.5);
        ctx.period_x = Some(7.0);
        assert_eq!(ctx.width(), 7.0);
    }

    /// The scalar spin's vector operations and a dimension's components.
    #[test]
    fn scalar_spin_and_components() {
        assert_eq!(<f64 as Vector>::length_squared(-3.0), 9.0);
        assert_eq!(<f64 as Vector>::length(-3.0), 3.0);
        assert_eq!(<f64 as Vector>::dot(2.0, -4.0), -8.0);
        let v = DVec2::new(0.25, -2.0);
        assert_eq!(D2::component(v, 0), 0.25);
        assert_eq!(D2::component(v, 1), -2.0);
        assert_eq!(D2::from_components(&[0.25, -2.0]), v);
        assert_eq!(D2::dot(v, DVec2::new(4.0, 1.0)), -1.0);
    }

    /// `Tensor4::major_symmetry_error` of a tensor without major symmetry.
    #[test]
    fn major_symmetry_error_of_an_asymmetric_tensor() {
        let t = Tensor4::<D2>::from_fn(|i, j, k, l| {
            if (i, j, k, l) == (0, 0, 1, 1) {
                1.0
            } else {
                0.0
            }
        });
        assert_eq!(t.major_symmetry_error(), 1.0);
        assert_eq!(Tensor4::<D2>::lame(1.0, 0.5).major_symmetry_error(), 0.0);
    }

    /// `Tangential::initial_needs` is the inner law's.
    #[test]
    fn tangential_initial_needs_are_the_inner_laws() {
        use viscodem::contact::{ContactLaw, Tangential};
        let inner = Raw::matching_eq9(1.0).unwrap();
        let want = ContactLaw::<D2>::initial_needs(&inner);
        assert_ne!(
            want,
            viscodem::contact::Needs::NONE,
            "the test needs a law with initial needs"
        );
        let t = Tangential::new(inner, 0.1).unwrap();
        assert_eq!(ContactLaw::<D2>::initial_needs(&t), want);
    }

    /// `Cell::boxed` spans its edges; `PeriodicAssembly::gamma` is the mass over the area;
    /// `translate` wraps (the images follow: branches unchanged).
    #[test]
    fn boxed_cell_gamma_and_wrap() {
        use glam::{DMat3, DVec3};
        use viscodem::periodic::Cell;
        use viscodem::scene::periodic_hex_lattice;
        let c = Cell::<viscodem::D3>::boxed(DVec3::new(2.0, 3.0, 4.0)).unwrap();
        assert_eq!(c.matrix(), DMat3::from_diagonal(DVec3::new(2.0, 3.0, 4.0)));
        assert_eq!(c.area(), 24.0);
        let mut asm = periodic_hex_lattice(6, 6, 0.5, 1.0, 2.0).unwrap();
        let mass: f64 = asm.masses().iter().sum();
        approx::assert_relative_eq!(asm.gamma(), mass / asm.cell().area(), max_relative = 1e-15);
        let b0: Vec<DVec2> = (0..asm.contacts().len()).map(|k| asm.branch(k)).collect();
        asm.translate(DVec2::new(0.7, -0.45)).unwrap();
        assert!(asm
            .fractional()
            .iter()
            .all(|s| (0.0..1.0).contains(&s.x) && (0.0..1.0).contains(&s.y)));
        for (k, b) in b0.iter().enumerate() {
            assert!((asm.branch(k) - *b).length() < 1e-12, "contact {k}");
        }
    }

    /// `Calibrator::beta` reports the tangential ratio it calibrates; `PackingState`
    /// refuses non-positive fields.
    #[test]
    fn calibrator_beta_and_packing_state() {
        use viscodem::fabric::PackingState;
        use viscodem::periodic::Calibrator;
        assert_eq!(Calibrator::new(1.0, 1).unwrap().beta(), None);
        let c = Calibrator::new(1.0, 1)
            .unwrap()
            .with_tangential(0.3)
            .unwrap();
        assert_eq!(c.beta(), Some(0.3));
        let ok = PackingState {
            gamma: 1.0,
            a: 0.5,
            rho: 1.0,
            r: 1.0,
        };
        assert!(ok.validate().is_ok());
        for bad in [
            PackingState { gamma: 0.0, ..ok },
            PackingState { a: -1.0, ..ok },
            PackingState {
                rho: f64::NAN,
                ..ok
            },
            PackingState { r: 0.0, ..ok },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    /// `BackwardEuler::solver_stats` reports its factorisations and their time.
    #[test]
    fn backward_euler_reports_its_solver() {
        use viscodem::integrate::BackwardEuler;
        let s = hex_lattice(6, 6, 0.5, 0.98, 1.0, 0.0, 1).unwrap();
        let mut sim = Simulation::builder(s.particles.clone())
            .rule(ContactRule::bonded())
            .contacts(s.bonds.clone())
            .law(Raw::constant(1.0).unwrap())
            .integrator(BackwardEuler::new(0.1).unwrap())
            .build()
            .unwrap();
        for _ in 0..3 {
            sim.step().unwrap();
        }
        let st = sim.solver_stats().unwrap();
        assert_eq!(st.numeric, 3);
        assert!(st.unknowns > 0 && st.nonzeros > 0);
        assert!(st.numeric_s > 0.0 && st.assemble_s > 0.0, "{st:?}");
    }

    /// Steps that are not of unit length: backward Euler moves a translating lattice by
    /// `v dt`; an inertia-free cell step turns the angles by `omega dt`; the explicit cell
    /// step's bound is `m / sum_c max(eta_hat, 2 eta_t)` (the translational term binds on
    /// a hexagonal lattice with `beta = 0.1`: six contacts, `m / (6 eta_hat)`).
    #[test]
    fn steps_of_other_lengths() {
        use viscodem::contact::Tangential;
        use viscodem::integrate::{BackwardEuler, InertiaFree, StepControl};
        use viscodem::periodic::{MacroControl, PeriodicSimulation};
        use viscodem::scene::periodic_hex_lattice;
        let s = hex_lattice(6, 6, 0.5, 0.98, 1.0, 0.0, 1).unwrap();
        let v = DVec2::new(0.3, -0.1);
        let mut p = s.particles.clone();
        let x0 = p.positions().to_vec();
        p.split_mut().v.fill(v);
        let dt = 0.25;
        let mut sim = Simulation::builder(p)
            .rule(ContactRule::bonded())
            .contacts(s.bonds.clone())
            .law(Raw::constant(1.0).unwrap())
            .integrator(BackwardEuler::new(dt).unwrap())
            .build()
            .unwrap();
        sim.step().unwrap();
        for (x, x0) in sim.particles().positions().iter().zip(&x0) {
            assert!((*x - (*x0 + v * dt)).length() < 1e-12);
        }
        let law = || Tangential::new(Raw::constant(1.0).unwrap(), 0.1).unwrap();
        let cell = periodic_hex_lattice(6, 6, 0.5, 1.0, 1.0).unwrap();
        let mut c = PeriodicSimulation::builder(cell.clone())
            .law(law())
            .control(MacroControl::strain_rate([1e-3, -2e-3, 5e-4]))
            .integrator(InertiaFree::new(StepControl::Time(dt)).unwrap())
            .build_periodic()
            .unwrap();
        c.step().unwrap();
        let (w, a) = (c.spins().unwrap(), c.simulation().angles().unwrap());
        for (w, a) in w.iter().zip(a) {
            assert!((a - w * dt).abs() <= 1e-15 * w.abs().max(1e-300));
        }
        let mut e = PeriodicSimulation::builder(cell)
            .law(law())
            .control(MacroControl::strain_rate([1e-3, -2e-3, 5e-4]))
            .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
            .build_periodic()
            .unwrap();
        e.step().unwrap();
        let m = std::f64::consts::PI * 0.25;
        approx::assert_relative_eq!(
            e.simulation().last_step().stable_dt,
            m / 6.0,
            max_relative = 1e-12
        );
    }

    /// `FourierPsi::value_checked_at` with a floor clamps to `f Z / (2 pi)` where the
    /// estimate dips below it, and leaves it alone elsewhere.
    #[test]
    fn psi_floor_is_a_fraction_of_the_isotropic_density() {
        use viscodem::fabric::{FourierPsi, PsiPolicy};
        let z = 4.0;
        // psi = Z/(2 pi) (1 + 0.9 cos 2t): 0.1 Z/(2 pi) at t = pi/2.
        let p = FourierPsi::new(z, vec![0.9], vec![0.0]).unwrap();
        let iso = z / (2.0 * std::f64::consts::PI);
        let at = |t: f64| DVec2::new(t.cos(), t.sin());
        let low = p
            .value_checked_at(at(std::f64::consts::FRAC_PI_2), PsiPolicy::Floor(0.5))
            .unwrap();
        approx::assert_relative_eq!(low, 0.5 * iso, max_relative = 1e-14);
        let high = p.value_checked_at(at(0.0), PsiPolicy::Floor(0.5)).unwrap();
        approx::assert_relative_eq!(high, 1.9 * iso, max_relative = 1e-14);
    }
}

/// Survivors left after the one-pipeline round (docs/testing.md, fourth round).
mod fourth_round {
    use std::f64::consts::PI;
    use viscodem::fabric::FourierPsi;

    /// A small deterministic generator (64-bit LCG) for reproducible random cases.
    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    /// `FourierPsi::minimum` finds the global minimum of densities with several local
    /// minima (order 6, random coefficients): its grid of `64 (K + 1)` equally spaced
    /// angles puts a node within `pi / (64 (K + 1))` of every minimum, so the best node
    /// lies in the deepest basin and the refinement reaches its bottom. Checked against
    /// a scan of 200,000 angles: the result is never above it (beyond round-off) and
    /// within `1e-9 Z` of it.
    #[test]
    fn psi_minimum_is_global_for_many_local_minima() {
        let mut s = 7u64;
        let k = 6;
        for case in 0..60 {
            let a: Vec<f64> = (0..k).map(|_| 0.3 * (2.0 * lcg(&mut s) - 1.0)).collect();
            let b: Vec<f64> = (0..k).map(|_| 0.3 * (2.0 * lcg(&mut s) - 1.0)).collect();
            let p = FourierPsi::new(5.0, a, b).unwrap();
            let (t, v) = p.minimum();
            assert!((0.0..PI).contains(&t), "case {case}: angle {t}");
            assert_eq!(v, p.value(t), "case {case}");
            let m = 200_000;
            let scan = (0..m)
                .map(|q| p.value(PI * q as f64 / m as f64))
                .fold(f64::INFINITY, f64::min);
            assert!(
                v <= scan + 1e-12,
                "case {case}: {v} above the scan's {scan}"
            );
            assert!(scan - v < 1e-9 * 5.0, "case {case}: {v} vs {scan}");
        }
    }

    /// The work counters show that a scene pays only for what it declares: the explicit
    /// step with a constant law and no break rule computes the normals itself (no stored
    /// geometry pass on a step; an observation refreshes it once), backward Euler reads
    /// the stored geometry on every step; a strain-rate loading adds no force (no
    /// external-force array is assembled), a uniaxial stress adds one on every step.
    #[test]
    fn counters_show_the_stages_a_scene_pays_for() {
        use viscodem::contact::{ContactRule, Raw};
        use viscodem::integrate::{BackwardEuler, Explicit, Integrator};
        use viscodem::loading::{Loading, StrainRate, Transmission, UniaxialStress};
        use viscodem::scene::hex_lattice;
        use viscodem::{Simulation, D2};
        let s = hex_lattice(6, 6, 0.5, 0.98, 1.0, 0.0, 1).unwrap();
        let run = |integrator: Box<dyn Integrator<D2>>, loading: Box<dyn Loading<D2>>| {
            let mut sim = Simulation::builder(s.particles.clone())
                .rule(ContactRule::bonded())
                .contacts(s.bonds.clone())
                .law(Raw::constant(1.0).unwrap())
                .integrator_boxed(integrator)
                .loading_boxed(loading)
                .build()
                .unwrap();
            for _ in 0..5 {
                sim.step().unwrap();
            }
            let stepped = *sim.counters();
            sim.observe().unwrap();
            (stepped, *sim.counters())
        };
        let rate = || Box::new(StrainRate::new(1e-3).unwrap()) as Box<dyn Loading<D2>>;
        let stress = || {
            Box::new(UniaxialStress::new(1e-3, Transmission::Platens).unwrap())
                as Box<dyn Loading<D2>>
        };
        let explicit = || Box::new(Explicit::fixed(1e-3).unwrap()) as Box<dyn Integrator<D2>>;
        let (c, observed) = run(explicit(), rate());
        assert_eq!(c.steps, 5);
        assert_eq!(c.geometry_updates, 0, "{c:?}");
        assert_eq!(observed.geometry_updates, 1, "{observed:?}");
        assert_eq!(c.external_force_assemblies, 0, "{c:?}");
        let (c, _) = run(explicit(), stress());
        assert_eq!(c.geometry_updates, 0, "{c:?}");
        assert_eq!(c.external_force_assemblies, 5, "{c:?}");
        let implicit = Box::new(BackwardEuler::new(1e-3).unwrap());
        let (c, _) = run(implicit, rate());
        assert_eq!(c.geometry_updates, 5, "{c:?}");
        assert_eq!(c.external_force_assemblies, 0, "{c:?}");
    }

    /// The relaxed calibration with a tangential ratio started far above its solution
    /// (`beta0` from 2 to 50): the undamped Newton step on `beta` would land below zero,
    /// where a tangential dashpot pushes along the sliding motion; the damped step halves
    /// until `beta >= 0`, and the calibration converges to the positive ratio that gives
    /// the lateral ratio 1/3 (the same one from every start).
    #[test]
    fn calibration_keeps_beta_positive_from_far_starts() {
        use viscodem::contact::Exact;
        use viscodem::periodic::{
            Calibrator, MacroControl, PeriodicIntegrator, PeriodicSimulation,
        };
        use viscodem::scene::periodic_packing;
        use viscodem::scene::PackingParams;
        let asm = periodic_packing(&PackingParams {
            n: 200,
            phi: 0.92,
            seed: 11,
            sweeps: 150,
            stages: 20,
            ..PackingParams::default()
        })
        .unwrap();
        let mut betas = vec![];
        for beta0 in [2.0, 5.0, 20.0, 50.0] {
            let cal = Calibrator::new(1.0, 1)
                .unwrap()
                .with_tangential(beta0)
                .unwrap();
            let mut s = PeriodicSimulation::new(
                asm.clone(),
                Box::new(Exact::new(1.0).unwrap()),
                MacroControl::uniaxial_stress(1e-4),
                PeriodicIntegrator::InertiaFreeStrain { increment: 1e-3 },
            )
            .unwrap()
            .with_calibration(cal);
            let st = s.step().unwrap();
            let rep = st.calibration.unwrap();
            assert!(rep.converged, "beta0 {beta0}: {rep:?}");
            assert!(rep.beta > 0.0, "beta0 {beta0}: {rep:?}");
            assert!(
                (st.lateral_ratio() - 1.0 / 3.0).abs() < 1e-6,
                "beta0 {beta0}"
            );
            betas.push(rep.beta);
        }
        for b in &betas {
            approx::assert_relative_eq!(*b, betas[0], max_relative = 1e-4);
        }
    }
}
