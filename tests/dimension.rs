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
/// `gamma` the mass over the envelope volume. The default order 2 (degrees up to 4) steps
/// too; what this simple-cubic lattice cannot carry is refused with a typed error, never
/// a panic: its three bond directions do not span the 15 harmonics of the exact weights
/// ([`Error::Singular`]); row forces are 2D only.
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
    // The default order 2 evaluates the estimate at the contacts' own directions, where
    // it is positive: it steps.
    assert!(refused(Box::new(Corrected::new(eta).unwrap())).is_none());
    let e = refused(Box::new(Exact::new(eta).unwrap()));
    assert!(matches!(e, Some(Error::Singular { .. })), "{e:?}");
    let mut rows = Simulation::builder(p)
        .law(Raw::constant(1.0).unwrap())
        .loading(UniaxialStress::new(1e-3, Transmission::RowForces).unwrap())
        .build()
        .unwrap();
    assert!(matches!(rows.step(), Err(Error::UnsupportedEffect { .. })));
}

/// A disordered bond network of spheres: a jittered cubic lattice bonded to every
/// neighbour within 1.5 spacings (faces and edges of the cube: many directions).
fn jittered_network() -> (Particles<D3>, ContactList<D3>) {
    let (n, h) = (5, 2.0 * A);
    let mut s = 9u64;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let mut x = vec![];
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let jit = DVec3::new(rnd(), rnd(), rnd()) * (0.3 * h);
                x.push(DVec3::new(i as f64, j as f64, k as f64) * h + jit);
            }
        }
    }
    let mut c = ContactList::<D3>::empty();
    for i in 0..x.len() {
        for j in i + 1..x.len() {
            if (x[j] - x[i]).length() < 1.5 * h {
                c.push(i, j, 2.0 * A).unwrap();
            }
        }
    }
    let groups = vec![Group::Free; x.len()];
    (Particles::uniform(x, A, 1.0, groups).unwrap(), c)
}

/// The corrected (eq. 9, order 2: degrees 0, 2, 4) and exact laws in 3D on a disordered
/// bond network. The exact law's weights make the affine (Love-Weber) tensor of its
/// coefficients eq. 8 with `nu = 1/4` and the target `eta` (model.md sections 6 and 9) to
/// round-off, as in 2D; eq. 9 with the fitted spherical-harmonic estimate reaches it to
/// the estimate's truncation error, far closer than with the isotropic order-0 estimate.
#[test]
fn exact_and_corrected_laws_in_3d() {
    use viscodem::contact::{Corrected, Exact};
    use viscodem::fabric::{love_weber_iter, ContactSample};
    use viscodem::Tensor4;
    let (p, bonds) = jittered_network();
    let eta = 1.5;
    let eq8 = Tensor4::<D3>::eq8(eta, 0.25).unwrap();
    let affine = |law: Box<dyn viscodem::contact::ContactLaw<D3>>| {
        let mut sim = Simulation::builder(p.clone())
            .contacts(bonds.clone())
            .law_boxed(law)
            .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
            .build()
            .unwrap();
        sim.step().unwrap();
        let gamma = sim.assembly_state().gamma.unwrap();
        let volume = p.masses().iter().sum::<f64>() / gamma;
        // The coefficients of the step just taken, at the configuration they were set on.
        let c = sim.contacts();
        let samples = (0..c.len()).map(|k| ContactSample {
            normal: c.normals()[k],
            length: c.lengths()[k],
            eta_hat: c.eta_hat()[k],
        });
        love_weber_iter(samples, volume).unwrap()
    };
    let exact = affine(Box::new(Exact::new(eta).unwrap()));
    assert!(
        exact.relative_difference(&eq8) < 1e-12,
        "{}",
        exact.relative_difference(&eq8)
    );
    let order2 = affine(Box::new(Corrected::new(eta).unwrap()));
    let order0 = affine(Box::new(
        Corrected::new(eta).unwrap().with_order(0).unwrap(),
    ));
    let (d2, d0) = (
        order2.relative_difference(&eq8),
        order0.relative_difference(&eq8),
    );
    assert!(d2 < 0.5 * d0, "order 2: {d2}, order 0: {d0}");
    assert!(d2 < 0.1, "order 2: {d2}");
}

