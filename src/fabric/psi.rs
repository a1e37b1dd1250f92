//! The contact density function `psi` (model.md section 2) and its positivity policy.

use crate::error::{finite, positive, Error, Result};
use crate::space::{Space, D2};
use glam::DVec2;
use std::f64::consts::PI;

/// A contact density: contacts per unit solid angle around a representative particle
/// (per radian in 2D), `integral psi dOmega = Z`, `psi(-n) = psi(n)`.
///
/// Implemented by [`FourierPsi`] in 2D; a 3D density (spherical harmonics) implements the
/// same trait, and [`eq4_analytic`](crate::fabric::eq4_analytic) works with either.
pub trait ContactDensity<S: Space> {
    /// Mean coordination number `Z = integral psi dOmega`.
    fn coordination(&self) -> f64;

    /// The estimate at unit direction `n`, as is (it may be negative for a truncated
    /// series; see [`ContactDensity::density_checked`]).
    fn density(&self, n: S::Vector) -> f64;

    /// The density at `n` after the caller's positivity policy: the value itself if it is
    /// positive, otherwise an error ([`PsiPolicy::Error`]) or the floor
    /// ([`PsiPolicy::Floor`]). A floor also lifts positive values that lie below it.
    fn density_checked(&self, n: S::Vector, policy: PsiPolicy) -> Result<f64> {
        let v = self.density(n);
        let iso = self.coordination() / S::TOTAL_SOLID_ANGLE;
        policy.apply(v, iso, || direction_angle::<S>(n))
    }

    /// Quadrature directions `n_q` and weights `w_q` (solid angle, sum = total solid
    /// angle) such that `sum_q w_q f(n_q)` is exact for `f = psi * (polynomial of degree 4
    /// in n)`: every integrand of eq. 4 with the raw or corrected dashpot rule.
    fn quadrature(&self) -> Vec<(S::Vector, f64)>;

    /// The smallest value of the density over all directions and where it lies, for
    /// densities that can find it (default: `None`, unknown). Used by
    /// [`eq4_analytic`](crate::fabric::eq4_analytic) so that the error policy refuses a
    /// density that is negative between the quadrature nodes, not only at them.
    fn minimum_density(&self) -> Option<(S::Vector, f64)> {
        None
    }
}

/// Polar angle of the first two components (used to name a direction in errors).
fn direction_angle<S: Space>(n: S::Vector) -> f64 {
    S::component(n, 1).atan2(S::component(n, 0))
}

/// What to do where a `psi` estimate is not positive (model.md section 7: eq. 9 divides
/// by `psi`, and a zero or negative value makes a dashpot infinite or negative).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum PsiPolicy {
    /// Refuse: [`Error::PsiNotPositive`] names the direction and the value.
    Error,
    /// Clamp from below: `psi >= f * Z / Omega` (`Omega = 2 pi` in 2D), `0 < f <= 1`,
    /// i.e. never less than the fraction `f` of the isotropic density.
    Floor(f64),
}

impl Default for PsiPolicy {
    /// The error policy: nothing is changed silently.
    fn default() -> Self {
        PsiPolicy::Error
    }
}

impl PsiPolicy {
    /// Checks the policy's own parameter.
    pub fn validate(self) -> Result<Self> {
        if let PsiPolicy::Floor(f) = self {
            if !(f > 0.0 && f <= 1.0) {
                return Err(Error::OutOfRange {
                    what: "psi floor fraction f",
                    value: f,
                    range: "(0, 1]",
                });
            }
        }
        Ok(self)
    }

    /// Applies the policy to an estimate `value` whose isotropic level is `iso`
    /// (`Z / Omega`); `theta` names the direction for the error.
    pub fn apply(self, value: f64, iso: f64, theta: impl FnOnce() -> f64) -> Result<f64> {
        match self.validate()? {
            PsiPolicy::Error => {
                if value > 0.0 && value.is_finite() {
                    Ok(value)
                } else {
                    Err(Error::PsiNotPositive {
                        theta: theta(),
                        value,
                    })
                }
            }
            PsiPolicy::Floor(f) => {
                finite("psi estimate", value)?;
                Ok(value.max(f * iso))
            }
        }
    }
}

