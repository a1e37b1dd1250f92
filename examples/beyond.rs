//! Beyond the paper: measures every table of `docs/beyond.md` and rewrites that file.
//!
//! `cargo run --release --example beyond [-- quick]` (`quick`: skips the 4000-disk size
//! row and the slow calibration interval; does not write the document).
use std::fmt::Write as _;
use std::time::Instant;
use viscodem::contact::{ContactRule, Exact, Tangential};
use viscodem::experiment::{run_uniaxial, LawChoice, UniaxialCase, UniaxialRun};
use viscodem::periodic::{Calibrator, MacroControl, PeriodicIntegrator, PeriodicSimulation};
use viscodem::scene::periodic_packing;
use viscodem::scene::{disordered_packing, paper_specimen, PackingParams, Specimen};

const AFFINE: f64 = 16.0 / 15.0;

struct LawRow {
    name: String,
    mean_t: f64,
    mean_c: f64,
    max_dev: f64,
    spread_t: f64,
    spread_c: f64,
    eta30_t: f64,
    eta30_c: f64,
    ms_per_step: f64,
}

fn window(run: &UniaxialRun) -> Vec<f64> {
    run.points
        .iter()
        .filter(|p| p.strain.abs() >= 0.05 - 1e-9)
        .map(|p| p.eta_meas)
        .collect()
}

fn law_row(spec: &Specimen, law: LawChoice, label: &str) -> viscodem::Result<LawRow> {
    let mut means = [0.0; 2];
    let mut spreads = [0.0; 2];
    let mut at30 = [0.0; 2];
    let mut max_dev: f64 = 0.0;
    let (mut secs, mut steps) = (0.0, 0u64);
    for (k, tension) in [true, false].into_iter().enumerate() {
        let t = Instant::now();
        let run = run_uniaxial(spec, &UniaxialCase::paper(law, tension), |_, _| {})?;
        secs += t.elapsed().as_secs_f64();
        steps += run.steps;
        let w = window(&run);
        means[k] = w.iter().sum::<f64>() / w.len() as f64;
        let (lo, hi) = w
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        spreads[k] = hi / lo - 1.0;
        at30[k] = run.at(0.30).map_or(f64::NAN, |p| p.eta_meas);
        for v in w {
            max_dev = max_dev.max((v / AFFINE - 1.0).abs());
        }
    }
    Ok(LawRow {
        name: label.to_string(),
        mean_t: means[0],
        mean_c: means[1],
        max_dev,
        spread_t: spreads[0],
        spread_c: spreads[1],
        eta30_t: at30[0],
        eta30_c: at30[1],
        ms_per_step: 1e3 * secs / steps as f64,
    })
}

fn law_table(rows: &[LawRow], out: &mut String) {
    writeln!(out, "| law | mean eta_meas tension | mean eta_meas compression | gap t/c - 1 | max abs(eta_meas / (16/15) - 1) | spread tension | spread compression | eta_meas(30 %) t / c | ms per step |").unwrap();
    writeln!(out, "|---|---|---|---|---|---|---|---|---|").unwrap();
    for r in rows {
        writeln!(
            out,
            "| {} | {:.4} | {:.4} | {:+.3} | {:.3} | {:.3} | {:.3} | {:.3} / {:.3} | {:.2} |",
            r.name,
            r.mean_t,
            r.mean_c,
            r.mean_t / r.mean_c - 1.0,
            r.max_dev,
            r.spread_t,
            r.spread_c,
            r.eta30_t,
            r.eta30_c,
            r.ms_per_step
        )
        .unwrap();
    }
}

fn laws() -> Vec<(LawChoice, String)> {
    let mut v = vec![
        (
            LawChoice::Raw,
            "raw (constant, matching eq. 9 at start)".to_string(),
        ),
        (
            LawChoice::Corrected,
            "Fourier 1/psi (eq. 9, global)".to_string(),
        ),
        (LawChoice::Exact, "exact global (5x5 weights)".to_string()),
    ];
    for r in [3.0, 5.0, 8.0] {
        v.push((
            LawChoice::Local {
                radius: r,
                exact: false,
            },
            format!("local Fourier, R = {r}"),
        ));
    }
    v.push((
        LawChoice::Local {
            radius: 5.0,
            exact: true,
        },
        "local exact, R = 5, ridge 0.1".to_string(),
    ));
    v
}

struct CalRow {
    label: String,
    every: usize,
    max_dev: f64,
    lateral: (f64, f64),
    beta: (f64, f64),
    steps: u64,
    secs: f64,
}

