//! The persistent contact list, the rule that forms and breaks contacts, and the
//! Verlet-skin neighbour search that runs only when the rule lets contacts form.

use crate::error::{Error, Result};
use crate::grid::CellGrid;
use crate::space::{Point, Space, Vector, D2};
use std::collections::HashSet;

/// When contacts form and break (model.md section 8).
///
/// A pair touches when `|r| <= a_i + a_j` (`2a` for equal disks). It breaks when
/// `|r| > (a_i + a_j)(1 + b)`; `b = None` means never (sintered bonds, the default):
/// with `b = 0` a specimen cannot carry tension at all.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(remote = "Self", deny_unknown_fields))]
pub struct ContactRule {
    /// Whether new contacts form during the run when two particles touch. When false
    /// only the contacts of the initial configuration exist and no neighbour search
    /// ever runs.
    pub form_on_touch: bool,
    /// Break ratio `b`; `None`: contacts never break.
    pub break_ratio: Option<f64>,
    /// Verlet skin of the neighbour search, as a fraction of the mean radius.
    pub skin: f64,
}

impl Default for ContactRule {
    /// Sintered bonds that never break, and new contacts on touch (what lets a specimen
    /// go to 30 % strain in both tension and compression).
    fn default() -> Self {
        Self {
            form_on_touch: true,
            break_ratio: None,
            skin: 0.3,
        }
    }
}

impl ContactRule {
    /// Bonds of the initial configuration only: nothing forms, nothing breaks.
    pub fn bonded() -> Self {
        Self {
            form_on_touch: false,
            ..Self::default()
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if let Some(b) = self.break_ratio {
            if !(b.is_finite() && b >= 0.0) {
                return Err(Error::OutOfRange {
                    what: "break ratio b",
                    value: b,
                    range: "[0, inf) or never",
                });
            }
        }
        if !(self.skin.is_finite() && self.skin > 0.0) {
            return Err(Error::NonPositive {
                what: "neighbour skin fraction",
                value: self.skin,
            });
        }
        Ok(())
    }
}

/// A contact whose branch is shorter than this fraction of its touching distance has no
/// direction ([`Error::CoincidentCentres`]): the one tolerance of every contact geometry
/// (bounded, periodic along x, periodic cell, and the explicit step's own normals).
pub const COINCIDENT_BRANCH: f64 = 1e-9;

/// The unit normal and length of branch `r` of a contact with touching distance `touch`,
/// or `None` when it has no direction (shorter than [`COINCIDENT_BRANCH`]` touch`, or not
/// finite).
#[inline]
pub(crate) fn normal_and_length<V: Vector>(r: V, touch: f64) -> Option<(V, f64)> {
    let len = r.length();
    (len.is_finite() && len > COINCIDENT_BRANCH * touch).then(|| (r / len, len))
}

/// The contacts of an assembly, structure of arrays: the pair, its touching distance
/// `a_i + a_j`, its current geometry (unit normal from `i` to `j`, length) and its
/// dashpot coefficient `eta_hat` (set by the contact law every step).
#[derive(Debug, Clone, PartialEq)]
pub struct ContactList<S: Space = D2> {
    pub(crate) i: Vec<u32>,
    pub(crate) j: Vec<u32>,
    pub(crate) touch: Vec<f64>,
    pub(crate) normal: Vec<S::Vector>,
    pub(crate) length: Vec<f64>,
    pub(crate) eta_hat: Vec<f64>,
    /// Incremented whenever a contact is added or removed.
    pub(crate) version: u64,
    /// In a periodic domain each contact's image shift `k` (whole periods along each
    /// axis; its branch is `x_j + (k_x W_x, k_y W_y, 0) - x_i` in a domain periodic along x
    /// (and y), `h (s_j + k - s_i)` in a periodic cell). Empty in a bounded domain, which
    /// pays nothing for it.
    pub(crate) image: Vec<S::Image>,
    pub(crate) periodic: Periodicity,
}

/// Which images a contact list's branches go through.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) enum Periodicity {
    /// Bounded: no images.
    #[default]
    None,
    /// Periodic along x, or along x and y, with these periods; bounded along the others.
    Lateral(Periods),
    /// A periodic cell: the geometry comes from the cell (`periodic::PeriodicAssembly`).
    Cell,
}

