//! Loadings: external forces and platen motions a scene declares.
//!
//! A [`Loading`] adds forces to the particles and may constrain a group's motion along
//! the loading axis ([`Space::AXIS`]: y in 2D, z in 3D) or in full ([`GroupMotion`]).
//! Every loading is written once for every [`Space`]. Implemented: [`UniaxialStress`] (constant stress through rigid
//! platens or as row forces), [`StrainRate`] (constant true strain rate of the platens)
//! and [`Gravity`].

use crate::error::{finite, Error, Result};
use crate::particles::Group;
use crate::space::finite_vec;
use crate::space::{Point, Space, Vector, D2};

/// How the particles of a group move ("axial": along [`Space::AXIS`]; "lateral": the
/// other axes).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum GroupMotion<S: Space = D2> {
    /// Each particle on its own.
    #[default]
    Free,
    /// All members share one axial velocity (a rigid frictionless platen); each member
    /// stays free laterally. The group moves under the sum of the axial forces on its
    /// members.
    RigidAxial,
    /// All members move axially with this velocity (m/s); free laterally.
    PrescribedAxial(f64),
    /// All members move with this velocity (m/s) along every axis: a rigid wall (a shear
    /// cell's, [`GroupVelocity`]).
    Prescribed(S::Vector),
}

impl<S: Space> GroupMotion<S> {
    /// The prescribed axial velocity, if any.
    pub fn prescribed_axial(&self) -> Option<f64> {
        self.prescribed_component(S::AXIS)
    }
    /// The prescribed velocity component along axis `k` (m/s), if any.
    pub fn prescribed_component(&self, k: usize) -> Option<f64> {
        match *self {
            GroupMotion::PrescribedAxial(v) if k == S::AXIS => Some(v),
            GroupMotion::Prescribed(v) => Some(v.get(k)),
            _ => None,
        }
    }
}

/// Motion of each group, indexed by [`Group::index`].
pub type GroupMotions<S = D2> = [GroupMotion<S>; 3];

/// What a loading sees of the assembly.
#[derive(Debug, Clone, Copy)]
pub struct LoadContext<'a, S: Space = D2> {
    /// Positions (m).
    pub positions: &'a [S::Vector],
    /// Velocities (m/s).
    pub velocities: &'a [S::Vector],
    /// Radii (m).
    pub radii: &'a [f64],
    /// Masses (kg per unit thickness).
    pub masses: &'a [f64],
    /// Groups.
    pub groups: &'a [Group],
    /// Time (s).
    pub time: f64,
    /// The period along x (m) of a domain periodic along x (or x and y), `None` when
    /// bounded along x.
    pub period_x: Option<f64>,
    /// The period along y (m) of a domain periodic along x and y (spheres), `None` when
    /// bounded along y.
    pub period_y: Option<f64>,
}

impl<S: Space> LoadContext<'_, S> {
    /// Width of the specimen (m): its envelope's `max(x + a) - min(x - a)`, or the period of
    /// a domain periodic along x.
    pub fn width(&self) -> f64 {
        match self.period_x {
            Some(w) => w,
            None => crate::measure::Extent::<S>::of(self.positions, self.radii).width(),
        }
    }
    /// The cross-section an axial load acts on ([`Space::cross_section`] of the envelope,
    /// the periods replacing its x (and y) extents in a domain periodic along those): the
    /// width (m) in 2D, an area (m^2) in 3D.
    pub fn cross_section(&self) -> f64 {
        let mut e = crate::measure::Extent::<S>::of(self.positions, self.radii).size();
        for (a, w) in [self.period_x, self.period_y].into_iter().enumerate() {
            if let (Some(w), true) = (w, a < S::DIM - 1) {
                e.set(a, w);
            }
        }
        S::cross_section(e)
    }
}

/// An external loading, in a [`Space`] (disks by default).
pub trait Loading<S: Space = D2>: Send {
    /// Short name.
    fn name(&self) -> &'static str;
    /// Adds this loading's forces (N per unit thickness) to `forces` and sets the group
    /// motions it imposes.
    fn apply(
        &mut self,
        ctx: &LoadContext<'_, S>,
        forces: &mut [S::Vector],
        motions: &mut GroupMotions<S>,
    ) -> Result<()>;
    /// Whether [`Loading::apply`] adds forces (false for purely kinematic loadings, so
    /// the simulation can skip the force buffer).
    fn adds_forces(&self) -> bool {
        true
    }
    /// The axial stress (`sigma_yy` in 2D: Pa m per unit thickness, force per length;
    /// `sigma_zz` in 3D: Pa; positive in tension), if it prescribes one.
    fn axial_stress(&self) -> Option<f64> {
        None
    }
    /// The groups whose motion [`Loading::apply`] sets (a platen, a prescribed velocity):
    /// two loadings of one simulation that set the same group's motion are refused when
    /// it is built ([`crate::Error::ConflictingLoadings`]), instead of the last one
    /// silently winning. A loading that sets a motion must list its group here.
    fn moved_groups(&self) -> Vec<Group> {
        Vec::new()
    }
}

