//! The laterally confined column of spheres: [`Domain::PeriodicXY`], periodic along x and
//! y and bounded along z (the spheres issue, real snow in 3D). Each test asserts a value
//! derived here from the lattice, not a recorded one.

use glam::DVec3;
use std::collections::BTreeSet;
use viscodem::contact::{ContactRule, Raw};
use viscodem::integrate::{InertiaFree, StepControl};
use viscodem::loading::GroupVelocity;
use viscodem::{Domain, Error, Group, ParticleStorage, Particles, Simulation, D2, D3};

/// A simple cubic column of `k x k x layers` spheres of spacing 1 and radius `a`, offset
/// by 0.1 into the period `k` along x and y; the bottom layer is [`Group::Bottom`], the
/// top one [`Group::Top`].
fn column(k: usize, layers: usize, a: f64) -> Particles<D3> {
    let n = k * k * layers;
    let x: Vec<DVec3> = (0..n)
        .map(|i| {
            DVec3::new(
                (i % k) as f64 + 0.1,
                ((i / k) % k) as f64 + 0.1,
                (i / (k * k)) as f64,
            )
        })
        .collect();
    let g = (0..n)
        .map(|i| match i / (k * k) {
            0 => Group::Bottom,
            l if l == layers - 1 => Group::Top,
            _ => Group::Free,
        })
        .collect();
    Particles::new(x, vec![DVec3::ZERO; n], vec![a; n], vec![1.0; n], g).unwrap()
}

fn build(p: Particles<D3>, k: usize, top: DVec3, bottom: DVec3) -> Simulation<Particles<D3>, D3> {
    Simulation::builder(p)
        .domain(Domain::periodic_xy(k as f64, k as f64).unwrap())
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0).unwrap())
        .integrator(InertiaFree::new(StepControl::Time(1e-3)).unwrap())
        .loading(GroupVelocity::new(Group::Top, top).unwrap())
        .loading(GroupVelocity::new(Group::Bottom, bottom).unwrap())
        .build()
        .unwrap()
}

/// With radius 0.87 every site of the simple cubic lattice touches its 26 neighbours
/// (distances 1, sqrt 2, sqrt 3 <= 1.74), through the x seam, the y seam and the corner
/// where they meet. Bounded along z, a column of `k x k` sites and `L` layers has `4`
/// pairs per site within a layer and `9` between consecutive layers:
/// `k^2 (4 L + 9 (L - 1))` contacts, each the nearest image (length 1, sqrt 2 or sqrt 3).
/// The same set as a brute-force search over every pair and lateral image.
#[test]
fn periodic_xy_detects_every_image() {
    let (k, layers) = (5, 4);
    let p = column(k, layers, 0.87);
    let sim = build(p.clone(), k, DVec3::ZERO, DVec3::ZERO);
    let c = sim.contacts();
    assert_eq!(c.len(), k * k * (4 * layers + 9 * (layers - 1)));
    assert_eq!((c.period_x(), c.period_y()), (Some(5.0), Some(5.0)));
    let images = c.images().expect("a periodic domain stores images");
    let mut found = BTreeSet::new();
    for (q, img) in images.iter().enumerate() {
        let l2 = c.lengths()[q].powi(2);
        assert!(
            [1.0, 2.0, 3.0].iter().any(|v| (l2 - v).abs() < 1e-12),
            "{l2}"
        );
        let r = c.branch(p.positions(), q);
        assert!((r.length() - c.lengths()[q]).abs() < 1e-12);
        assert_eq!(img[2], 0, "bounded along z");
        found.insert((c.first()[q], c.second()[q], *img));
    }
    let x = p.positions();
    let mut brute = BTreeSet::new();
    for i in 0..x.len() {
        for j in i + 1..x.len() {
            for kx in -1..=1 {
                for ky in -1..=1 {
                    let r = x[j] + DVec3::new(kx as f64, ky as f64, 0.0) * k as f64 - x[i];
                    if r.length() <= 1.74 {
                        brute.insert((i as u32, j as u32, [kx, ky, 0]));
                    }
                }
            }
        }
    }
    assert_eq!(found, brute);
}

