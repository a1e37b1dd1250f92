//! The region a scene's particles live in, declared on the builder
//! ([`crate::SimulationBuilder::domain`]).
//!
//! - [`Domain::Bounded`]: free surfaces, platens and walls through loadings (the paper's
//!   specimen; the default).
//! - [`Domain::PeriodicX`]: periodic along x with a fixed period, bounded along the other
//!   axes: a laterally confined column between platens (oedometric: no free surface, no
//!   lateral strain), or a shear layer. Positions are kept in `[0, W)`; a contact carries
//!   an image count `k` along x (its branch is `x_j + (k W, 0) - x_i`), which only such a
//!   domain stores and pays for.
//! - [`Domain::PeriodicXY`] (spheres): periodic along x and y, bounded along z: the
//!   laterally confined column of real snow (model.md section 6), with an image shift per
//!   lateral axis (branch `x_j + (k_x W_x, k_y W_y, 0) - x_i`).
//! - [`Domain::Periodic`]: a periodic cell along every axis, deforming as `dh/dt = L h`
//!   under a macroscopic control ([`crate::periodic::MacroControl`]: per Voigt component a
//!   rate or a stress; [`crate::SimulationBuilder::control`]), with Lees-Edwards images in
//!   simple shear. The velocities are the fluctuations `u` (the velocity is `L x + u`), a
//!   contact's branch is `h (s_j + k - s_i)` with an image shift `k` per axis, and every
//!   integrator closes the macroscopic equations as part of its solve
//!   ([`crate::integrate::CellClosure`]). [`crate::Simulation::periodic`] builds one from
//!   a [`crate::periodic::PeriodicAssembly`].

use crate::contact::Periods;
use crate::error::{positive, Error, Result};
use crate::periodic::Cell;
use crate::space::{Space, D2, D3};

/// The region a scene's particles live in.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Domain<S: Space = D2> {
    /// Bounded along every axis (free surfaces, platens and walls through loadings).
    #[default]
    Bounded,
    /// Periodic along x with period `width` (m), bounded along the other axes.
    PeriodicX {
        /// The period (m).
        width: f64,
    },
    /// Periodic along x and y with periods `width_x` and `width_y` (m), bounded along z
    /// (spheres only: [`Domain::periodic_xy`]).
    PeriodicXY {
        /// The period along x (m).
        width_x: f64,
        /// The period along y (m).
        width_y: f64,
    },
    /// A periodic, deforming cell (its matrix at the start).
    Periodic(Cell<S>),
}

impl Domain<D3> {
    /// Periodic along x and y with periods `width_x` and `width_y` (m), bounded along z:
    /// a laterally confined column between platens along z.
    ///
    /// Errors: a period that is not finite and positive.
    pub fn periodic_xy(width_x: f64, width_y: f64) -> Result<Self> {
        Ok(Domain::PeriodicXY {
            width_x: positive("period along x", width_x)?,
            width_y: positive("period along y", width_y)?,
        })
    }
}

impl Domain<D2> {
    /// Periodic along x with period `width` (m), bounded along y: the disk domain
    /// ([`Domain::periodic_along_x`] in any dimension).
    ///
    /// Errors: a period that is not finite and positive.
    pub fn periodic_x(width: f64) -> Result<Self> {
        Self::periodic_along_x(width)
    }
}

