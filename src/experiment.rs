//! The paper's numerical experiment (model.md section 5) as a library function: uniaxial
//! tension or compression at constant stress through rigid platens, recording
//! `eta_meas` (eq. 10), the affine `eta` of the current contacts, the lateral ratio, `Z`
//! and `gamma` at fixed strain marks. Written once for disks and spheres: the specimen's
//! dimension picks the engine's (`Specimen<D3>` runs the 3D test along z).

use crate::contact::{ContactLaw, ContactRule, Corrected, Exact, Local, Raw};
use crate::error::{positive, Error, Result};
use crate::integrate::{BackwardEuler, Explicit, InertiaFree, Integrator, StepControl};
use crate::loading::{Transmission, UniaxialStress};
use crate::particles::Particles;
use crate::periodic::Relaxed;
use crate::scene::Specimen;
use crate::simulation::Simulation;
use crate::space::Space;

/// Which dashpot law.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum LawChoice {
    /// Constant `eta_hat` matching eq. 9 in the initial mean state ([`Raw::matching_eq9`]).
    Raw,
    /// Eq. 9 per contact ([`Corrected::new`]).
    Corrected,
    /// Exact isotropisation ([`Exact::new`]): the 5x5 harmonic weights instead of `1/psi`.
    Exact,
    /// Local estimates over `radius` mean diameters ([`Local`]): local Fourier `psi`, or
    /// local exact weights with ridge 0.1 when `exact`.
    Local {
        /// Kernel support (mean diameters).
        radius: f64,
        /// Local exact weights instead of a local Fourier `psi`.
        exact: bool,
    },
    /// Eq. 9 recalibrated on the relaxed tensor of the specimen's interior
    /// ([`Relaxed`] over [`Corrected`] with the 2D [`crate::periodic::Calibrator`]).
    Relaxed {
        /// Surface layer held at the affine velocity (mean diameters).
        layer: f64,
        /// Law evaluations between calibrations.
        every: usize,
    },
    /// [`LawChoice::Relaxed`] with tangential dashpots whose ratio is calibrated too (to
    /// the interior's lateral ratio 1/3), from `beta0`.
    RelaxedTangential {
        /// Surface layer held at the affine velocity (mean diameters).
        layer: f64,
        /// Law evaluations between calibrations.
        every: usize,
        /// Starting tangential ratio.
        beta0: f64,
    },
}

impl Default for LawChoice {
    /// [`LawChoice::Exact`]: on the paper experiment it measured the smaller
    /// tension/compression gap and the smaller largest deviation from `16/15 eta` of the
    /// global laws, with its affine tensor eq. 7 to round-off (docs/beyond.md).
    fn default() -> Self {
        LawChoice::Exact
    }
}

impl LawChoice {
    /// `"raw"`, `"corrected"`, `"exact"`, `"local"` or `"local-exact"`.
    pub fn name(self) -> &'static str {
        match self {
            LawChoice::Raw => "raw",
            LawChoice::Corrected => "corrected",
            LawChoice::Exact => "exact",
            LawChoice::Local { exact: false, .. } => "local",
            LawChoice::Local { exact: true, .. } => "local-exact",
            LawChoice::Relaxed { .. } => "relaxed",
            LawChoice::RelaxedTangential { .. } => "relaxed-tangential",
        }
    }
    /// The law for target viscosity `eta`.
    pub fn build(self, eta: f64) -> Result<Box<dyn ContactLaw>> {
        Ok(match self {
            LawChoice::Raw => Box::new(Raw::matching_eq9(eta)?),
            LawChoice::Corrected => Box::new(Corrected::new(eta)?),
            LawChoice::Exact => Box::new(Exact::new(eta)?),
            LawChoice::Local { radius, exact } => Box::new(if exact {
                Local::exact(eta, radius, LOCAL_RIDGE)?
            } else {
                Local::fourier(eta, radius)?
            }),
            LawChoice::Relaxed { layer, every } => Box::new(Relaxed::new(
                Corrected::new(eta)?,
                crate::periodic::Calibrator::new(eta, every)?,
                layer,
            )?),
            LawChoice::RelaxedTangential {
                layer,
                every,
                beta0,
            } => Box::new(Relaxed::new(
                Corrected::new(eta)?,
                crate::periodic::Calibrator::new(eta, every)?.with_tangential(beta0)?,
                layer,
            )?),
        })
    }
}

