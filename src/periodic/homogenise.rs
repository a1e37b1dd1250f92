//! The damping system of a periodic cell and its homogenisation: the relaxed tensor.
//!
//! With the velocity split `V_i = L x_i + u_i` (macroscopic gradient `L`, symmetric,
//! parametrised by the Voigt rates `e = (L_xx, L_yy, 2 L_xy)`), contact `c` of branch
//! vector `r` sees the relative velocity `dv = u_j - u_i + L r` and carries the force
//! `K_c dv` on `i`, `K_c = eta_n n n^T + eta_t (I - n n^T)`. The dissipation
//! `W = 1/2 sum_c dv^T K_c dv` is quadratic in `(u, e)`:
//!
//! `W = 1/2 u^T C u + u^T B e + 1/2 e^T D e`,
//!
//! `C` the damping matrix (the periodic weighted Laplacian), `B` the coupling of each
//! particle to the three affine modes and `D_IJ = sum_c (E_I r)^T K_c (E_J r)`. The
//! affine tensor is `D / A` (Voigt; eq. 4 as a Love-Weber sum, with tangential dashpots
//! the tensor of docs/theory.md), and eliminating the fluctuations (force balance
//! `C u = -B e`) leaves the relaxed tensor `(D - B^T C^-1 B) / A`: one factorisation of
//! `C`, three solves.
// Small fixed-size matrices read best with index loops.
#![allow(clippy::needless_range_loop)]

use crate::contact::ContactList;
use crate::damping::{lever_arms, Dof, DofMap, OrderingPolicy, SparseSystem};
use crate::error::{positive, Error, Result};
use crate::space::{voigt_at, voigt_get, voigt_mode, voigt_zero, Space, Vector, VoigtMatrix, D2};
use crate::tensor::Tensor4;

use super::cell::PeriodicAssembly;

/// The 4th-order tensor of a Voigt matrix (engineering shear: `sigma_I = m_IJ e_J`,
/// `e_12 = 2 epsdot_12`), so that `eta_ijkl = m[I(ij)][I(kl)]` ([`Space::VOIGT_PAIRS`]).
pub fn tensor_from_voigt<S: Space>(m: &VoigtMatrix<S>) -> Tensor4<S> {
    Tensor4::from_fn(|i, j, k, l| voigt_get::<S>(m, S::voigt_index(i, j), S::voigt_index(k, l)))
}

/// `E_I r` for the Voigt modes (2D: `(r_x, 0)`, `(0, r_y)`, `(r_y, r_x) / 2`), into
/// `out[..VOIGT]`.
#[inline]
pub(crate) fn modes_into<S: Space>(r: S::Vector, out: &mut [S::Vector; 6]) {
    for (g, &pair) in out.iter_mut().zip(S::VOIGT_PAIRS) {
        *g = voigt_mode(r, pair);
    }
}

/// `K v` for `K = eta_n n n^T + eta_t (I - n n^T)`.
#[inline]
pub(crate) fn apply_k<V: Vector>(n: V, eta_n: f64, eta_t: f64, v: V) -> V {
    let vn = v.dot(n);
    n * (eta_n * vn) + (v - n * vn) * eta_t
}

/// Relaxed and affine tensors of a periodic configuration.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize),
    serde(bound(serialize = "crate::space::VoigtMatrix<S>: serde::Serialize"))
)]
pub struct Homogenised<S: Space = D2> {
    /// Affine (Voigt, Love-Weber) tensor `D / A` (Pa s).
    pub affine: Tensor4<S>,
    /// Relaxed tensor `(D - B^T C^-1 B) / A` (Pa s): the response once the particles have
    /// found their non-affine fluctuations.
    pub relaxed: Tensor4<S>,
    /// The affine Voigt matrix.
    pub affine_voigt: VoigtMatrix<S>,
    /// The relaxed Voigt matrix.
    pub relaxed_voigt: VoigtMatrix<S>,
}

/// Isotropic summary of a tensor: the nearest isotropic tensor's bulk and shear
/// viscosities, and the uniaxial response along the loading axis (y in 2D, z in 3D).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Moduli {
    /// Bulk viscosity `lambda + 2 mu / DIM` (mean stress over volumetric strain rate;
    /// `lambda + mu` in 2D), Pa s.
    pub bulk: f64,
    /// Shear viscosity `mu` (Pa s).
    pub shear: f64,
    /// Uniaxial response along the loading axis, `sigma_aa / epsdot_aa` (Pa s).
    pub uniaxial: f64,
    /// Lateral ratio `-epsdot_bb / epsdot_aa` under uniaxial stress along the loading
    /// axis.
    pub lateral_ratio: f64,
    /// Relative anisotropy ([`Tensor4::anisotropy`]).
    pub anisotropy: f64,
}