impl<S: Space> Domain<S> {
    /// Periodic along x with period `width` (m), bounded along the other axes.
    ///
    /// Errors: a period that is not finite and positive.
    pub fn periodic_along_x(width: f64) -> Result<Self> {
        Ok(Domain::PeriodicX {
            width: positive("period along x", width)?,
        })
    }
    /// A periodic cell ([`Domain::Periodic`]).
    pub fn periodic(cell: Cell<S>) -> Self {
        Domain::Periodic(cell)
    }
    /// The period along x (m), if the domain is periodic along x ([`Domain::PeriodicX`]
    /// or [`Domain::PeriodicXY`]; a periodic cell's periods are its cell's).
    pub fn period_x(&self) -> Option<f64> {
        self.periods()[0]
    }
    /// The period (m) along each axis that is periodic with a fixed period, `None` along
    /// a bounded axis (and along every axis of a periodic cell, whose periods are its
    /// cell's): as [`crate::contact::AssemblyState::periods`].
    pub fn periods(&self) -> [Option<f64>; 3] {
        match *self {
            Domain::PeriodicX { width } => [Some(width), None, None],
            Domain::PeriodicXY { width_x, width_y } => [Some(width_x), Some(width_y), None],
            _ => [None; 3],
        }
    }
    /// The fixed periods of a domain periodic along x (or x and y), validated: `None`
    /// for a bounded domain or a periodic cell.
    ///
    /// Errors: a period that is not finite and positive (a variant written out by hand),
    /// [`Error::UnsupportedEffect`] for periodicity along y in 2D (y is the loading axis).
    pub(crate) fn lateral_periods(&self) -> Result<Option<Periods>> {
        let [x, y, _] = self.periods();
        if y.is_some() && S::DIM < 3 {
            return Err(Error::UnsupportedEffect {
                effect: "periodicity along y",
                engine: "a disk domain (y is its loading axis)",
                hint: "use Domain::PeriodicX, or Domain::PeriodicXY with spheres",
            });
        }
        for (what, w) in [("period along x", x), ("period along y", y)] {
            if let Some(w) = w {
                positive(what, w)?;
            }
        }
        Ok(Periods::of(self.periods()))
    }
    /// The cell at the start, if the domain is a periodic cell.
    pub fn cell(&self) -> Option<Cell<S>> {
        match *self {
            Domain::Periodic(c) => Some(c),
            _ => None,
        }
    }
}

/// serde (feature `serde`): `"bounded"`, `{ periodic_x = { width } }`,
/// `{ periodic_xy = { width_x, width_y } }` (spheres) or `{ periodic = { h } }`;
/// deserialising checks the periods (finite and positive) and the cell.
#[cfg(feature = "serde")]
mod serde_impl {
    use super::*;
    use crate::error::serde_via;
    use serde::de::DeserializeOwned;
    use serde::{Deserialize, Serialize};

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields, rename_all = "snake_case")]
    enum DomainFields<C> {
        Bounded,
        PeriodicX { width: f64 },
        PeriodicXy { width_x: f64, width_y: f64 },
        Periodic(C),
    }
    fn fields<S: Space>(d: &Domain<S>) -> DomainFields<Cell<S>> {
        match *d {
            Domain::Bounded => DomainFields::Bounded,
            Domain::PeriodicX { width } => DomainFields::PeriodicX { width },
            Domain::PeriodicXY { width_x, width_y } => {
                DomainFields::PeriodicXy { width_x, width_y }
            }
            Domain::Periodic(c) => DomainFields::Periodic(c),
        }
    }
    fn build<S: Space>(f: DomainFields<Cell<S>>) -> Result<Domain<S>> {
        match f {
            DomainFields::Bounded => Ok(Domain::Bounded),
            DomainFields::PeriodicX { width } => Domain::periodic_along_x(width),
            DomainFields::PeriodicXy { width_x, width_y } => {
                if S::DIM != 3 {
                    return Err(Error::UnsupportedEffect {
                        effect: "periodicity along y",
                        engine: "disks (y is their loading axis)",
                        hint: "use periodic_x, or spheres",
                    });
                }
                Ok(Domain::PeriodicXY {
                    width_x: positive("period along x", width_x)?,
                    width_y: positive("period along y", width_y)?,
                })
            }
            DomainFields::Periodic(c) => Ok(Domain::Periodic(c)),
        }
    }
    serde_via!(impl[S: Space] Domain<S>, via DomainFields<Cell<S>>,
        where [Cell<S>: Serialize + DeserializeOwned],
        |l| fields(l), |f| build::<S>(f));
}
