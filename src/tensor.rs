//! Fourth-order tensors in a [`Space`]: the viscosity tensor `eta_ijkl`.
//!
//! Constructors for the corrected assembly (eq. 7) and for an isotropic linear viscous
//! body (eq. 8), the symmetry checks, rotation, a scalar anisotropy measure, the Voigt
//! matrix and the uniaxial-stress response (`16/15 eta` for eq. 8 with `nu = 1/4` in 2D,
//! model.md section 5).
//!
//! Convention: `sigma_ij = eta_ijkl L_kl` with `L_kl = dV_k/dx_l` the velocity gradient;
//! for the symmetric tensors built here only the strain rate (symmetric part of `L`)
//! matters.

// Index loops mirror the index notation of the equations.
#![allow(clippy::needless_range_loop)]

use crate::error::{positive, Error, Result};
use crate::space::{Space, D2};
use std::marker::PhantomData;
use std::ops::Index;

/// A fourth-order tensor `T_ijkl` with indices in `0..S::DIM`.
///
/// Storage is a dense `3^4` array whatever the dimension (648 bytes), so 2D and 3D share
/// one code path; entries with an index `>= S::DIM` stay zero.
#[derive(Clone, Copy, PartialEq)]
pub struct Tensor4<S: Space> {
    data: [f64; 81],
    _space: PhantomData<S>,
}

impl<S: Space> std::fmt::Debug for Tensor4<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut l = f.debug_map();
        for (i, j, k, m) in Self::indices() {
            l.entry(&format_args!("{i}{j}{k}{m}"), &self[(i, j, k, m)]);
        }
        l.finish()
    }
}

#[inline]
fn flat(i: usize, j: usize, k: usize, l: usize) -> usize {
    ((i * 3 + j) * 3 + k) * 3 + l
}

#[inline]
fn delta(i: usize, j: usize) -> f64 {
    if i == j {
        1.0
    } else {
        0.0
    }
}

/// Response of a tensor to uniaxial stress: `sigma = s e_a e_a`, every other stress
/// component zero (lateral sides and shear free).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UniaxialResponse {
    /// `sigma_aa / epsdot_aa` (Pa s in 2D per unit thickness units of the tensor):
    /// the viscosity a uniaxial test measures (paper eq. 10); `16/15 eta` for eq. 8 with
    /// `nu = 1/4` in 2D, `eta` in 3D.
    pub viscosity: f64,
    /// Lateral ratio `-epsdot_bb / epsdot_aa` for the first lateral axis `b != a`
    /// (1/3 for eq. 8 with `nu = 1/4` in 2D, 1/4 in 3D).
    pub lateral_ratio: f64,
}

/// Voigt matrix of a minor-symmetric tensor: `sigma_I = sum_J m[I][J] e_J`, with pairs
/// ordered `11, 22, 12` in 2D (`11, 22, 33, 23, 13, 12` in 3D) and engineering shear
/// strain rates `e_12 = 2 epsdot_12`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Voigt {
    /// Size: 3 in 2D, 6 in 3D.
    pub n: usize,
    /// The matrix; only the leading `n x n` block is used.
    pub m: [[f64; 6]; 6],
}

/// Coefficients of the isotropic tensor nearest (Frobenius norm) to a given one:
/// `lambda d_ij d_kl + mu_a d_ik d_jl + mu_b d_il d_jk`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IsotropicPart {
    /// Coefficient of `d_ij d_kl`.
    pub lambda: f64,
    /// Coefficient of `d_ik d_jl`.
    pub mu_a: f64,
    /// Coefficient of `d_il d_jk`.
    pub mu_b: f64,
}

impl<S: Space> Default for Tensor4<S> {
    fn default() -> Self {
        Self::zero()
    }
}

impl<S: Space> Index<(usize, usize, usize, usize)> for Tensor4<S> {
    type Output = f64;
    /// Entry `T_ijkl`. Panics if an index is `>= 3` (standard indexing contract); indices
    /// in `S::DIM..3` read zero.
    fn index(&self, (i, j, k, l): (usize, usize, usize, usize)) -> &f64 {
        &self.data[flat(i, j, k, l)]
    }
}

impl<S: Space> Tensor4<S> {
    /// The zero tensor.
    pub fn zero() -> Self {
        Self {
            data: [0.0; 81],
            _space: PhantomData,
        }
    }

