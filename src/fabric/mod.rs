//! Fabric: the contact density `psi` and the viscosity tensor `eta_ijkl` it implies.
//!
//! | paper | item |
//! |---|---|
//! | sec. 2, `psi(theta)` | [`FourierPsi`], [`ContactDensity`], [`PsiPolicy`] |
//! | model.md sec. 6, `psi(n)` of spheres | [`SphericalPsi`] (degrees 0, 2, 4), [`sphere_rule`] |
//! | eq. 4 (analytic) | [`eq4_analytic`] |
//! | eq. 4 (discrete, Love-Weber) | [`love_weber`] |
//! | eq. 6 | [`dashpot_eq6`] |
//! | eq. 9 | [`dashpot_eq9`] |
//! | eq. 7 exactly, per packing | [`solve_isotropic_weights`] |

pub(crate) mod exact;
mod psi;
mod sphere;
mod viscosity;

pub use exact::{
    harmonics, harmonics_3d, solve_isotropic_weights, solve_isotropic_weights_3d_into,
    solve_isotropic_weights_into, HarmonicWeights, WeightPolicy, WeightReport, MAX_ACTIVE_SET,
};
pub use psi::{ContactDensity, DensityEstimate, FourierPsi, IsotropicSphere, PsiPolicy};
pub use sphere::{bond_order, real_harmonics, sphere_rule, SphericalPsi};
pub use viscosity::{
    dashpot_eq6, dashpot_eq9, dashpot_eq9_mass, eq4_analytic, love_weber, love_weber_iter,
    love_weber_tangential_iter, ContactSample, DashpotRule, PackingState,
};