/// How a uniaxial stress is transmitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum Transmission {
    /// Rigid frictionless platens: the top and bottom groups each move with one axial
    /// velocity (along `Space::AXIS`), free laterally; the load acts on the platen as a whole.
    Platens,
    /// Forces on the tagged particles themselves, `F / n` each, corrected linearly in `x`
    /// so that both rows' force centroids lie at the same `x` (zero net torque; equal
    /// forces when the rows' mean `x` coincide). Errors if the correction would reverse a
    /// force.
    RowForces,
}

/// Constant uniaxial stress `s` (positive: tension) on the top and bottom groups:
/// a total force `s * width` (`s * area` in 3D) up on the top group and down on the
/// bottom one, the width being the current envelope width (true stress). Row forces
/// balance the torque in 2D; in 3D they are refused (use platens).
#[derive(Debug, Clone)]
pub struct UniaxialStress {
    stress: f64,
    transmission: Transmission,
    top: Vec<usize>,
    bottom: Vec<usize>,
}

impl UniaxialStress {
    /// Stress `stress` (force per length, positive in tension) transmitted as given.
    pub fn new(stress: f64, transmission: Transmission) -> Result<Self> {
        finite("uniaxial stress", stress)?;
        Ok(Self {
            stress,
            transmission,
            top: vec![],
            bottom: vec![],
        })
    }

    fn rows(&mut self, groups: &[Group]) -> Result<()> {
        if self.top.is_empty() {
            self.top = members(groups, Group::Top);
            self.bottom = members(groups, Group::Bottom);
            if self.top.is_empty() || self.bottom.is_empty() {
                return Err(Error::MissingPlatenGroups {
                    needed_by: "uniaxial stress loading",
                });
            }
        }
        Ok(())
    }
}

pub(crate) fn members(groups: &[Group], g: Group) -> Vec<usize> {
    groups
        .iter()
        .enumerate()
        .filter(|(_, &h)| h == g)
        .map(|(i, _)| i)
        .collect()
}

fn mean_x<V: Vector>(x: &[V], idx: &[usize]) -> f64 {
    idx.iter().map(|&i| x[i].get(0)).sum::<f64>() / idx.len() as f64
}

/// Adds `f` to component `k` of `v`.
#[inline]
fn add_component<V: Vector>(v: &mut V, k: usize, f: f64) {
    v.set(k, v.get(k) + f);
}

impl<S: Space> Loading<S> for UniaxialStress {
    fn name(&self) -> &'static str {
        "uniaxial stress"
    }
    fn axial_stress(&self) -> Option<f64> {
        Some(self.stress)
    }
    fn apply(
        &mut self,
        ctx: &LoadContext<'_, S>,
        forces: &mut [S::Vector],
        motions: &mut GroupMotions<S>,
    ) -> Result<()> {
        self.rows(ctx.groups)?;
        let total = self.stress * ctx.cross_section();
        let x = ctx.positions;
        let ax = S::AXIS;
        match self.transmission {
            Transmission::Platens => {
                motions[Group::Top.index()] = GroupMotion::RigidAxial;
                motions[Group::Bottom.index()] = GroupMotion::RigidAxial;
                for (rows, sign) in [(&self.top, 1.0), (&self.bottom, -1.0)] {
                    let f = sign * total / rows.len() as f64;
                    for &i in rows.iter() {
                        add_component(&mut forces[i], ax, f);
                    }
                }
            }
            Transmission::RowForces if S::DIM != 2 => {
                return Err(Error::UnsupportedEffect {
                    effect: "row forces (torque balanced along one lateral axis)",
                    engine: "a 3D uniaxial stress",
                    hint: "use Transmission::Platens",
                });
            }
            Transmission::RowForces => {
                let xc = 0.5 * (mean_x(x, &self.top) + mean_x(x, &self.bottom));
                let (mut net, mut torque) = (0.0, 0.0);
                for (rows, sign) in [(&self.top, 1.0), (&self.bottom, -1.0)] {
                    let n = rows.len() as f64;
                    let xm = mean_x(x, rows);
                    let var = rows
                        .iter()
                        .map(|&i| (x[i].get(0) - xm).powi(2))
                        .sum::<f64>()
                        / n;
                    let beta = if var > 0.0 { (xc - xm) / var } else { 0.0 };
                    for &i in rows.iter() {
                        let w = 1.0 + beta * (x[i].get(0) - xm);
                        if w <= 0.0 {
                            return Err(Error::UnbalancedLoad {
                                what: "torque (row too narrow to balance)",
                                value: w,
                            });
                        }
                        let f = sign * total / n * w;
                        add_component(&mut forces[i], ax, f);
                        net += f;
                        torque += f * x[i].get(0);
                    }
                }
                let tol = 1e-9 * total.abs() * (1.0 + xc.abs());
                if net.abs() > tol {
                    return Err(Error::UnbalancedLoad {
                        what: "force",
                        value: net,
                    });
                }
                if torque.abs() > tol * (1.0 + ctx.width()) {
                    return Err(Error::UnbalancedLoad {
                        what: "torque",
                        value: torque,
                    });
                }
            }
        }
        Ok(())
    }
    fn moved_groups(&self) -> Vec<Group> {
        match self.transmission {
            Transmission::Platens => vec![Group::Top, Group::Bottom],
            Transmission::RowForces => Vec::new(),
        }
    }
}

