//! The macroscopic closure of a periodic cell: the control (per Voigt component an
//! imposed rate or an imposed stress, [`MacroControl`]) and the cell's part of every
//! integrator's step ([`CellStepData`], the domain's [`CellClosure`]): the implicit
//! schemes close the stress-controlled rates through the Schur complement of the damping
//! system (docs/theory.md), the explicit one through the instantaneous stress.
// Small fixed-size matrices read best with index loops.
#![allow(clippy::needless_range_loop)]

use super::homogenise::{apply_k, modes_into, DampingSystem, Homogenised};
use crate::damping::lever_arms;
use crate::error::{Error, Result};
use crate::integrate::{CellClosure, CellResult, CellScheme, CellStep, StepInfo, StepSystem};
use crate::space::{
    voigt_at, voigt_get, voigt_zero, LinearMap, Space, Vector, VoigtMatrix, VoigtVector, D2,
};

/// One component of the macroscopic control.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Macro {
    /// Imposed Voigt rate (1/s): `L_xx`, `L_yy` or the engineering shear rate `2 L_xy`.
    Rate(f64),
    /// Imposed stress (Pa m, force per length in 2D): `sigma_xx`, `sigma_yy`, `sigma_xy`.
    Stress(f64),
}

/// Macroscopic control of the cell: per Voigt component ([`Space::VOIGT_PAIRS`]: `xx`,
/// `yy`, `xy` in 2D; `xx`, `yy`, `zz`, `yz`, `xz`, `xy` in 3D) an imposed rate or an
/// imposed stress. The spin is zero (the cell does not rotate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MacroControl<S: Space = D2> {
    /// The components, in Voigt order.
    pub components: S::Voigt<Macro>,
}

impl<S: Space> MacroControl<S> {
    /// Uniaxial stress `sigma_aa = s` along the loading axis ([`Space::AXIS`]: y in 2D,
    /// z in 3D), lateral and shear stress free.
    pub fn uniaxial_stress(s: f64) -> Self {
        let mut components = S::voigt_splat(Macro::Stress(0.0));
        components.as_mut()[S::AXIS] = Macro::Stress(s);
        Self { components }
    }
    /// Oedometric (laterally confined) loading: stress `sigma_aa = s` along the loading
    /// axis, every other Voigt rate (the lateral normal rates and the shear rates) held at
    /// zero, as in a column of snow that settles without spreading.
    pub fn oedometric(s: f64) -> Self {
        let mut components = S::voigt_splat(Macro::Rate(0.0));
        components.as_mut()[S::AXIS] = Macro::Stress(s);
        Self { components }
    }
    /// Every component stress-free.
    pub fn stress_free() -> Self {
        Self {
            components: S::voigt_splat(Macro::Stress(0.0)),
        }
    }
    /// A fully imposed velocity gradient (Voigt rates, engineering shear: `L_xx, L_yy,
    /// 2 L_xy` in 2D).
    pub fn strain_rate(e: S::Voigt<f64>) -> Self {
        let mut components = S::voigt_splat(Macro::Rate(0.0));
        for (c, v) in components.as_mut().iter_mut().zip(e.as_ref()) {
            *c = Macro::Rate(*v);
        }
        Self { components }
    }
    pub(crate) fn validate(&self) -> Result<()> {
        for &c in self.components.as_ref() {
            let (Macro::Rate(v) | Macro::Stress(v)) = c;
            crate::error::finite("macroscopic control", v)?;
        }
        Ok(())
    }
}

/// The cell's part of one step, handed to the integrator as the domain's macroscopic
/// closure ([`CellClosure`]): the branches through the images, the area, the control,
/// where the result goes, and the damping system of the implicit steps.
#[derive(Debug)]
pub(crate) struct CellStepData<'a, S: Space = D2> {
    /// Branch vectors of the contacts through their images, `h (s_j + k - s_i)` (m).
    pub branches: &'a [S::Vector],
    /// Cell area (m^2; volume in 3D).
    pub area: f64,
    /// Per Voigt component an imposed rate or an imposed stress.
    pub control: &'a MacroControl<S>,
    /// What the step found.
    pub result: &'a mut CellResult<S>,
    /// The implicit steps' damping system (pattern and factorisation kept).
    pub system: &'a mut DampingSystem<S>,
}

