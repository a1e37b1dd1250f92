//! Local estimates of `psi` and `gamma` (the paper's open problem): kernel averages over a
//! radius `R` around each particle instead of whole-assembly values.
// Small fixed-size matrices read best with index loops.
#![allow(clippy::needless_range_loop)]

use super::law::{AssemblyState, ContactGeometry, ContactLaw, Needs};
use crate::error::{positive, Error, Result};
use crate::fabric::{dashpot_eq9_mass, harmonics, PsiPolicy, WeightPolicy};
use crate::grid::CellGrid;
use crate::measure::Extent;
use crate::space::D2;
use glam::DVec2;
use std::f64::consts::PI;

/// The 2D Lucy kernel of support `h`: `W(s) = 5 / (pi h^2) (1 + 3 s/h)(1 - s/h)^3` for
/// `s < h`, zero beyond; `integral W dA = 1`.
#[inline]
pub fn lucy(s: f64, h: f64) -> f64 {
    if s >= h {
        return 0.0;
    }
    let q = s / h;
    5.0 / (PI * h * h) * (1.0 + 3.0 * q) * (1.0 - q).powi(3)
}

/// Integral of the Lucy kernel centred at `x` over the part of its disk inside the
/// rectangle `[lo, hi]` (midpoint rule, 16 radial x 48 angular cells; 1 when the disk
/// lies inside).
pub fn lucy_inside(x: DVec2, h: f64, lo: DVec2, hi: DVec2) -> f64 {
    if x.x - h >= lo.x && x.x + h <= hi.x && x.y - h >= lo.y && x.y + h <= hi.y {
        return 1.0;
    }
    const NR: usize = 16;
    const NT: usize = 48;
    let mut sum = 0.0;
    for ir in 0..NR {
        let s = (ir as f64 + 0.5) * h / NR as f64;
        let ring = lucy(s, h) * s * (h / NR as f64) * (2.0 * PI / NT as f64);
        for it in 0..NT {
            let t = (it as f64 + 0.5) * 2.0 * PI / NT as f64;
            let p = x + DVec2::new(t.cos(), t.sin()) * s;
            if p.x >= lo.x && p.x <= hi.x && p.y >= lo.y && p.y <= hi.y {
                sum += ring;
            }
        }
    }
    sum
}

/// Which local quantity replaces `1/psi(theta_c)`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum LocalVariant {
    /// A local Fourier estimate of order 2 around each particle: kernel-weighted
    /// harmonics 2 and 4 of the contact directions, `Z_p = 2 sum_c W_c / sum_q W_q`.
    Fourier {
        /// Positivity policy of the local estimate.
        policy: PsiPolicy,
    },
    /// Local exact weights: the 5x5 system with the kernel weights of the contacts around
    /// each particle, pulled toward the isotropic weight by a ridge `lambda` (relative to
    /// the mean diagonal of the local moment matrix).
    Exact {
        /// Ridge parameter `lambda >= 0`.
        ridge: f64,
        /// Floor and policy of the local weights.
        policy: WeightPolicy,
    },
}

/// Eq. 9 with local `psi` and `gamma`: for contact `c` between `i` and `j`,
/// `eta_hat = 2 m C / (r^2 psi_c gamma_c)` with `psi_c = (psi_i(theta_c) + psi_j(theta_c))/2`
/// and `gamma_c = (gamma_i + gamma_j)/2`, the particles' kernel estimates over a radius
/// `R` (a Lucy kernel of support `R` mean diameters; contacts sit at their midpoints).
///
/// The local density is boundary-aware: `gamma_p = sum_q m_q W(x_q - x_p) / integral W`
/// over the part of the kernel inside the specimen envelope, so a particle at the free
/// surface is not seen as half as dense. `Z_p` and the harmonics are ratios of kernel
/// sums and need no such correction. The [`LocalVariant::Exact`] variant replaces
/// `1/psi_p` by local exact weights with a ridge toward the isotropic weight.
///
/// An option, not a default: docs/beyond.md measures whether it helps.
#[derive(Debug, Clone, PartialEq)]
pub struct Local {
    eta: f64,
    radius: f64,
    variant: LocalVariant,
    r_floor: f64,
}

impl Local {
    /// Local Fourier estimates over `radius` diameters, floored at a tenth of the local
    /// isotropic density (a local estimate over a few dozen contacts dips below zero in
    /// sparse directions: on the paper specimen at `R = 3`).
    pub fn fourier(eta: f64, radius: f64) -> Result<Self> {
        Self::with_variant(
            eta,
            radius,
            LocalVariant::Fourier {
                policy: PsiPolicy::Floor(0.1),
            },
        )
    }