impl LawChoice {
    /// The law for target viscosity `eta` in the dimension `S`: raw, corrected (eq. 9),
    /// exact and relaxed in any dimension (the relaxed law with the 2D
    /// [`crate::periodic::Calibrator`] or the 3D [`crate::periodic::SphereCalibrator`]);
    /// the local laws and the relaxed law with a calibrated tangential ratio in 2D only,
    /// refused in 3D with [`Error::UnsupportedEffect`].
    pub fn build_in<S: Space>(self, eta: f64) -> Result<Box<dyn ContactLaw<S>>> {
        Ok(match self {
            LawChoice::Raw => Box::new(Raw::matching_eq9(eta)?),
            LawChoice::Corrected => Box::new(Corrected::new(eta)?),
            LawChoice::Exact => Box::new(Exact::new(eta)?),
            LawChoice::Relaxed { layer, every } if S::DIM == 3 => {
                // The 3D relaxed law: eq. 9 recalibrated by the spherical-harmonic
                // calibration; the box holds the requested type exactly when S = D3.
                let law: Box<dyn ContactLaw<crate::space::D3>> = Box::new(Relaxed::new(
                    Corrected::new(eta)?,
                    crate::periodic::SphereCalibrator::new(eta, every)?,
                    layer,
                )?);
                let law: Box<dyn std::any::Any> = Box::new(law);
                *law.downcast::<Box<dyn ContactLaw<S>>>()
                    .map_err(|_| Error::UnsupportedEffect {
                        effect: "the 3D relaxed law",
                        engine: "a space other than D3",
                        hint: "use D2 or D3",
                    })?
            }
            _ => {
                // The 2D-only laws: the 2D box is the requested one exactly when S = D2.
                let law: Box<dyn std::any::Any> = Box::new(self.build(eta)?);
                *law.downcast::<Box<dyn ContactLaw<S>>>()
                    .map_err(|_| Error::UnsupportedEffect {
                        effect:
                            "the local laws and the relaxed law with a calibrated tangential ratio",
                        engine: "3D (D3)",
                        hint: "use the raw, corrected, exact or relaxed law",
                    })?
            }
        })
    }
}

/// Ridge of the local exact weights in [`LawChoice::Local`].
pub const LOCAL_RIDGE: f64 = 0.1;

/// Which integrator runs the test.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum IntegratorChoice {
    /// Explicit, adaptive at this fraction of the stability bound. At the default stress
    /// the inertia of the disks stiffens `eta_meas` by up to 2 % (docs/accuracy.md).
    Explicit(f64),
    /// Backward Euler with this time step (s).
    BackwardEuler(f64),
    /// Inertia-free with this platen strain increment per step: the creeping limit.
    InertiaFree(f64),
}

impl IntegratorChoice {
    /// The integrator.
    pub fn build(self) -> Result<Box<dyn Integrator>> {
        self.build_in()
    }
    /// The integrator in the dimension `S`.
    pub fn build_in<S: Space>(self) -> Result<Box<dyn Integrator<S>>> {
        Ok(match self {
            IntegratorChoice::Explicit(f) => Box::new(Explicit::adaptive(f, f64::INFINITY)?),
            IntegratorChoice::BackwardEuler(dt) => Box::new(BackwardEuler::new(dt)?),
            IntegratorChoice::InertiaFree(de) => {
                Box::new(InertiaFree::new(StepControl::Strain(de))?)
            }
        })
    }
    /// Short name.
    pub fn name(self) -> &'static str {
        match self {
            IntegratorChoice::Explicit(_) => "explicit",
            IntegratorChoice::BackwardEuler(_) => "backward-euler",
            IntegratorChoice::InertiaFree(_) => "inertia-free",
        }
    }
}

/// One uniaxial test.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(remote = "Self", deny_unknown_fields))]
pub struct UniaxialCase {
    /// Dashpot law.
    pub law: LawChoice,
    /// Tension (true) or compression.
    pub tension: bool,
    /// Target viscosity `eta` (Pa s).
    pub eta: f64,
    /// Stress magnitude (force per length). The default `1e-4 eta` gives a strain rate
    /// near `1e-4` per unit time, slow enough that inertia is negligible for the paper
    /// specimen (its slowest velocity mode relaxes in about 30 time units).
    pub stress: f64,
    /// Final strain magnitude (default 0.30).
    pub max_strain: f64,
    /// Strain increment between records (default 0.01).
    pub record_every: f64,
    /// Integrator (default: inertia-free, strain increment 1e-3 per step).
    pub integrator: IntegratorChoice,
}

