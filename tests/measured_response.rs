//! The measured response of a bounded specimen and its parts (docs/measured-response.md):
//! the relaxed tensor of a specimen's interior under kinematic boundary conditions
//! (`periodic::homogenise_kinematic`, its surface layer held at the affine velocity).

use viscodem::contact::ContactList;
use viscodem::measure::surface_layer;
use viscodem::measure::Extent;
use viscodem::periodic::{homogenise_kinematic, DampingSystem, Homogenised};
use viscodem::scene::{disordered_packing, hex_lattice, PackingParams, Specimen};
use viscodem::{ParticleStorage, D2};

fn kinematic(s: &Specimen, eta: &[f64], layer: f64) -> Homogenised {
    let p = &s.particles;
    let held = surface_layer::<D2>(p.positions(), p.radii(), layer);
    let area = Extent::of(p.positions(), p.radii()).area();
    let mut sys = DampingSystem::default();
    homogenise_kinematic(
        &mut sys,
        p.positions(),
        p.radii(),
        p.masses(),
        &s.bonds,
        eta,
        0.0,
        &held,
        area,
    )
    .unwrap()
}

fn geometry(s: &mut Specimen) {
    let x = s.particles.positions().to_vec();
    s.bonds.update_geometry(&x).unwrap();
}

/// A hexagonal lattice is a Bravais lattice: every free particle sits at a centre of
/// inversion of its complete neighbourhood, so the interior relaxes affinely and the
/// kinematic relaxed tensor is the affine one (to round-off); it is then also the
/// Love-Weber tensor of the contacts over the envelope area.
#[test]
fn a_lattice_interior_relaxes_affinely() {
    let mut s = hex_lattice(12, 12, 0.5, 0.98, 1.0, 0.0, 1).unwrap();
    geometry(&mut s);
    let eta = vec![1.0; s.bonds.len()];
    let h = kinematic(&s, &eta, 1.5);
    let d = h.relaxed.sub(&h.affine).norm() / h.affine.norm();
    assert!(d < 1e-9, "relaxed - affine: {d:e}");
    let c: &ContactList = &s.bonds;
    let samples = (0..c.len()).map(|k| viscodem::fabric::ContactSample::<D2> {
        normal: c.normals()[k],
        length: c.lengths()[k],
        eta_hat: 1.0,
    });
    let area = Extent::of(s.particles.positions(), s.particles.radii()).area();
    let lw = viscodem::fabric::love_weber_iter(samples, area).unwrap();
    assert!(h.affine.sub(&lw).norm() < 1e-12 * lw.norm());
}

/// A disordered specimen relaxes non-affinely: the kinematic relaxed tensor lies below the
/// affine one and stiffens as the held layer widens (more of the specimen is constrained
/// to the affine motion: the dissipation of a larger constraint set is larger), reaching
/// the affine tensor when every particle is held.
#[test]
fn a_disordered_interior_relaxes_and_stiffens_with_the_layer() {
    let mut s = disordered_packing(&PackingParams {
        n: 400,
        seed: 5,
        ..PackingParams::default()
    })
    .unwrap();
    geometry(&mut s);
    let eta = vec![1.0; s.bonds.len()];
    let d = 2.0 * s.a;
    let mut last = 0.0;
    let mut affine = 0.0;
    for layer in [1.0, 2.0, 4.0, 8.0] {
        let h = kinematic(&s, &eta, layer * d);
        let rel = h.relaxed.uniaxial(1).unwrap().viscosity;
        affine = h.affine.uniaxial(1).unwrap().viscosity;
        assert!(rel < affine, "layer {layer}: {rel} vs affine {affine}");
        assert!(rel > last, "layer {layer}: {rel} after {last}");
        last = rel;
    }
    let all = kinematic(&s, &eta, 1e9);
    approx::assert_relative_eq!(
        all.relaxed.uniaxial(1).unwrap().viscosity,
        affine,
        max_relative = 1e-12
    );
}