    /// All index quadruples `(i, j, k, l)` of the space, in lexicographic order.
    pub fn indices() -> impl Iterator<Item = (usize, usize, usize, usize)> {
        let d = S::DIM;
        (0..d * d * d * d).map(move |q| (q / (d * d * d), (q / (d * d)) % d, (q / d) % d, q % d))
    }

    /// Builds a tensor entry by entry.
    pub fn from_fn(mut f: impl FnMut(usize, usize, usize, usize) -> f64) -> Self {
        let mut t = Self::zero();
        for (i, j, k, l) in Self::indices() {
            t.data[flat(i, j, k, l)] = f(i, j, k, l);
        }
        t
    }

    /// Isotropic tensor `lambda d_ij d_kl + mu (d_ik d_jl + d_il d_jk)` (Lame form).
    pub fn lame(lambda: f64, mu: f64) -> Self {
        Self::from_fn(|i, j, k, l| {
            lambda * delta(i, j) * delta(k, l)
                + mu * (delta(i, k) * delta(j, l) + delta(i, l) * delta(j, k))
        })
    }

    /// Eq. 7: the tensor of a corrected assembly, `C M (d_ij d_kl + d_ik d_jl + d_il d_jk)`
    /// with `M = S::MOMENT4` (`pi/4` in 2D). `c` is the constant of eq. 6 (Pa s per
    /// radian in 2D).
    pub fn eq7(c: f64) -> Self {
        let m = c * S::MOMENT4;
        Self::lame(m, m)
    }

    /// Eq. 8: isotropic linear viscous body of viscosity `eta` (Pa s, the analogue of
    /// Young's modulus) and Poisson ratio `nu`:
    /// `eta / (2 (1 + nu)) (2 nu / (1 - 2 nu) d_ij d_kl + d_ik d_jl + d_il d_jk)`.
    ///
    /// Errors: `eta` not finite and positive; `nu` outside `(-1, 1/2)`.
    pub fn eq8(eta: f64, nu: f64) -> Result<Self> {
        positive("viscosity eta (Pa s)", eta)?;
        if !(nu > -1.0 && nu < 0.5) {
            return Err(Error::OutOfRange {
                what: "Poisson ratio nu",
                value: nu,
                range: "(-1, 1/2)",
            });
        }
        let mu = eta / (2.0 * (1.0 + nu));
        Ok(Self::lame(mu * 2.0 * nu / (1.0 - 2.0 * nu), mu))
    }

    /// Adds `w n_i n_j n_k n_l` (one contact's or quadrature node's share).
    #[inline]
    pub fn add_n4(&mut self, n: S::Vector, w: f64) {
        let d = S::DIM;
        let mut c = [0.0; 3];
        for (i, ci) in c.iter_mut().enumerate().take(d) {
            *ci = S::component(n, i);
        }
        for i in 0..d {
            for j in 0..d {
                let wij = w * c[i] * c[j];
                for k in 0..d {
                    let wijk = wij * c[k];
                    for l in 0..d {
                        self.data[flat(i, j, k, l)] += wijk * c[l];
                    }
                }
            }
        }
    }

    /// Adds `w sym(d_ik n_j n_l)`, the symmetrisation over `(ij)` and `(kl)` of
    /// `d_ik n_j n_l`: `w/4 (d_ik n_j n_l + d_jk n_i n_l + d_il n_j n_k + d_jl n_i n_k)`, the
    /// tangential part of the affine tensor of a contact (docs/theory.md).
    pub fn add_tangential(&mut self, n: S::Vector, w: f64) {
        let d = S::DIM;
        let mut c = [0.0; 3];
        for (i, ci) in c.iter_mut().enumerate().take(d) {
            *ci = S::component(n, i);
        }
        let delta = |a: usize, b: usize| if a == b { 1.0 } else { 0.0 };
        for i in 0..d {
            for j in 0..d {
                for k in 0..d {
                    for l in 0..d {
                        self.data[flat(i, j, k, l)] += 0.25
                            * w
                            * (delta(i, k) * c[j] * c[l]
                                + delta(j, k) * c[i] * c[l]
                                + delta(i, l) * c[j] * c[k]
                                + delta(j, l) * c[i] * c[k]);
                    }
                }
            }
        }
    }

    /// `self * s`.
    pub fn scaled(&self, s: f64) -> Self {
        let mut t = *self;
        t.data.iter_mut().for_each(|x| *x *= s);
        t
    }

