//! Real particle data in (`viscodem::import`): CSV and LAMMPS data files against known
//! values, and the peer benchmark's specimen run through viscodem against the LAMMPS
//! height in ../shared/peers/README.md.

use glam::{DVec2, DVec3};
use viscodem::contact::{ContactRule, Raw};
use viscodem::import::{read_csv, read_lammps_data, read_lammps_data_file, CsvOptions, LammpsMass};
use viscodem::integrate::Explicit;
use viscodem::loading::GroupForce;
use viscodem::measure::platen_height;
use viscodem::{Error, Group, ParticleStorage, Particles, Simulation, D2, D3};

const PI: f64 = std::f64::consts::PI;

/// Positional columns, a header in another order with diameters, groups by name and by
/// number, comments and blank lines; masses `rho pi r^2` (disks) and `rho 4/3 pi r^3`.
#[test]
fn csv_reads_positions_radii_groups_and_masses() {
    let text = "# segmented grains\n0, 0, 0.5\n1.0, 0.0, 0.25, top\n\n2;0;0.5;1\n";
    let d2 = read_csv::<D2>(text, CsvOptions { density: 2.0 }).unwrap();
    let p = &d2.particles;
    assert_eq!(
        p.positions(),
        &[DVec2::ZERO, DVec2::new(1.0, 0.0), DVec2::new(2.0, 0.0)]
    );
    assert_eq!(p.radii(), &[0.5, 0.25, 0.5]);
    assert_eq!(p.groups(), &[Group::Free, Group::Top, Group::Bottom]);
    for g in Group::ALL {
        assert_eq!(Group::from_name(g.name()), Some(g));
        assert_eq!(Group::from_name(&g.name().to_uppercase()), Some(g));
        assert_eq!(Group::from_name(&g.index().to_string()), Some(g));
    }
    assert_eq!(Group::from_name("sideways"), None);
    assert!((p.masses()[1] - 2.0 * PI * 0.0625).abs() < 1e-15);
    assert_eq!(d2.ids, vec![1, 2, 3]);
    assert!(d2.bonds.is_none() && d2.bounds.is_none());

    let text = "diameter z y x group\n1.0 0.5 0.25 3.0 free\n0.5 2 0 0 2\n";
    let d3 = read_csv::<D3>(text, CsvOptions { density: 917.0 }).unwrap();
    let p = &d3.particles;
    assert_eq!(
        p.positions(),
        &[DVec3::new(3.0, 0.25, 0.5), DVec3::new(0.0, 0.0, 2.0)]
    );
    assert_eq!(p.radii(), &[0.5, 0.25]);
    assert_eq!(p.groups(), &[Group::Free, Group::Top]);
    assert!((p.masses()[0] / (917.0 * 4.0 / 3.0 * PI * 0.125) - 1.0).abs() < 1e-15);
}

/// Each bad CSV is refused with the line it is on.
#[test]
fn bad_csv_is_refused_with_its_line() {
    let opts = CsvOptions::default();
    for (text, line, says) in [
        ("0,0,0.5\n1,0,abc\n", 2, "not a number"),
        ("0,0,0.5\n1,0\n", 2, "columns"),
        ("x,y,q\n0,0,1\n", 1, "header column `q`"),
        ("x,r\n0,1\n", 1, "no column `y`"),
        ("x,y,r,d\n0,0,1,2\n", 1, "exactly one"),
        ("0,0,0.5,sideways\n", 1, "group"),
        ("\n\n0,0,-0.5\n", 3, "not positive"),
        ("0,0,inf\n", 1, "not finite"),
    ] {
        match read_csv::<D2>(text, opts) {
            Err(Error::Parse {
                line: l, message, ..
            }) => {
                assert_eq!(l, line, "{text:?}: {message}");
                assert!(message.contains(says), "{text:?}: {message}");
            }
            other => panic!("{text:?}: {other:?}"),
        }
    }
    assert!(matches!(
        read_csv::<D2>("# nothing\n", opts),
        Err(Error::Empty { .. })
    ));
    assert!(matches!(
        read_csv::<D2>("0,0,0.5\n0,0,0.5\n", opts),
        Err(Error::CoincidentCentres { .. } | Error::InvalidParticle { .. })
    ));
    assert!(read_csv::<D2>("0,0,0.5\n", CsvOptions { density: -1.0 }).is_err());
}