impl Moduli {
    /// The summary of `t`.
    ///
    /// Errors: a singular tensor (no uniaxial response).
    pub fn of<S: Space>(t: &Tensor4<S>) -> Result<Self> {
        let iso = t.isotropic_part();
        let mu = 0.5 * (iso.mu_a + iso.mu_b);
        let u = t.uniaxial(S::AXIS)?;
        Ok(Self {
            bulk: iso.lambda + 2.0 * mu / S::DIM as f64,
            shear: mu,
            uniaxial: u.viscosity,
            lateral_ratio: u.lateral_ratio,
            anisotropy: t.anisotropy(),
        })
    }
}

impl<S: Space> Homogenised<S> {
    /// From `D` and the Schur complement `S` (Voigt matrices times the area) of a cell of
    /// area (volume) `area`.
    pub(crate) fn from_voigt(d: VoigtMatrix<S>, s: VoigtMatrix<S>, area: f64) -> Self {
        let scale = |m: VoigtMatrix<S>| {
            let mut out = m;
            for a in 0..S::VOIGT {
                for b in 0..S::VOIGT {
                    *voigt_at::<S>(&mut out, a, b) = voigt_get::<S>(&m, a, b) / area;
                }
            }
            out
        };
        let (av, rv) = (scale(d), scale(s));
        Self {
            affine: tensor_from_voigt::<S>(&av),
            relaxed: tensor_from_voigt::<S>(&rv),
            affine_voigt: av,
            relaxed_voigt: rv,
        }
    }
    /// Moduli of the affine tensor.
    pub fn affine_moduli(&self) -> Result<Moduli> {
        Moduli::of(&self.affine)
    }
    /// Moduli of the relaxed tensor.
    pub fn relaxed_moduli(&self) -> Result<Moduli> {
        Moduli::of(&self.relaxed)
    }
}

/// Relative regularisation of the damping matrix: `C + eps diag(C)`, plus `eps` times the
/// mean diagonal on particles without contacts. It removes the two rigid translations of
/// a periodic cell (the right-hand sides carry no net force, so they are not excited).
pub const REGULARISATION: f64 = 1e-9;

/// The assembled damping system of a periodic cell (on the one damping layer,
/// [`crate::damping`]), with its factorisation and the homogenisation's `B`, `D` and
/// `X = C^-1 B`. The sparse pattern and the symbolic analysis are kept while the contact
/// topology is unchanged.
pub struct DampingSystem<S: Space = D2> {
    key: Option<(u64, usize, usize, bool, u64)>,
    dofs: DofMap,
    /// Particles whose fluctuation (and spin) is held at zero (kinematic boundary
    /// conditions of a bounded specimen's surface layer); empty for a periodic cell.
    fixed: Vec<bool>,
    /// Right-hand side the couplings to held particles go to (they are zero).
    held: Vec<f64>,
    sys: SparseSystem,
    /// Coupling `B`, column-major `ndof x VOIGT`.
    pub(crate) b: Vec<f64>,
    /// `D` (affine Voigt matrix times the area).
    pub(crate) d: VoigtMatrix<S>,
    /// Solutions `X = C^-1 B`, column-major `ndof x VOIGT`.
    pub(crate) x: Vec<f64>,
    /// Number of factorisations so far.
    pub factorisations: u64,
}

impl<S: Space> Default for DampingSystem<S> {
    fn default() -> Self {
        Self {
            key: None,
            dofs: DofMap::default(),
            fixed: vec![],
            held: vec![],
            sys: SparseSystem::default(),
            b: vec![],
            d: voigt_zero::<S>(),
            x: vec![],
            factorisations: 0,
        }
    }
}

impl<S: Space> std::fmt::Debug for DampingSystem<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DampingSystem")
            .field("unknowns", &self.dofs.ndof)
            .field("nonzeros", &self.sys.values.len())
            .field("factorisations", &self.factorisations)
            .finish()
    }
}

