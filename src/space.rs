//! The dimension layer: everything that differs between 2D disks and 3D spheres.
//!
//! The engine (storage, contacts, neighbour search, laws, loadings, integrators,
//! domains, observers) is written once against [`Space`] and its [`Vector`]; [`D2`]
//! (disks, [`DVec2`]) is what the paper treats and what every engine type defaults to, so
//! `Simulation<Particles>` means `Simulation<Particles<D2>, D2>`. [`D3`] (spheres,
//! [`DVec3`]) carries the 3D constants of model.md section 6, the vector and spin types,
//! the objective dashpot kernels, the spherical-harmonic contact density and the exact
//! weight system over 15 harmonics.
//!
//! What a dimension supplies:
//!
//! | item | `D2` | `D3` |
//! |---|---|---|
//! | [`Space::Vector`] | `DVec2` | `DVec3` |
//! | [`Space::Spin`] (angular velocity) | `f64` (counter-clockwise) | `DVec3` |
//! | [`Space::Image`] (image shift) | `[i32; 2]` | `[i32; 3]` |
//! | [`Space::AXIS`] (loading axis) | 1 (`y`) | 2 (`z`) |
//! | [`Space::VOIGT`] | 3 | 6 |
//! | [`Space::Density`] | [`FourierPsi`](crate::fabric::FourierPsi) | [`SphericalPsi`](crate::fabric::SphericalPsi) |
//! | [`Space::dashpot`], [`Space::block`] | one tangent `t = perp(n)` | the tangent plane |

// Small fixed-size kernels read best with index loops.
#![allow(clippy::needless_range_loop)]

use crate::error::Result;
use glam::{DMat2, DMat3, DVec2, DVec3};
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A vector of `DIM` f64 components: what the engine asks of positions, velocities,
/// forces and spins. Implemented for [`DVec2`], [`DVec3`] and `f64` (a 2D spin). The
/// implementations forward to glam's own operations, so generic code computes the same
/// bits as code written on the concrete type.
pub trait Vector:
    Copy
    + Debug
    + Default
    + PartialEq
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign<f64>
{
    /// Number of components.
    const DIM: usize;
    /// The zero vector.
    const ZERO: Self;
    /// Dot product.
    fn dot(self, other: Self) -> f64;
    /// Euclidean length.
    fn length(self) -> f64;
    /// Squared length.
    fn length_squared(self) -> f64;
    /// Whether every component is finite.
    fn is_finite(self) -> bool;
    /// Component `i < DIM`.
    fn get(self, i: usize) -> f64;
    /// Sets component `i < DIM`.
    fn set(&mut self, i: usize, value: f64);
    /// Every component `value`.
    fn splat(value: f64) -> Self;
    /// Component-wise minimum.
    fn min(self, other: Self) -> Self;
    /// Component-wise maximum.
    fn max(self, other: Self) -> Self;
    /// The vector with components `f(0), ..., f(DIM - 1)`.
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        let mut v = Self::ZERO;
        for i in 0..Self::DIM {
            v.set(i, f(i));
        }
        v
    }
    /// Unit vector along axis `i`.
    fn axis(i: usize) -> Self {
        Self::from_fn(|k| if k == i { 1.0 } else { 0.0 })
    }
    /// The first non-finite component (for error messages), or the first one.
    fn first_bad(self) -> f64 {
        (0..Self::DIM)
            .map(|i| self.get(i))
            .find(|c| !c.is_finite())
            .unwrap_or_else(|| self.get(0))
    }
}

macro_rules! glam_vector {
    ($t:ty, $d:expr) => {
        impl Vector for $t {
            const DIM: usize = $d;
            const ZERO: Self = <$t>::ZERO;
            #[inline]
            fn dot(self, other: Self) -> f64 {
                <$t>::dot(self, other)
            }
            #[inline]
            fn length(self) -> f64 {
                <$t>::length(self)
            }
            #[inline]
            fn length_squared(self) -> f64 {
                <$t>::length_squared(self)
            }
            #[inline]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            #[inline]
            fn get(self, i: usize) -> f64 {
                self[i]
            }
            #[inline]
            fn set(&mut self, i: usize, value: f64) {
                self[i] = value;
            }
            #[inline]
            fn splat(value: f64) -> Self {
                <$t>::splat(value)
            }
            #[inline]
            fn min(self, other: Self) -> Self {
                <$t>::min(self, other)
            }
            #[inline]
            fn max(self, other: Self) -> Self {
                <$t>::max(self, other)
            }
        }
    };
}
glam_vector!(DVec2, 2);
glam_vector!(DVec3, 3);

