//! Every integrator in every domain: the periodic cell steps through the same
//! `Integrator` trait as bounded specimens (explicit, backward Euler, inertia-free), with
//! its macroscopic closure inside the integrator's solve.

use viscodem::contact::{ContactLaw, Exact, Raw, Tangential};
use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, Integrator, StepControl};
use viscodem::periodic::{MacroControl, PeriodicAssembly, PeriodicSimulation};
use viscodem::scene::periodic_packing;
use viscodem::scene::PackingParams;
use viscodem::Error;

fn cell() -> PeriodicAssembly {
    periodic_packing(&PackingParams {
        n: 150,
        phi: 0.9,
        seed: 4,
        sweeps: 150,
        stages: 20,
        ..PackingParams::default()
    })
    .unwrap()
}

/// Uniaxial stress (Pa m), small enough that the runs stay within 3e-5 strain of the start
/// configuration whose relaxed tensor they are compared with.
const SIGMA: f64 = -1e-8;

fn run(
    law: Box<dyn ContactLaw>,
    integ: Box<dyn Integrator>,
    steps: usize,
    threads: usize,
) -> (PeriodicSimulation, viscodem::periodic::PeriodicStep) {
    let mut s = PeriodicSimulation::with_integrator(
        cell(),
        law,
        MacroControl::uniaxial_stress(SIGMA),
        integ,
    )
    .unwrap()
    .with_threads(threads)
    .unwrap();
    let mut last = None;
    for _ in 0..steps {
        last = Some(s.step().unwrap());
    }
    (s, last.unwrap())
}

/// Under uniaxial stress the inertia-free step follows the relaxed tensor; explicit and
/// backward Euler steps, run into the creeping regime, reach the same rates: the explicit
/// one within 0.5 % after 30,000 steps at half its stability bound, backward Euler with
/// 10 s steps (about 100 inertial times `m / sum eta_hat`) after 20 steps (measured:
/// 0.007 % and 0.003 % in `L_yy`; with tangential dashpots and spins 0.0005 % and
/// 0.0001 %). Counters count the work; 1 and 2 threads give the same bits.
#[test]
fn every_integrator_steps_a_periodic_cell() {
    for beta in [None, Some(0.3)] {
        let law = || -> Box<dyn ContactLaw> {
            match beta {
                None => Box::new(Exact::new(1.0).unwrap()),
                Some(b) => Box::new(Tangential::new(Exact::new(1.0).unwrap(), b).unwrap()),
            }
        };
        let (s_if, st_if) = run(
            law(),
            Box::new(InertiaFree::new(StepControl::Time(1.0)).unwrap()),
            1,
            1,
        );
        assert_eq!(s_if.integrator_name(), "inertia-free");
        assert!(st_if.tensors.is_some());
        assert_eq!(s_if.spins().is_some(), beta.is_some());
        let target = st_if.rate;
        let (s_ex, st_ex) = run(
            law(),
            Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()),
            30_000,
            1,
        );
        let (s_be, st_be) = run(law(), Box::new(BackwardEuler::new(10.0).unwrap()), 20, 1);
        for (name, st, s) in [
            ("explicit", &st_ex, &s_ex),
            ("backward Euler", &st_be, &s_be),
        ] {
            println!(
                "beta {beta:?} {name}: e_yy {:.6e} vs {:.6e}, lateral {:.5} vs {:.5}, strain {:.2e}",
                st.rate[1],
                target[1],
                st.lateral_ratio(),
                st_if.lateral_ratio(),
                s.strain_yy()
            );
            assert!((st.rate[1] / target[1] - 1.0).abs() < 5e-3, "{name}");
            assert!(
                (st.lateral_ratio() - st_if.lateral_ratio()).abs() < 5e-3,
                "{name}"
            );
            // The stress follows the control.
            assert!(
                (st.stress[1] / SIGMA - 1.0).abs() < 1e-9,
                "{name}: {}",
                st.stress[1]
            );
            assert!(st.stress[0].abs() < 1e-9 * SIGMA.abs(), "{name}");
        }
        assert_eq!(s_ex.counters().steps, 30_000);
        assert_eq!(s_ex.counters().law_evaluations, 30_000);
        assert_eq!(s_ex.counters().psi_estimates, 0);
        // Two threads: the same bits.
        let (s2, st2) = run(
            law(),
            Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()),
            200,
            2,
        );
        let (s1, st1) = run(
            law(),
            Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()),
            200,
            1,
        );
        assert_eq!(st1, st2);
        assert_eq!(s1.assembly().fractional(), s2.assembly().fractional());
    }
}