impl UniaxialCase {
    /// The paper's case for `law` in tension or compression, with `eta = 1`.
    pub fn paper(law: LawChoice, tension: bool) -> Self {
        Self {
            law,
            tension,
            eta: 1.0,
            stress: 1e-4,
            max_strain: 0.30,
            record_every: 0.01,
            integrator: IntegratorChoice::InertiaFree(1e-3),
        }
    }
    /// Checks the case as [`run_uniaxial`] does: a positive `eta`, stress, final strain
    /// and record interval, and a law and an integrator that build.
    ///
    /// Errors: those of the checks and of [`LawChoice::build`] and
    /// [`IntegratorChoice::build`].
    pub fn validate(&self) -> Result<()> {
        positive("target viscosity eta", self.eta)?;
        positive("stress magnitude", self.stress)?;
        positive("final strain", self.max_strain)?;
        positive("record interval", self.record_every)?;
        self.law.build(self.eta)?;
        self.integrator.build()?;
        Ok(())
    }
    /// `"tension"` or `"compression"`.
    pub fn mode(&self) -> &'static str {
        if self.tension {
            "tension"
        } else {
            "compression"
        }
    }
}

/// The state at one strain mark.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct UniaxialPoint {
    /// Signed engineering strain (positive in tension).
    pub strain: f64,
    /// Time (s).
    pub time: f64,
    /// `eta_meas = sigma / (hdot / h)` (Pa s), eq. 10.
    pub eta_meas: f64,
    /// Uniaxial response of the Love-Weber tensor of the current contacts (Pa s).
    pub eta_affine: f64,
    /// Lateral ratio `-epsdot_xx / epsdot_yy`.
    pub lateral_ratio: f64,
    /// Mean coordination.
    pub coordination: f64,
    /// Macroscopic density (kg/m^2).
    pub gamma: f64,
    /// Relative power-balance residual `|P_ext - D - D_reg| / P_ext`, `D_reg` the
    /// regularisation drag's share ([`Observation::regularisation_dissipation`]; zero
    /// except inertia-free): round-off for the inertia-free integrator; for the others
    /// the kinetic-energy change, negligible in a creeping test.
    ///
    /// [`Observation::regularisation_dissipation`]: crate::measure::Observation::regularisation_dissipation
    pub power_residual: f64,
}

/// Result of one test.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct UniaxialRun {
    /// The case.
    pub case: UniaxialCase,
    /// Records at every `record_every` of strain.
    pub points: Vec<UniaxialPoint>,
    /// Steps taken.
    pub steps: u64,
}

impl UniaxialRun {
    /// The record nearest to strain magnitude `s`.
    pub fn at(&self, s: f64) -> Option<&UniaxialPoint> {
        self.points.iter().min_by(|a, b| {
            (a.strain.abs() - s)
                .abs()
                .total_cmp(&(b.strain.abs() - s).abs())
        })
    }
}

/// Runs one uniaxial test on a copy of `specimen` with the case's integrator and sintered
/// bonds plus new contacts on touch
/// ([`ContactRule::default`]). `on_record` is called with the simulation and the new
/// record at each record (progress lines, snapshots); the record's whole
/// [`crate::measure::Observation`] is `Simulation::last_observation`.
pub fn run_uniaxial<S: Space>(
    specimen: &Specimen<S>,
    case: &UniaxialCase,
    on_record: impl FnMut(&Simulation<Particles<S>, S>, &UniaxialPoint),
) -> Result<UniaxialRun> {
    run_uniaxial_with(specimen, case, case.integrator.build_in()?, on_record)
}

/// As [`run_uniaxial`] with a given integrator.
pub fn run_uniaxial_with<S: Space>(
    specimen: &Specimen<S>,
    case: &UniaxialCase,
    integrator: Box<dyn Integrator<S>>,
    on_record: impl FnMut(&Simulation<Particles<S>, S>, &UniaxialPoint),
) -> Result<UniaxialRun> {
    let law = case.law.build_in(case.eta)?;
    run_uniaxial_custom(specimen, case, law, integrator, on_record)
}

