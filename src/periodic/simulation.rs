//! Time stepping in a periodic cell under a macroscopic velocity gradient, imposed or
//! stress-controlled, inertia-free or backward Euler, with optional relaxed calibration.
// Small fixed-size matrices read best with index loops.
#![allow(clippy::needless_range_loop)]

use super::calibrate::{CalibrationReport, Calibrator};
use super::cell::PeriodicAssembly;
use super::homogenise::{apply_k, DampingSystem, Homogenised};
use crate::contact::{AssemblyState, ContactGeometry, ContactLaw, ContactList, ContactRule};
use crate::damping::lever_arms;
use crate::error::{positive, Error, Result};
use crate::fabric::FourierPsi;
use glam::{DMat2, DVec2};

/// One component of the macroscopic control.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Macro {
    /// Imposed Voigt rate (1/s): `L_xx`, `L_yy` or the engineering shear rate `2 L_xy`.
    Rate(f64),
    /// Imposed stress (Pa m, force per length in 2D): `sigma_xx`, `sigma_yy`, `sigma_xy`.
    Stress(f64),
}

/// Macroscopic control of the cell: per Voigt component (`xx`, `yy`, `xy`) an imposed
/// rate or an imposed stress. The spin is zero (the cell does not rotate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MacroControl {
    /// The three components.
    pub components: [Macro; 3],
}

impl MacroControl {
    /// Uniaxial stress `sigma_yy = s`, lateral and shear stress free.
    pub fn uniaxial_stress(s: f64) -> Self {
        Self {
            components: [Macro::Stress(0.0), Macro::Stress(s), Macro::Stress(0.0)],
        }
    }
    /// A fully imposed velocity gradient (Voigt rates `L_xx, L_yy, 2 L_xy`).
    pub fn strain_rate(e: [f64; 3]) -> Self {
        Self {
            components: e.map(Macro::Rate),
        }
    }
    fn validate(&self) -> Result<()> {
        for c in self.components {
            let (Macro::Rate(v) | Macro::Stress(v)) = c;
            crate::error::finite("macroscopic control", v)?;
        }
        Ok(())
    }
}

/// Integrator of the periodic cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PeriodicIntegrator {
    /// Creeping flow: `C u = -B e` with the control closing the three macroscopic
    /// equations; the step is `dt` (s).
    InertiaFree {
        /// Time step (s).
        dt: f64,
    },
    /// Creeping flow with the step chosen so that the largest Voigt rate moves by
    /// `increment` per step.
    InertiaFreeStrain {
        /// Strain increment per step.
        increment: f64,
    },
    /// Backward Euler on the fluctuation velocities: `(M/dt + C) u = (M/dt) u_old - B e`
    /// (the peculiar-velocity equation of a homogeneously deforming cell, neglecting the
    /// acceleration of the affine field).
    BackwardEuler {
        /// Time step (s).
        dt: f64,
    },
}

/// What one step measured (at the configuration the step started from).
#[derive(Debug, Clone, PartialEq)]
pub struct PeriodicStep {
    /// Time step taken (s).
    pub dt: f64,
    /// Voigt rates `(L_xx, L_yy, 2 L_xy)` (1/s).
    pub rate: [f64; 3],
    /// Voigt stress `(sigma_xx, sigma_yy, sigma_xy)` (Pa m), from the contact forces.
    pub stress: [f64; 3],
    /// Affine and relaxed tensors of the configuration, which an inertia-free step gets
    /// from the factorisation it solves with (the relaxed tensor is what the step
    /// followed). `None` for backward Euler, whose factorisation includes the mass term:
    /// [`PeriodicSimulation::homogenise`] gives the creeping tensors at one more
    /// factorisation.
    pub tensors: Option<Homogenised>,
    /// Calibration report, on steps that recalibrated.
    pub calibration: Option<CalibrationReport>,
}

impl PeriodicStep {
    /// `sigma_yy / L_yy` (Pa s): the viscosity a uniaxial test along y measures.
    pub fn eta_meas(&self) -> f64 {
        self.stress[1] / self.rate[1]
    }
    /// `-L_xx / L_yy`.
    pub fn lateral_ratio(&self) -> f64 {
        -self.rate[0] / self.rate[1]
    }
}