    /// `self - other`.
    pub fn sub(&self, other: &Self) -> Self {
        let mut t = *self;
        t.data
            .iter_mut()
            .zip(other.data.iter())
            .for_each(|(x, y)| *x -= y);
        t
    }

    /// Largest absolute entry.
    pub fn max_abs(&self) -> f64 {
        self.data.iter().fold(0.0, |m, x| m.max(x.abs()))
    }

    /// Frobenius norm `sqrt(sum T_ijkl^2)`.
    pub fn norm(&self) -> f64 {
        self.data.iter().map(|x| x * x).sum::<f64>().sqrt()
    }

    /// Largest entry of `|self - other|` divided by the largest entry of `|other|`:
    /// the relative error used by the tests (e.g. against eq. 7).
    pub fn relative_difference(&self, other: &Self) -> f64 {
        self.sub(other).max_abs() / other.max_abs()
    }

    /// Largest violation of minor symmetry (`ijkl = jikl = ijlk`), relative to the
    /// largest entry (0 for the zero tensor).
    pub fn minor_symmetry_error(&self) -> f64 {
        self.symmetry_error(|t, i, j, k, l| {
            (t[(i, j, k, l)] - t[(j, i, k, l)])
                .abs()
                .max((t[(i, j, k, l)] - t[(i, j, l, k)]).abs())
        })
    }

    /// Largest violation of major symmetry (`ijkl = klij`), relative to the largest entry.
    pub fn major_symmetry_error(&self) -> f64 {
        self.symmetry_error(|t, i, j, k, l| (t[(i, j, k, l)] - t[(k, l, i, j)]).abs())
    }

    fn symmetry_error(&self, f: impl Fn(&Self, usize, usize, usize, usize) -> f64) -> f64 {
        let scale = self.max_abs();
        if scale == 0.0 {
            return 0.0;
        }
        Self::indices()
            .map(|(i, j, k, l)| f(self, i, j, k, l))
            .fold(0.0, f64::max)
            / scale
    }

    /// True when both minor and major symmetry hold to relative tolerance `tol`.
    pub fn has_full_symmetry(&self, tol: f64) -> bool {
        self.minor_symmetry_error() <= tol && self.major_symmetry_error() <= tol
    }

    /// The rotated tensor `T'_ijkl = R_ip R_jq R_kr R_ls T_pqrs` for an orthogonal matrix
    /// `r` (row-major; only the leading `DIM x DIM` block is read).
    pub fn rotated(&self, r: &[[f64; 3]; 3]) -> Self {
        let d = S::DIM;
        // Contract one index at a time: four passes of d^5 instead of d^8.
        let mut a = self.data;
        for pass in 0..4 {
            let mut b = [0.0; 81];
            for (i, j, k, l) in Self::indices() {
                let idx = [i, j, k, l];
                let mut s = 0.0;
                for p in 0..d {
                    let mut src = idx;
                    src[pass] = p;
                    s += r[idx[pass]][p] * a[flat(src[0], src[1], src[2], src[3])];
                }
                b[flat(i, j, k, l)] = s;
            }
            a = b;
        }
        Self {
            data: a,
            _space: PhantomData,
        }
    }

    /// The isotropic tensor nearest to this one in the Frobenius norm (orthogonal
    /// projection on the span of `d_ij d_kl`, `d_ik d_jl`, `d_il d_jk`).
    pub fn isotropic_part(&self) -> IsotropicPart {
        let d = S::DIM as f64;
        let t = self;
        let (mut pa, mut pb, mut pc) = (0.0, 0.0, 0.0);
        for i in 0..S::DIM {
            for j in 0..S::DIM {
                pa += t[(i, i, j, j)];
                pb += t[(i, j, i, j)];
                pc += t[(i, j, j, i)];
            }
        }
        // Gram matrix of the three basis tensors: d^2 on the diagonal, d elsewhere.
        // Its inverse is (x I + y J) with J the all-ones matrix.
        let x = 1.0 / (d * d - d);
        let y = -d / ((d * d - d) * (d * d + 2.0 * d));
        let sum = pa + pb + pc;
        IsotropicPart {
            lambda: x * pa + y * sum,
            mu_a: x * pb + y * sum,
            mu_b: x * pc + y * sum,
        }
    }