/// 2D contact density as an even Fourier series (Rothenburg & Bathurst 1989):
///
/// `psi(theta) = Z/(2 pi) (1 + sum_{k=1..K} a_k cos 2k theta + b_k sin 2k theta)`
///
/// (contacts per radian). Order `K = 2` (harmonics 2 and 4) is the default and the
/// consistent choice for eq. 4, which sees only harmonics 0, 2 and 4 (model.md section 9).
#[derive(Debug, Clone, PartialEq)]
pub struct FourierPsi {
    z: f64,
    a: Vec<f64>,
    b: Vec<f64>,
}

impl FourierPsi {
    /// Default order `K`: harmonics 2 and 4.
    pub const DEFAULT_ORDER: usize = 2;
    /// Largest order a fit accepts (harmonic 128): far beyond what eq. 4 sees (4) and
    /// what a few thousand contact directions resolve, small enough that a typo cannot
    /// ask for an allocation the machine does not have.
    pub const MAX_ORDER: usize = 64;

    /// Checks a Fourier order against [`Self::MAX_ORDER`].
    pub fn check_order(order: usize) -> Result<usize> {
        crate::error::at_most(
            "Fourier order K of psi",
            order,
            Self::MAX_ORDER,
            "<= FourierPsi::MAX_ORDER (64)",
        )
    }

    /// From coefficients: `a[k-1]`, `b[k-1]` multiply `cos 2k theta`, `sin 2k theta`.
    ///
    /// Errors: `z` not finite and positive, a non-finite coefficient, `a` and `b` of
    /// different lengths. Positivity is not required here; it is the evaluation policy's
    /// business ([`PsiPolicy`]).
    pub fn new(z: f64, a: Vec<f64>, b: Vec<f64>) -> Result<Self> {
        positive("coordination number Z", z)?;
        if a.len() != b.len() {
            return Err(Error::LengthMismatch {
                what: "sine coefficients b_k",
                got: b.len(),
                expected: a.len(),
            });
        }
        for &c in a.iter().chain(b.iter()) {
            finite("Fourier coefficient of psi", c)?;
        }
        Ok(Self { z, a, b })
    }

    /// The isotropic density `Z / (2 pi)` (order 0).
    pub fn isotropic(z: f64) -> Result<Self> {
        Self::new(z, vec![], vec![])
    }

    /// Least-squares (= moment) fit of order `order` to contact directions given as polar
    /// angles (rad; a direction and its opposite are the same contact), optionally
    /// weighted: `a_k = 2 sum w cos 2k theta / sum w`, likewise `b_k`.
    ///
    /// `z` is the coordination number the density integrates to (the angles carry only
    /// the shape). Errors: no angles, non-finite angles or weights, negative weights,
    /// zero total weight, mismatched lengths, non-positive `z`.
    pub fn fit(angles: &[f64], weights: Option<&[f64]>, order: usize, z: f64) -> Result<Self> {
        positive("coordination number Z", z)?;
        if angles.is_empty() {
            return Err(Error::Empty {
                what: "contact directions",
            });
        }
        if let Some(w) = weights {
            crate::error::same_len("contact weights", w.len(), angles.len())?;
        }
        for (c, &t) in angles.iter().enumerate() {
            finite("contact direction angle (rad)", t)?;
            if let Some(w) = weights {
                let w = finite("contact weight", w[c])?;
                if w < 0.0 {
                    return Err(Error::OutOfRange {
                        what: "contact weight",
                        value: w,
                        range: "[0, inf)",
                    });
                }
            }
        }
        let items = angles.iter().enumerate().map(|(c, &t)| {
            let (s2, c2) = (2.0 * t).sin_cos();
            (c2, s2, weights.map_or(1.0, |w| w[c]))
        });
        Self::from_moments(items, order, z)
    }

    /// Storage for a fit: no coefficients yet, `Z = 1`.
    fn unfitted() -> Self {
        Self {
            z: 1.0,
            a: vec![],
            b: vec![],
        }
    }

    /// The moment fit over `(cos 2 theta, sin 2 theta, weight)` triples.
    fn from_moments(
        items: impl Iterator<Item = (f64, f64, f64)>,
        order: usize,
        z: f64,
    ) -> Result<Self> {
        let mut psi = Self::unfitted();
        psi.refit_moments(items, order, z)?;
        Ok(psi)
    }