mod periodic_cell_3d {
    //! The periodic cell in 3D through the same code as in 2D: an FCC lattice of touching
    //! spheres (lattice constant `a0`, 12 nearest neighbours at `a0 / sqrt 2`) bonded to
    //! its neighbours with equal dashpots `eta_hat`. Each particle carries one contact per
    //! `<110>` line, so `D / V = eta_hat l^2 (N / V) sum_lines n n n n`: `C11 = 2 eta_hat
    //! / a0`, `C12 = C44 = eta_hat / a0`. A Bravais lattice relaxes affinely (every
    //! particle is a centre of inversion), so the relaxed tensor is the affine one, and
    //! under uniaxial stress along z the cell responds with the cubic tensor's
    //! `E = (C11 - C12)(C11 + 2 C12) / (C11 + C12) = 4/3 eta_hat / a0` and lateral ratio
    //! `C12 / (C11 + C12) = 1/3`.
    use glam::{DMat3, DVec3};
    use viscodem::contact::{ContactLaw, Raw, Tangential};
    use viscodem::fabric::{love_weber_iter, love_weber_tangential_iter, ContactSample};
    use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, StepControl};
    use viscodem::periodic::{
        homogenise, Cell, MacroControl, PeriodicAssembly, PeriodicSimulation,
    };
    use viscodem::{Tensor4, D3};

    const A0: f64 = 1.0;
    const ETA: f64 = 2.5;

    fn fcc(m: usize) -> PeriodicAssembly<D3> {
        let basis = [
            DVec3::ZERO,
            DVec3::new(0.5, 0.5, 0.0),
            DVec3::new(0.5, 0.0, 0.5),
            DVec3::new(0.0, 0.5, 0.5),
        ];
        let mut x = vec![];
        for k in 0..m {
            for j in 0..m {
                for i in 0..m {
                    for b in basis {
                        x.push((DVec3::new(i as f64, j as f64, k as f64) + b + 0.1) * A0);
                    }
                }
            }
        }
        let n = x.len();
        let a = A0 / (2.0 * 2f64.sqrt());
        let cell = Cell::from_matrix(DMat3::from_diagonal(DVec3::splat(m as f64 * A0))).unwrap();
        let mut asm = PeriodicAssembly::new(cell, &x, vec![a; n], vec![1.0; n]).unwrap();
        asm.bond_within(1.1).unwrap();
        assert_eq!(asm.contacts().len(), 6 * n, "12 neighbours per particle");
        asm
    }

    fn samples(asm: &PeriodicAssembly<D3>) -> Vec<ContactSample<D3>> {
        let c = asm.contacts();
        (0..c.len())
            .map(|k| ContactSample {
                normal: c.normals()[k],
                length: c.lengths()[k],
                eta_hat: ETA,
            })
            .collect()
    }

    fn close(a: &Tensor4<D3>, b: &Tensor4<D3>, tol: f64) {
        let d = a.sub(b).norm() / b.norm();
        assert!(d <= tol, "relative difference {d:e}");
    }

    /// Affine = Love-Weber = the cubic closed form; relaxed = affine (normal and
    /// tangential dashpots: the spins are not excited either, `sum n x L n = 0` for a
    /// cubic fabric and symmetric `L`).
    #[test]
    fn fcc_homogenises_to_its_affine_cubic_tensor() {
        let asm = fcc(3);
        let eta = vec![ETA; asm.contacts().len()];
        let h = homogenise(&asm, &eta, 0.0).unwrap();
        let v = asm.cell().area();
        close(
            &h.affine,
            &love_weber_iter(samples(&asm), v).unwrap(),
            1e-13,
        );
        close(&h.relaxed, &h.affine, 1e-12);
        let m = h.affine_voigt;
        let (c11, c12) = (2.0 * ETA / A0, ETA / A0);
        for a in 0..3 {
            approx::assert_relative_eq!(m[a][a], c11, max_relative = 1e-13);
            approx::assert_relative_eq!(m[a + 3][a + 3], c12, max_relative = 1e-13);
            approx::assert_relative_eq!(m[a][(a + 1) % 3], c12, max_relative = 1e-13);
            for v in &m[a][3..6] {
                assert!(v.abs() < 1e-13 * c11, "no normal-shear coupling");
            }
        }
        let beta = 0.3;
        let ht = homogenise(&asm, &eta, beta).unwrap();
        close(
            &ht.affine,
            &love_weber_tangential_iter(samples(&asm), beta, v).unwrap(),
            1e-13,
        );
        close(&ht.relaxed, &ht.affine, 1e-12);
    }

    /// Uniaxial stress along z, stepped by each integrator through the cell's closure:
    /// `sigma_zz / L_zz = 4/3 eta_hat / a0`, lateral ratio 1/3, the measured stress the
    /// imposed one (normal dashpots; with tangential ones the step follows the stiffer
    /// tangential tensor, and the spins stay at rest).
    #[test]
    fn fcc_cell_steps_in_uniaxial_stress_with_every_integrator() {
        let e = 4.0 / 3.0 * ETA / A0;
        let sigma = 1e-3;
        let laws: [(Box<dyn ContactLaw<D3>>, bool); 2] = [
            (Box::new(Raw::constant(ETA).unwrap()), false),
            (
                Box::new(Tangential::new(Raw::constant(ETA).unwrap(), 0.2).unwrap()),
                true,
            ),
        ];
        for (law, tangential) in laws {
            let mut sim = PeriodicSimulation::builder(fcc(3))
                .law_boxed(law)
                .control(MacroControl::uniaxial_stress(sigma))
                .integrator(InertiaFree::new(StepControl::Time(1.0)).unwrap())
                .build_periodic()
                .unwrap();
            for step in 0..3 {
                let s = sim.step().unwrap();
                approx::assert_relative_eq!(s.stress[2], sigma, max_relative = 1e-9);
                for k in [0, 1, 3, 4, 5] {
                    assert!(
                        s.stress[k].abs() < 1e-9 * sigma,
                        "stress {k}: {}",
                        s.stress[k]
                    );
                }
                // The step follows its configuration's tensor (which drifts with the
                // strain, 3e-4 per step); the first is the undeformed lattice's.
                // B's rows cancel to round-off only once the lattice has deformed, and the
                // regularised translations (1e-9 diag C) amplify that round-off.
                let t = s.tensors.as_ref().unwrap();
                close(&t.relaxed, &t.affine, 1e-6);
                let u = t.relaxed.uniaxial(2).unwrap();
                approx::assert_relative_eq!(s.eta_meas(), u.viscosity, max_relative = 1e-9);
                approx::assert_relative_eq!(
                    s.lateral_ratio(),
                    u.lateral_ratio,
                    max_relative = 1e-9
                );
                if step == 0 && !tangential {
                    approx::assert_relative_eq!(s.eta_meas(), e, max_relative = 1e-9);
                    approx::assert_relative_eq!(s.lateral_ratio(), 1.0 / 3.0, max_relative = 1e-9);
                }
            }
            assert!(
                sim.strain_axial() > 0.0,
                "tension lengthens the cell along z"
            );
            assert_eq!(sim.spins().is_some(), tangential);
            if let Some(w) = sim.spins() {
                let wmax = w.iter().map(|w| w.length()).fold(0.0, f64::max);
                assert!(wmax < 1e-9 * sigma / e, "spins at rest: {wmax:e}");
            }
        }
        // Backward Euler and explicit creep towards the same rate (inertia decays on the
        // time scale m / eta_hat = 0.4).
        let mut be = PeriodicSimulation::builder(fcc(3))
            .law(Raw::constant(ETA).unwrap())
            .control(MacroControl::uniaxial_stress(sigma))
            .integrator(BackwardEuler::new(0.5).unwrap())
            .build_periodic()
            .unwrap();
        let mut last = 0.0;
        for _ in 0..60 {
            last = be.step().unwrap().eta_meas();
        }
        let now = be.homogenise().unwrap().relaxed.uniaxial(2).unwrap();
        approx::assert_relative_eq!(last, now.viscosity, max_relative = 1e-3);
        let mut ex = PeriodicSimulation::builder(fcc(3))
            .law(Raw::constant(ETA).unwrap())
            .control(MacroControl::uniaxial_stress(sigma))
            .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
            .build_periodic()
            .unwrap();
        let mut s = ex.step().unwrap();
        let mut steps = 1;
        while ex.time() < 30.0 {
            s = ex.step().unwrap();
            steps += 1;
            // Half the explicit cell's stability bound: 1,801 steps to t = 30.
            assert!(steps < 10_000, "time {} after {steps} steps", ex.time());
        }
        let now = ex.homogenise().unwrap().relaxed.uniaxial(2).unwrap();
        approx::assert_relative_eq!(s.eta_meas(), now.viscosity, max_relative = 1e-3);
        approx::assert_relative_eq!(s.lateral_ratio(), now.lateral_ratio, max_relative = 1e-3);
    }
}