/// As [`run_uniaxial`] with a given law (any [`ContactLaw`], a user's own included; the
/// case's `law` then only names the run) and integrator.
pub fn run_uniaxial_custom<S: Space>(
    specimen: &Specimen<S>,
    case: &UniaxialCase,
    law: Box<dyn ContactLaw<S>>,
    integrator: Box<dyn Integrator<S>>,
    mut on_record: impl FnMut(&Simulation<Particles<S>, S>, &UniaxialPoint),
) -> Result<UniaxialRun> {
    positive("stress magnitude", case.stress)?;
    positive("final strain", case.max_strain)?;
    positive("record interval", case.record_every)?;
    let s = if case.tension {
        case.stress
    } else {
        -case.stress
    };
    let mut sim = Simulation::builder(specimen.particles.clone())
        .rule(ContactRule::default())
        .contacts(specimen.bonds.clone())
        .law_boxed(law)
        .integrator_boxed(integrator)
        .loading(UniaxialStress::new(s, Transmission::Platens)?)
        .build()?;
    let mut points = vec![];
    let mut next = case.record_every;
    loop {
        sim.step()?;
        let e = sim.strain().abs();
        if e >= next - 1e-12 {
            let o = sim.observe()?;
            let point = UniaxialPoint {
                strain: o.strain,
                time: o.time,
                eta_meas: o.eta_meas,
                eta_affine: o.eta_affine,
                lateral_ratio: o.lateral_ratio,
                coordination: o.coordination,
                gamma: o.gamma,
                power_residual: (o.external_power - o.dissipation - o.regularisation_dissipation)
                    .abs()
                    / o.external_power.abs(),
            };
            on_record(&sim, &point);
            points.push(point);
            next += case.record_every;
            if e >= case.max_strain - 1e-12 {
                break;
            }
        }
    }
    Ok(UniaxialRun {
        case: *case,
        points,
        steps: sim.counters().steps,
    })
}

/// The runs' records as the main example's CSV: `law, mode, strain, eta_meas, eta_affine,
/// lateral_ratio, coordination, gamma` (Pa s, kg/m^2 or kg/m^3), and with `dim` a last
/// column of it (the 3D file's).
pub fn uniaxial_csv(runs: &[UniaxialRun], dim: Option<&str>) -> crate::output::CsvTable {
    let mut header = vec![
        "law",
        "mode",
        "strain",
        "eta_meas",
        "eta_affine",
        "lateral_ratio",
        "coordination",
        "gamma",
    ];
    if dim.is_some() {
        header.push("dim");
    }
    let mut csv = crate::output::CsvTable::new(&header);
    for run in runs {
        for p in &run.points {
            let mut row = vec![
                run.case.law.name().to_string(),
                run.case.mode().to_string(),
                format!("{:.5}", p.strain),
                format!("{:.6e}", p.eta_meas),
                format!("{:.6e}", p.eta_affine),
                format!("{:.5}", p.lateral_ratio),
                format!("{:.5}", p.coordination),
                format!("{:.6e}", p.gamma),
            ];
            if let Some(d) = dim {
                row.push(d.to_string());
            }
            csv.row(row);
        }
    }
    csv
}

/// The SVG of `eta_meas / eta` against strain (like the paper's Fig. 3), the raw law
/// dashed, with a dashed reference line `(label, value)` (`16/15` in 2D, 1 in 3D).
///
/// Errors: [`Error::Io`] when the file cannot be written.
pub fn uniaxial_svg(
    runs: &[UniaxialRun],
    eta: f64,
    title: String,
    reference: (&str, f64),
    path: impl AsRef<std::path::Path>,
) -> Result<()> {
    use crate::output::{Series, SvgPlot};
    let colors = [
        "#d62728", "#ff7f0e", "#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#17becf", "#7f7f7f",
        "#bcbd22", "#e377c2",
    ];
    let mut series: Vec<Series> = runs
        .iter()
        .enumerate()
        .map(|(k, r)| Series {
            label: format!("{} {}", r.case.law.name(), r.case.mode()),
            color: colors[k % colors.len()].to_string(),
            dashed: r.case.law == LawChoice::Raw,
            points: r
                .points
                .iter()
                .map(|p| (p.strain, p.eta_meas / eta))
                .collect(),
        })
        .collect();
    series.push(Series {
        label: reference.0.into(),
        color: "#777".into(),
        dashed: true,
        points: vec![(-0.3, reference.1), (0.3, reference.1)],
    });
    SvgPlot {
        title,
        x_label: "strain (positive: tension)".into(),
        y_label: "eta_meas / eta".into(),
        series,
        ..Default::default()
    }
    .write(path)
}

#[cfg(feature = "serde")]
crate::error::serde_validated!(UniaxialCase);
