//! One inertia-free step on the peer lattice at N = 1e4, 1e5 (and 1e6 with `-- big`):
//! assembly, symbolic analysis, numeric factorisation and solve timed separately, then
//! 5 more steps with the symbolic analysis reused.
//!
//! `cargo run --release --example perf_implicit [-- big] [reuse]`
//!
//! `cargo run --release --example perf_implicit -- bandwidth [threads=T]`: this machine's
//! memory bandwidth (a STREAM-like triad `a = b + 3 c` and a dot product `b . c` over
//! arrays of 160 MB, five times the 32 MB cache of the development machine; the best of
//! eight passes on `T` threads, default 1 and 2), the floor under an iteration of conjugate
//! gradients, which streams its matrix once per product.
//!
//! `cargo run --release --example perf_implicit -- export DIR [N ...] [paper]`: writes the
//! damping system of the second inertia-free step (the first after one step of settling)
//! of each sphere packing of the 3D mode below, raw law, platens as unknowns, to
//! `DIR/spheres-N/` as Matrix Market files (`InertiaFree::with_system_export`), and with
//! `paper` that of the 2D paper specimen (strain steps of 1e-3 in tension) to
//! `DIR/paper-2d/`, for `tools/amg_anchor.py` to solve with pyamg.
//!
//! `cargo run --release --example perf_implicit -- 3d [N ...] [direct | iterative | multigrid | reuse] [fcc] [threads=T] [steps=K] [strain=S]`:
//! disordered sphere packings (`scene::sphere_packing`, `phi = 0.66`, 10 compression
//! stages of 100 sweeps) in uniaxial compression between rigid platens, inertia-free steps
//! of `5e-3` strain (`strain=S` sets it): the sparse Cholesky solver (symbolic analysis, then factorisation
//! and solve per step) and the block-Jacobi preconditioned conjugate gradients
//! (`InertiaFree::with_iterative_solver(1e-8, ..)`, warm-started) and the same preconditioned
//! by aggregation multigrid (`with_multigrid_solver`), and the factorisation reused as
//! conjugate gradients' preconditioner (`with_factor_reuse(1e-8)`), each over 10 steps after
//! a first one (2 for the factorisation from 50,000 spheres on; `steps=K` sets it), with the factor's size from its symbolic analysis; `solve` is the
//! factorisation and solve (or the iterations) per step, the rest of the step the law,
//! the geometry, the observer and the step's bookkeeping.
//!
//! `cargo run --release --example perf_implicit -- 2d [N ...] [direct | iterative | multigrid | reuse] [threads=T] [steps=K] [strain=S]`:
//! the same on disordered disk packings (`scene::disordered_packing`, `phi = 0.88`, 10
//! compression stages of 100 sweeps).
use glam::DVec2;
use std::time::Instant;
use viscodem::contact::{ContactRule, Raw};
use viscodem::integrate::{InertiaFree, StepControl};
use viscodem::loading::GroupForce;
use viscodem::scene::peer_lattice;
use viscodem::{Group, ParticleStorage, Simulation};

/// The disordered sphere packing of the 3D and export modes (`phi = 0.66`, 10
/// compression stages of 100 sweeps).
fn disordered_spheres(n: usize) -> viscodem::Result<viscodem::scene::Specimen<viscodem::D3>> {
    use viscodem::scene::{sphere_packing, PackingParams};
    sphere_packing(&PackingParams {
        n,
        phi: 0.66,
        stages: 10,
        sweeps: 100,
        ..PackingParams::default()
    })
}

/// The disordered disk packing of the 2D mode (`phi = 0.88`, above jamming as the paper
/// specimen, 10 compression stages of 100 sweeps).
fn disordered_disks(n: usize) -> viscodem::Result<viscodem::scene::Specimen> {
    use viscodem::scene::{disordered_packing, PackingParams};
    disordered_packing(&PackingParams {
        n,
        phi: 0.88,
        stages: 10,
        sweeps: 100,
        ..PackingParams::default()
    })
}

