//! Periodic cells: bulk response with no free surface (docs/beyond.md).
//!
//! | item | where |
//! |---|---|
//! | cell, images (Lees-Edwards style), periodic packings | [`Cell`], [`PeriodicAssembly`], [`periodic_packing`](crate::scene::periodic_packing), [`periodic_sphere_packing`](crate::scene::periodic_sphere_packing), [`periodic_hex_lattice`](crate::scene::periodic_hex_lattice) |
//! | relaxed tensor (homogenisation: one factorisation, three solves) | [`homogenise`], [`Homogenised`], [`Moduli`] |
//! | imposed rate or stress, stepped by any integrator (explicit, backward Euler, inertia-free) | [`PeriodicSimulation`] (its builder is the one [`crate::SimulationBuilder`]), [`MacroControl`], [`PeriodicIntegrator`] |
//! | relaxed calibration | [`Calibrator`] |

pub(crate) mod calibrate;
mod calibrate_3d;
mod cell;
mod closure;
pub(crate) mod domain;
pub(crate) mod homogenise;
mod relaxed;
mod simulation;

pub use calibrate::{CalibrationReport, Calibrator, CellCalibration};
pub use calibrate_3d::SphereCalibrator;
pub use cell::{Cell, PeriodicAssembly};
pub use closure::{Macro, MacroControl};
pub use homogenise::{
    homogenise, homogenise_kinematic, homogenise_with, tensor_from_voigt, DampingSystem,
    Homogenised, Moduli, REGULARISATION,
};
pub use relaxed::Relaxed;
pub use simulation::{PeriodicIntegrator, PeriodicSimulation, PeriodicStep};
