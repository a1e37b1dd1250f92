//! Hard cases for the iterative solvers of the implicit steps (block-Jacobi and
//! multigrid preconditioned conjugate gradients, `InertiaFree::with_iterative_solver`,
//! `with_multigrid_solver`, and the same on `BackwardEuler`): each converges to its
//! tolerance, giving the direct solver's answer to it, or ends with a typed error that
//! names the cause; none passes a wrong answer.
//!
//! The comparisons: a relative residual `tol` bounds the relative error of the measured
//! response `eta_meas` (an energy-like quantity, quadratic in the error) by about
//! `kappa tol^2`; with `tol = 1e-10` and `kappa <= 1e7` (the contrast below) the bound
//! is below `1e-12`, so the test allows `1e-8`, far below any physical effect and far
//! above round-off.

use glam::DVec3;
use viscodem::contact::{
    AssemblyState, ContactGeometry, ContactLaw, ContactRule, Corrected, Needs, Raw, Tangential,
};
use viscodem::integrate::{BackwardEuler, InertiaFree, Integrator, StepControl};
use viscodem::loading::{Gravity, StrainRate, Transmission, UniaxialStress};
use viscodem::periodic::MacroControl;
use viscodem::scene::{periodic_sphere_packing, sphere_packing, PackingParams, Specimen};
use viscodem::{Error, Group, ParticleStorage, Particles, Simulation, D3};

const TOL: f64 = 1e-10;

/// The three solvers: the direct one, block-Jacobi CG, multigrid CG.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Solver {
    Direct,
    BlockJacobi,
    Multigrid,
}
const ALL: [Solver; 3] = [Solver::Direct, Solver::BlockJacobi, Solver::Multigrid];

fn inertia_free(control: StepControl, s: Solver, budget: usize) -> InertiaFree {
    inertia_free_eps(control, s, budget, 1e-9)
}

fn inertia_free_eps(control: StepControl, s: Solver, budget: usize, eps: f64) -> InertiaFree {
    let i = InertiaFree::new(control)
        .unwrap()
        .with_regularisation(eps)
        .unwrap();
    match s {
        Solver::Direct => i,
        Solver::BlockJacobi => i.with_iterative_solver(TOL, budget).unwrap(),
        Solver::Multigrid => i.with_multigrid_solver(TOL, budget).unwrap(),
    }
}

fn packing(n: usize) -> Specimen<D3> {
    sphere_packing(&PackingParams {
        n,
        phi: 0.66,
        stages: 10,
        sweeps: 80,
        ..PackingParams::default()
    })
    .unwrap()
}

fn close(a: f64, b: f64) -> bool {
    (a / b - 1.0).abs() < 1e-8
}

/// A law with a stiffness contrast of `1e6` between bonds: every third contact (by its
/// particles' indices) a million times more viscous than the rest, so that stiff
/// clusters are nearly rigid inside a soft matrix (the case of deflation and of
/// multigrid with rigid modes).
struct Contrast(f64);

impl ContactLaw<D3> for Contrast {
    fn name(&self) -> &'static str {
        "contrast"
    }
    fn needs(&self) -> Needs {
        Needs::NONE
    }
    fn dashpots(
        &self,
        g: ContactGeometry<'_, D3>,
        _state: &AssemblyState<D3>,
        eta_hat: &mut [f64],
    ) -> viscodem::Result<()> {
        for (c, e) in eta_hat.iter_mut().enumerate() {
            let (i, j) = (g.first[c] as usize, g.second[c] as usize);
            *e = if (7 * i + 13 * j) % 3 == 0 {
                self.0
            } else {
                1.0
            };
        }
        Ok(())
    }
}

