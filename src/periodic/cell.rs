//! The periodic cell, its assembly (particles in fractional coordinates, contacts with
//! image shifts) and the generators of periodic packings.

use crate::contact::ContactList;
use crate::error::{finite_vec, positive, Error, Result};
use crate::scene::{heavy_ball, overlap_push, stage_schedule, PackingParams, SplitMix64};
use glam::{DMat2, DVec2};
use std::collections::HashSet;

/// A 2D periodic cell: the parallelogram spanned by the columns `a1`, `a2` of `h` (m).
///
/// A point `x = h s` has fractional coordinates `s`; its images are `h (s + k)`, `k` an
/// integer vector. Under a macroscopic velocity gradient `L` the cell deforms as
/// `dh/dt = L h`, so an image is displaced by the current cell vectors: in simple shear
/// these are the Lees-Edwards images, in any homogeneous flow their generalisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    /// Cell matrix, columns the cell vectors (m).
    pub(crate) h: DMat2,
}

impl Cell {
    /// A cell from its matrix (columns the cell vectors, m).
    ///
    /// Errors: a non-finite entry ([`Error::NonFinite`]), a matrix that is not
    /// right-handed with positive area ([`Error::NonPositive`]).
    pub fn from_matrix(h: DMat2) -> Result<Self> {
        for v in h.to_cols_array() {
            crate::error::finite("cell matrix entry (m)", v)?;
        }
        positive("cell area det(h) (m^2)", h.determinant())?;
        Ok(Self { h })
    }

    /// The cell matrix, columns the cell vectors (m).
    pub fn matrix(&self) -> DMat2 {
        self.h
    }

    /// A rectangular cell `lx x ly` (m).
    pub fn rectangle(lx: f64, ly: f64) -> Result<Self> {
        positive("cell width", lx)?;
        positive("cell height", ly)?;
        Ok(Self {
            h: DMat2::from_cols(DVec2::new(lx, 0.0), DVec2::new(0.0, ly)),
        })
    }

    /// Area `|det h|` (m^2).
    pub fn area(&self) -> f64 {
        self.h.determinant().abs()
    }

    /// Widths of the cell across each pair of sides: `area / |a2|`, `area / |a1|` (m).
    pub fn widths(&self) -> [f64; 2] {
        let a = self.area();
        [a / self.h.y_axis.length(), a / self.h.x_axis.length()]
    }

    /// Cartesian position of fractional coordinates `s`.
    #[inline]
    pub fn to_cartesian(&self, s: DVec2) -> DVec2 {
        self.h * s
    }
}

/// Particles and contacts of a periodic assembly.
///
/// Positions are fractional coordinates in `[0, 1)^2`; contact `c` joins particle
/// `i = first[c]` to the image `shift[c]` of `j = second[c]`, with branch vector
/// `r = h (s_j + shift - s_i)`.
#[derive(Debug, Clone, PartialEq)]
///
/// The fields are private: a contact and its image shift are added together
/// ([`Self::push_contact`]), and the constructor's validation cannot be bypassed.
pub struct PeriodicAssembly {
    pub(crate) cell: Cell,
    pub(crate) s: Vec<DVec2>,
    pub(crate) u: Vec<DVec2>,
    pub(crate) radii: Vec<f64>,
    pub(crate) masses: Vec<f64>,
    /// Contacts with their image shifts (`ContactList::images`).
    pub(crate) contacts: ContactList,
}

impl PeriodicAssembly {
    /// The cell.
    pub fn cell(&self) -> &Cell {
        &self.cell
    }
    /// Fractional coordinates, wrapped into `[0, 1)^2`.
    pub fn fractional(&self) -> &[DVec2] {
        &self.s
    }
    /// Fluctuation velocities `u = V - L x` (m/s).
    pub fn fluctuation_velocities(&self) -> &[DVec2] {
        &self.u
    }
    /// Radii (m).
    pub fn radii(&self) -> &[f64] {
        &self.radii
    }
    /// Masses (kg per unit thickness).
    pub fn masses(&self) -> &[f64] {
        &self.masses
    }
    /// Contacts: pairs, touching distances, current normals and lengths, `eta_hat`.
    pub fn contacts(&self) -> &ContactList {
        &self.contacts
    }
    /// Image shift of each contact's second particle.
    pub fn shifts(&self) -> &[[i32; 2]] {
        &self.contacts.image
    }
    /// Translates every particle by `d` (m) and wraps them back into the cell (contacts
    /// follow with their image shifts).
    ///
    /// Errors: a non-finite `d`.
    pub fn translate(&mut self, d: DVec2) -> Result<()> {
        finite_vec("translation (m)", d)?;
        let ds = self.cell.h.inverse() * d;
        for q in self.s.iter_mut() {
            *q += ds;
        }
        self.wrap();
        Ok(())
    }

