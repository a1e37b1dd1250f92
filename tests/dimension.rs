//! The engine is generic over the dimension in fact: the same `Simulation`, contact list,
//! neighbour search, laws, loadings, integrators and observers step spheres (`D3`), with
//! the debug invariants (energy identities, momentum) checked on every step as in 2D.
//!
//! The scene is a simple cubic lattice of touching spheres bonded along the axes, loaded
//! in uniaxial tension along z between rigid platens. Each z column is a chain of
//! `nz - 1` dashpots in series carrying `F / (nx ny)`; the x and y bonds see no relative
//! normal velocity. With the platen height `h = L (nz - 1)` (`L` the z bond length, `2 a`
//! at the start) and the cross-section `A = (2 a nx)(2 a ny)` the creeping response is
//! exactly `eta_meas = eta_hat L / (4 a^2)` with no lateral strain.

use glam::DVec3;
use viscodem::contact::{ContactList, Raw, Tangential};
use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, Integrator, StepControl};
use viscodem::loading::{Transmission, UniaxialStress};
use viscodem::{Error, Group, ParticleStorage, Particles, Simulation, D3};

const A: f64 = 0.5;

fn lattice(nx: usize, ny: usize, nz: usize) -> Particles<D3> {
    let mut x = vec![];
    let mut g = vec![];
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                x.push(DVec3::new(i as f64, j as f64, k as f64) * (2.0 * A));
                g.push(if k == 0 {
                    Group::Bottom
                } else if k == nz - 1 {
                    Group::Top
                } else {
                    Group::Free
                });
            }
        }
    }
    Particles::uniform(x, A, 1.0, g).unwrap()
}

fn build(integrator: Box<dyn Integrator<D3>>, diagonals: bool) -> Simulation<Particles<D3>, D3> {
    let p = lattice(3, 3, 5);
    let mut b = Simulation::builder(p.clone())
        .law(Raw::constant(2.0).unwrap())
        .integrator_boxed(integrator)
        .loading(UniaxialStress::new(1e-3, Transmission::Platens).unwrap());
    if diagonals {
        // Face diagonals (2 sqrt 2 a) too, not the body diagonals (2 sqrt 3 a): rigid.
        b = b.contacts(ContactList::detect_within(p.positions(), p.radii(), 1.5).unwrap());
    }
    b.build().unwrap()
}

/// `(eta_meas / (eta_hat L / 4 a^2), lateral ratio, strain)` after `steps` steps.
fn run(integrator: Box<dyn Integrator<D3>>, steps: usize) -> (f64, f64, f64) {
    let mut sim = build(integrator, false);
    // Axis bonds of 3 x 3 x 5 spheres: (nx - 1) ny nz + nx (ny - 1) nz + nx ny (nz - 1).
    assert_eq!(sim.contacts().len(), 2 * 3 * 5 + 3 * 2 * 5 + 3 * 3 * 4);
    for _ in 0..steps {
        sim.step().unwrap();
    }
    let o = sim.observe().unwrap();
    let l = o.height / 4.0;
    (
        o.eta_meas / (2.0 * l / (4.0 * A * A)),
        o.lateral_ratio,
        o.strain,
    )
}

/// Backward Euler with steps far above the inertial time and explicit after the inertial
/// transient reach the chains' creeping response.
#[test]
fn sphere_lattice_creeps_as_its_chains() {
    // Backward Euler, dt = 100 inertial times (m / sum eta_hat ~ 0.05 s).
    let (r, lat, strain) = run(Box::new(BackwardEuler::new(5.0).unwrap()), 20);
    assert!((r - 1.0).abs() < 1e-3, "backward Euler eta_meas ratio {r}");
    assert!(lat.abs() < 1e-9, "lateral ratio {lat}");
    assert!(strain > 0.02 && strain < 0.08, "strain {strain}");
    // Explicit: 4000 steps of half the bound, about 100 inertial times.
    let (r, lat, _) = run(
        Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()),
        4000,
    );
    assert!((r - 1.0).abs() < 1e-3, "explicit eta_meas ratio {r}");
    assert!(lat.abs() < 1e-9, "lateral ratio {lat}");
}

