//! The contact density of spheres, `psi(n)` in real spherical harmonics of even degree
//! (model.md section 6), and the sphere quadrature that makes eq. 4 analytic in 3D.
//!
//! # The series
//!
//! `psi(-n) = psi(n)` (a contact is seen from both particles), so only even degrees
//! appear. Truncated at degree `2K` (the order `K`, as in 2D where order `K` keeps the
//! harmonics up to `cos 2K theta`):
//!
//! `psi(n) = Z / (4 pi) (1 + sum_{l = 2, 4; |m| <= l} c_lm Y_lm(n))`,
//!
//! with `Y_lm` the orthonormal real spherical harmonics (`integral Y_lm Y_l'm' dOmega =
//! delta`), written as polynomials of the unit vector `n = (x, y, z)` ([`real_harmonics`]).
//! `integral psi dOmega = Z` whatever the `c_lm`, since every `Y_lm` of degree `l > 0`
//! integrates to zero.
//!
//! # The estimate
//!
//! The contacts' empirical density, each contact counted at `+n` and `-n`, is
//! `psi_N = Z / N sum_k delta(n - n_k)` (symmetrised); its projection on `Y_lm` is
//! `Z / N sum_k Y_lm(n_k)`, so the least-squares (orthogonal-projection) estimate is
//! `c_lm = 4 pi / N sum_k Y_lm(n_k)` ([`SphericalPsi::fit_unit_normals`]): one pass over
//! the normals, no system to solve (the 2D Fourier fit does the same).
//!
//! # The quadrature
//!
//! Eq. 4 integrates `n_i n_j n_k n_l` times `r^2 psi eta_hat`: a polynomial of degree 8 on
//! the sphere for the raw rule with a degree-4 `psi` (degree 4 with eq. 9, where `psi`
//! cancels). The product rule of 5 Gauss-Legendre nodes in `z = cos theta` (exact for
//! polynomials of degree 9 in `z`) and 10 equally spaced azimuths (exact for `e^{i m phi}`,
//! `|m| <= 9`) integrates every polynomial of degree `<= 9` on the sphere exactly: the
//! azimuthal sum removes every term with `m != 0`, and the `m = 0` terms are polynomials
//! of degree `<= 9` in `z`. 50 nodes, weights summing to `4 pi`.
//!
//! # Positivity
//!
//! A truncated series can dip below zero between the contacts' directions. Eq. 9 divides
//! by `psi`, so [`SphericalPsi::minimum`] finds the smallest value over the whole sphere
//! (a 24 x 48 grid over the upper hemisphere, which `psi(-n) = psi(n)` makes enough,
//! refined by a shrinking pattern search), not only at the quadrature nodes; the policy
//! ([`PsiPolicy`](crate::fabric::PsiPolicy)) is the 2D one with the isotropic value
//! `Z / (4 pi)`.

use super::psi::{ContactDensity, DensityEstimate};
use crate::error::{finite, positive, Error, Result};
use crate::space::D3;
use glam::DVec3;
use std::f64::consts::PI;

/// Number of harmonic coefficients of orders 0, 1 and 2 (degrees 0, 2 and 4): the
/// constant is fixed by `Z`; degree 2 has 5, degree 4 has 9.
const COEFFICIENTS: [usize; 3] = [0, 5, 14];

