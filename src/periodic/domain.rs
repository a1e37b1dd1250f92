//! The periodic cell as a domain of [`crate::Simulation`]: the state the pipeline keeps
//! for it and the cell's part of each stage.
//!
//! The particle storage holds the Cartesian positions `x = h s` (wrapped into the cell)
//! and the fluctuation velocities `u` (the velocity is `L x + u`); the domain keeps the
//! cell matrix `h` and the fractional coordinates `s` that the positions are computed
//! from, so that a branch is `h (s_j + k - s_i)` with the contact's image shift `k`. Per
//! stage of [`crate::Simulation::step`]:
//!
//! | stage | the cell's part |
//! |---|---|
//! | 1 geometry | [`CellState::geometry`]: branches through the images |
//! | 3 formation | [`CellState::form_touching`]: the cell's pair search |
//! | 4 `gamma` | total mass over `det h` |
//! | 5 coefficients | [`CellState::calibrate`]: the relaxed calibration, when declared |
//! | 7 integrator | [`CellState::closure`]: the macroscopic closure every integrator hands its step to |
//! | 8 advance | [`CellState::advance`]: `h <- (I + dt L) h`, `s <- s + dt h^-1 u`, wrap, `x = h s` |

use super::calibrate::{CalibrationReport, CellCalibration, CellParts};
use super::cell::{cell_form_touching, cell_geometry_into, cell_wrap, floor_of, Cell};
use super::closure::{CellStepData, MacroControl};
use super::homogenise::{DampingSystem, Homogenised, Parts};
use crate::checkpoint::{StateReader, StateWriter};
use crate::contact::ContactList;
use crate::error::{positive, Result};
use crate::integrate::CellResult;
use crate::space::{voigt_at, voigt_get, voigt_zero, LinearMap, Space, Vector, VoigtMatrix};

/// The state a periodic cell adds to a simulation.
#[derive(Debug)]
pub(crate) struct CellState<S: Space> {
    /// Cell matrix, columns the cell vectors (m).
    pub h: S::CellMatrix,
    /// The cell matrix at the start.
    pub h0: S::CellMatrix,
    /// Fractional coordinates in `[0, 1)^DIM`.
    pub s: Vec<S::Vector>,
    /// Per Voigt component an imposed rate or stress.
    pub control: MacroControl<S>,
    /// The relaxed calibration, when declared.
    pub calibration: Option<Box<dyn CellCalibration<S>>>,
    /// The calibration's damping system.
    pub calibration_system: DampingSystem<S>,
    /// The implicit steps' damping system (the closure's).
    pub step_system: DampingSystem<S>,
    /// Branch vectors through the images (m), of the last geometry stage.
    pub branches: Vec<S::Vector>,
    /// What the last step's closure found.
    pub result: CellResult<S>,
    /// The law's coefficients before the calibration's multipliers.
    pub base: Vec<f64>,
    /// The last calibration's report, until a step hands it out.
    pub report: Option<CalibrationReport>,
}

/// A periodic cell's state read from a checkpoint, not yet applied
/// ([`CellState::read_state`], [`CellState::commit`]).
pub(crate) struct SavedCell<S: Space> {
    h: S::CellMatrix,
    h0: S::CellMatrix,
    s: Vec<S::Vector>,
    branches: Vec<S::Vector>,
    result: CellResult<S>,
    report: Option<CalibrationReport>,
}

fn save_matrix<S: Space>(w: &mut StateWriter, m: &S::CellMatrix) {
    let d = S::DIM;
    w.f64s(
        &(0..d * d)
            .map(|k| m.entry(k / d, k % d))
            .collect::<Vec<_>>(),
    );
}

fn read_matrix<S: Space>(r: &mut StateReader<'_>) -> Result<S::CellMatrix> {
    let d = S::DIM;
    let e = r.f64s()?;
    if e.len() != d * d {
        return Err(crate::Error::Checkpoint {
            what: format!("a cell matrix of {} entries, {} expected", e.len(), d * d),
        });
    }
    Ok(S::CellMatrix::from_cols_fn(|c| {
        let mut v = S::Vector::ZERO;
        for row in 0..d {
            v.set(row, e[row * d + c]);
        }
        v
    }))
}

fn save_voigt_matrix<S: Space>(w: &mut StateWriter, m: &VoigtMatrix<S>) {
    let n = S::VOIGT;
    w.f64s(
        &(0..n * n)
            .map(|k| voigt_get::<S>(m, k / n, k % n))
            .collect::<Vec<_>>(),
    );
}

fn read_voigt_matrix<S: Space>(r: &mut StateReader<'_>) -> Result<VoigtMatrix<S>> {
    let n = S::VOIGT;
    let e = r.f64s()?;
    if e.len() != n * n {
        return Err(crate::Error::Checkpoint {
            what: format!("a Voigt matrix of {} entries, {} expected", e.len(), n * n),
        });
    }
    let mut m = voigt_zero::<S>();
    for (k, v) in e.into_iter().enumerate() {
        *voigt_at::<S>(&mut m, k / n, k % n) = v;
    }
    Ok(m)
}

