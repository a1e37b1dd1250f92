//! Specimens: a hexagonal lattice, a disordered dense packing and the paper's specimen.
//!
//! A lattice cannot be corrected by eq. 9 (three bond directions: no per-contact weight
//! makes a deformed lattice's fabric isotropic, model.md section 9); the paper's
//! experiment therefore runs on a disordered packing.

use crate::contact::{CellGrid, ContactList};
use crate::error::{positive, Error, Result};
use crate::fabric::FourierPsi;
use crate::particles::{Group, ParticleStorage, Particles};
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

/// What a specimen is made of: its particles, box and fabric.
#[derive(Debug, Clone)]
pub struct Specimen {
    /// The particles, top and bottom rows tagged [`Group::Top`] / [`Group::Bottom`].
    pub particles: Particles,
    /// Box width (m).
    pub width: f64,
    /// Box height (m).
    pub height: f64,
    /// Particle radius (m) (the mean radius for polydisperse specimens).
    pub a: f64,
    /// Material density (kg/m^3).
    pub rho: f64,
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
}

impl Specimen {
    /// Measures the specimen.
    pub fn report(&self) -> Result<SpecimenReport> {
        let p = &self.particles;
        let c = ContactList::detect(p.positions(), p.radii());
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
    if nx == 0 || ny < 2 {
        return Err(Error::InvalidScene(
            "a lattice needs nx >= 1 and ny >= 2".into(),
        ));
    }
    let mut rng = SplitMix64::new(seed);
    let dy = spacing * 3f64.sqrt() / 2.0;
    let mut x = Vec::with_capacity(nx * ny);
    let mut g = Vec::with_capacity(nx * ny);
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
    Ok(Specimen {
        particles: Particles::uniform(x, a, rho, g)?,
        width,
        height,
        a,
        rho,
    })
}

/// Parameters of [`disordered_packing`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PackingParams {
    /// Number of disks.
    pub n: usize,
    /// Radius (m).
    pub a: f64,
    /// Material density (kg/m^3).
    pub rho: f64,
    /// Box width / height.
    pub aspect: f64,
    /// Final nominal packing fraction (default 0.90).
    pub phi: f64,
    /// Seed of the random placement.
    pub seed: u64,
    /// Compression stages from `phi = 0.5` to `phi` (default 40).
    pub stages: usize,
    /// Overlap-relaxation sweeps per stage (default 150).
    pub sweeps: usize,
    /// Radius during compression as a fraction of `a` (default 0.97): the packing is
    /// relaxed with disks of radius `swell * a`, then the disks take radius `a`, so that
    /// near neighbours overlap (sintered bonds) and `Z` exceeds the jamming value.
    pub swell: f64,
}

impl Default for PackingParams {
    fn default() -> Self {
        Self {
            n: 1056,
            a: 0.5,
            rho: 1.0 / (std::f64::consts::PI * 0.25),
            aspect: 1.0,
            phi: 0.905,
            seed: 1,
            stages: 40,
            sweeps: 400,
            swell: 1.0,
        }
    }
}

