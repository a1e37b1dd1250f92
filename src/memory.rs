//! Memory estimates and fallible allocation: a specimen or cell whose estimate exceeds
//! what the machine has (or the limit the user sets) is refused before anything is
//! allocated, with [`Error::MemoryLimit`] saying how much it needs; the big arrays of the
//! generators are reserved with `try_reserve`, so an allocation that fails is
//! [`Error::OutOfMemory`], never an abort.
//!
//! The limit is the smaller of the memory the operating system reports available
//! (`MemAvailable` of `/proc/meminfo`, where there is one) and `VISCODEM_MEMORY_LIMIT`
//! (bytes, or with a suffix `K`, `M`, `G`, `T`: powers of 1024), when set.

use crate::error::{Error, Result};

/// Bytes per particle of a specimen, at least, in `dim` dimensions: the storage (positions,
/// velocities, radii, masses, groups), a packing's working arrays and pair cache, and the
/// contacts of a bonded network (about `Z / 2` per particle, each with its pair,
/// touching distance, normal, length and coefficient). A lower bound: the implicit
/// solvers' matrices and factors come on top.
pub const fn bytes_per_particle(dim: usize) -> u64 {
    256 * dim as u64
}

/// The memory limit (bytes, module docs); `None` where neither the system nor the user
/// gives one.
///
/// Errors: [`Error::Argument`] at `VISCODEM_MEMORY_LIMIT` when it is set but not a size.
pub fn limit() -> Result<Option<u64>> {
    let user = match std::env::var("VISCODEM_MEMORY_LIMIT") {
        Ok(v) => Some(parse_size(&v).ok_or_else(|| Error::Argument {
            key: "VISCODEM_MEMORY_LIMIT".into(),
            message: format!("`{v}` is out of range: bytes, or a number with K, M, G or T"),
        })?),
        Err(_) => None,
    };
    Ok(match (user, available()) {
        (Some(u), Some(a)) => Some(u.min(a)),
        (u, a) => u.or(a),
    })
}

/// The memory the operating system reports available (bytes), where it reports one.
pub fn available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kb.checked_mul(1024)
}

/// `123`, `64K`, `1.5G`, ... as bytes.
fn parse_size(v: &str) -> Option<u64> {
    let v = v.trim();
    let (num, scale) = match v.chars().last()?.to_ascii_uppercase() {
        'K' => (&v[..v.len() - 1], 1u64 << 10),
        'M' => (&v[..v.len() - 1], 1 << 20),
        'G' => (&v[..v.len() - 1], 1 << 30),
        'T' => (&v[..v.len() - 1], 1 << 40),
        _ => (v, 1),
    };
    let x: f64 = num.trim().parse().ok()?;
    let bytes = x * scale as f64;
    (bytes.is_finite() && bytes >= 0.0 && bytes < u64::MAX as f64).then_some(bytes as u64)
}

/// Refuses `count` particles in `dim` dimensions when their estimate
/// ([`bytes_per_particle`]) exceeds [`limit`].
///
/// Errors: [`Error::MemoryLimit`], naming `what` and the bytes needed.
pub(crate) fn check_particles(what: &'static str, count: usize, dim: usize) -> Result<()> {
    let needed = (count as u128) * bytes_per_particle(dim) as u128;
    let needed = u64::try_from(needed).unwrap_or(u64::MAX);
    match limit()? {
        Some(limit) if needed > limit => Err(Error::MemoryLimit {
            what,
            count,
            needed,
            limit,
        }),
        _ => Ok(()),
    }
}

/// `count` copies of `value` in a vector reserved with `try_reserve_exact`.
///
/// Errors: [`Error::OutOfMemory`] naming `what` when the allocation fails.
pub fn filled<T: Clone>(what: &'static str, count: usize, value: T) -> Result<Vec<T>> {
    let mut v = reserved(what, count)?;
    v.resize(count, value);
    Ok(v)
}

/// An empty vector with room for `count` items, reserved with `try_reserve_exact`.
///
/// Errors: [`Error::OutOfMemory`] naming `what` when the allocation fails (or its size
/// overflows).
pub(crate) fn reserved<T>(what: &'static str, count: usize) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(count)
        .map_err(|_| Error::OutOfMemory { what })?;
    Ok(v)
}

/// `a * b` as a particle count.
///
/// Errors: [`Error::InvalidCount`] naming `what` when the product overflows.
pub(crate) fn count_product(what: &'static str, factors: &[usize]) -> Result<usize> {
    factors
        .iter()
        .try_fold(1usize, |acc, &f| acc.checked_mul(f))
        .ok_or(Error::InvalidCount {
            what,
            value: usize::MAX,
            requirement: "a product that fits in memory",
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse() {
        assert_eq!(parse_size("123"), Some(123));
        assert_eq!(parse_size("64K"), Some(65536));
        assert_eq!(parse_size("1.5g"), Some(3 << 29));
        assert_eq!(parse_size("-1"), None);
        assert_eq!(parse_size("lots"), None);
        assert_eq!(parse_size(""), None);
    }

    #[test]
    fn a_trillion_particles_are_refused_before_allocation() {
        // Every machine this runs on has less than 256 TB available.
        let e = check_particles("packing", 1_000_000_000_000, 2).unwrap_err();
        assert!(
            matches!(e, Error::MemoryLimit { needed, .. } if needed == 512_000_000_000_000),
            "{e}"
        );
        assert!(check_particles("packing", 1000, 3).is_ok());
        assert!(matches!(
            reserved::<u64>("test", usize::MAX / 4),
            Err(Error::OutOfMemory { what: "test" })
        ));
        assert!(count_product("lattice", &[usize::MAX, 2]).is_err());
        assert_eq!(count_product("lattice", &[3, 4, 5]).unwrap(), 60);
    }
}