    /// The moment fit into `self`, reusing its coefficient storage.
    fn refit_moments(
        &mut self,
        items: impl Iterator<Item = (f64, f64, f64)>,
        order: usize,
        z: f64,
    ) -> Result<()> {
        positive("coordination number Z", z)?;
        Self::check_order(order)?;
        let (a, b) = (&mut self.a, &mut self.b);
        a.clear();
        a.resize(order, 0.0);
        b.clear();
        b.resize(order, 0.0);
        let mut total = 0.0;
        for (c2, s2, w) in items {
            total += w;
            // cos/sin of 2k theta by the recurrence of the double angle.
            let (mut sk, mut ck) = (s2, c2);
            for k in 0..order {
                a[k] += w * ck;
                b[k] += w * sk;
                let (ns, nc) = (sk * c2 + ck * s2, ck * c2 - sk * s2);
                sk = ns;
                ck = nc;
            }
        }
        positive("total contact weight", total)?;
        a.iter_mut().for_each(|x| *x *= 2.0 / total);
        b.iter_mut().for_each(|x| *x *= 2.0 / total);
        self.z = z;
        Ok(())
    }

    /// Unweighted fit from unit normals (no trigonometric calls:
    /// `cos 2 theta = n_x^2 - n_y^2`, `sin 2 theta = 2 n_x n_y`). The normals must have
    /// unit length (as a contact list's do); use [`FourierPsi::fit_vectors`] otherwise.
    pub fn fit_unit_normals(normals: &[DVec2], order: usize, z: f64) -> Result<Self> {
        let mut psi = Self::unfitted();
        psi.refit_unit_normals(normals, order, z)?;
        Ok(psi)
    }

    /// [`FourierPsi::fit_unit_normals`] into `self`, reusing its storage (no allocation once
    /// the order is reached): the engine refits every step this way.
    pub fn refit_unit_normals(&mut self, normals: &[DVec2], order: usize, z: f64) -> Result<()> {
        if normals.is_empty() {
            return Err(Error::Empty {
                what: "contact directions",
            });
        }
        self.refit_moments(
            normals
                .iter()
                .map(|n| (n.x * n.x - n.y * n.y, 2.0 * n.x * n.y, 1.0)),
            order,
            z,
        )
    }

    /// As [`FourierPsi::fit`], from direction vectors (any length but zero).
    pub fn fit_vectors(
        dirs: &[DVec2],
        weights: Option<&[f64]>,
        order: usize,
        z: f64,
    ) -> Result<Self> {
        let mut angles = Vec::with_capacity(dirs.len());
        for (i, d) in dirs.iter().enumerate() {
            if !(d.is_finite() && d.length_squared() > 0.0) {
                return Err(Error::DegenerateDirection { index: i });
            }
            angles.push(d.y.atan2(d.x));
        }
        Self::fit(&angles, weights, order, z)
    }

    /// Order `K` (number of harmonic pairs).
    pub fn order(&self) -> usize {
        self.a.len()
    }

    /// Mean coordination number `Z`.
    pub fn z(&self) -> f64 {
        self.z
    }

    /// Cosine coefficients `a_1..a_K` (of `cos 2 theta`, `cos 4 theta`, ...).
    pub fn cos_coefficients(&self) -> &[f64] {
        &self.a
    }

    /// Sine coefficients `b_1..b_K`.
    pub fn sin_coefficients(&self) -> &[f64] {
        &self.b
    }

    /// `psi(theta)` as is (contacts per radian); may be negative.
    pub fn value(&self, theta: f64) -> f64 {
        let (s2, c2) = (2.0 * theta).sin_cos();
        self.value_double_angle(c2, s2)
    }

    /// `psi` at the unit direction `n` (no trigonometric calls).
    #[inline]
    pub fn value_at(&self, n: DVec2) -> f64 {
        self.value_double_angle(n.x * n.x - n.y * n.y, 2.0 * n.x * n.y)
    }

    /// `psi` at unit direction `n` after `policy`; the error names the angle of `n`.
    #[inline]
    pub fn value_checked_at(&self, n: DVec2, policy: PsiPolicy) -> Result<f64> {
        policy.apply(self.value_at(n), self.z / (2.0 * PI), || n.y.atan2(n.x))
    }

    #[inline]
    fn value_double_angle(&self, c2: f64, s2: f64) -> f64 {
        let (mut sk, mut ck) = (s2, c2);
        let mut sum = 1.0;
        for k in 0..self.a.len() {
            sum += self.a[k] * ck + self.b[k] * sk;
            let (ns, nc) = (sk * c2 + ck * s2, ck * c2 - sk * s2);
            sk = ns;
            ck = nc;
        }
        self.z / (2.0 * PI) * sum
    }