/// What the periodic cell refuses: adaptive step control (it adapts to the platen strain of
/// bounded specimens), a fixed explicit step above the stability bound, zero threads.
#[test]
fn periodic_cell_refusals() {
    let adaptive = InertiaFree::new(StepControl::Adaptive {
        tol: 1e-3,
        initial: 1e-3,
        min: 1e-5,
        max: 1e-2,
    })
    .unwrap();
    let mut s = PeriodicSimulation::with_integrator(
        cell(),
        Box::new(Raw::constant(1.0).unwrap()),
        MacroControl::uniaxial_stress(1e-6),
        Box::new(adaptive),
    )
    .unwrap();
    assert!(matches!(s.step(), Err(Error::UnsupportedEffect { .. })));
    let mut s = PeriodicSimulation::with_integrator(
        cell(),
        Box::new(Raw::constant(1.0).unwrap()),
        MacroControl::uniaxial_stress(1e-6),
        Box::new(Explicit::fixed(1e3).unwrap()),
    )
    .unwrap();
    assert!(matches!(
        s.step(),
        Err(Error::StepAboveStabilityLimit { .. })
    ));
    let s = PeriodicSimulation::with_integrator(
        cell(),
        Box::new(Raw::constant(1.0).unwrap()),
        MacroControl::uniaxial_stress(1e-6),
        Box::new(Explicit::fixed(1e-3).unwrap()),
    )
    .unwrap();
    assert!(matches!(s.with_threads(0), Err(Error::InvalidCount { .. })));
}

/// One builder idiom for both domains: the periodic builder takes the same calls as the
/// bounded one and gives the same simulation as the constructor.
#[test]
fn periodic_builder_matches_the_constructor() {
    let law = || Box::new(Exact::new(1.0).unwrap()) as Box<dyn ContactLaw>;
    let ctl = MacroControl::uniaxial_stress(SIGMA);
    let mut a = PeriodicSimulation::builder(cell())
        .law_boxed(law())
        .control(ctl)
        .integrator(InertiaFree::new(StepControl::Time(1.0)).unwrap())
        .threads(2)
        .build_periodic()
        .unwrap();
    let mut b = PeriodicSimulation::with_integrator(
        cell(),
        law(),
        ctl,
        Box::new(InertiaFree::new(StepControl::Time(1.0)).unwrap()),
    )
    .unwrap();
    for _ in 0..3 {
        assert_eq!(a.step().unwrap(), b.step().unwrap());
    }
    assert!(format!("{a:?}").contains("inertia-free"));
    assert!(matches!(
        PeriodicSimulation::builder(cell()).build_periodic(),
        Err(Error::MissingLaw)
    ));
    assert!(matches!(
        PeriodicSimulation::builder(cell())
            .law_boxed(law())
            .threads(0)
            .build_periodic(),
        Err(Error::InvalidCount { .. })
    ));
    // Default control: stress-free, so nothing moves.
    let mut c = PeriodicSimulation::builder(cell())
        .law_boxed(law())
        .integrator(InertiaFree::new(StepControl::Time(1.0)).unwrap())
        .build_periodic()
        .unwrap();
    let st = c.step().unwrap();
    assert!(st.rate.iter().all(|r| r.abs() < 1e-12), "{:?}", st.rate);
}

