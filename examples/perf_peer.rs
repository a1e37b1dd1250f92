//! The peer benchmark scene (LAMMPS/LIGGGHTS/Yade comparison): hexagonal lattice of disks,
//! `a = 0.5`, `m = 1`, spacing 0.98, jitter 0.002 (seed 12345), `eta_hat = 1`, `dt = 0.01`,
//! `5e-7` per disk up on the top row and down on the bottom row, raw law, persistent
//! contacts, explicit integration.
//!
//! `cargo run --release --example perf_peer -- N STEPS THREADS`
//! (N one of 1056, 10000, 99856, 1000000). The last line is
//! `particle_steps_per_s=<N * STEPS / loop seconds>`, set-up excluded, as the peers count.
//!
//! `cargo run --release --example perf_peer -- 3d N STEPS THREADS`: the 3D peer scene
//! (`scene::peer_fcc`: an FCC lattice of spheres, N = 108000 or 1000188, the same dashpot,
//! `dt` and loads along z; `gen_fcc.py` and `in.lammps3d` of the peers), the same last line.
use glam::{DVec2, DVec3};
use std::time::Instant;
use viscodem::contact::{ContactRule, Raw};
use viscodem::integrate::Explicit;
use viscodem::loading::GroupForce;
use viscodem::scene::{peer_fcc, peer_lattice, Specimen};
use viscodem::{Group, ParticleStorage, Simulation, Space};

/// Steps the peer scene (raw dashpots `eta_hat = 1`, persistent contacts, explicit
/// `dt = 0.01`, `force` up on the top group and down on the bottom one) and prints the
/// throughput line; any dimension.
fn run<S: Space>(
    spec: Specimen<S>,
    force: S::Vector,
    steps: u64,
    threads: usize,
    t_setup: Instant,
) -> viscodem::Result<()> {
    let n = spec.particles.len();
    let mut sim = Simulation::builder(spec.particles)
        .contacts(spec.bonds)
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0)?)
        .integrator(Explicit::fixed(0.01)?)
        .loading(GroupForce::new(Group::Top, force)?)
        .loading(GroupForce::new(Group::Bottom, -force)?)
        .threads(threads)
        .build()?;
    let h0 = sim.initial_height();
    eprintln!(
        "set-up {:.2} s: N = {n}, contacts = {}, threads = {threads}",
        t_setup.elapsed().as_secs_f64(),
        sim.contacts().len()
    );
    let t = Instant::now();
    for _ in 0..steps {
        sim.step()?;
    }
    let loop_s = t.elapsed().as_secs_f64();
    let o = sim.observe()?;
    eprintln!(
        "loop {loop_s:.3} s for {steps} steps; h {h0:.6} -> {:.6}; Z = {:.3}",
        o.height, o.coordination
    );
    println!(
        "particle_steps_per_s={:.4e}",
        n as f64 * steps as f64 / loop_s
    );
    Ok(())
}

fn main() -> viscodem::Result<()> {
    let mut args: Vec<String> = std::env::args().collect();
    let three = args.get(1).map(String::as_str) == Some("3d");
    if three {
        args.remove(1);
    }
    let arg = |i: usize| args.get(i).and_then(|s| s.parse::<u64>().ok());
    let n = arg(1).unwrap_or(if three { 108_000 } else { 99_856 }) as usize;
    let steps = arg(2).unwrap_or(if three { 200 } else { 400 });
    let threads = arg(3).unwrap_or(1) as usize;
    let t_setup = Instant::now();
    let result = if three {
        peer_fcc(n).map(|s| run(s, DVec3::new(0.0, 0.0, 5e-7), steps, threads, t_setup))
    } else {
        peer_lattice(n).map(|s| run(s, DVec2::new(0.0, 5e-7), steps, threads, t_setup))
    };
    match result {
        Ok(r) => r,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    }
}