    /// Removes every contact (and its image shift).
    pub fn clear_contacts(&mut self) {
        self.contacts = cell_contacts();
    }

    /// An assembly from Cartesian positions inside or outside the cell (they are wrapped)
    /// with no contacts.
    ///
    /// Errors: mismatched lengths, non-finite values, non-positive radii or masses, a
    /// degenerate cell.
    pub fn new(cell: Cell, x: &[DVec2], radii: Vec<f64>, masses: Vec<f64>) -> Result<Self> {
        let n = x.len();
        for (what, len) in [("radii", radii.len()), ("masses", masses.len())] {
            if len != n {
                return Err(Error::LengthMismatch {
                    what,
                    got: len,
                    expected: n,
                });
            }
        }
        if n == 0 {
            return Err(Error::Empty {
                what: "periodic assembly",
            });
        }
        finite_vec("cell vector", cell.h.x_axis)?;
        finite_vec("cell vector", cell.h.y_axis)?;
        positive("cell area", cell.area())?;
        for (i, (&r, &m)) in radii.iter().zip(&masses).enumerate() {
            if !(r.is_finite() && r > 0.0) {
                return Err(Error::InvalidParticle {
                    index: i,
                    what: "radius",
                    value: r,
                    positive: " and positive",
                });
            }
            if !(m.is_finite() && m > 0.0) {
                return Err(Error::InvalidParticle {
                    index: i,
                    what: "mass",
                    value: m,
                    positive: " and positive",
                });
            }
        }
        let inv = cell.h.inverse();
        let mut s = Vec::with_capacity(n);
        for p in x {
            finite_vec("position", *p)?;
            let f = inv * *p;
            s.push(f - f.floor());
        }
        Ok(Self {
            cell,
            s,
            u: vec![DVec2::ZERO; n],
            radii,
            masses,
            contacts: cell_contacts(),
        })
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.s.len()
    }

    /// True when there are no particles.
    pub fn is_empty(&self) -> bool {
        self.s.is_empty()
    }

    /// Cartesian positions `h s` (in the cell).
    pub fn positions(&self) -> Vec<DVec2> {
        let mut out = vec![];
        self.positions_into(&mut out);
        out
    }

    /// Cartesian positions written into `out` (resized).
    pub fn positions_into(&self, out: &mut Vec<DVec2>) {
        out.clear();
        out.extend(self.s.iter().map(|&s| self.cell.to_cartesian(s)));
    }

    /// Branch vector of contact `c` (m).
    #[inline]
    pub fn branch(&self, c: usize) -> DVec2 {
        let (i, j) = (self.contacts.i[c] as usize, self.contacts.j[c] as usize);
        let k = self.contacts.image[c];
        self.cell.h * (self.s[j] + DVec2::new(k[0] as f64, k[1] as f64) - self.s[i])
    }

    /// Adds a contact between `i` and the image `shift` of `j` (a particle may touch
    /// its own image, `i == j` with a non-zero shift).
    ///
    /// Errors: [`Error::ContactIndexOutOfRange`] for a particle that does not exist,
    /// [`Error::SelfContact`] for `i == j` with a zero shift.
    pub fn push_contact(&mut self, i: usize, j: usize, shift: [i32; 2]) -> Result<()> {
        let contact = self.contacts.len();
        for particle in [i, j] {
            if particle >= self.len() {
                return Err(Error::ContactIndexOutOfRange {
                    contact,
                    particle,
                    particles: self.len(),
                });
            }
        }
        if i == j && shift == [0, 0] {
            return Err(Error::SelfContact {
                contact,
                particle: i,
            });
        }
        self.push_contact_unchecked(i, j, shift);
        Ok(())
    }

    pub(crate) fn push_contact_unchecked(&mut self, i: usize, j: usize, shift: [i32; 2]) {
        let t = self.radii[i] + self.radii[j];
        self.contacts.push_image_unchecked(i, j, t, shift);
    }

    /// Recomputes every contact's normal and length from the positions.
    ///
    /// Errors: [`Error::CoincidentCentres`] for a contact of zero length.
    pub fn update_geometry(&mut self) -> Result<()> {
        for c in 0..self.contacts.len() {
            let r = self.branch(c);
            let touch = self.contacts.touch[c];
            let Some((n, l)) = crate::contact::normal_and_length(r, touch) else {
                return Err(Error::CoincidentCentres {
                    i: self.contacts.i[c] as usize,
                    j: self.contacts.j[c] as usize,
                    distance: r.length(),
                    tolerance: crate::contact::COINCIDENT_BRANCH * touch,
                });
            };
            self.contacts.normal[c] = n;
            self.contacts.length[c] = l;
        }
        Ok(())
    }