impl Vector for f64 {
    const DIM: usize = 1;
    const ZERO: Self = 0.0;
    #[inline]
    fn dot(self, other: Self) -> f64 {
        self * other
    }
    #[inline]
    fn length(self) -> f64 {
        self.abs()
    }
    #[inline]
    fn length_squared(self) -> f64 {
        self * self
    }
    #[inline]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
    #[inline]
    fn get(self, _i: usize) -> f64 {
        self
    }
    #[inline]
    fn set(&mut self, _i: usize, value: f64) {
        *self = value;
    }
    #[inline]
    fn splat(value: f64) -> Self {
        value
    }
    #[inline]
    fn min(self, other: Self) -> Self {
        f64::min(self, other)
    }
    #[inline]
    fn max(self, other: Self) -> Self {
        f64::max(self, other)
    }
}

/// A small dense square matrix (`DIM x DIM`, row-major arrays): velocity gradients and
/// stresses. Implemented for `[[f64; 2]; 2]` and `[[f64; 3]; 3]`.
pub trait Matrix: Copy + Debug + Default + PartialEq + Send + Sync + 'static {
    /// Rows (= columns).
    const DIM: usize;
    /// Entry `(i, j)`.
    fn get(&self, i: usize, j: usize) -> f64;
    /// Entry `(i, j)`, mutably.
    fn at(&mut self, i: usize, j: usize) -> &mut f64;
    /// The inverse, or `None` when the determinant is at most `f64::MIN_POSITIVE` in
    /// magnitude (by the explicit cofactor formula).
    fn inverse(&self) -> Option<Self>;
}

/// `Matrix` for the `N x N` array, its inverse by `$inverse`.
macro_rules! square_matrix {
    ($n:literal, $inverse:ident) => {
        impl Matrix for [[f64; $n]; $n] {
            const DIM: usize = $n;
            #[inline]
            fn get(&self, i: usize, j: usize) -> f64 {
                self[i][j]
            }
            #[inline]
            fn at(&mut self, i: usize, j: usize) -> &mut f64 {
                &mut self[i][j]
            }
            fn inverse(&self) -> Option<Self> {
                $inverse(self)
            }
        }
    };
}
square_matrix!(2, inverse_2);
square_matrix!(3, inverse_3);

/// The 2 x 2 inverse by the cofactor formula.
fn inverse_2(m: &[[f64; 2]; 2]) -> Option<[[f64; 2]; 2]> {
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    if det.abs() <= f64::MIN_POSITIVE {
        return None;
    }
    Some([
        [m[1][1] / det, -m[0][1] / det],
        [-m[1][0] / det, m[0][0] / det],
    ])
}

/// The 3 x 3 inverse by the cofactor formula.
fn inverse_3(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let c = |i: usize, j: usize| {
        let (r0, r1) = ((i + 1) % 3, (i + 2) % 3);
        let (c0, c1) = ((j + 1) % 3, (j + 2) % 3);
        m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    if det.abs() <= f64::MIN_POSITIVE {
        return None;
    }
    let mut inv = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            inv[i][j] = c(j, i) / det;
        }
    }
    Some(inv)
}

/// A linear map of a space's vectors with glam's arithmetic: a periodic cell's matrix
/// `h` (columns the cell vectors), its deformation gradient `F = h h0^-1`, a velocity
/// gradient `L`. Implemented for [`DMat2`] and [`DMat3`] (forwarding to glam, so generic
/// code computes the bits of code written on the concrete type).
pub trait LinearMap:
    Copy
    + Debug
    + PartialEq
    + Send
    + Sync
    + 'static
    + Mul<Self, Output = Self>
    + Add<Self, Output = Self>
    + Mul<f64, Output = Self>
{
    /// The vectors it maps (their [`Point::Space`] names the map's dimension).
    type Vector: Point;
    /// The identity.
    const IDENTITY: Self;
    /// `M v`.
    fn apply(&self, v: Self::Vector) -> Self::Vector;
    /// `det M`.
    fn determinant(&self) -> f64;
    /// `M^-1` (glam's; non-finite for a singular map: callers check the determinant).
    fn inverse(&self) -> Self;
    /// Column `k`.
    fn col(&self, k: usize) -> Self::Vector;
    /// The map with columns `f(0), f(1), ..`.
    fn from_cols_fn(f: impl FnMut(usize) -> Self::Vector) -> Self;
    /// Entry `(row, col)`.
    #[inline]
    fn entry(&self, row: usize, col: usize) -> f64 {
        self.col(col).get(row)
    }
}

macro_rules! linear_map {
    ($m:ty, $v:ty, $d:expr) => {
        impl LinearMap for $m {
            type Vector = $v;
            const IDENTITY: Self = <$m>::IDENTITY;
            #[inline]
            fn apply(&self, v: $v) -> $v {
                *self * v
            }
            #[inline]
            fn determinant(&self) -> f64 {
                <$m>::determinant(self)
            }
            #[inline]
            fn inverse(&self) -> Self {
                <$m>::inverse(self)
            }
            #[inline]
            fn col(&self, k: usize) -> $v {
                <$m>::col(self, k)
            }
            fn from_cols_fn(mut f: impl FnMut(usize) -> $v) -> Self {
                let cols: [$v; $d] = std::array::from_fn(|k| f(k));
                let mut m = <$m>::ZERO;
                for (k, c) in cols.into_iter().enumerate() {
                    *m.col_mut(k) = c;
                }
                m
            }
        }
    };
}
linear_map!(DMat2, DVec2, 2);
linear_map!(DMat3, DVec3, 3);

