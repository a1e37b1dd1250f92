//! Scene files: a whole run described in TOML (feature `scene`; the format's reference,
//! every key with its unit, is docs/scene-format.md).
//!
//! [`SceneFile::parse`] reads and validates a scene: an unknown key, a value of the wrong
//! type, a missing required value, a value out of its range and an inconsistent
//! combination are each refused with [`Error::Parse`] naming the key and its line, before
//! anything is computed. [`SceneFile::describe`] says what the scene will compute and the
//! effects it declares; [`SceneFile::run`] runs it and writes its outputs, each CSV
//! carrying its provenance (crate version and the FNV-1a hash of the scene text) on a
//! first `#` line.
//!
//! Two kinds of scene:
//! - a **uniaxial series** (`[experiment] kind = "uniaxial"`): the paper's test at constant
//!   stress for each law and mode listed, on one specimen, written as the main example's
//!   CSV ([`crate::experiment::uniaxial_csv`]) and SVG; `scenes/paper.toml` gives the same
//!   rows as `cargo run --release --example uniaxial`;
//! - a **single run**: a specimen, a domain, a rule, a law, an integrator, loadings and a
//!   stop condition, with an observation row every `output.every` steps.

use crate::contact::{ContactLaw, ContactRule};
use crate::error::{Error, Result};
use crate::experiment::{run_uniaxial, IntegratorChoice, LawChoice, UniaxialCase, UniaxialRun};
use crate::integrate::Integrator;
use crate::loading::Loading;
use crate::output::CsvTable;
use crate::particles::ParticleStorage;
use crate::registry::{self, Args, DomainKind, SpecimenSource, Value};
use crate::scene::{PackingParams, Specimen};
use crate::space::{Space, D2, D3};
use crate::Simulation;
use serde::Deserialize;

/// The scene format version this crate writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// The first string of a scene run's checkpoint (the scene, its folder, the CSV rows so
/// far, then the simulation's checkpoint).
const SCENE_RUN_TAG: &str = "viscodem scene run";

/// What a scene run's checkpoint carries back: the CSV rows, the simulation's
/// checkpoint, the VTU series' snapshots so far (time, file name).
type Resume = (Vec<String>, Vec<u8>, Vec<(f64, String)>);

/// A parsed, validated scene file (module docs).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Format version (1).
    pub format: u32,
    /// 2 (disks) or 3 (spheres).
    pub dimension: u8,
    /// The specimen.
    pub specimen: SpecimenSpec,
    /// The domain (default bounded).
    #[serde(default)]
    pub domain: DomainSpec,
    /// When contacts form and break (default: sintered bonds, forming on touch).
    #[serde(default)]
    pub rule: RuleSpec,
    /// The contact law (a single run).
    pub law: Option<NamedSpec>,
    /// The integrator and its step control.
    pub integrator: NamedSpec,
    /// Loadings (a single run in a bounded or laterally periodic domain).
    #[serde(default)]
    pub loading: Vec<NamedSpec>,
    /// The macroscopic control of a periodic cell (required by `domain.kind =
    /// "periodic-cell"`, refused elsewhere).
    pub control: Option<ControlSpec>,
    /// The relaxed calibration of a periodic cell (optional; refused elsewhere).
    pub calibration: Option<CalibrationSpec>,
    /// When a single run stops.
    pub stop: Option<StopSpec>,
    /// A uniaxial series instead of a single run.
    pub experiment: Option<ExperimentSpec>,
    /// What is written.
    #[serde(default)]
    pub output: OutputSpec,
    #[serde(skip)]
    text: String,
}

/// `[specimen]`: a generator of the registry ([`crate::registry::SPECIMENS`]) and the
/// keys its entry takes (read, checked, defaults filled in and any other key refused by
/// the registry).
#[derive(Debug, Clone, Deserialize)]
pub struct SpecimenSpec {
    /// `"paper"` (the 1056-disk specimen), `"packing"` (a disordered packing) or `"file"`.
    pub generator: String,
    /// Every other key of the table, as written.
    #[serde(flatten)]
    pub keys: toml::Table,
}

/// `[control]`: what a periodic cell imposes ([`crate::periodic::MacroControl`]).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlSpec {
    /// `"uniaxial-stress"` (stress along the loading axis, y in 2D and z in 3D, every other
    /// component stress-free), `"oedometric"` (that stress, every other rate zero),
    /// `"stress-free"` or `"strain-rate"` (every Voigt rate imposed).
    pub kind: String,
    /// Uniaxial or oedometric: the stress (Pa in 3D, Pa m in 2D; positive in tension).
    pub stress: Option<f64>,
    /// Strain rate: the Voigt rates (1/s; engineering shear), 3 in 2D (`xx, yy, xy`), 6 in
    /// 3D (`xx, yy, zz, yz, xz, xy`).
    pub rates: Option<Vec<f64>>,
}

/// `[calibration]`: the relaxed calibration of a periodic cell to the law's `eta`
/// ([`crate::periodic::Calibrator`] in 2D, [`crate::periodic::SphereCalibrator`] in 3D).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationSpec {
    /// Steps between calibrations.
    pub every: usize,
    /// 2D: calibrate the tangential ratio too (to the lateral ratio 1/3), from this
    /// starting ratio.
    pub tangential: Option<f64>,
}

/// `[domain]`: a domain of the registry ([`crate::registry::DOMAINS`]) and its keys.
#[derive(Debug, Clone, Deserialize, Default)]
pub struct DomainSpec {
    /// `"bounded"` (default), `"periodic-x"`, `"periodic-xy"` (spheres) or
    /// `"periodic-cell"` (periodic along every axis, under `[control]`).
    pub kind: Option<String>,
    /// Every other key of the table (`width`, `width_y`), as written.
    #[serde(flatten)]
    pub keys: toml::Table,
}

/// `[rule]`.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RuleSpec {
    /// New contacts when particles touch (default true).
    pub form_on_touch: Option<bool>,
    /// Break ratio `b` (contacts break beyond `(a_i + a_j)(1 + b)`; absent: never).
    pub break_ratio: Option<f64>,
    /// Verlet skin, fraction of the mean radius (default 0.3).
    pub skin: Option<f64>,
}

/// `[law]`, `[integrator]` and each `[[loading]]`: a named choice of the registry
/// ([`crate::registry`]): its `kind` and the keys its entry takes (read, checked, defaults
/// filled in and any other key refused by the registry, never by a copy here).
#[derive(Debug, Clone, Deserialize)]
pub struct NamedSpec {
    /// The entry's name (`"corrected"`, `"inertia-free"`, `"uniaxial-stress"`, ...).
    pub kind: String,
    /// Every other key of the table, as written.
    #[serde(flatten)]
    pub keys: toml::Table,
}

/// `[stop]`: the first condition reached stops the run.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StopSpec {
    /// Platen strain magnitude.
    pub strain: Option<f64>,
    /// Time (s).
    pub time: Option<f64>,
    /// Steps.
    pub steps: Option<u64>,
}

