//! Relaxed calibration in 3D: spherical-harmonic weights that make the *relaxed* tensor
//! of a sphere assembly as isotropic as the per-contact coefficients can make it, scaled
//! to the target uniaxial response `eta` (eq. 8 with `nu = 1/4`).
//!
//! # The problem
//!
//! Each contact's coefficient is `s eta_k (1 + w . Y(n_k))`, `eta_k` the base law's
//! (eq. 9), `Y` the 14 real spherical harmonics of degrees 2 and 4
//! ([`crate::fabric::real_harmonics`]) and `w` the weights. The relaxed tensor `T(w)` of
//! the configuration (the periodic cell, or a bounded specimen's interior with its
//! surface layer held at the affine velocity) has 21 independent components in 3D. The
//! weights act on its fully symmetric part (15 components, which they would make
//! isotropic for the affine tensor, as [`crate::contact::Exact`] does); the 6 others come
//! from the non-affine relaxation alone. So, unlike the 2D [`super::Calibrator`] (4
//! weights, 4 conditions, Newton's method), the 3D calibration is a least-squares
//! problem: `w` minimises the Frobenius distance of `T(w)` to its nearest isotropic tensor
//! ([`crate::tensor::Tensor4::anisotropy`]), by Gauss-Newton.
//!
//! # The Jacobian
//!
//! The relaxed Voigt matrix is the dissipation of the minimising fluctuations,
//! `S_ab = sum_k c_k q_ka q_kb` (`q_ka` the relative normal velocity of contact `k` in
//! relaxed mode `a`, [`DampingSystem`]), so by the envelope theorem
//! `dS_ab / dw_p = sum_k eta_k Y_p(n_k) q_ka q_kb`: one factorisation and six solves give
//! `T` and its exact Jacobian (up to the `1e-9` regularisation of the diagonal), where a
//! finite-difference Jacobian would cost fourteen more factorisations.
//!
//! # Steps
//!
//! The Gauss-Newton step is damped (halved up to 12 times) so that every contact's factor
//! `1 + w . Y` stays above 0.1 and the residual decreases; the iteration stops at the
//! tolerance, at a stationary point (a step that no longer reduces the residual by a
//! relative `1e-6`) or after `max_iterations`. The scale `s` then sets the relaxed uniaxial
//! response along z to `eta` exactly (the tensor is homogeneous of degree one in the
//! coefficients). Normal dashpots only: the relaxed lateral ratio is not a free parameter
//! (the report gives it), as in 2D.
// Small fixed-size matrices read best with index loops.
#![allow(clippy::needless_range_loop)]

use super::calibrate::{check_target, CalibrationReport, CellCalibration, CellParts, MIN_FACTOR};
use super::cell::PeriodicAssembly;
use super::homogenise::{tensor_from_voigt, DampingSystem, Moduli};
use crate::error::{positive, Error, Result};
use crate::fabric::exact::cholesky;
use crate::fabric::real_harmonics;
use crate::space::{voigt_at, voigt_zero, D3};
use crate::tensor::Tensor4;
use glam::DVec3;

/// Number of weights: the real spherical harmonics of degrees 2 (5) and 4 (9).
const W: usize = 14;

/// Settings and state of the 3D relaxed calibration (module docs): 14 spherical-harmonic
/// weights by Gauss-Newton on the relaxed tensor's anisotropy, and a scale to the
/// uniaxial response `eta`.
#[derive(Debug, Clone, PartialEq)]
pub struct SphereCalibrator {
    eta: f64,
    every: usize,
    weights: [f64; W],
    scale: f64,
    max_iterations: usize,
    tolerance: f64,
}

impl SphereCalibrator {
    /// Calibration to the uniaxial response `eta` (Pa s; eq. 8 with `nu = 1/4` in 3D)
    /// every `every` law evaluations, at most 8 Gauss-Newton iterations, anisotropy
    /// tolerance `1e-6`.
    ///
    /// Errors: `eta` not finite and positive; `every == 0`.
    pub fn new(eta: f64, every: usize) -> Result<Self> {
        check_target(eta, every)?;
        Ok(Self {
            eta,
            every,
            weights: [0.0; W],
            scale: 1.0,
            max_iterations: 8,
            tolerance: 1e-6,
        })
    }