    /// `psi(theta)` after `policy` (see [`ContactDensity::density_checked`]).
    pub fn value_checked(&self, theta: f64, policy: PsiPolicy) -> Result<f64> {
        policy.apply(self.value(theta), self.z / (2.0 * PI), || theta)
    }

    /// The density rotated by `phi` (rad): `psi'(theta) = psi(theta - phi)`.
    pub fn rotated(&self, phi: f64) -> Self {
        let mut a = self.a.clone();
        let mut b = self.b.clone();
        for k in 0..a.len() {
            let (s, c) = (2.0 * (k + 1) as f64 * phi).sin_cos();
            a[k] = self.a[k] * c - self.b[k] * s;
            b[k] = self.a[k] * s + self.b[k] * c;
        }
        Self { z: self.z, a, b }
    }

    /// Amplitude `sqrt(a_k^2 + b_k^2)` of harmonic `2k` (`k >= 1`), 0 beyond the order.
    pub fn amplitude(&self, k: usize) -> f64 {
        if k == 0 || k > self.a.len() {
            0.0
        } else {
            self.a[k - 1].hypot(self.b[k - 1])
        }
    }

    /// Minimum of `psi` over all directions, and where (rad in `[0, pi)`): a dense scan
    /// (64 points per harmonic) refined by golden-section search around the best sample.
    pub fn minimum(&self) -> (f64, f64) {
        let n = 64 * (self.order() + 1);
        let h = PI / n as f64;
        let (mut best_t, mut best) = (0.0, self.value(0.0));
        for q in 1..n {
            let t = q as f64 * h;
            let v = self.value(t);
            if v < best {
                best = v;
                best_t = t;
            }
        }
        let (mut lo, mut hi) = (best_t - h, best_t + h);
        let g = 0.5 * (5f64.sqrt() - 1.0);
        for _ in 0..60 {
            let x1 = hi - g * (hi - lo);
            let x2 = lo + g * (hi - lo);
            if self.value(x1) < self.value(x2) {
                hi = x2;
            } else {
                lo = x1;
            }
        }
        let t = 0.5 * (lo + hi);
        let v = self.value(t);
        if v < best {
            (t.rem_euclid(PI), v)
        } else {
            (best_t, best)
        }
    }

    /// Number of equally spaced nodes that makes the trapezoidal rule on `[0, 2 pi)`
    /// exact for `psi` times a degree-4 polynomial in `n`: that product is a
    /// trigonometric polynomial of degree `2K + 4`, and `N` equally spaced nodes
    /// integrate every trigonometric polynomial of degree `<= N - 1` exactly, so
    /// `N = 2K + 5` suffices.
    pub fn exact_nodes(&self) -> usize {
        2 * self.order() + 5
    }
}

impl ContactDensity<D2> for FourierPsi {
    fn coordination(&self) -> f64 {
        self.z
    }
    fn density(&self, n: DVec2) -> f64 {
        self.value(n.y.atan2(n.x))
    }
    fn density_checked(&self, n: DVec2, policy: PsiPolicy) -> Result<f64> {
        self.value_checked(n.y.atan2(n.x), policy)
    }
    fn quadrature(&self) -> Vec<(DVec2, f64)> {
        let n = self.exact_nodes();
        let w = 2.0 * PI / n as f64;
        (0..n)
            .map(|q| (DVec2::from_angle(q as f64 * w), w))
            .collect()
    }
    fn minimum_density(&self) -> Option<(DVec2, f64)> {
        let (theta, value) = self.minimum();
        Some((DVec2::from_angle(theta), value))
    }
}

/// A contact density the engine estimates from a packing's contact normals every step
/// (the `psi` of eq. 9 in [`crate::contact::Corrected`]): one per [`Space`]
/// ([`Space::Density`]).
pub trait DensityEstimate<S: Space>:
    ContactDensity<S> + Clone + std::fmt::Debug + PartialEq + Send + Sync + 'static
{
    /// Unweighted fit of order `order` from unit normals, with coordination `z`.
    fn fit_unit_normals(normals: &[S::Vector], order: usize, z: f64) -> Result<Self>;
    /// The same fit into `self`, reusing its storage.
    fn refit_unit_normals(&mut self, normals: &[S::Vector], order: usize, z: f64) -> Result<()>;
    /// The estimate at a contact's unit normal, as the law evaluates it (the cheapest
    /// exact form; default [`ContactDensity::density`]).
    fn estimate(&self, n: S::Vector) -> f64 {
        self.density(n)
    }
    /// [`DensityEstimate::estimate`] after `policy`; the error names the direction.
    fn estimate_checked(&self, n: S::Vector, policy: PsiPolicy) -> Result<f64> {
        self.density_checked(n, policy)
    }
}

