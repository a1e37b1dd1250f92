//! Specimens: a hexagonal lattice, a disordered dense packing and the paper's specimen.
//!
//! A lattice cannot be corrected by eq. 9 (three bond directions: no per-contact weight
//! makes a deformed lattice's fabric isotropic, model.md section 9); the paper's
//! experiment therefore runs on a disordered packing.

use crate::contact::ContactList;
use crate::error::{positive, Error, Result};
use crate::fabric::FourierPsi;
use crate::grid::PairCache;
use crate::particles::{Group, ParticleStorage, Particles};
use crate::periodic::{Cell, PeriodicAssembly};
use crate::space::{LinearMap, Space, Vector, D2, D3};
use glam::DVec2;

/// SplitMix64: a small, fast, deterministic generator (Steele et al. 2014), so that a
/// specimen is reproducible from its seed on every platform.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// Generator with seed `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// What a specimen is made of: its particles, box and fabric (disks by default; spheres
/// as `Specimen<D3>`, from [`sphere_packing`]).
#[derive(Debug, Clone)]
pub struct Specimen<S: Space = D2> {
    /// The particles, top and bottom rows tagged [`Group::Top`] / [`Group::Bottom`].
    pub particles: Particles<S>,
    /// Box width (m): along x (and y in 3D).
    pub width: f64,
    /// Box height (m): along the loading axis ([`Space::AXIS`]).
    pub height: f64,
    /// Particle radius (m) (the mean radius for polydisperse specimens).
    pub a: f64,
    /// Material density (kg/m^3).
    pub rho: f64,
    /// The initial bond network (sintered contacts): every touching pair, plus for
    /// disordered packings the pairs within the bond gap ([`PackingParams::bond_gap`]).
    pub bonds: ContactList<S>,
}

/// Numbers that describe a specimen.
#[derive(Debug, Clone, PartialEq)]
pub struct SpecimenReport {
    /// Number of particles.
    pub n: usize,
    /// Packing fraction `sum pi a^2 / (W H)` (nominal: overlaps counted twice).
    pub phi: f64,
    /// Mean coordination `2 N_c / N` (contacts: `|r| <= a_i + a_j`).
    pub z: f64,
    /// Particles with fewer than 3 contacts.
    pub rattlers: usize,
    /// Particles in the top and bottom rows.
    pub top: usize,
    /// Particles in the bottom row.
    pub bottom: usize,
    /// Order-2 Fourier estimate of the fabric.
    pub psi: FourierPsi,
    /// Six-fold bond order `|<exp(6 i theta_c)>|` over the contacts: 1 for a perfect
    /// hexagonal crystal, about `1/sqrt(N_c)` for an amorphous packing.
    pub hexatic: f64,
}

impl Specimen {
    /// The same specimen built from other grains: lengths times `length` (e.g. `1e-3` turns
    /// the unit-radius-0.5 paper specimen into 0.5 mm grains), material density `rho`
    /// (kg/m^3, masses `pi a^2 rho`). The bond network is kept.
    pub fn scaled(&self, length: f64, rho: f64) -> Result<Specimen> {
        positive("length scale", length)?;
        positive("material density rho", rho)?;
        let p = &self.particles;
        let x = p.positions().iter().map(|q| *q * length).collect();
        let r: Vec<f64> = p.radii().iter().map(|a| a * length).collect();
        let m = r
            .iter()
            .map(|a| std::f64::consts::PI * a * a * rho)
            .collect();
        let particles = Particles::new(x, p.velocities().to_vec(), r, m, p.groups().to_vec())?;
        let mut bonds = self.bonds.clone();
        bonds.scale_lengths(length);
        Ok(Specimen {
            particles,
            width: self.width * length,
            height: self.height * length,
            a: self.a * length,
            rho,
            bonds,
        })
    }

    /// Measures the specimen.
    pub fn report(&self) -> Result<SpecimenReport> {
        let p = &self.particles;
        let c = &self.bonds;
        let n = p.len();
        let z = c.coordination(n);
        let mut angles = Vec::with_capacity(c.len());
        for k in 0..c.len() {
            let (i, j) = (c.first()[k] as usize, c.second()[k] as usize);
            let r = p.positions()[j] - p.positions()[i];
            angles.push(r.y.atan2(r.x));
        }
        let zbar = 2.0 * c.len() as f64 / n as f64;
        let area: f64 = p.radii().iter().map(|a| std::f64::consts::PI * a * a).sum();
        Ok(SpecimenReport {
            n,
            phi: area / (self.width * self.height),
            z: zbar,
            rattlers: z.iter().filter(|&&k| k < 3).count(),
            top: p.groups().iter().filter(|&&g| g == Group::Top).count(),
            bottom: p.groups().iter().filter(|&&g| g == Group::Bottom).count(),
            psi: FourierPsi::fit(&angles, None, 2, zbar)?,
            hexatic: {
                let (c6, s6) = angles.iter().fold((0.0, 0.0), |(c, s), t| {
                    (c + (6.0 * t).cos(), s + (6.0 * t).sin())
                });
                c6.hypot(s6) / angles.len().max(1) as f64
            },
        })
    }
}

