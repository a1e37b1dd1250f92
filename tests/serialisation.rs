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
