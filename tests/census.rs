//! The bad-input census (docs/testing.md): invalid inputs fed through the public API, one
//! row each, every one asserting a specific [`Error`] variant and no panic
//! (`catch_unwind` around each). Run with `--nocapture` to print the table:
//! `cargo test --test census -- --nocapture`.
//!
//! Then valid but extreme inputs: length, mass and viscosity scales from 1e-12 to 1e12
//! give the scaled answer (the model is scale-free), radii 1:100, 50 % compression, every
//! contact broken: each runs or ends in a clear error, never a NaN.
//!
//! Last, the documented contracts of the public API that mutation testing found
//! unasserted (accessors, names, declared energy identities, Debug output, the cell-list
//! search against brute force, the solver's pattern reuse).

use glam::{DMat2, DVec2};
use std::panic::{catch_unwind, AssertUnwindSafe};
use viscodem::contact::{
    break_contacts, ContactLaw, ContactList, ContactRule, Corrected, Exact, Local, Raw, Tangential,
};
use viscodem::fabric::{
    dashpot_eq6, dashpot_eq9, dashpot_eq9_mass, eq4_analytic, love_weber, solve_isotropic_weights,
    ContactSample, DashpotRule, FourierPsi, PackingState, PsiPolicy, WeightPolicy,
};
use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, StepControl};
use viscodem::loading::{Gravity, GroupForce, StrainRate, Transmission, UniaxialStress};
use viscodem::periodic::{
    homogenise, Calibrator, Cell, MacroControl, PeriodicAssembly, PeriodicIntegrator,
    PeriodicSimulation,
};
use viscodem::scene::{disordered_packing, hex_lattice, PackingParams, Specimen};
use viscodem::scene::{periodic_hex_lattice, periodic_packing};
use viscodem::{Error, Group, ParticleStorage, Particles, Simulation, Tensor4, D2};

type Run = Box<dyn Fn() -> Result<(), Error>>;

struct Case {
    family: &'static str,
    input: &'static str,
    expected: &'static str,
    matches: fn(&Error) -> bool,
    run: Run,
}

macro_rules! case {
    ($cases:ident, $family:expr, $input:expr, $pat:pat, $body:expr) => {
        $cases.push(Case {
            family: $family,
            input: $input,
            expected: stringify!($pat),
            matches: |e| matches!(e, $pat),
            run: Box::new(move || $body.map(|_| ())),
        });
    };
}

fn ok_particles(n: usize) -> Particles {
    let x = (0..n).map(|i| DVec2::new(i as f64, 0.0)).collect();
    Particles::uniform(x, 0.5, 1.0, vec![Group::Free; n]).unwrap()
}

fn small_lattice() -> Specimen {
    hex_lattice(6, 6, 0.5, 1.0, 1.0, 0.0, 1).unwrap()
}

/// A lattice whose rows overlap slightly, so that every neighbour is bonded.
fn connected_lattice() -> Specimen {
    hex_lattice(8, 8, 0.5, 0.98, 1.0, 0.02, 3).unwrap()
}

fn lattice_sim() -> viscodem::Result<Simulation<Particles>> {
    let s = small_lattice();
    Simulation::builder(s.particles.clone())
        .contacts(s.bonds.clone())
        .law(Raw::constant(1.0)?)
        .build()
}

fn periodic_lattice() -> PeriodicAssembly {
    let mut asm = periodic_hex_lattice(6, 6, 0.5, 1.0, 1.0).unwrap();
    asm.bond_within(1.01).unwrap();
    asm
}

fn state() -> PackingState {
    PackingState {
        gamma: 0.9,
        a: 0.5,
        rho: 1.0,
        r: 1.0,
    }
}

fn packing(f: impl FnOnce(&mut PackingParams)) -> PackingParams {
    let mut p = PackingParams {
        n: 40,
        stages: 2,
        sweeps: 5,
        ..PackingParams::default()
    };
    f(&mut p);
    p
}