/// Numbers that describe a sphere specimen ([`Specimen::<D3>::report`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SphereReport {
    /// Number of spheres.
    pub n: usize,
    /// Packing fraction `sum 4/3 pi a^3 / (W^2 H)` (nominal: overlaps counted twice).
    pub phi: f64,
    /// Mean coordination `2 N_c / N` over the bond network.
    pub z: f64,
    /// Spheres with fewer than 4 bonds (a sphere needs 4 to be held in 3D).
    pub rattlers: usize,
    /// Spheres in the top row.
    pub top: usize,
    /// Spheres in the bottom row.
    pub bottom: usize,
    /// Order-2 (degrees 0, 2, 4) spherical-harmonic estimate of the fabric.
    pub psi: crate::fabric::SphericalPsi,
    /// Steinhardt's global bond order `Q6` of the bonds
    /// ([`bond_order`](crate::fabric::bond_order)): 0.575 for an FCC crystal, about
    /// `1/sqrt(N_c)` for an amorphous packing.
    pub q6: f64,
}

impl Specimen<D3> {
    /// Measures the sphere specimen.
    pub fn report(&self) -> Result<SphereReport> {
        let p = &self.particles;
        let c = &self.bonds;
        let n = p.len();
        let z = c.coordination(n);
        let x = p.positions();
        let normals: Vec<glam::DVec3> = (0..c.len())
            .map(|k| (x[c.second()[k] as usize] - x[c.first()[k] as usize]).normalize())
            .collect();
        let zbar = 2.0 * c.len() as f64 / n as f64;
        let volume: f64 = p.radii().iter().map(|&a| D3::particle_measure(a)).sum();
        Ok(SphereReport {
            n,
            phi: volume / (self.width * self.width * self.height),
            z: zbar,
            rattlers: z.iter().filter(|&&k| k < 4).count(),
            top: p.groups().iter().filter(|&&g| g == Group::Top).count(),
            bottom: p.groups().iter().filter(|&&g| g == Group::Bottom).count(),
            psi: crate::fabric::SphericalPsi::fit_unit_normals(&normals, 2, zbar)?,
            q6: crate::fabric::bond_order(&normals, 6)?,
        })
    }
}

/// Hexagonal lattice of `nx` x `ny` disks of radius `a` at centre spacing `spacing`
/// (`< 2a`: neighbours overlap and are in contact), rows alternately shifted by half a
/// spacing, centres jittered uniformly by `+-jitter` (seeded). Bottom and top rows are
/// tagged for loading. This is the peer benchmark scene with `a = 0.5`,
/// `spacing = 0.98`, `jitter = 0.002`.
pub fn hex_lattice(
    nx: usize,
    ny: usize,
    a: f64,
    spacing: f64,
    rho: f64,
    jitter: f64,
    seed: u64,
) -> Result<Specimen> {
    positive("particle radius a", a)?;
    positive("lattice spacing", spacing)?;
    positive("material density rho", rho)?;
    if !(jitter.is_finite() && jitter >= 0.0 && jitter < 0.25 * spacing) {
        return Err(Error::OutOfRange {
            what: "lattice jitter",
            value: jitter,
            range: "[0, spacing/4)",
        });
    }
    crate::error::at_least_one("lattice columns nx", nx)?;
    if ny < 2 {
        return Err(Error::InvalidCount {
            what: "lattice rows ny",
            value: ny,
            requirement: ">= 2",
        });
    }
    let mut rng = SplitMix64::new(seed);
    let dy = spacing * 3f64.sqrt() / 2.0;
    let n = crate::memory::count_product("lattice particles nx * ny", &[nx, ny])?;
    crate::memory::check_particles("a hexagonal lattice", n, 2)?;
    let mut x = crate::memory::reserved("lattice positions", n)?;
    let mut g = crate::memory::reserved("lattice groups", n)?;
    for row in 0..ny {
        for col in 0..nx {
            let shift = if row % 2 == 1 { 0.5 * spacing } else { 0.0 };
            let j = DVec2::new(rng.uniform() - 0.5, rng.uniform() - 0.5) * (2.0 * jitter);
            x.push(DVec2::new(a + col as f64 * spacing + shift, a + row as f64 * dy) + j);
            g.push(if row == 0 {
                Group::Bottom
            } else if row == ny - 1 {
                Group::Top
            } else {
                Group::Free
            });
        }
    }
    let width = (nx as f64 - 0.5) * spacing + 2.0 * a;
    let height = (ny - 1) as f64 * dy + 2.0 * a;
    let particles = Particles::uniform(x, a, rho, g)?;
    let bonds = ContactList::detect(particles.positions(), particles.radii())?;
    Ok(Specimen {
        particles,
        width,
        height,
        a,
        rho,
        bonds,
    })
}