/// The 3D mode (module docs).
fn main_3d(args: &[String]) -> viscodem::Result<()> {
    let fcc = args.iter().any(|a| a == "fcc");
    packings::<viscodem::D3>(args, &|n| {
        if fcc {
            // The FCC lattice of about n spheres (12 bonds each: no floppy particle).
            let k = ((n as f64 / 4.0).cbrt().round() as usize).max(1);
            viscodem::scene::fcc_lattice(k, k, k, 0.5, 0.98, 1.0, 0.002, 12345)
        } else {
            disordered_spheres(n)
        }
    })
}

/// The 3D and 2D modes (module docs): the solvers on the packings `pack` builds.
fn packings<S: viscodem::Space>(
    args: &[String],
    pack: &dyn Fn(usize) -> viscodem::Result<viscodem::scene::Specimen<S>>,
) -> viscodem::Result<()> {
    use viscodem::experiment::LawChoice;
    use viscodem::loading::{Transmission, UniaxialStress};
    let sizes: Vec<usize> = args.iter().filter_map(|a| a.parse().ok()).collect();
    let sizes = if sizes.is_empty() {
        vec![10_000, 100_000]
    } else {
        sizes
    };
    let only = |m: &str| args.iter().any(|a| a == m);
    let threads: usize = args
        .iter()
        .find_map(|a| a.strip_prefix("threads=").and_then(|t| t.parse().ok()))
        .unwrap_or(1);
    let steps: Option<usize> = args
        .iter()
        .find_map(|a| a.strip_prefix("steps=").and_then(|t| t.parse().ok()));
    let strain: f64 = args
        .iter()
        .find_map(|a| a.strip_prefix("strain=").and_then(|t| t.parse().ok()))
        .unwrap_or(5e-3);
    // 0: Cholesky, 1: block-Jacobi CG, 2: multigrid CG, 3: Cholesky with factor reuse.
    let methods: Vec<u8> = {
        let m: Vec<u8> = [
            ("direct", 0),
            ("iterative", 1),
            ("multigrid", 2),
            ("reuse", 3),
        ]
        .iter()
        .filter(|(name, _)| only(name))
        .map(|&(_, k)| k)
        .collect();
        if m.is_empty() {
            vec![0, 1, 2]
        } else {
            m
        }
    };
    println!(
        "{:>9} {:>9} {:>10} {:>10} {:>12} {:>10} {:>10} {:>11} {:>10} {:>10} {:>10} {:>10}",
        "N",
        "unknowns",
        "nonzeros",
        "method",
        "factor nnz",
        "setup",
        "first",
        "per step",
        "solve",
        "assemble",
        "CG / step",
        "kappa"
    );
    for &n in &sizes {
        let t = Instant::now();
        let spec = pack(n)?;
        eprintln!("  N = {n}: packing in {:.1} s", t.elapsed().as_secs_f64());
        for &method in &methods {
            let iterative = method == 1 || method == 2;
            let mut integ = InertiaFree::new(StepControl::Strain(strain))?;
            integ = match method {
                1 => integ.with_iterative_solver(1e-8, 100_000)?,
                2 => integ.with_multigrid_solver(1e-8, 100_000)?,
                3 => integ.with_factor_reuse(1e-8)?,
                _ => integ,
            };
            // Ten steps after the first; a direct factorisation at 1e5 spheres takes
            // minutes, so there two.
            let steps = steps.unwrap_or(if n >= 50_000 && !iterative { 2 } else { 10 });
            let mut sim = Simulation::builder(spec.particles.clone())
                .rule(ContactRule::default())
                .contacts(spec.bonds.clone())
                .law_boxed(LawChoice::Raw.build_in(1.0)?)
                .integrator(integ)
                .loading(UniaxialStress::new(-1e-4, Transmission::Platens)?)
                .threads(threads)
                .build()?;
            let t0 = Instant::now();
            sim.step()?;
            let first = t0.elapsed().as_secs_f64();
            let s1 = sim.solver_stats().expect("implicit");
            let t1 = Instant::now();
            for _ in 0..steps {
                sim.step()?;
            }
            let per_step = t1.elapsed().as_secs_f64() / steps as f64;
            let s = sim.solver_stats().expect("implicit");
            let steps = steps as f64;
            println!(
                "{n:>9} {:>9} {:>10} {:>10} {:>12} {:>9.3}s {:>9.3}s {:>10.3}s {:>9.3}s {:>9.3}s {:>10.0} {:>10.3e}",
                s.unknowns,
                s.nonzeros,
                ["Cholesky", "CG", "AMG-CG", "reuse"][method as usize],
                s1.factor_entries,
                s1.symbolic_s,
                first,
                per_step,
                (s.solve_s + s.numeric_s - s1.solve_s - s1.numeric_s) / steps,
                (s.assemble_s - s1.assemble_s) / steps,
                (s.cg_iterations - s1.cg_iterations) as f64 / steps,
                s.cg_condition
            );
            if method == 3 {
                println!(
                    "          factor reuse: {} of {steps} solves by CG on an older factor",
                    s.reused_factor_solves - s1.reused_factor_solves
                );
            }
            if method == 2 {
                println!(
                    "          multigrid: {} levels, setup {:.3} s per step",
                    s.multigrid_levels,
                    (s.multigrid_setup_s - s1.multigrid_setup_s) / steps
                );
            }
            if iterative {
                println!(
                    "          {:.1} MB streamed per iteration (estimate)",
                    s.bytes_per_iteration as f64 / 1e6
                );
            }
        }
    }
    Ok(())
}