impl<S: Space> CellClosure<S> for CellStepData<'_, S> {
    fn step(&mut self, sys: StepSystem<'_, S>, scheme: CellScheme) -> Result<StepInfo> {
        match scheme {
            CellScheme::Explicit(step) => explicit_cell_step(self, sys, step),
            CellScheme::Implicit { mass_over_dt, step } => {
                implicit_cell_step(self, sys, mass_over_dt, step)
            }
        }
    }
}

/// A Voigt vector from the leading `VOIGT` entries of `v`.
fn to_voigt<S: Space>(v: &[f64; 6]) -> VoigtVector<S> {
    let mut out = S::voigt_splat(0.0);
    out.as_mut().copy_from_slice(&v[..S::VOIGT]);
    out
}

/// The step `step` chooses for the Voigt rates `e`: fixed, or the largest rate
/// (`|L_aa|`, `|L_ab|`) moving by the increment.
fn cell_dt<S: Space>(step: CellStep, e: &[f64; 6]) -> Result<f64> {
    match step {
        CellStep::Fixed(dt) => Ok(dt),
        CellStep::Strain(increment) => {
            let rate = |(k, &(i, j)): (usize, &(usize, usize))| {
                if i == j {
                    e[k].abs()
                } else {
                    0.5 * e[k].abs()
                }
            };
            let mut it = S::VOIGT_PAIRS.iter().enumerate().map(rate);
            let first = it.next().unwrap_or(0.0);
            let emax = it.fold(first, f64::max);
            if !(emax > 0.0 && emax.is_finite()) {
                return Err(Error::NonPositive {
                    what: "macroscopic rate (strain-controlled step)",
                    value: emax,
                });
            }
            Ok(increment / emax)
        }
    }
}

