//! Exact isotropisation: per-contact weights that make the discrete 4th-order fabric
//! isotropic to round-off (model.md section 9).
//!
//! The affine tensor of a packing is `eta_ijkl = (1/A) sum_c eta_hat_c r_c^2 n_i n_j n_k n_l`
//! (eq. 4 as a Love-Weber sum). With `eta_hat_c = (2 m C / gamma) w_c / r_c^2` (eq. 6 with
//! `1/psi(theta_c)` replaced by a weight `w_c`) it is `(2 m C / (gamma A)) sum_c w_c n^4`.
//! A fully symmetric 4th-order tensor in 2D is fixed by the five moments
//! `sum_c w_c h(theta_c)`, `h = (1, cos 2theta, sin 2theta, cos 4theta, sin 4theta)`, and it
//! is isotropic exactly when the four harmonic moments vanish. Weights
//! `w(theta) = c0 + c2 cos 2theta + s2 sin 2theta + c4 cos 4theta + s4 sin 4theta`
//! therefore solve the 5x5 system `G a = t`, `G = sum_c k_c h_c h_c^T` (`k_c` optional
//! kernel weights), `t = (w_mean sum_c k_c, 0, 0, 0, 0)`. The mean weight `2 pi / Z` gives
//! `sum_c w_c = pi N`, which is what `1/psi` gives on average and makes the tensor eq. 7
//! with `C` of eq. 9.
//!
//! Where the packing lacks contacts in a sector, the solution goes negative there (a
//! negative dashpot injects energy). [`solve_isotropic_weights`] then clips the offending
//! contacts to a floor and re-solves for the others (an active set), which keeps the
//! tensor exactly isotropic whenever the remaining contacts allow it; the report says how
//! many were clipped and how far from isotropic the result is.

use crate::error::{Error, Result};
use crate::space::Vector;
use glam::{DVec2, DVec3};

/// The five harmonics `(1, cos 2theta, sin 2theta, cos 4theta, sin 4theta)` of a unit
/// direction `n = (cos theta, sin theta)`, computed without trigonometric calls.
#[inline]
pub fn harmonics(n: DVec2) -> [f64; 5] {
    let c2 = n.x * n.x - n.y * n.y;
    let s2 = 2.0 * n.x * n.y;
    [1.0, c2, s2, c2 * c2 - s2 * s2, 2.0 * c2 * s2]
}

/// A weight function `w(theta) = a . h(theta)` over the five harmonics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HarmonicWeights {
    /// `(c0, c2, s2, c4, s4)`.
    pub coeffs: [f64; 5],
}

impl HarmonicWeights {
    /// The constant weight `c0`.
    pub fn constant(c0: f64) -> Self {
        Self {
            coeffs: [c0, 0.0, 0.0, 0.0, 0.0],
        }
    }

    /// `w` at unit direction `n`.
    #[inline]
    pub fn at(&self, n: DVec2) -> f64 {
        let h = harmonics(n);
        self.coeffs.iter().zip(h).map(|(a, h)| a * h).sum()
    }
}

/// What to do with weights below the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum WeightPolicy {
    /// Refuse with [`Error::WeightsNotPositive`] when any weight of the unconstrained
    /// solution lies below `floor x mean weight`.
    Error {
        /// Fraction of the mean weight (`0 <= floor < 1`).
        floor: f64,
    },
    /// Clip weights below `floor x mean weight` to that value and re-solve for the others
    /// (active set, at most [`MAX_ACTIVE_SET`] rounds).
    Clip {
        /// Fraction of the mean weight (`0 < floor < 1`).
        floor: f64,
    },
}

impl Default for WeightPolicy {
    /// Clip at a tenth of the mean weight.
    fn default() -> Self {
        WeightPolicy::Clip { floor: 0.1 }
    }
}

impl WeightPolicy {
    /// The floor as a fraction of the mean weight, validated.
    ///
    /// Errors: outside `[0, 1)` (error policy) or `(0, 1)` (clip policy).
    pub fn floor(self) -> Result<f64> {
        let (f, min_ok) = match self {
            WeightPolicy::Error { floor } => (floor, floor >= 0.0),
            WeightPolicy::Clip { floor } => (floor, floor > 0.0),
        };
        if !(f.is_finite() && min_ok && f < 1.0) {
            return Err(Error::OutOfRange {
                what: "weight floor (fraction of the mean weight)",
                value: f,
                range: "[0, 1) (error policy), (0, 1) (clip policy)",
            });
        }
        Ok(f)
    }
}

/// Rounds of the active-set clipping.
pub const MAX_ACTIVE_SET: usize = 30;

/// What [`solve_isotropic_weights`] (or its 3D counterpart
/// [`solve_isotropic_weights_3d_into`]) did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WeightReport {
    /// The coefficients of the weight function of the unclipped contacts over the
    /// dimension's harmonics: in 2D the five of [`harmonics`] (entries 5 to 14 zero), in
    /// 3D the constant and the 14 of [`real_harmonics`](crate::fabric::real_harmonics).
    pub coefficients: [f64; 15],
    /// Contacts clipped to the floor.
    pub clipped: usize,
    /// Smallest weight of the unconstrained solution, over the mean weight (negative:
    /// exact isotropy would need negative dashpots).
    pub min_unconstrained: f64,
    /// Largest harmonic moment `|sum_c k_c w_c h_k(n_c)|, k >= 1` over `sum_c k_c w_c`
    /// after clipping: 0 (round-off) when the result is exactly isotropic.
    pub residual: f64,
}