/// The relaxed law's defining property: after it calibrates, the interior's relaxed tensor
/// (its surface layer held) with the coefficients it set is isotropic with the uniaxial
/// response `16/15 eta` (to the calibration's tolerance), whatever the base law's drift.
#[test]
fn the_relaxed_law_holds_the_interior_at_the_target() {
    use viscodem::contact::Corrected;
    use viscodem::periodic::Calibrator;
    use viscodem::periodic::Relaxed;
    use viscodem::Simulation;
    let s = disordered_packing(&PackingParams {
        n: 400,
        seed: 7,
        ..PackingParams::default()
    })
    .unwrap();
    let eta = 2.0;
    let layer = 1.0;
    let law = Relaxed::new(
        Corrected::new(eta).unwrap(),
        Calibrator::new(eta, 10).unwrap(),
        layer,
    )
    .unwrap();
    let mut sim = Simulation::builder(s.particles.clone())
        .contacts(s.bonds.clone())
        .law(law)
        .build()
        .unwrap();
    sim.observe().unwrap();
    let p = sim.particles();
    let d = 2.0 * s.a;
    let held = surface_layer::<D2>(p.positions(), p.radii(), layer * d);
    let area = Extent::of(p.positions(), p.radii()).area();
    let c = sim.contacts();
    let h = homogenise_kinematic(
        &mut DampingSystem::default(),
        p.positions(),
        p.radii(),
        p.masses(),
        c,
        c.eta_hat(),
        0.0,
        &held,
        area,
    )
    .unwrap();
    let m = h.relaxed_moduli().unwrap();
    approx::assert_relative_eq!(m.uniaxial, 16.0 / 15.0 * eta, max_relative = 1e-6);
    assert!(m.anisotropy < 1e-6, "anisotropy {}", m.anisotropy);
    // The base law alone is below the target on this interior (the relaxation it corrects).
    let base: Vec<f64> = {
        let mut b = Simulation::builder(s.particles.clone())
            .contacts(s.bonds.clone())
            .law(Corrected::new(eta).unwrap())
            .build()
            .unwrap();
        b.observe().unwrap();
        b.contacts().eta_hat().to_vec()
    };
    let h0 = homogenise_kinematic(
        &mut DampingSystem::default(),
        p.positions(),
        p.radii(),
        p.masses(),
        c,
        &base,
        0.0,
        &held,
        area,
    )
    .unwrap();
    assert!(h0.relaxed_moduli().unwrap().uniaxial < 0.97 * 16.0 / 15.0 * eta);
}

/// The band the relaxed law reaches (docs/measured-response.md), with its parameters as
/// fixed before the runs (layer 1 mean diameter, every 10 evaluations): on the paper
/// specimen `eta_meas` stays within 5 % of `16/15 eta` from 5 % to 30 % in tension and to
/// 20 % in compression (past 25 % it falls below: the surface's share, documented).
#[test]
fn relaxed_law_band_on_the_paper_specimen() {
    use viscodem::experiment::{run_uniaxial, LawChoice, UniaxialCase};
    let spec = viscodem::scene::paper_specimen().unwrap();
    let law = LawChoice::Relaxed {
        layer: 1.0,
        every: 10,
    };
    for (tension, reach) in [(true, 0.30), (false, 0.20)] {
        let case = UniaxialCase {
            max_strain: reach,
            ..UniaxialCase::paper(law, tension)
        };
        let run = run_uniaxial(&spec, &case, |_, _| {}).unwrap();
        for p in run.points.iter().filter(|p| p.strain.abs() >= 0.05 - 1e-9) {
            let r = p.eta_meas / (16.0 / 15.0);
            assert!(
                (r - 1.0).abs() <= 0.05,
                "{} at {}: {r}",
                case.mode(),
                p.strain
            );
        }
    }
}

/// The full band on a 4,000-disk specimen (three seeds measured in
/// docs/measured-response.md; this is seed 4): both modes within 5 % of `16/15 eta` over
/// 5-30 %. About 3 min in release:
/// `cargo test --release --test measured_response -- --ignored`.
#[test]
#[ignore]
fn relaxed_law_full_band_on_4000_disks() {
    use viscodem::experiment::{run_uniaxial, LawChoice, UniaxialCase};
    let spec = disordered_packing(&PackingParams {
        n: 4000,
        seed: 4,
        ..PackingParams::default()
    })
    .unwrap();
    let law = LawChoice::Relaxed {
        layer: 1.0,
        every: 10,
    };
    for tension in [true, false] {
        let run = run_uniaxial(&spec, &UniaxialCase::paper(law, tension), |_, _| {}).unwrap();
        for p in run.points.iter().filter(|p| p.strain.abs() >= 0.05 - 1e-9) {
            let r = p.eta_meas / (16.0 / 15.0);
            assert!((r - 1.0).abs() <= 0.05, "at {}: {r}", p.strain);
        }
    }
}

