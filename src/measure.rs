//! Observers: specimen geometry, strain, `eta_meas` (paper eq. 10), fabric, stress and
//! the power balance. Computed by [`Simulation::observe`](crate::Simulation::observe),
//! only when the caller asks (an observer that is due), never inside a step.

use crate::space::{Matrix, Point, Space, Vector, D2};
use crate::tensor::Tensor4;
#[cfg(test)]
use glam::DVec2;

/// Mean diameters by which an outermost particle's face must stand beyond the next one's
/// to count as a stray particle, left out of the envelope ([`Extent::of`]).
pub const STRAY_GAP: f64 = 2.0;

/// Axis-aligned envelope of the particles: `min(x - a)`, `max(x + a)` per axis (m),
/// without stray particles ([`Extent::of`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extent<S: Space = D2> {
    /// Lower corner (m).
    pub lo: S::Vector,
    /// Upper corner (m).
    pub hi: S::Vector,
}

impl<S: Space> Extent<S> {
    /// The envelope of particles at `x` with radii `r`, without stray particles: along
    /// each axis and side, an outermost particle whose face lies more than
    /// [`STRAY_GAP`] mean diameters beyond the next one's is left out (up to 1 % of the
    /// particles per side; none in an assembly of fewer than 100), so that one sphere
    /// that has drifted away from the specimen does not set its width, area and the
    /// stress behind `eta_meas`. Where no particle stands apart the envelope is the
    /// bounding box ([`Self::bounding`]) exactly.
    pub fn of<V: Point<Space = S>>(x: &[V], r: &[f64]) -> Self
    where
        S: Space<Vector = V>,
    {
        let n = x.len().min(r.len());
        let mut lo = V::splat(f64::INFINITY);
        let mut hi = V::splat(f64::NEG_INFINITY);
        // The second-outermost faces: a stray particle shows as a gap to them.
        let mut lo2 = lo;
        let mut hi2 = hi;
        let mut sum_r = 0.0;
        for (p, &a) in x.iter().zip(r) {
            sum_r += a;
            for k in 0..S::DIM {
                let (l, h) = (p.get(k) - a, p.get(k) + a);
                if l < lo.get(k) {
                    lo2.set(k, lo.get(k));
                    lo.set(k, l);
                } else if l < lo2.get(k) {
                    lo2.set(k, l);
                }
                if h > hi.get(k) {
                    hi2.set(k, hi.get(k));
                    hi.set(k, h);
                } else if h > hi2.get(k) {
                    hi2.set(k, h);
                }
            }
        }
        let cap = n / 100;
        if cap == 0 {
            return Self { lo, hi };
        }
        let gap = STRAY_GAP * 2.0 * sum_r / n as f64;
        for k in 0..S::DIM {
            if lo2.get(k) - lo.get(k) > gap {
                lo.set(k, Self::trimmed(x, r, k, -1.0, gap, cap));
            }
            if hi.get(k) - hi2.get(k) > gap {
                hi.set(k, Self::trimmed(x, r, k, 1.0, gap, cap));
            }
        }
        Self { lo, hi }
    }

    /// The face along axis `k` on side `sign` (+1 upper, -1 lower) after leaving out up to
    /// `cap` outermost particles that each stand more than `gap` beyond the next.
    fn trimmed<V: Point<Space = S>>(
        x: &[V],
        r: &[f64],
        k: usize,
        sign: f64,
        gap: f64,
        cap: usize,
    ) -> f64
    where
        S: Space<Vector = V>,
    {
        // Faces measured outwards, largest first.
        let mut f: Vec<f64> = x.iter().zip(r).map(|(p, &a)| sign * p.get(k) + a).collect();
        let m = (cap + 1).min(f.len() - 1);
        f.select_nth_unstable_by(m, |a, b| b.total_cmp(a));
        f[..=m].sort_unstable_by(|a, b| b.total_cmp(a));
        // The outermost particle that does not stand apart from the one inside it.
        let mut first = 0;
        while first < cap && f[first] - f[first + 1] > gap {
            first += 1;
        }
        // More stray particles than the cap: a part of the specimen, not a stray one; the
        // bounding face.
        let face = if f[first] - f[first + 1] > gap {
            f[0]
        } else {
            f[first]
        };
        sign * face
    }

