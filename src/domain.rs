//! The region a scene's particles live in, declared on the builder
//! ([`crate::SimulationBuilder::domain`]).
//!
//! - [`Domain::Bounded`]: free surfaces, platens and walls through loadings (the paper's
//!   specimen; the default).
//! - [`Domain::PeriodicX`]: periodic along x with a fixed period, bounded along y: a
//!   laterally confined column between platens (oedometric: no free surface, no lateral
//!   strain), or a shear layer. Positions are kept in `[0, W)`; a contact carries an image
//!   count `k` along x (its branch is `x_j + (k W, 0) - x_i`), which only such a domain
//!   stores and pays for.
//!
//! The fully periodic, deforming cell (`dh/dt = L h`, macroscopic control) is
//! [`crate::periodic::PeriodicSimulation`]; every integrator steps both.

use crate::error::{positive, Result};

/// The region a scene's particles live in.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Domain {
    /// Bounded along both axes (free surfaces, platens and walls through loadings).
    #[default]
    Bounded,
    /// Periodic along x with period `width` (m), bounded along y.
    PeriodicX {
        /// The period (m).
        width: f64,
    },
}

impl Domain {
    /// Periodic along x with period `width` (m), bounded along y.
    ///
    /// Errors: a period that is not finite and positive.
    pub fn periodic_x(width: f64) -> Result<Self> {
        Ok(Domain::PeriodicX {
            width: positive("period along x", width)?,
        })
    }
    /// The period along x, if the domain is periodic along x.
    pub fn period_x(&self) -> Option<f64> {
        match *self {
            Domain::Bounded => None,
            Domain::PeriodicX { width } => Some(width),
        }
    }
}