/// The implicit step of a periodic cell (inertia-free for `mass_over_dt == 0`, backward
/// Euler otherwise): assemble and factorise `C` (+ `M / dt`), `B`, `D` on the one damping
/// layer, solve the affine modes (`X = C^-1 B`, the Schur complement `S = D - B^T X`)
/// and the inertial response `y`, close the macroscopic equations `A sigma = S e + B^T y`
/// for the stress-controlled components, then `u = y - X e` (and the spins with it).
/// Writes `u` into `sys.v`, the spins into `sys.spins`, the rates, stress and (inertia
/// free) tensors into the cell result; `x` is not moved.
fn implicit_cell_step<S: Space>(
    cell: &mut CellStepData<'_, S>,
    mut sys: StepSystem<'_, S>,
    mass_over_dt: f64,
    step: CellStep,
) -> Result<StepInfo> {
    let system = &mut *cell.system;
    let n = sys.v.len();
    let (dim, sd, nv) = (S::DIM, <S::Spin as Vector>::DIM, S::VOIGT);
    let beta = sys.spins.as_ref().map_or(0.0, |s| s.beta);
    let parts = super::homogenise::Parts {
        contacts: sys.contacts,
        branches: cell.branches,
        radii: sys.radii,
        masses: sys.masses,
    };
    let eta = sys.contacts.eta_hat();
    system.assemble_factor_parts(&parts, eta, beta, mass_over_dt)?;
    let s_bare = system.relax()?;
    let nd = system.unknowns();
    let spins = system.has_spins();
    // Backward Euler: the inertial right-hand side and its response y = C'^-1 g.
    let mut y = vec![0.0; nd];
    let mut bty = [0.0; 6];
    if mass_over_dt > 0.0 {
        for (p, (u, m)) in sys.v.iter().zip(sys.masses).enumerate() {
            for a in 0..dim {
                y[dim * p + a] = mass_over_dt * m * u.get(a);
            }
        }
        if let (true, Some(sp)) = (spins, sys.spins.as_ref()) {
            for p in 0..n {
                for q in 0..sd {
                    y[dim * n + sd * p + q] = mass_over_dt * sp.inertia[p] * sp.omega[p].get(q);
                }
            }
        }
        system.solve_in_place(&mut y, 1)?;
        for (a, v) in bty.iter_mut().take(nv).enumerate() {
            *v = system.b[a * nd..(a + 1) * nd]
                .iter()
                .zip(&y)
                .map(|(p, q)| p * q)
                .sum();
        }
    }
    // A sigma = S e + B^T y, with the controlled components closing the system.
    let area = cell.area;
    let e = close_macro(cell.control, area, &s_bare, &bty)?;
    // u = y - X e.
    let mut u = vec![S::Vector::ZERO; n];
    for (p, up) in u.iter_mut().enumerate() {
        let mut v = S::Vector::from_fn(|a| y[dim * p + a]);
        for (k, ek) in e.iter().take(nv).enumerate() {
            for a in 0..dim {
                v.set(a, v.get(a) - system.x[k * nd + dim * p + a] * ek);
            }
        }
        *up = v;
    }
    let mut omega = vec![];
    if spins {
        omega = (0..n)
            .map(|p| {
                let mut w = <S::Spin as Vector>::from_fn(|q| y[dim * n + sd * p + q]);
                for (k, ek) in e.iter().take(nv).enumerate() {
                    for q in 0..sd {
                        w.set(q, w.get(q) - system.x[k * nd + dim * n + sd * p + q] * ek);
                    }
                }
                w
            })
            .collect();
    }
    let sig = cell_stress(&sys, cell.branches, &u, &omega, beta, &e, area);
    let tensors =
        (mass_over_dt == 0.0).then(|| Homogenised::<S>::from_voigt(system.d, s_bare, area));
    let dt = cell_dt::<S>(step, &e)?;
    if !(e.iter().all(|v| v.is_finite())
        && u.iter().all(|v| v.is_finite())
        && omega.iter().all(|w| w.is_finite()))
    {
        return Err(Error::NonFiniteState {
            what: "velocity",
            index: 0,
            step: 0,
        });
    }
    sys.v.copy_from_slice(&u);
    if let Some(sp) = sys.spins.as_mut() {
        if spins {
            sp.omega.copy_from_slice(&omega);
        }
        for (a, w) in sp.angle.iter_mut().zip(sp.omega.iter()) {
            *a += *w * dt;
        }
    }
    cell.result.rate = to_voigt::<S>(&e);
    cell.result.stress = sig;
    cell.result.tensors = tensors;
    Ok(StepInfo {
        dt,
        stable_dt: f64::INFINITY,
        reaction: [0.0; 3],
        reaction_x: [0.0; 3],
        regularisation_power: 0.0,
        reaction_y: [0.0; 3],
        displacement_limited: false,
    })
}

/// The macroscopic rates `e` (leading `VOIGT` entries) that close `A sigma = S e + b` for
/// the stress-controlled components of `control` (the others imposed).
fn close_macro<S: Space>(
    control: &MacroControl<S>,
    area: f64,
    s_bare: &VoigtMatrix<S>,
    b: &[f64; 6],
) -> Result<[f64; 6]> {
    let mut e = [0.0; 6];
    let mut unknown = vec![];
    for (k, c) in control.components.as_ref().iter().enumerate() {
        match *c {
            Macro::Rate(v) => e[k] = v,
            Macro::Stress(_) => unknown.push(k),
        }
    }
    if !unknown.is_empty() {
        let m = unknown.len();
        let mut a = [[0.0; 6]; 6];
        let mut rhs = [0.0; 6];
        for (r, &k) in unknown.iter().enumerate() {
            let Macro::Stress(sig) = control.components.as_ref()[k] else {
                unreachable!()
            };
            rhs[r] = area * sig - b[k];
            for (q, ek) in e.iter().take(S::VOIGT).enumerate() {
                if !unknown.contains(&q) {
                    rhs[r] -= voigt_get::<S>(s_bare, k, q) * ek;
                }
            }
            for (cidx, &q) in unknown.iter().enumerate() {
                a[r][cidx] = voigt_get::<S>(s_bare, k, q);
            }
        }
        let sol = crate::tensor::solve_small(a, rhs, m).ok_or(Error::Singular {
            system: "relaxed cell under the imposed stress",
        })?;
        for (r, &k) in unknown.iter().enumerate() {
            e[k] = sol[r];
        }
    }
    Ok(e)
}

