//! # viscodem
//!
//! Discrete element method for *viscous particle assemblies*: snow as disks joined by
//! normal dashpots (paper eq. 1), whose macroscopic viscosity tensor `eta_ijkl` (eq. 4)
//! drifts as the packing deforms, and the per-contact correction
//! `eta_hat = 16 a^2 rho eta / (5 r^2 psi gamma)` (eqs. 6, 9) that makes the assembly an
//! isotropic viscous body with Poisson ratio 1/4 whatever its deformation (eq. 7).
//!
//! Where each equation lives:
//!
//! | equation | item |
//! |---|---|
//! | eq. 4, analytic | [`fabric::eq4_analytic`] |
//! | eq. 4, discrete (Love-Weber) | [`fabric::love_weber`] |
//! | eq. 6, eq. 9 | [`fabric::dashpot_eq6`], [`fabric::dashpot_eq9`] |
//! | eq. 7, eq. 8 | [`Tensor4::eq7`], [`Tensor4::eq8`] |
//! | uniaxial response, `16/15 eta` | [`Tensor4::uniaxial`] |
//! | `psi(theta)` | [`fabric::FourierPsi`] |
//!
//! ## Quick start
//!
//! ```
//! use viscodem::fabric::{eq4_analytic, DashpotRule, FourierPsi, PackingState, PsiPolicy};
//! use viscodem::{Tensor4, D2};
//!
//! // An anisotropic packing: more contacts along x than along y.
//! let psi = FourierPsi::new(5.4, vec![0.3, 0.1], vec![0.0, 0.0])?;
//! let state = PackingState { gamma: 0.9, a: 0.5, rho: 1.0, r: 0.98 };
//! let eta = 1.0;
//! let corrected = eq4_analytic::<D2, _>(&psi, PsiPolicy::Error, &state, DashpotRule::Eq9 { eta })?;
//! let eq8 = Tensor4::<D2>::eq8(eta, 0.25)?;
//! assert!(corrected.relative_difference(&eq8) < 1e-12);
//! let u = corrected.uniaxial(1)?;
//! assert!((u.viscosity - 16.0 / 15.0).abs() < 1e-12);
//! # Ok::<(), viscodem::Error>(())
//! ```
//!
//! ## A simulation
//!
//! The engine is a [`Simulation`] over a particle storage, with a contact law, an
//! integrator and loadings. The paper's uniaxial test on a small disordered specimen, in the
//! creeping (inertia-free) limit:
//!
//! ```
//! use viscodem::contact::Corrected;
//! use viscodem::integrate::{InertiaFree, StepControl};
//! use viscodem::loading::{Transmission, UniaxialStress};
//! use viscodem::scene::{disordered_packing, PackingParams};
//! use viscodem::Simulation;
//!
//! let spec = disordered_packing(&PackingParams { n: 200, sweeps: 100, ..PackingParams::default() })?;
//! let mut sim = Simulation::builder(spec.particles.clone())
//!     .contacts(spec.bonds.clone())
//!     .law(Corrected::new(1.0)?)                                   // eq. 9, eta = 1
//!     .integrator(InertiaFree::new(StepControl::Strain(1e-3))?)    // C V = F
//!     .loading(UniaxialStress::new(1e-4, Transmission::Platens)?) // tension
//!     .build()?;
//! while sim.strain() < 0.05 {
//!     sim.step()?;
//! }
//! let o = sim.observe()?;                 // eq. 10 and the Love-Weber tensor
//! assert!(o.eta_meas > 0.5 && o.eta_meas < o.eta_affine);
//! assert!((o.eta_affine / (16.0 / 15.0) - 1.0).abs() < 0.05);
//! # Ok::<(), viscodem::Error>(())
//! ```
//!
//! See `docs/` for the theory, the architecture, the measured paper experiment, accuracy
//! against cost, and performance.
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod checkpoint;
pub mod contact;
pub mod counters;
pub mod damping;
pub mod domain;
pub mod error;
pub mod experiment;
pub mod fabric;
pub mod grid;
pub mod import;
pub mod integrate;
pub mod loading;
pub mod measure;
pub mod memory;
pub mod output;
pub mod particles;
pub mod periodic;
pub mod prelude;
pub mod registry;
pub mod scene;
#[cfg(feature = "scene")]
pub mod scenefile;
pub mod simulation;
pub mod snow;
pub mod space;
pub mod tensor;

pub use domain::Domain;
pub use error::{Error, Result};
pub use particles::{Group, ParticleStorage, Particles};
pub use simulation::{Simulation, SimulationBuilder};
pub use space::{Matrix, Point, Space, Vector, D2, D3};
pub use tensor::{Tensor4, UniaxialResponse};

/// The README's code example, compiled and run as a doctest.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