/// Parameters of [`disordered_packing`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(remote = "Self", deny_unknown_fields))]
pub struct PackingParams {
    /// Number of disks.
    pub n: usize,
    /// Mean radius `a` (m).
    pub a: f64,
    /// Material density (kg/m^3).
    pub rho: f64,
    /// Box width / height.
    pub aspect: f64,
    /// Final nominal packing fraction.
    pub phi: f64,
    /// Seed of the random placement and radii.
    pub seed: u64,
    /// Compression stages from `phi = 0.5` to `phi` (default 40).
    pub stages: usize,
    /// Overlap-relaxation sweeps per stage (default 400).
    pub sweeps: usize,
    /// Radii uniform in `a (1 +- polydispersity)`. Equal disks (0) crystallise into
    /// hexagonal grains when compressed slowly: a few percent of size spread keeps the
    /// packing amorphous.
    pub polydispersity: f64,
    /// Sintered necks bridge small gaps: pairs with `d <= (a_i + a_j)(1 + bond_gap)` are
    /// bonded initially. An amorphous frictionless packing near `phi = 0.9` has only
    /// `Z ~ 4.7-4.9` touching contacts (`Z - 4 ~ sqrt(phi - phi_c)`); a gap of a few
    /// percent gives the `Z > 5.2` of well-sintered snow without crystallising it.
    pub bond_gap: f64,
}

impl PackingParams {
    /// The paper specimen's parameters: 1056 disks, `a = 0.5`, mass of a mean disk 1,
    /// square box, `phi = 0.92`, 15 % size spread, seed 1 ([`Default`]; the registry's
    /// defaults for a `"packing"` specimen's keys are read from here).
    pub const DEFAULT: Self = Self {
        n: 1056,
        a: 0.5,
        rho: 1.0 / (std::f64::consts::PI * 0.25),
        aspect: 1.0,
        phi: 0.92,
        seed: 1,
        stages: 40,
        sweeps: 400,
        polydispersity: 0.15,
        bond_gap: 0.05,
    };
}