mod periodic_x {
    use glam::DVec2;
    use viscodem::contact::{ContactLaw, ContactRule, Raw, Tangential};
    use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, Integrator, StepControl};
    use viscodem::loading::GroupVelocity;
    use viscodem::loading::{Transmission, UniaxialStress};
    use viscodem::scene::{disordered_packing, hex_lattice, PackingParams};
    use viscodem::Group;
    use viscodem::{Domain, Error, ParticleStorage, Simulation};

    /// A laterally confined column: a hexagonal lattice, periodic along x (the period is
    /// the lattice's), between rigid platens under uniaxial stress. No free surface and no
    /// lateral strain: every bond layer carries the affine force, so the measured response
    /// is the constrained (oedometric) viscosity `lambda + 2 mu` of the lattice exactly,
    /// `3 lambda0 = 3 sqrt(3)/4 eta` with normal dashpots and `(3 + beta) lambda0` with
    /// tangential ones (docs/theory.md), with every integrator: inertia-free to 1e-7 (one
    /// step of 1e-9 strain: the observer reads the step's velocities at the moved
    /// geometry), explicit and backward Euler run into the creeping regime to 1e-3 (their
    /// strain, 1e-5, is the residue).
    #[test]
    fn confined_lattice_column_is_oedometric() {
        let (nx, d) = (16, 0.98);
        let spec = hex_lattice(nx, 20, 0.5, d, 1.0, 0.0, 1).unwrap();
        let l0 = 3f64.sqrt() / 4.0;
        for beta in [None, Some(0.4)] {
            let want = match beta {
                None => 3.0 * l0,
                Some(b) => (3.0 + b) * l0,
            };
            let cases: Vec<(&str, Box<dyn Integrator>, usize, f64)> = vec![
                (
                    "inertia-free",
                    Box::new(InertiaFree::new(StepControl::Strain(1e-9)).unwrap()),
                    1,
                    1e-7,
                ),
                (
                    "backward Euler",
                    Box::new(BackwardEuler::new(100.0).unwrap()),
                    10,
                    1e-3,
                ),
                (
                    "explicit",
                    Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()),
                    20_000,
                    1e-3,
                ),
            ];
            for (name, integ, steps, tol) in cases {
                let law: Box<dyn ContactLaw> = match beta {
                    None => Box::new(Raw::constant(1.0).unwrap()),
                    Some(b) => Box::new(Tangential::new(Raw::constant(1.0).unwrap(), b).unwrap()),
                };
                let mut sim = Simulation::builder(spec.particles.clone())
                    .domain(Domain::periodic_x(nx as f64 * d).unwrap())
                    .rule(ContactRule::bonded())
                    .law_boxed(law)
                    .integrator_boxed(integ)
                    .loading(UniaxialStress::new(-1e-8, Transmission::Platens).unwrap())
                    .build()
                    .unwrap();
                // Six neighbours each (through the seam too), less the platen rows' outer
                // ones: 3 N - 2 nx bonds.
                assert_eq!(sim.contacts().len(), 3 * spec.particles.len() - 2 * nx);
                for _ in 0..steps {
                    sim.step().unwrap();
                }
                let o = sim.observe().unwrap();
                println!("beta {beta:?} {name}: {:.9} vs {want:.9}", o.eta_meas);
                assert!(
                    (o.eta_meas / want - 1.0).abs() < tol,
                    "{name}: {}",
                    o.eta_meas
                );
                assert_eq!(o.lateral_ratio, 0.0);
                assert_eq!(o.width, nx as f64 * d);
            }
        }
    }

    /// Particles cross the seam and come back in at the other side with their contacts:
    /// a column translating rigidly along x feels no force, keeps every contact, and its
    /// positions stay in `[0, W)`.
    #[test]
    fn rigid_translation_through_the_seam() {
        let spec = disordered_packing(&PackingParams {
            n: 200,
            sweeps: 100,
            ..PackingParams::default()
        })
        .unwrap();
        let w = spec.width + 0.3;
        let mut sim = Simulation::builder(spec.particles.clone())
            .domain(Domain::periodic_x(w).unwrap())
            .law(Raw::constant(1.0).unwrap())
            .integrator(Explicit::fixed(0.01).unwrap())
            .build()
            .unwrap();
        let n0 = sim.contacts().len();
        let l0 = sim.contacts().lengths().to_vec();
        sim.modify_particles(|p| {
            for v in p.split_mut().v.iter_mut() {
                v.x = 3.0;
                v.y = 0.0;
            }
        })
        .unwrap();
        // 3 m/s for 1.5 periods.
        let steps = (1.5 * w / 3.0 / 0.01) as usize;
        for _ in 0..steps {
            sim.step().unwrap();
        }
        assert_eq!(sim.contacts().len(), n0);
        // Every branch kept its length through the wraps (the images follow).
        sim.observe().unwrap();
        for (a, b) in sim.contacts().lengths().iter().zip(&l0) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        assert!(sim.contacts().images().unwrap().iter().any(|k| k[0] != 0));
        for v in sim.particles().velocities() {
            assert!((v.x - 3.0).abs() < 1e-12 && v.y.abs() < 1e-12);
        }
        for x in sim.particles().positions() {
            assert!((0.0..w).contains(&x.x));
        }
        let o = sim.observe().unwrap();
        assert!(o.dissipation.abs() < 1e-20, "{}", o.dissipation);
    }

    fn shear_cell(ny: usize, beta: Option<f64>, integ: Box<dyn Integrator>, steps: usize) -> f64 {
        let (nx, d) = (16, 0.98);
        let spec = hex_lattice(nx, ny, 0.5, d, 1.0, 0.0, 1).unwrap();
        let h = (ny - 1) as f64 * d * 3f64.sqrt() / 2.0;
        let vel = 1e-6;
        let law: Box<dyn ContactLaw> = match beta {
            None => Box::new(Raw::constant(1.0).unwrap()),
            Some(b) => Box::new(Tangential::new(Raw::constant(1.0).unwrap(), b).unwrap()),
        };
        let mut sim = Simulation::builder(spec.particles.clone())
            .domain(Domain::periodic_x(nx as f64 * d).unwrap())
            .rule(ContactRule::bonded())
            .law_boxed(law)
            .integrator_boxed(integ)
            .loading(GroupVelocity::new(Group::Top, DVec2::new(vel, 0.0)).unwrap())
            .loading(GroupVelocity::new(Group::Bottom, DVec2::ZERO).unwrap())
            .build()
            .unwrap();
        for _ in 0..steps {
            sim.step().unwrap();
        }
        let r = sim.last_step();
        let w = nx as f64 * d;
        // The walls hold the layer in balance: equal and opposite shear forces.
        let (top, bottom) = (
            r.reaction_x[Group::Top.index()],
            r.reaction_x[Group::Bottom.index()],
        );
        assert!((top + bottom).abs() < 1e-3 * top.abs(), "{top} {bottom}");
        top / w / (vel / h)
    }

    /// A shear cell: a hexagonal lattice layer periodic along x between two walls, the top
    /// one moving at `V` along x (`GroupVelocity`), the bottom one at rest. A Bravais
    /// lattice shears affinely, so with normal dashpots the wall's shear stress over `V / h`
    /// is the lattice's shear viscosity `mu = lambda0 = sqrt(3)/4 eta` with every integrator
    /// (asserted 2e-4; measured: inertia-free 1e-6, explicit 1e-7, backward Euler 8e-5 after
    /// ten 100 s steps). With tangential dashpots `mu = (1 + beta) lambda0` in the bulk; the
    /// wall rows, bonded on one side only, spin off the continuum spin and stiffen the
    /// layer by a boundary term that halves when the layer doubles (measured +0.585 % at 20
    /// rows, +0.284 % at 40).
    #[test]
    fn shear_cell_reads_the_shear_viscosity() {
        let l0 = 3f64.sqrt() / 4.0;
        let if_step =
            || Box::new(InertiaFree::new(StepControl::Time(1e-3)).unwrap()) as Box<dyn Integrator>;
        for beta in [None, Some(0.4)] {
            let mu_if = shear_cell(20, beta, if_step(), 1);
            let mu_ex = shear_cell(
                20,
                beta,
                Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()),
                20_000,
            );
            let mu_be = shear_cell(20, beta, Box::new(BackwardEuler::new(100.0).unwrap()), 10);
            match beta {
                None => {
                    for (name, mu) in [
                        ("inertia-free", mu_if),
                        ("explicit", mu_ex),
                        ("backward Euler", mu_be),
                    ] {
                        assert!((mu / l0 - 1.0).abs() < 2e-4, "{name}: {mu} vs {l0}");
                    }
                }
                Some(b) => {
                    let bulk = (1.0 + b) * l0;
                    let e20 = mu_if / bulk - 1.0;
                    let e40 = shear_cell(40, beta, if_step(), 1) / bulk - 1.0;
                    assert!(e20 > 0.0 && e20 < 0.01, "{e20}");
                    assert!((e40 / e20 - 0.5).abs() < 0.05, "{e40} vs {e20}");
                    for (name, mu) in [("explicit", mu_ex), ("backward Euler", mu_be)] {
                        assert!((mu / mu_if - 1.0).abs() < 2e-4, "{name}: {mu} vs {mu_if}");
                    }
                }
            }
        }
    }

    /// Contacts form through the seam while particles wrap: a compressed column that also
    /// drifts along x by two periods forms the same contacts as the one that does not
    /// (Galilean invariance of the dashpots; the search finds the nearest image whatever
    /// wrapped since its candidate list was built), and 1 and 2 threads give the same bits.
    #[test]
    fn contacts_form_through_the_seam_while_particles_wrap() {
        use viscodem::loading::StrainRate;
        let spec = disordered_packing(&PackingParams {
            n: 300,
            sweeps: 100,
            ..PackingParams::default()
        })
        .unwrap();
        let w = spec.width;
        let run = |drift: f64, threads: usize| {
            let mut sim = Simulation::builder(spec.particles.clone())
                .domain(Domain::periodic_x(w).unwrap())
                .contacts(spec.bonds.clone())
                .rule(ContactRule::default())
                .law(Raw::constant(1.0).unwrap())
                .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
                .loading(StrainRate::new(-2e-3).unwrap())
                .threads(threads)
                .build()
                .unwrap();
            sim.modify_particles(|p| {
                for v in p.split_mut().v.iter_mut() {
                    v.x += drift;
                }
            })
            .unwrap();
            for _ in 0..3000 {
                sim.step().unwrap();
            }
            (
                sim.counters().contacts_formed,
                sim.contacts().len(),
                sim.particles().positions().to_vec(),
                sim.time(),
            )
        };
        let (f0, n0, _, t) = run(0.0, 1);
        let drift = 2.0 * w / t;
        let (f1, n1, _, _) = run(drift, 1);
        assert!(f0 > 20, "too few contacts formed to test: {f0}");
        assert_eq!((f0, n0), (f1, n1));
        let (_, _, x1, _) = run(drift, 1);
        let (_, _, x2, _) = run(drift, 2);
        assert_eq!(x1, x2);
    }

    /// Large enough for the threaded paths (explicit forces from 16,384 particles, the
    /// geometry from 32,768 contacts): a 21,000-disk lattice column periodic along x gives
    /// the same bits with 1 and 2 threads.
    #[test]
    fn threads_give_the_same_bits_through_the_seam() {
        let (nx, d) = (150, 0.98);
        let spec = hex_lattice(nx, 140, 0.5, d, 1.0, 0.002, 7).unwrap();
        let run = |threads: usize| {
            let mut sim = Simulation::builder(spec.particles.clone())
                .domain(Domain::periodic_x(nx as f64 * d).unwrap())
                .rule(ContactRule::bonded())
                .law(Raw::constant(1.0).unwrap())
                .integrator(Explicit::fixed(0.01).unwrap())
                .loading(UniaxialStress::new(-1e-3, Transmission::Platens).unwrap())
                .threads(threads)
                .build()
                .unwrap();
            assert!(sim.contacts().len() > 4 * 8192);
            for _ in 0..5 {
                sim.step().unwrap();
            }
            (
                sim.particles().positions().to_vec(),
                sim.particles().velocities().to_vec(),
            )
        };
        assert_eq!(run(1), run(2));
    }

    /// Walls that move vertically (`GroupVelocity` with a y component) load the confined
    /// column like platens: their vertical reaction over the width and the strain rate is
    /// the constrained viscosity `3 lambda0`, with every integrator; no horizontal reaction.
    #[test]
    fn walls_moving_apart_read_the_constrained_viscosity() {
        let (nx, ny, d) = (16, 20, 0.98);
        let spec = hex_lattice(nx, ny, 0.5, d, 1.0, 0.0, 1).unwrap();
        let h = (ny - 1) as f64 * d * 3f64.sqrt() / 2.0;
        let w = nx as f64 * d;
        let u = 1e-8;
        let cases: Vec<(Box<dyn Integrator>, usize, f64)> = vec![
            (
                Box::new(InertiaFree::new(StepControl::Time(1e-3)).unwrap()),
                1,
                1e-6,
            ),
            (Box::new(BackwardEuler::new(100.0).unwrap()), 10, 1e-3),
            (
                Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()),
                20_000,
                1e-3,
            ),
        ];
        for (integ, steps, tol) in cases {
            let name = integ.name();
            let mut sim = Simulation::builder(spec.particles.clone())
                .domain(Domain::periodic_x(w).unwrap())
                .rule(ContactRule::bonded())
                .law(Raw::constant(1.0).unwrap())
                .integrator_boxed(integ)
                .loading(GroupVelocity::new(Group::Top, DVec2::new(0.0, u)).unwrap())
                .loading(GroupVelocity::new(Group::Bottom, DVec2::new(0.0, -u)).unwrap())
                .build()
                .unwrap();
            for _ in 0..steps {
                sim.step().unwrap();
            }
            let r = sim.last_step();
            let m = r.reaction[Group::Top.index()] / w / (2.0 * u / h);
            let want = 3.0 * 3f64.sqrt() / 4.0;
            assert!((m / want - 1.0).abs() < tol, "{name}: {m} vs {want}");
            assert!(
                r.reaction_x[Group::Top.index()].abs()
                    < 1e-6 * r.reaction[Group::Top.index()].abs()
            );
        }
    }

    /// Given contacts that cross the seam get the image of their nearest pair: a lattice's
    /// own periodic contacts, handed to a new simulation, come back with the same images
    /// and lengths.
    #[test]
    fn given_contacts_take_the_nearest_image() {
        let (nx, d) = (16, 0.98);
        let spec = hex_lattice(nx, 10, 0.5, d, 1.0, 0.0, 1).unwrap();
        let build = |contacts: Option<viscodem::contact::ContactList>| {
            let mut b = Simulation::builder(spec.particles.clone())
                .domain(Domain::periodic_x(nx as f64 * d).unwrap())
                .rule(ContactRule::bonded())
                .law(Raw::constant(1.0).unwrap());
            if let Some(c) = contacts {
                b = b.contacts(c);
            }
            b.build().unwrap()
        };
        let a = build(None);
        let crossing = a
            .contacts()
            .images()
            .unwrap()
            .iter()
            .filter(|k| k[0] != 0)
            .count();
        assert!(crossing >= 10, "{crossing}");
        let b = build(Some(a.contacts().clone()));
        assert_eq!(b.contacts().images(), a.contacts().images());
        assert_eq!(b.contacts().lengths(), a.contacts().lengths());
    }

    #[test]
    fn periodic_x_refusals() {
        assert!(matches!(
            Domain::periodic_x(0.0),
            Err(Error::NonPositive { .. })
        ));
        let spec = hex_lattice(4, 4, 0.5, 0.98, 1.0, 0.0, 1).unwrap();
        let r = Simulation::builder(spec.particles.clone())
            .domain(Domain::periodic_x(2.0).unwrap())
            .law(Raw::constant(1.0).unwrap())
            .build();
        assert!(matches!(r, Err(Error::CellTooNarrow { .. })));
        assert!(spec.particles.len() == 16);
    }
}