/// A disordered dense packing of equal disks in a box, deterministic from the seed.
///
/// Algorithm (compression with overlap relaxation): disks are placed uniformly at random
/// in a box at packing fraction 0.5; the box and the centres are then shrunk affinely in
/// `stages` steps to the target `phi`, and after each step the overlaps are relaxed by
/// `sweeps` steepest-descent sweeps on the harmonic overlap energy
/// `sum (2a' - d)^2 / 2` (pairs and the four walls) of disks of radius
/// `a' = swell * a`. The disks then take their radius `a`: every pair with `d <= 2a` is
/// a contact, so near neighbours become bonds (sintering), which lifts `Z` above the
/// jamming value at the same nominal `phi` (a relaxed packing of radius-`a` disks at
/// `phi = 0.9` has only `Z ~ 4.9`). The rows of disks whose centre lies within `2a` of
/// the top or bottom wall are tagged for loading.
pub fn disordered_packing(p: &PackingParams) -> Result<Specimen> {
    positive("particle radius a", p.a)?;
    positive("material density rho", p.rho)?;
    positive("aspect ratio", p.aspect)?;
    if !(p.phi > 0.5 && p.phi < 1.0) {
        return Err(Error::OutOfRange {
            what: "target packing fraction",
            value: p.phi,
            range: "(0.5, 1)",
        });
    }
    if p.n < 4 || p.stages == 0 {
        return Err(Error::InvalidScene(
            "a packing needs n >= 4 and stages >= 1".into(),
        ));
    }
    if !(p.swell > 0.5 && p.swell <= 1.0) {
        return Err(Error::OutOfRange {
            what: "compression radius fraction",
            value: p.swell,
            range: "(0.5, 1]",
        });
    }
    let a = p.a;
    let ar = p.a * p.swell;
    let area_final = p.n as f64 * std::f64::consts::PI * a * a / p.phi;
    let (w_final, h_final) = (
        (area_final * p.aspect).sqrt(),
        (area_final / p.aspect).sqrt(),
    );
    let phi0 = 0.5;
    let mut scale = (p.phi / phi0).sqrt();
    let mut rng = SplitMix64::new(p.seed);
    let mut x: Vec<DVec2> = (0..p.n)
        .map(|_| {
            DVec2::new(
                a + rng.uniform() * (w_final * scale - 2.0 * a),
                a + rng.uniform() * (h_final * scale - 2.0 * a),
            )
        })
        .collect();
    let mut grid = CellGrid::default();
    let mut disp = vec![DVec2::ZERO; p.n];
    let mut vel = vec![DVec2::ZERO; p.n];
    for stage in 1..=p.stages {
        let phi = phi0 + (p.phi - phi0) * stage as f64 / p.stages as f64;
        let new_scale = (p.phi / phi).sqrt();
        let f = new_scale / scale;
        x.iter_mut().for_each(|q| *q *= f);
        scale = new_scale;
        let (w, h) = (w_final * scale, h_final * scale);
        let sweeps = if stage == p.stages {
            4 * p.sweeps
        } else {
            p.sweeps
        };
        vel.fill(DVec2::ZERO);
        for _ in 0..sweeps {
            relax_sweep(&mut x, &mut disp, &mut vel, &mut grid, ar, w, h);
        }
    }
    let groups = x
        .iter()
        .map(|q| {
            if q.y >= h_final - ROW * a {
                Group::Top
            } else if q.y <= ROW * a {
                Group::Bottom
            } else {
                Group::Free
            }
        })
        .collect();
    Ok(Specimen {
        particles: Particles::uniform(x, a, p.rho, groups)?,
        width: w_final,
        height: h_final,
        a,
        rho: p.rho,
    })
}

/// Depth of the loading rows: centres within `ROW * a` of the top or bottom wall.
const ROW: f64 = 2.0;

/// One heavy-ball (momentum 0.8, step 0.1) descent sweep on the harmonic overlap energy.
#[allow(clippy::too_many_arguments)]
fn relax_sweep(
    x: &mut [DVec2],
    disp: &mut [DVec2],
    vel: &mut [DVec2],
    grid: &mut CellGrid,
    a: f64,
    w: f64,
    h: f64,
) {
    disp.fill(DVec2::ZERO);
    grid.rebuild(x, 2.0 * a);
    grid.for_each_pair(x, |i, j, d2| {
        let d = d2.sqrt();
        if d < 2.0 * a && d > 0.0 {
            let n = (x[j] - x[i]) / d;
            let o = 2.0 * a - d;
            disp[i] -= n * o;
            disp[j] += n * o;
        }
    });
    for ((q, dq), u) in x.iter_mut().zip(disp.iter()).zip(vel.iter_mut()) {
        let mut d = *dq;
        d.x += (a - q.x).max(0.0) - (q.x - (w - a)).max(0.0);
        d.y += (a - q.y).max(0.0) - (q.y - (h - a)).max(0.0);
        *u = *u * 0.8 + d * 0.1;
        *q += *u;
    }
}

/// The paper's specimen: 1056 disks (`a = 0.5`, mass 1), disordered, in a square box at
/// nominal packing fraction 0.90, top and bottom rows tagged for loading
/// ([`PackingParams::default`]).
pub fn paper_specimen() -> Result<Specimen> {
    disordered_packing(&PackingParams::default())
}
