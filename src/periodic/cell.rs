//! The periodic cell, its assembly (particles in fractional coordinates, contacts with
//! image shifts) and the generators of periodic packings.
// Small fixed-size index arithmetic reads best with index loops.
#![allow(clippy::needless_range_loop)]

use crate::contact::ContactList;
use crate::error::{positive, Error, Result};
use crate::space::{LinearMap, Point, Space, Vector, D2};
use glam::{DMat2, DVec2};
use std::collections::HashSet;

/// A periodic cell: the parallelogram (2D) or parallelepiped (3D) spanned by the columns
/// of `h` (m).
///
/// A point `x = h s` has fractional coordinates `s`; its images are `h (s + k)`, `k` an
/// integer vector. Under a macroscopic velocity gradient `L` the cell deforms as
/// `dh/dt = L h`, so an image is displaced by the current cell vectors: in simple shear
/// these are the Lees-Edwards images, in any homogeneous flow their generalisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell<S: Space = D2> {
    /// Cell matrix, columns the cell vectors (m).
    pub(crate) h: S::CellMatrix,
}

impl<S: Space> Cell<S> {
    /// A cell from its matrix (columns the cell vectors, m).
    ///
    /// Errors: a non-finite entry ([`Error::NonFinite`]), a matrix that is not
    /// right-handed with positive area or volume ([`Error::NonPositive`]).
    pub fn from_matrix<M: LinearMap>(h: M) -> Result<Self>
    where
        M::Vector: Point<Space = S>,
        S: Space<CellMatrix = M>,
    {
        for k in 0..S::DIM {
            crate::space::finite_vec("cell vector (m)", h.col(k))?;
        }
        positive("cell area (volume in 3D) det(h)", h.determinant())?;
        Ok(Self { h })
    }

    /// The cell matrix, columns the cell vectors (m).
    pub fn matrix(&self) -> S::CellMatrix {
        self.h
    }

    /// A rectangular (2D) or rectangular-box (3D) cell with edge lengths `l` (m).
    ///
    /// Errors: an edge that is not finite and positive.
    pub fn boxed(l: S::Vector) -> Result<Self> {
        for k in 0..S::DIM {
            positive("cell edge", l.get(k))?;
        }
        Ok(Self {
            h: S::CellMatrix::from_cols_fn(|k| S::Vector::axis(k) * l.get(k)),
        })
    }

    /// Area `|det h|` (m^2; volume in 3D, m^3).
    pub fn area(&self) -> f64 {
        self.h.determinant().abs()
    }

    /// Widths of the cell across each pair of opposite faces (m).
    pub fn width_vector(&self) -> S::Vector {
        S::cell_widths(&self.h)
    }

    /// Cartesian position of fractional coordinates `s`.
    #[inline]
    pub fn to_cartesian(&self, s: S::Vector) -> S::Vector {
        self.h.apply(s)
    }
}

impl Cell<D2> {
    /// A rectangular cell `lx x ly` (m).
    pub fn rectangle(lx: f64, ly: f64) -> Result<Self> {
        positive("cell width", lx)?;
        positive("cell height", ly)?;
        Ok(Self {
            h: DMat2::from_cols(DVec2::new(lx, 0.0), DVec2::new(0.0, ly)),
        })
    }

    /// Widths of the cell across each pair of sides: `area / |a2|`, `area / |a1|` (m).
    pub fn widths(&self) -> [f64; 2] {
        let w = self.width_vector();
        [w.x, w.y]
    }
}

/// Particles and contacts of a periodic assembly.
///
/// Positions are fractional coordinates in `[0, 1)^DIM`; contact `c` joins particle
/// `i = first[c]` to the image `shift[c]` of `j = second[c]`, with branch vector
/// `r = h (s_j + shift - s_i)`.
///
/// The fields are private: a contact and its image shift are added together
/// ([`Self::push_contact`]), and the constructor's validation cannot be bypassed.
#[derive(Debug, Clone, PartialEq)]
pub struct PeriodicAssembly<S: Space = D2> {
    pub(crate) cell: Cell<S>,
    pub(crate) s: Vec<S::Vector>,
    pub(crate) u: Vec<S::Vector>,
    pub(crate) radii: Vec<f64>,
    pub(crate) masses: Vec<f64>,
    /// Contacts with their image shifts (`ContactList::images`).
    pub(crate) contacts: ContactList<S>,
}

/// The vector of whole periods `k` (as fractional coordinates).
#[inline]
pub(crate) fn image_vector<S: Space>(k: &S::Image) -> S::Vector {
    S::Vector::from_fn(|a| k.as_ref()[a] as f64)
}

