//! The paper's experiment: uniaxial tension and compression at constant stress to 30 %
//! strain on the 1056-disk specimen, raw vs corrected (eq. 9) dashpots.
//!
//! `cargo run --release --example uniaxial`
use std::time::Instant;
use viscodem::contact::{ContactLaw, Corrected, Raw};
use viscodem::integrate::Explicit;
use viscodem::loading::{Transmission, UniaxialStress};
use viscodem::scene::paper_specimen;
use viscodem::Simulation;

fn run(law: Box<dyn ContactLaw>, stress: f64) -> viscodem::Result<()> {
    let spec = paper_specimen()?;
    let mut sim = Simulation::builder(spec.particles)
        .law_boxed(law)
        .integrator(Explicit::adaptive(0.5, 1.0)?)
        .loading(UniaxialStress::new(stress, Transmission::Platens)?)
        .build()?;
    let t = Instant::now();
    let mut next = 0.0;
    loop {
        sim.step()?;
        if sim.counters().steps % 200 == 0 {
            let o = sim.observe()?;
            if o.strain.abs() >= next {
                println!("{} {:.3} t={:.0} eta_meas={:.4} aff={:.4} lat={:.3} Z={:.3} P={:.3e} D={:.3e} dt={:.3}", sim.law_name(), o.strain, o.time, o.eta_meas, o.eta_affine, o.lateral_ratio, o.coordination, o.external_power, o.dissipation, sim.last_step().dt);
                next += 0.025;
            }
            if o.strain.abs() >= 0.3 {
                break;
            }
        }
    }
    eprintln!("{:?} steps {}", t.elapsed(), sim.counters().steps);
    Ok(())
}

fn main() -> viscodem::Result<()> {
    let s: f64 = std::env::args()
        .nth(1)
        .map(|a| a.parse().unwrap())
        .unwrap_or(1e-4);
    run(Box::new(Raw::matching_eq9(1.0)?), s)?;
    run(Box::new(Corrected::new(1.0)?), s)?;
    Ok(())
}