/// What a Voigt-indexed array ([`Space::Voigt`]) may hold.
pub trait VoigtItem: Copy + Debug + PartialEq + Send + Sync + 'static {}
impl<T: Copy + Debug + PartialEq + Send + Sync + 'static> VoigtItem for T {}

/// A symmetric tensor's components in Voigt order ([`Space::VOIGT_PAIRS`]).
pub type VoigtVector<S> = <S as Space>::Voigt<f64>;
/// A Voigt matrix (`VOIGT x VOIGT`): `sigma_I = sum_J m[I][J] e_J`, engineering shear.
pub type VoigtMatrix<S> = <S as Space>::Voigt<<S as Space>::Voigt<f64>>;

/// Entry `(a, b)` of a Voigt matrix.
#[inline]
pub(crate) fn voigt_get<S: Space>(m: &VoigtMatrix<S>, a: usize, b: usize) -> f64 {
    m.as_ref()[a].as_ref()[b]
}

/// Entry `(a, b)` of a Voigt matrix, mutably.
#[inline]
pub(crate) fn voigt_at<S: Space>(m: &mut VoigtMatrix<S>, a: usize, b: usize) -> &mut f64 {
    &mut m.as_mut()[a].as_mut()[b]
}

/// The zero Voigt matrix.
#[inline]
pub(crate) fn voigt_zero<S: Space>() -> VoigtMatrix<S> {
    S::voigt_splat(S::voigt_splat(0.0))
}

/// `E_I r` for Voigt mode `I = (i, j)` ([`Space::VOIGT_PAIRS`]): the velocity the unit
/// rate of that component gives a branch `r`, `r_i e_i` for `i == j`, else
/// `(r_j e_i + r_i e_j) / 2` (engineering shear).
#[inline]
pub(crate) fn voigt_mode<V: Vector>(r: V, (i, j): (usize, usize)) -> V {
    let mut g = V::ZERO;
    if i == j {
        g.set(i, r.get(i));
    } else {
        g.set(i, 0.5 * r.get(j));
        g.set(j, 0.5 * r.get(i));
    }
    g
}

/// A position vector: the vector type of exactly one [`Space`] (`DVec2` of [`D2`],
/// `DVec3` of [`D3`]), so that a constructor handed positions knows its dimension
/// (`Particles::new(vec![DVec2::ZERO], ..)` is a `Particles<D2>`).
pub trait Point: Vector {
    /// The space whose vectors these are.
    type Space: Space<Vector = Self>;
}

impl Point for DVec2 {
    type Space = D2;
}

impl Point for DVec3 {
    type Space = D3;
}

/// One contact's dashpot in velocity form, as [`Space::dashpot`] returns it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dashpot<S: Space> {
    /// Normal relative velocity `n . dv` (m/s).
    pub vn: f64,
    /// Tangential slip of the contact point (m/s): signed along `t = perp(n)` in 2D, the
    /// slip vector's length in 3D; its dissipation is `eta_t slip^2`.
    pub slip: f64,
    /// Force on the first particle, `eta_n vn n + eta_t s` with `s` the slip (minus it
    /// on the second particle).
    pub force: S::Vector,
    /// Torques on the two particles (N m per unit thickness in 2D).
    pub torque: [S::Spin; 2],
}