/// In a domain periodic along x the faces normal to x are a seam, not a surface: the
/// layer holds only the particles near the bounded faces, the envelope's area takes the
/// period along x, and the simulation hands its laws the period
/// (`AssemblyState::periods`), which the relaxed law's layer reads.
#[test]
fn the_layer_of_a_periodic_axis_is_empty() {
    use std::sync::{Arc, Mutex};
    use viscodem::contact::{AssemblyState, ContactGeometry, ContactLaw, Needs};
    use viscodem::measure::{envelope_area_in, surface_layer_in};
    use viscodem::{Domain, Simulation};
    let s = hex_lattice(12, 10, 0.5, 1.0, 1.0, 0.0, 1).unwrap();
    let p = &s.particles;
    let (x, r) = (p.positions(), p.radii());
    let e = Extent::<D2>::of(x, r);
    let w = 12.0;
    let periods = [Some(w), None, None];
    let seam = surface_layer_in::<D2>(x, r, 1.0, &periods);
    let every = surface_layer::<D2>(x, r, 1.0);
    for (i, q) in x.iter().enumerate() {
        let near_y = q.y - e.lo.y < 1.0 || e.hi.y - q.y < 1.0;
        assert_eq!(seam[i], near_y, "particle {i} at {q}");
        let near_x = q.x - e.lo.x < 1.0 || e.hi.x - q.x < 1.0;
        assert_eq!(every[i], near_x || near_y, "particle {i} at {q}");
    }
    assert!(seam.iter().filter(|&&h| h).count() < every.iter().filter(|&&h| h).count());
    assert_eq!(envelope_area_in::<D2>(x, r, &periods), w * e.size().y);
    assert_eq!(envelope_area_in::<D2>(x, r, &[None; 3]), e.area());

    /// A law that records the periods it is handed.
    #[derive(Debug)]
    struct Probe(Arc<Mutex<Vec<[Option<f64>; 3]>>>);
    impl ContactLaw for Probe {
        fn name(&self) -> &'static str {
            "probe"
        }
        fn needs(&self) -> Needs {
            Needs::NONE
        }
        fn is_constant(&self) -> bool {
            false
        }
        fn dashpots(
            &self,
            _g: ContactGeometry<'_>,
            state: &AssemblyState,
            eta_hat: &mut [f64],
        ) -> viscodem::Result<()> {
            self.0.lock().unwrap().push(state.periods);
            eta_hat.fill(1.0);
            Ok(())
        }
    }
    for (domain, want) in [
        (Domain::Bounded, [None; 3]),
        (Domain::periodic_x(w).unwrap(), periods),
    ] {
        let seen = Arc::new(Mutex::new(vec![]));
        let mut sim = Simulation::builder(p.clone())
            .contacts(s.bonds.clone())
            .domain(domain)
            .law(Probe(seen.clone()))
            .build()
            .unwrap();
        sim.step().unwrap();
        let seen = seen.lock().unwrap();
        assert!(!seen.is_empty());
        assert!(seen.iter().all(|&q| q == want), "{seen:?}");
    }
}

/// The second test (docs/measured-response.md, `examples/second_test.rs`): simple shear of
/// a fresh layer (seed 11) periodic in x between bonded platens, predicted from eq. 8 with
/// `nu = 1/4`: shear viscosity `2/5 eta`, with the shear rate of the free particles'
/// affine fit. The relaxed law (layer 1, every 10: its parameters fixed on the uniaxial
/// test) predicts it within 7 % from 5 % to 30 % shear (measured 5.0-6.5 %: the 5 % the
/// issue asks for is not reached, docs/measured-response.md says why), and far better
/// than eq. 9 (15-21 % low). Long: `cargo test --release --test measured_response --
/// --ignored second_test` (about 2 minutes).
#[test]
#[ignore]
fn second_test_simple_shear_is_predicted() {
    use glam::DVec2;
    use viscodem::experiment::LawChoice;
    use viscodem::integrate::{InertiaFree, StepControl};
    use viscodem::loading::GroupVelocity;
    use viscodem::measure::affine_fit;
    use viscodem::scene::{shear_layer, PackingParams};
    use viscodem::{Domain, Group, Simulation};
    let layer = shear_layer(
        &PackingParams {
            seed: 11,
            ..PackingParams::default()
        },
        1.5,
    )
    .unwrap();
    let predicted = 0.4;
    let v = 1e-4;
    let mut errors = vec![];
    for law in [
        LawChoice::Corrected,
        LawChoice::Relaxed {
            layer: 1.0,
            every: 10,
        },
    ] {
        let mut sim = Simulation::builder(layer.particles.clone())
            .domain(Domain::periodic_x(layer.width).unwrap())
            .contacts(layer.bonds.clone())
            .law_boxed(law.build(1.0).unwrap())
            .integrator(InertiaFree::new(StepControl::Time(10.0)).unwrap())
            .loading(GroupVelocity::new(Group::Top, DVec2::new(v, 0.0)).unwrap())
            .loading(GroupVelocity::new(Group::Bottom, DVec2::ZERO).unwrap())
            .build()
            .unwrap();
        let gamma_dot = v / sim.initial_height();
        let free: Vec<usize> = (0..layer.particles.len())
            .filter(|&i| layer.particles.groups()[i] == Group::Free)
            .collect();
        let (mut next, mut worst) = (0.05, 0.0f64);
        while sim.time() * gamma_dot < 0.30 + 1e-9 {
            let info = sim.step().unwrap();
            if sim.time() * gamma_dot >= next - 1e-9 {
                next += 0.05;
                let tau = info.reaction_x[Group::Top.index()] / layer.width;
                let p = sim.particles();
                let xf: Vec<DVec2> = free.iter().map(|&i| p.positions()[i]).collect();
                let vf: Vec<DVec2> = free.iter().map(|&i| p.velocities()[i]).collect();
                let m = tau / affine_fit(&xf, &vf)[0][1];
                worst = worst.max((m / predicted - 1.0).abs());
            }
        }
        errors.push(worst);
    }
    let (eq9, relaxed) = (errors[0], errors[1]);
    assert!(relaxed < 0.07, "relaxed law: {relaxed}");
    assert!(
        eq9 > 2.0 * relaxed,
        "eq. 9 {eq9} against the relaxed law's {relaxed}"
    );
}
