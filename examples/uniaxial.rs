//! The paper's experiment (the crate's main job): uniaxial tension and compression at
//! constant stress to 30 % strain on the 1056-disk specimen, raw vs corrected (eq. 9, the
//! paper's Fourier `psi`) vs exact isotropisation (docs/beyond.md) dashpots, then the
//! relaxed law (docs/measured-response.md). Prints a
//! table, writes `target/uniaxial/uniaxial.csv` and
//! `target/uniaxial/uniaxial.svg` (eta_meas / eta against strain, like the paper's Fig. 3),
//! plus VTU particle snapshots every 5 % strain with one `.pvd` series per case.
//!
//! `cargo run --release --example uniaxial [-- explicit | backward-euler | inertia-free]`
//!
//! `cargo run --release --example uniaxial -- 3d [n] [de] [laws] [cg:TOL]`: the same test on a
//! disordered packing of spheres (`scene::sphere_packing`, default 4,000 spheres at
//! `phi = 0.66`, loading along z), inertia-free steps of strain `de` (default `5e-3`),
//! raw / corrected / exact / relaxed (or the comma-separated `laws`; with `cg:TOL` each
//! step solved by block-Jacobi conjugate gradients to the relative residual `TOL`
//! instead of the sparse Cholesky factorisation), the runs on the
//! rayon pool, writing `target/uniaxial/uniaxial-3d.csv` (the 2D header plus a `dim`
//! column) and `uniaxial-3d.svg` (for other `n`: `uniaxial-3d-<n>.csv` / `.svg`), and for
//! the default size VTU snapshots of the spheres every 5 % strain (`3d_<law>_<mode>.pvd`).
//! In 3D
//! eq. 8 with `nu = 1/4` has uniaxial response `eta` itself and lateral ratio 1/4.
use std::time::Instant;
use viscodem::experiment::{
    run_uniaxial, run_uniaxial_with, uniaxial_csv, uniaxial_svg, IntegratorChoice, LawChoice,
    UniaxialCase, UniaxialRun,
};
use viscodem::integrate::{InertiaFree, Integrator, StepControl};
use viscodem::output::PvdSeries;
use viscodem::scene::{paper_specimen, sphere_packing, PackingParams};
use viscodem::space::D3;
use viscodem::ParticleStorage;

/// Prints the table of `eta_meas / eta`, `eta_affine / eta`, the lateral ratio and `Z` at
/// 5, 10, 20 and 30 % strain.
fn print_table(runs: &[UniaxialRun], eta: f64) {
    println!(
        "{:<10} {:<12} {:>6} {:>9} {:>10} {:>8} {:>6}",
        "law", "mode", "strain", "eta_meas", "eta_affine", "lateral", "Z"
    );
    for run in runs {
        for s in [0.05, 0.10, 0.20, 0.30] {
            if let Some(p) = run.at(s) {
                println!(
                    "{:<10} {:<12} {:>6.2} {:>9.4} {:>10.4} {:>8.3} {:>6.3}",
                    run.case.law.name(),
                    run.case.mode(),
                    p.strain,
                    p.eta_meas / eta,
                    p.eta_affine / eta,
                    p.lateral_ratio,
                    p.coordination
                );
            }
        }
    }
}

/// The progress bar of a run on stderr (indicatif: drawn in place on a terminal, nothing
/// when stderr is a log or a pipe), in per mille of the final strain.
fn progress_bar(case: &UniaxialCase) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new((case.max_strain * 1000.0).round() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:>22} strain {pos:>3}/{len} per mille {wide_bar} {elapsed}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(format!("{} {}", case.law.name(), case.mode()));
    bar
}

/// The 3D test's default strain increment per step (docs/paper-experiment-3d.md: against
/// `1e-3`, `eta_meas` moves by less than 1 %, and the run is five times shorter).
const DE_3D: f64 = 5e-3;

/// The 3D remedy of docs/measured-response.md: eq. 9 recalibrated on the interior's
/// relaxed tensor (`periodic::SphereCalibrator`) every 1 % strain.
const RELAXED_3D: LawChoice = LawChoice::Relaxed {
    layer: 1.0,
    every: 2,
};