/// `v - floor(v)`, componentwise: fractional coordinates wrapped into `[0, 1)`.
#[inline]
pub(crate) fn floor_of<V: Vector>(v: V) -> V {
    V::from_fn(|k| v.get(k).floor())
}

impl<S: Space> PeriodicAssembly<S> {
    /// The cell.
    pub fn cell(&self) -> &Cell<S> {
        &self.cell
    }
    /// Fractional coordinates, wrapped into `[0, 1)^DIM`.
    pub fn fractional(&self) -> &[S::Vector] {
        &self.s
    }
    /// Fluctuation velocities `u = V - L x` (m/s).
    pub fn fluctuation_velocities(&self) -> &[S::Vector] {
        &self.u
    }
    /// Radii (m).
    pub fn radii(&self) -> &[f64] {
        &self.radii
    }
    /// Masses (kg per unit thickness in 2D, kg in 3D).
    pub fn masses(&self) -> &[f64] {
        &self.masses
    }
    /// Contacts: pairs, touching distances, current normals and lengths, `eta_hat`.
    pub fn contacts(&self) -> &ContactList<S> {
        &self.contacts
    }
    /// Image shift of each contact's second particle.
    pub fn shifts(&self) -> &[S::Image] {
        &self.contacts.image
    }
    /// Translates every particle by `d` (m) and wraps them back into the cell (contacts
    /// follow with their image shifts).
    ///
    /// Errors: a non-finite `d`.
    pub fn translate(&mut self, d: S::Vector) -> Result<()> {
        crate::space::finite_vec("translation (m)", d)?;
        let ds = self.cell.h.inverse().apply(d);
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
    pub fn new<V: Point<Space = S>>(
        cell: Cell<S>,
        x: &[V],
        radii: Vec<f64>,
        masses: Vec<f64>,
    ) -> Result<Self>
    where
        S: Space<Vector = V>,
    {
        let n = x.len();
        for (what, len) in [("radii", radii.len()), ("masses", masses.len())] {
            crate::error::same_len(what, len, n)?;
        }
        if n == 0 {
            return Err(Error::Empty {
                what: "periodic assembly",
            });
        }
        for k in 0..S::DIM {
            crate::space::finite_vec("cell vector", cell.h.col(k))?;
        }
        positive("cell area", cell.area())?;
        crate::particles::positive_each("radius", &radii)?;
        crate::particles::positive_each("mass", &masses)?;
        let inv = cell.h.inverse();
        let mut s = Vec::with_capacity(n);
        for p in x {
            crate::space::finite_vec("position", *p)?;
            let f = inv.apply(*p);
            s.push(f - floor_of(f));
        }
        Ok(Self {
            cell,
            s,
            u: vec![S::Vector::ZERO; n],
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
    pub fn positions(&self) -> Vec<S::Vector> {
        let mut out = vec![];
        self.positions_into(&mut out);
        out
    }

    /// Cartesian positions written into `out` (resized).
    pub fn positions_into(&self, out: &mut Vec<S::Vector>) {
        out.clear();
        out.extend(self.s.iter().map(|&s| self.cell.to_cartesian(s)));
    }

    /// Branch vector of contact `c` (m).
    #[inline]
    pub fn branch(&self, c: usize) -> S::Vector {
        cell_branch(&self.cell.h, &self.s, &self.contacts, c)
    }

    /// Branch vectors of every contact, in contact order (m).
    pub fn branches(&self) -> Vec<S::Vector> {
        (0..self.contacts.len()).map(|c| self.branch(c)).collect()
    }

    /// Adds a contact between `i` and the image `shift` of `j` (a particle may touch
    /// its own image, `i == j` with a non-zero shift).
    ///
    /// Errors: [`Error::ContactIndexOutOfRange`] for a particle that does not exist,
    /// [`Error::SelfContact`] for `i == j` with a zero shift.
    pub fn push_contact(&mut self, i: usize, j: usize, shift: S::Image) -> Result<()> {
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
        if i == j && shift == S::Image::default() {
            return Err(Error::SelfContact {
                contact,
                particle: i,
            });
        }
        self.push_contact_unchecked(i, j, shift);
        Ok(())
    }

    pub(crate) fn push_contact_unchecked(&mut self, i: usize, j: usize, shift: S::Image) {
        let t = self.radii[i] + self.radii[j];
        self.contacts.push_image_unchecked(i, j, t, shift);
    }

    /// Recomputes every contact's normal and length from the positions.
    ///
    /// Errors: [`Error::CoincidentCentres`] for a contact of zero length.
    pub fn update_geometry(&mut self) -> Result<()> {
        cell_geometry(&self.cell.h, &self.s, &mut self.contacts)
    }

    /// Total mass over the cell area: the macroscopic density `gamma` (kg/m^2; kg/m^3
    /// in 3D).
    pub fn gamma(&self) -> f64 {
        self.masses.iter().sum::<f64>() / self.cell.area()
    }

    /// Mean coordination `2 N_c / N`.
    pub fn coordination(&self) -> f64 {
        2.0 * self.contacts.len() as f64 / self.len() as f64
    }

    /// Solid fraction `sum pi a^2 / area` (`sum 4/3 pi a^3 / volume` in 3D).
    pub fn packing_fraction(&self) -> f64 {
        self.radii
            .iter()
            .map(|&r| S::particle_measure(r))
            .sum::<f64>()
            / self.cell.area()
    }

    /// Calls `f(i, j, shift, r)` once for every pair (`i < j`) whose nearest images lie
    /// within `cut` (m), `r = h (s_j + shift - s_i)`.
    ///
    /// Errors: a cell narrower than `3 cut` across any pair of faces (images would be
    /// ambiguous).
    pub fn for_each_pair_within(
        &self,
        cut: f64,
        f: impl FnMut(usize, usize, S::Image, S::Vector),
    ) -> Result<()> {
        cell_pairs_within::<S>(&self.cell.h, &self.s, cut, f)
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
        cell_form_touching(&self.cell.h, &self.s, &self.radii, &mut self.contacts)
    }

    /// Wraps every fractional coordinate back into `[0, 1)^DIM`, updating the image
    /// shifts of the contacts so that their branch vectors are unchanged.
    pub fn wrap(&mut self) {
        cell_wrap(&mut self.s, &mut self.contacts);
    }
}

/// Branch vector `h (s_j + k - s_i)` of contact `c` (m).
#[inline]
pub(crate) fn cell_branch<S: Space>(
    h: &S::CellMatrix,
    s: &[S::Vector],
    contacts: &ContactList<S>,
    c: usize,
) -> S::Vector {
    let (i, j) = (contacts.i[c] as usize, contacts.j[c] as usize);
    let k = image_vector::<S>(&contacts.image[c]);
    h.apply(s[j] + k - s[i])
}

/// Every contact's normal and length through its image.
///
/// Errors: [`Error::CoincidentCentres`] for a contact of zero length.
pub(crate) fn cell_geometry<S: Space>(
    h: &S::CellMatrix,
    s: &[S::Vector],
    contacts: &mut ContactList<S>,
) -> Result<()> {
    cell_geometry_into(h, s, contacts, &mut vec![])
}

/// [`cell_geometry`], writing each contact's branch into `branches` (cleared first).
pub(crate) fn cell_geometry_into<S: Space>(
    h: &S::CellMatrix,
    s: &[S::Vector],
    contacts: &mut ContactList<S>,
    branches: &mut Vec<S::Vector>,
) -> Result<()> {
    branches.clear();
    for c in 0..contacts.len() {
        let r = cell_branch(h, s, contacts, c);
        branches.push(r);
        let touch = contacts.touch[c];
        let Some((n, l)) = crate::contact::normal_and_length(r, touch) else {
            return Err(Error::CoincidentCentres {
                i: contacts.i[c] as usize,
                j: contacts.j[c] as usize,
                distance: r.length(),
                tolerance: crate::contact::COINCIDENT_BRANCH * touch,
            });
        };
        contacts.normal[c] = n;
        contacts.length[c] = l;
    }
    Ok(())
}

/// Calls `f(i, j, shift, r)` once for every pair (`i < j`) whose nearest images lie
/// within `cut` (m): bins over the fractional coordinates, a `3^DIM` stencil through the
/// faces.
///
/// Errors: a cell narrower than `3 cut` across any pair of faces.
pub(crate) fn cell_pairs_within<S: Space>(
    h: &S::CellMatrix,
    s: &[S::Vector],
    cut: f64,
    mut f: impl FnMut(usize, usize, S::Image, S::Vector),
) -> Result<()> {
    let d = S::DIM;
    let w = S::cell_widths(h);
    let mut nb = [0usize; 3];
    for k in 0..d {
        let b = (w.get(k) / cut).floor();
        if b.is_nan() || b < 3.0 {
            return Err(Error::CellTooNarrow {
                width: (0..d).fold(f64::INFINITY, |m, q| m.min(w.get(q))),
                cut,
            });
        }
        nb[k] = b as usize;
    }
    let total: usize = nb[..d].iter().product();
    let mut head = vec![usize::MAX; total];
    let mut next = vec![usize::MAX; s.len()];
    let bin = |p: S::Vector| {
        let mut b = [0usize; 3];
        for k in 0..d {
            b[k] = ((p.get(k) * nb[k] as f64) as usize).min(nb[k] - 1);
        }
        b
    };
    let flat = |b: [usize; 3]| {
        let mut idx = 0;
        for k in (0..d).rev() {
            idx = idx * nb[k] + b[k];
        }
        idx
    };
    for (p, &sp) in s.iter().enumerate() {
        let fb = flat(bin(sp));
        next[p] = head[fb];
        head[fb] = p;
    }
    let cut2 = cut * cut;
    let stencil = 3usize.pow(d as u32);
    for (p, &sp) in s.iter().enumerate() {
        let b = bin(sp);
        for o in 0..stencil {
            // Offsets -1, 0, 1 per axis, the first axis fastest.
            let mut k = S::Image::default();
            let mut q_bin = [0usize; 3];
            let mut code = o;
            for a in 0..d {
                let off = (code % 3) as i64 - 1;
                code /= 3;
                let qa = b[a] as i64 + off;
                k.as_mut()[a] = qa.div_euclid(nb[a] as i64) as i32;
                q_bin[a] = qa.rem_euclid(nb[a] as i64) as usize;
            }
            let mut q = head[flat(q_bin)];
            while q != usize::MAX {
                if q > p {
                    let r = h.apply(s[q] + image_vector::<S>(&k) - sp);
                    if r.length_squared() <= cut2 {
                        f(p, q, k, r);
                    }
                }
                q = next[q];
            }
        }
    }
    Ok(())
}

/// Adds a contact for every touching pair (`|r| <= a_i + a_j`) not yet in contact, and
/// refreshes the geometry when any formed; returns how many formed.
pub(crate) fn cell_form_touching<S: Space>(
    h: &S::CellMatrix,
    s: &[S::Vector],
    radii: &[f64],
    contacts: &mut ContactList<S>,
) -> Result<usize> {
    let rmax = radii.iter().cloned().fold(0.0, f64::max);
    let existing: HashSet<(u32, u32, S::Image)> = (0..contacts.len())
        .map(|c| {
            let (i, j, k) = (contacts.i[c], contacts.j[c], contacts.image[c]);
            if i < j {
                (i, j, k)
            } else {
                let mut m = k;
                for v in m.as_mut() {
                    *v = -*v;
                }
                (j, i, m)
            }
        })
        .collect();
    let mut found = vec![];
    cell_pairs_within::<S>(h, s, 2.0 * rmax, |i, j, k, r| {
        let t = radii[i] + radii[j];
        if r.length_squared() <= t * t && !existing.contains(&(i as u32, j as u32, k)) {
            found.push((i, j, k));
        }
    })?;
    let n = found.len();
    for (i, j, k) in found {
        let t = radii[i] + radii[j];
        contacts.push_image_unchecked(i, j, t, k);
    }
    if n > 0 {
        cell_geometry(h, s, contacts)?;
    }
    Ok(n)
}

/// Wraps every fractional coordinate back into `[0, 1)^DIM`, updating the image shifts
/// of the contacts so that their branch vectors are unchanged.
pub(crate) fn cell_wrap<S: Space>(s: &mut [S::Vector], contacts: &mut ContactList<S>) {
    let inside = |p: &S::Vector| (0..S::DIM).all(|k| (0.0..1.0).contains(&p.get(k)));
    if s.iter().all(inside) {
        return;
    }
    let mut moved = vec![S::Image::default(); s.len()];
    let mut any = false;
    for (p, m) in s.iter_mut().zip(moved.iter_mut()) {
        let f = floor_of(*p);
        if f != S::Vector::ZERO {
            for k in 0..S::DIM {
                m.as_mut()[k] = f.get(k) as i32;
            }
            *p -= f;
            any = true;
        }
    }
    if any {
        contacts.rewrap(&moved);
    }
}

/// An empty contact list of a periodic cell (it stores image shifts).
fn cell_contacts<S: Space>() -> ContactList<S> {
    let mut c = ContactList::empty();
    c.set_cell_periodic();
    c
}

/// serde (feature `serde`): a cell as its matrix (glam's layout: the columns, the cell
/// vectors); deserialising runs [`Cell::from_matrix`]'s checks.
#[cfg(feature = "serde")]
mod serde_impl {
    use super::*;
    use crate::error::serde_via;
    use serde::de::DeserializeOwned;
    use serde::{Deserialize, Serialize};

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct CellFields<M> {
        h: M,
    }
    fn build<S: Space>(h: S::CellMatrix) -> Result<Cell<S>> {
        for k in 0..S::DIM {
            crate::space::finite_vec("cell vector (m)", h.col(k))?;
        }
        positive("cell area (volume in 3D) det(h)", h.determinant())?;
        Ok(Cell { h })
    }
    serde_via!(impl[S: Space] Cell<S>, via CellFields<S::CellMatrix>,
        where [S::CellMatrix: Serialize + DeserializeOwned],
        |l| CellFields { h: l.h }, |f| build::<S>(f.h));
}