fn census() -> Vec<Case> {
    let nan = f64::NAN;
    let inf = f64::INFINITY;
    let mut c: Vec<Case> = vec![];

    // --- tensor and fabric --------------------------------------------------------
    let f = "tensor and fabric";
    case!(
        c,
        f,
        "eq8 with nu = 1/2",
        Error::OutOfRange { .. },
        Tensor4::<D2>::eq8(1.0, 0.5)
    );
    case!(
        c,
        f,
        "eq8 with eta NaN",
        Error::NonFinite { .. },
        Tensor4::<D2>::eq8(nan, 0.25)
    );
    case!(
        c,
        f,
        "uniaxial response along axis 2 of a 2D tensor",
        Error::OutOfRange { .. },
        Tensor4::<D2>::eq7(1.0).uniaxial(2)
    );
    case!(
        c,
        f,
        "uniaxial response of the zero tensor",
        Error::NonPositive { .. },
        Tensor4::<D2>::zero().uniaxial(1)
    );
    case!(
        c,
        f,
        "FourierPsi with Z = 0",
        Error::NonPositive { .. },
        FourierPsi::new(0.0, vec![], vec![])
    );
    case!(
        c,
        f,
        "FourierPsi with a NaN coefficient",
        Error::NonFinite { .. },
        FourierPsi::new(5.0, vec![nan], vec![0.0])
    );
    case!(
        c,
        f,
        "FourierPsi with cos/sin lists of different lengths",
        Error::LengthMismatch { .. },
        FourierPsi::new(5.0, vec![0.1, 0.2], vec![0.0])
    );
    case!(
        c,
        f,
        "psi fit to no directions",
        Error::Empty { .. },
        FourierPsi::fit(&[], None, 2, 5.0)
    );
    case!(
        c,
        f,
        "psi fit with weights of the wrong length",
        Error::LengthMismatch { .. },
        FourierPsi::fit(&[0.0, 1.0], Some(&[1.0]), 2, 5.0)
    );
    case!(
        c,
        f,
        "psi fit with a negative weight",
        Error::OutOfRange { .. },
        FourierPsi::fit(&[0.0, 1.0], Some(&[1.0, -1.0]), 2, 5.0)
    );
    case!(
        c,
        f,
        "psi fit to a zero direction vector",
        Error::DegenerateDirection { index: 1 },
        FourierPsi::fit_vectors(&[DVec2::X, DVec2::ZERO], None, 2, 5.0)
    );
    case!(
        c,
        f,
        "psi floor fraction 0",
        Error::OutOfRange { .. },
        PsiPolicy::Floor(0.0).validate()
    );
    case!(
        c,
        f,
        "eq4 with psi negative only between the quadrature nodes",
        Error::PsiNotPositive { .. },
        // 1 + 0.95 cos 2t + 0.95 cos 4t... dips below zero between nodes; the nodes of
        // order 2 (9 nodes) sample it positive.
        between_nodes_psi().and_then(|psi| eq4_analytic::<D2, _>(
            &psi,
            PsiPolicy::Error,
            &state(),
            DashpotRule::Eq9 { eta: 1.0 }
        ))
    );
    case!(c, f, "eq4 with gamma = 0", Error::NonPositive { .. }, {
        let s = PackingState {
            gamma: 0.0,
            ..state()
        };
        eq4_analytic::<D2, _>(
            &FourierPsi::isotropic(5.0).unwrap(),
            PsiPolicy::Error,
            &s,
            DashpotRule::Eq9 { eta: 1.0 },
        )
    });
    case!(
        c,
        f,
        "eq6 dashpot with psi = 0",
        Error::NonPositive { .. },
        dashpot_eq6::<D2>(0.5, 1.0, 1.0, 1.0, 0.0, 1.0)
    );
    case!(
        c,
        f,
        "eq9 dashpot with r = inf",
        Error::NonFinite { .. },
        dashpot_eq9::<D2>(0.5, 1.0, 1.0, inf, 1.0, 1.0)
    );
    case!(
        c,
        f,
        "eq9 dashpot (mass form) with m < 0",
        Error::NonPositive { .. },
        dashpot_eq9_mass::<D2>(-1.0, 1.0, 1.0, 1.0, 1.0)
    );
    case!(
        c,
        f,
        "Love-Weber tensor over area 0",
        Error::NonPositive { .. },
        love_weber::<D2>(
            &[ContactSample {
                normal: DVec2::X,
                length: 1.0,
                eta_hat: 1.0
            }],
            0.0
        )
    );
    case!(
        c,
        f,
        "Love-Weber sample with a zero normal",
        Error::DegenerateDirection { .. },
        love_weber::<D2>(
            &[ContactSample {
                normal: DVec2::ZERO,
                length: 1.0,
                eta_hat: 1.0
            }],
            1.0
        )
    );
    case!(
        c,
        f,
        "Love-Weber sample with a NaN dashpot",
        Error::NonFinite { .. },
        love_weber::<D2>(
            &[ContactSample {
                normal: DVec2::X,
                length: 1.0,
                eta_hat: nan
            }],
            1.0
        )
    );
    case!(
        c,
        f,
        "exact weights of no contacts",
        Error::Empty { .. },
        solve_isotropic_weights(&[], None, 1.0, None, WeightPolicy::default())
    );
    case!(
        c,
        f,
        "exact weights with a kernel of the wrong length",
        Error::LengthMismatch { .. },
        solve_isotropic_weights(
            &spread_normals(12),
            Some(&[1.0]),
            1.0,
            None,
            WeightPolicy::default()
        )
    );
    case!(
        c,
        f,
        "exact weights with a negative kernel weight",
        Error::NonPositive { .. },
        solve_isotropic_weights(
            &spread_normals(4),
            Some(&[1.0, -1.0, 1.0, 1.0]),
            1.0,
            None,
            WeightPolicy::default()
        )
    );
    case!(
        c,
        f,
        "exact weights with clip floor 1",
        Error::OutOfRange { .. },
        solve_isotropic_weights(
            &spread_normals(12),
            None,
            1.0,
            None,
            WeightPolicy::Clip { floor: 1.0 }
        )
    );
    case!(
        c,
        f,
        "exact weights of contacts all along one axis",
        Error::Singular { .. },
        solve_isotropic_weights(
            &[DVec2::X; 12],
            None,
            1.0,
            None,
            WeightPolicy::Error { floor: 0.1 }
        )
    );

    // --- particles and contacts -----------------------------------------------------
    let f = "particles and contacts";
    case!(
        c,
        f,
        "particles: velocity list shorter than positions",
        Error::LengthMismatch {
            what: "velocities",
            ..
        },
        Particles::new(
            vec![DVec2::ZERO; 2],
            vec![DVec2::ZERO],
            vec![0.5; 2],
            vec![1.0; 2],
            vec![Group::Free; 2]
        )
    );
    case!(
        c,
        f,
        "particles: NaN position",
        Error::InvalidParticle {
            index: 1,
            what: "position",
            ..
        },
        Particles::new(
            vec![DVec2::ZERO, DVec2::new(nan, 0.0)],
            vec![DVec2::ZERO; 2],
            vec![0.5; 2],
            vec![1.0; 2],
            vec![Group::Free; 2]
        )
    );
    case!(
        c,
        f,
        "particles: zero radius",
        Error::InvalidParticle { what: "radius", .. },
        Particles::new(
            vec![DVec2::ZERO],
            vec![DVec2::ZERO],
            vec![0.0],
            vec![1.0],
            vec![Group::Free]
        )
    );
    case!(
        c,
        f,
        "particles: negative mass",
        Error::InvalidParticle { what: "mass", .. },
        Particles::new(
            vec![DVec2::ZERO],
            vec![DVec2::ZERO],
            vec![0.5],
            vec![-1.0],
            vec![Group::Free]
        )
    );
    case!(
        c,
        f,
        "particles: coincident centres",
        Error::CoincidentCentres { .. },
        Particles::uniform(
            vec![DVec2::ZERO, DVec2::ZERO],
            0.5,
            1.0,
            vec![Group::Free; 2]
        )
    );
    case!(
        c,
        f,
        "set_group on a particle that does not exist",
        Error::InvalidCount { .. },
        ok_particles(2).set_group(5, Group::Top)
    );
    case!(
        c,
        f,
        "separation check with a NaN fraction",
        Error::OutOfRange { .. },
        ok_particles(2).check_separation(nan)
    );
    case!(
        c,
        f,
        "contact of a particle with itself",
        Error::SelfContact { .. },
        ContactList::<D2>::default().push(3, 3, 1.0)
    );
    case!(
        c,
        f,
        "contact index beyond 32 bits (silent truncation before)",
        Error::ContactIndexOutOfRange { .. },
        ContactList::default().push(0, (u32::MAX as usize) + 1, 1.0)
    );
    case!(
        c,
        f,
        "contact with a negative touching distance",
        Error::NonPositive { .. },
        ContactList::default().push(0, 1, -1.0)
    );
    case!(
        c,
        f,
        "contact with a NaN touching distance",
        Error::NonFinite { .. },
        ContactList::default().push(0, 1, nan)
    );
    case!(
        c,
        f,
        "contact to a particle beyond the count",
        Error::ContactIndexOutOfRange { particle: 7, .. },
        {
            let mut l = ContactList::default();
            l.push(0, 7, 1.0).unwrap();
            Simulation::builder(ok_particles(2))
                .contacts(l)
                .law(Raw::constant(1.0).unwrap())
                .build()
        }
    );
    case!(
        c,
        f,
        "geometry update with fewer positions than the contacts name",
        Error::ContactIndexOutOfRange { .. },
        {
            let mut l = ContactList::default();
            l.push(0, 3, 1.0).unwrap();
            l.update_geometry(&[DVec2::ZERO, DVec2::X])
        }
    );
    case!(
        c,
        f,
        "contact detection with radii shorter than positions",
        Error::LengthMismatch { .. },
        ContactList::detect(&[DVec2::ZERO, DVec2::X], &[0.5])
    );
    case!(
        c,
        f,
        "contact rule: break ratio -0.1",
        Error::OutOfRange { .. },
        ContactRule {
            break_ratio: Some(-0.1),
            ..ContactRule::default()
        }
        .validate()
    );
    case!(
        c,
        f,
        "contact rule: skin -1",
        Error::NonPositive { .. },
        ContactRule {
            skin: -1.0,
            ..ContactRule::default()
        }
        .validate()
    );
    case!(
        c,
        f,
        "contact detection with a negative radius",
        Error::InvalidParticle { index: 1, .. },
        ContactList::detect(&[DVec2::ZERO, DVec2::X], &[0.5, -0.5])
    );
    case!(
        c,
        f,
        "contact detection with a NaN radius",
        Error::InvalidParticle { index: 0, .. },
        ContactList::detect(&[DVec2::ZERO, DVec2::X], &[nan, 0.5])
    );
    case!(
        c,
        f,
        "contact detection with a NaN position",
        Error::InvalidParticle {
            index: 1,
            what: "position",
            ..
        },
        ContactList::detect(&[DVec2::ZERO, DVec2::new(0.0, nan)], &[0.5, 0.5])
    );
    case!(
        c,
        f,
        "contact detection within a factor 0.5",
        Error::OutOfRange { .. },
        ContactList::detect_within(&[DVec2::ZERO, DVec2::X], &[0.5, 0.5], 0.5)
    );
    case!(
        c,
        f,
        "contact rule: skin NaN",
        Error::NonPositive { .. },
        ContactRule {
            skin: nan,
            ..ContactRule::default()
        }
        .validate()
    );
    case!(
        c,
        f,
        "break_contacts with a NaN ratio",
        Error::OutOfRange { .. },
        {
            let mut l = small_lattice().bonds;
            break_contacts(&mut l, nan, |_, _| {})
        }
    );
    case!(
        c,
        f,
        "modify_particles: a NaN position (rolled back)",
        Error::InvalidParticle { .. },
        {
            let mut sim = lattice_sim().unwrap();
            let r = sim.modify_particles(|p| {
                let m = p.split_mut();
                m.x[0].x = nan;
            });
            // The simulation is usable afterwards.
            sim.step().unwrap();
            r
        }
    );
    case!(
        c,
        f,
        "modify_particles: a changed group (rolled back)",
        Error::FixedPropertyChanged { what: "group" },
        {
            let mut sim = lattice_sim().unwrap();
            let r = sim.modify_particles(|p| p.set_group(0, Group::Top).unwrap());
            sim.step().unwrap();
            r
        }
    );

    // --- laws ----------------------------------------------------------------------
    let f = "contact laws";
    case!(
        c,
        f,
        "raw law with eta_hat = 0",
        Error::NonPositive { .. },
        Raw::constant(0.0)
    );
    case!(
        c,
        f,
        "raw law matching eq. 9 with eta NaN",
        Error::NonFinite { .. },
        Raw::matching_eq9(nan)
    );
    case!(
        c,
        f,
        "corrected law with eta = -1",
        Error::NonPositive { .. },
        Corrected::new(-1.0)
    );
    case!(
        c,
        f,
        "corrected law with floor 1.5",
        Error::OutOfRange { .. },
        Corrected::new(1.0)
            .unwrap()
            .with_policy(PsiPolicy::Floor(1.5))
    );
    case!(
        c,
        f,
        "corrected law of Fourier order usize::MAX (allocation abort before)",
        Error::InvalidCount { .. },
        Corrected::new(1.0).unwrap().with_order(usize::MAX)
    );
    case!(
        c,
        f,
        "psi fit of order 10^6",
        Error::InvalidCount { .. },
        FourierPsi::fit(&[0.0, 1.0], None, 1_000_000, 5.0)
    );
    case!(
        c,
        f,
        "exact law with eta = inf",
        Error::NonFinite { .. },
        Exact::new(inf)
    );
    case!(
        c,
        f,
        "exact law with error floor -0.1",
        Error::OutOfRange { .. },
        Exact::new(1.0)
            .unwrap()
            .with_policy(WeightPolicy::Error { floor: -0.1 })
    );
    case!(
        c,
        f,
        "tangential ratio -0.2",
        Error::OutOfRange { .. },
        Tangential::new(Raw::constant(1.0).unwrap(), -0.2)
    );
    case!(
        c,
        f,
        "local law with kernel radius 0",
        Error::NonPositive { .. },
        Local::fourier(1.0, 0.0)
    );
    case!(
        c,
        f,
        "local exact law with ridge NaN",
        Error::OutOfRange { .. },
        Local::exact(1.0, 3.0, nan)
    );
    case!(
        c,
        f,
        "periodic-x domain with period NaN",
        Error::NonFinite { .. },
        viscodem::Domain::periodic_x(f64::NAN)
    );
    case!(
        c,
        f,
        "periodic-x domain narrower than twice the search distance",
        Error::CellTooNarrow { .. },
        {
            let s = small_lattice();
            Simulation::builder(s.particles)
                .domain(viscodem::Domain::periodic_x(2.0).unwrap())
                .law(Raw::constant(1.0).unwrap())
                .build()
        }
    );
    case!(
        c,
        f,
        "periodic-x domain whose period folds particles onto each other",
        Error::CoincidentCentres { .. },
        {
            let s = small_lattice();
            Simulation::builder(s.particles)
                .domain(viscodem::Domain::periodic_x(2.5).unwrap())
                .law(Raw::constant(1.0).unwrap())
                .build()
        }
    );
    case!(
        c,
        f,
        "spins of a scene without tangential dashpots",
        Error::UnsupportedEffect { .. },
        {
            let s = small_lattice();
            let mut sim = Simulation::builder(s.particles)
                .contacts(s.bonds)
                .law(Raw::constant(1.0).unwrap())
                .build()
                .unwrap();
            sim.modify_spins(|w| w.fill(1.0))
        }
    );
    case!(
        c,
        f,
        "relaxed law calibrating the tangential ratio of a tangential base law",
        Error::UnsupportedEffect { .. },
        viscodem::periodic::Relaxed::new(
            viscodem::contact::Tangential::new(Raw::constant(1.0).unwrap(), 0.1).unwrap(),
            viscodem::periodic::Calibrator::new(1.0, 1)
                .unwrap()
                .with_tangential(0.1)
                .unwrap(),
            1.0,
        )
    );
    case!(c, f, "relaxed law layer 0", Error::NonPositive { .. }, {
        viscodem::periodic::Relaxed::new(
            Raw::constant(1.0).unwrap(),
            viscodem::periodic::Calibrator::new(1.0, 1).unwrap(),
            0.0,
        )
    });
    case!(
        c,
        f,
        "macroscopic control in a bounded domain",
        Error::UnsupportedEffect { .. },
        {
            let s = small_lattice();
            Simulation::builder(s.particles)
                .contacts(s.bonds)
                .law(Raw::constant(1.0).unwrap())
                .control(viscodem::periodic::MacroControl::uniaxial_stress(1.0))
                .build()
        }
    );
    case!(
        c,
        f,
        "relaxed calibration in a bounded domain",
        Error::UnsupportedEffect { .. },
        {
            let s = small_lattice();
            Simulation::builder(s.particles)
                .contacts(s.bonds)
                .law(Raw::constant(1.0).unwrap())
                .calibration(viscodem::periodic::Calibrator::new(1.0, 1).unwrap())
                .build()
        }
    );
    case!(
        c,
        f,
        "a loading in a periodic cell",
        Error::UnsupportedEffect { .. },
        {
            Simulation::periodic(periodic_lattice())
                .law(Raw::constant(1.0).unwrap())
                .loading(viscodem::loading::Gravity::new(DVec2::new(0.0, -9.81)).unwrap())
                .build()
        }
    );
    case!(
        c,
        f,
        "homogenisation of a bounded specimen",
        Error::UnsupportedEffect { .. },
        {
            let s = small_lattice();
            let mut sim = Simulation::builder(s.particles)
                .contacts(s.bonds)
                .law(Raw::constant(1.0).unwrap())
                .build()
                .unwrap();
            sim.homogenise()
        }
    );
    case!(
        c,
        f,
        "a periodic cell's control NaN",
        Error::NonFinite { .. },
        {
            Simulation::periodic(periodic_lattice())
                .law(Raw::constant(1.0).unwrap())
                .control(viscodem::periodic::MacroControl::uniaxial_stress(f64::NAN))
                .build()
        }
    );
    case!(c, f, "spin NaN", Error::NonFinite { .. }, {
        let s = small_lattice();
        let mut sim = Simulation::builder(s.particles)
            .contacts(s.bonds)
            .law(Tangential::new(Raw::constant(1.0).unwrap(), 0.1).unwrap())
            .build()
            .unwrap();
        let r = sim.modify_spins(|w| w[0] = f64::NAN);
        // Rolled back: the scene steps on.
        assert!(sim.spins().unwrap().iter().all(|w| *w == 0.0));
        sim.step().unwrap();
        r
    });
    case!(
        c,
        f,
        "exact law with r floor 1.5",
        Error::OutOfRange { .. },
        Exact::new(1.0).unwrap().with_r_floor(1.5)
    );
    case!(
        c,
        f,
        "local law with r floor NaN",
        Error::OutOfRange { .. },
        Local::fourier(1.0, 3.0).unwrap().with_r_floor(f64::NAN)
    );
    case!(
        c,
        f,
        "no law given",
        Error::MissingLaw,
        Simulation::builder(ok_particles(2)).build()
    );
    case!(
        c,
        f,
        "corrected law stepped on a specimen with no contacts",
        Error::Empty { .. },
        Simulation::builder(ok_particles(1))
            .law(Corrected::new(1.0).unwrap())
            .build()?
            .step()
    );
    case!(
        c,
        f,
        "r floor 0 (a closing contact's dashpot infinite)",
        Error::OutOfRange { .. },
        Corrected::new(1.0).unwrap().with_r_floor(0.0)
    );

    // --- integrators ---------------------------------------------------------------
    let f = "integrators";
    case!(
        c,
        f,
        "explicit dt = 0",
        Error::NonPositive { .. },
        Explicit::fixed(0.0)
    );
    case!(
        c,
        f,
        "explicit dt = NaN",
        Error::NonFinite { .. },
        Explicit::fixed(nan)
    );
    case!(
        c,
        f,
        "explicit fraction 1.5 of the bound",
        Error::OutOfRange { .. },
        Explicit::adaptive(1.5, 1.0)
    );
    case!(
        c,
        f,
        "explicit largest step NaN",
        Error::NonFinite { .. },
        Explicit::adaptive(0.5, nan)
    );
    case!(
        c,
        f,
        "explicit fixed step above the stability bound",
        Error::StepAboveStabilityLimit { .. },
        {
            let s = small_lattice();
            let mut sim = Simulation::builder(s.particles)
                .contacts(s.bonds)
                .law(Raw::constant(1.0).unwrap())
                .integrator(Explicit::fixed(10.0).unwrap())
                .build()
                .unwrap();
            sim.step()
        }
    );
    case!(
        c,
        f,
        "backward Euler dt = -1",
        Error::NonPositive { .. },
        BackwardEuler::new(-1.0)
    );
    case!(
        c,
        f,
        "backward Euler reuse tolerance 0",
        Error::NonPositive { .. },
        BackwardEuler::new(1.0).unwrap().with_factor_reuse(0.0)
    );
    case!(
        c,
        f,
        "inertia-free time step inf",
        Error::NonFinite { .. },
        InertiaFree::new(StepControl::Time(inf))
    );
    case!(
        c,
        f,
        "inertia-free strain increment 0",
        Error::NonPositive { .. },
        InertiaFree::new(StepControl::Strain(0.0))
    );
    case!(
        c,
        f,
        "inertia-free adaptive with min > max",
        Error::OutOfRange { .. },
        InertiaFree::new(StepControl::Adaptive {
            tol: 1e-3,
            initial: 1e-3,
            min: 1e-2,
            max: 1e-3
        })
    );
    case!(
        c,
        f,
        "inertia-free regularisation NaN",
        Error::NonFinite { .. },
        InertiaFree::new(StepControl::Time(1.0))
            .unwrap()
            .with_regularisation(nan)
    );
    case!(
        c,
        f,
        "strain step control without platen groups",
        Error::MissingPlatenGroups { .. },
        {
            let p = ok_particles(3);
            let mut sim = Simulation::builder(p)
                .law(Raw::constant(1.0).unwrap())
                .integrator(InertiaFree::new(StepControl::Strain(1e-3)).unwrap())
                .build()
                .unwrap();
            sim.step()
        }
    );
    case!(
        c,
        f,
        "strain step control with platens at rest",
        Error::PlatensAtRest { .. },
        {
            let s = small_lattice();
            let mut sim = Simulation::builder(s.particles)
                .contacts(s.bonds)
                .law(Raw::constant(1.0).unwrap())
                .integrator(InertiaFree::new(StepControl::Strain(1e-3)).unwrap())
                .build()
                .unwrap();
            sim.step()
        }
    );
    case!(
        c,
        f,
        "inertia-free: a loaded particle with no contact",
        Error::DisconnectedLoad { .. },
        {
            let p = ok_particles(3);
            let mut sim = Simulation::builder(p)
                .contacts(ContactList::default())
                .law(Raw::constant(1.0).unwrap())
                .loading(GroupForce::new(Group::Free, DVec2::new(1.0, 0.0)).unwrap())
                .integrator(InertiaFree::new(StepControl::Time(1.0)).unwrap())
                .build()
                .unwrap();
            sim.step()
        }
    );
    case!(
        c,
        f,
        "zero worker threads (taken for one before)",
        Error::InvalidCount { .. },
        {
            let s = small_lattice();
            Simulation::builder(s.particles)
                .contacts(s.bonds)
                .law(Raw::constant(1.0).unwrap())
                .threads(0)
                .build()
        }
    );

    case!(
        c,
        f,
        "floppy tolerance 0",
        Error::OutOfRange { .. },
        InertiaFree::new(StepControl::Time(1.0))
            .unwrap()
            .with_floppy_tolerance(0.0)
    );
    case!(
        c,
        f,
        "floppy tolerance 1.5",
        Error::OutOfRange { .. },
        InertiaFree::new(StepControl::Time(1.0))
            .unwrap()
            .with_floppy_tolerance(1.5)
    );

    // --- loadings ------------------------------------------------------------------
    let f = "loadings";
    case!(
        c,
        f,
        "uniaxial stress NaN",
        Error::NonFinite { .. },
        UniaxialStress::new(nan, Transmission::Platens)
    );
    case!(
        c,
        f,
        "strain rate inf",
        Error::NonFinite { .. },
        StrainRate::new(inf)
    );
    case!(
        c,
        f,
        "gravity with a NaN component",
        Error::NonFinite { .. },
        Gravity::new(DVec2::new(0.0, nan))
    );
    case!(
        c,
        f,
        "group force inf",
        Error::NonFinite { .. },
        GroupForce::new(Group::Top, DVec2::new(inf, 0.0))
    );
    case!(
        c,
        f,
        "uniaxial loading without platen groups",
        Error::MissingPlatenGroups { .. },
        {
            let mut sim = Simulation::builder(ok_particles(2))
                .law(Raw::constant(1.0).unwrap())
                .loading(UniaxialStress::new(1.0, Transmission::Platens).unwrap())
                .build()
                .unwrap();
            sim.step()
        }
    );
    case!(
        c,
        f,
        "strain-rate loading without platen groups",
        Error::MissingPlatenGroups { .. },
        {
            let mut sim = Simulation::builder(ok_particles(2))
                .law(Raw::constant(1.0).unwrap())
                .loading(StrainRate::new(1e-3).unwrap())
                .build()
                .unwrap();
            sim.step()
        }
    );
    case!(
        c,
        f,
        "explicit step at fraction 0 of the stability bound",
        Error::OutOfRange { .. },
        Explicit::adaptive(0.0, f64::INFINITY)
    );
    case!(
        c,
        f,
        "wall velocity NaN",
        Error::NonFinite { .. },
        viscodem::loading::GroupVelocity::new(Group::Top, DVec2::new(f64::NAN, 0.0))
    );
    case!(
        c,
        f,
        "wall velocity on an empty group",
        Error::Empty { .. },
        {
            let mut sim = Simulation::builder(ok_particles(2))
                .law(Raw::constant(1.0).unwrap())
                .loading(
                    viscodem::loading::GroupVelocity::new(Group::Top, DVec2::new(1.0, 0.0))
                        .unwrap(),
                )
                .build()
                .unwrap();
            sim.step()
        }
    );
    case!(
        c,
        f,
        "group force on an empty group (no force at all before)",
        Error::Empty { .. },
        {
            let mut sim = Simulation::builder(ok_particles(2))
                .law(Raw::constant(1.0).unwrap())
                .loading(GroupForce::new(Group::Top, DVec2::new(0.0, 1.0)).unwrap())
                .build()
                .unwrap();
            sim.step()
        }
    );
    case!(
        c,
        f,
        "row forces whose torque correction reverses a force",
        Error::UnbalancedLoad { .. },
        {
            // Top row far to the right of the bottom row.
            let x = vec![
                DVec2::new(0.0, 0.0),
                DVec2::new(1.0, 0.0),
                DVec2::new(30.0, 1.0),
                DVec2::new(40.0, 1.0),
            ];
            let g = vec![Group::Bottom, Group::Bottom, Group::Top, Group::Top];
            let p = Particles::uniform(x, 0.5, 1.0, g).unwrap();
            let mut sim = Simulation::builder(p)
                .law(Raw::constant(1.0).unwrap())
                .loading(UniaxialStress::new(1.0, Transmission::RowForces).unwrap())
                .build()
                .unwrap();
            sim.step()
        }
    );

    // --- scenes and packings ---------------------------------------------------------
    let f = "scenes and packings";
    case!(
        c,
        f,
        "lattice with nx = 0",
        Error::InvalidCount { .. },
        hex_lattice(0, 4, 0.5, 1.0, 1.0, 0.0, 1)
    );
    case!(
        c,
        f,
        "lattice with ny = 1",
        Error::InvalidCount { .. },
        hex_lattice(4, 1, 0.5, 1.0, 1.0, 0.0, 1)
    );
    case!(
        c,
        f,
        "lattice jitter of half the spacing",
        Error::OutOfRange { .. },
        hex_lattice(4, 4, 0.5, 1.0, 1.0, 0.5, 1)
    );
    case!(
        c,
        f,
        "lattice spacing NaN",
        Error::NonFinite { .. },
        hex_lattice(4, 4, 0.5, nan, 1.0, 0.0, 1)
    );
    case!(
        c,
        f,
        "packing with n = 3",
        Error::InvalidCount { .. },
        disordered_packing(&packing(|p| p.n = 3))
    );
    case!(
        c,
        f,
        "packing with 0 stages",
        Error::InvalidCount { .. },
        disordered_packing(&packing(|p| p.stages = 0))
    );
    case!(
        c,
        f,
        "packing with 0 sweeps (taken as a packing before)",
        Error::InvalidCount { .. },
        disordered_packing(&packing(|p| p.sweeps = 0))
    );
    case!(
        c,
        f,
        "packing fraction 1.2",
        Error::OutOfRange { .. },
        disordered_packing(&packing(|p| p.phi = 1.2))
    );
    case!(
        c,
        f,
        "packing polydispersity NaN",
        Error::OutOfRange { .. },
        disordered_packing(&packing(|p| p.polydispersity = nan))
    );
    case!(
        c,
        f,
        "packing aspect 0",
        Error::NonPositive { .. },
        disordered_packing(&packing(|p| p.aspect = 0.0))
    );
    case!(
        c,
        f,
        "specimen scaled by -1",
        Error::NonPositive { .. },
        small_lattice().scaled(-1.0, 1.0)
    );

    // --- periodic --------------------------------------------------------------------
    let f = "periodic";
    case!(
        c,
        f,
        "cell matrix with zero area (a public field before)",
        Error::NonPositive { .. },
        Cell::from_matrix(DMat2::from_cols(DVec2::X, DVec2::X))
    );
    case!(
        c,
        f,
        "cell matrix with a NaN entry",
        Error::NonFinite { .. },
        Cell::from_matrix(DMat2::from_cols(DVec2::new(nan, 0.0), DVec2::Y))
    );
    case!(
        c,
        f,
        "translating a periodic assembly by NaN",
        Error::NonFinite { .. },
        periodic_lattice().translate(DVec2::new(nan, 0.0))
    );
    case!(
        c,
        f,
        "cell of width 0",
        Error::NonPositive { .. },
        Cell::rectangle(0.0, 1.0)
    );
    case!(
        c,
        f,
        "assembly with masses shorter than radii",
        Error::LengthMismatch { .. },
        PeriodicAssembly::new(
            Cell::rectangle(4.0, 4.0).unwrap(),
            &[DVec2::ZERO, DVec2::ONE],
            vec![0.5; 2],
            vec![1.0]
        )
    );
    case!(
        c,
        f,
        "assembly with a NaN position",
        Error::NonFinite { .. },
        PeriodicAssembly::new(
            Cell::rectangle(4.0, 4.0).unwrap(),
            &[DVec2::ZERO, DVec2::new(nan, 1.0)],
            vec![0.5; 2],
            vec![1.0; 2]
        )
    );
    case!(
        c,
        f,
        "periodic contact to a particle that does not exist",
        Error::ContactIndexOutOfRange { .. },
        periodic_lattice().push_contact(0, 999, [0, 0])
    );
    case!(
        c,
        f,
        "periodic self contact without an image shift",
        Error::SelfContact { .. },
        periodic_lattice().push_contact(2, 2, [0, 0])
    );
    case!(
        c,
        f,
        "cell too narrow for the search",
        Error::CellTooNarrow { .. },
        {
            let mut a = PeriodicAssembly::new(
                Cell::rectangle(2.0, 2.0).unwrap(),
                &[DVec2::ZERO, DVec2::ONE],
                vec![0.5; 2],
                vec![1.0; 2],
            )
            .unwrap();
            a.bond_within(1.05)
        }
    );
    case!(
        c,
        f,
        "periodic lattice with odd ny",
        Error::InvalidCount { .. },
        periodic_hex_lattice(6, 5, 0.5, 1.0, 1.0)
    );
    case!(
        c,
        f,
        "periodic packing with n = 8",
        Error::InvalidCount { .. },
        periodic_packing(&packing(|p| p.n = 8))
    );
    case!(
        c,
        f,
        "homogenise with coefficients of the wrong length",
        Error::LengthMismatch { .. },
        {
            let a = periodic_lattice();
            homogenise(&a, &[1.0; 3], 0.0)
        }
    );
    case!(
        c,
        f,
        "homogenise with a negative coefficient",
        Error::NonPositive { .. },
        {
            let a = periodic_lattice();
            let mut eta = vec![1.0; a.contacts().len()];
            eta[0] = -1.0;
            homogenise(&a, &eta, 0.0)
        }
    );
    case!(
        c,
        f,
        "homogenise with tangential ratio NaN",
        Error::OutOfRange { .. },
        {
            let a = periodic_lattice();
            homogenise(&a, &vec![1.0; a.contacts().len()], nan)
        }
    );
    case!(
        c,
        f,
        "calibration every 0 steps",
        Error::InvalidCount { .. },
        Calibrator::new(1.0, 0)
    );
    case!(
        c,
        f,
        "calibration initial beta inf",
        Error::OutOfRange { .. },
        Calibrator::new(1.0, 1).unwrap().with_tangential(inf)
    );
    case!(
        c,
        f,
        "periodic control with a NaN stress",
        Error::NonFinite { .. },
        PeriodicSimulation::new(
            periodic_lattice(),
            Box::new(Raw::constant(1.0).unwrap()),
            MacroControl::uniaxial_stress(nan),
            PeriodicIntegrator::InertiaFree { dt: 1.0 }
        )
    );
    case!(
        c,
        f,
        "periodic inertia-free dt = 0",
        Error::NonPositive { .. },
        PeriodicSimulation::new(
            periodic_lattice(),
            Box::new(Raw::constant(1.0).unwrap()),
            MacroControl::uniaxial_stress(1.0),
            PeriodicIntegrator::InertiaFree { dt: 0.0 }
        )
    );
    case!(
        c,
        f,
        "periodic simulation without contacts",
        Error::Empty { .. },
        {
            let a = PeriodicAssembly::new(
                Cell::rectangle(4.0, 4.0).unwrap(),
                &[DVec2::ZERO, DVec2::ONE],
                vec![0.5; 2],
                vec![1.0; 2],
            )
            .unwrap();
            PeriodicSimulation::new(
                a,
                Box::new(Raw::constant(1.0).unwrap()),
                MacroControl::uniaxial_stress(1.0),
                PeriodicIntegrator::InertiaFree { dt: 1.0 },
            )
        }
    );
    case!(
        c,
        f,
        "periodic stress control of every component with zero shear stiffness",
        Error::Singular { .. },
        {
            // Two disks bonded along x: no stiffness in y or shear.
            let mut a = PeriodicAssembly::new(
                Cell::rectangle(8.0, 8.0).unwrap(),
                &[DVec2::new(1.0, 4.0), DVec2::new(2.0, 4.0)],
                vec![0.5; 2],
                vec![1.0; 2],
            )
            .unwrap();
            a.push_contact(0, 1, [0, 0]).unwrap();
            let mut s = PeriodicSimulation::new(
                a,
                Box::new(Raw::constant(1.0).unwrap()),
                MacroControl::uniaxial_stress(1.0),
                PeriodicIntegrator::InertiaFree { dt: 1.0 },
            )?;
            s.step()
        }
    );
    // --- 3D: the same validation on spheres ---
    use glam::{DMat3, DVec3};
    let sphere = |x: Vec<DVec3>, r: f64| {
        let n = x.len();
        Particles::<viscodem::D3>::new(
            x,
            vec![DVec3::ZERO; n],
            vec![r; n],
            vec![1.0; n],
            vec![Group::Free; n],
        )
    };
    case!(
        c,
        "3D",
        "sphere position NaN",
        Error::InvalidParticle { .. },
        { sphere(vec![DVec3::new(0.0, f64::NAN, 0.0)], 0.5) }
    );
    case!(
        c,
        "3D",
        "sphere radius -0.5",
        Error::InvalidParticle { .. },
        { sphere(vec![DVec3::ZERO], -0.5) }
    );
    case!(
        c,
        "3D",
        "coincident sphere centres",
        Error::CoincidentCentres { .. },
        { sphere(vec![DVec3::ONE, DVec3::ONE], 0.5) }
    );
    case!(
        c,
        "3D",
        "spherical-harmonic psi of order 3",
        Error::InvalidCount { .. },
        {
            viscodem::fabric::SphericalPsi::fit_unit_normals(
                &[DVec3::X, DVec3::Y, DVec3::Z],
                3,
                6.0,
            )
        }
    );
    case!(
        c,
        "3D",
        "SphereCalibrator eta = 0",
        Error::NonPositive { .. },
        { viscodem::periodic::SphereCalibrator::new(0.0, 1) }
    );
    case!(
        c,
        "3D",
        "SphereCalibrator every = 0",
        Error::InvalidCount { .. },
        { viscodem::periodic::SphereCalibrator::new(1.0, 0) }
    );
    case!(
        c,
        "3D",
        "SphereCalibrator 0 iterations",
        Error::InvalidCount { .. },
        { viscodem::periodic::SphereCalibrator::new(1.0, 1)?.with_iterations(0, 1e-6) }
    );
    case!(
        c,
        "3D",
        "SphereCalibrator tolerance NaN",
        Error::NonFinite { .. },
        { viscodem::periodic::SphereCalibrator::new(1.0, 1)?.with_iterations(4, f64::NAN) }
    );
    case!(
        c,
        "3D",
        "displacement bound 0 radii",
        Error::OutOfRange { .. },
        { InertiaFree::new(StepControl::Strain(1e-3))?.with_displacement_bound(0.0) }
    );
    case!(
        c,
        "3D",
        "displacement bound NaN",
        Error::OutOfRange { .. },
        { InertiaFree::new(StepControl::Strain(1e-3))?.with_displacement_bound(f64::NAN) }
    );
    case!(
        c,
        "3D",
        "FCC lattice with 0 cells along y",
        Error::InvalidCount { .. },
        { viscodem::scene::fcc_lattice(3, 0, 3, 0.5, 0.98, 1.0, 0.0, 1) }
    );
    case!(
        c,
        "3D",
        "FCC spacing 1.2 > 2a (no bonds)",
        Error::OutOfRange { .. },
        { viscodem::scene::fcc_lattice(3, 3, 3, 0.5, 1.2, 1.0, 0.0, 1) }
    );
    case!(
        c,
        "3D",
        "sphere packing phi = 1.5",
        Error::OutOfRange { .. },
        { viscodem::scene::sphere_packing(&packing(|p| p.phi = 1.5)) }
    );
    case!(
        c,
        "3D",
        "singular 3D cell matrix",
        Error::NonPositive { .. },
        { Cell::<viscodem::D3>::from_matrix(DMat3::from_cols(DVec3::X, DVec3::X, DVec3::Z)) }
    );
    case!(c, "3D", "gravity (0, 0, inf)", Error::NonFinite { .. }, {
        Gravity::new(DVec3::new(0.0, 0.0, f64::INFINITY))
    });
    case!(
        c,
        "3D",
        "local law in 3D",
        Error::UnsupportedEffect { .. },
        {
            viscodem::experiment::LawChoice::Local {
                radius: 3.0,
                exact: false,
            }
            .build_in::<viscodem::D3>(1.0)
        }
    );
    case!(
        c,
        "3D",
        "sphere column under gravity with no support",
        Error::DisconnectedLoad { .. },
        {
            let x: Vec<DVec3> = (0..4)
                .map(|k| DVec3::new(0.0, 0.0, 0.9 * k as f64))
                .collect();
            let mut sim = Simulation::builder(sphere(x, 0.5)?)
                .rule(ContactRule::default())
                .law(Raw::constant(1.0)?)
                .integrator(InertiaFree::new(StepControl::Strain(1e-3))?)
                .loading(Gravity::new(DVec3::new(0.0, 0.0, -1.0))?)
                .build()?;
            sim.step()
        }
    );
    let _: Option<&dyn ContactLaw> = None;
    c
}