/// The orthonormal real spherical harmonics of degree 2 (`m = -2..=2`, entries 0-4) and
/// degree 4 (`m = -4..=4`, entries 5-13) at the unit vector `n`, as polynomials of its
/// components (`integral Y_lm Y_l'm' dOmega = delta_ll' delta_mm'` over the unit sphere).
pub fn real_harmonics(n: DVec3) -> [f64; 14] {
    let (x, y, z) = (n.x, n.y, n.z);
    let (x2, y2, z2) = (x * x, y * y, z * z);
    let c2a = 0.5 * (15.0 / PI).sqrt();
    let c20 = 0.25 * (5.0 / PI).sqrt();
    let c22 = 0.25 * (15.0 / PI).sqrt();
    let c44 = 0.75 * (35.0 / PI).sqrt();
    let c43 = 0.75 * (35.0 / (2.0 * PI)).sqrt();
    let c42 = 0.75 * (5.0 / PI).sqrt();
    let c41 = 0.75 * (5.0 / (2.0 * PI)).sqrt();
    let c40 = 3.0 / 16.0 * (1.0 / PI).sqrt();
    let c42c = 3.0 / 8.0 * (5.0 / PI).sqrt();
    let c44c = 3.0 / 16.0 * (35.0 / PI).sqrt();
    [
        c2a * x * y,
        c2a * y * z,
        c20 * (3.0 * z2 - 1.0),
        c2a * x * z,
        c22 * (x2 - y2),
        c44 * x * y * (x2 - y2),
        c43 * y * z * (3.0 * x2 - y2),
        c42 * x * y * (7.0 * z2 - 1.0),
        c41 * y * z * (7.0 * z2 - 3.0),
        c40 * (35.0 * z2 * z2 - 30.0 * z2 + 3.0),
        c41 * x * z * (7.0 * z2 - 3.0),
        c42c * (x2 - y2) * (7.0 * z2 - 1.0),
        c43 * x * z * (x2 - 3.0 * y2),
        c44c * (x2 * (x2 - 3.0 * y2) - y2 * (3.0 * x2 - y2)),
    ]
}

/// The 50-node product rule on the unit sphere (module docs), exact for every polynomial
/// of degree `<= 9` in `n`: 5 Gauss-Legendre nodes in `z`, 10 azimuths. Weights in
/// steradians, summing to `4 pi`.
pub fn sphere_rule() -> Vec<(DVec3, f64)> {
    const Z: [f64; 5] = [
        -0.906_179_845_938_664,
        -0.538_469_310_105_683_1,
        0.0,
        0.538_469_310_105_683_1,
        0.906_179_845_938_664,
    ];
    const W: [f64; 5] = [
        0.236_926_885_056_189_08,
        0.478_628_670_499_366_47,
        0.568_888_888_888_888_9,
        0.478_628_670_499_366_47,
        0.236_926_885_056_189_08,
    ];
    let m = 10;
    let dphi = 2.0 * PI / m as f64;
    let mut q = Vec::with_capacity(5 * m);
    for (z, w) in Z.iter().zip(W) {
        let s = (1.0 - z * z).sqrt();
        for j in 0..m {
            let phi = (j as f64 + 0.5) * dphi;
            q.push((DVec3::new(s * phi.cos(), s * phi.sin(), *z), w * dphi));
        }
    }
    q
}

/// A 3D contact density `psi(n) = Z / (4 pi) (1 + sum c_lm Y_lm(n))` of order `K <= 2`
/// (degrees up to `2K`; module docs): contacts per steradian.
#[derive(Debug, Clone, PartialEq)]
pub struct SphericalPsi {
    z: f64,
    order: usize,
    c: [f64; 14],
}

impl SphericalPsi {
    /// The largest order (degree 4).
    pub const MAX_ORDER: usize = 2;

    /// Checks an order: `0..=MAX_ORDER`, else [`Error::InvalidCount`].
    pub fn check_order(order: usize) -> Result<usize> {
        crate::error::at_most(
            "spherical-harmonic order of psi (degree 2 K)",
            order,
            Self::MAX_ORDER,
            "<= 2 (degrees 0, 2, 4)",
        )
    }

    /// The density of coordination `z` (finite, positive) with relative coefficients `c`
    /// of the harmonics of [`real_harmonics`]: none (order 0), 5 (degree 2: order 1) or 14
    /// (degrees 2 and 4: order 2).
    ///
    /// Errors: `z` not finite and positive, a non-finite coefficient, another count.
    /// Positivity is the evaluation policy's business, as in 2D.
    pub fn new(z: f64, c: &[f64]) -> Result<Self> {
        positive("coordination number Z", z)?;
        let order =
            COEFFICIENTS
                .iter()
                .position(|&k| k == c.len())
                .ok_or(Error::LengthMismatch {
                    what: "spherical-harmonic coefficients c_lm (0, 5 or 14)",
                    got: c.len(),
                    expected: 14,
                })?;
        let mut all = [0.0; 14];
        for (a, &v) in all.iter_mut().zip(c) {
            *a = finite("spherical-harmonic coefficient of psi", v)?;
        }
        Ok(Self { z, order, c: all })
    }