/// A spatial dimension: its vector types and the constants and kernels of the model that
/// depend on it.
pub trait Space: Copy + Clone + Debug + Default + PartialEq + Send + Sync + 'static {
    /// Number of spatial dimensions (2 or 3).
    const DIM: usize;
    /// Total solid angle of the unit sphere: `2 pi` (circle, rad) or `4 pi` (sr).
    const TOTAL_SOLID_ANGLE: f64;
    /// Factor `M` of the unit-sphere moment
    /// `integral n_i n_j n_k n_l dOmega = M (d_ij d_kl + d_ik d_jl + d_il d_jk)`:
    /// `pi/4` in 2D, `4 pi/15` in 3D (model.md sections 4 and 6).
    const MOMENT4: f64;
    /// Ratio `C / eta` of the constant `C` of eq. 6 that gives an isotropic body of
    /// viscosity `eta` and Poisson ratio 1/4 (eq. 7 = eq. 8): `8/(5 pi)` in 2D,
    /// `3/(2 pi)` in 3D.
    const C_PER_ETA: f64;
    /// Moment of inertia of a uniform particle about its centre per `m a^2`: `1/2` for a
    /// disk, `2/5` for a sphere (the spin's inertia where tangential dashpots are
    /// declared).
    const INERTIA_FACTOR: f64;
    /// The loading axis: the direction platens move along and uniaxial tests load
    /// (`y` = 1 in 2D, `z` = 2 in 3D). The other axes are lateral.
    const AXIS: usize;
    /// Number of independent components of a symmetric tensor (Voigt size): 3 or 6.
    const VOIGT: usize;

    /// Positions, velocities and forces.
    type Vector: Point<Space = Self>;
    /// Angular velocities, orientations (accumulated `dt omega`) and torques: a scalar
    /// about the normal of the plane in 2D, a vector in 3D.
    type Spin: Vector;
    /// A contact's image shift in a periodic domain: whole periods along each axis.
    type Image: Copy
        + Debug
        + Default
        + PartialEq
        + Send
        + Sync
        + 'static
        + Eq
        + std::hash::Hash
        + AsRef<[i32]>
        + AsMut<[i32]>;
    /// Velocity gradients and stresses (`DIM x DIM`).
    type Matrix: Matrix;
    /// The contact density the corrected law estimates every step (eq. 9's `psi`).
    type Density: crate::fabric::DensityEstimate<Self>;
    /// A periodic cell's matrix and other linear maps with glam's arithmetic
    /// ([`DMat2`], [`DMat3`]).
    type CellMatrix: LinearMap<Vector = Self::Vector>;
    /// An array over the Voigt components ([`Self::VOIGT_PAIRS`]): `[T; 3]` or `[T; 6]`
    /// (macroscopic rates, stresses, their control, Voigt matrices).
    type Voigt<T: VoigtItem>: VoigtItem + AsRef<[T]> + AsMut<[T]>;
    /// The index pairs of the Voigt components: `11, 22, 12` in 2D, `11, 22, 33, 23, 13,
    /// 12` in 3D (as [`crate::tensor::Voigt`]).
    const VOIGT_PAIRS: &'static [(usize, usize)];

    /// A Voigt array with every entry `t`.
    fn voigt_splat<T: VoigtItem>(t: T) -> Self::Voigt<T>;

    /// Widths of a periodic cell of matrix `h` across each pair of opposite faces (sides
    /// in 2D): the distance between the planes spanned by the other cell vectors (m).
    fn cell_widths(h: &Self::CellMatrix) -> Self::Vector;

    /// The symmetric velocity gradient `L` of Voigt rates `e` ([`Self::VOIGT_PAIRS`],
    /// engineering shear: `L_ij = L_ji = e_I / 2` for `i != j`).
    fn rate_matrix(e: &[f64]) -> Self::CellMatrix {
        Self::CellMatrix::from_cols_fn(|col| {
            Self::Vector::from_fn(|row| {
                let k = Self::VOIGT_PAIRS
                    .iter()
                    .position(|&(i, j)| (i, j) == (row, col) || (j, i) == (row, col))
                    .expect("every index pair has a Voigt component");
                if row == col {
                    e[k]
                } else {
                    0.5 * e[k]
                }
            })
        })
    }

    /// Index of the Voigt component of the pair `(i, j)` (either order).
    fn voigt_index(i: usize, j: usize) -> usize {
        Self::VOIGT_PAIRS
            .iter()
            .position(|&(a, b)| (a, b) == (i, j) || (b, a) == (i, j))
            .expect("an index pair of the dimension")
    }

    /// Measure of one particle of radius `a`: area `pi a^2` (2D) or volume
    /// `4/3 pi a^3` (3D); the particle mass is this times the material density.
    fn particle_measure(a: f64) -> f64;

    /// Component `i` (`0 <= i < DIM`) of a vector.
    fn component(v: Self::Vector, i: usize) -> f64 {
        v.get(i)
    }

    /// Builds a vector from its first `DIM` components.
    fn from_components(c: &[f64]) -> Self::Vector {
        Self::Vector::from_fn(|i| c[i])
    }

    /// Dot product.
    fn dot(a: Self::Vector, b: Self::Vector) -> f64 {
        a.dot(b)
    }

    /// Euclidean length.
    fn length(v: Self::Vector) -> f64 {
        Self::dot(v, v).sqrt()
    }

    /// The cross-section a load along [`Space::AXIS`] acts on, from the specimen's
    /// extents: the width (m) in 2D, the product of the two lateral extents (m^2) in 3D.
    fn cross_section(extent: Self::Vector) -> f64 {
        (0..Self::DIM)
            .filter(|&k| k != Self::AXIS)
            .map(|k| extent.get(k))
            .product()
    }

    /// Angular momentum per unit mass of a point at `x` moving at `v`: `x x v`.
    fn moment(x: Self::Vector, v: Self::Vector) -> Self::Spin;

    /// The objective dashpot of a contact (module `crate::damping`, docs/theory.md) with
    /// unit normal `n` (first particle to second), coefficients `eta_n`, `eta_t`, lever
    /// arms `l = [l_i, l_j]`, relative velocity of the centres `dv` (`v_j - v_i`, plus
    /// `L r` in a periodic cell) and spins `w = [w_i, w_j]`. The contact point's relative
    /// velocity is `dv - (l_i w_i + l_j w_j) x n`; the slip is its tangential part `s`;
    /// the force on the first particle is `eta_n (dv . n) n + eta_t s`, the torques
    /// `l_i n x eta_t s` and `l_j n x eta_t s`. The one place this formula is written per
    /// dimension.
    fn dashpot(
        n: Self::Vector,
        eta_n: f64,
        eta_t: f64,
        l: [f64; 2],
        dv: Self::Vector,
        w: [Self::Spin; 2],
    ) -> Dashpot<Self>;

    /// The generalised damping block of one contact (the matrix form of
    /// [`Space::dashpot`]), row-major over `(a, p), (b, q)` (`a, b`: the contact's first
    /// and second particle, `p, q < comps`), into `out[..(2 comps)^2]`. `comps` is `DIM`
    /// (velocities only; `eta_t` must then be 0: tangential dashpots come with spins, the
    /// only objective form) or `DIM + Spin::DIM` ([`Space::spin_block`]). Without spins
    /// the entries are `+-eta_n n_p n_q`, computed in that order (with `mirror`, the
    /// entries below the diagonal of each sub-block repeat those above it).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn block(
        comps: usize,
        n: Self::Vector,
        eta_n: f64,
        eta_t: f64,
        l: [f64; 2],
        mirror: bool,
        out: &mut [f64],
    ) {
        if comps == Self::DIM {
            debug_assert!(eta_t == 0.0, "tangential dashpots need spins");
            normal_block(n, eta_n, mirror, out);
            return;
        }
        debug_assert!(
            comps == Self::DIM + <Self::Spin as Vector>::DIM,
            "tangential dashpots need spins"
        );
        Self::spin_block(n, eta_n, eta_t, l, out);
    }

    /// The block with spins (`comps = DIM + Spin::DIM`): `eta_n g_n g_n^T + eta_t G^T G`,
    /// `G` the rows of the contact point's slip (one in 2D, three in 3D).
    fn spin_block(n: Self::Vector, eta_n: f64, eta_t: f64, l: [f64; 2], out: &mut [f64]);

    /// Per-contact weights `w_c` that make `sum_c w_c n n n n` isotropic with mean `mean`
    /// (the exact law's weight system), written into `w`.
    fn isotropic_weights_into(
        normals: &[Self::Vector],
        mean: f64,
        policy: crate::fabric::WeightPolicy,
        w: &mut [f64],
    ) -> Result<crate::fabric::WeightReport>;
}