/// The periods (m) of a domain periodic along x (`[Some(W), None]`) or along x and y
/// (`[Some(W_x), Some(W_y)]`, spheres), bounded along the other axes: the one place that
/// shifts a branch through its image and finds a pair's nearest image.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Periods(pub(crate) [Option<f64>; 2]);

impl Periods {
    /// The periods of a domain periodic along the first axes (`periods[k]` as in
    /// [`crate::contact::AssemblyState::periods`]); `None` when it is periodic along none.
    pub(crate) fn of(periods: [Option<f64>; 3]) -> Option<Self> {
        let p = Self([periods[0], periods[1]]);
        p.0.iter().any(Option::is_some).then_some(p)
    }
    /// `r + (k_x W_x, k_y W_y, 0)`: a branch through image `k`.
    #[inline]
    pub(crate) fn shift<V: Vector>(&self, mut r: V, k: &[i32]) -> V {
        for (a, w) in self.0.iter().enumerate() {
            if let (Some(w), Some(&k)) = (w, k.get(a)) {
                r.set(a, r.get(a) + k as f64 * w);
            }
        }
        r
    }
    /// The image `k` of the nearest image of separation `r` (`k_a = -round(r_a / W_a)`
    /// along each periodic axis, 0 along the others).
    #[inline]
    pub(crate) fn nearest<V: Vector>(&self, r: V) -> [i32; 2] {
        let mut k = [0; 2];
        for (a, w) in self.0.iter().enumerate() {
            if let Some(w) = w {
                k[a] = -(r.get(a) / w).round() as i32;
            }
        }
        k
    }
    /// The image shift of `k` whole periods along x and y, in `S`'s image type.
    #[inline]
    pub(crate) fn image<S: Space>(k: [i32; 2]) -> S::Image {
        let mut img = S::Image::default();
        for (v, k) in img.as_mut().iter_mut().zip(k) {
            *v = k;
        }
        img
    }
    /// The first two components of image `k`.
    #[inline]
    pub(crate) fn lateral(k: &[i32]) -> [i32; 2] {
        [k[0], k.get(1).copied().unwrap_or(0)]
    }
}

impl Default for ContactList {
    /// An empty list of disk contacts ([`ContactList::empty`] in any dimension).
    fn default() -> Self {
        Self::empty()
    }
}

impl<S: Space> ContactList<S> {
    /// An empty contact list.
    pub fn empty() -> Self {
        Self {
            i: vec![],
            j: vec![],
            touch: vec![],
            normal: vec![],
            length: vec![],
            eta_hat: vec![],
            version: 0,
            image: vec![],
            periodic: Periodicity::None,
        }
    }
}

impl<S: Space> ContactList<S> {
    /// Topology version: changes whenever a contact forms or breaks (so that a solver can
    /// keep its symbolic analysis while it does not).
    pub fn topology_version(&self) -> u64 {
        self.version
    }