impl DensityEstimate<D2> for FourierPsi {
    fn fit_unit_normals(normals: &[DVec2], order: usize, z: f64) -> Result<Self> {
        FourierPsi::fit_unit_normals(normals, order, z)
    }
    fn refit_unit_normals(&mut self, normals: &[DVec2], order: usize, z: f64) -> Result<()> {
        FourierPsi::refit_unit_normals(self, normals, order, z)
    }
    #[inline]
    fn estimate(&self, n: DVec2) -> f64 {
        self.value_at(n)
    }
    fn estimate_checked(&self, n: DVec2, policy: PsiPolicy) -> Result<f64> {
        self.value_checked_at(n, policy)
    }
}

/// The isotropic contact density of spheres, `psi = Z / (4 pi)` (contacts per
/// steradian), with the 14-point Lebedev rule (exact for polynomials of degree 5 on the
/// sphere, so for every integrand of eq. 4) as its quadrature. The order-0 estimate of
/// a 3D packing, kept as a fixed isotropic density (fits of any order are
/// [`SphericalPsi`](crate::fabric::SphericalPsi), `D3`'s density); asked for a fit above
/// order 0 it refuses with a typed error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IsotropicSphere {
    z: f64,
}

impl IsotropicSphere {
    /// The isotropic density of coordination `z` (finite, positive).
    pub fn new(z: f64) -> Result<Self> {
        Ok(Self {
            z: positive("coordination number Z", z)?,
        })
    }
}

impl ContactDensity<crate::space::D3> for IsotropicSphere {
    fn coordination(&self) -> f64 {
        self.z
    }
    fn density(&self, _n: glam::DVec3) -> f64 {
        self.z / (4.0 * PI)
    }
    fn quadrature(&self) -> Vec<(glam::DVec3, f64)> {
        use glam::DVec3;
        let mut q = Vec::with_capacity(14);
        for k in 0..3 {
            for s in [1.0, -1.0] {
                q.push((DVec3::AXES[k] * s, 4.0 * PI / 15.0));
            }
        }
        let c = 1.0 / 3f64.sqrt();
        for sx in [1.0, -1.0] {
            for sy in [1.0, -1.0] {
                for sz in [1.0, -1.0] {
                    q.push((DVec3::new(sx * c, sy * c, sz * c), 4.0 * PI * 3.0 / 40.0));
                }
            }
        }
        q
    }
    fn minimum_density(&self) -> Option<(glam::DVec3, f64)> {
        Some((glam::DVec3::X, self.z / (4.0 * PI)))
    }
}