/// The `bandwidth` mode (module docs).
fn bandwidth(args: &[String]) {
    use rayon::prelude::*;
    const N: usize = 20_000_000;
    const PIECE: usize = 1 << 16;
    let threads: Vec<usize> = match args
        .iter()
        .find_map(|a| a.strip_prefix("threads=").and_then(|t| t.parse().ok()))
    {
        Some(t) => vec![t],
        None => vec![1, 2],
    };
    let (b, c) = (vec![1.0f64; N], vec![2.0f64; N]);
    let mut a = vec![0.0f64; N];
    for t in threads {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .expect("a thread pool");
        let (mut triad, mut read) = (0.0f64, 0.0f64);
        for _ in 0..8 {
            let t0 = Instant::now();
            pool.install(|| {
                a.par_chunks_mut(PIECE)
                    .zip(b.par_chunks(PIECE))
                    .zip(c.par_chunks(PIECE))
                    .for_each(|((a, b), c)| {
                        for ((a, b), c) in a.iter_mut().zip(b).zip(c) {
                            *a = b + 3.0 * c;
                        }
                    })
            });
            triad = triad.max(24.0 * N as f64 / t0.elapsed().as_secs_f64() / 1e9);
            let t0 = Instant::now();
            let dot: f64 = pool.install(|| {
                b.par_chunks(PIECE)
                    .zip(c.par_chunks(PIECE))
                    .map(|(b, c)| b.iter().zip(c).map(|(x, y)| x * y).sum::<f64>())
                    .sum()
            });
            read = read.max(16.0 * N as f64 / t0.elapsed().as_secs_f64() / 1e9);
            assert_eq!(dot, 2.0 * N as f64);
        }
        assert!(a.iter().all(|&v| v == 7.0));
        println!("threads {t}: triad {triad:.1} GB/s, dot product (read only) {read:.1} GB/s");
    }
}