/// The normal part of a damping block: `+-eta_n n_p n_q` over the two particles.
#[inline]
fn normal_block<V: Vector>(n: V, eta_n: f64, mirror: bool, out: &mut [f64]) {
    let d = V::DIM;
    let w = 2 * d;
    for a in 0..2 {
        for p in 0..d {
            for b in 0..2 {
                for q in 0..d {
                    let s = if a == b { 1.0 } else { -1.0 };
                    let (u, v) = if mirror { (p.min(q), p.max(q)) } else { (p, q) };
                    out[(a * d + p) * w + b * d + q] = s * (eta_n * n.get(u) * n.get(v));
                }
            }
        }
    }
}

/// Two dimensions: disks per unit thickness (the paper's model).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct D2;

impl Space for D2 {
    const DIM: usize = 2;
    const TOTAL_SOLID_ANGLE: f64 = 2.0 * std::f64::consts::PI;
    const MOMENT4: f64 = std::f64::consts::FRAC_PI_4;
    const C_PER_ETA: f64 = 8.0 / (5.0 * std::f64::consts::PI);
    const INERTIA_FACTOR: f64 = 0.5;
    const AXIS: usize = 1;
    const VOIGT: usize = 3;
    type Vector = DVec2;
    type Spin = f64;
    type Image = [i32; 2];
    type Matrix = [[f64; 2]; 2];
    type Density = crate::fabric::FourierPsi;
    type CellMatrix = DMat2;
    type Voigt<T: VoigtItem> = [T; 3];
    const VOIGT_PAIRS: &'static [(usize, usize)] = &[(0, 0), (1, 1), (0, 1)];
    fn voigt_splat<T: VoigtItem>(t: T) -> [T; 3] {
        [t; 3]
    }
    fn cell_widths(h: &DMat2) -> DVec2 {
        let a = h.determinant().abs();
        DVec2::new(a / h.y_axis.length(), a / h.x_axis.length())
    }