fn read_voigt<S: Space>(r: &mut StateReader<'_>, what: &str) -> Result<S::Voigt<f64>> {
    let e = r.f64s()?;
    let mut v = S::voigt_splat(0.0);
    if e.len() != S::VOIGT {
        return Err(crate::Error::Checkpoint {
            what: format!("{what} of {} components, {} expected", e.len(), S::VOIGT),
        });
    }
    v.as_mut().copy_from_slice(&e);
    Ok(v)
}

impl<S: Space> CellState<S> {
    /// Writes what the cell carries from step to step for a checkpoint: `h`, `h0`, the
    /// fractional coordinates, the last geometry stage's branches, the last step's rate,
    /// stress, tensors and calibration report, and the calibration's own state. (The
    /// damping systems keep only a pattern rebuilt identically from the contacts.)
    pub fn save_state(&self, w: &mut StateWriter) {
        save_matrix::<S>(w, &self.h);
        save_matrix::<S>(w, &self.h0);
        w.vectors(&self.s);
        w.vectors(&self.branches);
        w.f64s(self.result.rate.as_ref());
        w.f64s(self.result.stress.as_ref());
        w.bool(self.result.tensors.is_some());
        if let Some(t) = &self.result.tensors {
            save_voigt_matrix::<S>(w, &t.affine_voigt);
            save_voigt_matrix::<S>(w, &t.relaxed_voigt);
        }
        super::calibrate::save_report(w, self.report.as_ref());
        if let Some(c) = &self.calibration {
            c.save_state(w);
        }
    }

    /// Reads back what [`Self::save_state`] wrote for `n` particles; the calibration's
    /// state is restored at once (it reads its whole state before it changes), the rest
    /// when [`Self::commit`] applies it.
    pub fn read_state(&mut self, r: &mut StateReader<'_>, n: usize) -> Result<SavedCell<S>> {
        let h = read_matrix::<S>(r)?;
        let h0 = read_matrix::<S>(r)?;
        let s = r.vectors("fractional coordinates", n)?;
        let branches = r.f64s()?;
        let branches = crate::checkpoint::unflatten(&branches);
        let rate = read_voigt::<S>(r, "the cell's rate")?;
        let stress = read_voigt::<S>(r, "the cell's stress")?;
        let tensors = if r.bool()? {
            let a = read_voigt_matrix::<S>(r)?;
            let b = read_voigt_matrix::<S>(r)?;
            // Stored divided by the area already: dividing by one is exact.
            Some(Homogenised::from_voigt(a, b, 1.0))
        } else {
            None
        };
        let report = super::calibrate::read_report(r)?;
        if let Some(c) = self.calibration.as_mut() {
            c.restore_state(r)?;
        }
        Ok(SavedCell {
            h,
            h0,
            s,
            branches,
            result: CellResult {
                rate,
                stress,
                tensors,
            },
            report,
        })
    }

    /// Applies a state [`Self::read_state`] read.
    pub fn commit(&mut self, saved: SavedCell<S>) {
        self.h = saved.h;
        self.h0 = saved.h0;
        self.s = saved.s;
        self.branches = saved.branches;
        self.result = saved.result;
        self.report = saved.report;
    }

    /// The state of `cell` with fractional coordinates `s`.
    pub fn new(cell: Cell<S>, s: Vec<S::Vector>, control: MacroControl<S>) -> Self {
        Self {
            h: cell.h,
            h0: cell.h,
            s,
            control,
            calibration: None,
            calibration_system: DampingSystem::default(),
            step_system: DampingSystem::default(),
            branches: vec![],
            result: CellResult::default(),
            base: vec![],
            report: None,
        }
    }

    /// Fractional coordinates of Cartesian positions `x`, wrapped into `[0, 1)^DIM`.
    pub fn fractional_of(h: &S::CellMatrix, x: &[S::Vector]) -> Vec<S::Vector> {
        let inv = h.inverse();
        x.iter()
            .map(|p| {
                let f = inv.apply(*p);
                f - floor_of(f)
            })
            .collect()
    }

    /// The cell now.
    pub fn cell(&self) -> Cell<S> {
        Cell { h: self.h }
    }

    /// Area `|det h|` (m^2; volume in 3D).
    pub fn area(&self) -> f64 {
        self.h.determinant().abs()
    }

    /// Writes the Cartesian positions `h s`.
    pub fn positions_into(&self, x: &mut [S::Vector]) {
        for (x, s) in x.iter_mut().zip(&self.s) {
            *x = self.h.apply(*s);
        }
    }

    /// Stage 1: every contact's branch through its image, normal and length.
    pub fn geometry(&mut self, contacts: &mut ContactList<S>) -> Result<()> {
        cell_geometry_into(&self.h, &self.s, contacts, &mut self.branches)
    }

    /// Every pair touching through its nearest image (`|r| <= a_i + a_j`), as contacts
    /// of the cell, in the order of the cell's pair search.
    pub fn detect(&self, radii: &[f64]) -> Result<ContactList<S>> {
        let mut contacts = ContactList::empty();
        contacts.set_cell_periodic();
        cell_form_touching(&self.h, &self.s, radii, &mut contacts)?;
        Ok(contacts)
    }

