//! The everyday names, for `use viscodem::prelude::*;`: the simulation and its builder,
//! particle storage, the dimensions, the paper's laws, the integrators, the loadings, the
//! specimen generators, the registry's arguments, and the error type.
//!
//! ```
//! use viscodem::prelude::*;
//!
//! let spec = paper_specimen()?;
//! let mut sim = Simulation::builder(spec.particles.clone())
//!     .contacts(spec.bonds.clone())
//!     .law(Corrected::new(1.0)?)
//!     .integrator(InertiaFree::new(StepControl::Strain(1e-3))?)
//!     .loading(UniaxialStress::new(1e-4, Transmission::Platens)?)
//!     .build()?;
//! sim.step()?;
//! assert!(sim.strain() > 0.0);
//! # Ok::<(), viscodem::Error>(())
//! ```

pub use crate::contact::{ContactLaw, ContactList, ContactRule, Corrected, Exact, Raw};
pub use crate::domain::Domain;
pub use crate::error::{Error, Result};
pub use crate::integrate::{BackwardEuler, Explicit, InertiaFree, Integrator, StepControl};
pub use crate::loading::{
    Gravity, GroupForce, GroupVelocity, Loading, StrainRate, Transmission, UniaxialStress,
};
pub use crate::particles::{Group, ParticleStorage, Particles};
pub use crate::registry::{Args, Value};
pub use crate::scene::{
    disordered_packing, paper_specimen, sphere_packing, PackingParams, Specimen,
};
pub use crate::simulation::{Simulation, SimulationBuilder};
pub use crate::space::{Space, Vector, D2, D3};
pub use crate::tensor::Tensor4;