    /// Same, with at most `iterations` Gauss-Newton iterations per calibration (`>= 1`)
    /// and the anisotropy tolerance `tol` (`> 0`).
    pub fn with_iterations(mut self, iterations: usize, tol: f64) -> Result<Self> {
        crate::error::at_least_one("Gauss-Newton iterations", iterations)?;
        self.max_iterations = iterations;
        self.tolerance = positive("anisotropy tolerance", tol)?;
        Ok(self)
    }

    /// Current weights of the degree-2 (entries 0-4) and degree-4 (5-13) harmonics.
    pub fn weights(&self) -> [f64; W] {
        self.weights
    }

    /// Current scale `s`.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The harmonic factor `1 + w . Y(n)` at unit direction `n`.
    #[inline]
    pub fn factor_with(w: &[f64; W], n: DVec3) -> f64 {
        let y = real_harmonics(n);
        1.0 + w.iter().zip(y).map(|(a, b)| a * b).sum::<f64>()
    }

    /// Per-contact coefficients `base_k (1 + w . Y(n_k))` into `out`; the smallest factor.
    fn factors(w: &[f64; W], normals: &[DVec3], base: &[f64], out: &mut Vec<f64>) -> f64 {
        out.clear();
        let mut min = f64::INFINITY;
        for (b, n) in base.iter().zip(normals) {
            let f = Self::factor_with(w, *n);
            min = min.min(f);
            out.push(b * f);
        }
        min
    }

    /// The relaxed tensor (per unit volume) for weights `w`, `None` when some factor is
    /// not positive.
    fn relaxed(
        w: &[f64; W],
        sys: &mut DampingSystem<D3>,
        cell: &CellParts<'_, D3>,
        base: &[f64],
        buf: &mut Vec<f64>,
    ) -> Result<Option<(Tensor4<D3>, f64)>> {
        let min = Self::factors(w, cell.parts.contacts.normals(), base, buf);
        if min <= 0.0 {
            return Ok(None);
        }
        sys.assemble_factor_parts(&cell.parts, buf, 0.0, 0.0)?;
        let s = sys.relax()?;
        Ok(Some((
            tensor_from_voigt::<D3>(&s).scaled(1.0 / cell.area),
            min,
        )))
    }

    /// The deviation of `t` from its nearest isotropic tensor.
    fn deviation(t: &Tensor4<D3>) -> Tensor4<D3> {
        let iso = t.isotropic_part();
        let d = |i: usize, j: usize| f64::from(u8::from(i == j));
        Tensor4::from_fn(|i, j, k, l| {
            t[(i, j, k, l)]
                - (iso.lambda * d(i, j) * d(k, l)
                    + iso.mu_a * d(i, k) * d(j, l)
                    + iso.mu_b * d(i, l) * d(j, k))
        })
    }

    /// Calibrates on the periodic cell `asm` with the law's coefficients `base` (one per
    /// contact, N s/m), updating the weights and the scale.
    ///
    /// Errors: mismatched lengths, a coefficient that is not positive, a singular damping
    /// system or normal equations, a configuration without positive relaxed uniaxial
    /// response.
    pub fn calibrate(
        &mut self,
        sys: &mut DampingSystem<D3>,
        asm: &PeriodicAssembly<D3>,
        base: &[f64],
    ) -> Result<CalibrationReport> {
        let branches = asm.branches();
        let cell = CellParts::of(asm, &branches);
        crate::error::same_len("dashpot coefficients", base.len(), asm.contacts.len())?;
        self.calibrate_parts(sys, &cell, base)
    }

