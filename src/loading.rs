//! Loadings: external forces and platen motions a scene declares.
//!
//! A [`Loading`] adds forces to the particles and may constrain a group's vertical motion
//! ([`GroupMotion`]). Implemented: [`UniaxialStress`] (constant stress through rigid
//! platens or as row forces), [`StrainRate`] (constant true strain rate of the platens)
//! and [`Gravity`].

use crate::error::{finite, finite_vec, Error, Result};
use crate::particles::Group;
use glam::DVec2;

/// How the particles of a group move vertically.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum GroupMotion {
    /// Each particle on its own.
    #[default]
    Free,
    /// All members share one vertical velocity (a rigid frictionless platen); each member
    /// stays free horizontally. The group moves under the sum of the vertical forces on
    /// its members.
    RigidY,
    /// All members move vertically with this velocity (m/s); free horizontally.
    PrescribedY(f64),
    /// All members move with this velocity (m/s) in both directions: a rigid wall (a
    /// shear cell's, [`GroupVelocity`]).
    Prescribed(DVec2),
}

impl GroupMotion {
    /// The prescribed vertical velocity, if any.
    pub fn prescribed_y(&self) -> Option<f64> {
        match *self {
            GroupMotion::PrescribedY(v) => Some(v),
            GroupMotion::Prescribed(v) => Some(v.y),
            _ => None,
        }
    }
    /// The prescribed horizontal velocity, if any.
    pub fn prescribed_x(&self) -> Option<f64> {
        match *self {
            GroupMotion::Prescribed(v) => Some(v.x),
            _ => None,
        }
    }
}

/// Motion of each group, indexed by [`Group::index`].
pub type GroupMotions = [GroupMotion; 3];

/// What a loading sees of the assembly.
#[derive(Debug, Clone, Copy)]
pub struct LoadContext<'a> {
    /// Positions (m).
    pub positions: &'a [DVec2],
    /// Velocities (m/s).
    pub velocities: &'a [DVec2],
    /// Radii (m).
    pub radii: &'a [f64],
    /// Masses (kg per unit thickness).
    pub masses: &'a [f64],
    /// Groups.
    pub groups: &'a [Group],
    /// Time (s).
    pub time: f64,
    /// The period along x (m) of a domain periodic along x, `None` when bounded.
    pub period_x: Option<f64>,
}

impl LoadContext<'_> {
    /// Width of the specimen (m): its envelope's `max(x + a) - min(x - a)`, or the period of
    /// a domain periodic along x.
    pub fn width(&self) -> f64 {
        match self.period_x {
            Some(w) => w,
            None => crate::measure::Extent::of(self.positions, self.radii).width(),
        }
    }
}

/// An external loading.
pub trait Loading: Send {
    /// Short name.
    fn name(&self) -> &'static str;
    /// Adds this loading's forces (N per unit thickness) to `forces` and sets the group
    /// motions it imposes.
    fn apply(
        &mut self,
        ctx: &LoadContext<'_>,
        forces: &mut [DVec2],
        motions: &mut GroupMotions,
    ) -> Result<()>;
    /// Whether [`Loading::apply`] adds forces (false for purely kinematic loadings, so
    /// the simulation can skip the force buffer).
    fn adds_forces(&self) -> bool {
        true
    }
    /// The axial stress `sigma_yy` it applies (Pa·m in 2D per unit thickness: force per
    /// length; positive in tension), if it prescribes one.
    fn axial_stress(&self) -> Option<f64> {
        None
    }
}

/// How a uniaxial stress is transmitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transmission {
    /// Rigid frictionless platens: the top and bottom groups each move with one vertical
    /// velocity, free horizontally; the load acts on the platen as a whole.
    Platens,
    /// Forces on the tagged particles themselves, `F / n` each, corrected linearly in `x`
    /// so that both rows' force centroids lie at the same `x` (zero net torque; equal
    /// forces when the rows' mean `x` coincide). Errors if the correction would reverse a
    /// force.
    RowForces,
}

/// Constant uniaxial stress `s` (positive: tension) on the top and bottom groups:
/// a total force `s * width` up on the top group and down on the bottom one, the width
/// being the current envelope width (true stress).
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

fn mean_x(x: &[DVec2], idx: &[usize]) -> f64 {
    idx.iter().map(|&i| x[i].x).sum::<f64>() / idx.len() as f64
}

