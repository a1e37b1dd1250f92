//! `viscodem`: run and check TOML scene files (docs/scene-format.md), describe particle
//! data (CSV, LAMMPS data).
//!
//! - `viscodem run scene.toml [--quiet] [--json]`: runs the scene, progress on stderr
//!   (strain or time reached, steps per second, time left; only on a terminal), writes the
//!   outputs the scene names, then a summary (one JSON object with `--json`).
//! - `viscodem resume checkpoint [--quiet] [--json]`: continues a single run from the
//!   checkpoint its scene wrote (`output.checkpoint`, every `output.checkpoint_every` steps
//!   and on SIGINT / SIGTERM), bit-identically, its CSV holding the rows of before and after.
//! - `viscodem check scene.toml [--json]`: validates the scene and prints what it will
//!   compute and the effects it declares; an invalid scene exits with status 2 and an
//!   error naming the key and its line.
//! - `viscodem registry`: every law, integrator and loading with its parameters (Markdown).
//! - `viscodem describe particles.csv|particles.data [--dim 2|3] [--density RHO]`: `N`,
//!   `phi`, `Z`, rattlers and the fabric of particle data.
//!
//! Install: `cargo install --path cli`.

use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;
use viscodem::import::{read_csv_file, read_lammps_data_file, CsvOptions, LammpsMass};
use viscodem::scenefile::{Progress, SceneFile, SceneOutcome};
use viscodem::{D2, D3};