    /// The bounding box of particles at `x` with radii `r` (`min(x - a)`, `max(x + a)`
    /// per axis), stray particles included.
    pub fn bounding<V: Point<Space = S>>(x: &[V], r: &[f64]) -> Self
    where
        S: Space<Vector = V>,
    {
        let mut lo = V::splat(f64::INFINITY);
        let mut hi = V::splat(f64::NEG_INFINITY);
        for (p, &a) in x.iter().zip(r) {
            lo = lo.min(*p - V::splat(a));
            hi = hi.max(*p + V::splat(a));
        }
        Self { lo, hi }
    }
    /// The extent along each axis, `hi - lo` (m).
    pub fn size(&self) -> S::Vector {
        self.hi - self.lo
    }
    /// Width (m): the extent along x.
    pub fn width(&self) -> f64 {
        self.hi.get(0) - self.lo.get(0)
    }
    /// Height (m): the extent along the loading axis ([`Space::AXIS`]).
    pub fn height(&self) -> f64 {
        self.hi.get(S::AXIS) - self.lo.get(S::AXIS)
    }
    /// Area (m^2; volume in 3D, m^3): the product of the extents, the specimen measure
    /// used for `gamma`.
    pub fn area(&self) -> f64 {
        let e = self.size();
        (1..S::DIM).fold(e.get(0), |p, k| p * e.get(k))
    }
}

/// Everything an observer reports about the assembly at one instant.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(
    feature = "serde",
    serde(bound(serialize = "S::Matrix: serde::Serialize"))
)]
pub struct Observation<S: Space = D2> {
    /// Time (s).
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    /// Specimen height `h` (m): distance between the mean heights of the top and bottom
    /// groups (the envelope height when there are none).
    pub height: f64,
    /// Envelope width (m).
    pub width: f64,
    /// Envelope area (m^2; volume in 3D).
    pub area: f64,
    /// Engineering strain `h / h0 - 1` (positive in tension).
    pub strain: f64,
    /// True strain rate `hdot / h` (1/s).
    pub strain_rate: f64,
    /// Axial stress (`sigma_yy` in 2D, force per length; `sigma_zz` in 3D; positive in
    /// tension): the loading's prescribed stress if it has one, else the Love-Weber value.
    pub axial_stress: f64,
    /// `eta_meas = sigma / (hdot / h)` (paper eq. 10), Pa s.
    pub eta_meas: f64,
    /// Lateral ratio `-L_xx / (hdot / h)` (3D: the mean of the two lateral `L_kk`), `L`
    /// from a least-squares affine fit of the particle velocities.
    pub lateral_ratio: f64,
    /// Mean coordination `Z = 2 N_c / N`.
    pub coordination: f64,
    /// Particles with fewer than 3 contacts (rattlers in 2D).
    pub rattlers: usize,
    /// Macroscopic density `gamma` = mass / envelope area (kg/m^2; kg/m^3 in 3D).
    pub gamma: f64,
    /// Love-Weber stress `sigma_ij = (1/A) sum_c f_i r_j` (force per length in 2D).
    pub stress: S::Matrix,
    /// Discrete `eta_ijkl` of the current contacts (Love-Weber, eq. 4).
    pub eta_tensor: Tensor4<S>,
    /// Uniaxial response of `eta_tensor` along the loading axis: the affine `eta` (Pa s). NaN, by design,
    /// when the contacts define no uniaxial response (a singular tensor, e.g. no contact
    /// left): the one observer value that is undefined rather than an error, so that an
    /// observer loop over a specimen that tears keeps running.
    pub eta_affine: f64,
    /// Lateral ratio of `eta_tensor` under uniaxial stress (NaN as `eta_affine`).
    pub affine_lateral_ratio: f64,
    /// Dissipation `sum_c eta_hat ((V_j - V_i).n)^2` (W per unit thickness). With
    /// [`external_power`](Self::external_power), paired with the geometry, coefficients
    /// and loads the velocities were solved with (see
    /// [`EnergyIdentity`](crate::integrate::EnergyIdentity)).
    pub dissipation: f64,
    /// Power of the inertia-free regularisation drag paired with the same velocities
    /// ([`StepInfo::regularisation_power`](crate::integrate::StepInfo::regularisation_power));
    /// zero for the other integrators. Inertia-free: `external_power = dissipation +
    /// regularisation_dissipation` to round-off.
    pub regularisation_dissipation: f64,
    /// External power: loads and prescribed platens (W per unit thickness).
    pub external_power: f64,
    /// Kinetic energy (J per unit thickness).
    pub kinetic_energy: f64,
}