impl WeightReport {
    /// The 2D weight function `w(theta) = a . h(theta)` (the first five coefficients).
    pub fn weights(&self) -> HarmonicWeights {
        let mut coeffs = [0.0; 5];
        coeffs.copy_from_slice(&self.coefficients[..5]);
        HarmonicWeights { coeffs }
    }
}

/// The 15 harmonics of a unit direction `n` in 3D: the constant 1 and the 14 real
/// spherical harmonics of degrees 2 and 4 ([`real_harmonics`](crate::fabric::real_harmonics)).
/// Their moments `sum_c w_c h(n_c)` fix a fully symmetric 4th-order tensor in 3D (15
/// independent components), which is isotropic exactly when the 14 non-constant moments
/// vanish.
#[inline]
pub fn harmonics_3d(n: DVec3) -> [f64; 15] {
    let y = crate::fabric::real_harmonics(n);
    let mut h = [1.0; 15];
    h[1..].copy_from_slice(&y);
    h
}

/// Solves a symmetric positive definite `K x K` system by Cholesky; `None` when not
/// positive definite (the directions do not span the `K` harmonics).
#[allow(clippy::needless_range_loop)]
pub(crate) fn cholesky<const K: usize>(mut g: [[f64; K]; K], mut b: [f64; K]) -> Option<[f64; K]> {
    let scale = (0..K).map(|i| g[i][i]).fold(0.0, f64::max);
    for j in 0..K {
        let mut d = g[j][j];
        for k in 0..j {
            d -= g[j][k] * g[j][k];
        }
        if d.is_nan() || d <= 1e-13 * scale {
            return None;
        }
        let d = d.sqrt();
        g[j][j] = d;
        for i in j + 1..K {
            let mut s = g[i][j];
            for k in 0..j {
                s -= g[i][k] * g[j][k];
            }
            g[i][j] = s / d;
        }
    }
    for i in 0..K {
        for k in 0..i {
            b[i] -= g[i][k] * b[k];
        }
        b[i] /= g[i][i];
    }
    for i in (0..K).rev() {
        for k in i + 1..K {
            b[i] -= g[k][i] * b[k];
        }
        b[i] /= g[i][i];
    }
    Some(b)
}

/// Exact isotropic weights for contact directions `normals` (unit vectors).
///
/// - `kernel`: optional non-negative weights `k_c` of the contacts in the moments (a local
///   kernel); `None` means 1 for all.
/// - `mean`: the mean weight `sum k_c w_c / sum k_c` (e.g. `2 pi / Z`).
/// - `ridge`: optional `lambda >= 0`: solves `(G + lambda tr(G)/5 I) a = t + lambda
///   tr(G)/5 a_iso`, pulling the weights toward the constant `mean` (local estimates over
///   few contacts); exactness is then traded for robustness.
///
/// Errors: empty input, non-finite or mismatched arguments, directions that do not span
/// the five harmonics ([`Error::Singular`]), or under
/// [`WeightPolicy::Error`] a weight below the floor ([`Error::WeightsNotPositive`]).
pub fn solve_isotropic_weights(
    normals: &[DVec2],
    kernel: Option<&[f64]>,
    mean: f64,
    ridge: Option<f64>,
    policy: WeightPolicy,
) -> Result<(WeightReport, Vec<f64>)> {
    let mut w = vec![0.0; normals.len()];
    let report = solve_isotropic_weights_into(normals, kernel, mean, ridge, policy, &mut w)?;
    Ok((report, w))
}

/// [`solve_isotropic_weights`] writing the per-contact weights into `w` (no allocation
/// besides the clipping mask).
pub fn solve_isotropic_weights_into(
    normals: &[DVec2],
    kernel: Option<&[f64]>,
    mean: f64,
    ridge: Option<f64>,
    policy: WeightPolicy,
    w: &mut [f64],
) -> Result<WeightReport> {
    weights_core::<DVec2, 5>(
        normals,
        harmonics,
        "harmonic moments of the contact directions (they do not span the 5 harmonics)",
        kernel,
        mean,
        ridge,
        policy,
        w,
    )
}