/// A periodic-cell simulation (2D).
pub struct PeriodicSimulation {
    asm: PeriodicAssembly,
    law: Box<dyn ContactLaw>,
    beta: f64,
    control: MacroControl,
    integrator: PeriodicIntegrator,
    rule: ContactRule,
    calibrator: Option<Calibrator>,
    state: AssemblyState,
    system: DampingSystem,
    eta: Vec<f64>,
    h0: DMat2,
    time: f64,
    steps: u64,
    /// Buffers reused from step to step: Cartesian positions, the inertial response `y`,
    /// the new fluctuation velocities.
    pos_buf: Vec<DVec2>,
    y_buf: Vec<f64>,
    u_buf: Vec<DVec2>,
    /// Spins (rad/s) and moments of inertia, with tangential dashpots.
    omega: Vec<f64>,
    inertia: Vec<f64>,
}

impl std::fmt::Debug for PeriodicSimulation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PeriodicSimulation")
            .field("particles", &self.asm.len())
            .field("contacts", &self.asm.contacts.len())
            .field("law", &self.law.name())
            .field("integrator", &self.integrator)
            .field("time", &self.time)
            .finish()
    }
}

impl PeriodicSimulation {
    /// A simulation of `asm` under `law` and `control`. Tangential dashpots
    /// (`eta_t = beta eta_hat`) come from the law's
    /// [`ContactLaw::tangential_ratio`] and are off unless the law declares them.
    ///
    /// Errors: invalid control or integrator parameters, an empty contact set, or the
    /// law's own errors on the initial state.
    pub fn new(
        asm: PeriodicAssembly,
        law: Box<dyn ContactLaw>,
        control: MacroControl,
        integrator: PeriodicIntegrator,
    ) -> Result<Self> {
        control.validate()?;
        match integrator {
            PeriodicIntegrator::InertiaFree { dt } | PeriodicIntegrator::BackwardEuler { dt } => {
                positive("time step dt", dt)?;
            }
            PeriodicIntegrator::InertiaFreeStrain { increment } => {
                positive("strain increment", increment)?;
            }
        }
        if asm.contacts.is_empty() {
            return Err(Error::Empty {
                what: "contacts of the periodic assembly",
            });
        }
        let beta = law.tangential_ratio().unwrap_or(0.0);
        let mut asm = asm;
        asm.update_geometry()?;
        let mut sim = Self {
            h0: asm.cell.h,
            asm,
            law,
            beta,
            control,
            integrator,
            rule: ContactRule::bonded(),
            calibrator: None,
            state: AssemblyState::default(),
            system: DampingSystem::default(),
            eta: vec![],
            time: 0.0,
            steps: 0,
            pos_buf: vec![],
            y_buf: vec![],
            u_buf: vec![],
            omega: vec![],
            inertia: vec![],
        };
        if beta > 0.0 {
            sim.omega = vec![0.0; sim.asm.len()];
            sim.inertia = super::homogenise::inertias(&sim.asm);
        }
        let init = sim.law.initial_needs();
        sim.compute_state(init)?;
        let positions = sim.asm.positions();
        let (g, _) = split(&mut sim.asm, &positions);
        sim.law.init(g, &sim.state)?;
        Ok(sim)
    }

    /// Sets the contact rule (default: bonded, nothing forms or breaks).
    pub fn with_rule(mut self, rule: ContactRule) -> Result<Self> {
        rule.validate()?;
        self.rule = rule;
        Ok(self)
    }

    /// Enables relaxed calibration ([`Calibrator`]).
    pub fn with_calibration(mut self, calibrator: Calibrator) -> Self {
        self.calibrator = Some(calibrator);
        self
    }

