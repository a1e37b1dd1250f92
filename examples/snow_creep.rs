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
//! `eta = eta_Crocus / 1.2` (`snow::assembly_viscosity_3d`). A laterally confined column
//! (`scene::confined_column`: a periodic packing of 3 cm sphere elements cut open along z
//! into a column 1 m tall, periodic along x and y: `Domain::PeriodicXY`), with the
//! relaxed law (eq. 9 recalibrated on the interior's relaxed tensor), settles for one day
//! under 1 kPa between its platens, then, its top free, under its own weight (gravity on
//! every element). The closed forms of a linear confined layer: strain `p t / eta_Crocus`
//! under an overburden `p`, and under its own weight a top settlement of
//! `rho g H^2 t / (2 eta_Crocus)` (the mean overburden `rho g H / 2` over the height).
//! Prints the settlement, the closed form, the measured compaction viscosity, steps and
//! wall time. The measured compaction viscosity is above `eta_Crocus` (docs/
//! paper-experiment-3d.md): the calibration sets the relaxed uniaxial response to `eta`,
//! but with normal dashpots the relaxed lateral ratio stays near 0.30 (not 1/4), and
//! confinement then stiffens more. On an assembly whose relaxed tensor is eq. 8 the
//! mapping holds to round-off (tests/sphere.rs,
//! `oedometric_settlement_matches_the_closed_form`). (The 2D case below mixes two
//! readings: ice-density grains at `phi = 0.92` with the Crocus viscosity of 250 kg/m^3
//! snow.)
use std::time::Instant;
use viscodem::contact::Corrected;
use viscodem::integrate::{InertiaFree, StepControl};
use viscodem::loading::{Transmission, UniaxialStress};
use viscodem::scene::paper_specimen;
use viscodem::snow::{crocus_viscosity, ICE_DENSITY};
use viscodem::Simulation;

/// The 3D case (module docs).
fn main_3d() -> viscodem::Result<()> {
    use glam::DVec3;
    use viscodem::experiment::LawChoice;
    use viscodem::loading::{Gravity, GroupVelocity};
    use viscodem::scene::{confined_column, PackingParams};
    use viscodem::snow::{assembly_viscosity_3d, element_density};
    use viscodem::{Group, ParticleStorage, Particles, D3};
    let t0 = Instant::now();
    let (rho_snow, temperature) = (250.0, 268.15);
    let eta_c = crocus_viscosity(rho_snow, temperature)?;
    let eta = assembly_viscosity_3d(eta_c)?;
    // Elements of 3 cm in a 0.2 m x 0.2 m x 1 m column; masses from the snow's density.
    let (a, phi, width, height): (f64, f64, f64, f64) = (1.5e-2, 0.66, 0.2, 1.0);
    let rho_p = element_density(rho_snow, phi)?;
    let n =
        (phi * width * width * height / (4.0 / 3.0 * std::f64::consts::PI * a.powi(3))) as usize;
    let col = confined_column(
        &PackingParams {
            n,
            phi,
            a,
            rho: rho_p,
            aspect: width / height,
            ..PackingParams::default()
        },
        1.0,
    )?;
    let p = &col.particles;
    let gamma = p.masses().iter().sum::<f64>() / (col.width * col.width * col.height);
    let z = 2.0 * col.bonds.len() as f64 / p.len() as f64;
    println!(
        "snow in 3D: rho = {rho_snow} kg/m^3, T = {:.1} C, Crocus (compaction) eta = {eta_c:.3e} Pa s, assembly eta = eta_Crocus / 1.2 = {eta:.3e} Pa s",
        temperature - 273.15
    );
    println!(
        "column: {} sphere elements of a = {:.1} mm in {:.2} m x {:.2} m x {:.2} m, periodic along x and y, material density {rho_p:.0} kg/m^3, Z = {z:.2}, gamma = {gamma:.1} kg/m^3 (the snow's); packing {:.1} s",
        p.len(),
        a * 1e3,
        col.width,
        col.width,
        col.height,
        t0.elapsed().as_secs_f64()
    );
    let (day, dt) = (86_400.0, 900.0);
    let top_z = |q: &Particles<D3>, members: &[usize]| {
        members.iter().map(|&i| q.positions()[i].z).sum::<f64>() / members.len() as f64
    };
    let top: Vec<usize> = (0..p.len())
        .filter(|&i| p.groups()[i] == Group::Top)
        .collect();
    for own_weight in [false, true] {
        let mut particles = p.clone();
        let overburden = if own_weight {
            // The top platen's elements become free snow: only the bottom is held.
            let g: Vec<Group> = particles
                .groups()
                .iter()
                .map(|&g| if g == Group::Top { Group::Free } else { g })
                .collect();
            particles = Particles::new(
                particles.positions().to_vec(),
                particles.velocities().to_vec(),
                particles.radii().to_vec(),
                particles.masses().to_vec(),
                g,
            )?;
            gamma * 9.81 * col.height / 2.0
        } else {
            1.0e3
        };
        let builder = Simulation::builder(particles)
            .domain(col.domain)
            .contacts(col.bonds.clone())
            .law_boxed(
                LawChoice::Relaxed {
                    layer: 1.0,
                    every: 10,
                }
                .build_in::<D3>(eta)?,
            )
            .integrator(InertiaFree::new(StepControl::Time(dt))?);
        // Under its own weight the bottom is held and the top is free; under 1 kPa both
        // platens carry the load (rigid, frictionless) and the settlement is the change
        // of the distance between them.
        let mut sim = if own_weight {
            builder
                .loading(GroupVelocity::new(Group::Bottom, DVec3::ZERO)?)
                .loading(Gravity::new(DVec3::new(0.0, 0.0, -9.81))?)
                .build()?
        } else {
            builder
                .loading(UniaxialStress::new(-overburden, Transmission::Platens)?)
                .build()?
        };
        let gauge = |sim: &mut Simulation<Particles<D3>, D3>| {
            if own_weight {
                Ok(top_z(sim.particles(), &top))
            } else {
                sim.observe().map(|o| o.height)
            }
        };
        let z0 = gauge(&mut sim)?;
        let t = Instant::now();
        while sim.time() < day - 1e-6 {
            sim.step()?;
        }
        let settlement = z0 - gauge(&mut sim)?;
        let strain = settlement / col.height;
        let closed = overburden * day / eta_c;
        let what = if own_weight {
            "own weight (mean overburden rho g H / 2)"
        } else {
            "1 kPa on the platens"
        };
        println!(
            "{what}: p = {overburden:.0} Pa, settlement {:.3} mm of {:.0} mm ({:.3} %), closed form {:.3} %: measured compaction viscosity {:.3} eta_Crocus; {} steps in {:.2} s",
            settlement * 1e3,
            col.height * 1e3,
            100.0 * strain,
            100.0 * closed,
            closed / strain,
            sim.counters().steps,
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