/// `psi = Z/(2 pi) (1 + 0.8 cos 2t + cos 4t)`: at the 9 trapezoid nodes of order 2
/// (`t = 2 pi q / 9`) its bracket is at least 0.10, but its true minimum is -0.08: a
/// quadrature that looks only at the nodes takes it for a density.
fn between_nodes_psi() -> viscodem::Result<FourierPsi> {
    FourierPsi::new(5.0, vec![0.8, 1.0], vec![0.0, 0.0])
}

fn spread_normals(n: usize) -> Vec<DVec2> {
    (0..n)
        .map(|k| DVec2::from_angle(std::f64::consts::PI * k as f64 / n as f64))
        .collect()
}

#[test]
fn bad_input_census() {
    let cases = census();
    let mut rows = vec![];
    let mut panics = 0;
    let mut accepted = 0;
    let mut wrong = 0;
    for case in &cases {
        let outcome = catch_unwind(AssertUnwindSafe(|| (case.run)()));
        let verdict = match outcome {
            Err(_) => {
                panics += 1;
                "PANIC".to_string()
            }
            Ok(Ok(())) => {
                accepted += 1;
                "ACCEPTED".to_string()
            }
            Ok(Err(e)) if (case.matches)(&e) => format!("ok: {e}"),
            Ok(Err(e)) => {
                wrong += 1;
                format!("WRONG VARIANT: {e:?}")
            }
        };
        rows.push(format!(
            "| {} | {} | `{}` | {} |",
            case.family,
            case.input,
            case.expected.replace('|', "\\|"),
            verdict.replace('|', "\\|")
        ));
    }
    println!("| family | input | expected | outcome |\n|---|---|---|---|");
    for r in &rows {
        println!("{r}");
    }
    let mut families: Vec<&str> = cases.iter().map(|c| c.family).collect();
    families.dedup();
    for fam in &families {
        let n = cases.iter().filter(|c| c.family == *fam).count();
        println!("{fam}: {n} inputs");
        assert!(n >= 5, "{fam}: only {n} inputs");
    }
    println!(
        "{} inputs: {} panics, {} accepted, {} wrong variant",
        cases.len(),
        panics,
        accepted,
        wrong
    );
    assert!(cases.len() >= 60);
    assert_eq!((panics, accepted, wrong), (0, 0, 0), "{}", rows.join("\n"));
}