/// `[experiment]`: a uniaxial series.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    /// `"uniaxial"`.
    pub kind: String,
    /// Laws, in order (`"raw"`, `"corrected"`, `"exact"`, `"relaxed"`).
    pub laws: Vec<String>,
    /// Modes, in order (`"tension"`, `"compression"`; default both).
    pub modes: Option<Vec<String>>,
    /// Target viscosity `eta` (Pa s; default 1).
    pub eta: Option<f64>,
    /// Stress magnitude (default `1e-4 eta`).
    pub stress: Option<f64>,
    /// Final strain magnitude (default 0.30).
    pub max_strain: Option<f64>,
    /// Strain between records (default 0.01).
    pub record_every: Option<f64>,
    /// Relaxed law: surface layer (mean diameters, default 1).
    pub layer: Option<f64>,
    /// Relaxed law: law evaluations between calibrations (default 10).
    pub every: Option<usize>,
}

/// `[output]`.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// CSV path (relative to the working directory).
    pub csv: Option<String>,
    /// SVG path (a uniaxial series).
    pub svg: Option<String>,
    /// Steps between observation rows (a single run; default 1).
    pub every: Option<u64>,
    /// Checkpoint path of a single run (written atomically; `viscodem resume` continues
    /// from it). Written every `checkpoint_every` steps and when the run is interrupted.
    pub checkpoint: Option<String>,
    /// Steps between checkpoints (needs `checkpoint`).
    pub checkpoint_every: Option<u64>,
    /// VTU snapshots of a single run: the path stem (`target/scene/run` writes
    /// `target/scene/run_00000.vtu`, ... and `target/scene/run.pvd`); after a resume the
    /// series goes on.
    pub vtu: Option<String>,
    /// Steps between VTU snapshots (default `every`; needs `vtu`).
    pub vtu_every: Option<u64>,
}

/// What a run reports as it goes (for progress bars).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// The run within a series (from 0) and how many there are.
    pub run: (usize, usize),
    /// Fraction of the run's stop condition reached, 0 to 1.
    pub done: f64,
    /// Steps of this run so far.
    pub steps: u64,
}

/// What [`SceneFile::run`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneOutcome {
    /// The CSV table written (also returned when no path was given).
    pub csv: CsvTable,
    /// Steps over all runs.
    pub steps: u64,
    /// Runs.
    pub runs: usize,
    /// True when the run stopped on an interrupt (its checkpoint written) before its stop
    /// condition.
    pub interrupted: bool,
}

/// FNV-1a 64-bit hash of `text` (identifies a scene in the outputs; not cryptographic).
pub fn fnv1a(text: &str) -> u64 {
    crate::checkpoint::fnv1a(text.as_bytes())
}

/// The line (from 1) of `key` in table `table` (`"law"`, `"loading"` with its index for an
/// array of tables, `""` for the top level), or of the table's header, or 1.
fn line_of(text: &str, table: &str, index: usize, key: &str) -> usize {
    let mut current = String::new();
    let mut seen = 0usize;
    let mut header_line = None;
    for (k, raw) in text.lines().enumerate() {
        let l = raw.split('#').next().unwrap_or("").trim();
        if let Some(name) = l.strip_prefix("[[").and_then(|r| r.strip_suffix("]]")) {
            if name.trim() == table {
                seen += 1;
            }
            current = format!("{}#{}", name.trim(), seen.saturating_sub(1));
            if name.trim() == table && seen == index + 1 {
                header_line = Some(k + 1);
            }
            continue;
        }
        if let Some(name) = l.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
            current = format!("{}#0", name.trim());
            if name.trim() == table {
                header_line = Some(k + 1);
            }
            continue;
        }
        let here = if table.is_empty() {
            current.is_empty()
        } else {
            current == format!("{table}#{index}")
        };
        if here && !l.is_empty() && l.split('=').next().map(str::trim) == Some(key) {
            return k + 1;
        }
    }
    header_line.unwrap_or(1)
}

/// A value error at `table.key`.
struct At<'a> {
    text: &'a str,
    table: &'a str,
    index: usize,
}

impl At<'_> {
    fn err(&self, key: &str, message: impl std::fmt::Display) -> Error {
        let name = match (self.table, key) {
            ("", k) => k.to_string(),
            (t, "") => t.to_string(),
            ("loading", k) => format!("loading[{}].{k}", self.index),
            (t, k) => format!("{t}.{k}"),
        };
        Error::Parse {
            kind: "scene",
            line: line_of(self.text, self.table, self.index, key),
            message: format!("`{name}`: {message}"),
        }
    }
    fn positive(&self, key: &str, v: Option<f64>) -> Result<()> {
        match v {
            Some(x) if !(x.is_finite() && x > 0.0) => Err(self.err(
                key,
                format!("{x} is out of range: must be finite and positive"),
            )),
            _ => Ok(()),
        }
    }
    fn require<T: Clone>(&self, key: &str, v: &Option<T>, why: &str) -> Result<T> {
        v.clone()
            .ok_or_else(|| self.err(key, format!("missing: required {why}")))
    }
    fn forbid<T>(&self, key: &str, v: &Option<T>, why: &str) -> Result<()> {
        match v {
            Some(_) => Err(self.err(key, format!("inconsistent: {why}"))),
            None => Ok(()),
        }
    }
    fn one_of(&self, key: &str, v: &str, allowed: &[&str]) -> Result<()> {
        if allowed.contains(&v) {
            Ok(())
        } else {
            Err(self.err(
                key,
                format!("`{v}` is out of range: one of {}", allowed.join(", ")),
            ))
        }
    }
}

impl SceneFile {
    /// Parses and validates a scene (module docs).
    ///
    /// Errors: [`Error::Parse`] naming the key and its line (unknown key, wrong type,
    /// missing value, value out of range, inconsistent combination).
    pub fn parse(text: &str) -> Result<Self> {
        let mut scene: SceneFile = toml::from_str(text).map_err(|e| {
            let start = e.span().map_or(0, |s| s.start.min(text.len()));
            let line = text[..start].matches('\n').count() + 1;
            // The key of the offending line, when the message does not name it (a wrong
            // type names only the types).
            let key = text
                .lines()
                .nth(line - 1)
                .and_then(|l| l.split_once('='))
                .map(|(k, _)| k.trim().to_string())
                .filter(|k| !k.is_empty() && !e.message().contains(&format!("`{k}`")));
            Error::Parse {
                kind: "scene",
                line,
                message: match key {
                    Some(k) => format!("`{k}`: {}", e.message()),
                    None => e.message().to_string(),
                },
            }
        })?;
        scene.text = text.to_string();
        scene.validate()?;
        Ok(scene)
    }

    /// Reads and parses a scene file, then opens and reads the particle file it names
    /// ([`Self::check_files`], relative to the scene's folder).
    ///
    /// Errors: [`Error::Io`] naming the path, those of [`Self::parse`] and of
    /// [`Self::check_files`].
    pub fn read(path: impl AsRef<std::path::Path>) -> Result<Self> {
        let path = path.as_ref();
        let s = Self::parse(&crate::error::read_text(path)?)?;
        s.check_files(path.parent().unwrap_or(std::path::Path::new("")))?;
        Ok(s)
    }