/// The periodic cell breaks contacts with the shared rule (`break_contacts`): a cell
/// pulled apart loses its stretched contacts, counts them, and every remaining contact
/// keeps its image shift (its stored length is its branch through the images).
#[test]
fn periodic_cell_breaks_contacts_with_the_shared_rule() {
    use viscodem::contact::ContactRule;
    let rule = ContactRule {
        break_ratio: Some(0.002),
        form_on_touch: false,
        ..ContactRule::default()
    };
    let mut s = PeriodicSimulation::builder(cell())
        .law(Exact::new(1.0).unwrap())
        .control(MacroControl::strain_rate([0.0, 1.0, 0.0]))
        .integrator(InertiaFree::new(StepControl::Time(1e-3)).unwrap())
        .rule(rule)
        .build_periodic()
        .unwrap();
    let n0 = s.assembly().contacts().len();
    for _ in 0..10 {
        s.step().unwrap();
    }
    let broken = s.counters().contacts_broken;
    assert!(broken > 0, "nothing broke");
    assert_eq!(s.assembly().contacts().len() as u64, n0 as u64 - broken);
    assert_eq!(s.counters().break_checks, 10);
    s.homogenise().unwrap(); // refreshes the geometry at the current configuration
    let a = s.assembly();
    assert_eq!(a.shifts().len(), a.contacts().len());
    for c in 0..a.contacts().len() {
        assert!((a.branch(c).length() - a.contacts().lengths()[c]).abs() < 1e-9);
    }
}