/// The model is scale-free: a specimen scaled in length, mass and viscosity by 1e-12 or
/// 1e12 measures the same `eta_meas / eta` and lateral ratio (to 1e-9: the inertia-free
/// solve in other units rounds differently), with every value finite.
#[test]
fn scale_free_from_1e_minus12_to_1e12() {
    let base = connected_lattice();
    let measure = |length: f64, mass: f64, eta: f64| {
        let s = base.scaled(length, mass / length.powi(2)).unwrap();
        let mut sim = Simulation::builder(s.particles.clone())
            .contacts(s.bonds.clone())
            .law(Corrected::new(eta).unwrap())
            .integrator(InertiaFree::new(StepControl::Strain(1e-3)).unwrap())
            .loading(UniaxialStress::new(1e-3 * eta, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        for _ in 0..5 {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        assert!(o.eta_meas.is_finite() && o.lateral_ratio.is_finite());
        (o.eta_meas / eta, o.lateral_ratio, o.strain)
    };
    let reference = measure(1.0, 1.0, 1.0);
    for l in [1e-12, 1e12] {
        for m in [1e-12, 1e12] {
            for eta in [1e-12, 1e12] {
                let got = measure(l, m, eta);
                for (a, b) in [
                    (got.0, reference.0),
                    (got.1, reference.1),
                    (got.2, reference.2),
                ] {
                    assert!(
                        (a - b).abs() <= 1e-9 * b.abs(),
                        "L {l} M {m} eta {eta}: {a} vs {b}"
                    );
                }
            }
        }
    }
    // The explicit step's fused normals (constant law, no break rule) at 1e-12 m: the
    // coincidence tolerance is relative to the touching distance; row forces of 1e3 at
    // 1e12 m (a total force of 1e16): the balance check is relative to the force.
    for (l, t, stress) in [
        (1e-12, Transmission::Platens, 1e-3),
        (1e12, Transmission::Platens, 1e-3),
        (1e12, Transmission::RowForces, 1e3),
    ] {
        let s = base.scaled(l, 1.0 / (l * l)).unwrap();
        let mut sim = Simulation::builder(s.particles.clone())
            .contacts(s.bonds.clone())
            .rule(ContactRule::bonded())
            .law(Raw::constant(1.0).unwrap())
            .integrator(Explicit::adaptive(0.5, f64::INFINITY).unwrap())
            .loading(UniaxialStress::new(stress, t).unwrap())
            .build()
            .unwrap();
        for _ in 0..20 {
            sim.step().unwrap();
        }
        assert!(sim.particles().velocities().iter().all(|v| v.is_finite()));
    }
}

/// Valid but extreme: radii 1:100, a million explicit steps, every contact broken. Each
/// runs with every value finite or ends in a clear error.
#[test]
fn extreme_but_valid_inputs() {
    // Radii 1:100: small disks touching the big ones of a lattice.
    let s = connected_lattice();
    let p = &s.particles;
    let mut x = p.positions().to_vec();
    let mut r = p.radii().to_vec();
    let mut g = p.groups().to_vec();
    for k in 0..6 {
        let c = x[k + 12];
        x.push(c + DVec2::new(0.0, r[k + 12] + 0.004));
        r.push(0.005);
        g.push(Group::Free);
    }
    let m: Vec<f64> = r.iter().map(|a| std::f64::consts::PI * a * a).collect();
    let q = Particles::new(x, vec![DVec2::ZERO; r.len()], r, m, g).unwrap();
    for integrator in 0..3 {
        let integ: Box<dyn viscodem::integrate::Integrator> = match integrator {
            0 => Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()),
            1 => Box::new(BackwardEuler::new(1.0).unwrap()),
            _ => Box::new(InertiaFree::new(StepControl::Strain(1e-3)).unwrap()),
        };
        let mut sim = Simulation::builder(q.clone())
            .law(
                Corrected::new(1.0)
                    .unwrap()
                    .with_policy(PsiPolicy::Floor(0.1))
                    .unwrap(),
            )
            .integrator_boxed(integ)
            .loading(UniaxialStress::new(-1e-3, Transmission::Platens).unwrap())
            .build()
            .unwrap();
        for _ in 0..100 {
            sim.step().unwrap();
        }
        let o = sim.observe().unwrap();
        assert!(o.eta_meas.is_finite() && o.eta_affine.is_finite());
        assert!(sim.particles().positions().iter().all(|x| x.is_finite()));
    }
    // A fast-moving specimen with weak dashpots: a translation of 1e3 m/s (and relative
    // velocities of 1e-3) under dashpots of 1e-9: the debug energy check must allow for
    // the kinetic energy's own round-off (it panicked before).
    let s = connected_lattice();
    let p = &s.particles;
    let moving = Particles::new(
        p.positions().to_vec(),
        (0..p.len())
            .map(|i| DVec2::new(1e3, -2e3) + DVec2::from_angle(i as f64) * 1e-3)
            .collect(),
        p.radii().to_vec(),
        p.masses().to_vec(),
        p.groups().to_vec(),
    )
    .unwrap();
    for integrator in 0..2 {
        let integ: Box<dyn viscodem::integrate::Integrator> = if integrator == 0 {
            Box::new(Explicit::adaptive(0.5, 1e-3).unwrap())
        } else {
            Box::new(BackwardEuler::new(1e-3).unwrap())
        };
        let mut sim = Simulation::builder(moving.clone())
            .contacts(s.bonds.clone())
            // A break rule that never fires makes the step store its geometry, so the
            // debug energy check runs on the explicit step too.
            .rule(ContactRule {
                break_ratio: Some(10.0),
                form_on_touch: false,
                ..ContactRule::default()
            })
            .law(Raw::constant(1e-9).unwrap())
            .integrator_boxed(integ)
            .build()
            .unwrap();
        for _ in 0..100 {
            sim.step().unwrap();
        }
        assert!(sim
            .particles()
            .velocities()
            .iter()
            .all(|v| (v.x - 1e3).abs() < 1e-2));
    }
    // A million explicit steps of two disks: the relative velocity decays to zero.
    let pair = Particles::new(
        vec![DVec2::ZERO, DVec2::new(0.98, 0.0)],
        vec![DVec2::ZERO, DVec2::new(0.1, 0.05)],
        vec![0.5; 2],
        vec![1.0; 2],
        vec![Group::Free; 2],
    )
    .unwrap();
    let mut sim = Simulation::builder(pair)
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0).unwrap())
        .integrator(Explicit::fixed(0.1).unwrap())
        .build()
        .unwrap();
    for _ in 0..1_000_000 {
        sim.step().unwrap();
    }
    let (x, v) = (sim.particles().positions(), sim.particles().velocities());
    assert!(v.iter().chain(x).all(|u| u.is_finite()));
    // Normal dashpots only: the pair spirals apart, dissipating; momentum is kept.
    let ke: f64 = v.iter().map(|u| 0.5 * u.length_squared()).sum();
    assert!(ke < 0.5 * 0.1f64.hypot(0.05).powi(2));
    assert!((v[0] + v[1] - DVec2::new(0.1, 0.05)).length() < 1e-10);
    // Every contact broken: a lattice flying apart (radial initial velocities) with break
    // ratio 0.
    let s = hex_lattice(6, 6, 0.5, 0.999, 1.0, 0.0, 1).unwrap();
    let p = &s.particles;
    let centre = p.positions().iter().copied().sum::<DVec2>() / p.len() as f64;
    let v: Vec<DVec2> = p.positions().iter().map(|x| (*x - centre) * 0.5).collect();
    let flying = Particles::new(
        p.positions().to_vec(),
        v,
        p.radii().to_vec(),
        p.masses().to_vec(),
        p.groups().to_vec(),
    )
    .unwrap();
    let mut sim = Simulation::builder(flying)
        .contacts(s.bonds.clone())
        .rule(ContactRule {
            break_ratio: Some(0.0),
            form_on_touch: false,
            ..ContactRule::default()
        })
        .law(Raw::constant(1.0).unwrap())
        .integrator(Explicit::adaptive(0.5, 0.1).unwrap())
        .build()
        .unwrap();
    for _ in 0..200 {
        sim.step().unwrap();
    }
    assert!(
        sim.contacts().is_empty(),
        "{} contacts left",
        sim.contacts().len()
    );
    assert!(sim.particles().positions().iter().all(|x| x.is_finite()));
    // With no contact the observers still answer: the affine tensor is zero, and the
    // quantities it cannot define are reported as NaN (documented on Observation).
    let o = sim.observe().unwrap();
    assert_eq!(o.eta_tensor.norm(), 0.0);
    assert!(o.dissipation == 0.0 && o.kinetic_energy > 0.0 && o.eta_affine.is_nan());
    // Stepping on is still fine.
    sim.step().unwrap();
}

