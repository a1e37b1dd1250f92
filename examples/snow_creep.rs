//! Real snow creeping under its overburden: the paper specimen built from 0.5 mm ice
//! grains, the Crocus viscosity of 250 kg/m^3 snow at -5 C (3.9e9 Pa s), compressed by
//! 1 kPa through rigid platens for one day of model time with the inertia-free
//! integrator. Prints the settlement curve, the wall time, and how many explicit steps
//! the same run would need.
//!
//! `cargo run --release --example snow_creep`
use std::time::Instant;
use viscodem::contact::Corrected;
use viscodem::integrate::{InertiaFree, StepControl};
use viscodem::loading::{Transmission, UniaxialStress};
use viscodem::scene::paper_specimen;
use viscodem::snow::{crocus_viscosity, ICE_DENSITY};
use viscodem::Simulation;

fn main() -> viscodem::Result<()> {
    let t0 = Instant::now();
    let (rho_snow, temperature, overburden) = (250.0, 268.15, 1.0e3);
    let eta = crocus_viscosity(rho_snow, temperature)?;
    let spec = paper_specimen()?.scaled(1e-3, ICE_DENSITY)?;
    let day = 86_400.0;
    let dt = 900.0; // 15 minutes
    let mut sim = Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .law(Corrected::new(eta)?)
        .integrator(InertiaFree::new(StepControl::Time(dt))?)
        .loading(UniaxialStress::new(-overburden, Transmission::Platens)?)
        .build()?;
    println!(
        "snow: rho = {rho_snow} kg/m^3, T = {:.1} C, Crocus eta = {eta:.3e} Pa s; grains a = {:.2} mm of ice; overburden {overburden} Pa",
        temperature - 273.15,
        spec.a * 1e3
    );
    println!(
        "{:>8} {:>12} {:>10} {:>12}",
        "time (h)", "height (mm)", "strain", "eta_meas/eta"
    );
    let h0 = sim.initial_height();
    let mut bound = f64::INFINITY;
    let t_run = Instant::now();
    while sim.time() < day - 1e-6 {
        let info = sim.step()?;
        bound = bound.min(info.stable_dt);
        if (sim.counters().steps as usize).is_multiple_of(8) {
            let o = sim.observe()?;
            println!(
                "{:8.1} {:12.5} {:10.5} {:12.4}",
                o.time / 3600.0,
                o.height * 1e3,
                o.strain,
                o.eta_meas / eta
            );
        }
    }
    let wall = t_run.elapsed().as_secs_f64();
    let o = sim.observe()?;
    println!(
        "\none day of creep: settlement {:.4} mm of {:.3} mm ({:.3} %), {} inertia-free steps in {:.2} s wall time (total {:.2} s)",
        (h0 - o.height) * 1e3,
        h0 * 1e3,
        -100.0 * o.strain,
        sim.counters().steps,
        wall,
        t0.elapsed().as_secs_f64()
    );
    println!(
        "explicit integration would need dt <= {bound:.2e} s (min m / sum eta_hat): {:.2e} steps for the same day",
        day / bound
    );
    Ok(())
}