    /// Opens and reads every file the scene names (a file specimen's particles, relative to
    /// `base`, the scene's folder), so that a scene `check` calls valid also runs: a
    /// missing or unreadable file, a directory, or a file the importer refuses (a CSV
    /// with a header but no rows, a LAMMPS file whose atom count disagrees with its body)
    /// is refused here, at `specimen.path`, naming the path.
    ///
    /// Errors: [`Error::Parse`] at `specimen.path`.
    pub fn check_files(&self, base: &std::path::Path) -> Result<()> {
        let SpecimenSource::File { path, .. } = self.specimen_source()?.0 else {
            return Ok(());
        };
        let at = self.at("specimen", 0);
        let path = base.join(path);
        if path.is_dir() {
            return Err(at.err(
                "path",
                format!("out of range: {} is a directory", path.display()),
            ));
        }
        let read = match self.dimension {
            2 => self.specimen::<D2>(base).map(drop),
            _ => self.specimen::<D3>(base).map(drop),
        };
        read.map_err(|e| match e {
            Error::Io(m) => at.err("path", format!("out of range: cannot be read: {m}")),
            other => at.err("path", format!("out of range: {}: {other}", path.display())),
        })
    }

    /// The FNV-1a hash of the scene's text.
    pub fn hash(&self) -> u64 {
        fnv1a(&self.text)
    }

    fn at<'a>(&'a self, table: &'a str, index: usize) -> At<'a> {
        At {
            text: &self.text,
            table,
            index,
        }
    }

    /// The registry's arguments of a named table (`law`, `integrator`, `loading` with
    /// its index), as written.
    fn args(&self, table: &str, index: usize, keys: &toml::Table) -> Result<Args> {
        let at = self.at(table, index);
        let mut a = Args::new();
        for (k, v) in keys {
            let number = |x: &toml::Value| match x {
                toml::Value::Float(f) => Ok(*f),
                toml::Value::Integer(i) => Ok(*i as f64),
                _ => Err(at.err(k, "wrong type: a list of numbers")),
            };
            let value = match v {
                toml::Value::Float(x) => Value::Number(*x),
                toml::Value::Integer(x) => Value::Integer(*x),
                toml::Value::Boolean(x) => Value::Bool(*x),
                toml::Value::String(x) => Value::Text(x.clone()),
                toml::Value::Array(items) => {
                    Value::Numbers(items.iter().map(number).collect::<Result<_>>()?)
                }
                _ => return Err(at.err(k, "wrong type: a number, a word or a list of numbers")),
            };
            a.set(k, value).map_err(|e| self.located(table, index, e))?;
        }
        Ok(a)
    }

    /// A registry error at its key of `table`, with the key's line; the constructors'
    /// own errors at the key naming the table's entry.
    fn located(&self, table: &str, index: usize, e: Error) -> Error {
        let at = self.at(table, index);
        match e {
            Error::Argument { key, message } => at.err(&key, message),
            Error::Parse { .. } => e,
            other => {
                // At the key that names the table's entry (`kind`, or a specimen's
                // `generator`).
                let tag = registry::FAMILIES.iter().find(|f| f.0 == table);
                at.err(
                    tag.map_or("kind", |f| f.1),
                    format!("out of range: {other}"),
                )
            }
        }
    }

    /// Where the specimen comes from (the registry's reading of `[specimen]`), and what it
    /// read (defaults filled in).
    fn specimen_source(&self) -> Result<(SpecimenSource, Args)> {
        let s = &self.specimen;
        let mut a = self.args("specimen", 0, &s.keys)?;
        let d = self.dimension as usize;
        let src = registry::specimen_source(&s.generator, &mut a, d)
            .map_err(|e| self.located("specimen", 0, e))?;
        Ok((src, a))
    }

    /// The domain (the registry's reading of `[domain]`, `"bounded"` when absent).
    fn domain_kind(&self) -> Result<(DomainKind, Args)> {
        let dm = &self.domain;
        let mut a = self.args("domain", 0, &dm.keys)?;
        let name = dm.kind.as_deref().unwrap_or("bounded");
        let kind = registry::domain(name, &mut a, self.dimension as usize)
            .map_err(|e| self.located("domain", 0, e))?;
        Ok((kind, a))
    }

    /// The single run's law, and what the registry read (defaults filled in).
    fn build_law<S: Space>(&self) -> Result<(Box<dyn ContactLaw<S>>, Args)> {
        let spec = self.law.as_ref().ok_or(Error::MissingLaw)?;
        let mut a = self.args("law", 0, &spec.keys)?;
        let law = registry::law::<S>(&spec.kind, &mut a).map_err(|e| self.located("law", 0, e))?;
        Ok((law, a))
    }

    /// The law's target viscosity `eta` (Pa s; 1 where the law has none, as
    /// `raw-constant`).
    fn law_eta(&self) -> f64 {
        match self.law.as_ref().and_then(|l| l.keys.get("eta")) {
            Some(toml::Value::Float(x)) => *x,
            Some(toml::Value::Integer(x)) => *x as f64,
            _ => 1.0,
        }
    }

    /// The single run's integrator, and what the registry read.
    fn build_integrator<S: Space>(&self) -> Result<(Box<dyn Integrator<S>>, Args)> {
        let spec = &self.integrator;
        let mut a = self.args("integrator", 0, &spec.keys)?;
        let it = registry::integrator::<S>(&spec.kind, &mut a)
            .map_err(|e| self.located("integrator", 0, e))?;
        Ok((it, a))
    }

    /// A series' integrator (the inertia-free one steps by strain), and what the
    /// registry read.
    fn series_integrator(&self, dim: usize) -> Result<(IntegratorChoice, Args)> {
        let spec = &self.integrator;
        let mut a = self.args("integrator", 0, &spec.keys)?;
        let it = registry::integrator_choice(&spec.kind, &mut a, dim)
            .map_err(|e| self.located("integrator", 0, e))?;
        Ok((it, a))
    }

    /// Loading `k`, and what the registry read.
    fn build_loading<S: Space>(&self, k: usize) -> Result<(Box<dyn Loading<S>>, Args)> {
        let spec = &self.loading[k];
        let mut a = self.args("loading", k, &spec.keys)?;
        let l = registry::loading::<S>(&spec.kind, &mut a)
            .map_err(|e| self.located("loading", k, e))?;
        Ok((l, a))
    }

    /// A series' laws, each from the registry with the series' `layer` and `every`;
    /// either given but taken by none of the laws is refused.
    fn series_laws(&self, dim: usize) -> Result<Vec<LawChoice>> {
        Ok(self
            .series_laws_resolved(dim)?
            .into_iter()
            .map(|r| r.0)
            .collect())
    }

    /// What the registry read for each law of a series (empty on an error).
    fn series_law_args(&self, dim: usize) -> Vec<Args> {
        self.series_laws_resolved(dim)
            .map(|v| v.into_iter().map(|r| r.1).collect())
            .unwrap_or_default()
    }

    /// [`Self::series_laws`] with what the registry read for each.
    fn series_laws_resolved(&self, dim: usize) -> Result<Vec<(LawChoice, Args)>> {
        let Some(e) = &self.experiment else {
            return Ok(vec![]);
        };
        let at = self.at("experiment", 0);
        let mut given = Args::new();
        if let Some(l) = e.layer {
            given.set("layer", Value::Number(l))?;
        }
        if let Some(n) = e.every {
            given.set("every", Value::Integer(n as i64))?;
        }
        let mut used = vec![];
        let mut out = vec![];
        for name in &e.laws {
            let mut a = given.clone();
            let choice = registry::law_choice(name, &mut a, dim).map_err(|err| match err {
                Error::Argument { key, message } if key == "kind" || key == "laws" => {
                    at.err("laws", message)
                }
                Error::Argument { key, message } => at.err(&key, message),
                other => other,
            })?;
            used.extend(a.resolved().iter().filter(|r| !r.2).map(|r| r.0.clone()));
            out.push((choice, a));
        }
        for key in given.keys() {
            if !used.iter().any(|u| u == key) {
                return Err(at.err(
                    key,
                    "inconsistent: no law of the series takes it (only relaxed and relaxed-tangential do)",
                ));
            }
        }
        Ok(out)
    }

