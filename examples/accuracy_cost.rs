//! What accuracy costs in time, on the paper experiment (corrected law):
//!
//! 1. `eta_meas` error against a converged inertia-free reference versus wall time for
//!    explicit (fractions of its stability bound, two stress levels), backward Euler
//!    (several `dt`) and inertia-free (several strain increments, and adaptive);
//! 2. the corrected law's isotropy error (affine tensor against eq. 7) versus cost for
//!    `psi` estimators of order 1 to 4, and the cost of the correction over the raw law;
//! 3. size convergence: the same test at N = 250 ... 16,000.
//!
//! Writes `target/accuracy/{cost,order,law_cost,size}.csv` and `target/accuracy/cost.svg`.
//! `cargo run --release --example accuracy_cost` (about 3 minutes on one core).
use std::time::Instant;
use viscodem::contact::{ContactLaw, Corrected, Raw};
use viscodem::experiment::{run_uniaxial_with, LawChoice, UniaxialCase, UniaxialRun};
use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, Integrator, StepControl};
use viscodem::loading::{Transmission, UniaxialStress};
use viscodem::output::{CsvTable, Series, SvgPlot};
use viscodem::scene::{disordered_packing, paper_specimen, PackingParams, Specimen};
use viscodem::Simulation;

const MARKS: [f64; 6] = [0.05, 0.10, 0.15, 0.20, 0.25, 0.30];

fn run(
    spec: &Specimen,
    tension: bool,
    stress: f64,
    i: Box<dyn Integrator>,
) -> viscodem::Result<(UniaxialRun, f64)> {
    let case = UniaxialCase {
        stress,
        ..UniaxialCase::paper(LawChoice::Corrected, tension)
    };
    let t = Instant::now();
    let r = run_uniaxial_with(spec, &case, i, |_, _| {})?;
    Ok((r, t.elapsed().as_secs_f64()))
}

/// "Order 0" stands for the raw law (matching eq. 9 initially); 1..4 for the corrected law
/// with a `psi` estimate of that order.
fn law_of_order(k: usize) -> viscodem::Result<Box<dyn ContactLaw>> {
    Ok(if k == 0 {
        Box::new(Raw::matching_eq9(1.0)?)
    } else {
        Box::new(Corrected::new(1.0)?.with_order(k)?)
    })
}

fn law_name(k: usize) -> &'static str {
    if k == 0 {
        "raw"
    } else {
        "corrected"
    }
}

fn error(r: &UniaxialRun, reference: &UniaxialRun) -> f64 {
    MARKS
        .iter()
        .map(|&s| (r.at(s).unwrap().eta_meas / reference.at(s).unwrap().eta_meas - 1.0).abs())
        .fold(0.0, f64::max)
}