    /// Stage 3: contacts for touching pairs through the images; how many formed.
    pub fn form_touching(&mut self, radii: &[f64], contacts: &mut ContactList<S>) -> Result<usize> {
        let formed = cell_form_touching(&self.h, &self.s, radii, contacts)?;
        if formed > 0 {
            self.geometry(contacts)?;
        }
        Ok(formed)
    }

    /// Stage 5: with a declared calibration, recalibrates (when `recalibrate`) on the law's
    /// coefficients and multiplies each contact's `eta_hat` by its factor; returns the
    /// calibrated tangential ratio, if the calibration sets one.
    pub fn calibrate(
        &mut self,
        contacts: &mut ContactList<S>,
        radii: &[f64],
        masses: &[f64],
        recalibrate: bool,
    ) -> Result<Option<f64>> {
        let Some(cal) = self.calibration.as_mut() else {
            return Ok(None);
        };
        self.base.clear();
        self.base.extend_from_slice(&contacts.eta_hat);
        if recalibrate {
            let area = self.h.determinant().abs();
            let cell = CellParts::new(contacts, &self.branches, radii, masses, area);
            self.report =
                Some(cal.calibrate_cell(&mut self.calibration_system, &cell, &self.base)?);
        }
        for (e, (b, n)) in contacts
            .eta_hat
            .iter_mut()
            .zip(self.base.iter().zip(&contacts.normal))
        {
            *e = b * cal.multiplier(*n);
        }
        Ok(cal.beta())
    }

    /// Stage 7: the macroscopic closure the integrator hands its step to.
    pub fn closure(&mut self) -> CellStepData<'_, S> {
        let area = self.h.determinant().abs();
        CellStepData {
            branches: &self.branches,
            area,
            control: &self.control,
            result: &mut self.result,
            system: &mut self.step_system,
        }
    }

    /// Stage 8: advances the cell by the step's rate, `h <- (I + dt L) h`, and the
    /// fractional coordinates by the fluctuation velocities, `s <- s + dt h^-1 u`; wraps
    /// them (the contacts' images follow) and writes the positions `x = h s`.
    ///
    /// Errors: a cell that would turn inside out ([`crate::Error::NonPositive`]).
    pub fn advance(
        &mut self,
        dt: f64,
        u: &[S::Vector],
        x: &mut [S::Vector],
        contacts: &mut ContactList<S>,
    ) -> Result<()> {
        let lmat = S::rate_matrix(self.result.rate.as_ref());
        let h_new = (S::CellMatrix::IDENTITY + lmat * dt) * self.h;
        positive("cell area (volume) after the step", h_new.determinant())?;
        let inv = h_new.inverse();
        self.h = h_new;
        for (s, v) in self.s.iter_mut().zip(u) {
            *s += inv.apply(*v * dt);
        }
        cell_wrap(&mut self.s, contacts);
        self.positions_into(x);
        Ok(())
    }

    /// After the caller moved the particles (`modify_particles`): the fractional
    /// coordinates of the new positions, unwrapped first so that every contact keeps its
    /// image, then wrapped (images follow) and the positions rewritten as `h s`.
    pub fn moved(&mut self, x: &mut [S::Vector], contacts: &mut ContactList<S>) {
        let inv = self.h.inverse();
        for (s, p) in self.s.iter_mut().zip(x.iter()) {
            *s = inv.apply(*p);
        }
        cell_wrap(&mut self.s, contacts);
        self.positions_into(x);
    }

    /// The relaxed and affine tensors of the current geometry with the coefficients in
    /// the contacts and tangential ratio `beta` (one factorisation, `VOIGT` solves).
    pub fn homogenise(
        &mut self,
        contacts: &ContactList<S>,
        radii: &[f64],
        masses: &[f64],
        beta: f64,
    ) -> Result<Homogenised<S>> {
        let parts = Parts {
            contacts,
            branches: &self.branches,
            radii,
            masses,
        };
        let system = &mut self.calibration_system;
        system.assemble_factor_parts(&parts, &contacts.eta_hat, beta, 0.0)?;
        let s = system.relax()?;
        Ok(Homogenised::from_voigt(system.d, s, self.area()))
    }

    /// `L r` of the last step's rate for the branch `r`.
    #[inline]
    pub fn affine_velocity(&self, r: S::Vector) -> S::Vector {
        S::rate_matrix(self.result.rate.as_ref()).apply(r)
    }

    /// The last step's rate component along the pair `(i, i)`.
    pub fn rate_along(&self, i: usize) -> f64 {
        self.result.rate.as_ref()[S::voigt_index(i, i)]
    }

    /// Engineering strain along axis `k` since the start, `F_kk - 1` (`F = h h0^-1`).
    pub fn strain_along(&self, k: usize) -> f64 {
        (self.h * self.h0.inverse()).entry(k, k) - 1.0
    }
}