    fn validate(&self) -> Result<()> {
        let top = self.at("", 0);
        if self.format > FORMAT_VERSION || self.format == 0 {
            return Err(top.err(
                "format",
                format!(
                    "{} is out of range: this crate reads format {FORMAT_VERSION}",
                    self.format
                ),
            ));
        }
        if !(self.dimension == 2 || self.dimension == 3) {
            return Err(top.err(
                "dimension",
                format!("{} is out of range: 2 or 3", self.dimension),
            ));
        }
        let d = self.dimension as usize;
        let kind = self.validate_domain(d)?;
        // Rule.
        let at = self.at("rule", 0);
        at.positive("skin", self.rule.skin)?;
        if let Some(b) = self.rule.break_ratio {
            if !(b.is_finite() && b >= 0.0) {
                return Err(at.err("break_ratio", format!("{b} is out of range: [0, inf)")));
            }
        }
        // The integrator: the registry reads, checks and refuses its keys.
        match (&self.experiment, d) {
            (Some(_), _) => {
                self.series_integrator(d)?;
            }
            (None, 2) => {
                self.build_integrator::<D2>()?;
            }
            (None, _) => {
                self.build_integrator::<D3>()?;
            }
        }
        // A series or a single run.
        match &self.experiment {
            Some(e) => self.validate_series(e, d, kind),
            None => self.validate_single(d, kind),
        }
    }