/// The 3D test (module docs): `n` spheres, strain increment `de` per inertia-free step,
/// the `laws` given; the six runs go to the rayon pool (one core each).
fn main_3d(n: usize, de: f64, laws: &[LawChoice], cg_tol: Option<f64>) -> viscodem::Result<()> {
    use rayon::prelude::*;
    let t0 = Instant::now();
    let params = PackingParams {
        n,
        phi: 0.66,
        ..PackingParams::default()
    };
    let spec = sphere_packing(&params)?;
    let rep = spec.report()?;
    let t_gen = t0.elapsed().as_secs_f64();
    println!(
        "specimen: {} spheres, phi = {:.3}, Z = {:.3}, rattlers (< 4 bonds) = {}, top/bottom rows {}/{}, Q6 = {:.3} ({:.1} s)",
        rep.n, rep.phi, rep.z, rep.rattlers, rep.top, rep.bottom, rep.q6, t_gen
    );
    let cases: Vec<UniaxialCase> = laws
        .iter()
        .flat_map(|&law| {
            [true, false].map(|tension| UniaxialCase {
                integrator: IntegratorChoice::InertiaFree(de),
                ..UniaxialCase::paper(law, tension)
            })
        })
        .collect();
    let t1 = Instant::now();
    let runs: Vec<UniaxialRun> = cases
        .par_iter()
        .map(|case| {
            let t = Instant::now();
            // Sphere snapshots every 5 % strain (ParaView: open the .pvd).
            let mut snapshots = PvdSeries::new(
                "target/uniaxial",
                &format!("3d_{}_{}", case.law.name(), case.mode()),
            );
            let mut written = Ok(());
            // The case's own integrator, or with `cg:TOL` the same on the iterative solver.
            let integ: Box<dyn Integrator<D3>> = match cg_tol {
                None => case.integrator.build_in()?,
                Some(tol) => Box::new(
                    InertiaFree::new(StepControl::Strain(de))?
                        .with_iterative_solver(tol, 100_000)?,
                ),
            };
            let run = run_uniaxial_with(&spec, case, integ, |sim, p| {
                let k = (p.strain.abs() * 100.0).round() as i64;
                if n == 4000 && k % 5 == 0 && written.is_ok() {
                    let z = sim.contacts().coordination(sim.particles().len());
                    written = snapshots.write(p.time, sim.particles(), &z).map(|_| ());
                }
            })?;
            written?;
            eprintln!(
                "  {:>9} {:<11} {} steps in {:.2} s",
                case.law.name(),
                case.mode(),
                run.steps,
                t.elapsed().as_secs_f64()
            );
            Ok(run)
        })
        .collect::<viscodem::Result<_>>()?;
    let t_runs = t1.elapsed().as_secs_f64();
    println!(
        "\neta_meas / eta (eq. 10 along z), eta_affine / eta, lateral ratio, Z; reference eta (eq. 8, nu = 1/4: lateral 1/4)"
    );
    print_table(&runs, 1.0);
    let dir = std::path::Path::new("target/uniaxial");
    std::fs::create_dir_all(dir)?;
    // The default specimen writes the main 3D files; other sizes carry their size.
    let stem = if n == 4000 {
        "uniaxial-3d".to_string()
    } else {
        format!("uniaxial-3d-{n}")
    };
    uniaxial_csv(&runs, Some("3")).write(dir.join(format!("{stem}.csv")))?;
    uniaxial_svg(
        &runs,
        1.0,
        format!("Uniaxial test at constant stress, {n} spheres"),
        ("eta (eq. 8, affine)", 1.0),
        dir.join(format!("{stem}.svg")),
    )?;
    println!(
        "\nwrote target/uniaxial/{stem}.csv and {stem}.svg; specimen {t_gen:.1} s, runs {t_runs:.1} s ({} threads), total {:.1} s",
        rayon::current_num_threads(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

fn main() -> viscodem::Result<()> {
    if std::env::args().nth(1).as_deref() == Some("3d") {
        let arg = |k: usize| std::env::args().nth(k);
        let n = arg(2).map_or(4000, |s| s.parse().expect("number of spheres"));
        let de = arg(3).map_or(DE_3D, |s| s.parse().expect("strain increment"));
        let laws: Vec<LawChoice> = arg(4).map_or(
            vec![
                LawChoice::Raw,
                LawChoice::Corrected,
                LawChoice::Exact,
                RELAXED_3D,
            ],
            |s| {
                s.split(',')
                    .map(|l| match l {
                        "raw" => LawChoice::Raw,
                        "corrected" => LawChoice::Corrected,
                        "exact" => LawChoice::Exact,
                        "relaxed" => RELAXED_3D,
                        _ => panic!("laws: raw, corrected, exact, relaxed (comma-separated)"),
                    })
                    .collect()
            },
        );
        // `cg:TOL`: block-Jacobi conjugate gradients to the relative residual TOL instead
        // of the sparse Cholesky factorisation.
        let cg_tol =
            arg(5).and_then(|s| s.strip_prefix("cg:").map(|t| t.parse().expect("tolerance")));
        return main_3d(n, de, &laws, cg_tol);
    }
    let t0 = Instant::now();
    // `-- explicit | backward-euler | inertia-free` (default: inertia-free, the creeping
    // limit; see docs/accuracy.md for what each costs and how close they come).
    let integrator = match std::env::args().nth(1).as_deref() {
        None | Some("inertia-free") => IntegratorChoice::InertiaFree(1e-3),
        Some("explicit") => IntegratorChoice::Explicit(0.5),
        Some("backward-euler") => IntegratorChoice::BackwardEuler(1.0),
        Some(other) => {
            eprintln!("unknown integrator {other:?}: use explicit, backward-euler or inertia-free");
            std::process::exit(2);
        }
    };
    let spec = paper_specimen()?;
    let rep = spec.report()?;
    println!(
        "specimen: N = {}, phi = {:.3}, Z = {:.3}, rattlers = {}, top/bottom rows {}/{}, hexatic order {:.3}, psi: a = {:.3?}, b = {:.3?}",
        rep.n,
        rep.phi,
        rep.z,
        rep.rattlers,
        rep.top,
        rep.bottom,
        rep.hexatic,
        rep.psi.cos_coefficients(),
        rep.psi.sin_coefficients()
    );
    let mut runs: Vec<UniaxialRun> = vec![];
    for law in [
        LawChoice::Raw,
        LawChoice::Corrected,
        LawChoice::Exact,
        // The remedy of docs/measured-response.md (its rows follow the paper's three).
        LawChoice::Relaxed {
            layer: 1.0,
            every: 10,
        },
    ] {
        for tension in [true, false] {
            let case = UniaxialCase {
                integrator,
                ..UniaxialCase::paper(law, tension)
            };
            let t = Instant::now();
            let mut snapshots = PvdSeries::new(
                "target/uniaxial",
                &format!("{}_{}", law.name(), case.mode()),
            );
            let mut written = Ok(());
            let bar = progress_bar(&case);
            let run = run_uniaxial(&spec, &case, |sim, p| {
                bar.set_position((p.strain.abs() * 1000.0).round() as u64);
                // A particle snapshot every 5 % strain (ParaView: open the .pvd).
                let k = (p.strain.abs() * 100.0).round() as i64;
                if k % 5 == 0 && written.is_ok() {
                    let z = sim.contacts().coordination(sim.particles().len());
                    written = snapshots.write(p.time, sim.particles(), &z).map(|_| ());
                }
            })?;
            written?;
            bar.finish_and_clear();
            eprintln!(
                "{:>9} {:<11} {} steps in {:.2} s",
                law.name(),
                case.mode(),
                run.steps,
                t.elapsed().as_secs_f64()
            );
            runs.push(run);
        }
    }
    let eta = 1.0;
    println!(
        "\neta_meas / eta (eq. 10), eta_affine / eta, lateral ratio, Z; reference 16/15 = {:.4}",
        16.0 / 15.0
    );
    print_table(&runs, eta);
    let dir = std::path::Path::new("target/uniaxial");
    uniaxial_csv(&runs, None).write(dir.join("uniaxial.csv"))?;
    uniaxial_svg(
        &runs,
        eta,
        "Uniaxial test at constant stress, 1056 disks".into(),
        ("16/15 (affine)", 16.0 / 15.0),
        dir.join("uniaxial.svg"),
    )?;
    println!(
        "\nwrote target/uniaxial/uniaxial.csv and uniaxial.svg; total {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