    /// Number of contacts.
    pub fn len(&self) -> usize {
        self.i.len()
    }
    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.i.is_empty()
    }
    /// First particle of each contact.
    pub fn first(&self) -> &[u32] {
        &self.i
    }
    /// Second particle of each contact.
    pub fn second(&self) -> &[u32] {
        &self.j
    }
    /// Unit normals `n = (x_j - x_i)/|x_j - x_i|` (as of the last geometry update).
    pub fn normals(&self) -> &[S::Vector] {
        &self.normal
    }
    /// Lengths `|x_j - x_i|` (m).
    pub fn lengths(&self) -> &[f64] {
        &self.length
    }
    /// Image shifts `k` of a periodic domain (whole periods along each axis: the branch is
    /// `x_j + (k_x W_x, k_y W_y, 0) - x_i` in a domain periodic along x or x and y); `None`
    /// in a bounded domain.
    pub fn images(&self) -> Option<&[S::Image]> {
        (self.periodic != Periodicity::None).then_some(self.image.as_slice())
    }
    /// The period along x (m) of a domain periodic along x (or along x and y); `None`
    /// otherwise.
    pub fn period_x(&self) -> Option<f64> {
        match self.periodic {
            Periodicity::Lateral(p) => p.0[0],
            _ => None,
        }
    }
    /// The period along y (m) of a domain periodic along x and y; `None` otherwise.
    pub fn period_y(&self) -> Option<f64> {
        match self.periodic {
            Periodicity::Lateral(p) => p.0[1],
            _ => None,
        }
    }
    /// Branch vector of contact `c` from the positions `x` in a bounded domain or one
    /// periodic along x or x and y (through its image there). A periodic cell's branches
    /// go through its cell matrix: `periodic::PeriodicAssembly::branch`.
    #[inline]
    pub fn branch(&self, x: &[S::Vector], c: usize) -> S::Vector {
        let r = x[self.j[c] as usize] - x[self.i[c] as usize];
        match self.periodic {
            Periodicity::Lateral(p) => p.shift(r, self.image[c].as_ref()),
            _ => r,
        }
    }
    /// A bounded contact list with the pairs, touching distances, normals and lengths of
    /// a law's view (coefficients zero).
    pub(crate) fn from_geometry(g: &crate::contact::ContactGeometry<'_, S>) -> Self {
        let mut c = Self::empty();
        for k in 0..g.first.len() {
            c.push_unchecked(g.first[k] as usize, g.second[k] as usize, g.touching[k]);
        }
        c.normal.copy_from_slice(g.normals);
        c.length.copy_from_slice(g.lengths);
        c
    }
    /// Makes this the (empty) contact list of a periodic cell.
    pub(crate) fn set_cell_periodic(&mut self) {
        self.periodic = Periodicity::Cell;
        self.image = vec![S::Image::default(); self.len()];
    }
    /// Makes this the contact list of a periodic cell with fractional coordinates `s`,
    /// giving each contact the image shift of the nearest image of its pair (minimum
    /// image: `k = -round(s_j - s_i)` per axis).
    pub(crate) fn set_cell_minimum_image(&mut self, s: &[S::Vector]) {
        self.periodic = Periodicity::Cell;
        self.image = (0..self.len())
            .map(|c| {
                let d = s[self.j[c] as usize] - s[self.i[c] as usize];
                let mut k = S::Image::default();
                for (a, v) in k.as_mut().iter_mut().enumerate() {
                    *v = (-d.get(a)).round() as i32;
                }
                k
            })
            .collect();
    }
    /// Makes this the contact list of a domain periodic along x (or x and y) with periods
    /// `p`, giving each contact the image of the nearest image of its pair (minimum
    /// image). Crate use: the simulation's domain sets it.
    pub(crate) fn set_periods(&mut self, x: &[S::Vector], p: Periods) {
        self.periodic = Periodicity::Lateral(p);
        self.image = (0..self.len())
            .map(|c| {
                let r = x[self.j[c] as usize] - x[self.i[c] as usize];
                Periods::image::<S>(p.nearest(r))
            })
            .collect();
    }
    /// Adds contact `(i, j)` through image `k` (periodic domains).
    pub(crate) fn push_image_unchecked(&mut self, i: usize, j: usize, touch: f64, k: S::Image) {
        self.push_unchecked(i, j, touch);
        if let Some(last) = self.image.last_mut() {
            *last = k;
        }
    }
    /// After particles moved by whole periods, `wrapped[p]` of them along each axis,
    /// keeps every branch vector: `k += wrapped[j] - wrapped[i]`.
    pub(crate) fn rewrap(&mut self, wrapped: &[S::Image]) {
        for c in 0..self.image.len() {
            let (wi, wj) = (wrapped[self.i[c] as usize], wrapped[self.j[c] as usize]);
            let k = self.image[c].as_mut();
            for ((k, wj), wi) in k.iter_mut().zip(wj.as_ref()).zip(wi.as_ref()) {
                *k += wj - wi;
            }
        }
    }
    /// Touching distances `a_i + a_j` (m).
    pub fn touching(&self) -> &[f64] {
        &self.touch
    }
    /// Dashpot coefficients `eta_hat` (N s/m per unit thickness).
    pub fn eta_hat(&self) -> &[f64] {
        &self.eta_hat
    }

    /// Multiplies the touching distances and lengths by `f` (a specimen rescaled).
    pub(crate) fn scale_lengths(&mut self, f: f64) {
        self.touch.iter_mut().for_each(|t| *t *= f);
        self.length.iter_mut().for_each(|t| *t *= f);
    }

    /// Reserves room for `n` more contacts.
    pub fn reserve(&mut self, n: usize) {
        self.i.reserve_exact(n);
        self.j.reserve_exact(n);
        self.touch.reserve_exact(n);
        self.normal.reserve_exact(n);
        self.length.reserve_exact(n);
        self.eta_hat.reserve_exact(n);
    }

    /// Adds a contact between particles `i` and `j` with touching distance `touch` (m;
    /// normally `a_i + a_j`); its geometry is filled by the next update.
    ///
    /// Errors: [`Error::SelfContact`] for `i == j`, [`Error::ContactIndexOutOfRange`] for
    /// an index beyond `u32::MAX - 1` (contacts store 32-bit indices; nothing is
    /// truncated), [`Error::NonFinite`] / [`Error::NonPositive`] for a touching distance
    /// that is not a finite positive length. Whether `i` and `j` exist is checked when the
    /// list is given to a simulation ([`Self::check_indices`]).
    pub fn push(&mut self, i: usize, j: usize, touch: f64) -> Result<()> {
        let contact = self.len();
        if i == j {
            return Err(Error::SelfContact {
                contact,
                particle: i,
            });
        }
        for particle in [i, j] {
            if particle >= u32::MAX as usize {
                return Err(Error::ContactIndexOutOfRange {
                    contact,
                    particle,
                    particles: u32::MAX as usize,
                });
            }
        }
        crate::error::positive("touching distance of a contact (m)", touch)?;
        self.push_unchecked(i, j, touch);
        Ok(())
    }

    /// Checks that every contact names particles below `n` (that they are distinct is
    /// guaranteed by [`Self::push`]).
    pub fn check_indices(&self, n: usize) -> Result<()> {
        for (contact, (&i, &j)) in self.i.iter().zip(&self.j).enumerate() {
            for particle in [i as usize, j as usize] {
                if particle >= n {
                    return Err(Error::ContactIndexOutOfRange {
                        contact,
                        particle,
                        particles: n,
                    });
                }
            }
        }
        Ok(())
    }

    /// [`Self::push`] for indices and distances the crate produced itself.
    pub(crate) fn push_unchecked(&mut self, i: usize, j: usize, touch: f64) {
        debug_assert!(i < u32::MAX as usize && j < u32::MAX as usize);
        self.i.push(i as u32);
        self.j.push(j as u32);
        self.touch.push(touch);
        self.normal.push(S::Vector::axis(0));
        self.length.push(touch);
        self.eta_hat.push(0.0);
        if self.periodic != Periodicity::None {
            self.image.push(S::Image::default());
        }
        self.version += 1;
    }

    fn swap_remove(&mut self, c: usize) {
        self.i.swap_remove(c);
        self.j.swap_remove(c);
        self.touch.swap_remove(c);
        self.normal.swap_remove(c);
        self.length.swap_remove(c);
        self.eta_hat.swap_remove(c);
        if !self.image.is_empty() {
            self.image.swap_remove(c);
        }
        self.version += 1;
    }

    /// All pairs with `|r| <= a_i + a_j` (cell list).
    ///
    /// Errors: as [`Self::detect_within`].
    pub fn detect<V: Point<Space = S>>(x: &[V], radii: &[f64]) -> Result<Self>
    where
        S: Space<Vector = V>,
    {
        Self::detect_within(x, radii, 1.0)
    }

    /// All pairs with `|r| <= factor (a_i + a_j)` (cell list); `factor >= 1` bonds pairs
    /// separated by a small gap (sintered necks).
    ///
    /// Errors: [`Error::LengthMismatch`] for radii and positions of different lengths,
    /// [`Error::InvalidParticle`] for a non-finite position or radius or a radius that is
    /// not positive, [`Error::OutOfRange`] for `factor` outside `[1, 2]`.
    pub fn detect_within<V: Point<Space = S>>(x: &[V], radii: &[f64], factor: f64) -> Result<Self>
    where
        S: Space<Vector = V>,
    {
        crate::error::same_len("radii", radii.len(), x.len())?;
        if !(1.0..=2.0).contains(&factor) {
            return Err(Error::OutOfRange {
                what: "bonding distance factor",
                value: factor,
                range: "[1, 2]",
            });
        }
        let invalid = |index, what, value, positive| Error::InvalidParticle {
            index,
            what,
            value,
            positive,
        };
        if let Some(i) = x.iter().position(|p| !p.is_finite()) {
            return Err(invalid(i, "position", x[i].first_bad(), ""));
        }
        if let Some(i) = radii.iter().position(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(invalid(i, "radius", radii[i], " and positive"));
        }
        let mut list = Self::empty();
        if x.is_empty() {
            return Ok(list);
        }
        let rmax = radii.iter().cloned().fold(0.0, f64::max);
        let grid = CellGrid::<S>::build(x, 2.0 * rmax * factor);
        let mut pairs: Vec<(u32, u32)> = vec![];
        grid.for_each_pair(x, |i, j, d2| {
            let t = (radii[i] + radii[j]) * factor;
            if d2 <= t * t {
                pairs.push((i.min(j) as u32, i.max(j) as u32));
            }
        });
        pairs.sort_unstable();
        list.reserve(pairs.len());
        for (i, j) in pairs {
            let (i, j) = (i as usize, j as usize);
            list.push_unchecked(i, j, radii[i] + radii[j]);
        }
        Ok(list)
    }

    /// Recomputes normals and lengths from the positions. Errors on a contact whose
    /// centres coincide (no direction) or are not finite
    /// ([`Error::CoincidentCentres`]), or that names a particle beyond `x`
    /// ([`Error::ContactIndexOutOfRange`]).
    pub fn update_geometry(&mut self, x: &[S::Vector]) -> Result<()> {
        self.update_geometry_range(x, 0, self.i.len())
    }

    /// [`Self::update_geometry`] split over `pool` in fixed chunks of contacts (each
    /// contact's geometry depends on nothing else: the result is that of one thread).
    pub fn update_geometry_in(
        &mut self,
        x: &[S::Vector],
        pool: Option<&rayon::ThreadPool>,
    ) -> Result<()> {
        use rayon::prelude::*;
        const CHUNK: usize = 8192;
        // Fewer contacts than four chunks: threads cost more than they save.
        let Some(pool) = pool.filter(|_| self.i.len() >= 4 * CHUNK) else {
            return self.update_geometry(x);
        };
        if self.periodic == Periodicity::Cell {
            return self.update_geometry(x);
        }
        let period = match self.periodic {
            Periodicity::Lateral(p) => Some(p),
            _ => None,
        };
        let (ii, jj, touch, image) = (&self.i, &self.j, &self.touch, &self.image);
        let bad = pool.install(|| {
            self.length
                .par_chunks_mut(CHUNK)
                .zip(self.normal.par_chunks_mut(CHUNK))
                .enumerate()
                .filter_map(|(b, (ls, ns))| {
                    let mut bad = None;
                    for (q, (l, n)) in ls.iter_mut().zip(ns.iter_mut()).enumerate() {
                        let c = b * CHUNK + q;
                        let (Some(xj), Some(xi)) = (x.get(jj[c] as usize), x.get(ii[c] as usize))
                        else {
                            bad = bad.or(Some(c));
                            continue;
                        };
                        let mut r = *xj - *xi;
                        if let Some(p) = period {
                            r = p.shift(r, image[c].as_ref());
                        }
                        let len = r.length();
                        if !(len.is_finite() && len > COINCIDENT_BRANCH * touch[c]) && bad.is_none()
                        {
                            bad = Some(c);
                        }
                        *l = len;
                        *n = r / len;
                    }
                    bad
                })
                .min()
        });
        match bad {
            Some(c) => self.update_geometry_range(x, c, c + 1),
            None => Ok(()),
        }
    }

    fn update_geometry_range(&mut self, x: &[S::Vector], from: usize, to: usize) -> Result<()> {
        debug_assert!(
            self.periodic != Periodicity::Cell,
            "a periodic cell's geometry comes from its cell"
        );
        for c in from..to {
            let (a, b) = (self.i[c] as usize, self.j[c] as usize);
            let (Some(xa), Some(xb)) = (x.get(a), x.get(b)) else {
                return Err(Error::ContactIndexOutOfRange {
                    contact: c,
                    particle: a.max(b),
                    particles: x.len(),
                });
            };
            let mut r = *xb - *xa;
            if let Periodicity::Lateral(p) = self.periodic {
                r = p.shift(r, self.image[c].as_ref());
            }
            let len = r.length();
            let tol = COINCIDENT_BRANCH * self.touch[c];
            if !(len.is_finite() && len > tol) {
                return Err(Error::CoincidentCentres {
                    i: a,
                    j: b,
                    distance: len,
                    tolerance: tol,
                });
            }
            self.length[c] = len;
            self.normal[c] = r / len;
        }
        Ok(())
    }

    /// Contacts per particle (coordination of each particle).
    pub fn coordination(&self, n: usize) -> Vec<u32> {
        let mut z = vec![0u32; n];
        for c in 0..self.len() {
            z[self.i[c] as usize] += 1;
            z[self.j[c] as usize] += 1;
        }
        z
    }
}

