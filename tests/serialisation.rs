//! serde (feature `serde`; TOML here through the `scene` feature): parameter types round
//! trip, and deserialising runs the constructors' checks, so a file cannot hold what code
//! cannot build.
#![cfg(feature = "scene")]

use viscodem::contact::ContactRule;
use viscodem::experiment::{IntegratorChoice, LawChoice, UniaxialCase};
use viscodem::scene::PackingParams;

#[test]
fn parameters_round_trip() {
    let rule = ContactRule {
        break_ratio: Some(0.1),
        ..ContactRule::default()
    };
    let text = toml::to_string(&rule).unwrap();
    assert_eq!(toml::from_str::<ContactRule>(&text).unwrap(), rule);
    let p = PackingParams {
        n: 300,
        phi: 0.66,
        ..PackingParams::default()
    };
    assert_eq!(
        toml::from_str::<PackingParams>(&toml::to_string(&p).unwrap()).unwrap(),
        p
    );
    let case = UniaxialCase {
        law: LawChoice::Relaxed {
            layer: 1.0,
            every: 10,
        },
        integrator: IntegratorChoice::InertiaFree(5e-3),
        ..UniaxialCase::paper(LawChoice::Corrected, false)
    };
    let text = toml::to_string(&case).unwrap();
    assert_eq!(toml::from_str::<UniaxialCase>(&text).unwrap(), case);
}

#[test]
fn deserialising_validates() {
    let rule = "form_on_touch = true\nskin = -0.3\n";
    let e = toml::from_str::<ContactRule>(rule).unwrap_err().to_string();
    assert!(e.contains("neighbour skin"), "{e}");
    let rule = "form_on_touch = true\nskin = 0.3\nbreak_ratio = -1.0\n";
    assert!(toml::from_str::<ContactRule>(rule).is_err());
    let unknown = "form_on_touch = true\nskin = 0.3\nskim = 1.0\n";
    assert!(toml::from_str::<ContactRule>(unknown)
        .unwrap_err()
        .to_string()
        .contains("skim"));

    let mut p = toml::to_string(&PackingParams::default()).unwrap();
    p = p.replace("phi = 0.92", "phi = 1.5");
    let e = toml::from_str::<PackingParams>(&p).unwrap_err().to_string();
    assert!(e.contains("packing fraction"), "{e}");

    let case = toml::to_string(&UniaxialCase::paper(LawChoice::Exact, true)).unwrap();
    let bad = case.replace("stress = 0.0001", "stress = -1.0");
    assert!(bad != case);
    let e = toml::from_str::<UniaxialCase>(&bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("stress"), "{e}");
    let bad = case.replace("InertiaFree = 0.001", "Explicit = 2.0");
    assert!(bad != case, "{case}");
    assert!(toml::from_str::<UniaxialCase>(&bad).is_err());
}

/// Run records serialise (for JSON or TOML reports).
#[test]
fn records_serialise() {
    let c = viscodem::counters::Counters {
        steps: 7,
        ..Default::default()
    };
    assert!(toml::to_string(&c).unwrap().contains("steps = 7"));
    let info = viscodem::integrate::StepInfo {
        dt: 0.5,
        ..Default::default()
    };
    assert!(toml::to_string(&info).unwrap().contains("dt = 0.5"));
}

/// A value under one key (TOML documents are tables).
#[derive(serde::Serialize, serde::Deserialize)]
struct Doc<T> {
    v: T,
}

fn text<T: serde::Serialize>(v: T) -> String {
    toml::to_string(&Doc { v }).unwrap()
}

/// `T` from `text`, or the error's message.
fn parse<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, String> {
    toml::from_str::<Doc<T>>(text)
        .map(|d| d.v)
        .map_err(|e| e.to_string())
}

/// Serialised, read back and serialised again: the same text (the laws, integrators and
/// loadings keep run state and have no `PartialEq`; the text is their settings).
fn round_trips<T: serde::Serialize + serde::de::DeserializeOwned>(v: T) -> String {
    let a = text(v);
    let back: T = parse(&a).unwrap_or_else(|e| panic!("{a}: {e}"));
    assert_eq!(text(back), a);
    a
}