    /// `[domain]` (and a cell's `[control]`, `[calibration]`) and `[specimen]`, read by
    /// the registry; returns the domain's kind.
    fn validate_domain(&self, d: usize) -> Result<&'static str> {
        self.specimen_source()?;
        let kind = match self.domain_kind()?.0 {
            DomainKind::Bounded => "bounded",
            DomainKind::PeriodicX(_) => "periodic-x",
            DomainKind::PeriodicXY(..) => "periodic-xy",
            DomainKind::PeriodicCell => "periodic-cell",
        };
        if kind == "periodic-cell" && self.specimen.generator != "packing" {
            return Err(self.at("specimen", 0).err(
                "generator",
                "inconsistent: a periodic cell is generated as a periodic packing (generator = \"packing\")",
            ));
        }
        self.validate_cell(kind == "periodic-cell", d)?;
        Ok(kind)
    }

    /// A uniaxial series: `[experiment]`, and what a series refuses.
    fn validate_series(&self, e: &ExperimentSpec, d: usize, kind: &str) -> Result<()> {
        let at = self.at("experiment", 0);
        at.one_of("kind", &e.kind, &["uniaxial"])?;
        if e.laws.is_empty() {
            return Err(at.err("laws", "out of range: at least one law"));
        }
        self.series_laws(d)?;
        for l in &e.laws {
            if d == 3
                && l == "relaxed"
                && self.domain.kind.as_deref().unwrap_or("bounded") != "bounded"
            {
                return Err(at.err("laws", "inconsistent: a series runs on a bounded specimen"));
            }
        }
        for m in e.modes.iter().flatten() {
            at.one_of("modes", m, &["tension", "compression"])?;
        }
        for (k, v) in [
            ("eta", e.eta),
            ("stress", e.stress),
            ("max_strain", e.max_strain),
            ("record_every", e.record_every),
            ("layer", e.layer),
        ] {
            at.positive(k, v)?;
        }
        if e.max_strain.is_some_and(|s| s >= 0.9) {
            return Err(at.err("max_strain", "out of range: below 0.9"));
        }
        if kind != "bounded" {
            return Err(self.at("domain", 0).err(
                "kind",
                "inconsistent: a uniaxial series runs on a bounded specimen",
            ));
        }
        for (k, present) in [
            ("law", self.law.is_some()),
            ("stop", self.stop.is_some()),
            ("loading", !self.loading.is_empty()),
        ] {
            if present {
                return Err(self.at(k, 0).err(
                    "",
                    "inconsistent: a uniaxial series sets its own law, loading and stop",
                ));
            }
        }
        if self.output.every.is_some() {
            return Err(self.at("output", 0).err(
                "every",
                "inconsistent: a series records every record_every of strain",
            ));
        }
        if self.output.checkpoint.is_some() {
            return Err(self.at("output", 0).err(
                "checkpoint",
                "inconsistent: a series is not checkpointed (a single run is)",
            ));
        }
        if self.output.vtu.is_some() {
            return Err(self.at("output", 0).err(
                "vtu",
                "inconsistent: a series writes CSV and SVG (a single run writes VTU)",
            ));
        }
        Ok(())
    }

    /// A single run: `[law]`, `[stop]`, `[[loading]]`, `[output]`.
    fn validate_single(&self, d: usize, kind: &str) -> Result<()> {
        let top = self.at("", 0);
        let law = self.law.as_ref().ok_or_else(|| {
            top.err(
                "law",
                "missing: required by a single run (or give [experiment])",
            )
        })?;
        match d {
            2 => drop(self.build_law::<D2>()?),
            _ => drop(self.build_law::<D3>()?),
        }
        let stop = self
            .stop
            .as_ref()
            .ok_or_else(|| top.err("stop", "missing: required by a single run"))?;
        let at = self.at("stop", 0);
        if stop.strain.is_none() && stop.time.is_none() && stop.steps.is_none() {
            return Err(at.err("", "missing: strain, time or steps"));
        }
        at.positive("strain", stop.strain)?;
        at.positive("time", stop.time)?;
        if stop.steps == Some(0) {
            return Err(at.err("steps", "0 is out of range: at least 1"));
        }
        for k in 0..self.loading.len() {
            match d {
                2 => drop(self.build_loading::<D2>(k)?),
                _ => drop(self.build_loading::<D3>(k)?),
            }
        }
        if self.output.every == Some(0) {
            return Err(self
                .at("output", 0)
                .err("every", "0 is out of range: at least 1"));
        }
        let out = self.at("output", 0);
        if self.output.checkpoint_every == Some(0) {
            return Err(out.err("checkpoint_every", "0 is out of range: at least 1"));
        }
        if self.output.checkpoint_every.is_some() {
            out.require("checkpoint", &self.output.checkpoint, "by checkpoint_every")?;
        }
        if self.output.vtu_every == Some(0) {
            return Err(out.err("vtu_every", "0 is out of range: at least 1"));
        }
        if self.output.vtu_every.is_some() {
            out.require("vtu", &self.output.vtu, "by vtu_every")?;
        }
        if self.output.vtu.as_deref() == Some("") {
            return Err(out.err("vtu", "out of range: empty"));
        }
        if kind == "periodic-cell" && law.kind == "relaxed" {
            return Err(self.at("law", 0).err(
                "kind",
                "inconsistent: a periodic cell has no surface to hold; give [calibration] instead",
            ));
        }
        Ok(())
    }

    /// `[control]` and `[calibration]`: required / allowed in a periodic cell only, and
    /// loadings refused there (the cell's control imposes its rates and stresses).
    fn validate_cell(&self, cell: bool, d: usize) -> Result<()> {
        if !cell {
            for (t, present) in [
                ("control", self.control.is_some()),
                ("calibration", self.calibration.is_some()),
            ] {
                if present {
                    return Err(self.at(t, 0).err(
                        "",
                        "inconsistent: only a periodic cell (domain.kind = \"periodic-cell\") takes it",
                    ));
                }
            }
            return Ok(());
        }
        if !self.loading.is_empty() {
            return Err(self.at("loading", 0).err(
                "",
                "inconsistent: a periodic cell is loaded through [control], not loadings",
            ));
        }
        let c = self.control.as_ref().ok_or_else(|| {
            self.at("", 0)
                .err("control", "missing: required by a periodic cell")
        })?;
        let at = self.at("control", 0);
        at.one_of(
            "kind",
            &c.kind,
            &[
                "uniaxial-stress",
                "oedometric",
                "stress-free",
                "strain-rate",
            ],
        )?;
        let stressed = c.kind == "uniaxial-stress" || c.kind == "oedometric";
        if stressed {
            let v = at.require("stress", &c.stress, "by a stress control")?;
            if !v.is_finite() {
                return Err(at.err("stress", format!("{v} is out of range: must be finite")));
            }
        } else {
            at.forbid(
                "stress",
                &c.stress,
                "only a uniaxial or oedometric control takes it",
            )?;
        }
        if c.kind == "strain-rate" {
            let r = at.require("rates", &c.rates, "by a strain-rate control")?;
            let voigt = d * (d + 1) / 2;
            if r.len() != voigt {
                return Err(at.err(
                    "rates",
                    format!(
                        "{} components: inconsistent with dimension = {d} ({voigt} Voigt rates)",
                        r.len()
                    ),
                ));
            }
            if let Some(x) = r.iter().find(|x| !x.is_finite()) {
                return Err(at.err("rates", format!("{x} is out of range: must be finite")));
            }
        } else {
            at.forbid("rates", &c.rates, "only a strain-rate control takes it")?;
        }
        if let Some(cal) = &self.calibration {
            let at = self.at("calibration", 0);
            if cal.every == 0 {
                return Err(at.err("every", "0 is out of range: at least 1"));
            }
            at.positive("tangential", cal.tangential)?;
            if d == 3 && cal.tangential.is_some() {
                return Err(at.err(
                    "tangential",
                    "inconsistent: the 3D calibration has normal dashpots only",
                ));
            }
        }
        Ok(())
    }

    /// What the scene will compute and the effects it declares, in lines of text.
    pub fn describe(&self) -> Vec<String> {
        let mut out = vec![format!(
            "scene format {}, dimension {} ({}), hash {:016x}",
            self.format,
            self.dimension,
            if self.dimension == 2 {
                "disks"
            } else {
                "spheres"
            },
            self.hash()
        )];
        match self.specimen_source() {
            Ok((src, a)) => {
                let what = match src {
                    SpecimenSource::Paper => "the paper's 1056-disk specimen".to_string(),
                    SpecimenSource::Packing(p) => {
                        format!("disordered packing of {} particles at phi = {}", p.n, p.phi)
                    }
                    SpecimenSource::File { path, format, .. } => format!("{format} file {path}"),
                };
                out.push(format!("specimen: {what}"));
                if !a.resolved().is_empty() {
                    out.push(resolved_line("specimen", &self.specimen.generator, &a));
                }
            }
            Err(e) => out.push(format!("specimen: {e}")),
        }
        let domain = self.domain.kind.as_deref().unwrap_or("bounded");
        match self.domain_kind() {
            Ok((_, a)) => {
                out.push(format!("domain: {domain}"));
                if !a.resolved().is_empty() {
                    out.push(resolved_line("domain", domain, &a));
                }
            }
            Err(e) => out.push(format!("domain: {e}")),
        }
        let d = self.dimension as usize;
        let it = match (&self.experiment, d) {
            (Some(_), _) => self.series_integrator(d).map(|r| r.1),
            (None, 2) => self.build_integrator::<D2>().map(|r| r.1),
            (None, _) => self.build_integrator::<D3>().map(|r| r.1),
        };
        match it {
            Ok(a) => {
                out.push(resolved_line("integrator", &self.integrator.kind, &a));
                out.push(format!("step control: {}", step_control(&a)));
            }
            Err(e) => out.push(format!("integrator: {} ({e})", self.integrator.kind)),
        }
        match &self.experiment {
            Some(e) => self.describe_series(e, &mut out),
            None => self.describe_single(&mut out),
        }
        if let Some(c) = &self.output.csv {
            out.push(format!("writes: {c}"));
        }
        if let Some(c) = &self.output.svg {
            out.push(format!("writes: {c}"));
        }
        out
    }

    /// [`Self::describe`]'s lines of a uniaxial series.
    fn describe_series(&self, e: &ExperimentSpec, out: &mut Vec<String>) {
        let d = self.dimension as usize;
        let modes = e
            .modes
            .clone()
            .unwrap_or_else(|| vec!["tension".into(), "compression".into()]);
        out.push(format!(
            "computes: uniaxial series, {} runs (laws {}; modes {}) to strain {}",
            e.laws.len() * modes.len(),
            e.laws.join(", "),
            modes.join(", "),
            e.max_strain.unwrap_or(0.30)
        ));
        let or_default = |v: Option<f64>, default: &str| {
            v.map_or(format!("{default} (default)"), |v| v.to_string())
        };
        out.push(format!(
            "series: eta = {} Pa s, stress = {}, record_every = {}",
            or_default(e.eta, "1"),
            or_default(e.stress, "1e-4 eta"),
            or_default(e.record_every, "0.01"),
        ));
        for (name, a) in e.laws.iter().zip(self.series_law_args(d)) {
            out.push(resolved_line("law", name, &a));
        }
        let mut effects = vec!["platens (rigid, frictionless)", "new contacts on touch"];
        if e.laws.iter().any(|l| l == "corrected" || l == "relaxed") {
            effects.push("contact density psi every step (eq. 9)");
        }
        if e.laws.iter().any(|l| l == "relaxed") {
            effects.push("relaxed calibration of the interior");
        }
        out.push(format!("effects: {}", effects.join(", ")));
    }

    /// [`Self::describe`]'s lines of a single run.
    fn describe_single(&self, out: &mut Vec<String>) {
        let d = self.dimension as usize;
        let law = self.law.as_ref().map_or("", |l| l.kind.as_str());
        out.push(format!("computes: one run, law {law}"));
        let built = match d {
            2 => self.build_law::<D2>().map(|(l, a)| (l.needs(), a)),
            _ => self.build_law::<D3>().map(|(l, a)| (l.needs(), a)),
        };
        let needs = built
            .as_ref()
            .map(|b| b.0)
            .unwrap_or(crate::contact::Needs::NONE);
        if let Ok((_, a)) = &built {
            out.push(resolved_line("law", law, a));
        }
        for k in 0..self.loading.len() {
            let a = match d {
                2 => self.build_loading::<D2>(k).map(|r| r.1),
                _ => self.build_loading::<D3>(k).map(|r| r.1),
            };
            if let Ok(a) = a {
                out.push(resolved_line("loading", &self.loading[k].kind, &a));
            }
        }
        let mut effects: Vec<String> = self.loading.iter().map(|l| l.kind.clone()).collect();
        if self.rule.form_on_touch.unwrap_or(true) {
            effects.push("new contacts on touch (neighbour search)".into());
        }
        if self.rule.break_ratio.is_some() {
            effects.push("breaking contacts".into());
        }
        if needs.psi_order.is_some() {
            effects.push("contact density psi every step (eq. 9)".into());
        }
        if let Some(c) = &self.control {
            effects.push(format!("macroscopic control of the cell: {}", c.kind));
        }
        if let Some(c) = &self.calibration {
            effects.push(format!(
                "relaxed calibration of the cell every {} steps{}",
                c.every,
                if c.tangential.is_some() {
                    " (with the tangential ratio)"
                } else {
                    ""
                }
            ));
        }
        if self.output.vtu.is_some() {
            effects.push("VTU snapshots (and their .pvd index)".into());
        }
        out.push(format!("effects: {}", effects.join(", ")));
        let st = self.stop.as_ref();
        out.push(format!(
            "stops at: {}",
            [
                st.and_then(|s| s.strain).map(|v| format!("strain {v}")),
                st.and_then(|s| s.time).map(|v| format!("time {v} s")),
                st.and_then(|s| s.steps).map(|v| format!("{v} steps")),
            ]
            .into_iter()
            .flatten()
            .collect::<Vec<_>>()
            .join(" or ")
        ));
    }

    /// Runs the scene and writes its outputs; `base` is the scene file's folder (a file
    /// specimen's path is relative to it), `progress` is called as the runs go.
    ///
    /// Errors: those of the specimen, the simulation and writing the outputs.
    pub fn run(
        &self,
        base: &std::path::Path,
        progress: impl FnMut(Progress),
    ) -> Result<SceneOutcome> {
        self.run_controlled(base, progress, None)
    }

    /// [`Self::run`], stopping early when `interrupt` becomes true: a single run then
    /// writes its checkpoint (if the scene names one) and its outputs so far, and reports
    /// `interrupted`.
    ///
    /// Errors: as [`Self::run`].
    pub fn run_controlled(
        &self,
        base: &std::path::Path,
        mut progress: impl FnMut(Progress),
        interrupt: Option<&std::sync::atomic::AtomicBool>,
    ) -> Result<SceneOutcome> {
        let outcome = if self.dimension == 2 {
            self.run_in::<D2>(base, &mut progress, interrupt, None)?
        } else {
            self.run_in::<D3>(base, &mut progress, interrupt, None)?
        };
        self.write_outputs(&outcome)?;
        Ok(outcome)
    }

    /// Continues a single run from the checkpoint its scene wrote
    /// (`output.checkpoint`): the scene is the one saved in the file, the run goes on
    /// bit-identically, and the CSV holds the rows before the checkpoint and after it.
    ///
    /// Errors: [`Error::Checkpoint`] for a file that is not a scene run's checkpoint, or
    /// that is truncated, corrupted or newer; those of [`Self::run`].
    pub fn resume(
        path: impl AsRef<std::path::Path>,
        mut progress: impl FnMut(Progress),
        interrupt: Option<&std::sync::atomic::AtomicBool>,
    ) -> Result<(SceneFile, SceneOutcome)> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(crate::error::io_at(path))?;
        let (format, payload) = crate::checkpoint::unframe(&bytes)?;
        let mut r = crate::checkpoint::StateReader::new(payload);
        let tag = r.str()?;
        if tag != SCENE_RUN_TAG {
            return Err(Error::Checkpoint {
                what: "not a scene run's checkpoint (a simulation's: restore it with Simulation::restore)".into(),
            });
        }
        let text = r.str()?;
        let base = std::path::PathBuf::from(r.str()?);
        let nrows = r.u64()? as usize;
        let mut rows = Vec::with_capacity(nrows.min(1 << 20));
        for _ in 0..nrows {
            rows.push(r.str()?);
        }
        let sim = r.bytes()?.to_vec();
        let mut snapshots = vec![];
        if format >= 2 {
            let n = r.u64()? as usize;
            for _ in 0..n.min(1 << 20) {
                snapshots.push((r.f64()?, r.str()?));
            }
        }
        r.finish()?;
        let scene = SceneFile::parse(&text)?;
        let resume = Some((rows, sim, snapshots));
        let outcome = if scene.dimension == 2 {
            scene.run_in::<D2>(&base, &mut progress, interrupt, resume)?
        } else {
            scene.run_in::<D3>(&base, &mut progress, interrupt, resume)?
        };
        scene.write_outputs(&outcome)?;
        Ok((scene, outcome))
    }

    fn write_outputs(&self, outcome: &SceneOutcome) -> Result<()> {
        if let Some(path) = &self.output.csv {
            let text = format!(
                "# viscodem {}, scene fnv1a {:016x}\n{}",
                env!("CARGO_PKG_VERSION"),
                self.hash(),
                outcome.csv.to_csv()
            );
            let path = std::path::Path::new(path);
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir).map_err(crate::error::io_at(dir))?;
            }
            std::fs::write(path, text).map_err(crate::error::io_at(path))?;
        }
        Ok(())
    }

    /// The specimen the scene declares (`[specimen]`), in dimension `S`: generated, or
    /// read from its file relative to `base` (the scene's folder). The Python bindings'
    /// `specimen()` calls this with the same keys.
    ///
    /// Errors: those of the generator or importer; [`Error::UnsupportedEffect`] when `S` is
    /// not the scene's dimension.
    pub fn specimen<S: Space>(&self, base: &std::path::Path) -> Result<Specimen<S>> {
        match self.specimen_source()?.0 {
            SpecimenSource::Paper => downcast_specimen::<S>(crate::scene::paper_specimen()?),
            SpecimenSource::Packing(p) => {
                if S::DIM == 2 {
                    downcast_specimen::<S>(crate::scene::disordered_packing(&p)?)
                } else {
                    downcast_specimen::<S>(crate::scene::sphere_packing(&p)?)
                }
            }
            SpecimenSource::File {
                path,
                format,
                density,
            } => {
                let path = base.join(path);
                let imported = if format == "csv" {
                    let density = density.unwrap_or(crate::snow::ICE_DENSITY);
                    let options = crate::import::CsvOptions { density };
                    crate::import::read_csv_file::<S>(&path, options)?
                } else {
                    let mass = crate::import::LammpsMass::FromDensity;
                    crate::import::read_lammps_data_file::<S>(&path, mass)?
                };
                imported.specimen()
            }
        }
    }

    /// The packing of a periodic cell's `[specimen]` (a `"packing"`: validated).
    fn packing_params(&self) -> Result<PackingParams> {
        match self.specimen_source()?.0 {
            SpecimenSource::Packing(p) => Ok(p),
            _ => Err(self.at("specimen", 0).err(
                "generator",
                "inconsistent: a periodic cell is generated as a periodic packing",
            )),
        }
    }

    fn run_in<S: Space>(
        &self,
        base: &std::path::Path,
        progress: &mut impl FnMut(Progress),
        interrupt: Option<&std::sync::atomic::AtomicBool>,
        resume: Option<Resume>,
    ) -> Result<SceneOutcome> {
        match &self.experiment {
            Some(e) => {
                let spec = self.specimen::<S>(base)?;
                let integrator = self.series_integrator(S::DIM)?.0;
                let modes = e
                    .modes
                    .clone()
                    .unwrap_or_else(|| vec!["tension".into(), "compression".into()]);
                let total = e.laws.len() * modes.len();
                let mut runs: Vec<UniaxialRun> = vec![];
                let mut steps = 0;
                for law in self.series_laws(S::DIM)? {
                    for mode in &modes {
                        let paper = UniaxialCase::paper(law, mode == "tension");
                        let eta = e.eta.unwrap_or(paper.eta);
                        let case = UniaxialCase {
                            integrator,
                            eta,
                            stress: e.stress.unwrap_or(paper.stress * eta),
                            max_strain: e.max_strain.unwrap_or(paper.max_strain),
                            record_every: e.record_every.unwrap_or(paper.record_every),
                            ..paper
                        };
                        let k = runs.len();
                        let run = run_uniaxial(&spec, &case, |sim, p| {
                            progress(Progress {
                                run: (k, total),
                                done: p.strain.abs() / case.max_strain,
                                steps: sim.counters().steps,
                            })
                        })?;
                        steps += run.steps;
                        runs.push(run);
                    }
                }
                if let Some(svg) = &self.output.svg {
                    let reference = if S::DIM == 2 {
                        ("16/15 (affine)", 16.0 / 15.0)
                    } else {
                        ("eta (eq. 8, affine)", 1.0)
                    };
                    let eta = e.eta.unwrap_or(1.0);
                    crate::experiment::uniaxial_svg(
                        &runs,
                        eta,
                        format!(
                            "Uniaxial test at constant stress, {} particles",
                            spec.particles.len()
                        ),
                        reference,
                        svg,
                    )?;
                }
                Ok(SceneOutcome {
                    csv: crate::experiment::uniaxial_csv(&runs, (S::DIM == 3).then_some("3")),
                    steps,
                    runs: total,
                    interrupted: false,
                })
            }
            None => self.single_run::<S>(base, progress, interrupt, resume),
        }
    }

    /// The simulation of a single run, as the scene declares it (specimen, domain, rule,
    /// law, integrator, loadings, a cell's control and calibration), in dimension `S`,
    /// before its first step: what `run` steps, for a caller that steps it itself (the
    /// Python bindings' `Simulation.from_scene`). `base` is the scene's folder.
    ///
    /// Errors: [`Error::MissingLaw`] for a series (it builds one simulation per run),
    /// and those of the specimen, the registry's constructors and the builder.
    pub fn simulation<S: Space>(
        &self,
        base: &std::path::Path,
    ) -> Result<Simulation<crate::Particles<S>, S>> {
        let law = self.build_law::<S>()?.0;
        let d = ContactRule::default();
        let rule = ContactRule {
            form_on_touch: self.rule.form_on_touch.unwrap_or(d.form_on_touch),
            break_ratio: self.rule.break_ratio,
            skin: self.rule.skin.unwrap_or(d.skin),
        };
        let integrator = self.build_integrator::<S>()?.0;
        if let Some(control) = &self.control {
            // A periodic cell: a periodic packing under its macroscopic control.
            let asm = periodic_assembly::<S>(&self.packing_params()?)?;
            let mut b = Simulation::periodic(asm)
                .control(macro_control::<S>(control))
                .rule(rule)
                .law_boxed(law)
                .integrator_boxed(integrator);
            if let Some(cal) = &self.calibration {
                b = b.calibration_boxed(cell_calibration::<S>(self.law_eta(), cal)?);
            }
            return b.build();
        }
        let spec = self.specimen::<S>(base)?;
        // A periodic cell returned above: this is a bounded or laterally periodic domain.
        let domain = self.domain_kind()?.0.domain::<S>()?.unwrap_or_default();
        let mut b = Simulation::builder(spec.particles.clone())
            .domain(domain)
            .contacts(spec.bonds.clone())
            .rule(rule)
            .law_boxed(law)
            .integrator_boxed(integrator);
        for k in 0..self.loading.len() {
            b = b.loading_boxed(self.build_loading::<S>(k)?.0);
        }
        b.build()
    }

    fn single_run<S: Space>(
        &self,
        base: &std::path::Path,
        progress: &mut impl FnMut(Progress),
        interrupt: Option<&std::sync::atomic::AtomicBool>,
        resume: Option<Resume>,
    ) -> Result<SceneOutcome> {
        let mut sim = self.simulation::<S>(base)?;
        let stop = self.stop.clone().ok_or(Error::Empty {
            what: "stop condition",
        })?;
        let every = self.output.every.unwrap_or(1);
        let header = [
            "step",
            "time",
            "strain",
            "height",
            "axial_stress",
            "eta_meas",
            "eta_affine",
            "lateral_ratio",
            "coordination",
        ];
        // The rows as written (joined by commas), so that a checkpoint carries them.
        let mut rows: Vec<String> = vec![];
        let mut vtu = self.output.vtu.as_deref().map(|stem| {
            let p = std::path::Path::new(stem);
            let dir = p.parent().map(|d| d.to_path_buf()).unwrap_or_default();
            let name = p
                .file_name()
                .map_or("run".into(), |n| n.to_string_lossy().into_owned());
            crate::output::PvdSeries::new(dir, &name)
        });
        let vtu_every = self.output.vtu_every.unwrap_or(every);
        if let Some((saved, bytes, snapshots)) = resume {
            sim.restore_bytes(&bytes)?;
            rows = saved;
            if let Some(series) = vtu.as_mut() {
                series.resume_from(snapshots);
            }
        } else if let Some(series) = vtu.as_mut() {
            // The starting state is the series' first snapshot.
            let z = sim.contacts().coordination(sim.particles().len());
            series.write(sim.time(), sim.particles(), &z)?;
        }
        let table = |rows: &[String]| {
            let mut csv = CsvTable::new(&header);
            for r in rows {
                csv.row(r.split(','));
            }
            csv
        };
        let ckpt_every = self.output.checkpoint_every;
        let mut interrupted = false;
        let finished = |steps: u64, strain: f64, time: f64| {
            [
                stop.strain.map(|s| strain / s),
                stop.time.map(|t| time / t),
                stop.steps.map(|n| steps as f64 / n as f64),
            ]
            .into_iter()
            .flatten()
            .fold(0.0, f64::max)
        };
        loop {
            if finished(sim.counters().steps, sim.strain().abs(), sim.time()) >= 1.0 - 1e-12 {
                break;
            }
            sim.step()?;
            let steps = sim.counters().steps;
            let done = finished(steps, sim.strain().abs(), sim.time());
            let last = done >= 1.0 - 1e-12;
            if let (Some(series), true) = (vtu.as_mut(), steps.is_multiple_of(vtu_every) || last) {
                let z = sim.contacts().coordination(sim.particles().len());
                series.write(sim.time(), sim.particles(), &z)?;
            }
            if steps.is_multiple_of(every) || last {
                let o = sim.observe()?;
                // In a periodic cell the step's own record (its macroscopic closure, at
                // the configuration it started from: what PeriodicStep reports) rather
                // than the stress recomputed at the advanced configuration.
                let (stress, eta, lateral) = match sim.last_cell_step() {
                    Some(r) => {
                        let (s, l) = (r.stress.as_ref(), r.rate.as_ref());
                        (s[S::AXIS], s[S::AXIS] / l[S::AXIS], -l[0] / l[S::AXIS])
                    }
                    None => (o.axial_stress, o.eta_meas, o.lateral_ratio),
                };
                rows.push(
                    [
                        steps.to_string(),
                        format!("{:.9e}", o.time),
                        format!("{:.9e}", o.strain),
                        format!("{:.9e}", o.height),
                        format!("{:.9e}", stress),
                        format!("{:.9e}", eta),
                        format!("{:.9e}", o.eta_affine),
                        format!("{:.6}", lateral),
                        format!("{:.6}", o.coordination),
                    ]
                    .join(","),
                );
            }
            progress(Progress {
                run: (0, 1),
                done: done.min(1.0),
                steps,
            });
            let stop_now = interrupt.is_some_and(|f| f.load(std::sync::atomic::Ordering::SeqCst));
            let due = ckpt_every.is_some_and(|n| steps.is_multiple_of(n));
            if let (Some(path), true) = (&self.output.checkpoint, due || stop_now) {
                let mut w = crate::checkpoint::StateWriter::default();
                w.str(SCENE_RUN_TAG);
                w.str(&self.text);
                w.str(&base.to_string_lossy());
                w.u64(rows.len() as u64);
                for r in &rows {
                    w.str(r);
                }
                w.bytes(&sim.checkpoint_bytes()?);
                // Format version 2 on: the VTU series so far.
                let entries = vtu.as_ref().map_or(&[][..], |v| v.entries());
                w.u64(entries.len() as u64);
                for (t, name) in entries {
                    w.f64(*t);
                    w.str(name);
                }
                crate::checkpoint::write_atomic(
                    std::path::Path::new(path),
                    &crate::checkpoint::frame(&w.into_bytes()),
                )?;
            }
            if last {
                break;
            }
            if stop_now {
                interrupted = true;
                break;
            }
        }
        if let Some(svg) = &self.output.svg {
            self.single_run_svg(&rows, svg)?;
        }
        Ok(SceneOutcome {
            csv: table(&rows),
            steps: sim.counters().steps,
            runs: 1,
            interrupted,
        })
    }
}

