//! Particle storage: the data the laws and integrators act on.
//!
//! [`ParticleStorage`] is what [`Simulation`](crate::Simulation) is generic over;
//! [`Particles`] is the structure-of-arrays implementation.

use crate::error::{Error, Result};
use crate::space::{Point, Space, Vector, D2};

/// What a particle belongs to, for loadings that act on groups (platens).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Group {
    /// An ordinary particle.
    #[default]
    Free,
    /// Bottom loading row (bottom platen).
    Bottom,
    /// Top loading row (top platen).
    Top,
}

impl Group {
    /// All groups, in index order.
    pub const ALL: [Group; 3] = [Group::Free, Group::Bottom, Group::Top];

    /// Index `0..3` of the group.
    pub fn index(self) -> usize {
        match self {
            Group::Free => 0,
            Group::Bottom => 1,
            Group::Top => 2,
        }
    }

    /// The group's name in files and scripts: `"free"`, `"bottom"` or `"top"`.
    pub fn name(self) -> &'static str {
        match self {
            Group::Free => "free",
            Group::Bottom => "bottom",
            Group::Top => "top",
        }
    }

    /// The group of a name ([`Self::name`], any case) or of its index (`"0"`, `"1"`,
    /// `"2"`); `None` for anything else.
    pub fn from_name(name: &str) -> Option<Group> {
        Group::ALL
            .into_iter()
            .find(|g| name.eq_ignore_ascii_case(g.name()) || name == g.index().to_string())
    }
}

/// Storage of a particle assembly in a [`Space`] (disks by default): positions (m),
/// velocities (m/s), radii (m), masses (kg per unit thickness in 2D, kg in 3D) and group
/// tags, one entry per particle.
///
/// Implementors keep the five slices the same length. Radii, masses and groups are fixed
/// for the life of a simulation; positions and velocities change every step.
pub trait ParticleStorage<S: Space = D2> {
    /// Number of particles.
    fn len(&self) -> usize;
    /// True when there are no particles.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Centres (m).
    fn positions(&self) -> &[S::Vector];
    /// Velocities (m/s).
    fn velocities(&self) -> &[S::Vector];
    /// Radii `a` (m).
    fn radii(&self) -> &[f64];
    /// Masses `m` (kg per unit thickness).
    fn masses(&self) -> &[f64];
    /// Group tags.
    fn groups(&self) -> &[Group];
    /// Positions and velocities mutably, with the fixed properties alongside.
    fn split_mut(&mut self) -> ParticlesMut<'_, S>;
}

/// Mutable kinematics and shared fixed properties of a storage, borrowed at once.
#[derive(Debug)]
pub struct ParticlesMut<'a, S: Space = D2> {
    /// Positions (m).
    pub x: &'a mut [S::Vector],
    /// Velocities (m/s).
    pub v: &'a mut [S::Vector],
    /// Radii (m).
    pub radii: &'a [f64],
    /// Masses (kg per unit thickness).
    pub masses: &'a [f64],
    /// Groups.
    pub groups: &'a [Group],
}

/// Structure-of-arrays particle storage.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Particles<S: Space = D2> {
    x: Vec<S::Vector>,
    v: Vec<S::Vector>,
    radius: Vec<f64>,
    mass: Vec<f64>,
    group: Vec<Group>,
}

/// Default tolerance for coincident centres, as a fraction of the smaller radius of a
/// pair: closer than `1e-6 a` two centres have no usable direction.
pub const COINCIDENT_FRACTION: f64 = 1e-6;

impl Particles {
    /// [`COINCIDENT_FRACTION`] (kept on the disk storage for existing callers).
    pub const COINCIDENT_FRACTION: f64 = COINCIDENT_FRACTION;
}

impl<S: Space> Particles<S> {
    /// Builds and validates the storage: equal lengths, finite positions and velocities,
    /// finite positive radii and masses, no two centres closer than
    /// [`COINCIDENT_FRACTION`] times the smaller radius.
    pub fn new<V: Point<Space = S>>(
        positions: Vec<V>,
        velocities: Vec<V>,
        radii: Vec<f64>,
        masses: Vec<f64>,
        groups: Vec<Group>,
    ) -> Result<Self>
    where
        S: Space<Vector = V>,
    {
        let n = positions.len();
        for (what, len) in [
            ("velocities", velocities.len()),
            ("radii", radii.len()),
            ("masses", masses.len()),
            ("groups", groups.len()),
        ] {
            crate::error::same_len(what, len, n)?;
        }
        let p = Self {
            x: positions,
            v: velocities,
            radius: radii,
            mass: masses,
            group: groups,
        };
        p.validate()?;
        p.check_separation(COINCIDENT_FRACTION)?;
        Ok(p)
    }

