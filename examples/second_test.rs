//! The second test of docs/measured-response.md: simple shear of a layer periodic in x
//! between bonded platens, on a fresh specimen, predicted from the target tensor (eq. 8
//! with `nu = 1/4`: an isotropic 2D body of uniaxial response `16/15 eta` has shear
//! viscosity `mu = 2/5 eta`), with the remedy's parameters fixed on the uniaxial test.
//!
//! The specimen is a periodic packing cut open along y: its contacts through the x images
//! are kept, those through the y images dropped, and the rows within 1.5 mean diameters of
//! the bottom and the top become the platens (`GroupVelocity`: the bottom at rest, the
//! top moving along x). The shear viscosity is `tau / gamma_dot`, `tau` the top platen's
//! x reaction per width. The shear rate is measured three ways, because the platens are
//! rigid rows 1.5 mean diameters thick whose centroids are not where the sheared
//! material starts: `V / h` with `h` the distance of the platens' centroids (what
//! `Simulation::initial_height` gives), `V / h_inner` with `h_inner` the distance of the
//! platens' innermost centres (the rows whose bonds reach the free material), and the
//! velocity gradient `L_xy` of the least-squares affine fit of the free particles'
//! velocities (`measure::affine_fit`), the rate the material itself takes. The last is
//! the measurement; the other two show how much the gauge matters.
//!
//! `cargo run --release --example second_test [-- seed]`
use glam::DVec2;
use viscodem::experiment::LawChoice;
use viscodem::integrate::{InertiaFree, StepControl};
use viscodem::loading::GroupVelocity;
use viscodem::measure::affine_fit;
use viscodem::scene::{shear_layer, PackingParams};
use viscodem::{Domain, Group, ParticleStorage, Simulation};

fn main() -> viscodem::Result<()> {
    let seed = std::env::args()
        .nth(1)
        .map_or(11, |s| s.parse().expect("seed"));
    let params = PackingParams {
        seed,
        ..PackingParams::default()
    };
    let layer = shear_layer(&params, 1.5)?;
    let (w, hcell) = (layer.width, layer.height);
    let (particles, bonds) = (layer.particles, layer.bonds);
    let x = particles.positions().to_vec();
    let eta = 1.0;
    let predicted = 0.4 * eta;
    println!(
        "fresh specimen: periodic packing seed {seed}, N = {}, width {w:.2}, height {hcell:.2}; predicted shear viscosity 2/5 eta = {predicted}\n",
        x.len()
    );
    println!(
        "| law | shear strain | tau / (V / h) | / prediction | tau / (V / h_inner) | / prediction | tau / L_xy (free particles) | / prediction |\n|---|---:|---:|---:|---:|---:|---:|---:|"
    );
    let v = 1e-4;
    for law in [
        LawChoice::Corrected,
        LawChoice::Exact,
        LawChoice::Relaxed {
            layer: 1.0,
            every: 10,
        },
        LawChoice::RelaxedTangential {
            layer: 1.0,
            every: 10,
            beta0: 0.2,
        },
    ] {
        let mut sim = Simulation::builder(particles.clone())
            .domain(Domain::periodic_x(w)?)
            .contacts(bonds.clone())
            .law_boxed(law.build(eta)?)
            .integrator(InertiaFree::new(StepControl::Time(10.0))?)
            .loading(GroupVelocity::new(Group::Top, DVec2::new(v, 0.0))?)
            .loading(GroupVelocity::new(Group::Bottom, DVec2::ZERO)?)
            .build()?;
        let h = sim.initial_height();
        let gamma_dot = v / h;
        let gr = sim.particles().groups().to_vec();
        let ys = |g: Group| {
            x.iter()
                .zip(&gr)
                .filter(move |(_, &h)| h == g)
                .map(|(p, _)| p.y)
        };
        let h_inner = ys(Group::Top).fold(f64::INFINITY, f64::min)
            - ys(Group::Bottom).fold(f64::NEG_INFINITY, f64::max);
        let free: Vec<usize> = (0..x.len()).filter(|&i| gr[i] == Group::Free).collect();
        let mut next = 0.05;
        while sim.time() * gamma_dot < 0.30 + 1e-9 {
            let info = sim.step()?;
            let gamma = sim.time() * gamma_dot;
            if gamma >= next - 1e-9 {
                next += 0.05;
                let tau = info.reaction_x[Group::Top.index()] / w;
                let m = tau / gamma_dot;
                let m_inner = tau * h_inner / v;
                let p = sim.particles();
                let xf: Vec<DVec2> = free.iter().map(|&i| p.positions()[i]).collect();
                let vf: Vec<DVec2> = free.iter().map(|&i| p.velocities()[i]).collect();
                let lxy = affine_fit(&xf, &vf)[0][1];
                let m_fit = tau / lxy;
                println!(
                    "| {} | {gamma:.2} | {m:.4} | {:.3} | {m_inner:.4} | {:.3} | {m_fit:.4} | {:.3} |",
                    law.name(),
                    m / predicted,
                    m_inner / predicted,
                    m_fit / predicted
                );
            }
        }
    }
    Ok(())
}