impl Default for PackingParams {
    /// [`PackingParams::DEFAULT`].
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// A disordered dense packing of disks in a box, deterministic from the seed.
///
/// Algorithm (compression with overlap relaxation): disks with radii uniform in
/// `a (1 +- polydispersity)` are placed uniformly at random in a box at packing fraction
/// 0.5; the box and the centres are then shrunk affinely in `stages` steps to the target
/// `phi`, and after each step the overlaps are relaxed by `sweeps` heavy-ball descent
/// sweeps on the harmonic overlap energy `sum (a_i + a_j - d)^2 / 2` (pairs and the
/// four walls). Above jamming (about 0.84 for disks) the overlaps cannot vanish: every
/// pair with `d <= a_i + a_j` is a contact. The disks whose centre lies within `2 a` of
/// the top or bottom wall are tagged for loading.
pub fn disordered_packing(p: &PackingParams) -> Result<Specimen> {
    packing_in_box::<D2>(p)
}

/// A disordered dense packing of spheres in a box, deterministic from the seed: the
/// algorithm of [`disordered_packing`] in 3D (a box of width `W` along x and y and height
/// `H = W / aspect` along z, shrunk from packing fraction 0.3; spheres jam near 0.64, so a
/// target `phi` of 0.64-0.70 is what a dense sphere packing means; `n` spheres of radii
/// uniform in `a (1 +- polydispersity)`, masses `4/3 pi a^3 rho`). The spheres whose
/// centre lies within `2 a` of the top or bottom face (along z) are tagged for loading.
pub fn sphere_packing(p: &PackingParams) -> Result<Specimen<D3>> {
    packing_in_box::<D3>(p)
}

impl PackingParams {
    /// Checks the parameters as the walled generators do ([`disordered_packing`],
    /// [`sphere_packing`]; the periodic ones also need `n >= 16`).
    ///
    /// Errors: a radius, density or aspect ratio that is not finite and positive, a
    /// packing fraction outside `(0.5, 1)`, a polydispersity outside `[0, 0.9)`, a bond gap
    /// outside `[0, 0.5)`, fewer than 4 particles, no stage or no sweep.
    pub fn validate(&self) -> Result<()> {
        positive("particle radius a", self.a)?;
        positive("material density rho", self.rho)?;
        positive("aspect ratio", self.aspect)?;
        check_packing(self.phi, self.polydispersity, self.bond_gap)?;
        if self.n < 4 {
            return Err(Error::InvalidCount {
                what: "packing particles n",
                value: self.n,
                requirement: ">= 4",
            });
        }
        check_stages(self.stages, self.sweeps)
    }
}

/// The walled packing generator in any dimension (the docs of [`disordered_packing`]).
fn packing_in_box<S: Space>(p: &PackingParams) -> Result<Specimen<S>> {
    p.validate()?;
    crate::memory::check_particles("a packing", p.n, S::DIM)?;
    let a = p.a;
    let d = S::DIM;
    // The linear scale of a measure ratio: square root in 2D, cube root in 3D.
    let root = |v: f64| if d == 2 { v.sqrt() } else { v.cbrt() };
    let mut rng = SplitMix64::new(p.seed);
    let mut radii = crate::memory::reserved::<f64>("packing radii", p.n)?;
    radii.extend((0..p.n).map(|_| a * (1.0 + p.polydispersity * (2.0 * rng.uniform() - 1.0))));
    let solid: f64 = radii.iter().map(|&r| S::particle_measure(r)).sum();
    let measure_final = solid / p.phi;
    // Widths along the lateral axes (x; x and y in 3D) and the height along S::AXIS.
    let (w_final, h_final) = if d == 2 {
        (
            (measure_final * p.aspect).sqrt(),
            (measure_final / p.aspect).sqrt(),
        )
    } else {
        let w = (measure_final * p.aspect).cbrt();
        (w, w / p.aspect)
    };
    let extent = |k: usize| if k == S::AXIS { h_final } else { w_final };
    let phi0 = if d == 2 { 0.5 } else { 0.3 };
    let mut scale = root(p.phi / phi0);
    let mut x: Vec<S::Vector> = radii
        .iter()
        .map(|&r| {
            let mut q = S::Vector::ZERO;
            for k in 0..d {
                q.set(k, r + rng.uniform() * (extent(k) * scale - 2.0 * r));
            }
            q
        })
        .collect();
    let mut pairs = PairCache::<S>::new();
    let mut disp = crate::memory::filled("packing displacements", p.n, S::Vector::ZERO)?;
    let mut vel = crate::memory::filled("packing velocities", p.n, S::Vector::ZERO)?;
    let rmax = radii.iter().cloned().fold(0.0, f64::max);
    for stage in 1..=p.stages {
        let (phi, sweeps) = stage_schedule(p, phi0, stage);
        let new_scale = root(p.phi / phi);
        let f = new_scale / scale;
        x.iter_mut().for_each(|q| *q *= f);
        scale = new_scale;
        vel.fill(S::Vector::ZERO);
        for _ in 0..sweeps {
            disp.fill(S::Vector::ZERO);
            pairs.for_each_near(&x, 2.0 * rmax, |i, j, d2| {
                overlap_push(&mut disp, i, j, x[j] - x[i], d2, radii[i] + radii[j]);
            });
            for (((q, dq), u), &r) in x
                .iter_mut()
                .zip(disp.iter())
                .zip(vel.iter_mut())
                .zip(&radii)
            {
                let mut dv = *dq;
                for k in 0..d {
                    let (qk, wk) = (q.get(k), extent(k) * scale);
                    dv.set(
                        k,
                        dv.get(k) + ((r - qk).max(0.0) - (qk - (wk - r)).max(0.0)),
                    );
                }
                *q += heavy_ball(u, dv);
            }
        }
    }
    let ax = S::AXIS;
    let groups = x
        .iter()
        .map(|q| {
            if q.get(ax) >= h_final - ROW * a {
                Group::Top
            } else if q.get(ax) <= ROW * a {
                Group::Bottom
            } else {
                Group::Free
            }
        })
        .collect();
    let n = x.len();
    let masses = radii
        .iter()
        .map(|&r| S::particle_measure(r) * p.rho)
        .collect();
    let particles = Particles::new(x, vec![S::Vector::ZERO; n], radii, masses, groups)?;
    let bonds =
        ContactList::detect_within(particles.positions(), particles.radii(), 1.0 + p.bond_gap)?;
    Ok(Specimen {
        particles,
        width: w_final,
        height: h_final,
        a,
        rho: p.rho,
        bonds,
    })
}

/// The range checks shared by the walled and the periodic packing generators.
pub(crate) fn check_packing(phi: f64, polydispersity: f64, bond_gap: f64) -> Result<()> {
    if !(phi > 0.5 && phi < 1.0) {
        return Err(Error::OutOfRange {
            what: "target packing fraction",
            value: phi,
            range: "(0.5, 1)",
        });
    }
    if !(0.0..0.9).contains(&polydispersity) {
        return Err(Error::OutOfRange {
            what: "polydispersity",
            value: polydispersity,
            range: "[0, 0.9)",
        });
    }
    if !(0.0..0.5).contains(&bond_gap) {
        return Err(Error::OutOfRange {
            what: "bond gap",
            value: bond_gap,
            range: "[0, 0.5)",
        });
    }
    Ok(())
}

/// The packing fraction and the number of relaxation sweeps of stage `stage` of the
/// compression schedule shared by both packing generators: `phi` grows linearly from
/// `phi0` to the target over `stages` stages, and the last stage relaxes four times as long.
pub(crate) fn stage_schedule(p: &PackingParams, phi0: f64, stage: usize) -> (f64, usize) {
    let phi = phi0 + (p.phi - phi0) * stage as f64 / p.stages as f64;
    let sweeps = if stage == p.stages {
        4 * p.sweeps
    } else {
        p.sweeps
    };
    (phi, sweeps)
}

/// One overlapping pair's push in the overlap relaxation of both packing generators:
/// branch `r` from `i` to `j` (squared length `d2`), touching distance `t`; each moves by
/// the overlap along the branch.
///
/// Written without a branch: a pair that does not overlap (or coincident centres) adds
/// `n * 0`, an exact zero, which leaves every sum the same bits (the displacements start
/// at `+0`, and sums from `+0` never reach `-0`, the one value a zero could change).
#[inline]
pub(crate) fn overlap_push<V: Vector>(disp: &mut [V], i: usize, j: usize, r: V, d2: f64, t: f64) {
    let hit = d2 < t * t && d2 > 0.0;
    // Not overlapping: `d = t`, so the push `t - d` is `+0` and `n` finite.
    let d = if hit { d2.sqrt() } else { t };
    let n = r / d;
    disp[i] -= n * (t - d);
    disp[j] += n * (t - d);
}

/// The heavy-ball step of the overlap relaxation: momentum 0.8, step 0.1 (stable for up
/// to about 9 unit-stiffness overlaps per disk); returns the new velocity.
#[inline]
pub(crate) fn heavy_ball<V: Vector>(v: &mut V, d: V) -> V {
    *v = *v * 0.8 + d * 0.1;
    *v
}

/// Checks the relaxation stage count of a packing generator.
pub(crate) fn check_stages(stages: usize, sweeps: usize) -> Result<()> {
    crate::error::at_least_one("packing compression stages", stages)?;
    if sweeps == 0 {
        return Err(Error::InvalidCount {
            what: "packing relaxation sweeps per stage",
            value: sweeps,
            requirement: ">= 1 (without relaxation the disks overlap)",
        });
    }
    Ok(())
}

/// Depth of the loading rows: centres within `ROW * a` of the top or bottom wall.
const ROW: f64 = 2.0;

/// The paper's specimen: 1056 disks (`a = 0.5 +- 15 %`, mean mass 1), disordered, in a
/// square box at nominal packing fraction 0.92, top and bottom rows tagged for loading
/// ([`PackingParams::default`]).
pub fn paper_specimen() -> Result<Specimen> {
    disordered_packing(&PackingParams::default())
}

/// The peer benchmark scene of `../shared/peers` (LAMMPS, LIGGGHTS, Yade decks): a
/// hexagonal lattice of `N` disks (`N` one of 1056 = 32 x 33, 10,000, 99,856 = 316 x 316,
/// 1,000,000), `a = 0.5`, mass 1, spacing 0.98, jitter 0.002 (seed 12345), bottom and top
/// rows tagged.
pub fn peer_lattice(n: usize) -> Result<Specimen> {
    let (nx, ny) = match n {
        1056 => (32, 33),
        10_000 => (100, 100),
        99_856 => (316, 316),
        1_000_000 => (1000, 1000),
        _ => {
            return Err(Error::OutOfRange {
                what: "peer lattice size",
                value: n as f64,
                range: "{1056, 10000, 99856, 1000000}",
            })
        }
    };
    hex_lattice(
        nx,
        ny,
        0.5,
        0.98,
        1.0 / (std::f64::consts::PI * 0.25),
        0.002,
        12345,
    )
}

/// A face-centred cubic lattice of `4 nx ny nz` spheres of radius `a` (`nx x ny x nz`
/// cubic cells of edge `spacing sqrt 2`, four spheres each), nearest-neighbour centre
/// distance `spacing` (`< 2a`: the 12 neighbours overlap and are bonded), masses
/// `4/3 pi a^3 rho`, centres jittered uniformly by `+-jitter` (seeded). The layers of
/// centres within `0.3 spacing` of the lowest and the highest z are tagged
/// [`Group::Bottom`] / [`Group::Top`]. The 3D peer scene (`gen_fcc.py`) with `a = 0.5`,
/// `spacing = 0.98`, `jitter = 0.002`, mass 1.
///
/// Errors: a zero cell count, a spacing not in `(0, 2a)`, a jitter that is negative or
/// not below a quarter of the overlap.
#[allow(clippy::too_many_arguments)]
pub fn fcc_lattice(
    nx: usize,
    ny: usize,
    nz: usize,
    a: f64,
    spacing: f64,
    rho: f64,
    jitter: f64,
    seed: u64,
) -> Result<Specimen<D3>> {
    use glam::DVec3;
    positive("sphere radius a", a)?;
    positive("material density rho", rho)?;
    for (what, v) in [
        ("FCC cells along x", nx),
        ("FCC cells along y", ny),
        ("FCC cells along z", nz),
    ] {
        if v == 0 {
            return Err(Error::InvalidCount {
                what,
                value: v,
                requirement: ">= 1",
            });
        }
    }
    if !(spacing > 0.0 && spacing < 2.0 * a) {
        return Err(Error::OutOfRange {
            what: "FCC nearest-neighbour spacing",
            value: spacing,
            range: "(0, 2a): neighbours must overlap to be bonded",
        });
    }
    if !(jitter >= 0.0 && jitter < 0.25 * (2.0 * a - spacing)) {
        return Err(Error::OutOfRange {
            what: "FCC jitter",
            value: jitter,
            range: "[0, (2a - spacing) / 4)",
        });
    }
    let c = spacing * 2f64.sqrt();
    let basis = [
        (0.0, 0.0, 0.0),
        (0.5, 0.5, 0.0),
        (0.5, 0.0, 0.5),
        (0.0, 0.5, 0.5),
    ];
    let mut rng = SplitMix64::new(seed);
    let n = crate::memory::count_product("FCC particles 4 nx ny nz", &[4, nx, ny, nz])?;
    crate::memory::check_particles("an FCC lattice", n, 3)?;
    let mut x = crate::memory::reserved("FCC positions", n)?;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                for (bx, by, bz) in basis {
                    let mut q = DVec3::new(i as f64 + bx, j as f64 + by, k as f64 + bz) * c;
                    for d in 0..3 {
                        q[d] += jitter * (2.0 * rng.uniform() - 1.0);
                    }
                    x.push(q);
                }
            }
        }
    }
    let (zlo, zhi) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), q| {
            (l.min(q.z), h.max(q.z))
        });
    let groups = x
        .iter()
        .map(|q| {
            if q.z <= zlo + 0.3 * spacing {
                Group::Bottom
            } else if q.z >= zhi - 0.3 * spacing {
                Group::Top
            } else {
                Group::Free
            }
        })
        .collect();
    let n = x.len();
    let particles = Particles::<D3>::new(
        x,
        vec![DVec3::ZERO; n],
        vec![a; n],
        vec![D3::particle_measure(a) * rho; n],
        groups,
    )?;
    let bonds = ContactList::detect_within(particles.positions(), particles.radii(), 1.0)?;
    Ok(Specimen {
        particles,
        width: nx as f64 * c,
        height: nz as f64 * c,
        a,
        rho,
        bonds,
    })
}