/// Small facts the mutation sample found unasserted: step counts, emptiness and the
/// packing fraction of a periodic packing (exactly its target), the isotropic summary of
/// a Lame tensor, and the rotational bound of the first particle of a contact.
#[test]
fn small_facts_of_cells_and_bounds() {
    use glam::DVec2;
    use viscodem::periodic::Moduli;
    use viscodem::{Group, Particles, Simulation, Tensor4, D2};
    let c = cell();
    assert!(!c.is_empty());
    approx::assert_relative_eq!(c.packing_fraction(), 0.9, max_relative = 1e-12);
    let mut s = PeriodicSimulation::builder(c)
        .law(Exact::new(1.0).unwrap())
        .control(MacroControl::uniaxial_stress(SIGMA))
        .integrator(InertiaFree::new(StepControl::Time(1.0)).unwrap())
        .build_periodic()
        .unwrap();
    for _ in 0..3 {
        s.step().unwrap();
    }
    assert_eq!(s.steps(), 3);
    // Lame(0.3, 0.7): bulk lambda + mu = 1, shear 0.7, uniaxial 4 mu (lambda + mu) /
    // (lambda + 2 mu) = 2.8 / 1.7, lateral ratio lambda / (lambda + 2 mu) = 0.3 / 1.7.
    let m = Moduli::of(&Tensor4::<D2>::lame(0.3, 0.7)).unwrap();
    approx::assert_relative_eq!(m.bulk, 1.0, max_relative = 1e-14);
    approx::assert_relative_eq!(m.shear, 0.7, max_relative = 1e-14);
    approx::assert_relative_eq!(m.uniaxial, 2.8 / 1.7, max_relative = 1e-14);
    approx::assert_relative_eq!(m.lateral_ratio, 0.3 / 1.7, max_relative = 1e-14);
    // Two touching disks of radius 0.5, masses 0.5 and 2: the rotational bound of each is
    // m / (4 eta_t) (I = m a^2 / 2 over 2 eta_t a^2), the first binds: 0.5 / 40.
    let p = Particles::new(
        vec![DVec2::ZERO, DVec2::new(1.0, 0.0)],
        vec![DVec2::ZERO; 2],
        vec![0.5, 0.5],
        vec![0.5, 2.0],
        vec![Group::Free; 2],
    )
    .unwrap();
    let mut sim = Simulation::builder(p)
        .law(viscodem::contact::Tangential::new(Raw::constant(1.0).unwrap(), 10.0).unwrap())
        .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
        .build()
        .unwrap();
    let info = sim.step().unwrap();
    approx::assert_relative_eq!(info.stable_dt, 0.5 / 40.0, max_relative = 1e-14);
}

