//! Relaxed against affine response of periodic sphere cells (docs/paper-experiment-3d.md):
//! `periodic::periodic_sphere_packing` at several packing fractions and bond gaps, equal
//! dashpots on every bond, the relaxed tensor by homogenisation (one factorisation of the
//! cell's damping matrix and six solves) against the affine (Love-Weber) one, as bulk,
//! shear and uniaxial (along z) responses of their nearest isotropic tensors.
//!
//! `cargo run --release --example cells_3d [-- n]` (default 1,000 spheres per cell).
use viscodem::periodic::{homogenise, periodic_sphere_packing, Moduli};
use viscodem::scene::PackingParams;

fn main() -> viscodem::Result<()> {
    let n = std::env::args()
        .nth(1)
        .map_or(1000, |s| s.parse().expect("number of spheres"));
    println!(
        "| phi | bond gap | Z | relaxed / affine: bulk | shear | uniaxial (z) | relaxed lateral ratio |\n|---:|---:|---:|---:|---:|---:|---:|"
    );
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
        println!(
            "| {phi:.2} | {gap:.2} | {:.2} | {:.3} | {:.3} | {:.3} | {:.3} |",
            asm.coordination(),
            r.bulk / a.bulk,
            r.shear / a.shear,
            r.uniaxial / a.uniaxial,
            r.lateral_ratio
        );
    }
    Ok(())
}
