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
//! - [`Domain::Periodic`]: a periodic cell along every axis, deforming as `dh/dt = L h`
//!   under a macroscopic control ([`crate::periodic::MacroControl`]: per Voigt component a
//!   rate or a stress; [`crate::SimulationBuilder::control`]), with Lees-Edwards images in
//!   simple shear. The velocities are the fluctuations `u` (the velocity is `L x + u`), a
//!   contact's branch is `h (s_j + k - s_i)` with an image shift `k` per axis, and every
//!   integrator closes the macroscopic equations as part of its solve
//!   ([`crate::integrate::CellClosure`]). [`crate::Simulation::periodic`] builds one from
//!   a [`crate::periodic::PeriodicAssembly`].

use crate::error::{positive, Result};
use crate::periodic::Cell;
use crate::space::{Space, D2};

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
    /// A periodic, deforming cell (its matrix at the start).
    Periodic(Cell<S>),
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
    /// The period along x, if the domain is periodic along x only.
    pub fn period_x(&self) -> Option<f64> {
        match *self {
            Domain::PeriodicX { width } => Some(width),
            _ => None,
        }
    }
    /// The cell at the start, if the domain is a periodic cell.
    pub fn cell(&self) -> Option<Cell<S>> {
        match *self {
            Domain::Periodic(c) => Some(c),
            _ => None,
        }
    }
}
