//! Domains periodic along x: a laterally confined column between platens and a shear cell
//! between walls, on a hexagonal lattice, with each integrator, against the affine values
//! of docs/theory.md (constrained viscosity `3 lambda0`, shear viscosity `lambda0`,
//! `lambda0 = sqrt(3)/4 eta`; a Bravais lattice with no free surface deforms affinely).
//!
//! `cargo run --release --example shear_cell`
use glam::DVec2;
use viscodem::contact::{ContactRule, Raw};
use viscodem::integrate::{BackwardEuler, Explicit, InertiaFree, Integrator, StepControl};
use viscodem::loading::{GroupVelocity, Transmission, UniaxialStress};
use viscodem::scene::{hex_lattice, Specimen};
use viscodem::{Domain, Group, Simulation};

fn integrators() -> Vec<(&'static str, Box<dyn Integrator>, usize)> {
    vec![
        (
            "inertia-free",
            Box::new(InertiaFree::new(StepControl::Time(1e-3)).unwrap()),
            1,
        ),
        (
            "backward Euler",
            Box::new(BackwardEuler::new(100.0).unwrap()),
            10,
        ),
        (
            "explicit",
            Box::new(Explicit::adaptive(0.5, f64::INFINITY).unwrap()),
            20_000,
        ),
    ]
}

/// Constrained viscosity `sigma_yy / epsdot_yy` of `spec` confined in a period `w`.
fn column(
    spec: &Specimen,
    w: f64,
    integ: Box<dyn Integrator>,
    steps: usize,
) -> viscodem::Result<f64> {
    let mut sim = Simulation::builder(spec.particles.clone())
        .domain(Domain::periodic_x(w)?)
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0)?)
        .integrator_boxed(integ)
        .loading(UniaxialStress::new(-1e-8, Transmission::Platens)?)
        .build()?;
    for _ in 0..steps {
        sim.step()?;
    }
    Ok(sim.observe()?.eta_meas)
}

/// Shear viscosity `tau / (V / h)` of `spec` between walls in a period `w`.
fn shear(
    spec: &Specimen,
    w: f64,
    integ: Box<dyn Integrator>,
    steps: usize,
) -> viscodem::Result<f64> {
    let v = 1e-6;
    let mut sim = Simulation::builder(spec.particles.clone())
        .domain(Domain::periodic_x(w)?)
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0)?)
        .integrator_boxed(integ)
        .loading(GroupVelocity::new(Group::Top, DVec2::new(v, 0.0))?)
        .loading(GroupVelocity::new(Group::Bottom, DVec2::ZERO)?)
        .build()?;
    let h = sim.initial_height();
    for _ in 0..steps {
        sim.step()?;
    }
    Ok(sim.last_step().reaction_x[Group::Top.index()] / w / (v / h))
}

fn main() -> viscodem::Result<()> {
    let l0 = 3f64.sqrt() / 4.0;
    let (nx, d) = (16, 0.98);
    let lattice = hex_lattice(nx, 20, 0.5, d, 1.0, 0.0, 1)?;
    println!("specimen | test | integrator | measured | affine | ratio");
    for (name, spec, w) in [("lattice 16 x 20", &lattice, nx as f64 * d)] {
        for (test, want) in [("confined column", 3.0 * l0), ("shear cell", l0)] {
            for (iname, integ, steps) in integrators() {
                let m = match test {
                    "confined column" => column(spec, w, integ, steps)?,
                    _ => shear(spec, w, integ, steps)?,
                };
                println!(
                    "{name} | {test} | {iname} | {m:.6} | {want:.6} | {:.4}",
                    m / want
                );
            }
        }
    }
    Ok(())
}