    /// The isotropic density `Z / (4 pi)` (order 0).
    pub fn isotropic(z: f64) -> Result<Self> {
        Self::new(z, &[])
    }

    /// The orthogonal-projection estimate of order `order` from unit normals (module
    /// docs): `c_lm = 4 pi / N sum_k Y_lm(n_k)`. The normals must have unit length (as a
    /// contact list's do).
    ///
    /// Errors: no normals, a non-finite normal, an order above [`Self::MAX_ORDER`], `z`
    /// not finite and positive.
    pub fn fit_unit_normals(normals: &[DVec3], order: usize, z: f64) -> Result<Self> {
        let mut p = Self::isotropic(z)?;
        p.refit_unit_normals(normals, order, z)?;
        Ok(p)
    }

    /// [`Self::fit_unit_normals`] into `self`.
    pub fn refit_unit_normals(&mut self, normals: &[DVec3], order: usize, z: f64) -> Result<()> {
        Self::check_order(order)?;
        positive("coordination number Z", z)?;
        if normals.is_empty() {
            return Err(Error::Empty {
                what: "contact directions",
            });
        }
        let k = COEFFICIENTS[order];
        let mut c = [0.0; 14];
        for n in normals {
            if !n.is_finite() {
                return Err(Error::NonFinite {
                    what: "contact normal (psi estimate)",
                    value: f64::NAN,
                });
            }
            if k > 0 {
                let y = real_harmonics(*n);
                for (a, v) in c.iter_mut().zip(&y[..k]) {
                    *a += v;
                }
            }
        }
        let s = 4.0 * PI / normals.len() as f64;
        c.iter_mut().for_each(|a| *a *= s);
        *self = Self { z, order, c };
        Ok(())
    }

    /// The order `K` (degrees up to `2 K`).
    pub fn order(&self) -> usize {
        self.order
    }

    /// Coordination number `Z`.
    pub fn z(&self) -> f64 {
        self.z
    }

    /// The relative coefficients `c_lm` in the order of [`real_harmonics`] (0, 5 or 14).
    pub fn coefficients(&self) -> &[f64] {
        &self.c[..COEFFICIENTS[self.order]]
    }

    /// `psi(n)` at the unit direction `n` (contacts per steradian).
    pub fn value_at(&self, n: DVec3) -> f64 {
        let k = COEFFICIENTS[self.order];
        let mut s = 1.0;
        if k > 0 {
            let y = real_harmonics(n);
            for (c, v) in self.c[..k].iter().zip(&y[..k]) {
                s += c * v;
            }
        }
        self.z / (4.0 * PI) * s
    }

    /// The smallest value of `psi` over the unit sphere and a direction where it lies
    /// (module docs: grid, then a shrinking pattern search in the polar angles).
    pub fn minimum(&self) -> (DVec3, f64) {
        if self.order == 0 {
            return (DVec3::Z, self.value_at(DVec3::Z));
        }
        let dir = |t: f64, p: f64| DVec3::new(t.sin() * p.cos(), t.sin() * p.sin(), t.cos());
        let (nt, np) = (24, 48);
        let (ht, hp) = (0.5 * PI / nt as f64, 2.0 * PI / np as f64);
        let (mut bt, mut bp) = (0.0, 0.0);
        let mut best = self.value_at(DVec3::Z);
        for i in 1..=nt {
            for j in 0..np {
                let (t, p) = (i as f64 * ht, j as f64 * hp);
                let v = self.value_at(dir(t, p));
                if v < best {
                    (best, bt, bp) = (v, t, p);
                }
            }
        }
        let (mut st, mut sp) = (ht, hp);
        for _ in 0..60 {
            let (mut nt, mut np_) = (bt, bp);
            for dt in [-1.0, 0.0, 1.0] {
                for dp in [-1.0, 0.0, 1.0] {
                    let (t, p) = (bt + dt * st, bp + dp * sp);
                    let v = self.value_at(dir(t, p));
                    if v < best {
                        (best, nt, np_) = (v, t, p);
                    }
                }
            }
            if (nt, np_) == (bt, bp) {
                st *= 0.5;
                sp *= 0.5;
            }
            (bt, bp) = (nt, np_);
        }
        (dir(bt, bp), best)
    }
}

