//! Relaxed against affine response of periodic sphere cells (docs/paper-experiment-3d.md):
//! `scene::periodic_sphere_packing` at several packing fractions and bond gaps; the
//! relaxed tensor by homogenisation (one factorisation of the cell's damping matrix and six
//! solves) against the affine (Love-Weber) one, as bulk, shear and uniaxial (along z)
//! responses of their nearest isotropic tensors, with equal dashpots on every bond and
//! with eq. 9's coefficients; then the 3D relaxed calibration
//! (`periodic::SphereCalibrator`) on eq. 9: the relaxed tensor's anisotropy before and
//! after, and its lateral ratio.
//!
//! `cargo run --release --example cells_3d [-- n]` (default 1,000 spheres per cell).
use viscodem::contact::Corrected;
use viscodem::integrate::{InertiaFree, StepControl};
use viscodem::periodic::{
    homogenise, DampingSystem, MacroControl, Moduli, PeriodicSimulation, SphereCalibrator,
};
use viscodem::scene::periodic_sphere_packing;
use viscodem::scene::PackingParams;

fn main() -> viscodem::Result<()> {
    let n = std::env::args()
        .nth(1)
        .map_or(1000, |s| s.parse().expect("number of spheres"));
    println!(
        "| phi | bond gap | Z | equal: relaxed / affine, bulk | shear | uniaxial (z) | relaxed lateral ratio | eq. 9: eta_affine / eta | eta_relaxed / eta | calibrated: anisotropy before -> after | relaxed lateral ratio |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    let eta = 1.0;
    for (phi, gap) in [
        (0.64, 0.0),
        (0.64, 0.05),
        (0.66, 0.05),
        (0.70, 0.05),
        (0.66, 0.10),
        (0.66, 0.15),
    ] {
        let asm = periodic_sphere_packing(&PackingParams {
            n,
            phi,
            bond_gap: gap,
            ..PackingParams::default()
        })?;
        let h = homogenise(&asm, &vec![1.0; asm.contacts().len()], 0.0)?;
        let (r, a) = (Moduli::of(&h.relaxed)?, Moduli::of(&h.affine)?);
        // Eq. 9's coefficients: the corrected law evaluated by a periodic simulation.
        let mut sim = PeriodicSimulation::builder(asm.clone())
            .law(Corrected::new(eta)?)
            .control(MacroControl::uniaxial_stress(1e-4))
            .integrator(InertiaFree::new(StepControl::Time(1.0))?)
            .build_periodic()?;
        let h9 = sim.homogenise()?;
        let (r9, a9) = (Moduli::of(&h9.relaxed)?, Moduli::of(&h9.affine)?);
        let mut cal = SphereCalibrator::new(eta, 1)?;
        let rep = cal.calibrate(&mut DampingSystem::default(), &asm, sim.coefficients())?;
        println!(
            "| {phi:.2} | {gap:.2} | {:.2} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} -> {:.3} | {:.3} |",
            asm.coordination(),
            r.bulk / a.bulk,
            r.shear / a.shear,
            r.uniaxial / a.uniaxial,
            r.lateral_ratio,
            a9.uniaxial / eta,
            r9.uniaxial / eta,
            r9.anisotropy,
            rep.residual,
            rep.relaxed.lateral_ratio
        );
    }
    Ok(())
}