/// Verlet-skin neighbour search: candidate pairs within `a_i + a_j + skin` that are not
/// yet in contact, rebuilt only when some particle has moved more than half the skin.
#[derive(Debug, Clone)]
pub struct NeighbourSearch<S: Space = D2> {
    skin: f64,
    x_ref: Vec<S::Vector>,
    /// Candidate pairs and their image along x and y (0 in a bounded domain).
    candidates: Vec<(u32, u32, [i32; 2])>,
    grid: CellGrid<S>,
    rebuilds: u64,
    periods: Option<Periods>,
}

impl<S: Space> NeighbourSearch<S> {
    /// A search with skin `skin` (m).
    pub fn new(skin: f64) -> Self {
        Self {
            skin,
            x_ref: vec![],
            candidates: vec![],
            grid: CellGrid::build(&[], 1.0),
            rebuilds: 0,
            periods: None,
        }
    }

    /// Number of candidate lists built so far.
    pub fn rebuilds(&self) -> u64 {
        self.rebuilds
    }

    /// Writes the reference positions, the candidates in their order and the rebuild
    /// count (a checkpoint).
    pub(crate) fn save_state(&self, w: &mut crate::checkpoint::StateWriter) {
        w.vectors(&self.x_ref);
        w.u64s(
            &self
                .candidates
                .iter()
                .flat_map(|&(i, j, k)| [i as u64, j as u64, k[0] as i64 as u64, k[1] as i64 as u64])
                .collect::<Vec<_>>(),
        );
        w.u64(self.rebuilds);
    }