impl<S: Space> DampingSystem<S> {
    /// Unknowns `DIM p + a` per particle (and its spin components
    /// `DIM N + SPIN p + q` with tangential dashpots; 2D: `2p, 2p + 1`, `2N + p`), the
    /// pattern of every particle's own block and of each contact pair, ordered by AMD (on
    /// a periodic cell the geometric dissection of the wrapped positions cuts across the
    /// images).
    fn build_pattern(&mut self, p: &Parts<'_, S>, spins: bool) -> Result<()> {
        let (c, n) = (p.contacts, p.masses.len());
        let (dim, sd) = (S::DIM as u32, <S::Spin as Vector>::DIM as u32);
        let d = &mut self.dofs;
        d.dim = S::DIM;
        if !self.fixed.is_empty() {
            // Held particles: every component prescribed (zero); the others numbered in
            // particle order, velocities first, then the spins.
            let free: Vec<u32> = {
                let mut next = 0u32;
                self.fixed
                    .iter()
                    .map(|&f| {
                        let r = next;
                        next += u32::from(!f);
                        r
                    })
                    .collect()
            };
            let nfree = self.fixed.iter().filter(|f| !**f).count() as u32;
            d.comps = if spins { S::DIM + sd as usize } else { S::DIM };
            d.dof = (0..n)
                .flat_map(|p| {
                    let (held, q) = (self.fixed[p], free[p]);
                    let tr = (0..dim).map(move |a| dim * q + a);
                    let sp = (0..sd).map(move |k| dim * nfree + sd * q + k);
                    let sp = sp.take(if spins { sd as usize } else { 0 });
                    tr.chain(sp)
                        .map(move |i| if held { Dof::Fixed(0.0) } else { Dof::Free(i) })
                })
                .collect();
            d.ndof = d.comps * nfree as usize;
            let inertia = inertias_of::<S>(p.masses, p.radii);
            d.finish(p.masses, spins.then_some(inertia.as_slice()));
        } else if spins {
            d.comps = S::DIM + <S::Spin as Vector>::DIM;
            d.dof = (0..n as u32)
                .flat_map(|p| {
                    (0..dim)
                        .map(move |a| dim * p + a)
                        .chain((0..sd).map(move |q| dim * n as u32 + sd * p + q))
                        .map(Dof::Free)
                })
                .collect();
            d.ndof = d.comps * n;
            let inertia = inertias_of::<S>(p.masses, p.radii);
            d.finish(p.masses, Some(&inertia));
        } else {
            d.comps = S::DIM;
            d.dof = (0..dim * n as u32).map(Dof::Free).collect();
            d.ndof = S::DIM * n;
            d.finish(p.masses, None);
        }
        let mut pairs: Vec<(u32, u32)> = (0..n as u32).map(|p| (p, p)).collect();
        for k in 0..c.len() {
            let (i, j) = (c.i[k], c.j[k]);
            if i != j {
                pairs.push((i.min(j), i.max(j)));
            }
        }
        self.sys
            .build::<S::Vector>(&self.dofs, &pairs, OrderingPolicy::Amd, &[])?;
        // A self-image contact (i == j) adds nothing to C.
        self.sys.compute_slots(
            &self.dofs,
            (0..c.len()).map(|k| (c.i[k] as usize, c.j[k] as usize)),
        );
        Ok(())
    }

    /// Assembles `C` (plus `mass_over_dt` times the mass matrix for backward Euler), `B`
    /// and `D` for the assembly's current geometry with normal coefficients `eta_n` and
    /// tangential ones `beta * eta_n`, and factorises `C`.
    ///
    /// Errors: mismatched lengths, a coefficient that is not finite and positive, a
    /// tangential ratio or mass term that is not finite and non-negative, a matrix that is
    /// not positive definite.
    pub fn assemble_factor(
        &mut self,
        asm: &PeriodicAssembly<S>,
        eta_n: &[f64],
        beta: f64,
        mass_over_dt: f64,
    ) -> Result<()> {
        let branches = asm.branches();
        let parts = Parts {
            contacts: &asm.contacts,
            branches: &branches,
            radii: &asm.radii,
            masses: &asm.masses,
        };
        self.assemble_factor_parts(&parts, eta_n, beta, mass_over_dt)
    }

