//! Contact laws: the dashpot coefficient of every contact, in one batch call.
//!
//! A law declares what assembly state it needs ([`Needs`]); the simulation computes the
//! `psi` estimate and `gamma` only when a law asks for them.

use super::list::ContactList;
use crate::error::{positive, Result};
use crate::fabric::{dashpot_eq9_mass, ContactDensity, DensityEstimate, FourierPsi, PsiPolicy};
use crate::space::{Space, D2};

/// What a law needs of the assembly each step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Needs {
    /// Order of the whole-assembly Fourier estimate of `psi`, if needed.
    pub psi_order: Option<usize>,
    /// Whether the macroscopic density `gamma` (mass / specimen area) is needed.
    pub gamma: bool,
}

impl Needs {
    /// Nothing.
    pub const NONE: Needs = Needs {
        psi_order: None,
        gamma: false,
    };
}

/// The assembly state a law may read. Fields a law did not ask for are `None`.
#[derive(Debug, Clone, PartialEq)]
pub struct AssemblyState<S: Space = D2> {
    /// Whole-assembly `psi` estimate ([`Space::Density`]: Fourier in 2D; `Z = 2 N_c / N`).
    pub psi: Option<S::Density>,
    /// Macroscopic density `gamma` (kg/m^2 in 2D, kg/m^3 in 3D): total particle mass /
    /// specimen area (volume).
    pub gamma: Option<f64>,
    /// Mean particle mass `m` (kg per unit thickness); always set.
    pub mean_mass: f64,
    /// Number of particles; always set.
    pub particles: usize,
    /// The period (m) along each axis where the domain is periodic (no free surface
    /// there; a cell's widths), `None` where it is bounded; entries `S::DIM..3` unused.
    pub periods: [Option<f64>; 3],
}

impl<S: Space> Default for AssemblyState<S> {
    fn default() -> Self {
        Self {
            psi: None,
            gamma: None,
            mean_mass: 0.0,
            particles: 0,
            periods: [None; 3],
        }
    }
}

/// Geometry of the contacts, as the law sees it.
#[derive(Debug, Clone, Copy)]
pub struct ContactGeometry<'a, S: Space = D2> {
    /// Unit normals.
    pub normals: &'a [S::Vector],
    /// Current lengths `r` (m).
    pub lengths: &'a [f64],
    /// Touching distances `a_i + a_j` (m).
    pub touching: &'a [f64],
    /// First particle of each contact.
    pub first: &'a [u32],
    /// Second particle of each contact.
    pub second: &'a [u32],
    /// Particle positions (m), for laws with local estimates.
    pub positions: &'a [S::Vector],
    /// Particle radii (m).
    pub radii: &'a [f64],
    /// Particle masses (kg per unit thickness).
    pub masses: &'a [f64],
}

impl<S: Space> ContactList<S> {
    /// The geometry and the coefficients, split for a law's batch call, with the particle
    /// arrays the contacts index into.
    pub fn split_for_law<'a>(
        &'a mut self,
        positions: &'a [S::Vector],
        radii: &'a [f64],
        masses: &'a [f64],
    ) -> (ContactGeometry<'a, S>, &'a mut [f64]) {
        (
            ContactGeometry {
                normals: &self.normal,
                lengths: &self.length,
                touching: &self.touch,
                first: &self.i,
                second: &self.j,
                positions,
                radii,
                masses,
            },
            &mut self.eta_hat,
        )
    }
}