/// Stiffness contrasts of 1e4 and 1e6 between bonds (600 spheres; the multigrid has a
/// coarse level; the regularisation `1e-11`, so that the drag stays a small share of
/// the soft bonds' power). At 1e4 both iterative solvers converge and give the direct
/// solver's response (to 1e-6 after three steps: each step's velocities err by about
/// `sqrt(kappa) tol` and the next step starts from the positions they gave); at 1e6
/// each converges likewise or ends with `NotConverged` (measured: both stop at 20,000
/// iterations, the stiff clusters' soft relative motions below the tolerance's reach),
/// never with a wrong answer; a budget too small is `NotConverged` with its count.
#[test]
fn stiffness_contrast_up_to_a_million() {
    let spec = packing(600);
    let run = |s: Solver, budget: usize, contrast: f64| {
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .rule(ContactRule::bonded())
            .law(Contrast(contrast))
            .integrator(inertia_free_eps(
                StepControl::Strain(2e-3),
                s,
                budget,
                1e-11,
            ))
            .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        let mut eta = vec![];
        for _ in 0..3 {
            sim.step()?;
            eta.push(sim.observe().unwrap().eta_meas);
        }
        Ok::<_, Error>((eta, sim.solver_stats().unwrap()))
    };
    for contrast in [1e4, 1e6] {
        let (direct, _) = run(Solver::Direct, 1, contrast).unwrap();
        for s in [Solver::BlockJacobi, Solver::Multigrid] {
            match run(s, 20_000, contrast) {
                Ok((eta, stats)) => {
                    for (a, b) in eta.iter().zip(&direct) {
                        assert!((a / b - 1.0).abs() < 1e-6, "{s:?}: {a} against {b}");
                    }
                    assert_eq!(stats.iterative_solves, 3);
                    assert_eq!(
                        stats.multigrid_levels >= 2,
                        s == Solver::Multigrid,
                        "{stats:?}"
                    );
                    eprintln!(
                        "contrast {contrast:e}: {s:?} {} iterations in 3 steps",
                        stats.cg_iterations
                    );
                }
                Err(Error::NotConverged {
                    iterations: 20_000, ..
                }) if contrast > 1e4 => {
                    eprintln!("contrast {contrast:e}: {s:?} not converged in 20,000 iterations")
                }
                Err(e) => panic!("{s:?}, contrast {contrast:e}: {e}"),
            }
            assert!(matches!(
                run(s, 3, contrast),
                Err(Error::NotConverged { iterations: 3, .. })
            ));
        }
    }
}

/// Contacts forming step after step (the default rule, compression in strain steps of
/// 2 %): the pattern grows on every step after the first, and each step's response agrees with the direct
/// solver's to the tolerance.
#[test]
fn contacts_forming_every_step() {
    const STEP: f64 = 2e-2;
    let spec = packing(600);
    let run = |s: Solver| {
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .rule(ContactRule::default())
            .law(Corrected::new(1.0).unwrap())
            .integrator(inertia_free(StepControl::Strain(STEP), s, 100_000))
            .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        let mut out = vec![];
        for _ in 0..6 {
            sim.step().unwrap();
            out.push((sim.contacts().len(), sim.observe().unwrap().eta_meas));
        }
        out
    };
    let direct = run(Solver::Direct);
    // Measured: 2,241 contacts, then 2,241 / 2,242 / 2,257 / 2,286 / 2,315 after the
    // steps (the first step closes no gap yet).
    assert!(
        direct.windows(2).filter(|w| w[1].0 > w[0].0).count() >= 4,
        "contacts form step after step: {direct:?}"
    );
    for s in [Solver::BlockJacobi, Solver::Multigrid] {
        let it = run(s);
        // Each step's solve errs at the tolerance and the next step starts from the
        // positions it gave, so the runs part at about 1e-8 after a few steps (measured
        // 3e-8 after four): 1e-6 allowed.
        for ((na, ea), (nb, eb)) in it.iter().zip(&direct) {
            assert_eq!(na, nb, "{s:?}: the same contacts");
            assert!((ea / eb - 1.0).abs() < 1e-6, "{s:?}: {ea} against {eb}");
        }
    }
}