/// The axis-bonded lattice is a mechanism (no shear stiffness): in the creeping limit the
/// round-off in its lateral modes grows by `1 / eps` per step, and the inertia-free step
/// refuses it with [`Error::FloppyLoad`] instead of running to infinity, as in 2D. With
/// the face diagonals bonded it is rigid: inertia-free and long backward-Euler steps agree,
/// and it contracts alike along x and y (cubic symmetry).
#[test]
fn sphere_lattice_creeping_limit() {
    let mut sim = build(
        Box::new(InertiaFree::new(StepControl::Strain(1e-3)).unwrap()),
        false,
    );
    let refused = (0..40).find_map(|_| sim.step().err());
    // The drag's share of the power, `R / (R + D)`, is a fraction.
    assert!(
        matches!(refused, Some(Error::FloppyLoad { fraction }) if fraction > 1e-3 && fraction <= 1.0),
        "{refused:?}"
    );
    let ratio = |integrator: Box<dyn Integrator<D3>>, steps: usize| {
        let mut sim = build(integrator, true);
        assert_eq!(
            sim.contacts().len(),
            96 + 2 * (2 * 2 * 5 + 2 * 3 * 4 + 2 * 3 * 4)
        );
        for _ in 0..steps {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        let p = sim.particles();
        let l = viscodem::measure::affine_fit(p.positions(), p.velocities());
        assert!(
            (l[0][0] - l[1][1]).abs() < 1e-9 * l[2][2].abs(),
            "x and y alike: {l:?}"
        );
        (o.eta_meas, o.lateral_ratio)
    };
    // The same four steps of 5 s (100 inertial times each).
    let (eta_if, nu_if) = ratio(
        Box::new(InertiaFree::new(StepControl::Time(5.0)).unwrap()),
        4,
    );
    let (eta_be, nu_be) = ratio(Box::new(BackwardEuler::new(5.0).unwrap()), 4);
    assert!(
        eta_if > 0.0 && nu_if > 0.0 && nu_if < 0.5,
        "{eta_if} {nu_if}"
    );
    assert!((eta_be / eta_if - 1.0).abs() < 1e-3, "{eta_be} vs {eta_if}");
    assert!((nu_be - nu_if).abs() < 1e-3, "{nu_be} vs {nu_if}");
}

/// Objective tangential dashpots in 3D through the whole pipeline: a rigid rotation of the
/// lattice (`v = Omega x r`, every spin `Omega`) produces no force, so explicit and
/// backward Euler steps change no velocity and no spin; with the spins left at zero the
/// same field is resisted (the test would catch a non-objective dashpot).
#[test]
fn sphere_rigid_rotation_produces_no_force() {
    let om = DVec3::new(0.3, -0.8, 0.5);
    for spins_too in [true, false] {
        let integrators: Vec<Box<dyn Integrator<D3>>> = vec![
            Box::new(Explicit::fixed(1e-3).unwrap()),
            Box::new(BackwardEuler::new(1e-1).unwrap()),
        ];
        for integ in integrators {
            let mut sim = Simulation::builder(lattice(3, 3, 3))
                .law(Tangential::new(Raw::constant(1.0).unwrap(), 0.6).unwrap())
                .integrator_boxed(integ)
                .build()
                .unwrap();
            sim.modify_particles(|p| {
                let q = p.split_mut();
                for (x, v) in q.x.iter().zip(q.v.iter_mut()) {
                    *v = om.cross(*x);
                }
            })
            .unwrap();
            if spins_too {
                sim.modify_spins(|w| w.fill(om)).unwrap();
            }
            let v0 = sim.particles().velocities().to_vec();
            let o = sim.observe().unwrap();
            if spins_too {
                assert!(o.dissipation.abs() < 1e-13, "dissipation {}", o.dissipation);
            } else {
                assert!(o.dissipation > 1e-3, "dissipation {}", o.dissipation);
            }
            sim.step().unwrap();
            let dv = sim
                .particles()
                .velocities()
                .iter()
                .zip(&v0)
                .map(|(a, b)| (*a - *b).length())
                .fold(0.0, f64::max);
            let dw = sim
                .spins()
                .unwrap()
                .iter()
                .map(|w| (*w - if spins_too { om } else { DVec3::ZERO }).length())
                .fold(0.0, f64::max);
            if spins_too {
                assert!(dv < 1e-14 && dw < 1e-14, "rigid rotation: dv {dv}, dw {dw}");
            } else {
                assert!(
                    dv > 1e-4 || dw > 1e-4,
                    "a non-rotating field must be resisted"
                );
            }
        }
    }
}

/// The 3D neighbour search forms contacts on touch: compressing the lattice along z by
/// moving the top layer down brings no new pairs (the diagonals stay at `2 sqrt 2 a`), but
/// a sphere pushed into a face-centred hole touches its four neighbours.
#[test]
fn sphere_contacts_form_on_touch() {
    let mut p = lattice(2, 2, 1);
    let mut x = p.positions().to_vec();
    x.push(DVec3::new(A, A, 3.0 * A));
    let mut g = p.groups().to_vec();
    g.push(Group::Free);
    p = Particles::uniform(x, A, 1.0, g).unwrap();
    let mut sim = Simulation::builder(p)
        .law(Raw::constant(1.0).unwrap())
        .integrator(Explicit::fixed(1e-3).unwrap())
        .build()
        .unwrap();
    assert_eq!(sim.contacts().len(), 4);
    sim.modify_particles(|p| {
        p.split_mut().v[4] = DVec3::new(0.0, 0.0, -1.0);
    })
    .unwrap();
    // Touch at height z with (a^2 + a^2 + z^2) = (2a)^2: z = sqrt(2) a.
    for _ in 0..2000 {
        sim.step().unwrap();
        if sim.contacts().len() > 4 {
            break;
        }
    }
    assert_eq!(sim.contacts().len(), 8);
    let z = sim.particles().positions()[4].z;
    assert!(
        z <= 2f64.sqrt() * A + 1e-3 && z > 1.0 * A,
        "touched at z = {z}"
    );
}

/// Eq. 9 in 3D with the isotropic estimate (`psi = Z / 4 pi`, order 0): every contact's
/// coefficient is `2 m C / (r^2 psi gamma)` with `C = 3 eta / (2 pi)` (model.md section 6),
/// `gamma` the mass over the envelope volume. What 3D lacks yet is refused with a typed
/// error, never a panic: a fitted density of higher order, the exact weights, row forces.
#[test]
fn corrected_law_in_3d_and_what_is_not_there_yet() {
    use viscodem::contact::{Corrected, Exact};
    use viscodem::fabric::{dashpot_eq9_mass, ContactDensity};
    let p = lattice(3, 3, 4);
    let eta = 2.0;
    let mut sim = Simulation::builder(p.clone())
        .law(Corrected::new(eta).unwrap().with_order(0).unwrap())
        .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
        .build()
        .unwrap();
    sim.step().unwrap();
    let state = sim.assembly_state();
    let n = p.len() as f64;
    let z = 2.0 * sim.contacts().len() as f64 / n;
    let psi = state.psi.as_ref().unwrap();
    assert!((psi.coordination() - z).abs() < 1e-15);
    let gamma = state.gamma.unwrap();
    let m = p.masses()[0];
    for (k, e) in sim.contacts().eta_hat().iter().enumerate() {
        let r = sim.contacts().lengths()[k];
        let want =
            dashpot_eq9_mass::<D3>(m, eta, r, z / (4.0 * std::f64::consts::PI), gamma).unwrap();
        assert!((e / want - 1.0).abs() < 1e-12, "contact {k}: {e} vs {want}");
    }
    let refused = |law: Box<dyn viscodem::contact::ContactLaw<D3>>| {
        let mut sim = Simulation::builder(p.clone())
            .law_boxed(law)
            .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
            .build()
            .unwrap();
        sim.step().err()
    };
    assert!(matches!(
        refused(Box::new(Corrected::new(eta).unwrap())),
        Some(Error::UnsupportedEffect { .. })
    ));
    assert!(matches!(
        refused(Box::new(Exact::new(eta).unwrap())),
        Some(Error::UnsupportedEffect { .. })
    ));
    let mut rows = Simulation::builder(p)
        .law(Raw::constant(1.0).unwrap())
        .loading(UniaxialStress::new(1e-3, Transmission::RowForces).unwrap())
        .build()
        .unwrap();
    assert!(matches!(rows.step(), Err(Error::UnsupportedEffect { .. })));
}