/// What the validating setters set is what the accessors report, the integrators declare
/// their energy identities, and the `Debug` output of the engine's parts names them.
#[test]
fn accessors_and_debug_report_what_was_set() {
    let c = Corrected::new(2.0)
        .unwrap()
        .with_order(3)
        .unwrap()
        .with_policy(PsiPolicy::Floor(0.3))
        .unwrap()
        .with_r_floor(0.2)
        .unwrap();
    assert_eq!(
        (c.eta(), c.order(), c.policy(), c.r_floor()),
        (2.0, 3, PsiPolicy::Floor(0.3), 0.2)
    );
    let e = Exact::new(3.0)
        .unwrap()
        .with_policy(WeightPolicy::Error { floor: 0.2 })
        .unwrap()
        .with_r_floor(0.3)
        .unwrap();
    assert_eq!(
        (e.eta(), e.policy(), e.r_floor()),
        (3.0, WeightPolicy::Error { floor: 0.2 }, 0.3)
    );
    let l = Local::fourier(4.0, 5.0).unwrap().with_r_floor(0.4).unwrap();
    assert_eq!((l.eta(), l.radius(), l.r_floor()), (4.0, 5.0, 0.4));
    assert!(matches!(
        l.variant(),
        viscodem::contact::LocalVariant::Fourier { .. }
    ));
    // The energy identities the integrators declare (an integrator steps any dimension:
    // asked outside a simulation, it is asked as a 2D one).
    use viscodem::integrate::{EnergyIdentity, Integrator};
    let id = |i: &dyn Integrator| i.energy_identity();
    assert_eq!(id(&Explicit::fixed(0.1).unwrap()), EnergyIdentity::Explicit);
    assert_eq!(
        id(&BackwardEuler::new(1.0).unwrap()),
        EnergyIdentity::BackwardEuler { tol: 1e-9 }
    );
    assert_eq!(
        id(&BackwardEuler::new(1.0)
            .unwrap()
            .with_factor_reuse(1e-10)
            .unwrap()),
        EnergyIdentity::BackwardEuler { tol: 1e3 * 1e-10 }
    );
    assert_eq!(
        id(&InertiaFree::new(StepControl::Time(1.0)).unwrap()),
        EnergyIdentity::InertiaFree {
            tol: 10.0 * f64::EPSILON / 1e-9
        }
    );
    assert!(EnergyIdentity::InertiaFree { tol: 1.0 }.pairs_step_geometry());
    assert!(EnergyIdentity::BackwardEuler { tol: 1.0 }.pairs_step_geometry());
    assert!(!EnergyIdentity::Explicit.pairs_step_geometry());
    assert!(!EnergyIdentity::Unknown.pairs_step_geometry());
    // Names, as counters, Debug output and CSV files show them.
    // An effect works in any dimension: its name is asked of the 2D one here.
    use viscodem::loading::Loading;
    let lname = |l: &dyn Loading| l.name();
    let names = [
        lname(&UniaxialStress::new(1.0, Transmission::Platens).unwrap()),
        lname(&StrainRate::new(1.0).unwrap()),
        lname(&Gravity::new(DVec2::Y).unwrap()),
        lname(&GroupForce::new(Group::Top, DVec2::Y).unwrap()),
    ];
    assert_eq!(
        names,
        ["uniaxial stress", "strain rate", "gravity", "group force"]
    );
    use viscodem::contact::ContactLaw;
    let cname = |l: &dyn ContactLaw| l.name();
    let laws = [
        cname(&Raw::constant(1.0).unwrap()),
        cname(&Corrected::new(1.0).unwrap()),
        cname(&Exact::new(1.0).unwrap()),
        cname(&Tangential::new(Raw::constant(1.0).unwrap(), 0.1).unwrap()),
        cname(&Local::fourier(1.0, 3.0).unwrap()),
        cname(&Local::exact(1.0, 3.0, 0.1).unwrap()),
    ];
    assert_eq!(
        laws,
        [
            "raw",
            "corrected",
            "exact",
            "tangential",
            "local",
            "local-exact"
        ]
    );
    let integrators = [
        Integrator::<D2>::name(&Explicit::fixed(1.0).unwrap()),
        Integrator::<D2>::name(&BackwardEuler::new(1.0).unwrap()),
        Integrator::<D2>::name(&InertiaFree::new(StepControl::Time(1.0)).unwrap()),
    ];
    assert_eq!(integrators, ["explicit", "backward Euler", "inertia-free"]);
    // Debug output.
    let f = InertiaFree::new(StepControl::Strain(1e-3)).unwrap();
    let d = format!("{f:?}");
    assert!(
        d.contains("InertiaFree") && d.contains("Strain") && d.contains("regularisation: 1e-9"),
        "{d}"
    );
    assert!(d.contains("DampingSolver") && d.contains("unknowns"), "{d}");
    let b = format!("{:?}", BackwardEuler::new(0.5).unwrap());
    assert!(
        b.contains("BackwardEuler") && b.contains("dt: 0.5") && b.contains("DampingSolver"),
        "{b}"
    );
    let s = small_lattice();
    let builder = Simulation::builder(s.particles.clone())
        .contacts(s.bonds.clone())
        .law(Raw::constant(1.0).unwrap());
    let bd = format!("{builder:?}");
    assert!(
        bd.contains("SimulationBuilder") && bd.contains("raw"),
        "{bd}"
    );
    let sim = builder.build().unwrap();
    let sd = format!("{sim:?}");
    assert!(
        sd.contains("Simulation") && sd.contains("particles: 36") && sd.contains("raw"),
        "{sd}"
    );
    // The periodic assembly's accessors.
    let a = periodic_lattice();
    assert_eq!(a.radii().len(), a.len());
    assert!(a.radii().iter().all(|&r| r == 0.5));
    assert!(a
        .masses()
        .iter()
        .all(|&m| (m - std::f64::consts::PI * 0.25).abs() < 1e-15));
    assert_eq!(a.fractional().len(), a.len());
    assert_eq!(a.fluctuation_velocities().len(), a.len());
    assert!(a.fluctuation_velocities().iter().all(|u| *u == DVec2::ZERO));
    assert_eq!(a.shifts().len(), a.contacts().len());
    assert!(
        a.shifts().iter().any(|k| *k != [0, 0]),
        "a periodic lattice bonds across the cell"
    );
    let m = a.cell().matrix();
    assert_eq!(Cell::from_matrix(m).unwrap(), *a.cell());
    let mut b = a.clone();
    b.clear_contacts();
    assert!(b.contacts().is_empty() && b.shifts().is_empty());
    let mut t = a.clone();
    t.translate(m * DVec2::new(0.25, 0.0)).unwrap();
    for (p, q) in t.fractional().iter().zip(a.fractional()) {
        let d = (*p - *q).x.rem_euclid(1.0);
        assert!((d - 0.25).abs() < 1e-12 && (p.y - q.y).abs() < 1e-12);
    }
}

