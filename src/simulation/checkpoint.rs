//! Restart files of a [`Simulation`]: the pipeline's state written and read back
//! ([`Simulation::checkpoint`], [`Simulation::restore`]; the file's framing is
//! `crate::checkpoint`). Each integrator, law and cell calibration saves its own state;
//! a restore reads and validates everything before it changes anything.

use super::*;

impl<S: Space, T: ParticleStorage<S>> Simulation<T, S> {
    /// What the builder fixed, hashed: dimension, radii, masses, groups, the rule, the
    /// law's, the integrator's and the loadings' names, the domain. A checkpoint restores
    /// only into a simulation with the same fingerprint.
    pub(super) fn fingerprint(&self) -> u64 {
        use crate::checkpoint::StateWriter;
        let mut w = StateWriter::default();
        let p = &self.particles;
        w.u64(S::DIM as u64);
        w.f64s(p.radii());
        w.f64s(p.masses());
        w.u64s(
            &p.groups()
                .iter()
                .map(|g| g.index() as u64)
                .collect::<Vec<_>>(),
        );
        w.str(&format!("{:?}", self.rule));
        w.str(self.law.name());
        w.str(self.integrator.name());
        for l in &self.loadings {
            w.str(l.name());
        }
        w.str(&format!("{:?}", self.domain));
        w.bool(self.rot.is_some());
        // A cell's control and calibration interval (nothing for other domains, so the
        // fingerprints of bounded scenes are those of format version 1).
        if let Some(c) = &self.cell {
            w.str(&format!("{:?}", c.control));
            w.u64(c.calibration.as_ref().map_or(0, |k| k.every() as u64));
        }
        crate::checkpoint::fnv1a(&w.into_bytes())
    }

    /// The complete state of the run as checkpoint bytes ([`crate::checkpoint`]: what is
    /// saved, the file's layout).
    ///
    /// Errors: [`Error::UnsupportedEffect`] for a law or a cell calibration that keeps
    /// state it cannot save ([`ContactLaw::checkpointable`],
    /// [`CellCalibration::checkpointable`]: a user's own that does not declare it).
    pub fn checkpoint_bytes(&mut self) -> Result<Vec<u8>> {
        use crate::checkpoint::StateWriter;
        if !self.law.checkpointable() {
            return Err(Error::UnsupportedEffect {
                effect: "a checkpoint of a law with state it cannot save",
                engine: self.law.name(),
                hint: "implement ContactLaw::checkpointable, save_state and restore_state",
            });
        }
        if let Some(cal) = self.cell.as_ref().and_then(|c| c.calibration.as_ref()) {
            if !cal.checkpointable() {
                return Err(Error::UnsupportedEffect {
                    effect: "a checkpoint of a cell calibration with state it cannot save",
                    engine: "a periodic cell",
                    hint: "implement CellCalibration::checkpointable, save_state and restore_state",
                });
            }
        }
        let mut w = StateWriter::default();
        w.u64(self.fingerprint());
        w.vectors(self.particles.positions());
        w.vectors(self.particles.velocities());
        w.f64(self.time);
        w.f64(self.h0);
        let l = &self.last;
        w.f64s(&[l.dt, l.stable_dt, l.regularisation_power]);
        w.f64s(&l.reaction);
        w.f64s(&l.reaction_x);
        w.f64s(&l.reaction_y);
        w.bool(l.displacement_limited);
        let c = &self.counters;
        w.u64s(&c.to_array());
        w.bool(self.law_topology.is_some());
        if let Some((v, n)) = self.law_topology {
            w.u64s(&[v, n as u64]);
        }
        w.bool(self.power_of_last_step);
        w.bool(self.step_power.is_some());
        if let Some((a, b, d)) = self.step_power {
            w.f64s(&[a, b, d]);
        }
        w.bool(self.rot.is_some());
        if let Some(r) = &self.rot {
            w.vectors(&r.omega);
            w.vectors(&r.angle);
            w.f64(r.beta);
        }
        let k = &self.contacts;
        w.u64s(&k.i.iter().map(|&v| v as u64).collect::<Vec<_>>());
        w.u64s(&k.j.iter().map(|&v| v as u64).collect::<Vec<_>>());
        w.f64s(&k.touch);
        w.vectors(&k.normal);
        w.f64s(&k.length);
        w.f64s(&k.eta_hat);
        w.u64(k.version);
        w.u64s(
            &k.image
                .iter()
                .flat_map(|im| {
                    im.as_ref()
                        .iter()
                        .map(|&v| v as i64 as u64)
                        .collect::<Vec<_>>()
                })
                .collect::<Vec<_>>(),
        );
        w.bool(self.search.is_some());
        if let Some(s) = &self.search {
            s.save_state(&mut w);
        }
        // Format version 2: the last load evaluation (external forces and group motions,
        // which the observation's power balance reads), the periodic cell's state, the
        // integrator's, the law's (version 1 had the integrator's alone).
        w.vectors(&self.f_ext);
        for m in &self.motions {
            let (tag, v): (u64, Vec<f64>) = match m {
                GroupMotion::Free => (0, vec![]),
                GroupMotion::RigidAxial => (1, vec![]),
                GroupMotion::PrescribedAxial(vy) => (2, vec![*vy]),
                GroupMotion::Prescribed(u) => (3, (0..S::DIM).map(|k| u.get(k)).collect()),
            };
            w.u64(tag);
            w.f64s(&v);
        }
        w.bool(self.cell.is_some());
        if let Some(c) = &self.cell {
            c.save_state(&mut w);
        }
        self.integrator.save_state(&mut w);
        self.law.save_state(&mut w);
        Ok(crate::checkpoint::frame(&w.into_bytes()))
    }