/// The explicit cell step takes `fraction` of the bound of docs/theory.md,
/// `min_i min(m_i / sum_c max(eta, 2 eta_t), I_i / sum_c 2 eta_t l_i^2)` with
/// `I = m a^2 / 2` and the lever arms `l_i = |r| a_i / (a_i + a_j)` (self-image contacts
/// counted at both ends), recomputed here from the assembly: normal dashpots only, and
/// tangential ones weak and strong enough that the rotational bound binds.
#[test]
fn explicit_cell_step_takes_the_stability_bound() {
    let asm = cell();
    // The same contacts listed the other way round (`(j, i, -k)`): the bound is symmetric
    // in the two ends of a contact, so it must not move.
    let mut reversed = asm.clone();
    reversed.clear_contacts();
    for k in 0..asm.contacts().len() {
        let (i, j) = (asm.contacts().first()[k], asm.contacts().second()[k]);
        let s = asm.shifts()[k];
        reversed
            .push_contact(j as usize, i as usize, [-s[0], -s[1]])
            .unwrap();
    }
    for (beta, asm) in [0.0, 0.5, 3.0]
        .into_iter()
        .flat_map(|b| [(b, asm.clone()), (b, reversed.clone())])
    {
        let law: Box<dyn ContactLaw> = if beta == 0.0 {
            Box::new(Raw::constant(1.0).unwrap())
        } else {
            Box::new(Tangential::new(Raw::constant(1.0).unwrap(), beta).unwrap())
        };
        let mut sim = PeriodicSimulation::builder(asm.clone())
            .law_boxed(law)
            .control(MacroControl::uniaxial_stress(SIGMA))
            .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
            .build_periodic()
            .unwrap();
        let st = sim.step().unwrap();
        let (c, m, a) = (asm.contacts(), asm.masses(), asm.radii());
        let n = m.len();
        let (mut load, mut load_rot) = (vec![0.0; n], vec![0.0; n]);
        for k in 0..c.len() {
            let (i, j) = (c.first()[k] as usize, c.second()[k] as usize);
            let r = asm.branch(k).length();
            let (en, et) = (1.0, beta);
            for (p, ap) in [(i, a[i]), (j, a[j])] {
                load[p] += f64::max(en, 2.0 * et);
                let l = r * ap / (a[i] + a[j]);
                load_rot[p] += 2.0 * et * l * l;
            }
        }
        let mut bound = f64::INFINITY;
        for p in 0..n {
            bound = bound.min(m[p] / load[p]);
            if load_rot[p] > 0.0 {
                bound = bound.min(0.5 * m[p] * a[p] * a[p] / load_rot[p]);
            }
        }
        assert!(
            (st.dt / (0.5 * bound) - 1.0).abs() < 1e-12,
            "beta {beta}: dt {} vs half the bound {}",
            st.dt,
            0.5 * bound
        );
    }
}

