//! The measured response of a bounded specimen and its parts (docs/measured-response.md):
//! the relaxed tensor of a specimen's interior under kinematic boundary conditions
//! (`periodic::homogenise_kinematic`, its surface layer held at the affine velocity).

use viscodem::contact::ContactList;
use viscodem::measure::surface_layer;
use viscodem::measure::Extent;
use viscodem::periodic::{homogenise_kinematic, DampingSystem, Homogenised};
use viscodem::scene::{disordered_packing, hex_lattice, PackingParams, Specimen};
use viscodem::{ParticleStorage, D2};

fn kinematic(s: &Specimen, eta: &[f64], layer: f64) -> Homogenised {
    let p = &s.particles;
    let held = surface_layer::<D2>(p.positions(), p.radii(), layer);
    let area = Extent::of(p.positions(), p.radii()).area();
    let mut sys = DampingSystem::default();
    homogenise_kinematic(
        &mut sys,
        p.positions(),
        p.radii(),
        p.masses(),
        &s.bonds,
        eta,
        0.0,
        &held,
        area,
    )
    .unwrap()
}

fn geometry(s: &mut Specimen) {
    let x = s.particles.positions().to_vec();
    s.bonds.update_geometry(&x).unwrap();
}

/// A hexagonal lattice is a Bravais lattice: every free particle sits at a centre of
/// inversion of its complete neighbourhood, so the interior relaxes affinely and the
/// kinematic relaxed tensor is the affine one (to round-off); it is then also the
/// Love-Weber tensor of the contacts over the envelope area.
#[test]
fn a_lattice_interior_relaxes_affinely() {
    let mut s = hex_lattice(12, 12, 0.5, 0.98, 1.0, 0.0, 1).unwrap();
    geometry(&mut s);
    let eta = vec![1.0; s.bonds.len()];
    let h = kinematic(&s, &eta, 1.5);
    let d = h.relaxed.sub(&h.affine).norm() / h.affine.norm();
    assert!(d < 1e-9, "relaxed - affine: {d:e}");
    let c: &ContactList = &s.bonds;
    let samples = (0..c.len()).map(|k| viscodem::fabric::ContactSample::<D2> {
        normal: c.normals()[k],
        length: c.lengths()[k],
        eta_hat: 1.0,
    });
    let area = Extent::of(s.particles.positions(), s.particles.radii()).area();
    let lw = viscodem::fabric::love_weber_iter(samples, area).unwrap();
    assert!(h.affine.sub(&lw).norm() < 1e-12 * lw.norm());
}

/// A disordered specimen relaxes non-affinely: the kinematic relaxed tensor lies below the
/// affine one and stiffens as the held layer widens (more of the specimen is constrained
/// to the affine motion: the dissipation of a larger constraint set is larger), reaching
/// the affine tensor when every particle is held.
#[test]
fn a_disordered_interior_relaxes_and_stiffens_with_the_layer() {
    let mut s = disordered_packing(&PackingParams {
        n: 400,
        seed: 5,
        ..PackingParams::default()
    })
    .unwrap();
    geometry(&mut s);
    let eta = vec![1.0; s.bonds.len()];
    let d = 2.0 * s.a;
    let mut last = 0.0;
    let mut affine = 0.0;
    for layer in [1.0, 2.0, 4.0, 8.0] {
        let h = kinematic(&s, &eta, layer * d);
        let rel = h.relaxed.uniaxial(1).unwrap().viscosity;
        affine = h.affine.uniaxial(1).unwrap().viscosity;
        assert!(rel < affine, "layer {layer}: {rel} vs affine {affine}");
        assert!(rel > last, "layer {layer}: {rel} after {last}");
        last = rel;
    }
    let all = kinematic(&s, &eta, 1e9);
    approx::assert_relative_eq!(
        all.relaxed.uniaxial(1).unwrap().viscosity,
        affine,
        max_relative = 1e-12
    );
}