/// The 3D peer scene: `fcc_lattice` of 108,000 (`30^3` cells) or 1,000,188 (`63^3`)
/// spheres, `a = 0.5`, mass 1, spacing 0.98, jitter 0.002, seed 12345.
pub fn peer_fcc(n: usize) -> Result<Specimen<D3>> {
    let k = match n {
        108_000 => 30,
        1_000_188 => 63,
        _ => {
            return Err(Error::OutOfRange {
                what: "3D peer lattice size",
                value: n as f64,
                range: "{108000, 1000188}",
            })
        }
    };
    fcc_lattice(
        k,
        k,
        k,
        0.5,
        0.98,
        1.0 / D3::particle_measure(0.5),
        0.002,
        12345,
    )
}

/// A periodic packing cut open along its loading axis (y for disks, z for spheres) into
/// a layer between bonded platens, periodic along the other axes: the disks' simple-shear
/// layer of the second test (docs/measured-response.md, [`shear_layer`]) and the spheres'
/// laterally confined column of real snow ([`confined_column`]).
#[derive(Debug, Clone)]
pub struct PeriodicLayer<S: Space = D2> {
    /// The particles: those within `platen` mean diameters of the bottom and the top
    /// tagged [`Group::Bottom`] / [`Group::Top`] (the platens), the rest free.
    pub particles: Particles<S>,
    /// The bonds: the periodic packing's contacts through the lateral images kept (with
    /// their minimum image), those through the images along the loading axis dropped.
    pub bonds: ContactList<S>,
    /// The domain to run it in: [`crate::Domain::PeriodicX`] with the cell's width for
    /// disks, [`crate::Domain::PeriodicXY`] with its widths along x and y for spheres.
    pub domain: crate::Domain<S>,
    /// The period along x (m).
    pub width: f64,
    /// The layer's height (m): the periodic cell's along the loading axis.
    pub height: f64,
}