/// Spins with tangential dashpots (spin blocks beside the translations): both
/// iterative solvers give the direct answer, spins included.
#[test]
fn spins_with_tangential_dashpots() {
    let spec = packing(400);
    let run = |s: Solver| {
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .rule(ContactRule::bonded())
            .law(Tangential::new(Corrected::new(1.0).unwrap(), 0.3).unwrap())
            .integrator(inertia_free(StepControl::Strain(2e-3), s, 100_000))
            .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        for _ in 0..3 {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        let spins = sim.spins().map(|w| w.to_vec()).unwrap_or_default();
        (o.eta_meas, o.lateral_ratio, spins)
    };
    let (eta, nu, spins) = run(Solver::Direct);
    assert_eq!(spins.len(), spec.particles.len());
    let scale = spins.iter().map(|w| w.length()).fold(0.0, f64::max);
    assert!(scale > 0.0);
    for s in [Solver::BlockJacobi, Solver::Multigrid] {
        let (e, n, w) = run(s);
        assert!(
            close(e, eta) && (n - nu).abs() < 1e-8,
            "{s:?}: {e} {n} against {eta} {nu}"
        );
        // The spins carry the network's softest modes (a sphere's twist about a contact
        // normal stretches no dashpot of that contact; only its other contacts' tangential
        // dashpots hold it), which a residual of 1e-10 leaves to about 1e-3 of the
        // largest spin (measured 1.0e-3 by block Jacobi); the response above is exact to
        // the tolerance all the same.
        let err = w
            .iter()
            .zip(&spins)
            .map(|(a, b)| (*a - *b).length())
            .fold(0.0, f64::max);
        eprintln!("{s:?}: spin error {err:.2e} of {scale:.2e}");
        assert!(err < 1e-2 * scale, "{s:?}: spin error {err} of {scale}");
    }
}

/// Rattlers (a sphere far from the rest) stay at rest, and a load that drives a floppy
/// mechanism (the axis-bonded cubic lattice, no shear stiffness) is refused with
/// `FloppyLoad` by the direct solver, and with `FloppyLoad` or `NotConverged` by the
/// iterative ones, which spend their budget on the mechanism's `1 / eps` velocity (the
/// step judges their last iterate).
#[test]
fn rattlers_and_a_floppy_mechanism() {
    let spec = packing(300);
    let p = &spec.particles;
    let mut x = p.positions().to_vec();
    x.push(DVec3::splat(1e3));
    let mut r = p.radii().to_vec();
    r.push(0.5);
    let mut m = p.masses().to_vec();
    m.push(1.0);
    let mut g = p.groups().to_vec();
    g.push(Group::Free);
    let extended = Particles::new(x, vec![DVec3::ZERO; r.len()], r, m, g).unwrap();
    let mut lattice = vec![];
    let mut groups = vec![];
    for k in 0..5 {
        for j in 0..3 {
            for i in 0..3 {
                lattice.push(DVec3::new(i as f64, j as f64, k as f64));
                groups.push(match k {
                    0 => Group::Bottom,
                    4 => Group::Top,
                    _ => Group::Free,
                });
            }
        }
    }
    let lattice = Particles::uniform(lattice, 0.5, 1.0, groups).unwrap();
    for s in ALL {
        let mut sim = Simulation::builder(extended.clone())
            .contacts(spec.bonds.clone())
            .rule(ContactRule::bonded())
            .law(Raw::constant(1.0).unwrap())
            .integrator(inertia_free(StepControl::Strain(1e-3), s, 100_000))
            .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        for _ in 0..3 {
            sim.step().unwrap();
        }
        assert_eq!(
            *sim.particles().velocities().last().unwrap(),
            DVec3::ZERO,
            "{s:?}"
        );
        assert!(sim.observe().unwrap().rattlers >= 1);

        // Sideways gravity between held platens shears the layers, which no axis bond
        // resists: the drag takes the power.
        let mut sim = Simulation::builder(lattice.clone())
            .law(Raw::constant(2.0).unwrap())
            .integrator(inertia_free(StepControl::Time(1.0), s, 2_000))
            .loading(StrainRate::new(0.0).unwrap())
            .loading(Gravity::new(DVec3::new(1e-3, 0.0, 0.0)).unwrap())
            .build()
            .unwrap();
        let refused = sim.step().err();
        match refused {
            Some(Error::FloppyLoad { fraction }) => {
                assert!(fraction > 1e-3 && fraction <= 1.0, "{s:?}: {fraction}")
            }
            // The iterate climbs the mechanism's `1 / eps` velocity slowly (and the
            // multigrid's coarsest factorisation, here the whole system, drops the nearly
            // null pivot): the budget ends first, the drag's share of the last iterate
            // still below the tolerance (the refusal fires from the iterate only once that
            // share passes it). A typed error either way, never a velocity.
            Some(Error::NotConverged {
                iterations: 2_000, ..
            }) if s != Solver::Direct => {}
            other => panic!("{s:?}: {other:?}"),
        }
    }
}

/// Backward Euler takes the same iterative solvers: its system `M / dt + C` is better
/// conditioned than the inertia-free one (the mass term), and each gives the direct
/// answer to the tolerance.
#[test]
fn backward_euler_with_the_iterative_solvers() {
    let spec = packing(400);
    let run = |s: Solver| {
        let be = BackwardEuler::new(50.0).unwrap();
        let be = match s {
            Solver::Direct => be,
            Solver::BlockJacobi => be.with_iterative_solver(TOL, 100_000).unwrap(),
            Solver::Multigrid => be.with_multigrid_solver(TOL, 100_000).unwrap(),
        };
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .rule(ContactRule::bonded())
            .law(Corrected::new(1.0).unwrap())
            .integrator(be)
            .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        for _ in 0..3 {
            sim.step().unwrap();
        }
        let v = sim.particles().velocities().to_vec();
        (v, sim.solver_stats().unwrap())
    };
    let (vd, sd) = run(Solver::Direct);
    assert_eq!(sd.iterative_solves, 0);
    let scale = vd.iter().map(|v| v.length()).fold(0.0, f64::max);
    for s in [Solver::BlockJacobi, Solver::Multigrid] {
        let (v, stats) = run(s);
        assert_eq!((stats.iterative_solves, stats.numeric), (3, 0), "{s:?}");
        let err = v
            .iter()
            .zip(&vd)
            .map(|(a, b)| (*a - *b).length())
            .fold(0.0, f64::max);
        assert!(err < 1e-6 * scale, "{s:?}: {err} of {scale}");
    }
    assert!(matches!(
        BackwardEuler::new(1.0)
            .unwrap()
            .with_iterative_solver(0.0, 10),
        Err(Error::OutOfRange { .. })
    ));
    assert!(matches!(
        BackwardEuler::new(1.0)
            .unwrap()
            .with_multigrid_solver(1e-8, 0),
        Err(Error::InvalidCount { .. })
    ));
}

/// A periodic cell closes its macroscopic unknowns through a Schur complement that one
/// factorisation serves (docs/theory.md); the iterative solvers do not apply there, and
/// a cell given one says so with a typed error on its first step instead of ignoring the
/// setting.
#[test]
fn a_periodic_cell_refuses_the_iterative_solvers() {
    let asm = periodic_sphere_packing(&PackingParams {
        n: 200,
        phi: 0.66,
        stages: 10,
        sweeps: 80,
        ..PackingParams::default()
    })
    .unwrap();
    for s in [Solver::BlockJacobi, Solver::Multigrid] {
        let integ: Box<dyn Integrator<D3>> =
            Box::new(inertia_free(StepControl::Time(1.0), s, 1000));
        let mut sim = Simulation::periodic(asm.clone())
            .control(MacroControl::uniaxial_stress(-1.0))
            .rule(ContactRule::default())
            .law(Raw::constant(1.0).unwrap())
            .integrator_boxed(integ)
            .build()
            .unwrap();
        let e = sim.step();
        assert!(
            matches!(e, Err(Error::UnsupportedEffect { .. })),
            "{s:?}: {e:?}"
        );
    }
}
