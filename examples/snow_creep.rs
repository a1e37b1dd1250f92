//! Real snow creeping under its overburden: the paper specimen built from 0.5 mm ice
//! grains, the Crocus viscosity of 250 kg/m^3 snow at -5 C (3.9e9 Pa s), compressed by
//! 1 kPa through rigid platens for one day of model time with the inertia-free
//! integrator. Prints the settlement curve, the wall time, and how many explicit steps
//! the same run would need.
//!
//! `cargo run --release --example snow_creep`
//!
//! `cargo run --release --example snow_creep -- 3d`: the same snow in 3D, read as the
//! paper reads its elements: a particle is a piece of the viscous continuum, not an ice
//! grain, so the assembly's density `gamma` is the snow's (`snow::element_density`:
//! `rho_snow / phi`), and Crocus's viscosity, a compaction viscosity (settlement rate over
//! overburden of a laterally confined layer), is the oedometric response of eq. 8:
//! `eta = eta_Crocus / 1.2` (`snow::assembly_viscosity_3d`). A periodic cell of 2,000
//! sphere elements (1 cm), eq. 9 recalibrated on the relaxed tensor every 8 steps
//! (`periodic::SphereCalibrator`), laterally confined (`MacroControl::oedometric`),
//! settles for one day under 1 kPa, then under the own weight of a 1 m column (for a
//! linear material its settlement is that of its mean overburden `rho g H / 2` over the
//! whole height), with the settlement, the closed form `p t / eta_Crocus`, steps and wall
//! time. Measured: the cell's compaction viscosity is 1.19 `eta_Crocus`, not 1: the
//! calibration sets the relaxed uniaxial response to `eta`, but with normal dashpots the
//! relaxed lateral ratio stays near 0.30 (not 1/4), and confinement then stiffens more
//! (docs/paper-experiment-3d.md). On an assembly whose relaxed tensor is eq. 8 the mapping
//! holds to round-off (tests/sphere.rs, `oedometric_settlement_matches_the_closed_form`). (The 2D case below mixes two readings: ice-density grains at `phi = 0.92` with
//! the Crocus viscosity of 250 kg/m^3 snow.)
use std::time::Instant;
use viscodem::contact::Corrected;
use viscodem::integrate::{InertiaFree, StepControl};
use viscodem::loading::{Transmission, UniaxialStress};
use viscodem::scene::paper_specimen;
use viscodem::snow::{crocus_viscosity, ICE_DENSITY};
use viscodem::Simulation;

/// The 3D case (module docs).
fn main_3d() -> viscodem::Result<()> {
    use viscodem::integrate::StepControl;
    use viscodem::periodic::{
        periodic_sphere_packing, MacroControl, PeriodicSimulation, SphereCalibrator,
    };
    use viscodem::scene::PackingParams;
    use viscodem::snow::{assembly_viscosity_3d, element_density};
    let t0 = Instant::now();
    let (rho_snow, temperature) = (250.0, 268.15);
    let eta_c = crocus_viscosity(rho_snow, temperature)?;
    let eta = assembly_viscosity_3d(eta_c)?;
    let a = 5e-3;
    // Element masses from the snow's density: rho_p = rho_snow / phi.
    let phi = 0.66;
    let rho_p = element_density(rho_snow, phi)?;
    let asm = periodic_sphere_packing(&PackingParams {
        n: 2000,
        phi,
        a,
        rho: rho_p,
        ..PackingParams::default()
    })?;
    let gamma = asm.masses().iter().sum::<f64>() / asm.cell().area();
    println!(
        "snow in 3D: rho = {rho_snow} kg/m^3, T = {:.1} C, Crocus (compaction) eta = {eta_c:.3e} Pa s, assembly eta = eta_Crocus / 1.2 = {eta:.3e} Pa s",
        temperature - 273.15
    );
    println!(
        "elements: {} spheres of a = {:.1} mm, material density {rho_p:.0} kg/m^3, phi = {:.3}, Z = {:.2}, gamma = {gamma:.1} kg/m^3 (the snow's); packing {:.1} s",
        asm.len(),
        a * 1e3,
        asm.packing_fraction(),
        asm.coordination(),
        t0.elapsed().as_secs_f64()
    );
    let (day, dt, column) = (86_400.0, 900.0, 1.0);
    let own_weight = gamma * 9.81 * column / 2.0;
    for (what, p, height) in [
        ("1 kPa overburden, per unit height", 1.0e3, 1.0),
        (
            "own weight of a 1 m column (mean overburden)",
            own_weight,
            column,
        ),
    ] {
        let mut sim = PeriodicSimulation::builder(asm.clone())
            .law(Corrected::new(eta)?)
            .calibration(SphereCalibrator::new(eta, 8)?)
            .control(MacroControl::oedometric(-p))
            .integrator(InertiaFree::new(StepControl::Time(dt))?)
            .build()?;
        let t = Instant::now();
        while sim.time() < day - 1e-6 {
            sim.step()?;
        }
        let strain = -sim.strain_axial();
        let closed = p * day / eta_c;
        println!(
            "{what}: p = {p:.0} Pa, settlement {:.3} mm of {:.0} mm ({:.3} %), closed form p t / eta_Crocus {:.3} %: measured compaction viscosity {:.3} eta_Crocus; {} steps in {:.2} s",
            strain * height * 1e3,
            height * 1e3,
            100.0 * strain,
            100.0 * closed,
            closed / strain,
            sim.steps(),
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

fn main() -> viscodem::Result<()> {
    if std::env::args().nth(1).as_deref() == Some("3d") {
        return main_3d();
    }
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