/// A LAMMPS file with velocities, bonds, a Masses section and atoms out of id order:
/// sorted by id, masses from the density (`4/3 pi r^3 rho`) or one for all, bonds with
/// touching distance `a_i + a_j`, the box.
#[test]
fn lammps_data_reads_atoms_velocities_and_bonds() {
    let text = "test\n\n3 atoms\n2 bonds\n1 atom types\n1 bond types\n\n0 4 xlo xhi\n-1 1 ylo yhi\n-2 2 zlo zhi\n\nMasses\n\n1 1.0\n\nAtoms # sphere\n\n3 1 1.0 2.0 2.0 0.0 0.5\n1 1 1.0 2.0 0.0 0.0 0.5 0 0 0\n2 1 0.5 2.0 1.0 0.0 0.5\n\nVelocities\n\n2 0.1 0.2 0.3 0 0 0\n\nBonds\n\n1 1 1 2\n2 1 2 3\n";
    let d = read_lammps_data::<D3>(text, LammpsMass::FromDensity).unwrap();
    let p = &d.particles;
    assert_eq!(d.ids, vec![1, 2, 3]);
    assert_eq!(p.positions()[2], DVec3::new(2.0, 0.0, 0.5));
    assert_eq!(p.radii(), &[0.5, 0.25, 0.5]);
    assert_eq!(p.velocities()[1], DVec3::new(0.1, 0.2, 0.3));
    assert!((p.masses()[0] - 2.0 * 4.0 / 3.0 * PI * 0.125).abs() < 1e-15);
    let b = d.bonds.unwrap();
    assert_eq!((b.first(), b.second()), (&[0u32, 1][..], &[1u32, 2][..]));
    assert_eq!(b.touching(), &[0.75, 0.75]);
    assert_eq!(d.bounds, Some([(0.0, 4.0), (-1.0, 1.0), (-2.0, 2.0)]));
    let each = read_lammps_data::<D3>(text, LammpsMass::Each(1.5)).unwrap();
    assert_eq!(each.particles.masses(), &[1.5; 3]);
}

/// Each bad LAMMPS file is refused with the line it is on.
#[test]
fn bad_lammps_data_is_refused_with_its_line() {
    let head = "t\n\n2 atoms\n\nAtoms\n\n";
    for (text, line, says) in [
        (
            format!("{head}1 1 1 1 0 0 0\n2 1 1 1 1.5 0\n"),
            8,
            "columns",
        ),
        (
            format!("{head}1 1 1 1 0 0 0\n2 1 x 1 1.5 0 0\n"),
            8,
            "not a number",
        ),
        (
            format!("{head}1 1 1 1 0 0 0\n2 1 1 1 1.5 0 0.2\n"),
            8,
            "z = 0.2",
        ),
        (
            format!("{head}1 1 1 1 0 0 0\n2 1 0 1 1.5 0 0\n"),
            8,
            "positive",
        ),
        (format!("{head}1 1 1 1 0 0 0\n"), 7, "declares 2 atoms"),
        (
            format!("{head}1 1 1 1 0 0 0\n1 1 1 1 1.5 0 0\n"),
            8,
            "twice",
        ),
        (
            "t\n\n1 atoms\n\nAtoms # atomic\n\n1 1 0 0 0\n".to_string(),
            5,
            "atom style `atomic`",
        ),
        (
            format!("{head}1 1 1 1 0 0 0\n2 1 1 1 1.5 0 0\n\nAngles\n\n1 1 1 2 3\n"),
            10,
            "section `Angles`",
        ),
        (
            format!("{head}1 1 1 1 0 0 0\n2 1 1 1 1.5 0 0\n\nBonds\n\n1 1 1 9\n"),
            12,
            "unknown atom 9",
        ),
        (
            format!("{head}1 1 1 1 0 0 0\n2 1 1 1 1.5 0 0\n\nBonds\n\n1 1 1 1\n"),
            12,
            "itself",
        ),
    ] {
        match read_lammps_data::<D2>(&text, LammpsMass::FromDensity) {
            Err(Error::Parse {
                line: l, message, ..
            }) => {
                assert_eq!(l, line, "{text:?}: {message}");
                assert!(message.contains(says), "{text:?}: {message}");
            }
            other => panic!("{text:?}: {other:?}"),
        }
    }
    assert!(matches!(
        read_lammps_data::<D2>("t\n\n0 atoms\n", LammpsMass::FromDensity),
        Err(Error::Empty { .. })
    ));
    assert!(read_lammps_data::<D2>(head, LammpsMass::Each(0.0)).is_err());
}

