//! The viscosity tensor `eta_ijkl` of eq. 4, two ways, and the dashpot rules of
//! eqs. 6 and 9.
//!
//! - [`eq4_analytic`]: `eta_ijkl = gamma/(2m) integral n_i n_j n_k n_l r^2 psi eta_hat dOmega`
//!   (eq. 4 with `2 pi a^2 rho = 2m` in 2D; model.md section 6 for any dimension).
//! - [`love_weber`]: `eta_ijkl = (1/A) sum_c eta_hat r^2 n_i n_j n_k n_l`, the Love-Weber
//!   stress `sigma_ij = (1/A) sum f_i r_j` of an affine velocity field (model.md section 3).
//! - [`dashpot_eq6`], [`dashpot_eq9`]: the corrected per-contact coefficient.

use crate::error::{positive, Error, Result};
use crate::fabric::psi::{ContactDensity, PsiPolicy};
use crate::space::Space;
use crate::tensor::Tensor4;

/// Mean state of a packing that eq. 4 needs besides `psi`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PackingState {
    /// Macroscopic density `gamma` (kg/m^2 in 2D: particle mass per unit area).
    pub gamma: f64,
    /// Particle radius `a` (m).
    pub a: f64,
    /// Material density `rho` (kg/m^3; per unit thickness in 2D).
    pub rho: f64,
    /// Contact length `r` (m), `~ 2a`.
    pub r: f64,
}

impl PackingState {
    /// Checks every field is finite and positive.
    pub fn validate(&self) -> Result<()> {
        positive("macroscopic density gamma", self.gamma)?;
        positive("particle radius a", self.a)?;
        positive("material density rho", self.rho)?;
        positive("contact length r", self.r)?;
        Ok(())
    }

    /// Particle mass `m = rho * measure(a)` (`pi a^2 rho` in 2D).
    pub fn particle_mass<S: Space>(&self) -> f64 {
        self.rho * S::particle_measure(self.a)
    }
}

/// How each contact's dashpot coefficient `eta_hat` is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DashpotRule {
    /// The uncorrected model: the same `eta_hat` (N s/m per unit thickness) on every contact.
    Raw {
        /// Dashpot coefficient.
        eta_hat: f64,
    },
    /// Eq. 6 with the constant `C`: `eta_hat = 2 m C / (r^2 psi gamma)`.
    Eq6 {
        /// The constant `C` of eq. 6.
        c: f64,
    },
    /// Eq. 9: eq. 6 with `C` chosen so that the body has viscosity `eta` (Pa s) and
    /// Poisson ratio 1/4 (`C = 8 eta / (5 pi)` in 2D).
    Eq9 {
        /// Target viscosity `eta` (Pa s).
        eta: f64,
    },
}

/// Eq. 6: `eta_hat = 2 m C / (r^2 psi gamma)`, `m = rho * measure(a)`
/// (`2 pi a^2 rho C / (r^2 psi gamma)` in 2D). `psi` in contacts per unit solid angle at
/// the contact's direction, `r` the contact's length, `gamma` the macroscopic density.
///
/// Errors: any argument not finite and positive.
pub fn dashpot_eq6<S: Space>(
    a: f64,
    rho: f64,
    c: f64,
    r: f64,
    psi: f64,
    gamma: f64,
) -> Result<f64> {
    positive("particle radius a", a)?;
    positive("material density rho", rho)?;
    positive("eq. 6 constant C", c)?;
    positive("contact length r", r)?;
    positive("contact density psi at the contact", psi)?;
    positive("macroscopic density gamma", gamma)?;
    Ok(2.0 * rho * S::particle_measure(a) * c / (r * r * psi * gamma))
}

/// Eq. 9: eq. 6 with `C = S::C_PER_ETA * eta`; in 2D
/// `eta_hat = 16 a^2 rho eta / (5 r^2 psi gamma)`, in 3D `4 a^3 rho eta / (r^2 psi gamma)`.
///
/// Errors: any argument not finite and positive.
pub fn dashpot_eq9<S: Space>(
    a: f64,
    rho: f64,
    eta: f64,
    r: f64,
    psi: f64,
    gamma: f64,
) -> Result<f64> {
    let c = S::C_PER_ETA * positive("target viscosity eta", eta)?;
    dashpot_eq6::<S>(a, rho, c, r, psi, gamma)
}

/// Eq. 9 written with the particle mass `m` (kg per unit thickness in 2D) in place of
/// `pi a^2 rho`: `eta_hat = 2 m C / (r^2 psi gamma)`, `C = S::C_PER_ETA * eta`. This is the
/// form the engine uses, with `m` the mean particle mass.
///
/// Errors: any argument not finite and positive.
pub fn dashpot_eq9_mass<S: Space>(m: f64, eta: f64, r: f64, psi: f64, gamma: f64) -> Result<f64> {
    positive("particle mass m", m)?;
    positive("target viscosity eta", eta)?;
    positive("contact length r", r)?;
    positive("contact density psi at the contact", psi)?;
    positive("macroscopic density gamma", gamma)?;
    Ok(2.0 * m * S::C_PER_ETA * eta / (r * r * psi * gamma))
}

impl DashpotRule {
    /// The coefficient for one contact of length `r` where the density is `psi`.
    pub fn eta_hat<S: Space>(&self, state: &PackingState, psi: f64) -> Result<f64> {
        match *self {
            DashpotRule::Raw { eta_hat } => positive("dashpot coefficient eta_hat", eta_hat),
            DashpotRule::Eq6 { c } => {
                dashpot_eq6::<S>(state.a, state.rho, c, state.r, psi, state.gamma)
            }
            DashpotRule::Eq9 { eta } => {
                dashpot_eq9::<S>(state.a, state.rho, eta, state.r, psi, state.gamma)
            }
        }
    }
}

