//! Relaxed calibration: harmonic weights (and optionally the tangential ratio) that make
//! the *relaxed* tensor of a periodic cell isotropic with the target uniaxial response.
// Small fixed-size matrices read best with index loops.
#![allow(clippy::needless_range_loop)]

use super::cell::PeriodicAssembly;
use super::homogenise::{DampingSystem, Homogenised, Moduli, Parts};
use crate::error::{positive, Error, Result};
use crate::fabric::harmonics;
use crate::space::{Space, D2};
use glam::DVec2;

/// A calibration of a periodic cell's contact coefficients, which the cell runs every
/// [`CellCalibration::every`] steps between the law and the integrator: it finds the
/// per-contact multipliers (and possibly the tangential ratio) from the relaxed response
/// of the configuration. [`Calibrator`] (2D, Fourier weights) implements it.
pub trait CellCalibration<S: Space>: std::fmt::Debug + Send {
    /// Steps between calibrations.
    fn every(&self) -> usize;
    /// The tangential ratio it calibrated, if it calibrates one.
    fn beta(&self) -> Option<f64>;
    /// The multiplier of a contact with unit normal `n`.
    fn multiplier(&self, n: S::Vector) -> f64;
    /// Calibrates on the cell's parts with the law's coefficients `base`.
    #[doc(hidden)]
    fn calibrate_cell(
        &mut self,
        sys: &mut DampingSystem<S>,
        parts: &CellParts<'_, S>,
        base: &[f64],
    ) -> Result<CalibrationReport>;
    /// The calibration as [`std::any::Any`] (to recover a concrete calibrator).
    fn as_any(&self) -> &dyn std::any::Any;
    /// Whether [`Self::save_state`] writes everything the calibration carries from one
    /// calibration to the next (default false: a checkpoint of a scene with this
    /// calibration is refused rather than saved incomplete). [`Calibrator`] and
    /// [`crate::periodic::SphereCalibrator`] return true.
    fn checkpointable(&self) -> bool {
        false
    }
    /// Writes the calibrated state (weights, scale, tangential ratio) for a checkpoint
    /// ([`crate::checkpoint`]). Default: nothing.
    fn save_state(&self, _w: &mut crate::checkpoint::StateWriter) {}
    /// Reads back what [`Self::save_state`] wrote.
    ///
    /// Errors: [`crate::Error::Checkpoint`] for a state that does not fit.
    fn restore_state(&mut self, _r: &mut crate::checkpoint::StateReader<'_>) -> Result<()> {
        Ok(())
    }
}

/// Writes a calibration report, if any, for a checkpoint.
pub(crate) fn save_report(w: &mut crate::checkpoint::StateWriter, r: Option<&CalibrationReport>) {
    w.bool(r.is_some());
    if let Some(r) = r {
        w.u64s(&[r.iterations as u64, r.evaluations as u64]);
        w.bool(r.converged);
        let m = &r.relaxed;
        w.f64s(&[
            r.residual,
            r.min_factor,
            r.beta,
            m.bulk,
            m.shear,
            m.uniaxial,
            m.lateral_ratio,
            m.anisotropy,
        ]);
    }
}

/// Reads back what [`save_report`] wrote.
pub(crate) fn read_report(
    r: &mut crate::checkpoint::StateReader<'_>,
) -> Result<Option<CalibrationReport>> {
    if !r.bool()? {
        return Ok(None);
    }
    let counts = r.u64s()?;
    let converged = r.bool()?;
    let v = r.f64s()?;
    if counts.len() != 2 || v.len() != 8 {
        return Err(Error::Checkpoint {
            what: "a calibration report of the wrong size".into(),
        });
    }
    Ok(Some(CalibrationReport {
        iterations: counts[0] as usize,
        residual: v[0],
        converged,
        min_factor: v[1],
        relaxed: Moduli {
            bulk: v[3],
            shear: v[4],
            uniaxial: v[5],
            lateral_ratio: v[6],
            anisotropy: v[7],
        },
        beta: v[2],
        evaluations: counts[1] as usize,
    }))
}

/// Reads `N` weights and a scale written as `w.f64s(weights); w.f64(scale)`.
pub(crate) fn read_weights<const N: usize>(
    r: &mut crate::checkpoint::StateReader<'_>,
) -> Result<([f64; N], f64)> {
    let w: [f64; N] = r
        .f64s()?
        .try_into()
        .map_err(|v: Vec<f64>| Error::Checkpoint {
            what: format!("{} calibration weights, {N} expected", v.len()),
        })?;
    Ok((w, r.f64()?))
}