/// A group moved rigidly with a constant velocity (m/s): the walls of a shear cell (the
/// top wall at `(V, 0)`, the bottom one at rest, in a domain periodic along x). Kinematic:
/// it adds no force; the walls' reactions are `StepInfo::reaction` (axial) and
/// `StepInfo::reaction_x` (x).
#[derive(Debug, Clone)]
pub struct GroupVelocity<S: Space = D2> {
    group: Group,
    velocity: S::Vector,
}

impl<S: Space> GroupVelocity<S> {
    /// `group` moves with `velocity` (m/s).
    ///
    /// Errors: a non-finite velocity.
    pub fn new<V: Point<Space = S>>(group: Group, velocity: V) -> Result<Self>
    where
        S: Space<Vector = V>,
    {
        Ok(Self {
            group,
            velocity: finite_vec("group velocity (m/s)", velocity)?,
        })
    }
}

impl<S: Space> Loading<S> for GroupVelocity<S> {
    fn name(&self) -> &'static str {
        "group velocity"
    }
    fn adds_forces(&self) -> bool {
        false
    }
    fn apply(
        &mut self,
        ctx: &LoadContext<'_, S>,
        _forces: &mut [S::Vector],
        motions: &mut GroupMotions<S>,
    ) -> Result<()> {
        if !ctx.groups.contains(&self.group) {
            return Err(Error::Empty {
                what: "group of a prescribed velocity",
            });
        }
        motions[self.group.index()] = GroupMotion::Prescribed(self.velocity);
        Ok(())
    }
    fn moved_groups(&self) -> Vec<Group> {
        vec![self.group]
    }
}

/// Constant true strain rate `epsdot` (1/s, positive in tension) imposed by the platens:
/// the top group moves up with `epsdot h / 2`, the bottom one down with `epsdot h / 2`,
/// `h` the current distance between their mass-weighted mean heights
/// ([`platen_height`](crate::measure::platen_height)).
#[derive(Debug, Clone)]
pub struct StrainRate {
    rate: f64,
}

impl StrainRate {
    /// Strain rate `rate` (1/s).
    pub fn new(rate: f64) -> Result<Self> {
        finite("strain rate", rate)?;
        Ok(Self { rate })
    }
}

impl<S: Space> Loading<S> for StrainRate {
    fn name(&self) -> &'static str {
        "strain rate"
    }
    fn adds_forces(&self) -> bool {
        false
    }
    fn apply(
        &mut self,
        ctx: &LoadContext<'_, S>,
        _forces: &mut [S::Vector],
        motions: &mut GroupMotions<S>,
    ) -> Result<()> {
        let (h, _) = crate::measure::platen_height::<S>(
            ctx.positions,
            ctx.velocities,
            ctx.masses,
            ctx.groups,
        )
        .ok_or(Error::MissingPlatenGroups {
            needed_by: "strain-rate loading",
        })?;
        motions[Group::Top.index()] = GroupMotion::PrescribedAxial(0.5 * self.rate * h);
        motions[Group::Bottom.index()] = GroupMotion::PrescribedAxial(-0.5 * self.rate * h);
        Ok(())
    }
    fn moved_groups(&self) -> Vec<Group> {
        vec![Group::Top, Group::Bottom]
    }
}