    fn calibrate_parts(
        &mut self,
        sys: &mut DampingSystem<D3>,
        cell: &CellParts<'_, D3>,
        base: &[f64],
    ) -> Result<CalibrationReport> {
        let mut buf = vec![];
        let mut rates = vec![];
        let mut evaluations = 0usize;
        let mut w = self.weights;
        let (mut t, mut min) = match Self::relaxed(&w, sys, cell, base, &mut buf)? {
            Some(v) => v,
            None => {
                // The kept weights make some contact of the new configuration non-positive:
                // start again from uniform weights.
                w = [0.0; W];
                Self::relaxed(&w, sys, cell, base, &mut buf)?
                    .expect("uniform weights give positive factors")
            }
        };
        evaluations += 1;
        let mut r = t.anisotropy();
        let mut iterations = 0;
        let mut stationary = false;
        while r > self.tolerance && iterations < self.max_iterations {
            iterations += 1;
            // Jacobian of the deviation (per unit volume) from the envelope theorem: the
            // system still holds the factorisation and solutions of `w`.
            sys.relaxed_normal_rates(&cell.parts, &mut rates);
            let normals = cell.parts.contacts.normals();
            let mut ds = [[[0.0; 6]; 6]; W];
            for k in 0..normals.len() {
                let y = real_harmonics(normals[k]);
                let q = &rates[6 * k..6 * k + 6];
                for a in 0..6 {
                    for b in a..6 {
                        let qq = base[k] * q[a] * q[b];
                        for p in 0..W {
                            ds[p][a][b] += y[p] * qq;
                        }
                    }
                }
            }
            let dev0 = Self::deviation(&t);
            let jac: Vec<Tensor4<D3>> = ds
                .iter()
                .map(|m| {
                    let mut v = voigt_zero::<D3>();
                    for a in 0..6 {
                        for b in 0..6 {
                            *voigt_at::<D3>(&mut v, a, b) = m[a.min(b)][a.max(b)] / cell.area;
                        }
                    }
                    Self::deviation(&tensor_from_voigt::<D3>(&v))
                })
                .collect();
            // Normal equations of min |dev0 + J dw|_F, with a ridge of 1e-12 of their scale.
            let mut g = [[0.0; W]; W];
            let mut rhs = [0.0; W];
            for p in 0..W {
                for q in p..W {
                    let v: f64 = Tensor4::<D3>::indices()
                        .map(|ix| jac[p][ix] * jac[q][ix])
                        .sum();
                    g[p][q] = v;
                    g[q][p] = v;
                }
                rhs[p] = -Tensor4::<D3>::indices()
                    .map(|ix| jac[p][ix] * dev0[ix])
                    .sum::<f64>();
            }
            let scale = (0..W).map(|p| g[p][p]).fold(0.0, f64::max);
            for p in 0..W {
                g[p][p] += 1e-12 * scale;
            }
            let dw = cholesky(g, rhs).ok_or(Error::Singular {
                system: "3D calibration normal equations",
            })?;
            let mut step = 1.0;
            let mut accepted = false;
            for _ in 0..12 {
                let mut wn = w;
                for p in 0..W {
                    wn[p] += step * dw[p];
                }
                let trial = Self::relaxed(&wn, sys, cell, base, &mut buf)?;
                if let Some((tn, mn)) = trial {
                    evaluations += 1;
                    let rn = tn.anisotropy();
                    if mn >= MIN_FACTOR && rn < r {
                        stationary = rn > r * (1.0 - 1e-6);
                        (w, t, r, min) = (wn, tn, rn, mn);
                        accepted = true;
                        break;
                    }
                }
                step *= 0.5;
            }
            if !accepted || stationary {
                // The system may hold a rejected trial's factorisation: the weights and
                // `t` are those of the last accepted one.
                stationary = true;
                break;
            }
        }
        self.weights = w;
        let moduli = Moduli::of(&t)?;
        if !(moduli.uniaxial.is_finite() && moduli.uniaxial > 0.0) {
            return Err(Error::NonPositive {
                what: "relaxed uniaxial response of the configuration (calibration)",
                value: moduli.uniaxial,
            });
        }
        // Eq. 8 with nu = 1/4: the uniaxial response is eta in 3D.
        self.scale = self.eta / moduli.uniaxial;
        let relaxed = Moduli::of(&t.scaled(self.scale))?;
        Ok(CalibrationReport {
            iterations,
            residual: r,
            converged: r <= self.tolerance || stationary,
            min_factor: min,
            relaxed,
            beta: 0.0,
            evaluations,
        })
    }
}