    /// Anisotropy measure used throughout the crate and its tests: the Frobenius distance
    /// to the nearest isotropic tensor ([`Self::isotropic_part`]) divided by the tensor's
    /// own Frobenius norm. 0 for an isotropic tensor, at most 1; it is invariant under
    /// rotation and scaling.
    pub fn anisotropy(&self) -> f64 {
        let n = self.norm();
        if n == 0.0 {
            return 0.0;
        }
        let p = self.isotropic_part();
        let iso = Self::from_fn(|i, j, k, l| {
            p.lambda * delta(i, j) * delta(k, l)
                + p.mu_a * delta(i, k) * delta(j, l)
                + p.mu_b * delta(i, l) * delta(j, k)
        });
        self.sub(&iso).norm() / n
    }

    /// Voigt matrix (see [`Voigt`]). Meaningful for minor-symmetric tensors.
    pub fn voigt(&self) -> Voigt {
        let pairs: &[(usize, usize)] = if S::DIM == 2 {
            &[(0, 0), (1, 1), (0, 1)]
        } else {
            &[(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]
        };
        let mut m = [[0.0; 6]; 6];
        for (a, &(i, j)) in pairs.iter().enumerate() {
            for (b, &(k, l)) in pairs.iter().enumerate() {
                m[a][b] = self[(i, j, k, l)];
            }
        }
        Voigt { n: pairs.len(), m }
    }

    /// Response to uniaxial stress along coordinate axis `axis` with all other stress
    /// components zero (model.md section 5). For eq. 8 with `nu = 1/4` in 2D it is
    /// `16/15 eta` with lateral ratio 1/3.
    ///
    /// Errors: `axis >= DIM`, or a singular Voigt matrix (no uniaxial response).
    pub fn uniaxial(&self, axis: usize) -> Result<UniaxialResponse> {
        if axis >= S::DIM {
            return Err(Error::OutOfRange {
                what: "uniaxial axis",
                value: axis as f64,
                range: "0..DIM",
            });
        }
        let v = self.voigt();
        let mut rhs = [0.0; 6];
        rhs[axis] = 1.0;
        let e = solve_small(v.m, rhs, v.n).ok_or(Error::NonPositive {
            what: "determinant of the Voigt matrix (uniaxial response)",
            value: 0.0,
        })?;
        let lateral = if axis == 0 { 1 } else { 0 };
        if !(e[axis].is_finite() && e[axis] != 0.0) {
            return Err(Error::NonPositive {
                what: "uniaxial compliance",
                value: e[axis],
            });
        }
        Ok(UniaxialResponse {
            viscosity: 1.0 / e[axis],
            lateral_ratio: -e[lateral] / e[axis],
        })
    }
}

impl Tensor4<D2> {
    /// The tensor rotated by `angle` (rad, counter-clockwise).
    pub fn rotated_by(&self, angle: f64) -> Self {
        self.rotated(&rotation_2d(angle))
    }
}

/// Counter-clockwise rotation by `angle` (rad) as a 3x3 matrix (leading 2x2 block).
pub fn rotation_2d(angle: f64) -> [[f64; 3]; 3] {
    let (s, c) = angle.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// Gaussian elimination with partial pivoting on the leading `n x n` block.
/// `None` when the matrix is singular to working precision.
pub(crate) fn solve_small(mut a: [[f64; 6]; 6], mut b: [f64; 6], n: usize) -> Option<[f64; 6]> {
    let scale = a
        .iter()
        .take(n)
        .flat_map(|r| r.iter().take(n))
        .fold(0.0f64, |m, x| m.max(x.abs()));
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    for col in 0..n {
        let piv = (col..n).max_by(|&p, &q| a[p][col].abs().total_cmp(&a[q][col].abs()))?;
        if a[piv][col].abs() <= 1e-14 * scale {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for row in col + 1..n {
            let f = a[row][col] / a[col][col];
            for c in col..n {
                a[row][c] -= f * a[col][c];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 6];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|c| a[row][c] * x[c]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

/// serde (feature `serde`): a tensor serialises as its `DIM^4` components `t_ijkl` in
/// index order (`l` fastest).
#[cfg(feature = "serde")]
impl<S: Space> serde::Serialize for Tensor4<S> {
    fn serialize<Z: serde::Serializer>(&self, s: Z) -> std::result::Result<Z::Ok, Z::Error> {
        use serde::ser::SerializeSeq;
        let d = S::DIM;
        let mut seq = s.serialize_seq(Some(d * d * d * d))?;
        for i in 0..d {
            for j in 0..d {
                for k in 0..d {
                    for l in 0..d {
                        seq.serialize_element(&self[(i, j, k, l)])?;
                    }
                }
            }
        }
        seq.end()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::space::D3;
    use approx::assert_relative_eq;

    /// `solve_small` refuses a matrix with a non-finite entry (and a zero one) instead of
    /// eliminating with it.
    #[test]
    fn solve_small_refuses_non_finite_and_zero_matrices() {
        let mut a = [[0.0; 6]; 6];
        for (i, row) in a.iter_mut().enumerate() {
            row[i] = 2.0;
        }
        let b = [1.0; 6];
        assert_eq!(solve_small(a, b, 3).unwrap()[..3], [0.5; 3]);
        a[1][2] = f64::INFINITY;
        assert_eq!(solve_small(a, b, 3), None);
        assert_eq!(solve_small([[0.0; 6]; 6], b, 3), None);
    }

    #[test]
    fn eq8_quarter_is_eq7() {
        let eta = 2.5;
        let t8 = Tensor4::<D2>::eq8(eta, 0.25).unwrap();
        let t7 = Tensor4::<D2>::eq7(D2::C_PER_ETA * eta);
        assert!(t8.relative_difference(&t7) < 1e-15);
        let t8 = Tensor4::<D3>::eq8(eta, 0.25).unwrap();
        let t7 = Tensor4::<D3>::eq7(D3::C_PER_ETA * eta);
        assert!(t8.relative_difference(&t7) < 1e-15);
    }

    /// model.md section 5: 2D uniaxial response of eq. 8 (nu = 1/4) is 16/15 eta, ratio 1/3.
    #[test]
    fn uniaxial_2d_sixteen_fifteenths() {
        let t = Tensor4::<D2>::eq8(1.0, 0.25).unwrap();
        for axis in 0..2 {
            let u = t.uniaxial(axis).unwrap();
            assert_relative_eq!(u.viscosity, 16.0 / 15.0, max_relative = 1e-14);
            assert_relative_eq!(u.lateral_ratio, 1.0 / 3.0, max_relative = 1e-14);
        }
    }

    /// In 3D eq. 8 is a true isotropic body: uniaxial response eta, lateral ratio nu.
    #[test]
    fn uniaxial_3d_is_eta_and_nu() {
        for nu in [-0.5, 0.0, 0.25, 0.45] {
            let t = Tensor4::<D3>::eq8(3.0, nu).unwrap();
            let u = t.uniaxial(2).unwrap();
            assert_relative_eq!(u.viscosity, 3.0, max_relative = 1e-12);
            assert_relative_eq!(u.lateral_ratio, nu, epsilon = 1e-12);
        }
    }

    #[test]
    fn bad_input() {
        assert!(Tensor4::<D2>::eq8(1.0, 0.5).is_err());
        assert!(Tensor4::<D2>::eq8(1.0, -1.0).is_err());
        assert!(Tensor4::<D2>::eq8(1.0, f64::NAN).is_err());
        assert!(Tensor4::<D2>::eq8(0.0, 0.2).is_err());
        assert!(Tensor4::<D2>::eq8(f64::INFINITY, 0.2).is_err());
        assert!(Tensor4::<D2>::zero().uniaxial(0).is_err());
        assert!(Tensor4::<D2>::eq7(1.0).uniaxial(2).is_err());
    }

    #[test]
    fn isotropic_projection_and_anisotropy() {
        let t = Tensor4::<D2>::lame(0.3, 0.7);
        let p = t.isotropic_part();
        assert_relative_eq!(p.lambda, 0.3, max_relative = 1e-14);
        assert_relative_eq!(p.mu_a, 0.7, max_relative = 1e-14);
        assert_relative_eq!(p.mu_b, 0.7, max_relative = 1e-14);
        assert!(t.anisotropy() < 1e-15);
        let mut a = Tensor4::<D2>::zero();
        a.add_n4(glam::DVec2::X, 1.0);
        assert!(a.anisotropy() > 0.3);
        let t3 = Tensor4::<D3>::lame(1.0, 2.0);
        assert!(t3.anisotropy() < 1e-15);
    }

    #[test]
    fn rotation_of_single_direction() {
        let mut a = Tensor4::<D2>::zero();
        a.add_n4(glam::DVec2::X, 1.0);
        let r = a.rotated_by(0.4);
        let mut b = Tensor4::<D2>::zero();
        b.add_n4(glam::DVec2::from_angle(0.4), 1.0);
        assert!(r.relative_difference(&b) < 1e-14);
    }
}