    /// Reads what [`Self::save_state`] wrote, for `n` particles.
    pub(crate) fn restore_state(
        &mut self,
        r: &mut crate::checkpoint::StateReader<'_>,
        n: usize,
    ) -> Result<()> {
        let bad = |what: &str| Error::Checkpoint {
            what: format!("neighbour search: {what}"),
        };
        let x = r.f64s()?;
        if !(x.is_empty() || x.len() == n * S::DIM) {
            return Err(bad("reference positions of another particle count"));
        }
        let x_ref = crate::checkpoint::unflatten(&x);
        let c = r.u64s()?;
        if c.len() % 4 != 0 {
            return Err(bad("malformed candidates"));
        }
        let mut candidates = Vec::with_capacity(c.len() / 4);
        for q in c.chunks(4) {
            let (i, j) = (q[0] as usize, q[1] as usize);
            if i >= n || j >= n {
                return Err(bad("a candidate names a particle beyond the count"));
            }
            candidates.push((i as u32, j as u32, [q[2] as i64 as i32, q[3] as i64 as i32]));
        }
        self.rebuilds = r.u64()?;
        self.x_ref = x_ref;
        self.candidates = candidates;
        Ok(())
    }

    /// The same search in a domain periodic along x (or x and y) with periods `p`.
    pub(crate) fn with_periods(mut self, p: Periods) -> Self {
        self.periods = Some(p);
        self
    }