/// Laws, integrators with their step control, loadings, domains and cell controls round
/// trip through their settings.
#[test]
fn laws_integrators_loadings_and_domains_round_trip() {
    use glam::{DMat2, DVec2, DVec3};
    use viscodem::contact::{Corrected, Exact, Local, Raw, Tangential};
    use viscodem::fabric::{PsiPolicy, WeightPolicy};
    use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, StepControl};
    use viscodem::loading::UniaxialStress;
    use viscodem::loading::{Gravity, GroupForce, GroupVelocity, StrainRate, Transmission};
    use viscodem::periodic::{Cell, MacroControl};
    use viscodem::{Domain, Group, D2, D3};

    assert!(round_trips(Raw::constant(2.5).unwrap()).contains("constant = 2.5"));
    assert!(round_trips(Raw::matching_eq9(1.0).unwrap()).contains("matching_eq9"));
    let c = Corrected::new(2.0)
        .unwrap()
        .with_order(4)
        .unwrap()
        .with_policy(PsiPolicy::Floor(0.2))
        .unwrap();
    assert_eq!(parse::<Corrected>(&round_trips(c)).unwrap(), c);
    round_trips(
        Exact::new(1.0)
            .unwrap()
            .with_policy(WeightPolicy::Error { floor: 0.05 })
            .unwrap(),
    );
    round_trips(Tangential::new(Corrected::new(1.0).unwrap(), 0.3).unwrap());
    let l = Local::exact(1.0, 3.0, 0.1).unwrap();
    assert_eq!(parse::<Local>(&round_trips(l.clone())).unwrap(), l);
    round_trips(Explicit::adaptive(0.5, f64::INFINITY).unwrap());
    round_trips(Explicit::fixed(1e-3).unwrap());
    round_trips(
        BackwardEuler::new(2.0)
            .unwrap()
            .with_factor_reuse(1e-10)
            .unwrap(),
    );
    let i = InertiaFree::new(StepControl::Adaptive {
        tol: 1e-3,
        initial: 1e-3,
        min: 1e-5,
        max: 1e-2,
    })
    .unwrap()
    .with_displacement_bound(0.25)
    .unwrap()
    .with_iterative_solver(1e-9, 500)
    .unwrap();
    let t = round_trips(i);
    assert!(
        t.contains("[v.iterative]")
            && t.contains("budget = 500")
            && t.contains("displacement_bound = 0.25")
            && t.contains("multigrid = false"),
        "{t}"
    );
    let t = round_trips(
        InertiaFree::new(StepControl::Strain(1e-3))
            .unwrap()
            .with_multigrid_solver(1e-8, 300)
            .unwrap(),
    );
    assert!(
        t.contains("multigrid = true") && t.contains("budget = 300"),
        "{t}"
    );
    round_trips(UniaxialStress::new(-1e-4, Transmission::RowForces).unwrap());
    round_trips(StrainRate::new(1e-3).unwrap());
    round_trips(Gravity::new(DVec3::new(0.0, 0.0, -9.81)).unwrap());
    assert!(
        round_trips(GroupVelocity::new(Group::Top, DVec2::new(0.1, 0.0)).unwrap())
            .contains("group = \"top\"")
    );
    round_trips(GroupForce::new(Group::Bottom, DVec3::new(0.0, 0.0, -1.0)).unwrap());
    for d in [
        Domain::<D2>::Bounded,
        Domain::periodic_along_x(3.0).unwrap(),
        Domain::periodic(Cell::from_matrix(DMat2::from_cols_array(&[2.0, 0.0, 0.5, 3.0])).unwrap()),
    ] {
        assert_eq!(parse::<Domain<D2>>(&round_trips(d)).unwrap(), d);
    }
    let d = Domain::periodic_xy(2.0, 3.0).unwrap();
    assert_eq!(parse::<Domain<D3>>(&round_trips(d)).unwrap(), d);
    let m = MacroControl::<D3>::oedometric(-1e3);
    let t = round_trips(m);
    assert!(
        t.contains("stress = -1000.0") && t.contains("rate = 0.0"),
        "{t}"
    );
}