    fn particle_measure(a: f64) -> f64 {
        std::f64::consts::PI * a * a
    }
    fn cross_section(extent: DVec2) -> f64 {
        extent.x
    }
    #[inline]
    fn moment(x: DVec2, v: DVec2) -> f64 {
        x.perp_dot(v)
    }
    #[inline]
    fn dashpot(
        n: DVec2,
        eta_n: f64,
        eta_t: f64,
        l: [f64; 2],
        dv: DVec2,
        w: [f64; 2],
    ) -> Dashpot<D2> {
        let t = n.perp();
        let vn = dv.dot(n);
        let s = t.dot(dv) - (l[0] * w[0] + l[1] * w[1]);
        let ts = eta_t * s;
        Dashpot {
            vn,
            slip: s,
            force: n * (eta_n * vn) + t * ts,
            torque: [ts * l[0], ts * l[1]],
        }
    }
    #[inline]
    fn spin_block(n: DVec2, eta_n: f64, eta_t: f64, l: [f64; 2], out: &mut [f64]) {
        let comps = 3;
        let w = 2 * comps;
        let nv = [n.x, n.y];
        // g_n and g_t over the 2 comps entries.
        let t = [-n.y, n.x];
        let mut gn = [0.0; 6];
        let mut gt = [0.0; 6];
        for p in 0..2 {
            gn[p] = -nv[p];
            gn[comps + p] = nv[p];
            gt[p] = -t[p];
            gt[comps + p] = t[p];
        }
        gt[2] = -l[0];
        gt[5] = -l[1];
        for r in 0..w {
            for c in 0..w {
                out[r * w + c] = eta_n * gn[r] * gn[c] + eta_t * gt[r] * gt[c];
            }
        }
    }
    fn isotropic_weights_into(
        normals: &[DVec2],
        mean: f64,
        policy: crate::fabric::WeightPolicy,
        w: &mut [f64],
    ) -> Result<crate::fabric::WeightReport> {
        crate::fabric::solve_isotropic_weights_into(normals, None, mean, None, policy, w)
    }
}

/// Three dimensions: spheres (model.md section 6): the constants, vector and spin types,
/// the objective dashpot kernels, the fitted contact density
/// ([`SphericalPsi`](crate::fabric::SphericalPsi): real spherical harmonics of degrees 0,
/// 2, 4) and the exact weight system over the 15 harmonics
/// ([`solve_isotropic_weights_3d_into`](crate::fabric::solve_isotropic_weights_3d_into)).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct D3;

/// `[n]_x w = n x w` and the tangential rows `G` of a 3D contact: the slip is
/// `s = P (v_j - v_i) + l_i n x w_i + l_j n x w_j`, `P = I - n n`.
fn sphere_slip_rows(n: DVec3, l: [f64; 2], comps: usize) -> [[f64; 12]; 3] {
    let mut g = [[0.0; 12]; 3];
    let nv = [n.x, n.y, n.z];
    for k in 0..3 {
        for p in 0..3 {
            let pk = if k == p { 1.0 } else { 0.0 } - nv[k] * nv[p];
            g[k][p] = -pk;
            g[k][comps + p] = pk;
        }
        if comps == 6 {
            // (n x w)_k = eps_kpq n_p w_q: the coefficient of w_q.
            for q in 0..3 {
                let mut c = 0.0;
                for p in 0..3 {
                    c += levi_civita(k, p, q) * nv[p];
                }
                g[k][3 + q] = l[0] * c;
                g[k][comps + 3 + q] = l[1] * c;
            }
        }
    }
    g
}

fn levi_civita(i: usize, j: usize, k: usize) -> f64 {
    match (i, j, k) {
        (0, 1, 2) | (1, 2, 0) | (2, 0, 1) => 1.0,
        (0, 2, 1) | (2, 1, 0) | (1, 0, 2) => -1.0,
        _ => 0.0,
    }
}

impl Space for D3 {
    const DIM: usize = 3;
    const TOTAL_SOLID_ANGLE: f64 = 4.0 * std::f64::consts::PI;
    const MOMENT4: f64 = 4.0 * std::f64::consts::PI / 15.0;
    const C_PER_ETA: f64 = 3.0 / (2.0 * std::f64::consts::PI);
    const INERTIA_FACTOR: f64 = 0.4;
    const AXIS: usize = 2;
    const VOIGT: usize = 6;
    type Vector = DVec3;
    type Spin = DVec3;
    type Image = [i32; 3];
    type Matrix = [[f64; 3]; 3];
    type Density = crate::fabric::SphericalPsi;
    type CellMatrix = DMat3;
    type Voigt<T: VoigtItem> = [T; 6];
    const VOIGT_PAIRS: &'static [(usize, usize)] =
        &[(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)];
    fn voigt_splat<T: VoigtItem>(t: T) -> [T; 6] {
        [t; 6]
    }
    fn cell_widths(h: &DMat3) -> DVec3 {
        let v = h.determinant().abs();
        let (a, b, c) = (h.x_axis, h.y_axis, h.z_axis);
        DVec3::new(
            v / b.cross(c).length(),
            v / c.cross(a).length(),
            v / a.cross(b).length(),
        )
    }