/// Compaction of the confined column between platens moving at `-v` (top) and 0
/// (bottom) along z. Every free site of the 26-neighbour lattice is a centre of
/// inversion, so the affine velocity `v_z = -(v / h) z` balances it and is the
/// inertia-free solution, with no lateral motion. The axial stress on the top platen is
/// then the lattice's oedometric viscosity times the rate: with `f = eta_hat (n . dv) n`
/// over the 13 bonds per site (volume 1), `sigma_zz / rate = eta_hat sum r_z^4 / |r|^2 =
/// eta_hat (1 + 4 / 2 + 4 / 3) = 13/3 eta_hat`. Any bond missed at a seam or a corner
/// would unbalance a site next to it and change both.
#[test]
fn confined_column_compacts_affinely_at_the_lattice_viscosity() {
    let (k, layers, v) = (5, 6, 1e-2);
    let p = column(k, layers, 0.87);
    let mut sim = build(p, k, DVec3::new(0.0, 0.0, -v), DVec3::ZERO);
    let h = (layers - 1) as f64;
    let x0 = sim.particles().positions().to_vec();
    let info = sim.step().unwrap();
    let rate = v / h;
    // The regularisation drag (1e-9 of the diagonal) is the only departure from the
    // affine solution: 1e-8 of the platen speed bounds it here.
    for (xi, ui) in x0.iter().zip(sim.particles().velocities()) {
        let affine = DVec3::new(0.0, 0.0, -rate * xi.z);
        assert!((*ui - affine).length() < 1e-8 * v, "{ui} against {affine}");
    }
    let area = (k * k) as f64;
    let sigma = -info.reaction[Group::Top.index()] / area;
    let viscosity = sigma / rate;
    // Measured 1.2e-8: the regularisation drag again (1e-9 of each diagonal, 26 bonds).
    assert!(
        (viscosity / (13.0 / 3.0) - 1.0).abs() < 1e-7,
        "{viscosity} against 13/3"
    );
    let o = sim.observe().unwrap();
    assert_eq!(o.lateral_ratio, 0.0, "no lateral strain");
    assert!(
        (o.width - k as f64).abs() < 1e-15,
        "the period is the width"
    );
    let volume = area * (o.height + 2.0 * 0.87);
    assert!((o.area / volume - 1.0).abs() < 1e-12, "{}", o.area);
}

/// A rigid lateral drift of the whole column across both seams (every sphere moving at
/// `(3, 2, 0)`, explicit steps, no loading: two periods along x): the positions stay in
/// `[0, W)`, every contact and its length stays (a wrap is no move), the velocities stay
/// (no dashpot is stretched) and nothing forms or breaks.
#[test]
fn drift_across_both_seams_keeps_every_contact() {
    let (k, layers) = (5, 3);
    let p = column(k, layers, 0.87);
    let drift = DVec3::new(3.0, 2.0, 0.0);
    let n = p.len();
    let p = Particles::new(
        p.positions().to_vec(),
        vec![drift; n],
        p.radii().to_vec(),
        p.masses().to_vec(),
        p.groups().to_vec(),
    )
    .unwrap();
    let mut sim = Simulation::builder(p)
        .domain(Domain::periodic_xy(k as f64, k as f64).unwrap())
        .law(Raw::constant(1.0).unwrap())
        .build()
        .unwrap();
    let n0 = sim.contacts().len();
    let mut lengths: Vec<f64> = sim.contacts().lengths().to_vec();
    lengths.sort_by(f64::total_cmp);
    while sim.time() * drift.x < 2.0 * k as f64 {
        sim.step().unwrap();
        let x = sim.particles().positions();
        assert!(x
            .iter()
            .all(|p| (0.0..5.0).contains(&p.x) && (0.0..5.0).contains(&p.y)));
    }
    assert_eq!(sim.contacts().len(), n0);
    assert_eq!(sim.counters().contacts_formed, 0);
    assert!(sim.counters().neighbour_searches > 0);
    let mut now: Vec<f64> = sim.contacts().lengths().to_vec();
    now.sort_by(f64::total_cmp);
    for (a, b) in lengths.iter().zip(&now) {
        assert!((a - b).abs() < 1e-9, "{a} -> {b}");
    }
    let v = sim.particles().velocities();
    assert!(v.iter().all(|u| (*u - drift).length() < 1e-9));
}