    /// The assembly.
    pub fn assembly(&self) -> &PeriodicAssembly {
        &self.asm
    }
    /// Time (s).
    pub fn time(&self) -> f64 {
        self.time
    }
    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }
    /// Deformation gradient of the cell since the start, `F = h h0^-1`.
    pub fn deformation(&self) -> DMat2 {
        self.asm.cell.h * self.h0.inverse()
    }
    /// Engineering strain along y, `F_yy - 1`.
    pub fn strain_yy(&self) -> f64 {
        self.deformation().y_axis.y - 1.0
    }
    /// Tangential ratio in force (law's or calibrated).
    pub fn beta(&self) -> f64 {
        self.beta
    }
    /// Particle spins (rad/s), present with tangential dashpots (objective: they act on
    /// the contact point's relative velocity, `crate::damping` module docs).
    pub fn spins(&self) -> Option<&[f64]> {
        (!self.omega.is_empty()).then_some(self.omega.as_slice())
    }
    /// The calibrator, if any.
    pub fn calibrator(&self) -> Option<&Calibrator> {
        self.calibrator.as_ref()
    }
    /// The dashpot coefficients in use (N s/m per unit thickness), after calibration.
    pub fn coefficients(&self) -> &[f64] {
        &self.eta
    }

    fn compute_state(&mut self, needs: crate::contact::Needs) -> Result<()> {
        let n = self.asm.len();
        self.state.particles = n;
        self.state.mean_mass = self.asm.masses.iter().sum::<f64>() / n as f64;
        if let Some(order) = needs.psi_order {
            let z = self.asm.coordination();
            self.state.psi = Some(FourierPsi::fit_unit_normals(
                self.asm.contacts.normals(),
                order,
                z,
            )?);
        }
        if needs.gamma {
            self.state.gamma = Some(self.asm.gamma());
        }
        Ok(())
    }

    /// Contacts: break and form by the rule.
    fn topology(&mut self) -> Result<()> {
        if let Some(b) = self.rule.break_ratio {
            let keep: Vec<usize> = (0..self.asm.contacts.len())
                .filter(|&c| self.asm.contacts.length[c] <= self.asm.contacts.touch[c] * (1.0 + b))
                .collect();
            if keep.len() < self.asm.contacts.len() {
                let old = std::mem::take(&mut self.asm.contacts);
                let old_shift = std::mem::take(&mut self.asm.shift);
                self.asm.contacts = ContactList {
                    version: old.version + 1,
                    ..Default::default()
                };
                for c in keep {
                    self.asm.push_contact_unchecked(
                        old.i[c] as usize,
                        old.j[c] as usize,
                        old_shift[c],
                    );
                }
                self.asm.update_geometry()?;
            }
        }
        if self.rule.form_on_touch {
            self.asm.form_touching()?;
        }
        if self.asm.contacts.is_empty() {
            return Err(Error::Empty {
                what: "contacts of the periodic assembly",
            });
        }
        Ok(())
    }

    /// Evaluates the law (and the calibration weights) for the current configuration.
    fn coefficients_now(&mut self, calibrate: bool) -> Result<Option<CalibrationReport>> {
        self.compute_state(self.law.needs())?;
        let mut positions = std::mem::take(&mut self.pos_buf);
        self.asm.positions_into(&mut positions);
        let (g, eta) = split(&mut self.asm, &positions);
        self.law.dashpots(g, &self.state, eta)?;
        if let Some(&bad) = eta.iter().find(|e| !(e.is_finite() && **e > 0.0)) {
            return Err(Error::NonPositive {
                what: "dashpot coefficient from the contact law",
                value: bad,
            });
        }
        self.pos_buf = positions;
        self.eta.clear();
        self.eta.extend_from_slice(self.asm.contacts.eta_hat());
        let mut report = None;
        if let Some(cal) = self.calibrator.as_mut() {
            if calibrate {
                report = Some(cal.calibrate(&mut self.system, &self.asm, &self.eta)?);
            }
            self.beta = cal.beta().unwrap_or(self.beta);
            for (e, n) in self.eta.iter_mut().zip(self.asm.contacts.normals()) {
                *e *= cal.multiplier(*n);
            }
        }
        Ok(report)
    }

    /// The relaxed and affine tensors of the current configuration with the current
    /// coefficients (one factorisation, three solves).
    pub fn homogenise(&mut self) -> Result<Homogenised> {
        self.asm.update_geometry()?;
        self.coefficients_now(false)?;
        super::homogenise::homogenise_with(&mut self.system, &self.asm, &self.eta, self.beta)
    }

    /// Advances one step.
    ///
    /// Errors: the law's errors, a singular macroscopic system (e.g. stress control on a
    /// cell that cannot resist it), non-finite results.
    pub fn step(&mut self) -> Result<PeriodicStep> {
        self.asm.update_geometry()?;
        self.topology()?;
        let calibrate = self
            .calibrator
            .as_ref()
            .is_some_and(|c| self.steps.is_multiple_of(c.every() as u64));
        let report = self.coefficients_now(calibrate)?;
        let (mass_over_dt, dt_fixed) = match self.integrator {
            PeriodicIntegrator::InertiaFree { dt } => (0.0, Some(dt)),
            PeriodicIntegrator::InertiaFreeStrain { .. } => (0.0, None),
            PeriodicIntegrator::BackwardEuler { dt } => (1.0 / dt, Some(dt)),
        };
        let sys = &mut self.system;
        sys.assemble_factor(&self.asm, &self.eta, self.beta, mass_over_dt)?;
        let s_bare = sys.relax()?;
        let nd = sys.unknowns();
        // Backward Euler: the inertial right-hand side and its response y = C'^-1 g.
        let mut y = std::mem::take(&mut self.y_buf);
        y.clear();
        y.resize(nd, 0.0);
        let mut bty = [0.0; 3];
        let n = self.asm.len();
        let spins = sys.has_spins();
        if spins && self.omega.len() != n {
            // Spins appear with a calibrated tangential ratio.
            self.omega = vec![0.0; n];
            self.inertia = super::homogenise::inertias(&self.asm);
        }
        if mass_over_dt > 0.0 {
            for (p, (u, m)) in self.asm.u.iter().zip(&self.asm.masses).enumerate() {
                y[2 * p] = mass_over_dt * m * u.x;
                y[2 * p + 1] = mass_over_dt * m * u.y;
            }
            if spins {
                for p in 0..n {
                    y[2 * n + p] = mass_over_dt * self.inertia[p] * self.omega[p];
                }
            }
            sys.solve_in_place(&mut y, 1)?;
            for (a, v) in bty.iter_mut().enumerate() {
                *v = sys.b[a * nd..(a + 1) * nd]
                    .iter()
                    .zip(&y)
                    .map(|(p, q)| p * q)
                    .sum();
            }
        }
        // A sigma = S e + B^T y, with the controlled components closing the system.
        let area = self.asm.cell.area();
        let mut e = [0.0; 3];
        let mut unknown = vec![];
        for (k, c) in self.control.components.iter().enumerate() {
            match *c {
                Macro::Rate(v) => e[k] = v,
                Macro::Stress(_) => unknown.push(k),
            }
        }
        if !unknown.is_empty() {
            let m = unknown.len();
            let mut a = [[0.0; 3]; 3];
            let mut rhs = [0.0; 3];
            for (r, &k) in unknown.iter().enumerate() {
                let Macro::Stress(sig) = self.control.components[k] else {
                    unreachable!()
                };
                rhs[r] = area * sig - bty[k];
                for (q, ek) in e.iter().enumerate() {
                    if !unknown.contains(&q) {
                        rhs[r] -= s_bare[k][q] * ek;
                    }
                }
                for (cidx, &q) in unknown.iter().enumerate() {
                    a[r][cidx] = s_bare[k][q];
                }
            }
            let sol = solve3(a, rhs, m).ok_or(Error::Singular {
                system: "relaxed cell under the imposed stress",
            })?;
            for (r, &k) in unknown.iter().enumerate() {
                e[k] = sol[r];
            }
        }
        // u = y - X e.
        let mut u = std::mem::take(&mut self.u_buf);
        u.clear();
        u.resize(self.asm.len(), DVec2::ZERO);
        for (p, up) in u.iter_mut().enumerate() {
            let mut v = DVec2::new(y[2 * p], y[2 * p + 1]);
            for (k, ek) in e.iter().enumerate() {
                v.x -= sys.x[k * nd + 2 * p] * ek;
                v.y -= sys.x[k * nd + 2 * p + 1] * ek;
            }
            *up = v;
        }
        if spins {
            for p in 0..n {
                let mut w = y[2 * n + p];
                for (k, ek) in e.iter().enumerate() {
                    w -= sys.x[k * nd + 2 * n + p] * ek;
                }
                self.omega[p] = w;
            }
        }
        // Stress from the contact forces (Love-Weber), independent of the Schur algebra.
        let lmat = DMat2::from_cols(DVec2::new(e[0], 0.5 * e[2]), DVec2::new(0.5 * e[2], e[1]));
        let mut sig = [0.0; 3];
        for c in 0..self.asm.contacts.len() {
            let (i, j) = (
                self.asm.contacts.i[c] as usize,
                self.asm.contacts.j[c] as usize,
            );
            let r = self.asm.branch(c);
            let dv = u[j] - u[i] + lmat * r;
            let nrm = self.asm.contacts.normal[c];
            let f = if spins {
                let (en, et) = (self.eta[c], self.beta * self.eta[c]);
                let l = lever_arms(
                    self.asm.contacts.length[c],
                    self.asm.radii[i],
                    self.asm.radii[j],
                );
                let t = nrm.perp();
                let s = t.dot(dv) - (l[0] * self.omega[i] + l[1] * self.omega[j]);
                nrm * (en * dv.dot(nrm)) + t * (et * s)
            } else {
                apply_k(nrm, self.eta[c], self.beta * self.eta[c], dv)
            };
            // Symmetric part of f r^T, Voigt.
            sig[0] += f.x * r.x;
            sig[1] += f.y * r.y;
            sig[2] += 0.5 * (f.x * r.y + f.y * r.x);
        }
        let sig = sig.map(|v| v / area);
        let tensors = (mass_over_dt == 0.0).then(|| Homogenised::from_voigt(sys.d, s_bare, area));
        let emax = e[0].abs().max(e[1].abs()).max(0.5 * e[2].abs());
        let dt = match (dt_fixed, self.integrator) {
            (Some(dt), _) => dt,
            (None, PeriodicIntegrator::InertiaFreeStrain { increment }) => {
                if !(emax > 0.0 && emax.is_finite()) {
                    return Err(Error::NonPositive {
                        what: "macroscopic rate (strain-controlled step)",
                        value: emax,
                    });
                }
                increment / emax
            }
            _ => unreachable!(),
        };
        if !(e.iter().all(|v| v.is_finite()) && u.iter().all(|v| v.is_finite())) {
            return Err(Error::NonFiniteState {
                what: "velocity",
                index: 0,
                step: self.steps,
            });
        }
        // Advance: h <- (I + dt L) h, s <- s + dt h^-1 u.
        let h_new = (DMat2::IDENTITY + lmat * dt) * self.asm.cell.h;
        positive("cell area after the step", h_new.determinant())?;
        let inv = h_new.inverse();
        self.asm.cell.h = h_new;
        for (s, v) in self.asm.s.iter_mut().zip(&u) {
            *s += inv * (*v * dt);
        }
        std::mem::swap(&mut self.asm.u, &mut u);
        self.u_buf = u;
        self.y_buf = y;
        self.asm.wrap();
        self.time += dt;
        self.steps += 1;
        Ok(PeriodicStep {
            dt,
            rate: e,
            stress: sig,
            tensors,
            calibration: report,
        })
    }
}

/// The contact geometry of the periodic assembly for a law.
fn split<'a>(
    asm: &'a mut PeriodicAssembly,
    positions: &'a [DVec2],
) -> (ContactGeometry<'a>, &'a mut [f64]) {
    asm.contacts
        .split_for_law(positions, &asm.radii, &asm.masses)
}

/// Solves the leading `m x m` block of `a x = b`; `None` when singular.
fn solve3(a: [[f64; 3]; 3], b: [f64; 3], m: usize) -> Option<[f64; 3]> {
    let mut a6 = [[0.0; 6]; 6];
    let mut b6 = [0.0; 6];
    for r in 0..3 {
        a6[r][..3].copy_from_slice(&a[r]);
        b6[r] = b[r];
    }
    crate::tensor::solve_small(a6, b6, m).map(|x| [x[0], x[1], x[2]])
}