/// The peer benchmark's specimen (`../shared/peers/gen_lattice.py 32 33`, kept as
/// tests/data/hex-1056.data) run as the LAMMPS deck runs it: masses 1 (`set group all
/// mass 1.0`), rows within 0.3 of the extreme centres pulled by `F = 2e-6` each, a
/// dashpot `eta_hat = 1` while the disks overlap (break ratio 0, forming on touch, skin
/// 0.2 of a diameter: `neighbor 0.2`), explicit steps of 0.01, 2000 of them. The README's
/// cross-check: height 27.158803 at the start and 27.159002279 after (LAMMPS `gran/hooke`
/// and `granular`, LIGGGHTS alike). The 1e-8 spring LAMMPS adds changes a force by at most
/// 2e-10 against 2e-6 and the schemes differ (velocity Verlet there): 1e-6 of the height
/// is 14 % of the extension, and the run agrees far closer.
#[test]
fn peer_specimen_matches_the_lammps_height() {
    let d = read_lammps_data_file::<D2>(
        concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/hex-1056.data"),
        LammpsMass::Each(1.0),
    )
    .unwrap();
    assert_eq!(d.particles.len(), 1056);
    assert!(d.bonds.is_none());
    let x = d.particles.positions();
    let (ymin, ymax) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.y), hi.max(p.y))
        });
    let groups: Vec<Group> = x
        .iter()
        .map(|p| {
            if p.y > ymax - 0.3 {
                Group::Top
            } else if p.y < ymin + 0.3 {
                Group::Bottom
            } else {
                Group::Free
            }
        })
        .collect();
    let p = Particles::new(
        x.to_vec(),
        d.particles.velocities().to_vec(),
        d.particles.radii().to_vec(),
        d.particles.masses().to_vec(),
        groups,
    )
    .unwrap();
    let (h0, _) =
        platen_height::<D2>(p.positions(), p.velocities(), p.masses(), p.groups()).unwrap();
    assert!((h0 - 27.158803).abs() < 1e-6, "{h0}");
    let f = 2e-6;
    let mut sim = Simulation::builder(p)
        .rule(ContactRule {
            form_on_touch: true,
            break_ratio: Some(0.0),
            skin: 0.4,
        })
        .law(Raw::constant(1.0).unwrap())
        .integrator(Explicit::fixed(0.01).unwrap())
        .loading(GroupForce::new(Group::Top, DVec2::new(0.0, f)).unwrap())
        .loading(GroupForce::new(Group::Bottom, DVec2::new(0.0, -f)).unwrap())
        .build()
        .unwrap();
    for _ in 0..2000 {
        sim.step().unwrap();
    }
    let p = sim.particles();
    let (h, _) =
        platen_height::<D2>(p.positions(), p.velocities(), p.masses(), p.groups()).unwrap();
    let lammps = 27.159002279;
    eprintln!(
        "height {h:.9} against LAMMPS {lammps}: {:.2e} relative, extension {:.4e} against {:.4e}",
        h / lammps - 1.0,
        h - h0,
        lammps - 27.158803
    );
    assert!((h / lammps - 1.0).abs() < 1e-6);
    // Stronger: the extension itself within 1 % (the README's start is rounded to 1e-6,
    // 0.25 % of it).
    let ext = (h - h0) / (lammps - 27.158803);
    assert!((ext - 1.0).abs() < 0.01, "{ext}");
}