/// A periodic cell's configuration as a calibration sees it.
#[doc(hidden)]
pub struct CellParts<'a, S: Space> {
    pub(crate) parts: Parts<'a, S>,
    pub(crate) area: f64,
}

impl<'a, S: Space> CellParts<'a, S> {
    /// Contacts with their branch vectors (m), radii (m), masses (kg) and the area
    /// (volume in 3D) they fill.
    pub(crate) fn new(
        contacts: &'a crate::contact::ContactList<S>,
        branches: &'a [S::Vector],
        radii: &'a [f64],
        masses: &'a [f64],
        area: f64,
    ) -> Self {
        let parts = Parts {
            contacts,
            branches,
            radii,
            masses,
        };
        Self { parts, area }
    }

    /// A periodic assembly's, with its `branches` ([`PeriodicAssembly::branches`]).
    pub(crate) fn of(asm: &'a PeriodicAssembly<S>, branches: &'a [S::Vector]) -> Self {
        Self::new(
            &asm.contacts,
            branches,
            &asm.radii,
            &asm.masses,
            asm.cell.area(),
        )
    }
}

impl CellCalibration<D2> for Calibrator {
    fn every(&self) -> usize {
        self.every
    }
    fn beta(&self) -> Option<f64> {
        self.beta
    }
    fn multiplier(&self, n: DVec2) -> f64 {
        Calibrator::multiplier(self, n)
    }
    fn calibrate_cell(
        &mut self,
        sys: &mut DampingSystem<D2>,
        parts: &CellParts<'_, D2>,
        base: &[f64],
    ) -> Result<CalibrationReport> {
        self.calibrate_parts(sys, parts, base)
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
    fn checkpointable(&self) -> bool {
        true
    }
    fn save_state(&self, w: &mut crate::checkpoint::StateWriter) {
        w.f64s(&self.weights);
        w.f64(self.scale);
        w.bool(self.beta.is_some());
        w.f64(self.beta.unwrap_or(0.0));
    }
    fn restore_state(&mut self, r: &mut crate::checkpoint::StateReader<'_>) -> Result<()> {
        let (weights, scale) = read_weights::<4>(r)?;
        let (has, beta) = (r.bool()?, r.f64()?);
        if has != self.beta.is_some() {
            return Err(Error::Checkpoint {
                what:
                    "a calibrated tangential ratio where the calibration has none, or the reverse"
                        .into(),
            });
        }
        self.weights = weights;
        self.scale = scale;
        self.beta = has.then_some(beta);
        Ok(())
    }
}

/// Settings and state of the relaxed calibration.
///
/// Every [`Calibrator::every`] steps the coefficients `eta_c` of the contact law are
/// multiplied by `s (1 + w2c cos 2theta + w2s sin 2theta + w4c cos 4theta + w4s sin 4theta)`
/// and the four weights (plus `beta`, the tangential ratio, when enabled) are found by
/// Newton's method with a finite-difference Jacobian so that the relaxed Voigt matrix
/// `S` is isotropic: `S11 = S22`, `S13 = S23 = 0`, `S33 = (S11 - S12)/2` (and, with
/// `beta`, the lateral ratio `S12 / S11 = 1/3` of eq. 8 with `nu = 1/4`). The scale `s`
/// then matches the uniaxial response `16/15 eta` exactly (the tensor is homogeneous of
/// degree one in the coefficients). Weights are kept above a tenth by step halving.
///
/// With normal dashpots only the ratio `S12 / S11` is not a free parameter: non-affine
/// relaxation softens shear more than bulk, and the calibrated relaxed ratio stays above
/// 1/3 (the report gives it).
#[derive(Debug, Clone, PartialEq)]
pub struct Calibrator {
    eta: f64,
    every: usize,
    weights: [f64; 4],
    scale: f64,
    beta: Option<f64>,
    /// Largest Newton iterations per calibration (default 10).
    pub max_iterations: usize,
    /// Tolerance on the largest relative residual (default 1e-8).
    pub tolerance: f64,
}

/// What one calibration did.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct CalibrationReport {
    /// Newton iterations.
    pub iterations: usize,
    /// Largest relative residual at the end.
    pub residual: f64,
    /// Whether it reached the tolerance.
    pub converged: bool,
    /// Smallest per-contact factor `1 + w . h` at the end.
    pub min_factor: f64,
    /// Relaxed moduli after the calibration.
    pub relaxed: Moduli,
    /// The tangential ratio after the calibration (0 without tangential dashpots).
    pub beta: f64,
    /// Homogenisations (factorisations) spent.
    pub evaluations: usize,
}