    /// [`Self::assemble_factor`] from the assembly's parts (what an integrator sees).
    pub(crate) fn assemble_factor_parts(
        &mut self,
        p: &Parts<'_, S>,
        eta_n: &[f64],
        beta: f64,
        mass_over_dt: f64,
    ) -> Result<()> {
        let c = p.contacts;
        if eta_n.len() != c.len() || p.branches.len() != c.len() {
            return Err(Error::LengthMismatch {
                what: "dashpot coefficients",
                got: eta_n.len(),
                expected: c.len(),
            });
        }
        for &e in eta_n {
            positive("dashpot coefficient eta_hat", e)?;
        }
        for (what, v) in [
            ("tangential ratio beta", beta),
            ("mass term m / dt", mass_over_dt),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::OutOfRange {
                    what,
                    value: v,
                    range: "[0, inf)",
                });
            }
        }
        let n = p.masses.len();
        let spins = beta > 0.0;
        if !self.fixed.is_empty() && self.fixed.len() != n {
            return Err(Error::LengthMismatch {
                what: "held-particle mask",
                got: self.fixed.len(),
                expected: n,
            });
        }
        let mask = self
            .fixed
            .iter()
            .enumerate()
            .filter(|(_, f)| **f)
            .fold(0xcbf2_9ce4_8422_2325u64, |h, (i, _)| {
                (h ^ i as u64).wrapping_mul(0x0100_0000_01b3)
            });
        let key = (c.topology_version(), c.len(), n, spins, mask);
        if self.key != Some(key) {
            self.build_pattern(p, spins)?;
            self.key = Some(key);
        }
        let (nd, nv, dim) = (self.dofs.ndof, S::VOIGT, S::DIM);
        let sd = <S::Spin as Vector>::DIM;
        self.sys.values.fill(0.0);
        self.b.clear();
        self.b.resize(nv * nd, 0.0);
        self.d = voigt_zero::<S>();
        let mut blk = [0.0; 144];
        let mut held = std::mem::take(&mut self.held);
        held.clear();
        held.resize(if self.fixed.is_empty() { 0 } else { nd }, 0.0);
        let mut g = [S::Vector::ZERO; 6];
        let mut kg = [S::Vector::ZERO; 6];
        let comps = self.dofs.comps;
        let bs = (2 * comps) * (2 * comps);
        for k in 0..c.len() {
            let (i, j) = (c.i[k] as usize, c.j[k] as usize);
            let nrm = c.normal[k];
            let (en, et) = (eta_n[k], beta * eta_n[k]);
            let r = p.branches[k];
            modes_into::<S>(r, &mut g);
            for m in 0..nv {
                kg[m] = apply_k(nrm, en, et, g[m]);
            }
            for a in 0..nv {
                for b in 0..nv {
                    *voigt_at::<S>(&mut self.d, a, b) += g[a].dot(kg[b]);
                }
            }
            if i == j && !spins {
                continue;
            }
            if spins {
                // A contact with the particle's own image still turns its spin: its
                // translational entries cancel, the spin ones add up.
                let l = lever_arms(c.length[k], p.radii[i], p.radii[j]);
                S::block(comps, nrm, en, et, l, false, &mut blk);
                self.sys
                    .add_block(&self.dofs, k, (i, j), &blk[..bs], &mut held);
                // dW/d omega = -(the torque of the affine mode's relative velocity).
                let zero = [<S::Spin as Vector>::ZERO; 2];
                for (m, gm) in g.iter().take(nv).enumerate() {
                    let t = S::dashpot(nrm, en, et, l, *gm, zero).torque;
                    for q in 0..sd {
                        if let Dof::Free(d) = self.dofs.get(i, dim + q) {
                            self.b[m * nd + d as usize] -= t[0].get(q);
                        }
                        if let Dof::Free(d) = self.dofs.get(j, dim + q) {
                            self.b[m * nd + d as usize] -= t[1].get(q);
                        }
                    }
                }
            } else {
                S::block(dim, nrm, en, et, [0.0; 2], true, &mut blk);
                self.sys
                    .add_block(&self.dofs, k, (i, j), &blk[..bs], &mut held);
            }
            if i == j {
                continue;
            }
            // dW/du_j = K dv, dW/du_i = -K dv: B gets +K g at j, -K g at i.
            for (m, v) in kg.iter().take(nv).enumerate() {
                for a in 0..dim {
                    if let Dof::Free(d) = self.dofs.get(j, a) {
                        self.b[m * nd + d as usize] += v.get(a);
                    }
                }
                for a in 0..dim {
                    if let Dof::Free(d) = self.dofs.get(i, a) {
                        self.b[m * nd + d as usize] -= v.get(a);
                    }
                }
            }
        }
        self.held = held;
        let s = &mut self.sys;
        let mean_diag = s.diag.iter().map(|&d| s.values[d]).sum::<f64>() / nd as f64;
        for (dof, &d) in s.diag.iter().enumerate() {
            let v = s.values[d];
            let reg = if v > 0.0 { v } else { mean_diag.max(1e-300) };
            s.values[d] += REGULARISATION * reg + mass_over_dt * self.dofs.mass[dof];
        }
        s.factorise().map_err(|e| match e {
            Error::NotPositiveDefinite { .. } => Error::NotPositiveDefinite {
                system: "periodic damping matrix",
            },
            e => e,
        })?;
        self.factorisations += 1;
        Ok(())
    }

    /// Solves `C y = rhs` in place for `ncols` column-major right-hand sides.
    pub fn solve_in_place(&mut self, rhs: &mut [f64], ncols: usize) -> Result<()> {
        self.sys.solve_in_place(rhs, ncols)
    }

    /// Solves `C X = B` and returns the Schur complement `S = D - B^T X` (Voigt matrix
    /// of the relaxed response times the area).
    pub fn relax(&mut self) -> Result<VoigtMatrix<S>> {
        let nv = S::VOIGT;
        let mut x = std::mem::take(&mut self.x);
        x.clear();
        x.extend_from_slice(&self.b);
        self.solve_in_place(&mut x, nv)?;
        let nd = self.dofs.ndof;
        let mut s = self.d;
        for a in 0..nv {
            for b in 0..nv {
                let dot: f64 = self.b[a * nd..(a + 1) * nd]
                    .iter()
                    .zip(&x[b * nd..(b + 1) * nd])
                    .map(|(p, q)| p * q)
                    .sum();
                *voigt_at::<S>(&mut s, a, b) -= dot;
            }
        }
        // Symmetrise the round-off.
        for a in 0..nv {
            for b in a + 1..nv {
                let m = 0.5 * (voigt_get::<S>(&s, a, b) + voigt_get::<S>(&s, b, a));
                *voigt_at::<S>(&mut s, a, b) = m;
                *voigt_at::<S>(&mut s, b, a) = m;
            }
        }
        self.x = x;
        Ok(s)
    }

    /// After [`Self::relax`], every contact's relative normal velocity in each relaxed
    /// Voigt mode: for unit rate `e_a` the fluctuations are `u = -X e_a`, and contact `k`
    /// (normal `n`, branch `r`) sees `q_ka = n . (E_a r + u_j - u_i)`. Written to `out`,
    /// `VOIGT` entries per contact.
    ///
    /// With normal dashpots only, the relaxed Voigt matrix (times the area) is
    /// `S_ab = sum_k eta_k q_ka q_kb`, the dissipation of the minimising fluctuations, and
    /// because it is a minimum over the fluctuations its derivative with respect to one
    /// coefficient is `dS_ab / d eta_k = q_ka q_kb` (the envelope theorem: the
    /// fluctuations' own change does not enter), up to the [`REGULARISATION`] of the
    /// diagonal. The 3D relaxed calibration's Jacobian is built from it.
    pub(crate) fn relaxed_normal_rates(&self, p: &Parts<'_, S>, out: &mut Vec<f64>) {
        let (nv, nd, c) = (S::VOIGT, self.dofs.ndof, p.contacts);
        out.clear();
        out.resize(nv * c.len(), 0.0);
        let mut g = [S::Vector::ZERO; 6];
        let fluct = |i: usize, m: usize| {
            S::Vector::from_fn(|a| match self.dofs.get(i, a) {
                Dof::Free(d) => -self.x[m * nd + d as usize],
                Dof::Fixed(_) => 0.0,
            })
        };
        for k in 0..c.len() {
            let (i, j) = (c.i[k] as usize, c.j[k] as usize);
            let n = c.normal[k];
            modes_into::<S>(p.branches[k], &mut g);
            for (m, gm) in g.iter().take(nv).enumerate() {
                let du = if i == j {
                    S::Vector::ZERO
                } else {
                    fluct(j, m) - fluct(i, m)
                };
                out[k * nv + m] = n.dot(*gm + du);
            }
        }
    }

    /// Holds the particles marked in `held` at zero fluctuation in the next assemblies
    /// (empty: none, a periodic cell).
    pub(crate) fn set_held(&mut self, held: &[bool]) {
        self.fixed.clear();
        self.fixed.extend_from_slice(held);
    }

    /// Unknowns (`DIM N`, or `(DIM + SPIN) N` with the spins of tangential dashpots).
    pub fn unknowns(&self) -> usize {
        self.dofs.ndof
    }

    /// Whether the system carries spins (it was last assembled with `beta > 0`).
    pub fn has_spins(&self) -> bool {
        self.dofs.comps > self.dofs.dim
    }
}