/// The cell-list pair search finds exactly the pairs a brute-force search finds, for
/// points far from the origin and a cell size smaller than the spread.
#[test]
fn cell_grid_pairs_equal_brute_force() {
    use viscodem::grid::CellGrid;
    let mut rng = viscodem::scene::SplitMix64::new(9);
    for (offset, h) in [
        (DVec2::new(1e3, -5e2), 0.7),
        (DVec2::new(-3.0, 2.0), 0.25),
        // The lower corner near the origin: a binning that divided by it would spread
        // neighbours over far-apart cells.
        (DVec2::new(0.01, 0.02), 0.3),
    ] {
        let x: Vec<DVec2> = (0..300)
            .map(|_| offset + DVec2::new(10.0 * rng.uniform(), 4.0 * rng.uniform()))
            .collect();
        let grid = CellGrid::<D2>::build(&x, h);
        let mut found = vec![];
        grid.for_each_pair(&x, |i, j, d2| {
            if d2 <= h * h {
                found.push((i.min(j), i.max(j)));
            }
        });
        found.sort_unstable();
        let mut brute = vec![];
        for i in 0..x.len() {
            for j in i + 1..x.len() {
                if (x[i] - x[j]).length_squared() <= h * h {
                    brute.push((i, j));
                }
            }
        }
        assert!(!brute.is_empty());
        assert_eq!(found, brute, "offset {offset}, h {h}");
    }
}