/// Uniform gravity `g` (m/s^2): force `m g` on every particle.
#[derive(Debug, Clone, Copy)]
pub struct Gravity<S: Space = D2> {
    g: S::Vector,
}

impl<S: Space> Gravity<S> {
    /// Gravity with acceleration `g` (m/s^2).
    pub fn new<V: Point<Space = S>>(g: V) -> Result<Self>
    where
        S: Space<Vector = V>,
    {
        Ok(Self {
            g: finite_vec("gravity (m/s^2)", g)?,
        })
    }
}

impl<S: Space> Loading<S> for Gravity<S> {
    fn name(&self) -> &'static str {
        "gravity"
    }
    fn apply(
        &mut self,
        ctx: &LoadContext<'_, S>,
        forces: &mut [S::Vector],
        _m: &mut GroupMotions<S>,
    ) -> Result<()> {
        for (f, &m) in forces.iter_mut().zip(ctx.masses) {
            *f += self.g * m;
        }
        Ok(())
    }
}

/// A constant force on every particle of one group (N per unit thickness each), e.g. the
/// peer benchmark's `5e-7` up on the top row and down on the bottom row. It does not
/// balance torque by itself: rows with different mean `x` get a couple.
#[derive(Debug, Clone)]
pub struct GroupForce<S: Space = D2> {
    group: Group,
    force: S::Vector,
    members: Option<Vec<usize>>,
}

impl<S: Space> GroupForce<S> {
    /// Force `force` on each particle of `group`.
    pub fn new<V: Point<Space = S>>(group: Group, force: V) -> Result<Self>
    where
        S: Space<Vector = V>,
    {
        Ok(Self {
            group,
            force: finite_vec("group force", force)?,
            members: None,
        })
    }
}

impl<S: Space> Loading<S> for GroupForce<S> {
    fn name(&self) -> &'static str {
        "group force"
    }
    fn apply(
        &mut self,
        ctx: &LoadContext<'_, S>,
        forces: &mut [S::Vector],
        _m: &mut GroupMotions<S>,
    ) -> Result<()> {
        let members = self
            .members
            .get_or_insert_with(|| members(ctx.groups, self.group));
        if members.is_empty() {
            return Err(Error::Empty {
                what: "group a group force acts on",
            });
        }
        for &i in members.iter() {
            forces[i] += self.force;
        }
        Ok(())
    }
}

/// serde (feature `serde`): each loading as its settings; deserialising runs its
/// constructor's checks. Groups by name (`"top"`, `"bottom"`, `"free"`).
#[cfg(feature = "serde")]
mod serde_impl {
    use super::*;
    use crate::error::serde_via;
    use serde::de::DeserializeOwned;
    use serde::{Deserialize, Serialize};

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct StressFields {
        stress: f64,
        transmission: Transmission,
    }
    serde_via!(UniaxialStress, via StressFields,
        |l| StressFields { stress: l.stress, transmission: l.transmission },
        |f| UniaxialStress::new(f.stress, f.transmission));

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct RateFields {
        rate: f64,
    }
    serde_via!(StrainRate, via RateFields, |l| RateFields { rate: l.rate }, |f| StrainRate::new(f.rate));

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct GravityFields<V> {
        g: V,
    }
    serde_via!(impl[S: Space] Gravity<S>, via GravityFields<S::Vector>,
        where [S::Vector: Serialize + DeserializeOwned],
        |l| GravityFields { g: l.g },
        |f| Gravity::new(f.g));

    /// A group by its name (`"free"`, `"bottom"`, `"top"`).
    fn group(name: &str) -> Result<Group> {
        Group::from_name(name).ok_or_else(|| Error::Argument {
            key: "group".into(),
            message: format!("unknown group `{name}`: one of \"free\", \"bottom\", \"top\""),
        })
    }

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct VelocityFields<V> {
        group: String,
        velocity: V,
    }
    serde_via!(impl[S: Space] GroupVelocity<S>, via VelocityFields<S::Vector>,
        where [S::Vector: Serialize + DeserializeOwned],
        |l| VelocityFields { group: l.group.name().to_string(), velocity: l.velocity },
        |f| GroupVelocity::new(group(&f.group)?, f.velocity));

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct ForceFields<V> {
        group: String,
        force: V,
    }
    serde_via!(impl[S: Space] GroupForce<S>, via ForceFields<S::Vector>,
        where [S::Vector: Serialize + DeserializeOwned],
        |l| ForceFields { group: l.group.name().to_string(), force: l.force },
        |f| GroupForce::new(group(&f.group)?, f.force));
}