/// Moments of inertia of the particles, `INERTIA_FACTOR m a^2` (kg m^2; per unit
/// thickness in 2D).
fn inertias_of<S: Space>(masses: &[f64], radii: &[f64]) -> Vec<f64> {
    masses
        .iter()
        .zip(radii)
        .map(|(m, a)| S::INERTIA_FACTOR * m * a * a)
        .collect()
}

/// What the damping system of a cell is assembled from.
pub(crate) struct Parts<'a, S: Space = D2> {
    pub contacts: &'a ContactList<S>,
    pub branches: &'a [S::Vector],
    pub radii: &'a [f64],
    pub masses: &'a [f64],
}

/// The relaxed and affine tensors of `asm` with coefficients `eta_n` (N s/m per unit
/// thickness in 2D; one per contact) and tangential ratio `beta` (`eta_t = beta eta_n`;
/// 0 for normal dashpots only): one factorisation, `VOIGT` solves.
///
/// Errors: mismatched lengths, a singular damping matrix.
pub fn homogenise<S: Space>(
    asm: &PeriodicAssembly<S>,
    eta_n: &[f64],
    beta: f64,
) -> Result<Homogenised<S>> {
    let mut sys = DampingSystem::default();
    homogenise_with(&mut sys, asm, eta_n, beta)
}