/// Bad domains: a period that is not finite and positive (the constructor and a variant
/// written out by hand), periodicity along y in 2D (y is the disks' loading axis), a
/// period too narrow for the neighbour search.
#[test]
fn bad_periodic_xy_domains_are_refused() {
    assert!(matches!(
        Domain::periodic_xy(f64::NAN, 1.0),
        Err(Error::NonFinite { .. })
    ));
    assert!(matches!(
        Domain::periodic_xy(2.0, -1.0),
        Err(Error::NonPositive { .. })
    ));
    let try_build = |domain: Domain<D3>| {
        Simulation::builder(column(4, 3, 0.5))
            .domain(domain)
            .law(Raw::constant(1.0).unwrap())
            .build()
            .err()
    };
    let hand = Domain::PeriodicXY {
        width_x: 4.0,
        width_y: f64::INFINITY,
    };
    assert!(matches!(try_build(hand), Some(Error::NonFinite { .. })));
    assert!(matches!(
        try_build(Domain::periodic_xy(4.0, 1.5).unwrap()),
        Some(Error::CellTooNarrow { .. })
    ));
    let disks = Particles::new(
        vec![glam::DVec2::ZERO, glam::DVec2::new(1.0, 0.0)],
        vec![glam::DVec2::ZERO; 2],
        vec![0.5; 2],
        vec![1.0; 2],
        vec![Group::Free; 2],
    )
    .unwrap();
    let err = Simulation::builder(disks)
        .domain(Domain::<D2>::PeriodicXY {
            width_x: 4.0,
            width_y: 4.0,
        })
        .law(Raw::constant(1.0).unwrap())
        .build()
        .err();
    assert!(
        matches!(err, Some(Error::UnsupportedEffect { .. })),
        "{err:?}"
    );
}

/// `scene::confined_column`: a periodic sphere packing cut open along z. Its domain is
/// periodic along x and y with the cell's widths, both platens and free spheres exist,
/// and every kept bond is short through its nearest lateral image (none crosses the cut:
/// such a bond would be about the column's height long), so the column builds.
#[test]
fn confined_column_is_cut_along_z_only() {
    use viscodem::scene::{confined_column, PackingParams};
    let params = PackingParams {
        n: 400,
        phi: 0.64,
        stages: 20,
        sweeps: 100,
        aspect: 0.5,
        ..PackingParams::default()
    };
    let col = confined_column(&params, 1.0).unwrap();
    let Domain::PeriodicXY { width_x, width_y } = col.domain else {
        panic!("{:?}", col.domain)
    };
    assert_eq!((width_x, width_y), (col.width, col.width));
    assert!(
        (col.height / col.width - 2.0).abs() < 1e-9,
        "aspect W / H = 0.5"
    );
    let g = col.particles.groups();
    for want in [Group::Bottom, Group::Top, Group::Free] {
        assert!(g.contains(&want), "{want:?}");
    }
    let sim = Simulation::builder(col.particles.clone())
        .domain(col.domain)
        .contacts(col.bonds.clone())
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0).unwrap())
        .build()
        .unwrap();
    let c = sim.contacts();
    assert_eq!(c.len(), col.bonds.len());
    let longest = (0..c.len())
        .map(|q| c.lengths()[q] / c.touching()[q])
        .fold(0.0, f64::max);
    assert!(longest <= 1.0 + params.bond_gap + 1e-9, "{longest}");
    assert!(matches!(
        confined_column(&params, 10.0),
        Err(Error::OutOfRange { .. })
    ));
}
