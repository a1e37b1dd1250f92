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
use crate::space::Space;
use crate::space::D2;
use crate::tensor::Tensor4;
use glam::DVec2;

use super::cell::PeriodicAssembly;

/// Voigt index of the symmetric pair `(i, j)` in 2D: `xx -> 0`, `yy -> 1`, `xy -> 2`.
#[inline]
fn voigt_index(i: usize, j: usize) -> usize {
    if i == j {
        i
    } else {
        2
    }
}

/// The 4th-order tensor of a 2D Voigt matrix (engineering shear: `sigma_I = m_IJ e_J`,
/// `e_3 = 2 epsdot_12`), so that `eta_ijkl = m[I(ij)][I(kl)]`.
pub fn tensor_from_voigt(m: &[[f64; 3]; 3]) -> Tensor4<D2> {
    Tensor4::from_fn(|i, j, k, l| m[voigt_index(i, j)][voigt_index(k, l)])
}

/// `E_I r` for the three Voigt modes: `(r_x, 0)`, `(0, r_y)`, `(r_y, r_x) / 2`.
#[inline]
pub(crate) fn modes(r: DVec2) -> [DVec2; 3] {
    [
        DVec2::new(r.x, 0.0),
        DVec2::new(0.0, r.y),
        DVec2::new(0.5 * r.y, 0.5 * r.x),
    ]
}

/// `K v` for `K = eta_n n n^T + eta_t (I - n n^T)`.
#[inline]
pub(crate) fn apply_k(n: DVec2, eta_n: f64, eta_t: f64, v: DVec2) -> DVec2 {
    let vn = v.dot(n);
    n * (eta_n * vn) + (v - n * vn) * eta_t
}

/// Relaxed and affine tensors of a periodic configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Homogenised {
    /// Affine (Voigt, Love-Weber) tensor `D / A` (Pa s).
    pub affine: Tensor4<D2>,
    /// Relaxed tensor `(D - B^T C^-1 B) / A` (Pa s): the response once the particles have
    /// found their non-affine fluctuations.
    pub relaxed: Tensor4<D2>,
    /// The affine Voigt matrix.
    pub affine_voigt: [[f64; 3]; 3],
    /// The relaxed Voigt matrix.
    pub relaxed_voigt: [[f64; 3]; 3],
}

/// Isotropic summary of a 2D tensor: the nearest isotropic tensor's bulk and shear
/// viscosities, and the uniaxial response along y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Moduli {
    /// Bulk viscosity `lambda + mu` (2D: mean stress over areal strain rate), Pa s.
    pub bulk: f64,
    /// Shear viscosity `mu` (Pa s).
    pub shear: f64,
    /// Uniaxial response along y, `sigma_yy / epsdot_yy` (Pa s).
    pub uniaxial: f64,
    /// Lateral ratio `-epsdot_xx / epsdot_yy` under uniaxial stress along y.
    pub lateral_ratio: f64,
    /// Relative anisotropy ([`Tensor4::anisotropy`]).
    pub anisotropy: f64,
}

impl Moduli {
    /// The summary of `t`.
    ///
    /// Errors: a singular tensor (no uniaxial response).
    pub fn of(t: &Tensor4<D2>) -> Result<Self> {
        let iso = t.isotropic_part();
        let mu = 0.5 * (iso.mu_a + iso.mu_b);
        let u = t.uniaxial(1)?;
        Ok(Self {
            bulk: iso.lambda + mu,
            shear: mu,
            uniaxial: u.viscosity,
            lateral_ratio: u.lateral_ratio,
            anisotropy: t.anisotropy(),
        })
    }
}