/// The disks' simple-shear layer ([`PeriodicLayer`] in 2D; its name before the
/// spheres' column shared it).
pub type ShearLayer = PeriodicLayer<D2>;

/// A periodic packing of `p` (a square cell) cut open along y into a layer periodic along
/// x ([`ShearLayer`]), platens `platen` mean diameters thick.
///
/// Errors: those of [`periodic_packing`] and [`periodic_layer`].
pub fn shear_layer(p: &PackingParams, platen: f64) -> Result<ShearLayer> {
    positive("platen thickness (mean diameters)", platen)?;
    periodic_layer(&periodic_packing(p)?, platen)
}

/// A periodic sphere packing of `p` (a cell `W x W x W / aspect`) cut open along z into a
/// column periodic along x and y between bonded platens `platen` mean diameters thick: a
/// laterally confined layer (oedometric, the settling snowpack of model.md section 6).
///
/// Errors: those of [`periodic_sphere_packing`] and [`periodic_layer`].
pub fn confined_column(p: &PackingParams, platen: f64) -> Result<PeriodicLayer<D3>> {
    positive("platen thickness (mean diameters)", platen)?;
    periodic_layer(&periodic_sphere_packing(p)?, platen)
}

/// A periodic assembly with a rectangular cell cut open along its loading axis
/// ([`Space::AXIS`]) into a [`PeriodicLayer`], platens `platen` mean diameters thick: the
/// bonds through an image along the loading axis are dropped, the others kept.
///
/// Errors: a platen thickness that is not finite and positive, or that leaves no free
/// particle; [`Error::UnsupportedEffect`] for a cell that is not rectangular.
pub fn periodic_layer<S: Space>(
    cell: &crate::periodic::PeriodicAssembly<S>,
    platen: f64,
) -> Result<PeriodicLayer<S>> {
    positive("platen thickness (mean diameters)", platen)?;
    // A rectangular cell: its widths are its diagonal.
    let h = cell.cell().matrix();
    let sheared = (0..S::DIM).any(|i| (0..S::DIM).any(|j| i != j && h.entry(i, j) != 0.0));
    if sheared {
        return Err(Error::UnsupportedEffect {
            effect: "cutting a sheared cell into a layer",
            engine: "scene::periodic_layer",
            hint: "cut a rectangular cell (a fresh periodic packing)",
        });
    }
    let (width, height) = (h.entry(0, 0), h.entry(S::AXIS, S::AXIS));
    let x = cell.positions();
    let r = cell.radii().to_vec();
    let d = 2.0 * r.iter().sum::<f64>() / r.len() as f64;
    let groups: Vec<Group> = x
        .iter()
        .map(|q| {
            let z = q.get(S::AXIS);
            if z < platen * d {
                Group::Bottom
            } else if z > height - platen * d {
                Group::Top
            } else {
                Group::Free
            }
        })
        .collect();
    if !groups.contains(&Group::Free) {
        return Err(Error::OutOfRange {
            what: "platen thickness (mean diameters)",
            value: platen,
            range: "less than half the layer's height",
        });
    }
    let mut bonds = ContactList::<S>::empty();
    let c = cell.contacts();
    for (k, s) in cell.shifts().iter().enumerate() {
        if s.as_ref()[S::AXIS] == 0 {
            bonds.push(
                c.first()[k] as usize,
                c.second()[k] as usize,
                c.touching()[k],
            )?;
        }
    }
    let domain = match S::DIM {
        2 => crate::Domain::PeriodicX { width },
        _ => crate::Domain::PeriodicXY {
            width_x: width,
            width_y: h.entry(1, 1),
        },
    };
    let n = x.len();
    let particles = Particles::new(
        x,
        vec![S::Vector::ZERO; n],
        r,
        cell.masses().to_vec(),
        groups,
    )?;
    Ok(PeriodicLayer {
        particles,
        bonds,
        domain,
        width,
        height,
    })
}

