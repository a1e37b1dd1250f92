//! Soak runs (docs/testing.md): long runs of a small specimen with memory and invariants
//! sampled; memory must stay flat.
//!
//! `cargo run --release --example soak` (about half a minute), or `-- quick` for a
//! hundredth of the steps.
//!
//! 1. 1e6 explicit steps (raw law, rigid platens, constant stress);
//! 2. 1e5 backward-Euler steps (corrected law, constant stress);
//! 3. a creep run to 30 % compression with contacts forming throughout (exact law,
//!    inertia-free, strain steps of 1e-4).
//!
//! At every sample: resident memory (Linux `/proc/self/status`), the scheme's energy
//! identity over the next step, every dashpot finite and positive, every position and
//! velocity finite.

use std::time::Instant;
use viscodem::contact::{ContactLaw, ContactRule, Corrected, Exact, Raw};
use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, Integrator, StepControl};
use viscodem::loading::{Transmission, UniaxialStress};
use viscodem::scene::{disordered_packing, PackingParams};
use viscodem::{ParticleStorage, Particles, Simulation};

/// Resident set size in kB (0 where /proc is not available).
fn rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

fn kinetic(p: &Particles) -> f64 {
    p.velocities()
        .iter()
        .zip(p.masses())
        .map(|(v, m)| 0.5 * m * v.length_squared())
        .sum()
}

struct Soak {
    name: &'static str,
    law: Box<dyn ContactLaw>,
    integrator: Box<dyn Integrator>,
    rule: ContactRule,
    stress: f64,
    steps: usize,
    samples: usize,
}

fn run(s: Soak) -> viscodem::Result<()> {
    let spec = disordered_packing(&PackingParams {
        n: 200,
        stages: 10,
        sweeps: 100,
        ..PackingParams::default()
    })?;
    let mut sim = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .rule(s.rule)
        .law_boxed(s.law)
        .integrator_boxed(s.integrator)
        .loading(UniaxialStress::new(s.stress, Transmission::Platens)?)
        .build()?;
    let every = s.steps / s.samples;
    let t0 = Instant::now();
    let (mut rss_min, mut rss_max) = (u64::MAX, 0);
    let mut worst_identity: f64 = 0.0;
    let c0 = sim.contacts().len();
    println!(
        "{}: {} disks, {} contacts, {} steps",
        s.name,
        spec.particles.len(),
        c0,
        s.steps
    );
    for k in 0..s.steps {
        let sample = k % every == 0 || k + 1 == s.steps;
        if sample {
            // The identity over this step, paired as the scheme defines it.
            let before = sim.observe()?;
            let v0 = sim.particles().velocities().to_vec();
            let ke0 = kinetic(sim.particles());
            let topology = sim.contacts().topology_version();
            let info = sim.step()?;
            let p = sim.particles();
            let dv2: f64 = p
                .velocities()
                .iter()
                .zip(&v0)
                .zip(p.masses())
                .map(|((v, w), m)| 0.5 * m * (*v - *w).length_squared())
                .sum();
            let ke1 = kinetic(p);
            let after = sim.observe()?;
            let residual = match sim.integrator_name() {
                "explicit" if sim.contacts().topology_version() == topology => {
                    let rhs = info.dt * (before.external_power - before.dissipation) + dv2;
                    let scale = info.dt * (before.external_power.abs() + before.dissipation) + dv2;
                    ((ke1 - ke0) - rhs).abs() / scale
                }
                "backward Euler" => {
                    let rhs = info.dt * (after.external_power - after.dissipation) - dv2;
                    let scale = info.dt * (after.external_power.abs() + after.dissipation)
                        + dv2
                        + ke0
                        + ke1;
                    ((ke1 - ke0) - rhs).abs() / scale
                }
                "inertia-free" => {
                    let d = after.dissipation + after.regularisation_dissipation;
                    (after.external_power - d).abs() / after.external_power.abs()
                }
                _ => 0.0,
            };
            worst_identity = worst_identity.max(residual);
            let c = sim.contacts();
            assert!(c.eta_hat().iter().all(|e| e.is_finite() && *e > 0.0));
            let p = sim.particles();
            assert!(p.positions().iter().all(|x| x.is_finite()));
            assert!(p.velocities().iter().all(|v| v.is_finite()));
            let rss = rss_kb();
            if k > 0 {
                rss_min = rss_min.min(rss);
                rss_max = rss_max.max(rss);
            }
            println!(
                "  step {:>8}  t {:>10.4e}  strain {:>+8.4}  contacts {:>5}  rss {:>6} kB  identity residual {:.1e}",
                k,
                sim.time(),
                after.strain,
                c.len(),
                rss,
                residual
            );
        } else {
            sim.step()?;
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "{}: {:.1} s, {:.3e} steps/s; rss {}..{} kB after the first sample (growth {} kB); worst identity residual {:.1e}; contacts {} -> {} (formed {}, broken {})\n",
        s.name,
        wall,
        s.steps as f64 / wall,
        rss_min,
        rss_max,
        rss_max.saturating_sub(rss_min),
        worst_identity,
        c0,
        sim.contacts().len(),
        sim.counters().contacts_formed,
        sim.counters().contacts_broken
    );
    Ok(())
}

fn main() -> viscodem::Result<()> {
    let quick = std::env::args().any(|a| a == "quick");
    let scale = if quick { 100 } else { 1 };
    run(Soak {
        name: "explicit",
        law: Box::new(Raw::constant(1.0)?),
        integrator: Box::new(Explicit::adaptive(0.5, f64::INFINITY)?),
        rule: ContactRule::bonded(),
        stress: 1e-6,
        steps: 1_000_000 / scale,
        samples: 10,
    })?;
    run(Soak {
        name: "backward Euler",
        law: Box::new(Corrected::new(1.0)?),
        integrator: Box::new(BackwardEuler::new(1.0)?),
        rule: ContactRule::default(),
        stress: -1e-6,
        steps: 100_000 / scale,
        samples: 10,
    })?;
    run(Soak {
        name: "creep with contacts forming",
        law: Box::new(Exact::new(1.0)?),
        integrator: Box::new(InertiaFree::new(StepControl::Strain(1e-4))?),
        rule: ContactRule::default(),
        stress: -1e-3,
        steps: 3_000 / scale.min(10),
        samples: 10,
    })?;
    Ok(())
}