/// Voigt stress from the contact forces (Love-Weber) with fluctuation velocities `u`,
/// spins `omega` (empty without), rates `e`.
fn cell_stress<S: Space>(
    sys: &StepSystem<'_, S>,
    branches: &[S::Vector],
    u: &[S::Vector],
    omega: &[S::Spin],
    beta: f64,
    e: &[f64; 6],
    area: f64,
) -> VoigtVector<S> {
    let c = sys.contacts;
    let lmat = S::rate_matrix(&e[..S::VOIGT]);
    let mut sig = [0.0; 6];
    for k in 0..c.len() {
        let (i, j) = (c.i[k] as usize, c.j[k] as usize);
        let r = branches[k];
        let dv = u[j] - u[i] + lmat.apply(r);
        let nrm = c.normal[k];
        let en = c.eta_hat()[k];
        let f = if omega.is_empty() {
            apply_k(nrm, en, beta * en, dv)
        } else {
            let l = lever_arms(c.length[k], sys.radii[i], sys.radii[j]);
            S::dashpot(nrm, en, beta * en, l, dv, [omega[i], omega[j]]).force
        };
        // Symmetric part of f r^T, Voigt.
        for (a, &(p, q)) in S::VOIGT_PAIRS.iter().enumerate() {
            if p == q {
                sig[a] += f.get(p) * r.get(p);
            } else {
                sig[a] += 0.5 * (f.get(p) * r.get(q) + f.get(q) * r.get(p));
            }
        }
    }
    to_voigt::<S>(&sig.map(|v| v / area))
}

