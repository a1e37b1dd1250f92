//! `Relaxed`: a base law's coefficients recalibrated on the relaxed response of the
//! specimen's interior (docs/measured-response.md).
//!
//! Every [`CellCalibration::every`] evaluations the law holds the surface layer of the
//! specimen (the particles within `layer` mean diameters of a face of the envelope) at
//! the affine velocity, lets the interior relax (the kinematic homogenisation of
//! [`crate::periodic::homogenise_kinematic`], one factorisation and `VOIGT` solves per
//! evaluation) and has the calibration find the multipliers that make that relaxed tensor
//! isotropic with the target uniaxial response (2D: [`crate::periodic::Calibrator`],
//! harmonic weights and a scale, `16/15 eta`). Between calibrations the multipliers are
//! kept. The rule reads the configuration only (positions, contacts, coefficients), never
//! a test's platen forces or speeds: it is a property of the packing, fixed by two
//! parameters chosen before any test (the layer width and the interval).

use super::calibrate::{CalibrationReport, CellCalibration};
use super::homogenise::DampingSystem;
use crate::contact::{AssemblyState, ContactGeometry, ContactLaw, ContactList, Needs};
use crate::error::{positive, Error, Result};
use crate::measure::{envelope_area_in, surface_layer_in};
use crate::space::{Space, D2};
use std::sync::Mutex;

/// A base law recalibrated on the interior's relaxed tensor (module docs).
pub struct Relaxed<S: Space = D2> {
    base: Box<dyn ContactLaw<S>>,
    layer: f64,
    state: Mutex<State<S>>,
}

struct State<S: Space> {
    calibration: Box<dyn CellCalibration<S>>,
    system: DampingSystem<S>,
    evaluations: u64,
    calibrations: u64,
    last: Option<CalibrationReport>,
}

impl<S: Space> std::fmt::Debug for Relaxed<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Relaxed")
            .field("base", &self.base.name())
            .field("layer", &self.layer)
            .finish_non_exhaustive()
    }
}

impl<S: Space> Relaxed<S> {
    /// `base` recalibrated by `calibration` (its interval and target) on the interior
    /// inside a surface layer of `layer` mean diameters.
    ///
    /// A calibration that also calibrates the tangential ratio
    /// ([`crate::periodic::Calibrator::with_tangential`], to the lateral ratio 1/3) gives
    /// the scene tangential dashpots (and spins) from the start, at its starting ratio;
    /// the simulation follows the calibrated ratio after every evaluation.
    ///
    /// Errors: a layer that is not finite and positive; a base law with tangential
    /// dashpots of its own together with a calibrated ratio ([`Error::UnsupportedEffect`]:
    /// one of the two sets it).
    pub fn new(
        base: impl ContactLaw<S> + 'static,
        calibration: impl CellCalibration<S> + 'static,
        layer: f64,
    ) -> Result<Self> {
        positive("surface layer (mean diameters)", layer)?;
        if calibration.beta().is_some() && base.tangential_ratio().is_some() {
            return Err(Error::UnsupportedEffect {
                effect: "a calibrated tangential ratio over a base law with its own",
                engine: "the relaxed law",
                hint: "give a base law with normal dashpots only",
            });
        }
        Ok(Self {
            base: Box::new(base),
            layer,
            state: Mutex::new(State {
                calibration: Box::new(calibration),
                system: DampingSystem::default(),
                evaluations: 0,
                calibrations: 0,
                last: None,
            }),
        })
    }

    /// Calibrations so far and the last one's report.
    pub fn calibrations(&self) -> (u64, Option<CalibrationReport>) {
        let st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        (st.calibrations, st.last)
    }
}

impl<S: Space> ContactLaw<S> for Relaxed<S> {
    fn name(&self) -> &'static str {
        "relaxed"
    }
    // Its calibrated weights and the count to the next calibration live here: saved
    // when the calibration can save its own.
    fn checkpointable(&self) -> bool {
        let st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        st.calibration.checkpointable() && self.base.checkpointable()
    }
    fn save_state(&self, w: &mut crate::checkpoint::StateWriter) {
        let st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        w.u64s(&[st.evaluations, st.calibrations]);
        super::calibrate::save_report(w, st.last.as_ref());
        st.calibration.save_state(w);
        self.base.save_state(w);
    }
    fn restore_state(&mut self, r: &mut crate::checkpoint::StateReader<'_>) -> Result<()> {
        let counts = r.u64s()?;
        let &[evaluations, calibrations] = counts.as_slice() else {
            return Err(Error::Checkpoint {
                what: "the relaxed law's counts".into(),
            });
        };
        let last = super::calibrate::read_report(r)?;
        let st = self.state.get_mut().unwrap_or_else(|e| e.into_inner());
        st.calibration.restore_state(r)?;
        self.base.restore_state(r)?;
        st.evaluations = evaluations;
        st.calibrations = calibrations;
        st.last = last;
        Ok(())
    }
    crate::contact::forward_needs!(base);
    fn tangential_ratio(&self) -> Option<f64> {
        let st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        st.calibration
            .beta()
            .or_else(|| self.base.tangential_ratio())
    }
    fn dashpots(
        &self,
        g: ContactGeometry<'_, S>,
        state: &AssemblyState<S>,
        eta_hat: &mut [f64],
    ) -> Result<()> {
        self.base.dashpots(g, state, eta_hat)?;
        let mut guard = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let st = &mut *guard;
        let every = st.calibration.every() as u64;
        if st.evaluations.is_multiple_of(every) {
            let contacts = ContactList::<S>::from_geometry(&g);
            let branches: Vec<S::Vector> = (0..g.normals.len())
                .map(|k| g.normals[k] * g.lengths[k])
                .collect();
            let d = 2.0 * g.radii.iter().sum::<f64>() / g.radii.len().max(1) as f64;
            // The layer along the bounded axes only: a periodic axis has a seam, no surface.
            let held = surface_layer_in::<S>(g.positions, g.radii, self.layer * d, &state.periods);
            let area = envelope_area_in::<S>(g.positions, g.radii, &state.periods);
            // A fresh pattern: the contacts may have changed with the same count.
            st.system = DampingSystem::default();
            st.system.set_held(&held);
            let cell =
                super::calibrate::CellParts::new(&contacts, &branches, g.radii, g.masses, area);
            let base = eta_hat.to_vec();
            let report = st.calibration.calibrate_cell(&mut st.system, &cell, &base);
            st.system.set_held(&[]);
            st.last = Some(report?);
            st.calibrations += 1;
        }
        st.evaluations += 1;
        for (e, n) in eta_hat.iter_mut().zip(g.normals) {
            *e *= st.calibration.multiplier(*n);
        }
        Ok(())
    }
}