/// Smallest admitted per-contact factor (both dimensions' calibrations).
pub(super) const MIN_FACTOR: f64 = 0.1;

/// The settings every relaxed calibration validates: a finite, positive target `eta` and
/// an interval of at least one step.
pub(super) fn check_target(eta: f64, every: usize) -> Result<()> {
    positive("target viscosity eta", eta)?;
    crate::error::at_least_one("calibration interval (steps)", every)?;
    Ok(())
}

impl Calibrator {
    /// Calibration to the uniaxial response `16/15 eta` (2D) every `every` steps, normal
    /// dashpots only.
    pub fn new(eta: f64, every: usize) -> Result<Self> {
        check_target(eta, every)?;
        Ok(Self {
            eta,
            every,
            weights: [0.0; 4],
            scale: 1.0,
            beta: None,
            max_iterations: 10,
            tolerance: 1e-8,
        })
    }

    /// Also calibrates the tangential ratio `beta` (starting value `beta0 >= 0`) to the
    /// lateral ratio 1/3.
    pub fn with_tangential(mut self, beta0: f64) -> Result<Self> {
        crate::error::nonnegative("initial tangential ratio", beta0)?;
        self.beta = Some(beta0);
        Ok(self)
    }

    /// Steps between calibrations.
    pub fn every(&self) -> usize {
        self.every
    }
    /// Current harmonic weights `(w2c, w2s, w4c, w4s)`.
    pub fn weights(&self) -> [f64; 4] {
        self.weights
    }
    /// Current scale `s`.
    pub fn scale(&self) -> f64 {
        self.scale
    }
    /// Current tangential ratio, when calibrated.
    pub fn beta(&self) -> Option<f64> {
        self.beta
    }

    /// The harmonic factor `1 + w . h'(n)` of weights `w` at unit direction `n`.
    #[inline]
    pub fn factor_with(w: &[f64; 4], n: DVec2) -> f64 {
        let h = harmonics(n);
        1.0 + w[0] * h[1] + w[1] * h[2] + w[2] * h[3] + w[3] * h[4]
    }

    /// The calibrated multiplier `s (1 + w . h'(n))` of a contact with unit normal `n`.
    #[inline]
    pub fn multiplier(&self, n: DVec2) -> f64 {
        self.scale * Self::factor_with(&self.weights, n)
    }

    fn factors(w: &[f64; 4], normals: &[DVec2], base: &[f64], out: &mut Vec<f64>) -> f64 {
        out.clear();
        let mut min = f64::INFINITY;
        for (b, n) in base.iter().zip(normals) {
            let f = Self::factor_with(w, *n);
            min = min.min(f);
            out.push(b * f);
        }
        min
    }

    /// Residuals of the relaxed Voigt matrix `s`.
    fn residuals(&self, s: &[[f64; 3]; 3]) -> [f64; 5] {
        let nrm = 0.5 * (s[0][0] + s[1][1]);
        [
            (s[0][0] - s[1][1]) / nrm,
            s[0][2] / nrm,
            s[1][2] / nrm,
            (s[2][2] - 0.5 * (s[0][0] - s[0][1])) / nrm,
            match self.beta {
                Some(_) => 0.5 * (s[0][1] / s[0][0] + s[1][0] / s[1][1]) - 1.0 / 3.0,
                None => 0.0,
            },
        ]
    }

    /// Calibrates on the configuration `asm` with the law's coefficients `base`.
    ///
    /// Errors: a singular damping system or Jacobian.
    pub fn calibrate(
        &mut self,
        sys: &mut DampingSystem,
        asm: &PeriodicAssembly,
        base: &[f64],
    ) -> Result<CalibrationReport> {
        let branches = asm.branches();
        let cell = CellParts::of(asm, &branches);
        self.calibrate_parts(sys, &cell, base)
    }