    fn rebuild(&mut self, x: &[S::Vector], radii: &[f64], contacts: &ContactList<S>) {
        let rmax = radii.iter().cloned().fold(0.0, f64::max);
        let cut = 2.0 * rmax + self.skin;
        self.candidates.clear();
        let skin = self.skin;
        match self.periods {
            None => {
                self.grid.rebuild(x, cut);
                let existing: HashSet<(u32, u32)> = contacts
                    .i
                    .iter()
                    .zip(contacts.j.iter())
                    .map(|(&a, &b)| (a.min(b), a.max(b)))
                    .collect();
                let cand = &mut self.candidates;
                self.grid.for_each_pair(x, |i, j, d2| {
                    let reach = radii[i] + radii[j] + skin;
                    let key = (i.min(j) as u32, i.max(j) as u32);
                    if d2 <= reach * reach && !existing.contains(&key) {
                        cand.push((key.0, key.1, [0; 2]));
                    }
                });
            }
            Some(p) => {
                let existing: HashSet<(u32, u32, [i32; 2])> = (0..contacts.len())
                    .map(|c| {
                        let k = Periods::lateral(contacts.image[c].as_ref());
                        canonical(contacts.i[c], contacts.j[c], k)
                    })
                    .collect();
                let cand = &mut self.candidates;
                periodic_pairs::<S>(x, p, cut, |i, j, k, d2| {
                    let reach = radii[i as usize] + radii[j as usize] + skin;
                    if d2 <= reach * reach && !existing.contains(&(i, j, k)) {
                        cand.push((i, j, k));
                    }
                });
            }
        }
        self.x_ref.clear();
        self.x_ref.extend_from_slice(x);
        self.rebuilds += 1;
    }

