//! One inertia-free step on the peer lattice at N = 1e4, 1e5 (and 1e6 with `-- big`):
//! assembly, symbolic analysis, numeric factorisation and solve timed separately, then
//! 5 more steps with the symbolic analysis reused.
//!
//! `cargo run --release --example perf_implicit [-- big] [reuse]`
use glam::DVec2;
use std::time::Instant;
use viscodem::contact::{ContactRule, Raw};
use viscodem::integrate::{InertiaFree, StepControl};
use viscodem::loading::GroupForce;
use viscodem::scene::peer_lattice;
use viscodem::{Group, ParticleStorage, Simulation};

fn main() -> viscodem::Result<()> {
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
