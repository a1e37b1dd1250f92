//! Restart files: [`crate::Simulation::checkpoint`] writes the complete state of a run,
//! [`crate::Simulation::restore`] continues an identically built simulation from it, and
//! the continued run is bit-identical to the uninterrupted one (tests/checkpoint.rs).
//!
//! **What is saved**: positions and velocities; the contact list (pairs, touching
//! distances, normals, lengths, coefficients, image shifts, topology version); the
//! neighbour search (reference positions, candidate pairs in their order, rebuild count);
//! particle spins and orientations and the tangential ratio; time, initial height, the
//! last step's record, the counters and the power bookkeeping of the last step; the last
//! load evaluation (external forces, group motions: the observation's power balance
//! reads them); a periodic cell's matrix (now and at the start), fractional coordinates,
//! branches, last rate, stress, tensors and calibration report, and its calibration's
//! weights ([`crate::periodic::CellCalibration::save_state`]); the integrator's state
//! ([`crate::integrate::Integrator::save_state`]): the inertia-free step's adaptive
//! increment and previous velocities, and for the implicit schemes the damping matrix's
//! pattern and the positions its ordering was computed from, the reused factor and the
//! iterative solver's starting guess; and the law's state
//! ([`crate::contact::ContactLaw::save_state`]: the relaxed law's weights, its count to
//! the next calibration and its last report). What the builder fixes (radii, masses,
//! groups, the rule, the law, the integrator's settings, the loadings, the domain, a
//! cell's control and calibration interval) is not saved but fingerprinted: restoring
//! into a simulation built otherwise is refused ([`Error::Checkpoint`]).
//!
//! **The file** (format version [`VERSION`]): the magic bytes `VISCODEM-CHECKPOINT`, the
//! format version (u32), the payload's length (u64), the payload (little-endian numbers,
//! `f64` by their bits), and the FNV-1a 64-bit hash of the payload. It is written to a
//! temporary file in the same folder, flushed to disk and renamed over the target, so a
//! crash while writing leaves the previous checkpoint whole. A truncated file, a checksum
//! that does not match, a file that is not a checkpoint and a newer format version are
//! refused, each with [`Error::Checkpoint`] saying which.
//!
//! **Versions**: 2 (this crate's) and 1 (the first: bounded and periodic-along-x scenes
//! with stateless laws) are read ([`OLDEST_VERSION`]). Version 2 appended the last load
//! evaluation, the periodic cell and the law's state to version 1's payload; a version-1
//! file restores without them (it held no cell and no law state; its first observation
//! before a step lacks the last step's load power). tests/data/checkpoint-v1.ckpt is a
//! version-1 file the tests restore.
//!
//! Refused with [`Error::UnsupportedEffect`] rather than saved incomplete: a user's own
//! law or cell calibration that carries state and does not declare how to save it
//! ([`crate::contact::ContactLaw::checkpointable`],
//! [`crate::periodic::CellCalibration::checkpointable`]).

use crate::error::{io_at, Error, Result};
use crate::space::Vector;

/// The checkpoint format version this crate writes (and the newest it reads).
pub const VERSION: u32 = 2;

/// The oldest format version this crate still reads. Version 1 (viscodem 0.1.0 before
/// periodic cells and stateful laws were saved) is version 2 without the law's and the
/// periodic cell's sections; it held only scenes that have neither, and loads as such.
pub const OLDEST_VERSION: u32 = 1;

const MAGIC: &[u8] = b"VISCODEM-CHECKPOINT";

fn bad(what: impl Into<String>) -> Error {
    Error::Checkpoint { what: what.into() }
}

/// FNV-1a 64-bit hash (the checkpoint's checksum).
pub(crate) fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The payload being written: little-endian numbers, `f64` by their bits.
#[derive(Debug, Default)]
pub struct StateWriter {
    buf: Vec<u8>,
}