/// The surface layer of a bounded specimen: the particles whose centre lies within
/// `width` (m) of a face of the envelope ([`Extent`]), every face (the free surfaces and
/// the platen faces). Hold them at the affine velocity to measure the interior
/// ([`crate::periodic::homogenise_kinematic`]).
pub fn surface_layer<S: Space>(x: &[S::Vector], radii: &[f64], width: f64) -> Vec<bool> {
    surface_layer_in::<S>(x, radii, width, &[None; 3])
}

/// [`surface_layer`] in a domain periodic along some axes (`periods[k]` set, as in
/// [`crate::contact::AssemblyState::periods`]): the faces normal to a periodic axis are
/// seams, not surfaces, and hold nobody.
pub fn surface_layer_in<S: Space>(
    x: &[S::Vector],
    radii: &[f64],
    width: f64,
    periods: &[Option<f64>; 3],
) -> Vec<bool> {
    let e = Extent::<S>::of(x, radii);
    x.iter()
        .map(|p| {
            (0..S::DIM)
                .filter(|&k| periods[k].is_none())
                .any(|k| p.get(k) - e.lo.get(k) < width || e.hi.get(k) - p.get(k) < width)
        })
        .collect()
}

/// The area (volume) of the envelope of particles at `x` with radii `r` in a domain
/// periodic along some axes: the period along those, the envelope's extent along the
/// others (m^2 in 2D, m^3 in 3D).
pub fn envelope_area_in<S: Space>(x: &[S::Vector], r: &[f64], periods: &[Option<f64>; 3]) -> f64 {
    let e = Extent::<S>::of(x, r).size();
    (0..S::DIM).fold(1.0, |a, k| a * periods[k].unwrap_or(e.get(k)))
}

/// Specimen height between the platens and its rate: the mass-weighted mean height of
/// the [`Group::Top`](crate::Group::Top) particles minus that of the
/// [`Group::Bottom`](crate::Group::Bottom) ones, `(h, hdot)`; `None` without both groups.
pub fn platen_height<S: Space>(
    x: &[S::Vector],
    v: &[S::Vector],
    m: &[f64],
    g: &[crate::Group],
) -> Option<(f64, f64)> {
    let mut s = [(0.0, 0.0, 0.0); 3];
    for i in 0..x.len() {
        let e = &mut s[g[i].index()];
        e.0 += m[i] * x[i].get(S::AXIS);
        e.1 += m[i] * v[i].get(S::AXIS);
        e.2 += m[i];
    }
    let (t, b) = (
        s[crate::Group::Top.index()],
        s[crate::Group::Bottom.index()],
    );
    (t.2 > 0.0 && b.2 > 0.0).then(|| (t.0 / t.2 - b.0 / b.2, t.1 / t.2 - b.1 / b.2))
}

