//! Deserialisation through the constructors' validation (feature `serde`): each
//! validated parameter type deserialises into its plain fields first, then `try_from`
//! (or, for the laws, integrators, loadings, domains and cell controls, the
//! `Deserialize` impl next to each type) runs the same checks as its constructor, so a
//! file cannot build what code cannot. Types with run state (integrators, loadings)
//! serialise their settings only.
//! `LawChoice` and `IntegratorChoice` are validated when built (`build`, their
//! constructor), and every `UniaxialCase` builds both.

use crate::contact::ContactRule;
use crate::error::{Error, Result};
use crate::experiment::{IntegratorChoice, LawChoice, UniaxialCase};
use crate::scene::PackingParams;
use serde::Deserialize;

/// A constructor's error as a deserialiser's (its message).
pub(crate) fn de<E: serde::de::Error>(e: Error) -> E {
    E::custom(e)
}

/// [`ContactRule`]'s fields.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ContactRuleFields {
    form_on_touch: bool,
    break_ratio: Option<f64>,
    skin: f64,
}

impl TryFrom<ContactRuleFields> for ContactRule {
    type Error = Error;
    fn try_from(f: ContactRuleFields) -> Result<Self> {
        let r = ContactRule {
            form_on_touch: f.form_on_touch,
            break_ratio: f.break_ratio,
            skin: f.skin,
        };
        r.validate()?;
        Ok(r)
    }
}

/// [`PackingParams`]' fields.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct PackingFields {
    n: usize,
    a: f64,
    rho: f64,
    aspect: f64,
    phi: f64,
    seed: u64,
    stages: usize,
    sweeps: usize,
    polydispersity: f64,
    bond_gap: f64,
}

impl TryFrom<PackingFields> for PackingParams {
    type Error = Error;
    fn try_from(f: PackingFields) -> Result<Self> {
        let p = PackingParams {
            n: f.n,
            a: f.a,
            rho: f.rho,
            aspect: f.aspect,
            phi: f.phi,
            seed: f.seed,
            stages: f.stages,
            sweeps: f.sweeps,
            polydispersity: f.polydispersity,
            bond_gap: f.bond_gap,
        };
        p.validate()?;
        Ok(p)
    }
}

/// [`UniaxialCase`]'s fields.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct UniaxialCaseFields {
    law: LawChoice,
    tension: bool,
    eta: f64,
    stress: f64,
    max_strain: f64,
    record_every: f64,
    integrator: IntegratorChoice,
}

impl TryFrom<UniaxialCaseFields> for UniaxialCase {
    type Error = Error;
    fn try_from(f: UniaxialCaseFields) -> Result<Self> {
        let c = UniaxialCase {
            law: f.law,
            tension: f.tension,
            eta: f.eta,
            stress: f.stress,
            max_strain: f.max_strain,
            record_every: f.record_every,
            integrator: f.integrator,
        };
        c.validate()?;
        Ok(c)
    }
}