/// A dashpot law: fills `eta_hat[c]` for every contact `c` in one call, in a [`Space`]
/// (disks by default). The laws of this module work in every dimension; a law that
/// only makes sense in one implements `ContactLaw<D2>` alone.
pub trait ContactLaw<S: Space = D2>: Send {
    /// Short name for tables (`"raw"`, `"corrected"`).
    fn name(&self) -> &'static str;
    /// State needed on every step.
    fn needs(&self) -> Needs;
    /// State needed once, when the simulation is built (default: nothing).
    fn initial_needs(&self) -> Needs {
        Needs::NONE
    }
    /// Called once with the initial contacts and the state of [`Self::initial_needs`].
    fn init(&mut self, _geometry: ContactGeometry<'_, S>, _state: &AssemblyState<S>) -> Result<()> {
        Ok(())
    }
    /// True when the coefficients depend on neither the geometry nor the assembly state
    /// (a constant law): the simulation then evaluates the law only when contacts form or
    /// break. Default false.
    fn is_constant(&self) -> bool {
        false
    }
    /// Tangential dashpots: `Some(beta)` when each contact also resists the tangential
    /// part of its relative velocity with `eta_t = beta eta_hat` (an effect the law
    /// declares; default `None`, normal dashpots only): the scene then gets particle
    /// spins.
    fn tangential_ratio(&self) -> Option<f64> {
        None
    }
    /// Whether the law's coefficients depend only on the current step's geometry and
    /// state, so that a checkpoint of the simulation is complete without the law's own
    /// state (default true). A law that carries state from step to step returns false,
    /// and [`crate::Simulation::checkpoint`] refuses its scene.
    fn checkpointable(&self) -> bool {
        true
    }
    /// Writes the state the law carries from one step to the next for a checkpoint
    /// ([`crate::checkpoint`]; only for a law whose [`Self::checkpointable`] holds).
    /// Default: nothing (the coefficients depend on the current step alone).
    fn save_state(&self, _w: &mut crate::checkpoint::StateWriter) {}
    /// Reads back what [`Self::save_state`] wrote, so that the next evaluation is
    /// bit-identical to the uninterrupted run's.
    ///
    /// Errors: [`crate::Error::Checkpoint`] for a state that does not fit.
    fn restore_state(&mut self, _r: &mut crate::checkpoint::StateReader<'_>) -> Result<()> {
        Ok(())
    }
    /// Computes the coefficients (N s/m per unit thickness), all finite and positive.
    fn dashpots(
        &self,
        geometry: ContactGeometry<'_, S>,
        state: &AssemblyState<S>,
        eta_hat: &mut [f64],
    ) -> Result<()>;
}

/// The uncorrected law: one `eta_hat` on every contact (paper eq. 1 with constant
/// coefficient), so `eta_ijkl` of eq. 4 drifts with `psi`, `gamma` and `r`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Raw {
    eta_hat: f64,
    match_eta: Option<f64>,
}

impl Raw {
    /// A constant coefficient `eta_hat` (N s/m per unit thickness).
    pub fn constant(eta_hat: f64) -> Result<Self> {
        positive("dashpot coefficient eta_hat", eta_hat)?;
        Ok(Self {
            eta_hat,
            match_eta: None,
        })
    }

    /// The constant that eq. 9 gives for the initial mean state, so that the raw and the
    /// corrected laws start equal: `eta_hat = 2 m C / (r0^2 (Z0 / 2 pi) gamma0)` with `r0`
    /// the mean initial contact length, `Z0` the initial coordination, `gamma0` the
    /// initial macroscopic density and `C = 8 eta / (5 pi)`.
    pub fn matching_eq9(eta: f64) -> Result<Self> {
        positive("target viscosity eta", eta)?;
        Ok(Self {
            eta_hat: f64::NAN,
            match_eta: Some(eta),
        })
    }

    /// The coefficient (NaN until `init` for [`Raw::matching_eq9`]).
    pub fn eta_hat(&self) -> f64 {
        self.eta_hat
    }
}

impl<S: Space> ContactLaw<S> for Raw {
    fn name(&self) -> &'static str {
        "raw"
    }
    fn needs(&self) -> Needs {
        Needs::NONE
    }
    fn initial_needs(&self) -> Needs {
        match self.match_eta {
            Some(_) => Needs {
                psi_order: Some(0),
                gamma: true,
            },
            None => Needs::NONE,
        }
    }
    fn init(&mut self, g: ContactGeometry<'_, S>, state: &AssemblyState<S>) -> Result<()> {
        if let Some(eta) = self.match_eta {
            if g.lengths.is_empty() {
                return Err(crate::Error::Empty {
                    what: "initial contacts (Raw::matching_eq9)",
                });
            }
            let r0 = g.lengths.iter().sum::<f64>() / g.lengths.len() as f64;
            let z = 2.0 * g.lengths.len() as f64 / state.particles as f64;
            let gamma = state.gamma.unwrap_or(f64::NAN);
            self.eta_hat =
                dashpot_eq9_mass::<S>(state.mean_mass, eta, r0, z / S::TOTAL_SOLID_ANGLE, gamma)?;
        }
        Ok(())
    }
    fn is_constant(&self) -> bool {
        true
    }
    fn dashpots(
        &self,
        _g: ContactGeometry<'_, S>,
        _s: &AssemblyState<S>,
        eta_hat: &mut [f64],
    ) -> Result<()> {
        eta_hat.fill(self.eta_hat);
        Ok(())
    }
}