/// Exact isotropic weights in 3D: the weight function `w(n) = a . h(n)` over the 15
/// harmonics of [`harmonics_3d`] (the constant and the real spherical harmonics of
/// degrees 2 and 4) that makes `sum_c k_c w_c n n n n` isotropic, `G a = t` with the
/// 15 x 15 moment matrix `G = sum_c k_c h_c h_c^T` and `t = (w_mean sum_c k_c, 0, ...)`;
/// the same kernel, ridge, floor and active-set clipping as the 2D
/// [`solve_isotropic_weights`] (model.md section 9, with the mean weight `4 pi / Z`).
///
/// Errors: as in 2D; [`Error::Singular`] when the directions do not span the 15
/// harmonics (fewer than 15 distinct directions, or all in one plane).
pub fn solve_isotropic_weights_3d_into(
    normals: &[DVec3],
    kernel: Option<&[f64]>,
    mean: f64,
    ridge: Option<f64>,
    policy: WeightPolicy,
    w: &mut [f64],
) -> Result<WeightReport> {
    weights_core::<DVec3, 15>(
        normals,
        harmonics_3d,
        "harmonic moments of the contact directions (they do not span the 15 harmonics)",
        kernel,
        mean,
        ridge,
        policy,
        w,
    )
}

/// The weight system of either dimension over its `K` harmonics `harm` (module docs).
#[allow(clippy::needless_range_loop, clippy::too_many_arguments)]
fn weights_core<V: Vector, const K: usize>(
    normals: &[V],
    harm: impl Fn(V) -> [f64; K],
    singular: &'static str,
    kernel: Option<&[f64]>,
    mean: f64,
    ridge: Option<f64>,
    policy: WeightPolicy,
    w: &mut [f64],
) -> Result<WeightReport> {
    if normals.is_empty() {
        return Err(Error::Empty {
            what: "contact directions (isotropic weights)",
        });
    }
    crate::error::positive("mean weight", mean)?;
    crate::error::same_len("weights", w.len(), normals.len())?;
    if let Some(k) = kernel {
        crate::error::same_len("kernel weights", k.len(), normals.len())?;
        if let Some(&bad) = k.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return Err(Error::NonPositive {
                what: "kernel weight",
                value: bad,
            });
        }
    }
    let ridge = match ridge {
        Some(l) if !(l.is_finite() && l >= 0.0) => {
            return Err(Error::OutOfRange {
                what: "ridge parameter",
                value: l,
                range: "[0, inf)",
            })
        }
        r => r.unwrap_or(0.0),
    };
    let floor = policy.floor()? * mean;
    let kw = |c: usize| kernel.map_or(1.0, |k| k[c]);
    let hs = |c: usize| harm(normals[c]);
    let at = |a: &[f64; K], n: V| -> f64 { a.iter().zip(harm(n)).map(|(a, h)| a * h).sum() };
    let total: f64 = (0..normals.len()).map(kw).sum();
    if total.is_nan() || total <= 0.0 {
        return Err(Error::Empty {
            what: "contacts with positive kernel weight",
        });
    }
    let mut clipped = vec![false; normals.len()];
    let mut report = WeightReport::default();
    for round in 0..=MAX_ACTIVE_SET {
        // Moments of the free contacts and the fixed contribution of the clipped ones.
        let mut g = [[0.0; K]; K];
        let mut t = [0.0; K];
        t[0] = mean * total;
        for c in 0..normals.len() {
            let (k, h) = (kw(c), hs(c));
            if clipped[c] {
                for i in 0..K {
                    t[i] -= k * floor * h[i];
                }
            } else {
                for i in 0..K {
                    for j in 0..=i {
                        g[i][j] += k * h[i] * h[j];
                    }
                }
            }
        }
        let tr = (0..K).map(|i| g[i][i]).sum::<f64>() / K as f64;
        for i in 0..K {
            for j in i + 1..K {
                g[i][j] = g[j][i];
            }
            g[i][i] += ridge * tr;
        }
        t[0] += ridge * tr * mean;
        let Some(a) = cholesky(g, t) else {
            return Err(Error::Singular { system: singular });
        };
        let mut changed = false;
        let mut min = f64::INFINITY;
        for c in 0..normals.len() {
            let v = at(&a, normals[c]);
            min = min.min(v);
            if !clipped[c] && v < floor && kw(c) > 0.0 {
                clipped[c] = true;
                changed = true;
            }
        }
        if round == 0 {
            report.min_unconstrained = min / mean;
            if let (WeightPolicy::Error { .. }, true) = (policy, changed) {
                let (c, _) = (0..normals.len())
                    .map(|c| (c, at(&a, normals[c])))
                    .fold((0, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
                return Err(Error::WeightsNotPositive {
                    theta: normals[c].get(1).atan2(normals[c].get(0)),
                    ratio: min / mean,
                    floor: floor / mean,
                });
            }
        }
        report.coefficients[..K].copy_from_slice(&a);
        report.coefficients[K..].fill(0.0);
        if !changed {
            break;
        }
    }
    // Final weights and the residual anisotropy of the weighted moments.
    let mut a = [0.0; K];
    a.copy_from_slice(&report.coefficients[..K]);
    let mut m = [0.0; K];
    let mut n_clipped = 0;
    for c in 0..normals.len() {
        let v = if clipped[c] {
            n_clipped += 1;
            floor
        } else {
            at(&a, normals[c]).max(floor)
        };
        w[c] = v;
        let (k, h) = (kw(c), hs(c));
        for i in 0..K {
            m[i] += k * v * h[i];
        }
    }
    report.clipped = n_clipped;
    report.residual = (1..K).map(|i| m[i].abs()).fold(0.0, f64::max) / m[0];
    Ok(report)
}
