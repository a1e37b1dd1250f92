//! The dimension layer: everything that differs between 2D disks and 3D spheres.
//!
//! Physics code is written once against [`Space`]; [`D2`] (disks, [`DVec2`]) is what the
//! paper treats. A `D3` on `DVec3` is added by implementing this trait: the constants
//! below are all the dimension-dependent numbers the model uses (model.md sections 1-6).

use glam::{DVec2, DVec3};
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Mul, Neg, Sub, SubAssign};

/// A spatial dimension: its vector type and the constants of the model that depend on it.
pub trait Space: Copy + Clone + Debug + Default + Send + Sync + 'static {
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

    /// The vector type (f64 components).
    type Vector: Copy
        + Debug
        + Default
        + PartialEq
        + Send
        + Sync
        + Add<Output = Self::Vector>
        + Sub<Output = Self::Vector>
        + Mul<f64, Output = Self::Vector>
        + Neg<Output = Self::Vector>
        + AddAssign
        + SubAssign;

    /// Measure of one particle of radius `a`: area `pi a^2` (2D) or volume
    /// `4/3 pi a^3` (3D); the particle mass is this times the material density.
    fn particle_measure(a: f64) -> f64;

    /// Component `i` (`0 <= i < DIM`) of a vector.
    fn component(v: Self::Vector, i: usize) -> f64;

    /// Builds a vector from its first `DIM` components.
    fn from_components(c: &[f64]) -> Self::Vector;

    /// Dot product.
    fn dot(a: Self::Vector, b: Self::Vector) -> f64;

    /// Euclidean length.
    fn length(v: Self::Vector) -> f64 {
        Self::dot(v, v).sqrt()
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
    type Vector = DVec2;

    fn particle_measure(a: f64) -> f64 {
        std::f64::consts::PI * a * a
    }
    fn component(v: DVec2, i: usize) -> f64 {
        v[i]
    }
    fn from_components(c: &[f64]) -> DVec2 {
        DVec2::new(c[0], c[1])
    }
    fn dot(a: DVec2, b: DVec2) -> f64 {
        a.dot(b)
    }
}

/// Three dimensions: spheres (model.md section 6). The constants are in place so that
/// the tensor layer works in 3D; a 3D contact density and engine are future work.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct D3;

impl Space for D3 {
    const DIM: usize = 3;
    const TOTAL_SOLID_ANGLE: f64 = 4.0 * std::f64::consts::PI;
    const MOMENT4: f64 = 4.0 * std::f64::consts::PI / 15.0;
    const C_PER_ETA: f64 = 3.0 / (2.0 * std::f64::consts::PI);
    const INERTIA_FACTOR: f64 = 0.4;
    type Vector = DVec3;

    fn particle_measure(a: f64) -> f64 {
        4.0 / 3.0 * std::f64::consts::PI * a * a * a
    }
    fn component(v: DVec3, i: usize) -> f64 {
        v[i]
    }
    fn from_components(c: &[f64]) -> DVec3 {
        DVec3::new(c[0], c[1], c[2])
    }
    fn dot(a: DVec3, b: DVec3) -> f64 {
        a.dot(b)
    }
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
}