impl StateWriter {
    /// Appends a `u64`.
    pub fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Appends an `f64` (its bits: restored exactly, NaN payloads included).
    pub fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    /// Appends a `bool`.
    pub fn bool(&mut self, v: bool) {
        self.u64(v as u64);
    }
    /// Appends a length-prefixed slice of `f64`.
    pub fn f64s(&mut self, v: &[f64]) {
        self.u64(v.len() as u64);
        for &x in v {
            self.f64(x);
        }
    }
    /// Appends a length-prefixed slice of `u64`.
    pub fn u64s(&mut self, v: &[u64]) {
        self.u64(v.len() as u64);
        for &x in v {
            self.u64(x);
        }
    }
    /// Appends vectors as one length-prefixed `f64` slice of their components (`V::DIM`
    /// each, in order).
    pub fn vectors<V: Vector>(&mut self, v: &[V]) {
        self.u64((v.len() * V::DIM) as u64);
        for p in v {
            for k in 0..V::DIM {
                self.f64(p.get(k));
            }
        }
    }
    /// Appends length-prefixed bytes.
    pub fn bytes(&mut self, b: &[u8]) {
        self.u64(b.len() as u64);
        self.buf.extend_from_slice(b);
    }
    /// Appends a length-prefixed string.
    pub fn str(&mut self, s: &str) {
        self.u64(s.len() as u64);
        self.buf.extend_from_slice(s.as_bytes());
    }
    /// The payload.
    pub(crate) fn into_bytes(self) -> Vec<u8> {
        self.buf
    }
}

/// The payload being read back, every read bounds-checked.
#[derive(Debug)]
pub struct StateReader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl<'a> StateReader<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Self { buf, at: 0 }
    }
    /// Reads a `u64`.
    ///
    /// Errors: [`Error::Checkpoint`] past the end of the payload.
    pub fn u64(&mut self) -> Result<u64> {
        let end = self.at + 8;
        let b = self.buf.get(self.at..end).ok_or_else(|| {
            bad(format!(
                "payload ends at byte {} inside a value",
                self.buf.len()
            ))
        })?;
        self.at = end;
        Ok(u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
    }
    /// Reads an `f64`.
    ///
    /// Errors: as [`Self::u64`].
    pub fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_bits(self.u64()?))
    }
    /// Reads a `bool`.
    ///
    /// Errors: as [`Self::u64`], or a value other than 0 and 1.
    pub fn bool(&mut self) -> Result<bool> {
        match self.u64()? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(bad(format!("{v} where a flag was expected"))),
        }
    }
    /// A length prefix, checked against what is left (`size` bytes per element).
    fn len(&mut self, size: usize) -> Result<usize> {
        let n = self.u64()? as usize;
        if n.checked_mul(size)
            .is_none_or(|b| b > self.buf.len() - self.at)
        {
            return Err(bad(format!(
                "a length of {n} runs past the end of the payload"
            )));
        }
        Ok(n)
    }
    /// Reads a length-prefixed `f64` slice.
    ///
    /// Errors: as [`Self::u64`].
    pub fn f64s(&mut self) -> Result<Vec<f64>> {
        let n = self.len(8)?;
        (0..n).map(|_| self.f64()).collect()
    }
    /// Reads a length-prefixed `u64` slice.
    ///
    /// Errors: as [`Self::u64`].
    pub fn u64s(&mut self) -> Result<Vec<u64>> {
        let n = self.len(8)?;
        (0..n).map(|_| self.u64()).collect()
    }
    /// Reads what [`StateWriter::vectors`] wrote, `count` vectors of them.
    ///
    /// Errors: as [`Self::u64`], or another count (`what` names the array).
    pub fn vectors<V: Vector>(&mut self, what: &str, count: usize) -> Result<Vec<V>> {
        let f = self.f64s()?;
        if f.len() != count * V::DIM {
            return Err(bad(format!(
                "{what}: {} values for {count} of {} components",
                f.len(),
                V::DIM
            )));
        }
        Ok(unflatten(&f))
    }
    /// Reads length-prefixed bytes.
    ///
    /// Errors: as [`Self::u64`].
    pub fn bytes(&mut self) -> Result<&'a [u8]> {
        let n = self.len(1)?;
        let b = &self.buf[self.at..self.at + n];
        self.at += n;
        Ok(b)
    }
    /// Reads a length-prefixed string.
    ///
    /// Errors: as [`Self::u64`], or bytes that are not UTF-8.
    pub fn str(&mut self) -> Result<String> {
        let n = self.len(1)?;
        let s = std::str::from_utf8(&self.buf[self.at..self.at + n])
            .map_err(|_| bad("a name that is not UTF-8"))?
            .to_string();
        self.at += n;
        Ok(s)
    }
    /// Checks that the whole payload was read.
    pub(crate) fn finish(&self) -> Result<()> {
        if self.at == self.buf.len() {
            Ok(())
        } else {
            Err(bad(format!(
                "{} bytes left over after the state",
                self.buf.len() - self.at
            )))
        }
    }
}