    /// Forms the contacts of pairs that now touch (rebuilding the candidates first if a
    /// particle moved more than half the skin). Returns the number formed.
    pub fn form(&mut self, x: &[S::Vector], radii: &[f64], contacts: &mut ContactList<S>) -> usize {
        let half = 0.25 * self.skin * self.skin;
        let moved = self.x_ref.len() != x.len()
            || match self.periods {
                None => x
                    .iter()
                    .zip(self.x_ref.iter())
                    .any(|(a, b)| (*a - *b).length_squared() > half),
                // Through the seams: the nearest image of the displacement (a wrap is no move).
                Some(p) => x.iter().zip(self.x_ref.iter()).any(|(a, b)| {
                    let d = *a - *b;
                    p.shift(d, &p.nearest(d)).length_squared() > half
                }),
            };
        if moved {
            self.rebuild(x, radii, contacts);
        }
        let mut formed = 0;
        let mut k = 0;
        while k < self.candidates.len() {
            let (i, j, _) = self.candidates[k];
            let (iu, ju) = (i as usize, j as usize);
            let t = radii[iu] + radii[ju];
            let mut r = x[ju] - x[iu];
            // Through the seams, the nearest image (unique within the search distance, as
            // each period exceeds twice it): particles may have wrapped since the rebuild.
            let mut img = [0; 2];
            if let Some(p) = self.periods {
                img = p.nearest(r);
                r = p.shift(r, &img);
            }
            if r.length_squared() <= t * t {
                if self.periods.is_some() {
                    contacts.push_image_unchecked(iu, ju, t, Periods::image::<S>(img));
                } else {
                    contacts.push_unchecked(iu, ju, t);
                }
                self.candidates.swap_remove(k);
                formed += 1;
            } else {
                k += 1;
            }
        }
        formed
    }

    /// Makes a broken pair a candidate again.
    pub fn readmit(&mut self, i: u32, j: u32) {
        self.candidates.push((i.min(j), i.max(j), [0; 2]));
    }

    /// Makes a broken pair through image `k` a candidate again (periodic domains).
    pub(crate) fn readmit_image(&mut self, i: u32, j: u32, k: &[i32]) {
        self.candidates.push(canonical(i, j, Periods::lateral(k)));
    }
}