#[derive(Parser)]
#[command(
    name = "viscodem",
    version,
    about = "Viscous particle assemblies (snow): run and check scene files, describe particle data"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene file and write its outputs.
    Run {
        /// The scene (TOML).
        scene: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// The summary as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Continue a single run from the checkpoint its scene wrote (`output.checkpoint`).
    Resume {
        /// The checkpoint.
        checkpoint: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// The summary as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Validate a scene and print what it will compute.
    Check {
        /// The scene (TOML).
        scene: PathBuf,
        /// The description as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Print the registry of laws, integrators and loadings (names, parameters with their
    /// units, ranges and defaults) as Markdown.
    Registry,
    /// Describe particle data: N, phi, Z, rattlers, fabric.
    Describe {
        /// A CSV file (x, y[, z], r[, group]) or a LAMMPS data file (.data, .lammps).
        particles: PathBuf,
        /// Dimension of the data (2: disks, 3: spheres). A CSV with a header may leave it
        /// out (a `z` column means 3, none 2); a CSV without one must give it (it is never
        /// guessed); a LAMMPS file defaults to 3.
        #[arg(long)]
        dim: Option<u8>,
        /// Material density of a CSV file's particles (kg/m^3).
        #[arg(long, default_value_t = 917.0)]
        density: f64,
        /// The description as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

/// A JSON string literal.
fn json_str(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// Set by SIGINT / SIGTERM: the run writes its checkpoint and stops.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

fn bar(quiet: bool) -> indicatif::ProgressBar {
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(1000)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} {wide_bar} {percent:>3} % of the stop condition, {per_sec}, {eta} left",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// A progress callback that draws on `bar`.
fn draw(bar: &indicatif::ProgressBar) -> impl FnMut(Progress) + '_ {
    let mut current = usize::MAX;
    move |p: Progress| {
        if p.run.0 != current {
            current = p.run.0;
            bar.reset();
            bar.set_message(format!("run {}/{}", p.run.0 + 1, p.run.1));
        }
        bar.set_position((p.done * 1000.0).round() as u64);
    }
}

fn run(scene: PathBuf, quiet: bool, json: bool) -> viscodem::Result<()> {
    let s = SceneFile::read(&scene)?;
    let base = scene.parent().map(PathBuf::from).unwrap_or_default();
    let bar = bar(quiet);
    let t = Instant::now();
    let outcome = s.run_controlled(&base, draw(&bar), Some(&INTERRUPTED))?;
    bar.finish_and_clear();
    summary(&scene, &s, &outcome, t.elapsed().as_secs_f64(), json);
    Ok(())
}

fn resume(checkpoint: PathBuf, quiet: bool, json: bool) -> viscodem::Result<()> {
    let bar = bar(quiet);
    let t = Instant::now();
    let (s, outcome) = SceneFile::resume(&checkpoint, draw(&bar), Some(&INTERRUPTED))?;
    bar.finish_and_clear();
    summary(&checkpoint, &s, &outcome, t.elapsed().as_secs_f64(), json);
    Ok(())
}

fn summary(from: &std::path::Path, s: &SceneFile, outcome: &SceneOutcome, wall: f64, json: bool) {
    let scene = from;
    let csv = s.output.csv.clone().unwrap_or_default();
    if json {
        println!(
            "{{\"scene\": {}, \"hash\": \"{:016x}\", \"runs\": {}, \"steps\": {}, \"interrupted\": {}, \"wall_s\": {wall:.3}, \"csv\": {}}}",
            json_str(&scene.display().to_string()),
            s.hash(),
            outcome.runs,
            outcome.steps,
            outcome.interrupted,
            json_str(&csv)
        );
    } else {
        println!(
            "{}: {} run(s), {} steps in {wall:.1} s{}{}",
            scene.display(),
            outcome.runs,
            outcome.steps,
            if csv.is_empty() {
                String::new()
            } else {
                format!("; wrote {csv}")
            },
            match (&s.output.checkpoint, outcome.interrupted) {
                (Some(c), true) => format!("; interrupted: checkpoint {c} (viscodem resume {c})"),
                (None, true) => "; interrupted (the scene names no checkpoint)".to_string(),
                _ => String::new(),
            }
        );
    }
}

fn check(scene: PathBuf, json: bool) -> viscodem::Result<()> {
    let s = SceneFile::read(&scene)?;
    let lines = s.describe();
    if json {
        let items: Vec<String> = lines.iter().map(|l| json_str(l)).collect();
        println!(
            "{{\"scene\": {}, \"valid\": true, \"describe\": [{}]}}",
            json_str(&scene.display().to_string()),
            items.join(", ")
        );
    } else {
        println!("{}: valid", scene.display());
        for l in lines {
            println!("  {l}");
        }
    }
    Ok(())
}

/// The dimension of a particle file: `--dim` when given; else 3 for a LAMMPS file, and
/// for a CSV what its header says (a `z` column: 3, none: 2).
///
/// Errors: [`viscodem::Error::Argument`] at `--dim` for a CSV without a header, and an I/O
/// error naming the path.
fn dimension_of(path: &Path, dim: Option<u8>, lammps: bool) -> viscodem::Result<u8> {
    if let Some(d) = dim {
        return Ok(d);
    }
    if lammps {
        return Ok(3);
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| viscodem::Error::Io(format!("{}: {e}", path.display())))?;
    let first = text
        .lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .find(|l| !l.is_empty())
        .unwrap_or("");
    let tokens: Vec<String> = first
        .split(|c: char| c == ',' || c == ';' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .map(|t| t.to_ascii_lowercase())
        .collect();
    if tokens.iter().all(|t| t.parse::<f64>().is_ok()) {
        return Err(viscodem::Error::Argument {
            key: "--dim".into(),
            message: format!(
                "missing: {} has no header naming its columns; give --dim 2 or --dim 3",
                path.display()
            ),
        });
    }
    Ok(if tokens.iter().any(|t| t == "z") {
        3
    } else {
        2
    })
}

fn describe(path: PathBuf, dim: Option<u8>, density: f64, json: bool) -> viscodem::Result<()> {
    let lammps = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e == "data" || e == "lammps");
    let dim = dimension_of(&path, dim, lammps)?;
    let (n, phi, z, rattlers, fabric) = match dim {
        2 => {
            let d = if lammps {
                read_lammps_data_file::<D2>(&path, LammpsMass::FromDensity)?
            } else {
                read_csv_file::<D2>(&path, CsvOptions { density })?
            };
            let r = d.specimen()?.report()?;
            let c = r.psi.cos_coefficients();
            let s = r.psi.sin_coefficients();
            (
                r.n,
                r.phi,
                r.z,
                r.rattlers,
                format!(
                    "psi Fourier cos {c:.4?} sin {s:.4?}, hexatic order {:.4}",
                    r.hexatic
                ),
            )
        }
        3 => {
            let d = if lammps {
                read_lammps_data_file::<D3>(&path, LammpsMass::FromDensity)?
            } else {
                read_csv_file::<D3>(&path, CsvOptions { density })?
            };
            let r = d.specimen()?.report()?;
            (
                r.n,
                r.phi,
                r.z,
                r.rattlers,
                format!("psi harmonics {:.4?}, Q6 {:.4}", r.psi.coefficients(), r.q6),
            )
        }
        other => {
            return Err(viscodem::Error::OutOfRange {
                what: "dimension",
                value: other as f64,
                range: "2 or 3",
            })
        }
    };
    if json {
        println!(
            "{{\"file\": {}, \"n\": {n}, \"phi\": {phi}, \"z\": {z}, \"rattlers\": {rattlers}, \"fabric\": {}}}",
            json_str(&path.display().to_string()),
            json_str(&fabric)
        );
    } else {
        println!(
            "{}: N = {n}, phi = {phi:.4} (envelope box), Z = {z:.3}, rattlers = {rattlers}, {fabric}",
            path.display()
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // SIGINT / SIGTERM: the run in progress writes its checkpoint, then stops.
    let _ = ctrlc::set_handler(|| INTERRUPTED.store(true, Ordering::SeqCst));
    let result = match cli.command {
        Command::Run { scene, quiet, json } => run(scene, quiet, json),
        Command::Resume {
            checkpoint,
            quiet,
            json,
        } => resume(checkpoint, quiet, json),
        Command::Check { scene, json } => check(scene, json),
        Command::Registry => {
            print!("{}", viscodem::registry::markdown());
            Ok(())
        }
        Command::Describe {
            particles,
            dim,
            density,
            json,
        } => describe(particles, dim, density, json),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("viscodem: {e}");
            ExitCode::from(2)
        }
    }
}