/// Vectors from their components in order (`V::DIM` each; a short tail is dropped).
pub(crate) fn unflatten<V: Vector>(f: &[f64]) -> Vec<V> {
    f.chunks_exact(V::DIM)
        .map(|c| {
            let mut v = V::ZERO;
            for (k, &q) in c.iter().enumerate() {
                v.set(k, q);
            }
            v
        })
        .collect()
}

/// Frames a payload: magic, version, length, payload, checksum.
pub(crate) fn frame(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len() + MAGIC.len() + 20);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(payload);
    out.extend_from_slice(&fnv1a(payload).to_le_bytes());
    out
}

/// The format version and payload of a framed checkpoint, after checking its magic,
/// version, length and checksum.
///
/// Errors: [`Error::Checkpoint`] naming what is wrong.
pub(crate) fn unframe(bytes: &[u8]) -> Result<(u32, &[u8])> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(bad(
            "not a viscodem checkpoint (no VISCODEM-CHECKPOINT header)",
        ));
    }
    let rest = &bytes[MAGIC.len()..];
    if rest.len() < 12 {
        return Err(bad("truncated: the header ends early"));
    }
    let version = u32::from_le_bytes(rest[..4].try_into().unwrap_or([0; 4]));
    if version > VERSION {
        return Err(bad(format!(
            "format version {version} is newer than this crate's {VERSION}: use a newer viscodem"
        )));
    }
    if version < OLDEST_VERSION {
        return Err(bad(format!("format version {version} does not exist")));
    }
    let len = u64::from_le_bytes(rest[4..12].try_into().unwrap_or([0; 8])) as usize;
    let body = &rest[12..];
    if body.len() < len.saturating_add(8) {
        return Err(bad(format!(
            "truncated: {} bytes of payload and checksum, {} expected",
            body.len(),
            len.saturating_add(8)
        )));
    }
    if body.len() > len + 8 {
        return Err(bad(format!(
            "{} bytes after the checksum",
            body.len() - len - 8
        )));
    }
    let payload = &body[..len];
    let sum = u64::from_le_bytes(body[len..len + 8].try_into().unwrap_or([0; 8]));
    if sum != fnv1a(payload) {
        return Err(bad("checksum mismatch: the file is corrupted"));
    }
    Ok((version, payload))
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, flushed to
/// disk, renamed over `path` (and the folder flushed where the platform allows). A
/// failed write removes its temporary file and leaves `path` as it was.
///
/// Errors: [`Error::Io`], naming the path.
pub(crate) fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(io_at(&dir))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "checkpoint".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let written = std::fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(bytes).and_then(|()| f.sync_all()))
        .and_then(|()| std::fs::rename(&tmp, path));
    if let Err(e) = written {
        // A failed write leaves no temporary file behind (and `path` as it was).
        let _ = std::fs::remove_file(&tmp);
        return Err(io_at(path)(e));
    }
    if let Ok(d) = std::fs::File::open(&dir) {
        let _ = d.sync_all();
    }
    Ok(())
}