fn calibrated_run(
    asm: &viscodem::periodic::PeriodicAssembly,
    tension: bool,
    tangential: bool,
    every: Option<usize>,
) -> viscodem::Result<CalRow> {
    let s = if tension { 1e-4 } else { -1e-4 };
    let law: Box<dyn viscodem::contact::ContactLaw> = Box::new(Exact::new(1.0)?);
    let mut sim = PeriodicSimulation::new(
        asm.clone(),
        law,
        MacroControl::uniaxial_stress(s),
        PeriodicIntegrator::InertiaFreeStrain { increment: 1e-3 },
    )?
    .with_rule(ContactRule::default())?;
    if let Some(k) = every {
        let mut cal = Calibrator::new(1.0, k)?;
        if tangential {
            cal = cal.with_tangential(0.0)?;
        }
        sim = sim.with_calibration(cal);
    }
    let t = Instant::now();
    let mut max_dev: f64 = 0.0;
    let (mut lat_lo, mut lat_hi) = (f64::INFINITY, 0.0f64);
    let (mut b_lo, mut b_hi) = (f64::INFINITY, 0.0f64);
    while sim.strain_yy().abs() < 0.30 {
        let st = sim.step()?;
        max_dev = max_dev.max((st.eta_meas() / AFFINE - 1.0).abs());
        lat_lo = lat_lo.min(st.lateral_ratio());
        lat_hi = lat_hi.max(st.lateral_ratio());
        b_lo = b_lo.min(sim.beta());
        b_hi = b_hi.max(sim.beta());
    }
    Ok(CalRow {
        label: format!(
            "{} {}",
            if tension { "tension" } else { "compression" },
            match (every, tangential) {
                (None, _) => "exact law, not calibrated",
                (Some(_), false) => "calibrated, normal dashpots",
                (Some(_), true) => "calibrated, + tangential (beta calibrated)",
            }
        ),
        every: every.unwrap_or(0),
        max_dev,
        lateral: (lat_lo, lat_hi),
        beta: (b_lo, b_hi),
        steps: sim.steps(),
        secs: t.elapsed().as_secs_f64(),
    })
}