    /// Total mass over the cell area: the macroscopic density `gamma` (kg/m^2).
    pub fn gamma(&self) -> f64 {
        self.masses.iter().sum::<f64>() / self.cell.area()
    }

    /// Mean coordination `2 N_c / N`.
    pub fn coordination(&self) -> f64 {
        2.0 * self.contacts.len() as f64 / self.len() as f64
    }

    /// Solid area fraction `sum pi a^2 / area`.
    pub fn packing_fraction(&self) -> f64 {
        self.radii
            .iter()
            .map(|r| std::f64::consts::PI * r * r)
            .sum::<f64>()
            / self.cell.area()
    }

    /// Calls `f(i, j, shift, r)` once for every pair (`i < j`) whose nearest images lie
    /// within `cut` (m), `r = h (s_j + shift - s_i)`.
    ///
    /// Errors: a cell narrower than `3 cut` across either pair of sides (images would be
    /// ambiguous).
    pub fn for_each_pair_within(
        &self,
        cut: f64,
        mut f: impl FnMut(usize, usize, [i32; 2], DVec2),
    ) -> Result<()> {
        let w = self.cell.widths();
        let nb = [(w[0] / cut).floor(), (w[1] / cut).floor()];
        if !(nb[0] >= 3.0 && nb[1] >= 3.0) {
            return Err(Error::CellTooNarrow {
                width: w[0].min(w[1]),
                cut,
            });
        }
        let nb = [nb[0] as usize, nb[1] as usize];
        let mut head = vec![usize::MAX; nb[0] * nb[1]];
        let mut next = vec![usize::MAX; self.len()];
        let bin = |s: DVec2| {
            (
                ((s.x * nb[0] as f64) as usize).min(nb[0] - 1),
                ((s.y * nb[1] as f64) as usize).min(nb[1] - 1),
            )
        };
        for (p, &s) in self.s.iter().enumerate() {
            let (bx, by) = bin(s);
            next[p] = head[bx + nb[0] * by];
            head[bx + nb[0] * by] = p;
        }
        let cut2 = cut * cut;
        for (p, &sp) in self.s.iter().enumerate() {
            let (bx, by) = bin(sp);
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (qx, qy) = (bx as i64 + dx, by as i64 + dy);
                    let kx = qx.div_euclid(nb[0] as i64);
                    let ky = qy.div_euclid(nb[1] as i64);
                    let cx = qx.rem_euclid(nb[0] as i64) as usize;
                    let cy = qy.rem_euclid(nb[1] as i64) as usize;
                    let mut q = head[cx + nb[0] * cy];
                    while q != usize::MAX {
                        if q > p {
                            let k = [kx as i32, ky as i32];
                            let r = self.cell.h
                                * (self.s[q] + DVec2::new(k[0] as f64, k[1] as f64) - sp);
                            if r.length_squared() <= cut2 {
                                f(p, q, k, r);
                            }
                        }
                        q = next[q];
                    }
                }
            }
        }
        Ok(())
    }

    /// Bonds every pair within `factor x (a_i + a_j)` (replaces the contacts).
    ///
    /// Errors: as [`PeriodicAssembly::for_each_pair_within`].
    pub fn bond_within(&mut self, factor: f64) -> Result<()> {
        positive("bond factor", factor)?;
        let rmax = self.radii.iter().cloned().fold(0.0, f64::max);
        let mut found = vec![];
        let radii = &self.radii;
        self.for_each_pair_within(2.0 * rmax * factor, |i, j, k, r| {
            let t = (radii[i] + radii[j]) * factor;
            if r.length_squared() <= t * t {
                found.push((i, j, k));
            }
        })?;
        self.contacts = cell_contacts();
        for (i, j, k) in found {
            self.push_contact_unchecked(i, j, k);
        }
        self.update_geometry()
    }

    /// Adds a contact for every touching pair (`|r| <= a_i + a_j`) not yet in contact;
    /// returns how many formed.
    pub fn form_touching(&mut self) -> Result<usize> {
        let rmax = self.radii.iter().cloned().fold(0.0, f64::max);
        let existing: HashSet<(u32, u32, [i32; 2])> = (0..self.contacts.len())
            .map(|c| {
                let (i, j, k) = (
                    self.contacts.i[c],
                    self.contacts.j[c],
                    self.contacts.image[c],
                );
                if i < j {
                    (i, j, k)
                } else {
                    (j, i, [-k[0], -k[1]])
                }
            })
            .collect();
        let mut found = vec![];
        let radii = &self.radii;
        self.for_each_pair_within(2.0 * rmax, |i, j, k, r| {
            let t = radii[i] + radii[j];
            if r.length_squared() <= t * t && !existing.contains(&(i as u32, j as u32, k)) {
                found.push((i, j, k));
            }
        })?;
        let n = found.len();
        for (i, j, k) in found {
            self.push_contact_unchecked(i, j, k);
        }
        if n > 0 {
            self.update_geometry()?;
        }
        Ok(n)
    }

    /// Wraps every fractional coordinate back into `[0, 1)^2`, updating the image shifts
    /// of the contacts so that their branch vectors are unchanged.
    pub fn wrap(&mut self) {
        let inside = |s: &DVec2| (0.0..1.0).contains(&s.x) && (0.0..1.0).contains(&s.y);
        if self.s.iter().all(inside) {
            return;
        }
        let mut moved = vec![[0i32; 2]; self.len()];
        let mut any = false;
        for (s, m) in self.s.iter_mut().zip(moved.iter_mut()) {
            let f = s.floor();
            if f != DVec2::ZERO {
                *m = [f.x as i32, f.y as i32];
                *s -= f;
                any = true;
            }
        }
        if any {
            self.contacts.rewrap(&moved);
        }
    }
}