/// [`PackingParams`]' fields.
/// A hexagonal lattice of equal disks in a periodic cell of `nx x ny` lattice sites
/// (`ny` even), spacing `spacing` (m), radius `a`, density `rho`, bonded to its six
/// nearest neighbours: a Bravais lattice, which deforms affinely (relaxed = affine).
///
/// Errors: `nx < 3`, odd or `< 4` `ny`, a spacing below `2a` times 0.5 or non-positive
/// parameters.
pub fn periodic_hex_lattice(
    nx: usize,
    ny: usize,
    a: f64,
    spacing: f64,
    rho: f64,
) -> Result<PeriodicAssembly> {
    positive("particle radius a", a)?;
    positive("lattice spacing", spacing)?;
    positive("material density rho", rho)?;
    if nx < 3 {
        return Err(Error::InvalidCount {
            what: "periodic lattice columns nx",
            value: nx,
            requirement: ">= 3",
        });
    }
    if ny < 4 || ny % 2 == 1 {
        return Err(Error::InvalidCount {
            what: "periodic lattice rows ny",
            value: ny,
            requirement: "even and >= 4",
        });
    }
    let dy = spacing * 3f64.sqrt() / 2.0;
    let cell = Cell::rectangle(nx as f64 * spacing, ny as f64 * dy)?;
    let n = crate::memory::count_product("periodic lattice particles nx * ny", &[nx, ny])?;
    crate::memory::check_particles("a periodic hexagonal lattice", n, 2)?;
    let mut x = crate::memory::reserved("lattice positions", n)?;
    for row in 0..ny {
        for col in 0..nx {
            let shift = if row % 2 == 1 { 0.5 * spacing } else { 0.0 };
            x.push(DVec2::new(
                (col as f64 + 0.25) * spacing + shift,
                (row as f64 + 0.5) * dy,
            ));
        }
    }
    let n = x.len();
    let m = std::f64::consts::PI * a * a * rho;
    let mut asm = PeriodicAssembly::new(cell, &x, vec![a; n], vec![m; n])?;
    // Nearest neighbours sit at `spacing`; bond within half-way to the next shell.
    asm.bond_within(1.2 * spacing / (2.0 * a))?;
    Ok(asm)
}

/// A disordered packing in a rectangular periodic cell (width / height = `aspect`) from
/// the same parameters and algorithm as
/// [`disordered_packing`] (random placement at
/// `phi = 0.5`, affine compression in stages with heavy-ball relaxation of the harmonic
/// overlap energy) with periodic images instead of walls, then bonds across gaps up to
/// `bond_gap`. [`PackingParams::default`] gives the paper specimen's parameters.
///
/// Errors: parameters out of range, `n` too small for the cell to be 3 search distances
/// wide.
pub fn periodic_packing(p: &PackingParams) -> Result<PeriodicAssembly> {
    periodic_packing_in::<D2>(p)
}

/// [`periodic_packing`] of spheres: the same algorithm in a periodic box (width `W` along
/// x and y, height `W / aspect` along z), compressed from packing fraction 0.3 (spheres
/// jam near 0.64: a dense sphere packing means `phi` 0.64-0.70).
pub fn periodic_sphere_packing(p: &PackingParams) -> Result<PeriodicAssembly<D3>> {
    periodic_packing_in::<D3>(p)
}