fn main() -> viscodem::Result<()> {
    let quick = std::env::args().nth(1).as_deref() == Some("quick");
    let t0 = Instant::now();
    let mut doc = String::new();
    let spec = paper_specimen()?;
    let rep = spec.report()?;

    // 1. The paper experiment per law.
    let mut rows = vec![];
    for (law, label) in laws() {
        let r = law_row(&spec, law, &label)?;
        println!(
            "{label}: tension {:.4} compression {:.4} max dev {:.3} ({:.2} ms/step)",
            r.mean_t, r.mean_c, r.max_dev, r.ms_per_step
        );
        rows.push(r);
    }
    let mut paper = String::new();
    law_table(&rows, &mut paper);

    // 2. Periodic cells: relaxed / affine against Z.
    let mut cells = String::new();
    writeln!(cells, "| phi | Z | rattlers | bulk relaxed/affine | shear relaxed/affine | uniaxial relaxed/affine | relaxed lateral ratio | relaxed anisotropy | homogenisation ms |").unwrap();
    writeln!(cells, "|---|---|---|---|---|---|---|---|---|").unwrap();
    let mut cell092 = None;
    for phi in [0.87, 0.88, 0.89, 0.90, 0.91, 0.92] {
        let asm = periodic_packing(&PackingParams {
            phi,
            ..PackingParams::default()
        })?;
        let z = asm.coordination();
        let rattlers = asm
            .contacts()
            .coordination(asm.len())
            .iter()
            .filter(|&&c| c == 0)
            .count();
        let mut sim = PeriodicSimulation::new(
            asm.clone(),
            Box::new(Exact::new(1.0)?),
            MacroControl::uniaxial_stress(1e-4),
            PeriodicIntegrator::InertiaFreeStrain { increment: 1e-3 },
        )?;
        let t = Instant::now();
        let h = sim.homogenise()?;
        let ms = 1e3 * t.elapsed().as_secs_f64();
        let (a, r) = (h.affine_moduli()?, h.relaxed_moduli()?);
        println!(
            "phi {phi}: Z {z:.3} uniaxial relaxed/affine {:.3}",
            r.uniaxial / a.uniaxial
        );
        writeln!(
            cells,
            "| {phi:.2} | {z:.3} | {rattlers} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {ms:.1} |",
            r.bulk / a.bulk,
            r.shear / a.shear,
            r.uniaxial / a.uniaxial,
            r.lateral_ratio,
            r.anisotropy
        )
        .unwrap();
        if phi == 0.92 {
            cell092 = Some(asm);
        }
    }
    let asm = cell092.expect("phi 0.92 cell");

    // 3. Calibrated periodic runs to 30 %.
    let mut cal = String::new();
    writeln!(cal, "| run | recalibrate every (steps) | max abs(eta_meas / (16/15) - 1) | relaxed lateral ratio (min - max) | beta (min - max) | steps | wall s |").unwrap();
    writeln!(cal, "|---|---|---|---|---|---|---|").unwrap();
    let mut configs: Vec<(bool, Option<usize>)> = vec![
        (false, None),
        (false, Some(1)),
        (true, Some(1)),
        (false, Some(10)),
        (true, Some(10)),
    ];
    if quick {
        configs.retain(|c| c.1 != Some(1));
    }
    for tension in [true, false] {
        for &(tangential, every) in &configs {
            let r = calibrated_run(&asm, tension, tangential, every)?;
            println!(
                "{} every {}: max dev {:.2e}, lateral {:.3}-{:.3}, {:.1} s",
                r.label, r.every, r.max_dev, r.lateral.0, r.lateral.1, r.secs
            );
            writeln!(
                cal,
                "| {} | {} | {:.2e} | {:.3} - {:.3} | {} | {} | {:.1} |",
                r.label,
                if r.every == 0 {
                    "-".to_string()
                } else {
                    r.every.to_string()
                },
                r.max_dev,
                r.lateral.0,
                r.lateral.1,
                if tangential {
                    format!("{:.3} - {:.3}", r.beta.0, r.beta.1)
                } else {
                    "0".into()
                },
                r.steps,
                r.secs
            )
            .unwrap();
        }
    }
    // The tangential law with a fixed beta, uncalibrated: affine and relaxed response.
    let mut tang = String::new();
    writeln!(tang, "| beta | affine uniaxial | affine lateral ratio | relaxed uniaxial | relaxed lateral ratio |").unwrap();
    writeln!(tang, "|---|---|---|---|---|").unwrap();
    for beta in [0.0, 0.1, 0.2, 0.5] {
        let mut sim = PeriodicSimulation::new(
            asm.clone(),
            Box::new(Tangential::new(Exact::new(1.0)?, beta)?),
            MacroControl::uniaxial_stress(1e-4),
            PeriodicIntegrator::InertiaFreeStrain { increment: 1e-3 },
        )?;
        let h = sim.homogenise()?;
        let (a, r) = (h.affine_moduli()?, h.relaxed_moduli()?);
        writeln!(
            tang,
            "| {beta} | {:.4} | {:.4} | {:.4} | {:.4} |",
            a.uniaxial, a.lateral_ratio, r.uniaxial, r.lateral_ratio
        )
        .unwrap();
    }

    // 4. Size study.
    let mut size = String::new();
    writeln!(size, "| N | law | mean eta_meas tension | mean eta_meas compression | eta_meas(30 %) tension / compression | ms per step |").unwrap();
    writeln!(size, "|---|---|---|---|---|---|").unwrap();
    let sizes: &[usize] = if quick {
        &[250, 1056]
    } else {
        &[250, 1056, 4000]
    };
    for &n in sizes {
        let sp = if n == 1056 {
            spec.clone()
        } else {
            disordered_packing(&PackingParams {
                n,
                ..PackingParams::default()
            })?
        };
        for (law, label) in [
            (LawChoice::Corrected, "Fourier 1/psi"),
            (LawChoice::Exact, "exact global"),
            (
                LawChoice::Local {
                    radius: 5.0,
                    exact: false,
                },
                "local Fourier, R = 5",
            ),
        ] {
            let r = law_row(&sp, law, label)?;
            println!("N {n} {label}: {:.4} / {:.4}", r.mean_t, r.mean_c);
            writeln!(
                size,
                "| {n} | {label} | {:.4} | {:.4} | {:.3} / {:.3} | {:.2} |",
                r.mean_t, r.mean_c, r.eta30_t, r.eta30_c, r.ms_per_step
            )
            .unwrap();
        }
    }
    let total = t0.elapsed().as_secs_f64();
    println!("total {total:.0} s");
    if quick {
        return Ok(());
    }
    let template = include_str!("../docs/beyond.template.md");
    doc.push_str(
        &template
            .replace(
                "{{SPECIMEN}}",
                &format!(
                    "N = {}, phi = {:.3}, Z = {:.3}, {} rattlers",
                    rep.n, rep.phi, rep.z, rep.rattlers
                ),
            )
            .replace("{{PAPER}}", &paper)
            .replace("{{CELLS}}", &cells)
            .replace("{{CALIBRATED}}", &cal)
            .replace("{{TANGENTIAL}}", &tang)
            .replace("{{SIZE}}", &size)
            .replace("{{TOTAL}}", &format!("{total:.0}")),
    );
    std::fs::write("docs/beyond.md", doc)?;
    println!("wrote docs/beyond.md");
    Ok(())
}