impl ContactDensity<D3> for SphericalPsi {
    fn coordination(&self) -> f64 {
        self.z
    }
    fn density(&self, n: DVec3) -> f64 {
        self.value_at(n)
    }
    fn quadrature(&self) -> Vec<(DVec3, f64)> {
        sphere_rule()
    }
    fn minimum_density(&self) -> Option<(DVec3, f64)> {
        Some(self.minimum())
    }
}

impl DensityEstimate<D3> for SphericalPsi {
    fn fit_unit_normals(normals: &[DVec3], order: usize, z: f64) -> Result<Self> {
        SphericalPsi::fit_unit_normals(normals, order, z)
    }
    fn refit_unit_normals(&mut self, normals: &[DVec3], order: usize, z: f64) -> Result<()> {
        SphericalPsi::refit_unit_normals(self, normals, order, z)
    }
    #[inline]
    fn estimate(&self, n: DVec3) -> f64 {
        self.value_at(n)
    }
}

/// Steinhardt's global bond order `Q_l = sqrt(4 pi / (2l + 1) sum_m |<Y_lm>|^2)` of the
/// bond directions `normals` (unit vectors; `<.>` the mean over the bonds): rotation
/// invariant, 0.575 for the 12 bonds of an FCC crystal at `l = 6`, about `1/sqrt(N)`
/// for `N` random directions. Computed in one pass with the associated Legendre
/// recurrences (any `l`; 6 is the usual crystallinity measure).
///
/// Errors: no normals, a non-finite one.
#[allow(clippy::needless_range_loop)]
pub fn bond_order(normals: &[DVec3], l: usize) -> Result<f64> {
    if normals.is_empty() {
        return Err(Error::Empty {
            what: "bond directions (bond order)",
        });
    }
    // re/im of sum_k P_l^m(z_k) e^{i m phi_k}, m = 0..=l.
    let mut re = vec![0.0; l + 1];
    let mut im = vec![0.0; l + 1];
    let mut p = vec![0.0; l + 1];
    for n in normals {
        if !n.is_finite() {
            return Err(Error::NonFinite {
                what: "bond direction (bond order)",
                value: f64::NAN,
            });
        }
        let z = n.z.clamp(-1.0, 1.0);
        let s = (1.0 - z * z).max(0.0).sqrt();
        let phi = n.y.atan2(n.x);
        // P_l^m(z) for every m by the recurrences in l at fixed m.
        let mut pmm = 1.0;
        for m in 0..=l {
            if m > 0 {
                pmm *= (2 * m - 1) as f64 * s;
            }
            let mut a = pmm;
            if l > m {
                let mut b = a;
                a = z * (2 * m + 1) as f64 * pmm;
                for k in m + 2..=l {
                    let c = ((2 * k - 1) as f64 * z * a - (k + m - 1) as f64 * b) / (k - m) as f64;
                    b = a;
                    a = c;
                }
            }
            p[m] = a;
        }
        for m in 0..=l {
            let t = m as f64 * phi;
            re[m] += p[m] * t.cos();
            im[m] += p[m] * t.sin();
        }
    }
    let nb = normals.len() as f64;
    let mut sum = 0.0;
    let mut fact = 1.0; // (l - m)! / (l + m)!
    for m in 0..=l {
        if m > 0 {
            fact /= ((l + m) * (l - m + 1)) as f64;
        }
        let norm2 = (2 * l + 1) as f64 / (4.0 * PI) * fact;
        let q2 = norm2 * (re[m] * re[m] + im[m] * im[m]) / (nb * nb);
        sum += if m == 0 { q2 } else { 2.0 * q2 };
    }
    Ok((4.0 * PI / (2 * l + 1) as f64 * sum).sqrt())
}