    /// Local exact weights over `radius` diameters with ridge `ridge`, clipped at 0.1 of
    /// the mean.
    pub fn exact(eta: f64, radius: f64, ridge: f64) -> Result<Self> {
        Self::with_variant(
            eta,
            radius,
            LocalVariant::Exact {
                ridge,
                policy: WeightPolicy::default(),
            },
        )
    }

    /// Any variant.
    pub fn with_variant(eta: f64, radius: f64, variant: LocalVariant) -> Result<Self> {
        positive("target viscosity eta", eta)?;
        positive("kernel radius R (diameters)", radius)?;
        if let LocalVariant::Exact { ridge, policy } = variant {
            policy.floor()?;
            crate::error::nonnegative("ridge parameter", ridge)?;
        }
        if let LocalVariant::Fourier { policy } = variant {
            policy.validate()?;
        }
        Ok(Self {
            eta,
            radius,
            variant,
            r_floor: 0.05,
        })
    }

    /// Same, with another floor on `r` ([`check_r_floor`](super::check_r_floor)).
    pub fn with_r_floor(mut self, f: f64) -> Result<Self> {
        self.r_floor = super::law::check_r_floor(f)?;
        Ok(self)
    }

    /// Target viscosity `eta` (Pa s).
    pub fn eta(&self) -> f64 {
        self.eta
    }
    /// Kernel support `R` in mean particle diameters.
    pub fn radius(&self) -> f64 {
        self.radius
    }
    /// Local estimate.
    pub fn variant(&self) -> LocalVariant {
        self.variant
    }
    /// Floor on `r` as a fraction of the touching distance (default 0.05).
    pub fn r_floor(&self) -> f64 {
        self.r_floor
    }
}

/// Per-particle kernel sums.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    mass: f64,
    count: f64,
    contacts: f64,
    h: [f64; 5],
    g: [[f64; 5]; 5],
}