impl Loading for UniaxialStress {
    fn name(&self) -> &'static str {
        "uniaxial stress"
    }
    fn axial_stress(&self) -> Option<f64> {
        Some(self.stress)
    }
    fn apply(
        &mut self,
        ctx: &LoadContext<'_>,
        forces: &mut [DVec2],
        motions: &mut GroupMotions,
    ) -> Result<()> {
        self.rows(ctx.groups)?;
        let total = self.stress * ctx.width();
        let x = ctx.positions;
        match self.transmission {
            Transmission::Platens => {
                motions[Group::Top.index()] = GroupMotion::RigidY;
                motions[Group::Bottom.index()] = GroupMotion::RigidY;
                for (rows, sign) in [(&self.top, 1.0), (&self.bottom, -1.0)] {
                    let f = sign * total / rows.len() as f64;
                    for &i in rows.iter() {
                        forces[i].y += f;
                    }
                }
            }
            Transmission::RowForces => {
                let xc = 0.5 * (mean_x(x, &self.top) + mean_x(x, &self.bottom));
                let (mut net, mut torque) = (0.0, 0.0);
                for (rows, sign) in [(&self.top, 1.0), (&self.bottom, -1.0)] {
                    let n = rows.len() as f64;
                    let xm = mean_x(x, rows);
                    let var = rows.iter().map(|&i| (x[i].x - xm).powi(2)).sum::<f64>() / n;
                    let beta = if var > 0.0 { (xc - xm) / var } else { 0.0 };
                    for &i in rows.iter() {
                        let w = 1.0 + beta * (x[i].x - xm);
                        if w <= 0.0 {
                            return Err(Error::UnbalancedLoad {
                                what: "torque (row too narrow to balance)",
                                value: w,
                            });
                        }
                        let f = sign * total / n * w;
                        forces[i].y += f;
                        net += f;
                        torque += f * x[i].x;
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
}

/// A group moved rigidly with a constant velocity (m/s): the walls of a shear cell (the
/// top wall at `(V, 0)`, the bottom one at rest, in a domain periodic along x). Kinematic:
/// it adds no force; the walls' reactions are `StepInfo::reaction` (y) and
/// `StepInfo::reaction_x` (x).
#[derive(Debug, Clone)]
pub struct GroupVelocity {
    group: Group,
    velocity: DVec2,
}

impl GroupVelocity {
    /// `group` moves with `velocity` (m/s).
    ///
    /// Errors: a non-finite velocity.
    pub fn new(group: Group, velocity: DVec2) -> Result<Self> {
        Ok(Self {
            group,
            velocity: finite_vec("group velocity (m/s)", velocity)?,
        })
    }
}

impl Loading for GroupVelocity {
    fn name(&self) -> &'static str {
        "group velocity"
    }
    fn adds_forces(&self) -> bool {
        false
    }
    fn apply(
        &mut self,
        ctx: &LoadContext<'_>,
        _forces: &mut [DVec2],
        motions: &mut GroupMotions,
    ) -> Result<()> {
        if !ctx.groups.contains(&self.group) {
            return Err(Error::Empty {
                what: "group of a prescribed velocity",
            });
        }
        motions[self.group.index()] = GroupMotion::Prescribed(self.velocity);
        Ok(())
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

impl Loading for StrainRate {
    fn name(&self) -> &'static str {
        "strain rate"
    }
    fn adds_forces(&self) -> bool {
        false
    }
    fn apply(
        &mut self,
        ctx: &LoadContext<'_>,
        _forces: &mut [DVec2],
        motions: &mut GroupMotions,
    ) -> Result<()> {
        let (h, _) =
            crate::measure::platen_height(ctx.positions, ctx.velocities, ctx.masses, ctx.groups)
                .ok_or(Error::MissingPlatenGroups {
                    needed_by: "strain-rate loading",
                })?;
        motions[Group::Top.index()] = GroupMotion::PrescribedY(0.5 * self.rate * h);
        motions[Group::Bottom.index()] = GroupMotion::PrescribedY(-0.5 * self.rate * h);
        Ok(())
    }
}

/// Uniform gravity `g` (m/s^2): force `m g` on every particle.
#[derive(Debug, Clone, Copy)]
pub struct Gravity {
    g: DVec2,
}

impl Gravity {
    /// Gravity with acceleration `g` (m/s^2).
    pub fn new(g: DVec2) -> Result<Self> {
        Ok(Self {
            g: finite_vec("gravity (m/s^2)", g)?,
        })
    }
}

impl Loading for Gravity {
    fn name(&self) -> &'static str {
        "gravity"
    }
    fn apply(
        &mut self,
        ctx: &LoadContext<'_>,
        forces: &mut [DVec2],
        _m: &mut GroupMotions,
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
pub struct GroupForce {
    group: Group,
    force: DVec2,
    members: Option<Vec<usize>>,
}

impl GroupForce {
    /// Force `force` on each particle of `group`.
    pub fn new(group: Group, force: DVec2) -> Result<Self> {
        Ok(Self {
            group,
            force: finite_vec("group force", force)?,
            members: None,
        })
    }
}

impl Loading for GroupForce {
    fn name(&self) -> &'static str {
        "group force"
    }
    fn apply(
        &mut self,
        ctx: &LoadContext<'_>,
        forces: &mut [DVec2],
        _m: &mut GroupMotions,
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