/// The periodic packing generator in any dimension.
fn periodic_packing_in<S: Space>(p: &PackingParams) -> Result<PeriodicAssembly<S>> {
    positive("particle radius a", p.a)?;
    positive("material density rho", p.rho)?;
    positive("aspect ratio", p.aspect)?;
    check_packing(p.phi, p.polydispersity, p.bond_gap)?;
    if p.n < 16 {
        return Err(Error::InvalidCount {
            what: "periodic packing particles n",
            value: p.n,
            requirement: ">= 16",
        });
    }
    check_stages(p.stages, p.sweeps)?;
    crate::memory::check_particles("a periodic packing", p.n, S::DIM)?;
    let d = S::DIM;
    let mut rng = SplitMix64::new(p.seed);
    let mut radii = crate::memory::reserved::<f64>("packing radii", p.n)?;
    radii.extend((0..p.n).map(|_| p.a * (1.0 + p.polydispersity * (2.0 * rng.uniform() - 1.0))));
    let solid: f64 = radii.iter().map(|&r| S::particle_measure(r)).sum();
    // The cell's shape at unit measure (width / height = aspect) and the linear scale of
    // a measure.
    let mut shape = S::Vector::ZERO;
    for k in 0..d {
        let v = match (d, k == S::AXIS) {
            (2, false) => p.aspect.sqrt(),
            (2, true) => 1.0 / p.aspect.sqrt(),
            (_, false) => p.aspect.cbrt(),
            (_, true) => 1.0 / (p.aspect.cbrt() * p.aspect.cbrt()),
        };
        shape.set(k, v);
    }
    let root = |v: f64| if d == 2 { v.sqrt() } else { v.cbrt() };
    let l_final = shape * root(solid / p.phi);
    let phi0 = if d == 2 { 0.5 } else { 0.3 };
    let x0: Vec<S::Vector> = (0..p.n)
        .map(|_| {
            let mut q = S::Vector::ZERO;
            for k in 0..d {
                q.set(k, rng.uniform() * l_final.get(k));
            }
            q
        })
        .collect();
    let masses: Vec<f64> = radii
        .iter()
        .map(|&r| S::particle_measure(r) * p.rho)
        .collect();
    let mut asm = PeriodicAssembly::new(Cell::<S>::boxed(l_final)?, &x0, radii, masses)?;
    let rmax = asm.radii.iter().cloned().fold(0.0, f64::max);
    let mut disp = crate::memory::filled("packing displacements", p.n, S::Vector::ZERO)?;
    let mut vel = crate::memory::filled("packing velocities", p.n, S::Vector::ZERO)?;
    for stage in 0..=p.stages {
        let (phi, sweeps) = stage_schedule(p, phi0, stage);
        let l = shape * root(solid / phi);
        asm.cell = Cell::boxed(l)?;
        vel.fill(S::Vector::ZERO);
        for _ in 0..sweeps {
            disp.fill(S::Vector::ZERO);
            let radii = &asm.radii;
            asm.for_each_pair_within(2.0 * rmax, |i, j, _, r| {
                overlap_push(&mut disp, i, j, r, r.length_squared(), radii[i] + radii[j]);
            })?;
            for ((s, dq), v) in asm.s.iter_mut().zip(&disp).zip(vel.iter_mut()) {
                let step = heavy_ball(v, *dq);
                for k in 0..d {
                    let sk = s.get(k) + step.get(k) * (1.0 / l.get(k));
                    s.set(k, sk - sk.floor());
                }
            }
        }
    }
    asm.bond_within(1.0 + p.bond_gap)?;
    Ok(asm)
}

#[cfg(feature = "serde")]
crate::error::serde_validated!(PackingParams);

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    /// A pair that does not overlap, or has coincident centres, leaves the displacements
    /// the same bits (`+0` stays `+0`, any other value stays itself); an overlapping one
    /// pushes by the overlap along the branch.
    #[test]
    fn overlap_push_adds_exact_zeros_when_apart() {
        let start = [DVec3::ZERO, DVec3::new(-1e-300, 0.3, -2.5)];
        for (r, d2) in [
            (DVec3::new(-1.2, 0.5, 0.0), 1.69),
            (DVec3::new(0.0, -1.0, 0.0), 1.0),
            (DVec3::ZERO, 0.0),
        ] {
            let mut disp = start;
            overlap_push(&mut disp, 0, 1, r, d2, 1.0);
            for (a, b) in disp.iter().zip(&start) {
                assert_eq!(
                    a.to_array().map(f64::to_bits),
                    b.to_array().map(f64::to_bits)
                );
            }
        }
        let mut disp = [DVec3::ZERO; 2];
        overlap_push(&mut disp, 0, 1, DVec3::new(0.0, 0.0, 0.8), 0.64, 1.0);
        assert!((disp[1] - DVec3::new(0.0, 0.0, 0.2)).length() < 1e-15);
        assert_eq!(disp[0], -disp[1]);
    }
}