    fn calibrate_parts(
        &mut self,
        sys: &mut DampingSystem,
        cell: &CellParts<'_, D2>,
        base: &[f64],
    ) -> Result<CalibrationReport> {
        let np = if self.beta.is_some() { 5 } else { 4 };
        let mut buf = vec![];
        let mut evaluations = 0;
        let mut eval = |q: &[f64; 5],
                        buf: &mut Vec<f64>,
                        sys: &mut DampingSystem|
         -> Result<Option<([[f64; 3]; 3], f64)>> {
            let w = [q[0], q[1], q[2], q[3]];
            let min = Self::factors(&w, cell.parts.contacts.normals(), base, buf);
            if min <= 0.0 {
                // Some coefficient would not be positive: not a candidate.
                return Ok(None);
            }
            evaluations += 1;
            sys.assemble_factor_parts(&cell.parts, buf, if np == 5 { q[4] } else { 0.0 }, 0.0)?;
            let s = sys.relax()?;
            let h = Homogenised::<D2>::from_voigt(sys.d, s, cell.area);
            Ok(Some((h.relaxed_voigt, min)))
        };
        let mut q = [
            self.weights[0],
            self.weights[1],
            self.weights[2],
            self.weights[3],
            self.beta.unwrap_or(0.0),
        ];
        let (mut s, mut min) = match eval(&q, &mut buf, sys)? {
            Some(v) => v,
            None => {
                // The kept weights make some contact of the new configuration
                // non-positive: start again from uniform weights.
                q[..4].fill(0.0);
                eval(&q, &mut buf, sys)?.expect("uniform weights give positive factors")
            }
        };
        let mut r = self.residuals(&s);
        let norm = |r: &[f64; 5]| r.iter().take(np).fold(0.0f64, |m, v| m.max(v.abs()));
        let mut iterations = 0;
        while norm(&r) > self.tolerance && iterations < self.max_iterations {
            iterations += 1;
            // Finite-difference Jacobian.
            let mut jac = [[0.0; 6]; 6];
            for p in 0..np {
                let hstep = 1e-6 * (1.0 + q[p].abs());
                let mut qp = q;
                qp[p] += hstep;
                let (sp, _) = eval(&qp, &mut buf, sys)?.ok_or(Error::Singular {
                    system: "calibration Jacobian (a difference step leaves the positive factors)",
                })?;
                let rp = self.residuals(&sp);
                for k in 0..np {
                    jac[k][p] = (rp[k] - r[k]) / hstep;
                }
            }
            let mut rhs = [0.0; 6];
            for k in 0..np {
                rhs[k] = -r[k];
            }
            let dq = crate::tensor::solve_small(jac, rhs, np).ok_or(Error::Singular {
                system: "calibration Jacobian",
            })?;
            // Damped step: keep every factor above MIN_FACTOR and beta >= 0, and reduce
            // the residual.
            let mut t = 1.0;
            let mut accepted = false;
            for _ in 0..12 {
                let mut qn = q;
                for p in 0..np {
                    qn[p] += t * dq[p];
                }
                if np == 5 && qn[4] < 0.0 {
                    t *= 0.5;
                    continue;
                }
                let Some((sn, mn)) = eval(&qn, &mut buf, sys)? else {
                    t *= 0.5;
                    continue;
                };
                let rn = self.residuals(&sn);
                if mn >= MIN_FACTOR && norm(&rn) < norm(&r) {
                    q = qn;
                    s = sn;
                    r = rn;
                    min = mn;
                    accepted = true;
                    break;
                }
                t *= 0.5;
            }
            if !accepted {
                break;
            }
        }
        self.weights = [q[0], q[1], q[2], q[3]];
        if self.beta.is_some() {
            self.beta = Some(q[4]);
        }
        let t = crate::periodic::homogenise::tensor_from_voigt::<D2>(&s);
        let moduli = Moduli::of(&t)?;
        if !(moduli.uniaxial.is_finite() && moduli.uniaxial > 0.0) {
            // A configuration that cannot carry a uniaxial stress (a floppy network, or
            // an interior too little constrained): no positive scale reaches the target.
            return Err(Error::NonPositive {
                what: "relaxed uniaxial response of the configuration (calibration)",
                value: moduli.uniaxial,
            });
        }
        // The tensor is homogeneous of degree one in the coefficients.
        let target = 16.0 / 15.0 * self.eta;
        self.scale = target / moduli.uniaxial;
        let relaxed = Moduli::of(&t.scaled(self.scale))?;
        Ok(CalibrationReport {
            iterations,
            residual: norm(&r),
            converged: norm(&r) <= self.tolerance,
            min_factor: min,
            relaxed,
            beta: q[4] * (np == 5) as u8 as f64,
            evaluations,
        })
    }
}