impl SceneFile {
    /// The SVG of a single run: the measured and affine responses over the law's `eta`
    /// against the strain, from the CSV rows.
    fn single_run_svg(&self, rows: &[String], path: &str) -> Result<()> {
        use crate::output::{Series, SvgPlot};
        let eta = self.law_eta();
        let column = |k: usize| -> Vec<(f64, f64)> {
            rows.iter()
                .filter_map(|r| {
                    let f: Vec<f64> = r.split(',').filter_map(|v| v.parse().ok()).collect();
                    (f.len() > k && f[k].is_finite()).then(|| (f[2], f[k] / eta))
                })
                .collect()
        };
        let plot = SvgPlot {
            title: format!(
                "One run, law {}",
                self.law.as_ref().map_or("", |l| l.kind.as_str())
            ),
            x_label: "strain".into(),
            y_label: "response / eta".into(),
            series: vec![
                Series {
                    label: "eta_meas / eta (measured)".into(),
                    color: "#1f77b4".into(),
                    dashed: false,
                    points: column(5),
                },
                Series {
                    label: "eta_affine / eta (eq. 4)".into(),
                    color: "#d62728".into(),
                    dashed: true,
                    points: column(6),
                },
            ],
            ..SvgPlot::default()
        };
        plot.write(path)
    }
}