impl CellCalibration<D3> for SphereCalibrator {
    fn every(&self) -> usize {
        self.every
    }
    fn beta(&self) -> Option<f64> {
        None
    }
    fn multiplier(&self, n: DVec3) -> f64 {
        self.scale * Self::factor_with(&self.weights, n)
    }
    fn calibrate_cell(
        &mut self,
        sys: &mut DampingSystem<D3>,
        parts: &CellParts<'_, D3>,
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
    }
    fn restore_state(&mut self, r: &mut crate::checkpoint::StateReader<'_>) -> Result<()> {
        (self.weights, self.scale) = super::calibrate::read_weights::<W>(r)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::periodic_sphere_packing;
    use crate::scene::PackingParams;

    /// The envelope-theorem Jacobian `dS/dw_p = sum_k eta_k Y_p q_ka q_kb` against central
    /// differences of the relaxed Voigt matrix, and `S = sum_k c_k q_k q_k^T`.
    #[test]
    fn envelope_jacobian_matches_differences() {
        let asm = periodic_sphere_packing(&PackingParams {
            n: 120,
            phi: 0.66,
            seed: 3,
            stages: 10,
            sweeps: 100,
            ..PackingParams::default()
        })
        .unwrap();
        let base: Vec<f64> = (0..asm.contacts.len())
            .map(|k| 1.0 + 0.3 * ((k * 7919) % 13) as f64 / 13.0)
            .collect();
        let branches = asm.branches();
        let cell = CellParts {
            area: 1.0,
            ..CellParts::of(&asm, &branches)
        };
        let mut sys = DampingSystem::<D3>::default();
        let mut buf = vec![];
        let w0 = [0.05; W];
        let voigt = |w: &[f64; W], sys: &mut DampingSystem<D3>, buf: &mut Vec<f64>| {
            SphereCalibrator::factors(w, asm.contacts.normals(), &base, buf);
            sys.assemble_factor_parts(&cell.parts, buf, 0.0, 0.0)
                .unwrap();
            sys.relax().unwrap()
        };
        let s0 = voigt(&w0, &mut sys, &mut buf);
        let c = buf.clone();
        let mut q = vec![];
        sys.relaxed_normal_rates(&cell.parts, &mut q);
        let scale = s0[0][0];
        for a in 0..6 {
            for b in 0..6 {
                let sum: f64 = (0..c.len())
                    .map(|k| c[k] * q[6 * k + a] * q[6 * k + b])
                    .sum();
                assert!((sum - s0[a][b]).abs() < 1e-7 * scale, "S[{a}][{b}]");
            }
        }
        for p in [0, 4, 9, 13] {
            let h = 1e-5;
            let (mut wp, mut wm) = (w0, w0);
            wp[p] += h;
            wm[p] -= h;
            let sp = voigt(&wp, &mut sys, &mut buf);
            let sm = voigt(&wm, &mut sys, &mut buf);
            for a in 0..6 {
                for b in 0..6 {
                    let fd = (sp[a][b] - sm[a][b]) / (2.0 * h);
                    let an: f64 = (0..c.len())
                        .map(|k| {
                            base[k]
                                * real_harmonics(asm.contacts.normal[k])[p]
                                * q[6 * k + a]
                                * q[6 * k + b]
                        })
                        .sum();
                    assert!(
                        (fd - an).abs() < 1e-6 * scale,
                        "p {p} S[{a}][{b}]: {fd} {an}"
                    );
                }
            }
        }
    }
}
