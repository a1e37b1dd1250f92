//! The paper's claims on the paper specimen (model.md sections 5 and 9), measured with the
//! same code as `cargo run --release --example uniaxial` (inertia-free integration, the
//! creeping limit). The thresholds come from the
//! measured curves in `docs/paper-experiment.md`, with margin for changes of the
//! specimen seed or the step size; each says what it protects.

use viscodem::experiment::{run_uniaxial, LawChoice, UniaxialCase, UniaxialRun};
use viscodem::scene::paper_specimen;

fn runs() -> Vec<UniaxialRun> {
    let spec = paper_specimen().unwrap();
    let mut out = vec![];
    for law in [LawChoice::Raw, LawChoice::Corrected] {
        for tension in [true, false] {
            out.push(run_uniaxial(&spec, &UniaxialCase::paper(law, tension), |_, _| {}).unwrap());
        }
    }
    out
}

fn eta(run: &UniaxialRun, s: f64) -> f64 {
    run.at(s).unwrap().eta_meas
}

fn spread(run: &UniaxialRun, lo: f64, hi: f64) -> f64 {
    let v: Vec<f64> = run
        .points
        .iter()
        .filter(|p| p.strain.abs() >= lo - 1e-9 && p.strain.abs() <= hi + 1e-9)
        .map(|p| p.eta_meas)
        .collect();
    v.iter().cloned().fold(0.0, f64::max) / v.iter().cloned().fold(f64::INFINITY, f64::min)
}

#[test]
fn paper_claims() {
    let r = runs();
    let (raw_t, raw_c, cor_t, cor_c) = (&r[0], &r[1], &r[2], &r[3]);
    let affine = 16.0 / 15.0;
    for run in &r {
        for p in &run.points {
            println!("{} {} {:.2} eta_meas {:.4} eta_affine {:.4} lateral {:.3} Z {:.3} power residual {:.1e}", run.case.law.name(), run.case.mode(), p.strain, p.eta_meas, p.eta_affine, p.lateral_ratio, p.coordination, p.power_residual);
        }
    }
    // Raw dashpots: eta_meas grows markedly in tension (measured x1.67 from 5 % to 30 %).
    assert!(eta(raw_t, 0.30) / eta(raw_t, 0.05) > 1.4);
    // ... because the affine tensor drifts (measured 1.19 -> 1.78 in tension, 1.02 -> 0.77
    // in compression).
    assert!(raw_t.at(0.30).unwrap().eta_affine > 1.5 * affine);
    assert!(raw_c.at(0.30).unwrap().eta_affine < 0.8 * affine);
    // Corrected: eta_meas nearly constant in tension over 5-30 % (measured spread 1.047).
    assert!(
        spread(cor_t, 0.05, 0.30) < 1.10,
        "tension spread {}",
        spread(cor_t, 0.05, 0.30)
    );
    // ... and in compression over 5-20 % (measured 1.039). Beyond 20 % compression it drops
    // (measured 0.87 -> 0.71 at 30 %): the weak point, reported in the docs; the bound
    // below (measured 1.27) only guards against it getting worse.
    assert!(
        spread(cor_c, 0.05, 0.20) < 1.06,
        "compression spread {}",
        spread(cor_c, 0.05, 0.20)
    );
    assert!(spread(cor_c, 0.05, 0.30) < 1.35);
    // Tension and compression agree within 18 % up to 20 % strain (measured gap 8-12 %;
    // raw: 20-45 %).
    for s in [0.05, 0.10, 0.15, 0.20] {
        let gap = (eta(cor_t, s) - eta(cor_c, s)).abs() / eta(cor_t, s);
        assert!(gap < 0.18, "gap {gap} at {s}");
    }
    // The corrected affine tensor stays within 3 % of 16/15 eta throughout (measured
    // within 1.8 %): eq. 9 with the order-2 whole-assembly psi estimate.
    for run in [cor_t, cor_c] {
        for p in &run.points {
            assert!(
                (p.eta_affine / affine - 1.0).abs() < 0.03,
                "{} at {}: {}",
                run.case.mode(),
                p.strain,
                p.eta_affine
            );
            // Non-affine relaxation: the measured value sits below the affine one.
            assert!(p.eta_meas < p.eta_affine);
        }
    }
    // Inertia-free: external power equals dissipation (plus the regularisation drag's
    // share) at every record, the observer pairing the velocities with the geometry they
    // were solved at: measured 4.2e-14 at most (it was 3e-3 when the observer paired them
    // with the positions after the step). The bound is round-off times the conditioning
    // of this well-connected specimen, with a margin of 2000.
    for run in &r {
        for p in &run.points {
            assert!(
                p.power_residual < 1e-10,
                "{} {} {}: {}",
                run.case.law.name(),
                run.case.mode(),
                p.strain,
                p.power_residual
            );
        }
    }
}