impl ContactLaw for Local {
    fn name(&self) -> &'static str {
        match self.variant {
            LocalVariant::Fourier { .. } => "local",
            LocalVariant::Exact { .. } => "local-exact",
        }
    }
    fn needs(&self) -> Needs {
        Needs::NONE
    }
    fn dashpots(
        &self,
        g: ContactGeometry<'_>,
        state: &AssemblyState,
        eta_hat: &mut [f64],
    ) -> Result<()> {
        let (x, radii, masses) = (g.positions, g.radii, g.masses);
        let n = x.len();
        let nc = g.normals.len();
        if nc == 0 {
            return Ok(());
        }
        let mean_d = 2.0 * radii.iter().sum::<f64>() / n as f64;
        let h = self.radius * mean_d;
        let exact = matches!(self.variant, LocalVariant::Exact { .. });
        // Particles and contact midpoints in one point set.
        let mut pts: Vec<DVec2> = Vec::with_capacity(n + nc);
        pts.extend_from_slice(x);
        for c in 0..nc {
            pts.push(0.5 * (x[g.first[c] as usize] + x[g.second[c] as usize]));
        }
        let mut sums = vec![Sums::default(); n];
        let w0 = lucy(0.0, h);
        for (p, s) in sums.iter_mut().enumerate() {
            s.mass = masses[p] * w0;
            s.count = w0;
        }
        let hs: Vec<[f64; 5]> = g.normals.iter().map(|&v| harmonics(v)).collect();
        let add_contact = |s: &mut Sums, c: usize, w: f64| {
            s.contacts += w;
            for k in 0..5 {
                s.h[k] += w * hs[c][k];
            }
            if exact {
                for a in 0..5 {
                    for b in 0..=a {
                        s.g[a][b] += w * hs[c][a] * hs[c][b];
                    }
                }
            }
        };
        let grid = CellGrid::<crate::D2>::build(&pts, h);
        grid.for_each_pair(&pts, |a, b, d2| {
            let (p, q) = (a.min(b), a.max(b));
            if p >= n {
                return; // two midpoints
            }
            let w = lucy(d2.sqrt(), h);
            if w == 0.0 {
                return;
            }
            if q < n {
                sums[p].mass += masses[q] * w;
                sums[p].count += w;
                sums[q].mass += masses[p] * w;
                sums[q].count += w;
            } else {
                add_contact(&mut sums[p], q - n, w);
            }
        });
        // A contact is always in its own particles' kernels (midpoint at ~a < R).
        let ext = Extent::of(x, radii);
        let two_pi = 2.0 * PI;
        // Per-particle local density and either psi coefficients or exact weights.
        let mut gamma = vec![0.0; n];
        let mut coef = vec![[0.0; 5]; n];
        for (p, s) in sums.iter().enumerate() {
            let inside = lucy_inside(x[p], h, ext.lo, ext.hi);
            gamma[p] = s.mass / inside;
            if s.contacts <= 0.0 {
                continue; // a rattler far from everything: no contact uses it
            }
            let z = 2.0 * s.contacts / s.count;
            match self.variant {
                LocalVariant::Fourier { .. } => {
                    // psi_p(theta) = Z/(2 pi) (1 + sum 2 <h_k> h_k).
                    let iso = z / two_pi;
                    coef[p] = [
                        iso,
                        iso * 2.0 * s.h[1] / s.contacts,
                        iso * 2.0 * s.h[2] / s.contacts,
                        iso * 2.0 * s.h[3] / s.contacts,
                        iso * 2.0 * s.h[4] / s.contacts,
                    ];
                }
                LocalVariant::Exact { ridge, .. } => {
                    coef[p] = local_exact(&s.g, s.contacts, two_pi / z, ridge);
                }
            }
        }
        let k = dashpot_eq9_mass::<D2>(state.mean_mass, self.eta, 1.0, 1.0, 1.0)?;
        for c in 0..nc {
            let (i, j) = (g.first[c] as usize, g.second[c] as usize);
            let hc = &hs[c];
            let val = |p: usize| coef[p].iter().zip(hc).map(|(a, b)| a * b).sum::<f64>();
            let (vi, vj) = (val(i), val(j));
            let gc = 0.5 * (gamma[i] + gamma[j]);
            let r = g.lengths[c].max(self.r_floor * g.touching[c]);
            let inv_psi = match self.variant {
                LocalVariant::Fourier { policy } => {
                    let iso = 0.5 * (coef[i][0] + coef[j][0]);
                    let p = policy.apply(0.5 * (vi + vj), iso, || {
                        g.normals[c].y.atan2(g.normals[c].x)
                    })?;
                    1.0 / p
                }
                LocalVariant::Exact { policy, .. } => {
                    let mean = 0.5 * (coef[i][0] + coef[j][0]);
                    let w = 0.5 * (vi + vj);
                    let floor = policy.floor()?;
                    if w < floor * mean {
                        if let WeightPolicy::Error { .. } = policy {
                            return Err(Error::WeightsNotPositive {
                                theta: g.normals[c].y.atan2(g.normals[c].x),
                                ratio: w / mean,
                                floor,
                            });
                        }
                        floor * mean
                    } else {
                        w
                    }
                }
            };
            eta_hat[c] = k * inv_psi / (r * r * gc);
        }
        Ok(())
    }
}

/// Local exact weights from a kernel-weighted moment matrix (lower triangle) with total
/// kernel weight `total`, mean weight `mean` and ridge `ridge`; falls back to the
/// isotropic weight when the local contacts do not span the five harmonics.
fn local_exact(g: &[[f64; 5]; 5], total: f64, mean: f64, ridge: f64) -> [f64; 5] {
    let mut m = [[0.0; 6]; 6];
    let tr = (0..5).map(|i| g[i][i]).sum::<f64>() / 5.0;
    for a in 0..5 {
        for b in 0..=a {
            m[a][b] = g[a][b];
            m[b][a] = g[a][b];
        }
        m[a][a] += ridge * tr;
    }
    let mut rhs = [0.0; 6];
    rhs[0] = mean * total + ridge * tr * mean;
    match crate::tensor::solve_small(m, rhs, 5) {
        Some(x) if x.iter().all(|v| v.is_finite()) => [x[0], x[1], x[2], x[3], x[4]],
        _ => [mean, 0.0, 0.0, 0.0, 0.0],
    }
}

/// serde (feature `serde`): the law's settings; deserialising runs its constructors'
/// checks.
#[cfg(feature = "serde")]
mod serde_impl {
    use super::*;
    use crate::error::serde_via;
    use serde::{Deserialize, Serialize};

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct LocalFields {
        eta: f64,
        radius: f64,
        variant: LocalVariant,
        r_floor: f64,
    }
    serde_via!(Local, via LocalFields,
        |l| LocalFields { eta: l.eta, radius: l.radius, variant: l.variant, r_floor: l.r_floor },
        |f| Local::with_variant(f.eta, f.radius, f.variant)?.with_r_floor(f.r_floor));
}