impl Homogenised {
    /// From `D` and the Schur complement `S` (Voigt matrices times the area) of a cell of
    /// area `area` (m^2).
    pub(crate) fn from_voigt(d: [[f64; 3]; 3], s: [[f64; 3]; 3], area: f64) -> Self {
        let scale = |m: [[f64; 3]; 3]| m.map(|row| row.map(|v| v / area));
        let (av, rv) = (scale(d), scale(s));
        Self {
            affine: tensor_from_voigt(&av),
            relaxed: tensor_from_voigt(&rv),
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
#[derive(Default)]
pub struct DampingSystem {
    key: Option<(u64, usize, usize, bool)>,
    dofs: DofMap,
    sys: SparseSystem,
    /// Coupling `B`, column-major `ndof x 3`.
    pub(crate) b: Vec<f64>,
    /// `D` (affine Voigt matrix times the area).
    pub(crate) d: [[f64; 3]; 3],
    /// Solutions `X = C^-1 B`, column-major `ndof x 3`.
    pub(crate) x: Vec<f64>,
    /// Number of factorisations so far.
    pub factorisations: u64,
}

impl std::fmt::Debug for DampingSystem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DampingSystem")
            .field("unknowns", &self.dofs.ndof)
            .field("nonzeros", &self.sys.values.len())
            .field("factorisations", &self.factorisations)
            .finish()
    }
}

impl DampingSystem {
    /// Unknowns `2p, 2p + 1` per particle (and its spin `2N + p` with tangential
    /// dashpots), the pattern of every particle's own block and of each contact pair,
    /// ordered by AMD (on a periodic cell the geometric dissection of the wrapped
    /// positions cuts across the images).
    fn build_pattern(&mut self, p: &Parts<'_>, spins: bool) -> Result<()> {
        let (c, n) = (p.contacts, p.masses.len());
        let d = &mut self.dofs;
        d.dim = 2;
        if spins {
            d.comps = 3;
            d.dof = (0..n as u32)
                .flat_map(|p| [2 * p, 2 * p + 1, 2 * n as u32 + p].map(Dof::Free))
                .collect();
            d.ndof = 3 * n;
            let inertia = inertias_of(p.masses, p.radii);
            d.finish(p.masses, Some(&inertia));
        } else {
            d.comps = 2;
            d.dof = (0..2 * n as u32).map(Dof::Free).collect();
            d.ndof = 2 * n;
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
            .build::<glam::DVec2>(&self.dofs, &pairs, OrderingPolicy::Amd, &[])?;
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
        asm: &PeriodicAssembly,
        eta_n: &[f64],
        beta: f64,
        mass_over_dt: f64,
    ) -> Result<()> {
        let branches: Vec<DVec2> = (0..asm.contacts.len()).map(|k| asm.branch(k)).collect();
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
        p: &Parts<'_>,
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
        let key = (c.topology_version(), c.len(), n, spins);
        if self.key != Some(key) {
            self.build_pattern(p, spins)?;
            self.key = Some(key);
        }
        let nd = self.dofs.ndof;
        self.sys.values.fill(0.0);
        self.b.clear();
        self.b.resize(3 * nd, 0.0);
        self.d = [[0.0; 3]; 3];
        let mut blk = [0.0; 36];
        let mut no_rhs: [f64; 0] = [];
        for k in 0..c.len() {
            let (i, j) = (c.i[k] as usize, c.j[k] as usize);
            let nrm = c.normal[k];
            let (en, et) = (eta_n[k], beta * eta_n[k]);
            let r = p.branches[k];
            let g = modes(r);
            let kg = g.map(|gi| apply_k(nrm, en, et, gi));
            for a in 0..3 {
                for b in 0..3 {
                    self.d[a][b] += g[a].dot(kg[b]);
                }
            }
            if i == j && !spins {
                continue;
            }
            if spins {
                // A contact with the particle's own image still turns its spin: its
                // translational entries cancel, the spin ones add up to eta_t |r|^2.
                let l = lever_arms(c.length[k], p.radii[i], p.radii[j]);
                D2::block(3, nrm, en, et, l, false, &mut blk);
                self.sys.add_block(&self.dofs, k, (i, j), &blk, &mut no_rhs);
                // dW/d omega = -l eta_t s, s = t . (E r) for the affine modes.
                let t = nrm.perp();
                for (m, gm) in g.iter().enumerate() {
                    let ts = et * t.dot(*gm);
                    self.b[m * nd + 2 * n + i] -= l[0] * ts;
                    self.b[m * nd + 2 * n + j] -= l[1] * ts;
                }
            } else {
                D2::block(2, nrm, en, et, [0.0; 2], true, &mut blk);
                self.sys
                    .add_block(&self.dofs, k, (i, j), &blk[..16], &mut no_rhs);
            }
            if i == j {
                continue;
            }
            // dW/du_j = K dv, dW/du_i = -K dv: B gets +K g at j, -K g at i.
            for (m, v) in kg.iter().enumerate() {
                self.b[m * nd + 2 * j] += v.x;
                self.b[m * nd + 2 * j + 1] += v.y;
                self.b[m * nd + 2 * i] -= v.x;
                self.b[m * nd + 2 * i + 1] -= v.y;
            }
        }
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
    pub fn relax(&mut self) -> Result<[[f64; 3]; 3]> {
        let mut x = std::mem::take(&mut self.x);
        x.clear();
        x.extend_from_slice(&self.b);
        self.solve_in_place(&mut x, 3)?;
        let nd = self.dofs.ndof;
        let mut s = self.d;
        for a in 0..3 {
            for b in 0..3 {
                let dot: f64 = self.b[a * nd..(a + 1) * nd]
                    .iter()
                    .zip(&x[b * nd..(b + 1) * nd])
                    .map(|(p, q)| p * q)
                    .sum();
                s[a][b] -= dot;
            }
        }
        // Symmetrise the round-off.
        for a in 0..3 {
            for b in a + 1..3 {
                let m = 0.5 * (s[a][b] + s[b][a]);
                s[a][b] = m;
                s[b][a] = m;
            }
        }
        self.x = x;
        Ok(s)
    }

    /// Unknowns (`2 N`, or `3 N` with the spins of tangential dashpots).
    pub fn unknowns(&self) -> usize {
        self.dofs.ndof
    }

    /// Whether the system carries spins (it was last assembled with `beta > 0`).
    pub fn has_spins(&self) -> bool {
        self.dofs.comps == 3
    }
}

/// Moments of inertia of the disks, `m a^2 / 2` (kg m^2 per unit thickness).
pub(crate) fn inertias(asm: &PeriodicAssembly) -> Vec<f64> {
    inertias_of(&asm.masses, &asm.radii)
}

fn inertias_of(masses: &[f64], radii: &[f64]) -> Vec<f64> {
    masses
        .iter()
        .zip(radii)
        .map(|(m, a)| <D2 as crate::space::Space>::INERTIA_FACTOR * m * a * a)
        .collect()
}

/// What the damping system of a cell is assembled from.
pub(crate) struct Parts<'a> {
    pub contacts: &'a ContactList,
    pub branches: &'a [DVec2],
    pub radii: &'a [f64],
    pub masses: &'a [f64],
}

/// The relaxed and affine tensors of `asm` with coefficients `eta_n` (N s/m per unit
/// thickness; one per contact) and tangential ratio `beta` (`eta_t = beta eta_n`; 0 for
/// normal dashpots only): one factorisation, three solves.
///
/// Errors: mismatched lengths, a singular damping matrix.
pub fn homogenise(asm: &PeriodicAssembly, eta_n: &[f64], beta: f64) -> Result<Homogenised> {
    let mut sys = DampingSystem::default();
    homogenise_with(&mut sys, asm, eta_n, beta)
}

/// [`homogenise`] reusing a [`DampingSystem`]'s pattern and buffers.
pub fn homogenise_with(
    sys: &mut DampingSystem,
    asm: &PeriodicAssembly,
    eta_n: &[f64],
    beta: f64,
) -> Result<Homogenised> {
    if !(beta.is_finite() && beta >= 0.0) {
        return Err(Error::OutOfRange {
            what: "tangential ratio beta",
            value: beta,
            range: "[0, inf)",
        });
    }
    sys.assemble_factor(asm, eta_n, beta, 0.0)?;
    let s = sys.relax()?;
    Ok(Homogenised::from_voigt(sys.d, s, asm.cell.area()))
}