    /// Writes [`Self::checkpoint_bytes`] to `path` atomically (a temporary file in the
    /// same folder, flushed to disk, renamed over `path`: a crash while writing keeps the
    /// previous checkpoint whole).
    ///
    /// Errors: those of [`Self::checkpoint_bytes`], [`Error::Io`].
    pub fn checkpoint(&mut self, path: impl AsRef<std::path::Path>) -> Result<()> {
        let bytes = self.checkpoint_bytes()?;
        crate::checkpoint::write_atomic(path.as_ref(), &bytes)
    }

    /// Continues the run a checkpoint saved, in this simulation, which must be built as
    /// the checkpointed one was (same particles' radii, masses and groups, rule, law,
    /// integrator, loadings and domain): the steps that follow are bit-identical to those
    /// of the uninterrupted run. On an error the simulation is unchanged.
    ///
    /// Errors: [`Error::Checkpoint`] for a file that is truncated, corrupted, not a
    /// checkpoint, of a newer format, or of a simulation built otherwise.
    pub fn restore_bytes(&mut self, bytes: &[u8]) -> Result<()>
    where
        T: Clone,
    {
        use crate::checkpoint::StateReader;
        let (format, payload) = crate::checkpoint::unframe(bytes)?;
        let mut r = StateReader::new(payload);
        let bad = |what: String| Error::Checkpoint { what };
        if r.u64()? != self.fingerprint() {
            return Err(bad(
                "it was taken from a simulation built otherwise (particles, rule, law, integrator, loadings or domain differ)".into(),
            ));
        }
        let n = self.particles.len();
        let Kinematics {
            x,
            v,
            time,
            h0,
            last,
        } = read_kinematics::<S>(&mut r, n)?;
        let cs: [u64; 14] = r
            .u64s()?
            .try_into()
            .map_err(|c: Vec<u64>| bad(format!("{} counters, 14 expected", c.len())))?;
        let counters = Counters::from_array(cs);
        let law_topology = if r.bool()? {
            let t = r.u64s()?;
            if t.len() != 2 {
                return Err(bad("the law's topology key".into()));
            }
            Some((t[0], t[1] as usize))
        } else {
            None
        };
        let power_of_last_step = r.bool()?;
        let step_power = if r.bool()? {
            let p = r.f64s()?;
            if p.len() != 3 {
                return Err(bad("the last step's power".into()));
            }
            Some((p[0], p[1], p[2]))
        } else {
            None
        };
        let rot = if r.bool()? {
            let omega: Vec<S::Spin> = r.vectors("angular velocities", n)?;
            let angle: Vec<S::Spin> = r.vectors("orientations", n)?;
            if omega.iter().chain(&angle).any(|w| !w.is_finite()) {
                return Err(bad("a spin or orientation is not finite".into()));
            }
            Some((omega, angle, r.f64()?))
        } else {
            None
        };
        if rot.is_some() != self.rot.is_some() {
            return Err(bad(
                "spins saved where the scene has none, or the reverse".into()
            ));
        }
        let periodic = self.contacts.periodic != crate::contact::Periodicity::None;
        let saved = read_contacts::<S>(&mut r, n, periodic)?;
        let search = if r.bool()? {
            let mut s = self
                .search
                .clone()
                .ok_or_else(|| bad("a neighbour search saved where the scene has none".into()))?;
            s.restore_state(&mut r, n)?;
            Some(s)
        } else {
            None
        };
        if search.is_some() != self.search.is_some() {
            return Err(bad(
                "the scene has a neighbour search the checkpoint lacks".into()
            ));
        }
        // The last load evaluation (format version 2 on; a version-1 file restores none:
        // the first observation before a step then lacks the last step's load power).
        let (f_ext, motions) = if format >= 2 {
            (
                r.vectors("external forces", self.f_ext.len())?,
                read_motions::<S>(&mut r)?,
            )
        } else {
            (
                vec![S::Vector::ZERO; self.f_ext.len()],
                [GroupMotion::Free; 3],
            )
        };
        // A periodic cell's state (format version 2 on; version 1 held none).
        let cell = if format >= 2 && r.bool()? {
            let c = self
                .cell
                .as_mut()
                .ok_or_else(|| bad("a periodic cell saved where the scene has none".into()))?;
            Some(c.read_state(&mut r, n)?)
        } else {
            None
        };
        if cell.is_some() != self.cell.is_some() {
            return Err(bad(
                "the scene is a periodic cell and the checkpoint holds none".into(),
            ));
        }
        // The cell's calibration (in `read_state` above), the integrator and the law put
        // back their own state in place, each reading all of it before it changes
        // anything; the integrator's is applied at the next step.
        self.integrator.restore_state(&mut r)?;
        if format >= 2 {
            self.law.restore_state(&mut r)?;
        }
        r.finish()?;
        // Everything read: commit.
        {
            let p = self.particles.split_mut();
            p.x.copy_from_slice(&x);
            p.v.copy_from_slice(&v);
        }
        self.time = time;
        self.h0 = h0;
        self.last = last;
        self.counters = counters;
        self.law_topology = law_topology;
        self.power_of_last_step = power_of_last_step;
        self.step_power = step_power;
        if let (Some(dst), Some((omega, angle, beta))) = (self.rot.as_mut(), rot) {
            dst.omega = omega;
            dst.angle = angle;
            dst.beta = beta;
        }
        let periodic = self.contacts.periodic;
        self.contacts = ContactList { periodic, ..saved };
        self.search = search;
        self.f_ext = f_ext;
        self.motions = motions;
        if let (Some(dst), Some(src)) = (self.cell.as_mut(), cell) {
            dst.commit(src);
        }
        self.last_observation = None;
        Ok(())
    }