    /// The storage of already validated parts (a periodic assembly's); the simulation's
    /// builder validates it again.
    pub(crate) fn from_parts_unchecked(
        x: Vec<S::Vector>,
        v: Vec<S::Vector>,
        radius: Vec<f64>,
        mass: Vec<f64>,
        group: Vec<Group>,
    ) -> Self {
        Self {
            x,
            v,
            radius,
            mass,
            group,
        }
    }

    /// Monodisperse particles of radius `a` and density `rho` at rest (mass
    /// [`Space::particle_measure`]` rho`: `pi a^2 rho` for disks).
    pub fn uniform<V: Point<Space = S>>(
        positions: Vec<V>,
        a: f64,
        rho: f64,
        groups: Vec<Group>,
    ) -> Result<Self>
    where
        S: Space<Vector = V>,
    {
        let n = positions.len();
        let m = S::particle_measure(a) * rho;
        Self::new(positions, vec![V::ZERO; n], vec![a; n], vec![m; n], groups)
    }

    /// Checks finiteness and positivity of every entry.
    pub fn validate(&self) -> Result<()> {
        validate_storage(self)
    }

    /// Checks that no two centres are closer than `fraction` times the smaller radius
    /// (cell list, `O(N)`). Errors with the first offending pair.
    pub fn check_separation(&self, fraction: f64) -> Result<()> {
        check_separation(self, fraction)
    }

    /// Sets the group of particle `i`.
    ///
    /// Errors: [`Error::InvalidCount`] for a particle that does not exist.
    pub fn set_group(&mut self, i: usize, g: Group) -> Result<()> {
        match self.group.get_mut(i) {
            Some(slot) => {
                *slot = g;
                Ok(())
            }
            None => Err(Error::InvalidCount {
                what: "particle index",
                value: i,
                requirement: "< the number of particles",
            }),
        }
    }
}

/// Validation shared by every storage: finite kinematics, finite positive radii and masses.
pub fn validate_storage<S: Space, T: ParticleStorage<S> + ?Sized>(p: &T) -> Result<()> {
    let bad = |index, what, value, positive| Error::InvalidParticle {
        index,
        what,
        value,
        positive,
    };
    for (i, x) in p.positions().iter().enumerate() {
        if !x.is_finite() {
            return Err(bad(i, "position", x.first_bad(), ""));
        }
    }
    for (i, v) in p.velocities().iter().enumerate() {
        if !v.is_finite() {
            return Err(bad(i, "velocity", v.first_bad(), ""));
        }
    }
    positive_each("radius", p.radii())?;
    positive_each("mass", p.masses())
}

/// Checks that every particle's `what` (its radius, its mass) is finite and positive
/// ([`Error::InvalidParticle`] naming the first that is not).
pub(crate) fn positive_each(what: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|&v| !(v.is_finite() && v > 0.0)) {
        Some(index) => Err(Error::InvalidParticle {
            index,
            what,
            value: values[index],
            positive: " and positive",
        }),
        None => Ok(()),
    }
}

/// See [`Particles::check_separation`]; works on any storage.
pub fn check_separation<S: Space, T: ParticleStorage<S> + ?Sized>(
    p: &T,
    fraction: f64,
) -> Result<()> {
    if !(0.0..1.0).contains(&fraction) {
        return Err(Error::OutOfRange {
            what: "coincidence tolerance (fraction of the smaller radius)",
            value: fraction,
            range: "[0, 1)",
        });
    }
    let rmax = p.radii().iter().cloned().fold(0.0, f64::max);
    let tol_max = fraction * rmax;
    if p.len() < 2 || tol_max <= 0.0 {
        return Ok(());
    }
    let grid = crate::grid::CellGrid::<S>::build(p.positions(), tol_max.max(1e-300) * 4.0);
    let mut found = None;
    grid.for_each_pair(p.positions(), |i, j, d2| {
        if found.is_some() {
            return;
        }
        let tol = fraction * p.radii()[i].min(p.radii()[j]);
        if d2 <= tol * tol {
            found = Some((i.min(j), i.max(j), d2.sqrt(), tol));
        }
    });
    match found {
        Some((i, j, distance, tolerance)) => Err(Error::CoincidentCentres {
            i,
            j,
            distance,
            tolerance,
        }),
        None => Ok(()),
    }
}

impl<S: Space> ParticleStorage<S> for Particles<S> {
    fn len(&self) -> usize {
        self.x.len()
    }
    fn positions(&self) -> &[S::Vector] {
        &self.x
    }
    fn velocities(&self) -> &[S::Vector] {
        &self.v
    }
    fn radii(&self) -> &[f64] {
        &self.radius
    }
    fn masses(&self) -> &[f64] {
        &self.mass
    }
    fn groups(&self) -> &[Group] {
        &self.group
    }
    fn split_mut(&mut self) -> ParticlesMut<'_, S> {
        ParticlesMut {
            x: &mut self.x,
            v: &mut self.v,
            radii: &self.radius,
            masses: &self.mass,
            groups: &self.group,
        }
    }
}