/// The corrected law of eq. 9, per contact:
/// `eta_hat = 2 m C / (max(r, f_r (a_i + a_j))^2 psi(theta_c) gamma)`, `C = 8 eta/(5 pi)`
/// (`16 a^2 rho eta / (5 r^2 psi gamma)` for equal disks), with `psi` the whole-assembly
/// Fourier estimate of order [`Corrected::order`] evaluated at the contact's direction under
/// [`Corrected::policy`], `gamma` the current mass / specimen area and `m` the mean mass.
///
/// The floor `f_r` (default 0.05) only guards against `r -> 0`; model.md section 9
/// explains why it should stay small: with `eta_hat ~ 1/r^2` a pair pushed together at
/// constant force never coincides in finite time, and a large floor removes that barrier.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corrected {
    eta: f64,
    order: usize,
    policy: PsiPolicy,
    r_floor: f64,
}

impl Corrected {
    /// Eq. 9 with target viscosity `eta`, order 2, error policy, floor 0.05.
    pub fn new(eta: f64) -> Result<Self> {
        positive("target viscosity eta", eta)?;
        Ok(Self {
            eta,
            order: FourierPsi::DEFAULT_ORDER,
            policy: PsiPolicy::Error,
            r_floor: 0.05,
        })
    }

    /// Same, with another positivity policy.
    pub fn with_policy(mut self, policy: PsiPolicy) -> Result<Self> {
        self.policy = policy.validate()?;
        Ok(self)
    }

    /// Same, with another Fourier order (at most
    /// [`FourierPsi::MAX_ORDER`](crate::fabric::FourierPsi::MAX_ORDER), else
    /// [`Error::InvalidCount`](crate::Error::InvalidCount)).
    pub fn with_order(mut self, order: usize) -> Result<Self> {
        self.order = crate::fabric::FourierPsi::check_order(order)?;
        Ok(self)
    }

    /// Same, with another floor on `r` ([`check_r_floor`]).
    pub fn with_r_floor(mut self, f: f64) -> Result<Self> {
        self.r_floor = check_r_floor(f)?;
        Ok(self)
    }

    /// Target viscosity `eta` (Pa s).
    pub fn eta(&self) -> f64 {
        self.eta
    }
    /// Fourier order of the `psi` estimate (default 2).
    pub fn order(&self) -> usize {
        self.order
    }
    /// Positivity policy for the `psi` estimate (default: error).
    pub fn policy(&self) -> PsiPolicy {
        self.policy
    }
    /// Floor on `r` as a fraction of the touching distance (default 0.05).
    pub fn r_floor(&self) -> f64 {
        self.r_floor
    }
}

/// Checks a floor on the contact length `r`, as a fraction of the touching distance:
/// `(0, 1]` (eq. 9 divides by `r^2`; the floor keeps a closing contact's dashpot finite).
pub fn check_r_floor(f: f64) -> Result<f64> {
    if !(f > 0.0 && f <= 1.0) {
        return Err(crate::Error::OutOfRange {
            what: "floor on r (fraction of the touching distance)",
            value: f,
            range: "(0, 1]",
        });
    }
    Ok(f)
}

impl<S: Space> ContactLaw<S> for Corrected {
    fn name(&self) -> &'static str {
        "corrected"
    }
    fn needs(&self) -> Needs {
        Needs {
            psi_order: Some(self.order),
            gamma: true,
        }
    }
    fn dashpots(
        &self,
        g: ContactGeometry<'_, S>,
        state: &AssemblyState<S>,
        eta_hat: &mut [f64],
    ) -> Result<()> {
        let psi = state.psi.as_ref().ok_or(crate::Error::Empty {
            what: "psi estimate",
        })?;
        let gamma = state.gamma.unwrap_or(f64::NAN);
        // Everything but r and psi is common to all contacts: eq. 9 at r = 1, psi = 1.
        let k = dashpot_eq9_mass::<S>(state.mean_mass, self.eta, 1.0, 1.0, gamma)?;
        // The policy, resolved once: a floor value, or none (error policy).
        let floor = match self.policy.validate()? {
            PsiPolicy::Floor(f) => Some(f * psi.coordination() / S::TOTAL_SOLID_ANGLE),
            PsiPolicy::Error => None,
        };
        let mut bad = None;
        for (c, (((e, n), l), t)) in eta_hat
            .iter_mut()
            .zip(g.normals)
            .zip(g.lengths)
            .zip(g.touching)
            .enumerate()
        {
            let raw = psi.estimate(*n);
            let p = match floor {
                Some(f) => raw.max(f),
                None => raw,
            };
            // Not positive (or NaN): the first offender is reported below.
            if (p.is_nan() || p <= 0.0) && bad.is_none() {
                bad = Some(c);
            }
            let r = l.max(self.r_floor * t);
            *e = k / (r * r * p);
        }
        match bad {
            // Re-evaluate through the policy for the error that names direction and value.
            Some(c) => psi.estimate_checked(g.normals[c], self.policy).map(|_| ()),
            None => Ok(()),
        }
    }
}