/// [`homogenise`] reusing a [`DampingSystem`]'s pattern and buffers.
pub fn homogenise_with<S: Space>(
    sys: &mut DampingSystem<S>,
    asm: &PeriodicAssembly<S>,
    eta_n: &[f64],
    beta: f64,
) -> Result<Homogenised<S>> {
    crate::error::nonnegative("tangential ratio beta", beta)?;
    sys.assemble_factor(asm, eta_n, beta, 0.0)?;
    let s = sys.relax()?;
    Ok(Homogenised::from_voigt(sys.d, s, asm.cell.area()))
}

/// The relaxed and affine tensors of a bounded specimen under kinematic boundary
/// conditions: the particles marked in `held` move with the affine velocity (their
/// fluctuations and spins are zero), the others relax (`C_ff u_f = -B_f e`), so that the
/// relaxed tensor is `(D - B_f^T C_ff^-1 B_f) / area` with `D` and `B` over every contact
/// (branches `x_j - x_i`, through the image along x in a domain periodic along x).
/// Holding a surface layer of a few diameters ([`crate::measure::surface_layer`]) gives the
/// response of the interior without its free surfaces: one factorisation, `VOIGT` solves,
/// as [`homogenise`] of a periodic cell. `area` is the region's (m^2; volume in 3D), e.g.
/// the envelope's; `beta` the tangential ratio (0: normal dashpots only).
///
/// Errors: mismatched lengths, a coefficient that is not finite and positive, a singular
/// damping matrix, a non-positive area.
#[allow(clippy::too_many_arguments)]
pub fn homogenise_kinematic<S: Space>(
    sys: &mut DampingSystem<S>,
    x: &[S::Vector],
    radii: &[f64],
    masses: &[f64],
    contacts: &ContactList<S>,
    eta_n: &[f64],
    beta: f64,
    held: &[bool],
    area: f64,
) -> Result<Homogenised<S>> {
    positive("region area (volume in 3D)", area)?;
    crate::error::nonnegative("tangential ratio beta", beta)?;
    for (what, len) in [
        ("radii", radii.len()),
        ("masses", masses.len()),
        ("held mask", held.len()),
    ] {
        if len != x.len() {
            return Err(Error::LengthMismatch {
                what,
                got: len,
                expected: x.len(),
            });
        }
    }
    contacts.check_indices(x.len())?;
    let branches: Vec<S::Vector> = (0..contacts.len()).map(|c| contacts.branch(x, c)).collect();
    let parts = Parts {
        contacts,
        branches: &branches,
        radii,
        masses,
    };
    sys.set_held(held);
    if !held.iter().any(|h| !*h) {
        // Everything held: the affine tensor.
        sys.set_held(&[]);
        sys.assemble_factor_parts(&parts, eta_n, beta, 0.0)?;
        return Ok(Homogenised::from_voigt(sys.d, sys.d, area));
    }
    let r = sys.assemble_factor_parts(&parts, eta_n, beta, 0.0);
    let out = r.and_then(|_| sys.relax());
    sys.set_held(&[]);
    let s = out?;
    Ok(Homogenised::from_voigt(sys.d, s, area))
}