/// Least-squares velocity gradient `L` with `v ~ L x + c` (zero when the positions do
/// not span the space).
pub fn affine_fit<V: Point>(x: &[V], v: &[V]) -> <V::Space as Space>::Matrix {
    let d = V::DIM;
    let n = x.len().max(1) as f64;
    let sum = |s: &[V]| s.iter().fold(V::ZERO, |a, b| a + *b);
    let xm = sum(x) / n;
    let vm = sum(v) / n;
    let mut sxx = <V::Space as Space>::Matrix::default();
    let mut b = <V::Space as Space>::Matrix::default();
    for (p, u) in x.iter().zip(v) {
        let (dx, du) = (*p - xm, *u - vm);
        for i in 0..d {
            for j in 0..d {
                *sxx.at(i, j) += dx.get(i) * dx.get(j);
                *b.at(i, j) += du.get(i) * dx.get(j);
            }
        }
    }
    let mut l = <V::Space as Space>::Matrix::default();
    let Some(inv) = sxx.inverse() else {
        return l;
    };
    for i in 0..d {
        for j in 0..d {
            *l.at(i, j) = (1..d).fold(b.get(i, 0) * inv.get(0, j), |acc, k| {
                acc + b.get(i, k) * inv.get(k, j)
            });
        }
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Group;

    /// A velocity field that is exactly affine, `v = L x + c`, gives back `L` to round-off.
    #[test]
    fn affine_fit_recovers_an_affine_field() {
        let l = [[0.3, -0.7], [0.2, 1.1]];
        let c = DVec2::new(0.5, -2.0);
        let x: Vec<DVec2> = (0..40)
            .map(|k| DVec2::new((k as f64 * 0.37).sin() * 3.0, (k as f64 * 0.91).cos() * 2.0))
            .collect();
        let v: Vec<DVec2> = x
            .iter()
            .map(|p| DVec2::new(l[0][0] * p.x + l[0][1] * p.y, l[1][0] * p.x + l[1][1] * p.y) + c)
            .collect();
        let fit = affine_fit(&x, &v);
        for i in 0..2 {
            for j in 0..2 {
                assert!((fit[i][j] - l[i][j]).abs() < 1e-13, "{fit:?}");
            }
        }
        // Collinear points: no fit, zero gradient.
        let line: Vec<DVec2> = (0..5).map(|k| DVec2::splat(k as f64)).collect();
        assert_eq!(affine_fit(&line, &line), [[0.0; 2]; 2]);
    }

    /// A stray particle far outside a block does not set the envelope; the bounding box
    /// does include it; a block without strays is its bounding box exactly; more strays
    /// than the cap (a part of the specimen) count; under 100 particles nothing is left
    /// out.
    #[test]
    fn envelope_leaves_out_stray_particles() {
        use glam::DVec3;
        let mut x: Vec<DVec3> = (0..1000)
            .map(|k| DVec3::new((k % 10) as f64, ((k / 10) % 10) as f64, (k / 100) as f64))
            .collect();
        let mut r = vec![0.5; x.len()];
        let block = Extent::<crate::D3>::of(&x, &r);
        assert_eq!(block, Extent::<crate::D3>::bounding(&x, &r));
        assert_eq!(
            (block.lo, block.hi),
            (DVec3::splat(-0.5), DVec3::splat(9.5))
        );
        x[555] = DVec3::new(4.0, 30.0, 5.0);
        let e = Extent::<crate::D3>::of(&x, &r);
        assert_eq!((e.lo, e.hi), (block.lo, block.hi));
        assert_eq!(Extent::<crate::D3>::bounding(&x, &r).hi.y, 30.5);
        // Two strays one behind the other are both left out; the lower face too.
        x[556] = DVec3::new(4.0, 20.0, 5.0);
        x[557] = DVec3::new(-12.0, 5.0, 5.0);
        let e = Extent::<crate::D3>::of(&x, &r);
        assert_eq!((e.lo, e.hi), (block.lo, block.hi));
        // Eleven particles apart from the rest: more than 1 %, they count.
        for k in 0..11 {
            x[600 + k] = DVec3::new(k as f64, 40.0, 5.0);
        }
        let e = Extent::<crate::D3>::of(&x, &r);
        assert_eq!(e.hi.y, 40.5);
        // A small assembly: nothing left out.
        let (xs, rs) = (&x[550..600], &mut r[550..600]);
        assert_eq!(
            Extent::<crate::D3>::of(xs, rs),
            Extent::<crate::D3>::bounding(xs, rs)
        );
    }

    /// The platen height needs both groups; the mass-weighted means otherwise.
    #[test]
    fn platen_height_needs_both_groups() {
        let x = [
            DVec2::new(0.0, 0.0),
            DVec2::new(1.0, 4.0),
            DVec2::new(0.0, 6.0),
        ];
        let v = [DVec2::ZERO, DVec2::new(0.0, 1.0), DVec2::new(0.0, 3.0)];
        let m = [1.0, 1.0, 3.0];
        let free = [Group::Free; 3];
        assert_eq!(platen_height::<D2>(&x, &v, &m, &free), None);
        let top_only = [Group::Free, Group::Top, Group::Top];
        assert_eq!(platen_height::<D2>(&x, &v, &m, &top_only), None);
        let g = [Group::Bottom, Group::Top, Group::Top];
        // Top: (4 + 3 * 6) / 4 = 5.5, rate (1 + 9) / 4 = 2.5.
        assert_eq!(platen_height::<D2>(&x, &v, &m, &g), Some((5.5, 2.5)));
        let e = Extent::of(&x, &[0.5, 0.5, 1.0]);
        assert_eq!((e.width(), e.height(), e.area()), (2.5, 7.5, 18.75));
    }
}