/// Exact isotropisation: eq. 9 with `1/psi(theta_c)` replaced by the per-contact weight
/// `w_c` of [`solve_isotropic_weights`](crate::fabric::solve_isotropic_weights),
/// `eta_hat = 2 m C w_c / (max(r, f_r (a_i + a_j))^2 gamma)`, `C = 8 eta / (5 pi)`.
///
/// The weights `w(theta) = c0 + c2 cos 2theta + s2 sin 2theta + c4 cos 4theta + s4 sin 4theta`
/// solve the 5x5 system that makes `sum_c w_c n n n n` isotropic with mean `2 pi / Z`, so
/// the affine (Love-Weber) tensor of the packing is eq. 7 with `C` of eq. 9 to round-off,
/// for any packing that admits weights above the floor and while no contact is below the
/// `r` floor. The Fourier law [`Corrected`] reaches eq. 7 only as far as a truncated
/// series fits the discrete contact directions. Weights below the floor are clipped (the
/// tensor then stays exactly isotropic if the other contacts can compensate) or refused,
/// by [`WeightPolicy`](crate::fabric::WeightPolicy); [`Exact::last_report`] says which.
#[derive(Debug, Clone)]
pub struct Exact {
    eta: f64,
    policy: crate::fabric::WeightPolicy,
    r_floor: f64,
    report: std::cell::Cell<Option<crate::fabric::WeightReport>>,
}

impl Exact {
    /// Exact isotropisation with target viscosity `eta`, clipping at 0.1 x mean weight.
    pub fn new(eta: f64) -> Result<Self> {
        positive("target viscosity eta", eta)?;
        Ok(Self {
            eta,
            policy: crate::fabric::WeightPolicy::default(),
            r_floor: 0.05,
            report: std::cell::Cell::new(None),
        })
    }

    /// Same, with another weight policy (its floor checked by
    /// [`WeightPolicy::floor`](crate::fabric::WeightPolicy::floor)).
    pub fn with_policy(mut self, policy: crate::fabric::WeightPolicy) -> Result<Self> {
        policy.floor()?;
        self.policy = policy;
        Ok(self)
    }

    /// Same, with another floor on `r` ([`check_r_floor`]).
    pub fn with_r_floor(mut self, f: f64) -> Result<Self> {
        self.r_floor = check_r_floor(f)?;
        Ok(self)
    }

    /// Target viscosity `eta` (Pa s).
    pub fn eta(&self) -> f64 {
        self.eta
    }
    /// Floor and policy for the weights (default: clip at 0.1 x mean).
    pub fn policy(&self) -> crate::fabric::WeightPolicy {
        self.policy
    }
    /// Floor on `r` as a fraction of the touching distance (default 0.05).
    pub fn r_floor(&self) -> f64 {
        self.r_floor
    }

    /// The report of the last evaluation (clipped contacts, residual anisotropy).
    pub fn last_report(&self) -> Option<crate::fabric::WeightReport> {
        self.report.get()
    }
}

impl<S: Space> ContactLaw<S> for Exact {
    fn name(&self) -> &'static str {
        "exact"
    }
    fn needs(&self) -> Needs {
        Needs {
            psi_order: None,
            gamma: true,
        }
    }
    fn dashpots(
        &self,
        g: ContactGeometry<'_, S>,
        state: &AssemblyState<S>,
        eta_hat: &mut [f64],
    ) -> Result<()> {
        if g.normals.is_empty() {
            return Ok(());
        }
        let gamma = state.gamma.unwrap_or(f64::NAN);
        let k = dashpot_eq9_mass::<S>(state.mean_mass, self.eta, 1.0, 1.0, gamma)?;
        let z = 2.0 * g.normals.len() as f64 / state.particles as f64;
        let mean = S::TOTAL_SOLID_ANGLE / z;
        let report = S::isotropic_weights_into(g.normals, mean, self.policy, eta_hat)?;
        self.report.set(Some(report));
        for ((e, l), t) in eta_hat.iter_mut().zip(g.lengths).zip(g.touching) {
            let r = l.max(self.r_floor * t);
            *e *= k / (r * r);
        }
        Ok(())
    }
}