/// `(i, j, k)` with `i <= j` for the same pair and image (`(j, i, -k)` is the same contact).
#[inline]
fn canonical(i: u32, j: u32, k: [i32; 2]) -> (u32, u32, [i32; 2]) {
    if i < j || (i == j && k >= [0; 2]) {
        (i, j, k)
    } else {
        (j, i, [-k[0], -k[1]])
    }
}

/// Every pair `(i, j, k)`, `i < j`, or `i == j` with `k` lexicographically positive, whose
/// image distance `|x_j + (k_x W_x, k_y W_y, 0) - x_i|` is at most `cut`, with its squared
/// distance: a cell list over the particles and their ghosts one period to each side
/// along each periodic axis, corners included (each period must exceed `2 cut`).
pub(crate) fn periodic_pairs<S: Space>(
    x: &[S::Vector],
    p: Periods,
    cut: f64,
    mut f: impl FnMut(u32, u32, [i32; 2], f64),
) {
    let n = x.len();
    let mut pts: Vec<S::Vector> = x.to_vec();
    let mut owner: Vec<(u32, [i32; 2])> = (0..n as u32).map(|i| (i, [0; 2])).collect();
    // The shifts of particle `q` along axis `a`: itself, and one period up (down) when it
    // lies within `cut` of the lower (upper) face.
    let shifts = |q: &S::Vector, a: usize| -> ([i32; 3], usize) {
        let mut s = [0, 0, 0];
        let mut m = 1;
        if let Some(w) = p.0[a] {
            if q.get(a) < cut {
                s[m] = 1;
                m += 1;
            }
            if q.get(a) > w - cut {
                s[m] = -1;
                m += 1;
            }
        }
        (s, m)
    };
    for (i, q) in x.iter().enumerate() {
        let (sx, mx) = shifts(q, 0);
        let (sy, my) = shifts(q, 1);
        for &kx in &sx[..mx] {
            for &ky in &sy[..my] {
                if kx == 0 && ky == 0 {
                    continue;
                }
                pts.push(p.shift(*q, &[kx, ky]));
                owner.push((i as u32, [kx, ky]));
            }
        }
    }
    let grid = CellGrid::<S>::build(&pts, cut);
    let mut seen: HashSet<(u32, u32, [i32; 2])> = HashSet::new();
    grid.for_each_pair(&pts, |a, b, d2| {
        if d2 > cut * cut {
            return;
        }
        let ((i, ki), (j, kj)) = (owner[a], owner[b]);
        // At least one original: a ghost-ghost pair repeats one of those.
        if ki != [0; 2] && kj != [0; 2] {
            return;
        }
        let key = canonical(i, j, [kj[0] - ki[0], kj[1] - ki[1]]);
        if key.0 == key.1 && key.2 == [0; 2] {
            return;
        }
        if seen.insert(key) {
            f(key.0, key.1, key.2, d2);
        }
    });
}

/// Removes contacts longer than `(a_i + a_j)(1 + b)`; calls `on_break(i, j)` for each.
/// Uses the lengths of the last geometry update. Returns the number broken.
pub fn break_contacts<S: Space>(
    contacts: &mut ContactList<S>,
    b: f64,
    mut on_break: impl FnMut(u32, u32),
) -> Result<usize> {
    break_contacts_images(contacts, b, |i, j, _| on_break(i, j))
}

/// [`break_contacts`] telling `on_break` each broken contact's image count too (0 in a
/// bounded domain).
pub(crate) fn break_contacts_images<S: Space>(
    contacts: &mut ContactList<S>,
    b: f64,
    mut on_break: impl FnMut(u32, u32, S::Image),
) -> Result<usize> {
    crate::error::nonnegative("break ratio b", b)?;
    let mut broken = 0;
    let mut c = 0;
    while c < contacts.len() {
        if contacts.length[c] > contacts.touch[c] * (1.0 + b) {
            let k = contacts.image.get(c).copied().unwrap_or_default();
            on_break(contacts.i[c], contacts.j[c], k);
            contacts.swap_remove(c);
            broken += 1;
        } else {
            c += 1;
        }
    }
    Ok(broken)
}

#[cfg(feature = "serde")]
crate::error::serde_validated!(ContactRule);