/// Each of those refuses what its constructor refuses, with the constructor's message.
#[test]
fn laws_integrators_loadings_and_domains_validate() {
    use viscodem::contact::{Corrected, Raw};
    use viscodem::integrate::{Explicit, InertiaFree};
    use viscodem::loading::{Gravity, GroupVelocity, UniaxialStress};
    use viscodem::periodic::{Cell, MacroControl};
    use viscodem::{Domain, D2, D3};
    let says = |r: Result<(), String>, want: &str| {
        let e = r.expect_err(want);
        assert!(e.contains(want), "{want}: {e}");
    };
    says(parse::<Raw>("[v]\nconstant = -1.0\n").map(drop), "eta_hat");
    says(
        parse::<Corrected>("[v]\neta = 1.0\norder = 99\npolicy = \"Error\"\nr_floor = 0.05\n")
            .map(drop),
        "order",
    );
    says(
        parse::<Explicit>("[v.step.Adaptive]\nfraction = 2.0\nmax = 1.0\n").map(drop),
        "fraction",
    );
    says(
        parse::<InertiaFree>(
            "[v]\ncontrol = { Time = 1.0 }\nregularisation = 1e-9\nfloppy_fraction = 0.01\ndisplacement_bound = -1.0\n",
        )
        .map(drop),
        "displacement",
    );
    says(
        parse::<UniaxialStress>("[v]\nstress = nan\ntransmission = \"platens\"\n").map(drop),
        "uniaxial stress",
    );
    says(
        parse::<Gravity<D3>>("[v]\ng = [0.0, 0.0, inf]\n").map(drop),
        "gravity",
    );
    says(
        parse::<GroupVelocity<D2>>("[v]\ngroup = \"middle\"\nvelocity = [0.0, 1.0]\n").map(drop),
        "unknown group",
    );
    says(
        parse::<Domain<D2>>("[v.periodic_x]\nwidth = 0.0\n").map(drop),
        "period",
    );
    says(
        parse::<Domain<D2>>("[v.periodic_xy]\nwidth_x = 1.0\nwidth_y = 1.0\n").map(drop),
        "periodicity along y",
    );
    says(
        parse::<Cell<D2>>("[v]\nh = [1.0, 0.0, 0.0, -1.0]\n").map(drop),
        "det(h)",
    );
    says(
        parse::<MacroControl<D2>>("[v]\ncomponents = [{ stress = 0.0 }]\n").map(drop),
        "components",
    );
    // One variant: `constant` or `matching_eq9`, not both.
    says(
        parse::<Raw>("[v]\nconstant = 1.0\nmatching_eq9 = 1.0\n").map(drop),
        "exactly 1",
    );
}

/// An observation serialises with its stress matrix and its tensor (`DIM^4` components).
#[test]
fn observation_serialises() {
    let spec = viscodem::scene::paper_specimen().unwrap();
    let mut sim = viscodem::Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .law(viscodem::contact::Corrected::new(1.0).unwrap())
        .integrator(
            viscodem::integrate::InertiaFree::new(viscodem::integrate::StepControl::Strain(1e-3))
                .unwrap(),
        )
        .loading(
            viscodem::loading::UniaxialStress::new(1e-4, viscodem::loading::Transmission::Platens)
                .unwrap(),
        )
        .build()
        .unwrap();
    sim.step().unwrap();
    let o = sim.observe().unwrap();
    let t = toml::to_string(&o).unwrap();
    assert!(t.contains(&format!("eta_meas = {}", o.eta_meas)), "{t}");
    let tensor = t.lines().find(|l| l.starts_with("eta_tensor")).unwrap();
    assert_eq!(tensor.matches(',').count(), 15, "{tensor}");
}

/// A periodic cell's step record serialises with its tensors and calibration report.
#[test]
fn periodic_step_serialises() {
    use viscodem::periodic::{Calibrator, MacroControl, PeriodicIntegrator, PeriodicSimulation};
    use viscodem::scene::periodic_packing;
    let asm = periodic_packing(&PackingParams {
        n: 100,
        phi: 0.88,
        stages: 20,
        sweeps: 100,
        ..PackingParams::default()
    })
    .unwrap();
    let mut s = PeriodicSimulation::new(
        asm,
        Box::new(viscodem::contact::Corrected::new(1.0).unwrap()),
        MacroControl::uniaxial_stress(1e-4),
        PeriodicIntegrator::InertiaFree { dt: 1.0 },
    )
    .unwrap()
    .with_calibration(Calibrator::new(1.0, 1).unwrap());
    let st = s.step().unwrap();
    assert!(st.tensors.is_some() && st.calibration.is_some());
    let t = toml::to_string(&st).unwrap();
    for key in [
        "dt = 1.0",
        "rate = [",
        "[tensors]",
        "relaxed_voigt",
        "[calibration]",
        "iterations",
    ] {
        assert!(t.contains(key), "{key}: {t}");
    }
}