fn main() -> viscodem::Result<()> {
    let dir = std::path::Path::new("target/accuracy");
    let spec = paper_specimen()?;

    // 1. Error versus wall time, tension.
    let (reference, t_ref) = run(
        &spec,
        true,
        1e-4,
        Box::new(InertiaFree::new(StepControl::Strain(1e-4))?),
    )?;
    eprintln!(
        "reference: inertia-free, strain step 1e-4: {} steps, {t_ref:.1} s",
        reference.steps
    );
    let mut cost = CsvTable::new(&[
        "method",
        "setting",
        "stress",
        "steps",
        "wall_s",
        "max_rel_error_eta_meas",
    ]);
    let adaptive = |tol: f64| StepControl::Adaptive {
        tol,
        initial: 1e-3,
        min: 1e-5,
        max: 0.05,
    };
    let cases: Vec<(&str, String, f64, Box<dyn Integrator>)> = vec![
        (
            "explicit",
            "0.9 of bound".into(),
            1e-4,
            Box::new(Explicit::adaptive(0.9, f64::INFINITY)?),
        ),
        (
            "explicit",
            "0.5 of bound".into(),
            1e-4,
            Box::new(Explicit::adaptive(0.5, f64::INFINITY)?),
        ),
        (
            "explicit",
            "0.25 of bound".into(),
            1e-4,
            Box::new(Explicit::adaptive(0.25, f64::INFINITY)?),
        ),
        (
            "explicit",
            "0.9 of bound".into(),
            1e-5,
            Box::new(Explicit::adaptive(0.9, f64::INFINITY)?),
        ),
        (
            "explicit",
            "0.9 of bound".into(),
            3e-6,
            Box::new(Explicit::adaptive(0.9, f64::INFINITY)?),
        ),
        (
            "backward Euler",
            "dt = 1".into(),
            1e-4,
            Box::new(BackwardEuler::new(1.0)?),
        ),
        (
            "backward Euler",
            "dt = 1e2".into(),
            1e-6,
            Box::new(BackwardEuler::new(1e2)?),
        ),
        (
            "backward Euler",
            "dt = 1e3".into(),
            1e-6,
            Box::new(BackwardEuler::new(1e3)?),
        ),
        (
            "backward Euler",
            "dt = 1e4".into(),
            1e-6,
            Box::new(BackwardEuler::new(1e4)?),
        ),
        (
            "inertia-free",
            "strain step 3e-4".into(),
            1e-4,
            Box::new(InertiaFree::new(StepControl::Strain(3e-4))?),
        ),
        (
            "inertia-free",
            "strain step 1e-3".into(),
            1e-4,
            Box::new(InertiaFree::new(StepControl::Strain(1e-3))?),
        ),
        (
            "inertia-free",
            "strain step 3e-3".into(),
            1e-4,
            Box::new(InertiaFree::new(StepControl::Strain(3e-3))?),
        ),
        (
            "inertia-free",
            "strain step 1e-2".into(),
            1e-4,
            Box::new(InertiaFree::new(StepControl::Strain(1e-2))?),
        ),
        (
            "inertia-free",
            "strain step 3e-2".into(),
            1e-4,
            Box::new(InertiaFree::new(StepControl::Strain(3e-2))?),
        ),
        (
            "inertia-free adaptive",
            "tol 1e-3".into(),
            1e-4,
            Box::new(InertiaFree::new(adaptive(1e-3))?),
        ),
        (
            "inertia-free adaptive",
            "tol 1e-2".into(),
            1e-4,
            Box::new(InertiaFree::new(adaptive(1e-2))?),
        ),
    ];
    let mut points: Vec<(&str, f64, f64)> = vec![];
    for (method, setting, stress, integ) in cases {
        let (r, wall) = run(&spec, true, stress, integ)?;
        let e = error(&r, &reference);
        eprintln!(
            "{method:22} {setting:18} stress {stress:.0e}: {:7} steps {wall:7.2} s error {e:.2e}",
            r.steps
        );
        cost.row([
            method.to_string(),
            setting,
            format!("{stress:e}"),
            r.steps.to_string(),
            format!("{wall:.3}"),
            format!("{e:.3e}"),
        ]);
        points.push((method, wall, e));
    }
    cost.write(dir.join("cost.csv"))?;
    let colors = [
        ("explicit", "#d62728"),
        ("backward Euler", "#1f77b4"),
        ("inertia-free", "#2ca02c"),
        ("inertia-free adaptive", "#9467bd"),
    ];
    let series = colors
        .iter()
        .map(|(m, c)| Series {
            label: m.to_string(),
            color: c.to_string(),
            dashed: false,
            points: points
                .iter()
                .filter(|p| p.0 == *m)
                .map(|p| (p.1, p.2.max(1e-6)))
                .collect(),
        })
        .collect();
    SvgPlot {
        title: "eta_meas error vs wall time (1056 disks, corrected, tension to 30 %)".into(),
        x_label: "wall time (s), log".into(),
        y_label: "max relative error of eta_meas, log".into(),
        series,
        log_x: true,
        log_y: true,
    }
    .write(dir.join("cost.svg"))?;

    // 2. psi order: isotropy of the affine tensor and cost per step; raw for comparison.
    let mut order = CsvTable::new(&[
        "law",
        "order",
        "mode",
        "max_rel_dev_eta_affine",
        "max_anisotropy",
        "eta_meas_30",
        "wall_s",
        "us_per_step",
    ]);
    for tension in [true, false] {
        for k in [0usize, 1, 2, 3, 4] {
            let law = law_of_order(k)?;
            let mut sim = Simulation::builder(spec.particles.clone())
                .contacts(spec.bonds.clone())
                .law_boxed(law)
                .integrator(InertiaFree::new(StepControl::Strain(1e-3))?)
                .loading(UniaxialStress::new(
                    if tension { 1e-4 } else { -1e-4 },
                    Transmission::Platens,
                )?)
                .build()?;
            let t = Instant::now();
            let (mut dev, mut aniso, mut next) = (0.0f64, 0.0f64, 0.05);
            let mut eta30 = f64::NAN;
            let mut observe_time = 0.0;
            while sim.strain().abs() < 0.30 {
                sim.step()?;
                if sim.strain().abs() >= next {
                    let to = Instant::now();
                    let o = sim.observe()?;
                    observe_time += to.elapsed().as_secs_f64();
                    dev = dev.max((o.eta_affine * 15.0 / 16.0 - 1.0).abs());
                    aniso = aniso.max(o.eta_tensor.anisotropy());
                    eta30 = o.eta_meas;
                    next += 0.05;
                }
            }
            let wall = t.elapsed().as_secs_f64() - observe_time;
            let steps = sim.counters().steps;
            let name = law_name(k);
            eprintln!("{name:9} order {k} {:11}: eta_affine dev {dev:.3e} anisotropy {aniso:.3e} eta_meas(30%) {eta30:.4} {:.1} us/step", if tension { "tension" } else { "compression" }, 1e6 * wall / steps as f64);
            order.row([
                name.to_string(),
                k.to_string(),
                (if tension { "tension" } else { "compression" }).to_string(),
                format!("{dev:.4e}"),
                format!("{aniso:.4e}"),
                format!("{eta30:.5}"),
                format!("{wall:.3}"),
                format!("{:.1}", 1e6 * wall / steps as f64),
            ]);
        }
    }
    order.write(dir.join("order.csv"))?;

    // 2b. The law's own cost: explicit steps (cheap, so the law and the psi/gamma estimate
    // show), raw vs corrected of each order, 3000 steps each, best of 3.
    let mut law_cost = CsvTable::new(&["law", "order", "us_per_explicit_step"]);
    for k in [0usize, 1, 2, 3, 4] {
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let law = law_of_order(k)?;
            let mut sim = Simulation::builder(spec.particles.clone())
                .contacts(spec.bonds.clone())
                .law_boxed(law)
                .integrator(Explicit::fixed(0.02)?)
                .loading(UniaxialStress::new(1e-4, Transmission::Platens)?)
                .build()?;
            let t = Instant::now();
            for _ in 0..3000 {
                sim.step()?;
            }
            best = best.min(t.elapsed().as_secs_f64() / 3000.0);
        }
        let name = law_name(k);
        eprintln!("{name:9} order {k}: {:.1} us per explicit step", 1e6 * best);
        law_cost.row([
            name.to_string(),
            k.to_string(),
            format!("{:.2}", 1e6 * best),
        ]);
    }
    law_cost.write(dir.join("law_cost.csv"))?;

    // 3. Size convergence.
    let mut size = CsvTable::new(&[
        "n",
        "z",
        "build_s",
        "eta_meas_10",
        "eta_meas_30",
        "eta_affine_30",
        "steps",
        "wall_s",
    ]);
    for n in [250usize, 1056, 4000, 16000] {
        let t = Instant::now();
        let s = disordered_packing(&PackingParams {
            n,
            ..PackingParams::default()
        })?;
        let build = t.elapsed().as_secs_f64();
        let z = s.report()?.z;
        let (r, wall) = run(
            &s,
            true,
            1e-4,
            Box::new(InertiaFree::new(StepControl::Strain(1e-3))?),
        )?;
        let (p10, p30) = (r.at(0.10).unwrap(), r.at(0.30).unwrap());
        eprintln!("N = {n:6}: Z {z:.3}, packing {build:.1} s, eta_meas {:.4} / {:.4}, eta_affine(30%) {:.4}, {} steps in {wall:.2} s", p10.eta_meas, p30.eta_meas, p30.eta_affine, r.steps);
        size.row([
            n.to_string(),
            format!("{z:.4}"),
            format!("{build:.2}"),
            format!("{:.5}", p10.eta_meas),
            format!("{:.5}", p30.eta_meas),
            format!("{:.5}", p30.eta_affine),
            r.steps.to_string(),
            format!("{wall:.3}"),
        ]);
    }
    size.write(dir.join("size.csv"))?;
    println!("wrote target/accuracy/cost.csv, cost.svg, order.csv, law_cost.csv, size.csv");
    Ok(())
}