/// A periodic packing of the scene's dimension (disks or spheres).
fn periodic_assembly<S: Space>(p: &PackingParams) -> Result<crate::periodic::PeriodicAssembly<S>> {
    let boxed: Box<dyn std::any::Any> = if S::DIM == 2 {
        Box::new(crate::scene::periodic_packing(p)?)
    } else {
        Box::new(crate::scene::periodic_sphere_packing(p)?)
    };
    boxed
        .downcast::<crate::periodic::PeriodicAssembly<S>>()
        .map(|b| *b)
        .map_err(|_| Error::UnsupportedEffect {
            effect: "a periodic packing",
            engine: "the scene's dimension",
            hint: "dimension = 2 or 3",
        })
}

/// A validated `[control]` as the cell's macroscopic control.
fn macro_control<S: Space>(c: &ControlSpec) -> crate::periodic::MacroControl<S> {
    use crate::periodic::MacroControl;
    let stress = c.stress.unwrap_or(0.0);
    match c.kind.as_str() {
        "uniaxial-stress" => MacroControl::uniaxial_stress(stress),
        "oedometric" => MacroControl::oedometric(stress),
        "stress-free" => MacroControl::stress_free(),
        _ => {
            let mut e = S::voigt_splat(0.0);
            for (v, r) in e.as_mut().iter_mut().zip(c.rates.iter().flatten()) {
                *v = *r;
            }
            MacroControl::strain_rate(e)
        }
    }
}