    fn particle_measure(a: f64) -> f64 {
        4.0 / 3.0 * std::f64::consts::PI * a * a * a
    }
    fn moment(x: DVec3, v: DVec3) -> DVec3 {
        x.cross(v)
    }
    #[inline]
    fn dashpot(
        n: DVec3,
        eta_n: f64,
        eta_t: f64,
        l: [f64; 2],
        dv: DVec3,
        w: [DVec3; 2],
    ) -> Dashpot<D3> {
        let vn = dv.dot(n);
        let wc = w[0] * l[0] + w[1] * l[1];
        let s = dv - n * vn - wc.cross(n);
        let fs = s * eta_t;
        let nf = n.cross(fs);
        Dashpot {
            vn,
            slip: s.length(),
            force: n * (eta_n * vn) + fs,
            torque: [nf * l[0], nf * l[1]],
        }
    }
    fn spin_block(n: DVec3, eta_n: f64, eta_t: f64, l: [f64; 2], out: &mut [f64]) {
        let comps = 6;
        let w = 2 * comps;
        let mut gn = [0.0; 12];
        for p in 0..3 {
            gn[p] = -n[p];
            gn[comps + p] = n[p];
        }
        let g = sphere_slip_rows(n, l, comps);
        for r in 0..w {
            for c in 0..w {
                let t: f64 = (0..3).map(|k| g[k][r] * g[k][c]).sum();
                out[r * w + c] = eta_n * gn[r] * gn[c] + eta_t * t;
            }
        }
    }
    fn isotropic_weights_into(
        normals: &[DVec3],
        mean: f64,
        policy: crate::fabric::WeightPolicy,
        w: &mut [f64],
    ) -> Result<crate::fabric::WeightReport> {
        crate::fabric::solve_isotropic_weights_3d_into(normals, None, mean, None, policy, w)
    }
}