    /// [`Self::restore_bytes`] of a checkpoint file.
    ///
    /// Errors: [`Error::Io`], and those of [`Self::restore_bytes`].
    pub fn restore(&mut self, path: impl AsRef<std::path::Path>) -> Result<()>
    where
        T: Clone,
    {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(crate::error::io_at(path))?;
        self.restore_bytes(&bytes)
    }
}

/// Reads a contact list of `n` particles (image shifts when `periodic`).
fn read_contacts<S: Space>(
    r: &mut crate::checkpoint::StateReader<'_>,
    n: usize,
    periodic: bool,
) -> Result<ContactList<S>> {
    let bad = |what: String| Error::Checkpoint { what };
    let idx = |w: Vec<u64>| -> Result<Vec<u32>> {
        w.into_iter()
            .map(|i| {
                u32::try_from(i)
                    .ok()
                    .filter(|&i| (i as usize) < n)
                    .ok_or_else(|| bad(format!("contact names particle {i} of {n}")))
            })
            .collect()
    };
    let (ci, cj) = (idx(r.u64s()?)?, idx(r.u64s()?)?);
    let m = ci.len();
    let touch = r.f64s()?;
    let normal: Vec<S::Vector> = r.vectors("contact normals", m)?;
    let length = r.f64s()?;
    let eta_hat = r.f64s()?;
    let version = r.u64()?;
    let img = r.u64s()?;
    let di = <S::Image as Default>::default().as_ref().len();
    if cj.len() != m
        || touch.len() != m
        || length.len() != m
        || eta_hat.len() != m
        || img.len() != if periodic { m * di } else { 0 }
    {
        return Err(bad("the contact list's arrays differ in length".into()));
    }
    let image: Vec<S::Image> = img
        .chunks(di.max(1))
        .map(|c| {
            let mut k = S::Image::default();
            for (a, &q) in k.as_mut().iter_mut().zip(c) {
                *a = q as i64 as i32;
            }
            k
        })
        .collect();
    // Read and checked, not yet applied: the periodicity is the scene's, set when the
    // restore commits.
    Ok(ContactList {
        i: ci,
        j: cj,
        touch,
        normal,
        length,
        eta_hat,
        version,
        image,
        periodic: Default::default(),
    })
}