/// Tangential dashpots as a declared effect: wraps a law and adds, on every contact, a
/// dashpot on the tangential slip of the contact point with `eta_t = beta eta_hat`. A
/// scene with such a law gets particle spins, so the dashpot is objective
/// ([`Space::dashpot`]: the slip is `dv - (dv.n) n - (l_i w_i + l_j w_j) x n`).
///
/// Central forces fix the Poisson-like ratio (the Cauchy relation, eq. 7); tangential
/// ones make it a parameter: for an isotropic fabric the affine tensor becomes Lame
/// `lambda = (1 - beta) lambda0`, `mu = (1 + beta) lambda0` with `lambda0 = pi C / 4`
/// (docs/theory.md), the 2D lateral ratio `(1 - beta) / (3 + beta)`.
///
/// Every domain and integrator applies it.
#[derive(Debug, Clone)]
pub struct Tangential<L> {
    inner: L,
    beta: f64,
}

impl<L> Tangential<L> {
    /// `inner` plus tangential dashpots `beta x eta_hat` (`beta >= 0`).
    pub fn new(inner: L, beta: f64) -> Result<Self> {
        crate::error::nonnegative("tangential ratio beta", beta)?;
        Ok(Self { inner, beta })
    }
    /// The wrapped normal law.
    pub fn inner(&self) -> &L {
        &self.inner
    }
}

/// The [`ContactLaw`] methods by which a wrapper law asks for what the law in its field
/// `$law` asks for: `needs`, `initial_needs`, `init`.
macro_rules! forward_needs {
    ($law:ident) => {
        fn needs(&self) -> Needs {
            self.$law.needs()
        }
        fn initial_needs(&self) -> Needs {
            self.$law.initial_needs()
        }
        fn init(&mut self, g: ContactGeometry<'_, S>, state: &AssemblyState<S>) -> Result<()> {
            self.$law.init(g, state)
        }
    };
}
pub(crate) use forward_needs;

impl<S: Space, L: ContactLaw<S>> ContactLaw<S> for Tangential<L> {
    fn name(&self) -> &'static str {
        "tangential"
    }
    forward_needs!(inner);
    fn is_constant(&self) -> bool {
        self.inner.is_constant()
    }
    fn checkpointable(&self) -> bool {
        self.inner.checkpointable()
    }
    fn save_state(&self, w: &mut crate::checkpoint::StateWriter) {
        self.inner.save_state(w);
    }
    fn restore_state(&mut self, r: &mut crate::checkpoint::StateReader<'_>) -> Result<()> {
        self.inner.restore_state(r)
    }
    fn tangential_ratio(&self) -> Option<f64> {
        Some(self.beta)
    }
    fn dashpots(
        &self,
        g: ContactGeometry<'_, S>,
        state: &AssemblyState<S>,
        eta_hat: &mut [f64],
    ) -> Result<()> {
        self.inner.dashpots(g, state, eta_hat)
    }
}

/// serde (feature `serde`): each law as its settings; deserialising runs its
/// constructors' checks. `Raw` is `{ constant = eta_hat }` or `{ matching_eq9 = eta }`.
#[cfg(feature = "serde")]
mod serde_impl {
    use super::*;
    use crate::error::serde_via;
    use serde::{Deserialize, Serialize};

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields, rename_all = "snake_case")]
    enum RawFields {
        Constant(f64),
        MatchingEq9(f64),
    }
    serde_via!(Raw, via RawFields,
    |l| match l.match_eta {
        Some(eta) => RawFields::MatchingEq9(eta),
        None => RawFields::Constant(l.eta_hat),
    },
    |f| match f {
        RawFields::Constant(e) => Raw::constant(e),
        RawFields::MatchingEq9(eta) => Raw::matching_eq9(eta),
    });

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct CorrectedFields {
        eta: f64,
        order: usize,
        policy: PsiPolicy,
        r_floor: f64,
    }
    serde_via!(Corrected, via CorrectedFields,
        |l| CorrectedFields { eta: l.eta, order: l.order, policy: l.policy, r_floor: l.r_floor },
        |f| Corrected::new(f.eta)?.with_order(f.order)?.with_policy(f.policy)?.with_r_floor(f.r_floor));

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct ExactFields {
        eta: f64,
        policy: crate::fabric::WeightPolicy,
        r_floor: f64,
    }
    serde_via!(Exact, via ExactFields,
        |l| ExactFields { eta: l.eta, policy: l.policy, r_floor: l.r_floor },
        |f| Exact::new(f.eta)?.with_policy(f.policy)?.with_r_floor(f.r_floor));

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct TangentialFields<L> {
        inner: L,
        beta: f64,
    }
    serde_via!(impl[L: Serialize + serde::de::DeserializeOwned] Tangential<L>,
        via TangentialFields<L>, where [],
        |l| TangentialFields { inner: &l.inner, beta: l.beta },
        |f| Tangential::new(f.inner, f.beta));
}