impl DensityEstimate<crate::space::D3> for IsotropicSphere {
    fn fit_unit_normals(normals: &[glam::DVec3], order: usize, z: f64) -> Result<Self> {
        if normals.is_empty() {
            return Err(Error::Empty {
                what: "contact directions",
            });
        }
        if order != 0 {
            return Err(Error::UnsupportedEffect {
                effect: "a 3D contact density of order above 0",
                engine: "3D (D3)",
                hint: "use fabric::SphericalPsi (D3's density) for orders 1 and 2",
            });
        }
        Self::new(z)
    }
    fn refit_unit_normals(&mut self, normals: &[glam::DVec3], order: usize, z: f64) -> Result<()> {
        *self = Self::fit_unit_normals(normals, order, z)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// The sphere rule integrates the fourth moments of the unit sphere exactly:
    /// `int n_x^4 = 3 M`, `int n_x^2 n_y^2 = M`, `M = 4 pi / 15`, and eq. 4 of an
    /// isotropic 3D packing with eq. 9's constant is eq. 7 (`nu = 1/4`).
    #[test]
    fn sphere_rule_and_isotropic_density() {
        use crate::space::D3;
        let p = IsotropicSphere::new(6.0).unwrap();
        let q = ContactDensity::<D3>::quadrature(&p);
        let w: f64 = q.iter().map(|(_, w)| w).sum();
        assert_relative_eq!(w, 4.0 * PI, max_relative = 1e-15);
        let xxxx: f64 = q.iter().map(|(n, w)| w * n.x.powi(4)).sum();
        let xxyy: f64 = q.iter().map(|(n, w)| w * n.x * n.x * n.y * n.y).sum();
        assert_relative_eq!(xxxx, 3.0 * D3::MOMENT4, max_relative = 1e-14);
        assert_relative_eq!(xxyy, D3::MOMENT4, max_relative = 1e-14);
        let z: f64 = q.iter().map(|(n, w)| w * p.density(*n)).sum();
        assert_relative_eq!(z, 6.0, max_relative = 1e-14);
        assert!(matches!(
            IsotropicSphere::fit_unit_normals(&[glam::DVec3::X], 2, 6.0),
            Err(Error::UnsupportedEffect { .. })
        ));
        assert!(matches!(
            IsotropicSphere::fit_unit_normals(&[], 0, 6.0),
            Err(Error::Empty { .. })
        ));
        assert!(IsotropicSphere::new(-1.0).is_err());
        let state = crate::fabric::PackingState {
            gamma: 0.6,
            a: 0.5,
            rho: 1.0,
            r: 1.0,
        };
        let t = crate::fabric::eq4_analytic::<D3, _>(
            &p,
            PsiPolicy::Error,
            &state,
            crate::fabric::DashpotRule::Eq9 { eta: 2.0 },
        )
        .unwrap();
        let eq8 = crate::Tensor4::<D3>::eq8(2.0, 0.25).unwrap();
        assert!(
            t.relative_difference(&eq8) < 1e-13,
            "{}",
            t.relative_difference(&eq8)
        );
    }

    #[test]
    fn integrates_to_z() {
        let p = FourierPsi::new(5.3, vec![0.3, -0.1], vec![0.2, 0.05]).unwrap();
        let q = ContactDensity::<D2>::quadrature(&p);
        let s: f64 = q.iter().map(|(n, w)| w * p.density(*n)).sum();
        assert_relative_eq!(s, 5.3, max_relative = 1e-14);
    }

    #[test]
    fn policy() {
        let p = FourierPsi::new(4.0, vec![1.5], vec![0.0]).unwrap();
        let (t, v) = p.minimum();
        assert!(v < 0.0);
        assert_relative_eq!(t, PI / 2.0, epsilon = 1e-6);
        assert_relative_eq!(v, 4.0 / (2.0 * PI) * (1.0 - 1.5), max_relative = 1e-10);
        match p.value_checked(PI / 2.0, PsiPolicy::Error) {
            Err(Error::PsiNotPositive { theta, value }) => {
                assert_eq!(theta, PI / 2.0);
                assert!(value < 0.0);
            }
            other => panic!("expected PsiNotPositive, got {other:?}"),
        }
        let f = p.value_checked(PI / 2.0, PsiPolicy::Floor(0.1)).unwrap();
        assert_relative_eq!(f, 0.1 * 4.0 / (2.0 * PI), max_relative = 1e-14);
        // A value above the floor is untouched.
        assert_eq!(
            p.value_checked(0.0, PsiPolicy::Floor(0.1)).unwrap(),
            p.value(0.0)
        );
        assert!(p.value_checked(0.0, PsiPolicy::Floor(0.0)).is_err());
        assert!(p.value_checked(0.0, PsiPolicy::Floor(1.5)).is_err());
    }

    #[test]
    fn bad_input() {
        assert!(FourierPsi::new(0.0, vec![], vec![]).is_err());
        assert!(FourierPsi::new(4.0, vec![f64::NAN], vec![0.0]).is_err());
        assert!(FourierPsi::new(4.0, vec![0.1], vec![]).is_err());
        assert!(FourierPsi::fit(&[], None, 2, 4.0).is_err());
        assert!(FourierPsi::fit(&[0.1, f64::INFINITY], None, 2, 4.0).is_err());
        assert!(FourierPsi::fit(&[0.1], Some(&[-1.0]), 2, 4.0).is_err());
        assert!(FourierPsi::fit(&[0.1], Some(&[0.0]), 2, 4.0).is_err());
        assert!(FourierPsi::fit(&[0.1], Some(&[1.0, 2.0]), 2, 4.0).is_err());
        assert!(FourierPsi::fit_vectors(&[DVec2::ZERO], None, 2, 4.0).is_err());
    }

    #[test]
    fn rotation_shifts_argument() {
        let p = FourierPsi::new(5.0, vec![0.3, -0.1], vec![0.2, 0.05]).unwrap();
        let r = p.rotated(0.7);
        for q in 0..20 {
            let t = q as f64 * 0.3;
            assert_relative_eq!(r.value(t), p.value(t - 0.7), max_relative = 1e-12);
        }
    }
}