/// Reads the three groups' motions of the last load evaluation.
fn read_motions<S: Space>(r: &mut crate::checkpoint::StateReader<'_>) -> Result<GroupMotions<S>> {
    let mut motions = [GroupMotion::Free; 3];
    for m in motions.iter_mut() {
        let tag = r.u64()?;
        let v = r.f64s()?;
        *m = match (tag, v.len()) {
            (0, 0) => GroupMotion::Free,
            (1, 0) => GroupMotion::RigidAxial,
            (2, 1) => GroupMotion::PrescribedAxial(v[0]),
            (3, d) if d == S::DIM => {
                let mut u = S::Vector::ZERO;
                for (k, &q) in v.iter().enumerate() {
                    u.set(k, q);
                }
                GroupMotion::Prescribed(u)
            }
            _ => {
                return Err(Error::Checkpoint {
                    what: format!("a group motion of kind {tag}"),
                })
            }
        };
    }
    Ok(motions)
}

/// The kinematic state of a checkpoint and its last step's record.
struct Kinematics<S: Space> {
    x: Vec<S::Vector>,
    v: Vec<S::Vector>,
    time: f64,
    h0: f64,
    last: StepInfo,
}

/// Reads positions, velocities, time, initial height and the last step's record of `n`
/// particles, validated as the builder validates a new simulation: a file whose checksum
/// holds but whose state does not is refused, never restored.
fn read_kinematics<S: Space>(
    r: &mut crate::checkpoint::StateReader<'_>,
    n: usize,
) -> Result<Kinematics<S>> {
    let bad = |what: String| Error::Checkpoint { what };
    let x: Vec<S::Vector> = r.vectors("positions", n)?;
    let v: Vec<S::Vector> = r.vectors("velocities", n)?;
    let time = r.f64()?;
    let h0 = r.f64()?;
    let l3 = r.f64s()?;
    let (ra, rx, ry) = (r.f64s()?, r.f64s()?, r.f64s()?);
    let limited = r.bool()?;
    if let Some(i) = x.iter().position(|p| !p.is_finite()) {
        return Err(bad(format!("particle {i}'s position is not finite")));
    }
    if let Some(i) = v.iter().position(|p| !p.is_finite()) {
        return Err(bad(format!("particle {i}'s velocity is not finite")));
    }
    if !(time.is_finite() && time >= 0.0) {
        return Err(bad(format!(
            "the time {time} is not finite and non-negative"
        )));
    }
    if !(h0.is_finite() && h0 > 0.0) {
        return Err(bad(format!(
            "the initial height {h0} is not finite and positive"
        )));
    }
    let arr3 = |a: &[f64]| -> Result<[f64; 3]> {
        a.try_into()
            .map_err(|_| bad("a reaction of other than 3 groups".into()))
    };
    if l3.len() != 3 {
        return Err(bad("the last step's record".into()));
    }
    let last = StepInfo {
        dt: l3[0],
        stable_dt: l3[1],
        regularisation_power: l3[2],
        reaction: arr3(&ra)?,
        reaction_x: arr3(&rx)?,
        reaction_y: arr3(&ry)?,
        displacement_limited: limited,
    };
    Ok(Kinematics {
        x,
        v,
        time,
        h0,
        last,
    })
}