/// Two inertia-free steps of `spec` in uniaxial stress `stress` between platens, strain
/// steps `de`, raw law, the second step's system written to `dir/name`.
fn export_one<S: viscodem::Space>(
    dir: &std::path::Path,
    spec: viscodem::scene::Specimen<S>,
    name: &str,
    stress: f64,
    de: f64,
) -> viscodem::Result<()> {
    use viscodem::experiment::LawChoice;
    use viscodem::loading::{Transmission, UniaxialStress};
    let t = Instant::now();
    let integ = InertiaFree::new(StepControl::Strain(de))?.with_system_export(dir.join(name), 2)?;
    let mut sim = Simulation::builder(spec.particles)
        .rule(ContactRule::default())
        .contacts(spec.bonds)
        .law_boxed(LawChoice::Raw.build_in(1.0)?)
        .integrator(integ)
        .loading(UniaxialStress::new(stress, Transmission::Platens)?)
        .build()?;
    sim.step()?;
    sim.step()?;
    let s = sim.solver_stats().expect("implicit");
    println!(
        "{name}: {} unknowns, {} stored entries, written in {:.1} s",
        s.unknowns,
        s.nonzeros,
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The export mode (module docs).
fn export(args: &[String]) -> viscodem::Result<()> {
    let dir = std::path::PathBuf::from(args.first().map_or("target/anchor", String::as_str));
    if args.iter().any(|a| a == "paper") {
        export_one(
            &dir,
            viscodem::scene::paper_specimen()?,
            "paper-2d",
            1e-4,
            1e-3,
        )?;
    }
    for n in args.iter().skip(1).filter_map(|a| a.parse().ok()) {
        let spec = disordered_spheres(n)?;
        export_one(&dir, spec, &format!("spheres-{n}"), -1e-4, 5e-3)?;
    }
    Ok(())
}

fn main() -> viscodem::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("export") {
        return export(&args[1..]);
    }
    if args.first().map(String::as_str) == Some("3d") {
        return main_3d(&args[1..]);
    }
    if args.first().map(String::as_str) == Some("2d") {
        return packings::<viscodem::D2>(&args[1..], &disordered_disks);
    }
    if args.first().map(String::as_str) == Some("bandwidth") {
        bandwidth(&args[1..]);
        return Ok(());
    }
    let big = std::env::args().any(|a| a == "big");
    // `reuse`: conjugate gradients preconditioned by the last factor between refactorisations.
    let reuse = std::env::args().any(|a| a == "reuse");
    let sizes: &[usize] = if big {
        &[10_000, 99_856, 1_000_000]
    } else {
        &[10_000, 99_856]
    };
    println!(
        "{:>9} {:>9} {:>10} {:>10} {:>11} {:>11} {:>10} {:>10} {:>12}",
        "N",
        "unknowns",
        "factor nnz",
        "assemble",
        "symbolic",
        "numeric",
        "solve",
        "step",
        "reused step"
    );
    for &n in sizes {
        let spec = peer_lattice(n)?;
        let n = spec.particles.len();
        let mut sim = Simulation::builder(spec.particles)
            .contacts(spec.bonds)
            .rule(ContactRule::bonded())
            .law(Raw::constant(1.0)?)
            .integrator(if reuse {
                InertiaFree::new(StepControl::Time(1.0))?
                    .with_factor_reuse(1e-10)?
                    .with_floppy_tolerance(1.0)?
            } else {
                // The lattice's loaded rows drive a mechanism: timing only.
                InertiaFree::new(StepControl::Time(1.0))?.with_floppy_tolerance(1.0)?
            })
            .loading(GroupForce::new(Group::Top, DVec2::new(0.0, 5e-7))?)
            .loading(GroupForce::new(Group::Bottom, DVec2::new(0.0, -5e-7))?)
            .build()?;
        let t = Instant::now();
        sim.step()?;
        let first = t.elapsed().as_secs_f64();
        let s = sim.solver_stats().expect("implicit");
        let t = Instant::now();
        for _ in 0..5 {
            sim.step()?;
        }
        let reused = t.elapsed().as_secs_f64() / 5.0;
        let s2 = sim.solver_stats().expect("implicit");
        assert_eq!(s2.symbolic, 1, "symbolic analysis reused");
        if reuse {
            eprintln!(
                "  N = {n}: {} of 5 steps by preconditioned CG, {:.1} iterations each",
                s2.reused_factor_solves,
                s2.cg_iterations as f64 / s2.reused_factor_solves.max(1) as f64
            );
        }
        println!(
            "{n:>9} {:>9} {:>10} {:>9.4}s {:>10.4}s {:>10.4}s {:>9.4}s {:>9.4}s {:>11.4}s",
            s.unknowns,
            s.factor_entries,
            s.assemble_s,
            s.symbolic_s,
            s.numeric_s,
            s.solve_s,
            first,
            reused
        );
    }
    Ok(())
}