/// Eq. 4 evaluated analytically: `gamma/(2m) sum_q w_q n^4 r^2 psi(n_q) eta_hat(n_q)` over
/// the density's quadrature ([`ContactDensity::quadrature`]), which is exact for the
/// raw and corrected rules whenever `psi` is positive at the nodes (see
/// [`FourierPsi::exact_nodes`](crate::fabric::FourierPsi::exact_nodes)).
///
/// `psi` is evaluated under `policy` both as the density in the integral and in the
/// correction, so with a floor the corrected tensor is still eq. 7 (the floored density
/// is the one the assembly is taken to have); with the raw rule a floor that is active
/// makes the integrand non-polynomial and the quadrature approximate.
///
/// With [`DashpotRule::Eq6`] the result is eq. 7 with that `C`; with
/// [`DashpotRule::Eq9`] it is eq. 8 with `nu = 1/4`, both to round-off.
pub fn eq4_analytic<S: Space, P: ContactDensity<S>>(
    psi: &P,
    policy: PsiPolicy,
    state: &PackingState,
    rule: DashpotRule,
) -> Result<Tensor4<S>> {
    state.validate()?;
    policy.validate()?;
    if policy == PsiPolicy::Error {
        // The integral sees psi everywhere, not only at the nodes.
        if let Some((n, value)) = psi.minimum_density() {
            if value.is_nan() || value <= 0.0 {
                return Err(Error::PsiNotPositive {
                    theta: S::component(n, 1).atan2(S::component(n, 0)),
                    value,
                });
            }
        }
    }
    let m = state.particle_mass::<S>();
    let mut t = Tensor4::zero();
    for (n, w) in psi.quadrature() {
        let p = psi.density_checked(n, policy)?;
        let eta_hat = rule.eta_hat::<S>(state, p)?;
        t.add_n4(n, w * state.r * state.r * p * eta_hat);
    }
    Ok(t.scaled(state.gamma / (2.0 * m)))
}

/// One contact for the discrete (Love-Weber) tensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSample<S: Space> {
    /// Direction of the line of centres (any non-zero length; normalised here).
    pub normal: S::Vector,
    /// Contact length `r = |x_beta - x_alpha|` (m).
    pub length: f64,
    /// Dashpot coefficient `eta_hat` of the contact.
    pub eta_hat: f64,
}

/// Discrete eq. 4 (Love-Weber): `eta_ijkl = (1/A) sum_c eta_hat r^2 n_i n_j n_k n_l`,
/// the tensor of the stress `sigma_ij = (1/A) sum_c f_i r_j` that an affine velocity field
/// `V = L x` produces, `f = eta_hat ((L r) . n) n`. `area` is the assembly's area (2D) or
/// volume (3D).
///
/// Errors: non-positive or non-finite area, length or `eta_hat`; a zero direction.
pub fn love_weber<S: Space>(contacts: &[ContactSample<S>], area: f64) -> Result<Tensor4<S>> {
    love_weber_iter(contacts.iter().copied(), area)
}

/// [`love_weber`] over any sequence of contacts (no intermediate storage).
pub fn love_weber_iter<S: Space>(
    contacts: impl IntoIterator<Item = ContactSample<S>>,
    area: f64,
) -> Result<Tensor4<S>> {
    love_weber_sum(contacts, area, |t, n, w| t.add_n4(n, w))
}

/// The validated Love-Weber sum: `add(t, n, eta_hat r^2)` for every contact (unit `n`),
/// then `t / area`.
fn love_weber_sum<S: Space>(
    contacts: impl IntoIterator<Item = ContactSample<S>>,
    area: f64,
    mut add: impl FnMut(&mut Tensor4<S>, S::Vector, f64),
) -> Result<Tensor4<S>> {
    positive("assembly area", area)?;
    let mut t = Tensor4::zero();
    for (i, c) in contacts.into_iter().enumerate() {
        let len = S::length(c.normal);
        if !(len.is_finite() && len > 0.0) {
            return Err(Error::DegenerateDirection { index: i });
        }
        positive("contact length r", c.length)?;
        positive("dashpot coefficient eta_hat", c.eta_hat)?;
        add(
            &mut t,
            c.normal * (1.0 / len),
            c.eta_hat * c.length * c.length,
        );
    }
    Ok(t.scaled(1.0 / area))
}

/// Discrete eq. 4 with tangential dashpots `eta_t = beta eta_hat` (docs/theory.md):
/// `eta_ijkl = (1/A) sum_c eta_hat r^2 [(1 - beta) n_i n_j n_k n_l + beta sym(d_ik n_j n_l)]`,
/// the affine tensor (particles moving with `V = L x`, spins at the macroscopic spin, zero
/// for a symmetric `L`). `beta = 0` gives [`love_weber_iter`] exactly.
///
/// Errors: those of [`love_weber_iter`]; `beta` negative or not finite.
pub fn love_weber_tangential_iter<S: Space>(
    contacts: impl IntoIterator<Item = ContactSample<S>>,
    beta: f64,
    area: f64,
) -> Result<Tensor4<S>> {
    crate::error::nonnegative("tangential ratio beta", beta)?;
    if beta == 0.0 {
        return love_weber_iter(contacts, area);
    }
    love_weber_sum(contacts, area, |t, n, w| {
        t.add_n4(n, (1.0 - beta) * w);
        t.add_tangential(n, beta * w);
    })
}