/// Checks that every component of `v` is finite.
pub(crate) fn finite_vec<V: Vector>(what: &'static str, v: V) -> Result<V> {
    for i in 0..V::DIM {
        crate::error::finite(what, v.get(i))?;
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unit-circle moment by brute-force quadrature matches `MOMENT4`:
    /// `integral n_x^4 = 3 M`, `integral n_x^2 n_y^2 = M`.
    #[test]
    fn circle_moment() {
        let n = 64;
        let (mut xxxx, mut xxyy) = (0.0, 0.0);
        for q in 0..n {
            let t = 2.0 * std::f64::consts::PI * q as f64 / n as f64;
            let (s, c) = t.sin_cos();
            xxxx += c.powi(4);
            xxyy += c * c * s * s;
        }
        let w = D2::TOTAL_SOLID_ANGLE / n as f64;
        approx::assert_relative_eq!(xxxx * w, 3.0 * D2::MOMENT4, max_relative = 1e-14);
        approx::assert_relative_eq!(xxyy * w, D2::MOMENT4, max_relative = 1e-14);
    }

    /// The 3D constant of model.md section 6: `eta_hat = 2 m C / (r^2 psi gamma)` with
    /// `C = 3 eta/(2 pi)` is `4 a^3 rho eta/(r^2 psi gamma)`.
    #[test]
    fn sphere_constants() {
        let a: f64 = 0.7;
        let m = D3::particle_measure(a);
        approx::assert_relative_eq!(
            2.0 * m * D3::C_PER_ETA,
            4.0 * a.powi(3),
            max_relative = 1e-15
        );
        let m2 = D2::particle_measure(a);
        approx::assert_relative_eq!(
            2.0 * m2 * D2::C_PER_ETA,
            16.0 / 5.0 * a * a,
            max_relative = 1e-15
        );
    }

    /// A block applied to the generalised velocities gives the dashpot's forces and
    /// torques (minus them: `C V` is the drag), and a rigid rotation gives none, in 3D.
    #[test]
    fn sphere_block_matches_dashpot_and_is_objective() {
        let (xi, xj) = (DVec3::new(0.3, -0.2, 0.1), DVec3::new(1.1, 0.5, -0.4));
        let (ai, aj) = (0.45, 0.7);
        let r = xj - xi;
        let n = r / r.length();
        let s = r.length() / (ai + aj);
        let l = [ai * s, aj * s];
        let mut b = [0.0; 144];
        D3::block(6, n, 2.0, 0.7, l, false, &mut b);
        let (vi, vj) = (DVec3::new(0.2, -0.1, 0.4), DVec3::new(-0.3, 0.6, 0.05));
        let (wi, wj) = (DVec3::new(0.1, 0.7, -0.2), DVec3::new(-0.5, 0.2, 0.3));
        let v = [
            vi.x, vi.y, vi.z, wi.x, wi.y, wi.z, vj.x, vj.y, vj.z, wj.x, wj.y, wj.z,
        ];
        let cv: Vec<f64> = (0..12)
            .map(|r| (0..12).map(|c| b[r * 12 + c] * v[c]).sum())
            .collect();
        let d = D3::dashpot(n, 2.0, 0.7, l, vj - vi, [wi, wj]);
        let want = [
            -d.force.x,
            -d.force.y,
            -d.force.z,
            -d.torque[0].x,
            -d.torque[0].y,
            -d.torque[0].z,
            d.force.x,
            d.force.y,
            d.force.z,
            -d.torque[1].x,
            -d.torque[1].y,
            -d.torque[1].z,
        ];
        for k in 0..12 {
            assert!(
                (cv[k] - want[k]).abs() < 1e-14,
                "{k}: {} vs {}",
                cv[k],
                want[k]
            );
        }
        // V^T C V is the dissipation eta_n vn^2 + eta_t slip^2.
        let p: f64 = (0..12).map(|k| v[k] * cv[k]).sum();
        let diss = 2.0 * d.vn * d.vn + 0.7 * d.slip * d.slip;
        assert!((p - diss).abs() < 1e-14 * diss.max(1.0));
        // Rigid rotation and translation: no force.
        let om = DVec3::new(0.3, -1.1, 0.6);
        let (ui, uj) = (om.cross(xi) + DVec3::X, om.cross(xj) + DVec3::X);
        let d = D3::dashpot(n, 2.0, 0.7, l, uj - ui, [om, om]);
        assert!(d.force.length() < 1e-15 && d.torque[0].length() < 1e-15);
        let v = [
            ui.x, ui.y, ui.z, om.x, om.y, om.z, uj.x, uj.y, uj.z, om.x, om.y, om.z,
        ];
        for row in 0..12 {
            let f: f64 = (0..12).map(|c| b[row * 12 + c] * v[c]).sum();
            assert!(f.abs() < 1e-14, "row {row}: {f}");
        }
    }

    /// The 2D kernels: block times velocities is minus the dashpot; the dashpot is
    /// objective; the 3D kernel restricted to the plane agrees with the 2D one.
    #[test]
    fn disk_kernels_agree_with_the_sphere_ones_in_the_plane() {
        let n2 = DVec2::new(0.6, 0.8);
        let l = [0.4, 0.55];
        let (dv, w) = (DVec2::new(0.3, -0.7), [0.2, -0.9]);
        let d2 = D2::dashpot(n2, 1.5, 0.3, l, dv, w);
        let d3 = D3::dashpot(
            n2.extend(0.0),
            1.5,
            0.3,
            l,
            dv.extend(0.0),
            [DVec3::Z * w[0], DVec3::Z * w[1]],
        );
        assert!((d2.force.extend(0.0) - d3.force).length() < 1e-15);
        assert!((d2.torque[0] - d3.torque[0].z).abs() < 1e-15);
        assert!((d2.torque[1] - d3.torque[1].z).abs() < 1e-15);
        assert!((d2.slip.abs() - d3.slip).abs() < 1e-15);
        let mut b = [0.0; 36];
        D2::block(3, n2, 1.5, 0.3, l, false, &mut b);
        let v = [0.0, 0.0, w[0], dv.x, dv.y, w[1]];
        let cv: Vec<f64> = (0..6)
            .map(|r| (0..6).map(|c| b[r * 6 + c] * v[c]).sum())
            .collect();
        let want = [
            -d2.force.x,
            -d2.force.y,
            -d2.torque[0],
            d2.force.x,
            d2.force.y,
            -d2.torque[1],
        ];
        for k in 0..6 {
            assert!((cv[k] - want[k]).abs() < 1e-15);
        }
    }

    /// The 3x3 inverse by cofactors, and singular matrices refused.
    #[test]
    fn matrix_inverse() {
        let m = [[2.0, 0.5, -0.3], [0.1, 1.5, 0.7], [-0.4, 0.2, 3.0]];
        let inv = Matrix::inverse(&m).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                let p: f64 = (0..3).map(|k| m[i][k] * inv[k][j]).sum();
                assert!((p - if i == j { 1.0 } else { 0.0 }).abs() < 1e-15);
            }
        }
        assert!(Matrix::inverse(&[[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 0.0]]).is_none());
        assert!(Matrix::inverse(&[[1.0, 2.0], [2.0, 4.0]]).is_none());
        assert_eq!(
            Matrix::inverse(&[[2.0, 0.0], [0.0, 4.0]]),
            Some([[0.5, 0.0], [0.0, 0.25]])
        );
    }

    /// The generic vector operations forward to glam's (same bits), and the helpers.
    #[test]
    fn vector_operations() {
        let a = DVec2::new(0.1, 0.7);
        let b = DVec2::new(-0.3, 0.25);
        assert_eq!(Vector::dot(a, b), a.dot(b));
        assert_eq!(Vector::length(a), a.length());
        assert_eq!(<DVec3 as Vector>::axis(2), DVec3::Z);
        assert_eq!(<f64 as Vector>::from_fn(|_| 3.0), 3.0);
        assert!(Vector::first_bad(DVec2::new(1.0, f64::NAN)).is_nan());
        assert_eq!(D2::cross_section(DVec2::new(2.0, 5.0)), 2.0);
        assert_eq!(D3::cross_section(DVec3::new(2.0, 3.0, 5.0)), 6.0);
        assert_eq!(D2::moment(DVec2::X, DVec2::Y), 1.0);
        assert_eq!(D3::moment(DVec3::X, DVec3::Y), DVec3::Z);
    }
}