/// Symplectic Euler in a periodic cell: the stress-controlled rates close the macroscopic
/// equations on the instantaneous stress, `A sigma = A sigma(u, omega; e = 0) + D e`
/// (`D` the affine Voigt matrix times the area), then the dashpot forces and torques at
/// `u_j - u_i + L r` advance the fluctuation velocities and spins; `x` is not moved. The
/// step is `step` of the explicit stability bound (docs/theory.md), as in bounded
/// specimens.
#[inline(never)]
fn explicit_cell_step<S: Space>(
    cell: &mut CellStepData<'_, S>,
    mut sys: StepSystem<'_, S>,
    step: crate::integrate::StepSize,
) -> Result<StepInfo> {
    let n = sys.v.len();
    let c = sys.contacts;
    let nv = S::VOIGT;
    let beta = sys.spins.as_ref().map_or(0.0, |s| s.beta);
    let omega: Vec<S::Spin> = sys.spins.as_ref().map_or(vec![], |s| s.omega.to_vec());
    let area = cell.area;
    // D and the stress at e = 0.
    let mut d = voigt_zero::<S>();
    let mut g = [S::Vector::ZERO; 6];
    let mut kg = [S::Vector::ZERO; 6];
    for k in 0..c.len() {
        let nrm = c.normal[k];
        let en = c.eta_hat()[k];
        modes_into::<S>(cell.branches[k], &mut g);
        for m in 0..nv {
            kg[m] = apply_k(nrm, en, beta * en, g[m]);
        }
        for a in 0..nv {
            for b in 0..nv {
                *voigt_at::<S>(&mut d, a, b) += g[a].dot(kg[b]);
            }
        }
    }
    let s0 = cell_stress(&sys, cell.branches, sys.v, &omega, beta, &[0.0; 6], area);
    let mut s0a = [0.0; 6];
    for (a, v) in s0.as_ref().iter().enumerate() {
        s0a[a] = v * area;
    }
    let e = close_macro(cell.control, area, &d, &s0a)?;
    let lmat = S::rate_matrix(&e[..nv]);
    let mut f = vec![S::Vector::ZERO; n];
    let mut torque = vec![<S::Spin as Vector>::ZERO; n];
    let mut load = vec![0.0; n];
    let mut load_rot = vec![0.0; n];
    for k in 0..c.len() {
        let (i, j) = (c.i[k] as usize, c.j[k] as usize);
        let nrm = c.normal[k];
        let en = c.eta_hat()[k];
        let et = beta * en;
        let dv = sys.v[j] - sys.v[i] + lmat.apply(cell.branches[k]);
        let fc = if omega.is_empty() {
            apply_k(nrm, en, et, dv)
        } else {
            let l = lever_arms(c.length[k], sys.radii[i], sys.radii[j]);
            let d = S::dashpot(nrm, en, et, l, dv, [omega[i], omega[j]]);
            torque[i] += d.torque[0];
            torque[j] += d.torque[1];
            load_rot[i] += 2.0 * et * l[0] * l[0];
            load_rot[j] += 2.0 * et * l[1] * l[1];
            d.force
        };
        if i != j {
            f[i] += fc;
            f[j] -= fc;
        }
        let lt = en.max(2.0 * et);
        load[i] += lt;
        load[j] += lt;
    }
    let mut bound = f64::INFINITY;
    let inertia = sys.spins.as_ref().map(|s| s.inertia);
    for i in 0..n {
        if load[i] > 0.0 {
            bound = bound.min(sys.masses[i] / load[i]);
        }
        if let (true, Some(inr)) = (load_rot[i] > 0.0, inertia) {
            bound = bound.min(inr[i] / load_rot[i]);
        }
    }
    let dt = step.dt(bound)?;
    let sig = cell_stress(&sys, cell.branches, sys.v, &omega, beta, &e, area);
    for i in 0..n {
        sys.v[i] += f[i] * (dt / sys.masses[i]);
    }
    if let Some(sp) = sys.spins.as_mut() {
        for i in 0..n {
            sp.omega[i] += torque[i] * (dt / sp.inertia[i]);
            sp.angle[i] += sp.omega[i] * dt;
        }
    }
    if !(e.iter().all(|v| v.is_finite()) && sys.v.iter().all(|v| v.is_finite())) {
        return Err(Error::NonFiniteState {
            what: "velocity",
            index: 0,
            step: 0,
        });
    }
    cell.result.rate = to_voigt::<S>(&e);
    cell.result.stress = sig;
    cell.result.tensors = None;
    Ok(StepInfo {
        dt,
        stable_dt: bound,
        reaction: [0.0; 3],
        reaction_x: [0.0; 3],
        regularisation_power: 0.0,
        reaction_y: [0.0; 3],
        displacement_limited: false,
    })
}

/// serde (feature `serde`): a control as its Voigt components (`[{ stress = 0.0 },
/// { rate = 1e-3 }, ...]`, `VOIGT` of them); deserialising checks their count and values.
#[cfg(feature = "serde")]
mod serde_impl {
    use super::*;
    use crate::error::serde_via;
    use serde::{Deserialize, Serialize};

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct ControlFields {
        components: Vec<Macro>,
    }
    fn build<S: Space>(f: ControlFields) -> Result<MacroControl<S>> {
        crate::error::same_len(
            "macroscopic control components",
            f.components.len(),
            S::VOIGT,
        )?;
        let mut components = S::voigt_splat(Macro::Stress(0.0));
        components.as_mut().copy_from_slice(&f.components);
        let c = MacroControl { components };
        c.validate()?;
        Ok(c)
    }
    serde_via!(impl[S: Space] MacroControl<S>, via ControlFields, where [],
        |l| ControlFields { components: l.components.as_ref().to_vec() },
        |f| build::<S>(f));
}