/// A validated `[calibration]` of the scene's dimension, to the uniaxial response of
/// `eta`.
fn cell_calibration<S: Space>(
    eta: f64,
    c: &CalibrationSpec,
) -> Result<Box<dyn crate::periodic::CellCalibration<S>>> {
    use crate::periodic::{Calibrator, CellCalibration, SphereCalibrator};
    let boxed: Box<dyn std::any::Any> = if S::DIM == 2 {
        let mut k = Calibrator::new(eta, c.every)?;
        if let Some(beta0) = c.tangential {
            k = k.with_tangential(beta0)?;
        }
        Box::new(Box::new(k) as Box<dyn CellCalibration<D2>>)
    } else {
        Box::new(Box::new(SphereCalibrator::new(eta, c.every)?) as Box<dyn CellCalibration<D3>>)
    };
    boxed
        .downcast::<Box<dyn CellCalibration<S>>>()
        .map(|b| *b)
        .map_err(|_| Error::UnsupportedEffect {
            effect: "a cell calibration",
            engine: "the scene's dimension",
            hint: "dimension = 2 or 3",
        })
}

/// A specimen of a known dimension as the generic `Specimen<S>` (the generators are
/// per dimension; the scene's `dimension` chose which).
fn downcast_specimen<S: Space>(spec: impl std::any::Any) -> Result<Specimen<S>> {
    let boxed: Box<dyn std::any::Any> = Box::new(spec);
    boxed
        .downcast::<Specimen<S>>()
        .map(|b| *b)
        .map_err(|_| Error::UnsupportedEffect {
            effect: "this specimen generator",
            engine: "the scene's dimension",
            hint: "use dimension = 2 for the paper specimen",
        })
}

/// `what: kind (key = value, key = value (default), ...)`: what the registry read.
fn resolved_line(what: &str, kind: &str, a: &Args) -> String {
    let parts: Vec<String> = a
        .resolved()
        .iter()
        .map(|(k, v, filled)| {
            if *filled {
                format!("{k} = {v} (default)")
            } else {
                format!("{k} = {v}")
            }
        })
        .collect();
    if parts.is_empty() {
        format!("{what}: {kind}")
    } else {
        format!("{what}: {kind} ({})", parts.join(", "))
    }
}

/// The step control an integrator's resolved keys declare, in words.
fn step_control(a: &Args) -> String {
    let mut out = vec![];
    for (k, v, _) in a.resolved() {
        match k.as_str() {
            "fraction" => out.push(format!("adaptive time step at {v} of the stability bound")),
            "time_step" => out.push(format!("time step {v} s")),
            "strain_step" => out.push(format!("platen strain {v} per step")),
            _ => {}
        }
    }
    out.join(", ")
}