/// An empty contact list of a periodic cell (it stores image shifts).
fn cell_contacts() -> ContactList {
    let mut c = ContactList::default();
    c.set_cell_periodic();
    c
}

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
    let mut x = vec![];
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
/// [`disordered_packing`](crate::scene::disordered_packing) (random placement at
/// `phi = 0.5`, affine compression in stages with heavy-ball relaxation of the harmonic
/// overlap energy) with periodic images instead of walls, then bonds across gaps up to
/// `bond_gap`. [`PackingParams::default`] gives the paper specimen's parameters.
///
/// Errors: parameters out of range, `n` too small for the cell to be 3 search distances
/// wide.
pub fn periodic_packing(p: &PackingParams) -> Result<PeriodicAssembly> {
    positive("particle radius a", p.a)?;
    positive("material density rho", p.rho)?;
    positive("aspect ratio", p.aspect)?;
    crate::scene::check_packing(p.phi, p.polydispersity, p.bond_gap)?;
    if p.n < 16 {
        return Err(Error::InvalidCount {
            what: "periodic packing particles n",
            value: p.n,
            requirement: ">= 16",
        });
    }
    crate::scene::check_stages(p.stages, p.sweeps)?;
    let mut rng = SplitMix64::new(p.seed);
    let radii: Vec<f64> = (0..p.n)
        .map(|_| p.a * (1.0 + p.polydispersity * (2.0 * rng.uniform() - 1.0)))
        .collect();
    let solid: f64 = radii.iter().map(|r| std::f64::consts::PI * r * r).sum();
    let shape = DVec2::new(p.aspect.sqrt(), 1.0 / p.aspect.sqrt());
    let l_final = (solid / p.phi).sqrt() * shape;
    let phi0 = 0.5;
    let x0: Vec<DVec2> = (0..p.n)
        .map(|_| DVec2::new(rng.uniform(), rng.uniform()) * l_final)
        .collect();
    let masses: Vec<f64> = radii
        .iter()
        .map(|r| std::f64::consts::PI * r * r * p.rho)
        .collect();
    let mut asm =
        PeriodicAssembly::new(Cell::rectangle(l_final.x, l_final.y)?, &x0, radii, masses)?;
    let rmax = asm.radii.iter().cloned().fold(0.0, f64::max);
    let mut disp = vec![DVec2::ZERO; p.n];
    let mut vel = vec![DVec2::ZERO; p.n];
    for stage in 0..=p.stages {
        let (phi, sweeps) = stage_schedule(p, phi0, stage);
        let l = (solid / phi).sqrt() * shape;
        asm.cell = Cell::rectangle(l.x, l.y)?;
        vel.fill(DVec2::ZERO);
        for _ in 0..sweeps {
            disp.fill(DVec2::ZERO);
            let radii = &asm.radii;
            asm.for_each_pair_within(2.0 * rmax, |i, j, _, r| {
                overlap_push(&mut disp, i, j, r, r.length_squared(), radii[i] + radii[j]);
            })?;
            let inv = DVec2::ONE / l;
            for ((s, d), v) in asm.s.iter_mut().zip(&disp).zip(vel.iter_mut()) {
                *s += heavy_ball(v, *d) * inv;
            }
            for s in asm.s.iter_mut() {
                *s -= s.floor();
            }
        }
    }
    asm.bond_within(1.0 + p.bond_gap)?;
    Ok(asm)
}