/// The periodic cell is a domain of the one `Simulation`: built from plain particles
/// (`Domain::Periodic`, default contacts detected through the images with their minimum
/// image) it steps as the assembly's `PeriodicSimulation` does, to round-off (the
/// contacts come in another order); its observer reads the cell: the stress is the
/// imposed one, `eta_meas` and the lateral ratio those of the step, the strain that of
/// the deformation gradient, and the power balance closes (the contact forces' power on
/// the affine velocities is what the fluctuations dissipate, to the 1e-9 regularisation).
#[test]
fn periodic_cell_is_a_domain_of_the_simulation() {
    use viscodem::scene::periodic_hex_lattice;
    use viscodem::{Domain, Particles, Simulation};
    let a = 0.5;
    // Slightly overlapping neighbours, so that detection by touch finds the six bonds.
    let asm = periodic_hex_lattice(6, 6, a, 1.95 * a, 1.0).unwrap();
    let sigma = 1e-3;
    let dt = 1e-4;
    let mut reference = PeriodicSimulation::builder(asm.clone())
        .law(viscodem::contact::Corrected::new(1.0).unwrap())
        .control(MacroControl::uniaxial_stress(sigma))
        .integrator(InertiaFree::new(StepControl::Time(dt)).unwrap())
        .build_periodic()
        .unwrap();
    let particles =
        Particles::uniform(asm.positions(), a, 1.0, vec![Default::default(); asm.len()]).unwrap();
    let mut sim = Simulation::builder(particles)
        .domain(Domain::Periodic(*asm.cell()))
        .control(MacroControl::uniaxial_stress(sigma))
        .law(viscodem::contact::Corrected::new(1.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Time(dt)).unwrap())
        .rule(viscodem::contact::ContactRule::bonded())
        .build()
        .unwrap();
    assert_eq!(sim.contacts().len(), asm.contacts().len());
    assert_eq!(
        sim.contacts().images().map(|k| k.len()),
        Some(asm.contacts().len())
    );
    for _ in 0..5 {
        let st = reference.step().unwrap();
        let info = sim.step().unwrap();
        assert_eq!(info.dt, st.dt);
        let r = sim.last_cell_step().unwrap();
        for k in 0..3 {
            let scale = st.rate[1].abs();
            assert!((r.rate[k] - st.rate[k]).abs() <= 1e-11 * scale, "rate {k}");
        }
        // A hexagonal lattice is isotropic and relaxes affinely: lateral ratio 1/3.
        approx::assert_relative_eq!(st.lateral_ratio(), 1.0 / 3.0, max_relative = 1e-6);
    }
    let f = sim.deformation().unwrap();
    let fr = reference.deformation();
    assert!((f - fr).to_cols_array().iter().all(|d| d.abs() < 1e-12));
    approx::assert_relative_eq!(sim.strain(), reference.strain_yy(), max_relative = 1e-9);
    assert!(sim.strain() > 0.0, "tension");
    let o = sim.observe().unwrap();
    let rate = sim.last_cell_step().unwrap().rate;
    approx::assert_relative_eq!(o.stress[1][1], sigma, max_relative = 1e-4);
    assert!(o.stress[0][0].abs() < 1e-4 * sigma);
    approx::assert_relative_eq!(o.strain_rate, rate[1], max_relative = 1e-15);
    approx::assert_relative_eq!(o.lateral_ratio, -rate[0] / rate[1], max_relative = 1e-15);
    approx::assert_relative_eq!(o.eta_meas, o.axial_stress / rate[1], max_relative = 1e-15);
    approx::assert_relative_eq!(o.area, sim.cell().unwrap().area(), max_relative = 1e-15);
    approx::assert_relative_eq!(o.external_power, o.dissipation, max_relative = 1e-6);
    assert!(o.dissipation > 0.0);
    // The same tensors from the simulation and from the wrapper's.
    let h1 = sim.homogenise().unwrap();
    let h2 = reference.homogenise().unwrap();
    assert!(h1.relaxed.sub(&h2.relaxed).norm() <= 1e-12 * h2.relaxed.norm());
    // The wrapper is the simulation.
    assert_eq!(reference.simulation().counters().steps, 5);
    assert!(reference
        .assembly()
        .fractional()
        .iter()
        .all(|s| s.x >= 0.0 && s.x < 1.0));
}