/// Laws report what they are: the raw coefficient, the exact law's weight report, and
/// whether the coefficients stay constant while the contacts do.
#[test]
fn laws_report_their_state() {
    // A law works in any dimension: asked outside a simulation, it is asked as a 2D one.
    use viscodem::contact::ContactLaw;
    let law = |l: &dyn ContactLaw| (l.is_constant(), l.tangential_ratio());
    assert_eq!(Raw::constant(2.5).unwrap().eta_hat(), 2.5);
    assert!(law(&Raw::constant(1.0).unwrap()).0);
    assert!(!law(&Corrected::new(1.0).unwrap()).0);
    assert!(!law(&Exact::new(1.0).unwrap()).0);
    assert!(law(&Tangential::new(Raw::constant(1.0).unwrap(), 0.1).unwrap()).0);
    assert!(!law(&Tangential::new(Exact::new(1.0).unwrap(), 0.1).unwrap()).0);
    assert_eq!(
        law(&Tangential::new(Raw::constant(1.0).unwrap(), 0.1).unwrap()).1,
        Some(0.1)
    );
    // The exact law's report of its last evaluation.
    let s = connected_lattice();
    let p = &s.particles;
    let mut c = s.bonds.clone();
    c.update_geometry(p.positions()).unwrap();
    let law = Exact::new(1.0).unwrap();
    assert!(law.last_report().is_none(), "no evaluation yet");
    let state = viscodem::contact::AssemblyState {
        gamma: Some(1.0),
        mean_mass: 1.0,
        particles: p.len(),
        ..Default::default()
    };
    let (g, eta) = c.split_for_law(p.positions(), p.radii(), p.masses());
    law.dashpots(g, &state, eta).unwrap();
    let report = law.last_report().expect("a report after an evaluation");
    assert!(report.residual < 1e-10 && report.clipped == 0, "{report:?}");
    assert!(c.eta_hat().iter().all(|e| e.is_finite() && *e > 0.0));
}

/// The error policy of the exact weights names how far below the floor the lowest weight
/// is; the default positivity check of a contact density applies its policy.
#[test]
fn weight_and_density_errors_carry_their_values() {
    // Directions crowded near the x axis: the weights must be low there, high near y.
    let n: Vec<DVec2> = (0..40)
        .map(|k| {
            DVec2::from_angle(0.3 * ((k as f64) / 40.0 - 0.5) + if k % 4 == 0 { 1.57 } else { 0.0 })
        })
        .collect();
    let ratio_at = |mean: f64| match solve_isotropic_weights(
        &n,
        None,
        mean,
        None,
        WeightPolicy::Error { floor: 0.5 },
    ) {
        Err(Error::WeightsNotPositive { ratio, floor, .. }) => {
            assert_eq!(floor, 0.5);
            assert!(ratio < 0.5 && ratio > -100.0, "ratio {ratio}");
            ratio
        }
        other => panic!("{other:?}"),
    };
    // The ratio is relative to the mean weight: the same for any mean.
    assert!((ratio_at(1.0) - ratio_at(2.0)).abs() < 1e-12);
    // Unit kernel weights are no weights at all.
    let spread: Vec<DVec2> = (0..12)
        .map(|k| DVec2::from_angle(std::f64::consts::PI * k as f64 / 12.0 + 0.1 * (k % 3) as f64))
        .collect();
    let plain = solve_isotropic_weights(&spread, None, 1.0, None, WeightPolicy::default()).unwrap();
    let unit = solve_isotropic_weights(
        &spread,
        Some(&[1.0; 12]),
        1.0,
        None,
        WeightPolicy::default(),
    )
    .unwrap();
    for (a, b) in plain.1.iter().zip(&unit.1) {
        assert!((a - b).abs() < 1e-12);
    }
    // A density that implements only what the trait requires (isotropic level
    // Z / 2 pi = 1 whatever its value).
    struct Flat(f64);
    impl viscodem::fabric::ContactDensity<D2> for Flat {
        fn coordination(&self) -> f64 {
            2.0 * std::f64::consts::PI
        }
        fn density(&self, _n: DVec2) -> f64 {
            self.0
        }
        fn quadrature(&self) -> Vec<(DVec2, f64)> {
            vec![(DVec2::X, 2.0 * std::f64::consts::PI)]
        }
    }
    use viscodem::fabric::ContactDensity;
    assert_eq!(
        Flat(0.8)
            .density_checked(DVec2::X, PsiPolicy::Error)
            .unwrap(),
        0.8
    );
    assert!(matches!(
        Flat(-0.8).density_checked(DVec2::Y, PsiPolicy::Error),
        Err(Error::PsiNotPositive { value, .. }) if value == -0.8
    ));
    // A floor lifts it to its fraction of the isotropic level.
    let lifted = Flat(0.01)
        .density_checked(DVec2::Y, PsiPolicy::Floor(0.5))
        .unwrap();
    assert_eq!(lifted, 0.5);
    assert!(Flat(1.0).minimum_density().is_none());
}

/// The implicit solver keeps its symbolic analysis while contacts form within its
/// pattern's margin (pairs within 1.25 x touching), and a Fourier density reports its
/// harmonics' amplitudes.
#[test]
fn symbolic_analysis_survives_nearby_contacts() {
    let spec = disordered_packing(&PackingParams {
        n: 120,
        stages: 6,
        sweeps: 80,
        ..PackingParams::default()
    })
    .unwrap();
    let mut sim = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .rule(ContactRule::default())
        .law(Raw::constant(1.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Strain(2e-3)).unwrap())
        .loading(UniaxialStress::new(-1e-3, Transmission::Platens).unwrap())
        .build()
        .unwrap();
    for _ in 0..10 {
        sim.step().unwrap();
    }
    let stats = sim.solver_stats().unwrap();
    assert!(sim.counters().contacts_formed > 0, "contacts formed");
    assert_eq!(stats.symbolic, 1, "{stats:?}");
    assert_eq!(stats.numeric, 10);
    let psi = FourierPsi::new(5.0, vec![0.3, 0.0], vec![0.4, 0.1]).unwrap();
    assert_eq!(
        (
            psi.amplitude(0),
            psi.amplitude(1),
            psi.amplitude(2),
            psi.amplitude(3)
        ),
        (0.0, 0.5, 0.1, 0.0)
    );
}

/// A periodic lattice bonds its six nearest neighbours whatever the radius-to-spacing
/// ratio, and contacts formed on touch get their geometry at once.
#[test]
fn periodic_lattice_and_formed_contacts() {
    for (a, spacing) in [(0.5, 1.0), (0.4, 1.0), (0.45, 0.98)] {
        let lat = periodic_hex_lattice(6, 6, a, spacing, 1.0).unwrap();
        assert_eq!(
            lat.contacts().len(),
            3 * lat.len(),
            "a {a}, spacing {spacing}"
        );
        assert!((lat.coordination() - 6.0).abs() < 1e-12);
    }
    // Two disks inside a cell, touching through the periodic boundary in x.
    let mut asm = PeriodicAssembly::new(
        Cell::rectangle(10.0, 10.0).unwrap(),
        &[DVec2::new(0.2, 5.0), DVec2::new(9.4, 5.0)],
        vec![0.5; 2],
        vec![1.0; 2],
    )
    .unwrap();
    assert_eq!(asm.form_touching().unwrap(), 1);
    let c = asm.contacts();
    assert_eq!(asm.shifts().len(), 1);
    assert!((c.lengths()[0] - 0.8).abs() < 1e-12, "{:?}", c.lengths());
    assert!((c.normals()[0].x.abs() - 1.0).abs() < 1e-12 && c.normals()[0].y.abs() < 1e-12);
    assert_eq!(asm.form_touching().unwrap(), 0, "no duplicate");
}

/// Periodic cells: a mixed control (an imposed lateral rate, stress-free otherwise) meets
/// both its rate and its stresses; the break rule removes only the contacts stretched
/// past it.
#[test]
fn periodic_mixed_control_and_break_rule() {
    use viscodem::periodic::Macro;
    let asm = periodic_packing(&PackingParams {
        n: 60,
        seed: 4,
        stages: 6,
        sweeps: 80,
        ..PackingParams::default()
    })
    .map(|mut a| {
        a.bond_within(1.05).unwrap();
        a
    })
    .unwrap();
    let control = MacroControl {
        components: [Macro::Rate(2e-3), Macro::Stress(0.0), Macro::Stress(0.0)],
    };
    let mut sim = PeriodicSimulation::new(
        asm.clone(),
        Box::new(Exact::new(1.0).unwrap()),
        control,
        PeriodicIntegrator::InertiaFree { dt: 1.0 },
    )
    .unwrap();
    for _ in 0..3 {
        let s = sim.step().unwrap();
        assert_eq!(s.rate[0], 2e-3);
        assert!(
            s.stress[1].abs() < 1e-12 && s.stress[2].abs() < 1e-12,
            "{:?}",
            s.stress
        );
        assert!(
            s.stress[0] > 0.0 && s.rate[1] < 0.0,
            "tension along x contracts y"
        );
    }
    // Break rule: 6 % stretch (bonds span gaps up to 5 %). The first small step breaks
    // nothing; tension at 10 % per step then breaks contacts.
    let mut sim = PeriodicSimulation::new(
        asm,
        Box::new(Raw::constant(1.0).unwrap()),
        MacroControl::strain_rate([0.0, 0.1, 0.0]),
        PeriodicIntegrator::InertiaFree { dt: 1e-3 },
    )
    .unwrap()
    .with_rule(ContactRule {
        break_ratio: Some(0.06),
        form_on_touch: false,
        ..ContactRule::default()
    })
    .unwrap();
    let n0 = sim.assembly().contacts().len();
    sim.step().unwrap();
    assert_eq!(
        sim.assembly().contacts().len(),
        n0,
        "nothing stretched 6 % yet"
    );
    let mut sim = PeriodicSimulation::new(
        sim.assembly().clone(),
        Box::new(Raw::constant(1.0).unwrap()),
        MacroControl::strain_rate([0.0, 0.1, 0.0]),
        PeriodicIntegrator::InertiaFree { dt: 1.0 },
    )
    .unwrap()
    .with_rule(ContactRule {
        break_ratio: Some(0.06),
        form_on_touch: false,
        ..ContactRule::default()
    })
    .unwrap();
    sim.step().unwrap();
    sim.step().unwrap();
    let c = sim.assembly().contacts();
    assert!(c.len() < n0 && !c.is_empty(), "{} of {n0}", c.len());
}

/// Contacts form on the step that first sees two disks touch, however fast they close:
/// the Verlet candidates are rebuilt whenever a disk moved half the skin.
#[test]
fn contacts_form_when_disks_first_touch() {
    for speed in [0.02, 0.1, 0.4] {
        let p = Particles::new(
            vec![DVec2::ZERO, DVec2::new(3.0, 0.0)],
            vec![DVec2::ZERO, DVec2::new(-speed, 0.0)],
            vec![0.5; 2],
            vec![1.0; 2],
            vec![Group::Free; 2],
        )
        .unwrap();
        let mut sim = Simulation::builder(p)
            .rule(ContactRule::default())
            .law(Raw::constant(1e-3).unwrap())
            .integrator(Explicit::fixed(1.0).unwrap())
            .build()
            .unwrap();
        assert!(sim.contacts().is_empty());
        let mut formed_at = None;
        for step in 0..200 {
            let x = sim.particles().positions().to_vec();
            let touching = (x[1] - x[0]).length() <= 1.0;
            sim.step().unwrap();
            // The step forms the contacts of the positions it starts from.
            assert_eq!(
                sim.contacts().len(),
                usize::from(touching || formed_at.is_some()),
                "speed {speed}, step {step}"
            );
            if touching && formed_at.is_none() {
                formed_at = Some(step);
            }
        }
        assert!(formed_at.is_some(), "speed {speed}: never touched");
    }
}

/// The floor on `r` binds for a nearly coincident pair: its dashpot scales as
/// `1 / (f (a_i + a_j))^2` with the floor fraction `f`, for every law that applies it.
#[test]
fn r_floor_binds_on_a_nearly_coincident_pair() {
    let s = hex_lattice(8, 8, 0.3, 0.59, 1.0, 0.0, 2).unwrap();
    let p = &s.particles;
    // Move particle 20 to 1 % of the touching distance from its first neighbour.
    let c0 = (0..s.bonds.len())
        .find(|&c| s.bonds.first()[c] == 20 || s.bonds.second()[c] == 20)
        .unwrap();
    let other = if s.bonds.first()[c0] == 20 {
        s.bonds.second()[c0]
    } else {
        s.bonds.first()[c0]
    } as usize;
    let mut x = p.positions().to_vec();
    let d = (x[20] - x[other]).normalize();
    x[20] = x[other] + d * 0.006;
    let q = Particles::new(
        x,
        p.velocities().to_vec(),
        p.radii().to_vec(),
        p.masses().to_vec(),
        p.groups().to_vec(),
    )
    .unwrap();
    let coefficient = |law: Box<dyn viscodem::contact::ContactLaw>| {
        let mut sim = Simulation::builder(q.clone())
            .contacts(s.bonds.clone())
            .law_boxed(law)
            .build()
            .unwrap();
        sim.observe().unwrap(); // evaluates the law
        sim.contacts().eta_hat()[c0]
    };
    // 0.005 of the touching distance does not bind (the pair is at 1 %), 0.05 does: the
    // coefficients differ by (0.05 t / r)^2.
    let (touch, len) = (0.6, 0.006);
    let floors = [0.005, 0.05];
    type LawWithFloor = Box<dyn Fn(f64) -> Box<dyn viscodem::contact::ContactLaw>>;
    let laws: Vec<LawWithFloor> = vec![
        Box::new(|f| {
            Box::new(
                Corrected::new(1.0)
                    .unwrap()
                    .with_policy(PsiPolicy::Floor(0.2))
                    .unwrap()
                    .with_r_floor(f)
                    .unwrap(),
            )
        }),
        Box::new(|f| Box::new(Exact::new(1.0).unwrap().with_r_floor(f).unwrap())),
        Box::new(|f| Box::new(Local::fourier(1.0, 3.0).unwrap().with_r_floor(f).unwrap())),
    ];
    for law in &laws {
        let (a, b) = (coefficient(law(floors[0])), coefficient(law(floors[1])));
        let want = (0.05 * touch / len) * (0.05 * touch / len);
        assert!((a / b / want - 1.0).abs() < 1e-9, "{a} / {b} vs {want}");
    }
}

/// The ridge of the exact weights pulls them toward the mean: a very large ridge gives
/// the constant weight.
#[test]
fn exact_weight_ridge_pulls_toward_the_mean() {
    // Uniform directions plus a cluster near the x axis: uneven, positive weights.
    let n: Vec<DVec2> = (0..24)
        .map(|k| std::f64::consts::PI * k as f64 / 24.0)
        .chain((0..12).map(|k| 0.4 * (k as f64 / 12.0 - 0.5)))
        .map(DVec2::from_angle)
        .collect();
    let free =
        solve_isotropic_weights(&n, None, 2.0, None, WeightPolicy::Clip { floor: 0.01 }).unwrap();
    let stiff =
        solve_isotropic_weights(&n, None, 2.0, Some(1e9), WeightPolicy::Clip { floor: 0.01 })
            .unwrap();
    let spread = |w: &[f64]| w.iter().fold(0.0f64, |m, v| m.max((v - 2.0).abs()));
    assert!(spread(&free.1) > 0.5, "{}", spread(&free.1));
    assert!(spread(&stiff.1) < 1e-6, "{}", spread(&stiff.1));
}
