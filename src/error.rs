//! The one error type of the crate.
//!
//! Everything a caller can get wrong is an [`Error`] variant with enough context to find
//! the offending value; no public function of this crate panics on bad input or returns a
//! NaN in its place.

/// Everything that can go wrong in `viscodem`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A quantity that must be a finite number was NaN or infinite.
    #[error("{what} must be finite, got {value}")]
    NonFinite {
        /// Name of the quantity (with its unit).
        what: &'static str,
        /// The value that was passed.
        value: f64,
    },
    /// A quantity that must be strictly positive was zero or negative.
    #[error("{what} must be positive, got {value}")]
    NonPositive {
        /// Name of the quantity (with its unit).
        what: &'static str,
        /// The value that was passed.
        value: f64,
    },
    /// A quantity was outside its admissible range.
    #[error("{what} = {value} is outside {range}")]
    OutOfRange {
        /// Name of the quantity.
        what: &'static str,
        /// The value that was passed.
        value: f64,
        /// The admissible range, in words (e.g. `"(-1, 1/2)"`).
        range: &'static str,
    },
    /// The contact density `psi` is not positive in some direction, under the
    /// [`PsiPolicy::Error`](crate::fabric::PsiPolicy::Error) policy.
    #[error(
        "contact density psi({theta} rad) = {value} is not positive (policy: error); \
         use a floor policy or a lower Fourier order"
    )]
    PsiNotPositive {
        /// Direction (polar angle, rad) where the estimate fails.
        theta: f64,
        /// The estimated value of `psi` there (contacts per radian).
        value: f64,
    },
    /// Exact isotropic contact weights would fall below the floor (a negative or tiny
    /// dashpot), under the error policy of
    /// [`WeightPolicy`](crate::fabric::WeightPolicy).
    #[error(
        "isotropic contact weight at {theta} rad is {ratio} x the mean, below the floor \
         {floor}; the packing lacks contacts there (use the clip policy)"
    )]
    WeightsNotPositive {
        /// Direction (polar angle, rad) of the lowest weight.
        theta: f64,
        /// Lowest weight over the mean weight.
        ratio: f64,
        /// The floor, as a fraction of the mean weight.
        floor: f64,
    },
    /// A set of inputs that must not be empty was empty.
    #[error("{what} is empty")]
    Empty {
        /// What was empty.
        what: &'static str,
    },
    /// Two array inputs that must have the same length did not.
    #[error("length mismatch: {what} has {got} entries, expected {expected}")]
    LengthMismatch {
        /// Which input.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length it must have.
        expected: usize,
    },
    /// A direction vector had zero (or non-finite) length.
    #[error("direction number {index} has zero or non-finite length")]
    DegenerateDirection {
        /// Index of the offending direction in the input.
        index: usize,
    },
    /// A particle's property is invalid (non-finite, non-positive radius or mass).
    #[error("particle {index}: {what} = {value} is invalid (must be finite{positive})")]
    InvalidParticle {
        /// Index of the particle.
        index: usize,
        /// Which property.
        what: &'static str,
        /// The value.
        value: f64,
        /// `" and positive"` where positivity is required, else empty.
        positive: &'static str,
    },
    /// Two particle centres are closer than the tolerance: a contact between them has no
    /// direction.
    #[error("particles {i} and {j} have (nearly) coincident centres: distance {distance} <= tolerance {tolerance}")]
    CoincidentCentres {
        /// First particle.
        i: usize,
        /// Second particle.
        j: usize,
        /// Their distance (m).
        distance: f64,
        /// The tolerance that was applied (m).
        tolerance: f64,
    },
    /// An explicit time step exceeds the stability bound of the current contacts.
    #[error("explicit step dt = {dt} s exceeds the stability bound {limit} s (min m / sum eta_hat); use a smaller dt or the adaptive step")]
    StepAboveStabilityLimit {
        /// The requested step (s).
        dt: f64,
        /// The bound (s).
        limit: f64,
    },
    /// An external load is unbalanced: its net force or torque is not zero.
    #[error("unbalanced load: net {what} = {value}")]
    UnbalancedLoad {
        /// `"force"` or `"torque"`.
        what: &'static str,
        /// The residual.
        value: f64,
    },
    /// A scene was built without a contact law.
    #[error("no contact law: call SimulationBuilder::law before build")]
    MissingLaw,
    /// A contact refers to a particle that does not exist.
    #[error(
        "contact {contact} refers to particle {particle}, but there are {particles} particles"
    )]
    ContactIndexOutOfRange {
        /// Index of the contact in its list (or the number of contacts for one being
        /// added).
        contact: usize,
        /// The particle index it names.
        particle: usize,
        /// Number of particles.
        particles: usize,
    },
    /// A contact joins a particle to itself.
    #[error("contact {contact} joins particle {particle} to itself")]
    SelfContact {
        /// Index of the contact (or the number of contacts for one being added).
        contact: usize,
        /// The particle.
        particle: usize,
    },
    /// A scene declares an effect the engine it was given to cannot apply.
    #[error("{effect} cannot be applied by {engine}; {hint}")]
    UnsupportedEffect {
        /// The effect (e.g. `"tangential dashpots"`).
        effect: &'static str,
        /// The engine that refused it.
        engine: &'static str,
        /// Where the effect is available.
        hint: &'static str,
    },
    /// A loading or step control needs the [`Group::Top`](crate::Group::Top) and
    /// [`Group::Bottom`](crate::Group::Bottom) groups (platens) and the scene lacks one.
    #[error("{needed_by} needs particles in both the Top and the Bottom group")]
    MissingPlatenGroups {
        /// What needs them.
        needed_by: &'static str,
    },
    /// The strain step control cannot size a step: the platens do not move.
    #[error("strain step control: the platens do not move (height rate {rate}); use a time step control")]
    PlatensAtRest {
        /// The specimen's height rate (m/s).
        rate: f64,
    },
    /// A count (particles, lattice rows, stages, ...) does not meet its requirement.
    #[error("{what} = {value} is invalid: {requirement}")]
    InvalidCount {
        /// What was counted.
        what: &'static str,
        /// The count that was passed.
        value: usize,
        /// The requirement, in words (e.g. `">= 4"`).
        requirement: &'static str,
    },
    /// A periodic cell is too narrow for its neighbour search (fewer than 3 bins across):
    /// an image of a particle could be its own neighbour twice.
    #[error("periodic cell {width} m wide is narrower than 3 x the search distance {cut} m")]
    CellTooNarrow {
        /// The smaller perpendicular width of the cell (m).
        width: f64,
        /// The search distance (m).
        cut: f64,
    },
    /// A rayon thread pool could not be built.
    #[error("thread pool: {reason}")]
    ThreadPool {
        /// The reason rayon gave.
        reason: String,
    },
    /// The state became non-finite during a run.
    #[error("non-finite {what} of particle {index} at step {step}")]
    NonFiniteState {
        /// `"position"` or `"velocity"`.
        what: &'static str,
        /// Particle index.
        index: usize,
        /// Step number.
        step: u64,
    },
    /// Loaded particles are not connected to the rest of the specimen: in the
    /// inertia-free limit an unbalanced load has an infinite velocity.
    #[error("particle {particle} carries a load but its part of the contact network ({size} particles) is disconnected from the specimen: net force {net} has no support")]
    DisconnectedLoad {
        /// A particle of the disconnected part.
        particle: usize,
        /// Number of particles in that part.
        size: usize,
        /// Net external force on that part (N per unit thickness).
        net: f64,
    },
    /// Inertia-free: the external load drives a mechanism of the contact network (a part
    /// that is connected but not rigid, e.g. mean coordination below 4 in 2D): the
    /// regularisation drag, not the dashpots, takes the power, and the velocity would grow
    /// like `1 / eps` per step.
    #[error("the load drives a floppy mechanism: the regularisation drag takes {fraction} of the external power (the inertia-free limit is undefined; use backward Euler or add contacts)")]
    FloppyLoad {
        /// Share of the external power dissipated by the regularisation drag.
        fraction: f64,
    },
    /// A damping matrix is not positive definite (a floppy part without mass or
    /// regularisation).
    #[error("{system} is not positive definite; a floppy part without mass or regularisation?")]
    NotPositiveDefinite {
        /// Which system (e.g. `"damping matrix"`).
        system: &'static str,
    },
    /// A small dense system is singular.
    #[error("{system} is singular")]
    Singular {
        /// Which system.
        system: &'static str,
    },
    /// An allocation failed (the sparse solver's workspace, a generator's arrays), or its
    /// size or indices overflow.
    #[error("out of memory (or index overflow) in {what}")]
    OutOfMemory {
        /// Which stage.
        what: &'static str,
    },
    /// A specimen or cell whose memory estimate exceeds what the machine has available
    /// (or `VISCODEM_MEMORY_LIMIT`), refused before anything is allocated
    /// ([`crate::memory`]).
    #[error("{what} of {count} particles needs at least {needed} bytes, more than the {limit} bytes available (the smaller of the system's available memory and VISCODEM_MEMORY_LIMIT)")]
    MemoryLimit {
        /// What was refused.
        what: &'static str,
        /// Its particles.
        count: usize,
        /// Bytes it needs, at least.
        needed: u64,
        /// Bytes available.
        limit: u64,
    },
    /// An iterative solve did not reach its tolerance within its iteration budget (a
    /// nearly floppy network converges slowly: use the direct solver, or a larger budget).
    #[error("{what} did not converge: relative residual {tolerance:e} not reached in {iterations} iterations")]
    NotConverged {
        /// Which solve.
        what: &'static str,
        /// Iterations spent.
        iterations: usize,
        /// The relative residual asked for.
        tolerance: f64,
    },
    /// A conjugate-gradient solve broke down: a curvature that must be positive for a
    /// symmetric positive definite matrix and preconditioner was not (a preconditioner
    /// that lost definiteness, or non-finite values); never a silently wrong velocity.
    #[error("{what} broke down at iteration {iterations}: {cause}")]
    SolverBreakdown {
        /// Which solve.
        what: &'static str,
        /// Iterations spent.
        iterations: usize,
        /// What was not positive.
        cause: &'static str,
    },
    /// A solver method was called before the factorisation it needs (a defect of the
    /// caller's sequence of calls).
    #[error("{what} called before the system was factorised")]
    NotFactorised {
        /// Which method.
        what: &'static str,
    },
    /// A particle property that is fixed for the life of a simulation (count, radius,
    /// mass, group) was changed; the change was rolled back.
    #[error("{what} is fixed for the life of a simulation and was changed (rolled back)")]
    FixedPropertyChanged {
        /// Which property.
        what: &'static str,
    },
    /// A line of an input file (particle data, a scene) cannot be read.
    #[error("{kind} line {line}: {message}")]
    Parse {
        /// The kind of file (e.g. `"CSV"`, `"LAMMPS data"`).
        kind: &'static str,
        /// The line, from 1.
        line: usize,
        /// What is wrong, naming the value or key.
        message: String,
    },
    /// A checkpoint cannot be read or does not fit the simulation it is restored into.
    #[error("checkpoint: {what}")]
    Checkpoint {
        /// What is wrong (truncated, corrupted, foreign, newer, built differently).
        what: String,
    },
    /// Writing output failed.
    #[error("I/O error: {0}")]
    Io(String),
    /// Two loadings set the motion of the same group (a constant-stress platen and a
    /// prescribed velocity or strain rate): refused when the simulation is built.
    #[error(
        "loadings `{first}` and `{second}` both set the motion of the {group} group: give one"
    )]
    ConflictingLoadings {
        /// The group.
        group: &'static str,
        /// The first loading's name.
        first: &'static str,
        /// The second loading's name.
        second: &'static str,
    },
    /// A named choice's parameter (a scene key, a Python keyword) that the registry
    /// refuses: unknown, missing, out of range, given twice, or one that this choice does
    /// not take (`crate::registry`).
    #[error("`{key}`: {message}")]
    Argument {
        /// The key or keyword.
        key: String,
        /// What is wrong with it.
        message: String,
    },
}

/// An I/O error at `path`, naming it: `.map_err(io_at(path))`.
pub(crate) fn io_at(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |e| Error::Io(format!("{}: {e}", path.display()))
}

impl From<std::io::Error> for Error {
    fn from(e: std::io::Error) -> Self {
        Error::Io(e.to_string())
    }
}

/// Result type of the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The text of the file at `path`; an I/O error names the path ([`io_at`]).
pub(crate) fn read_text(path: &std::path::Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(io_at(path))
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn positive(what: &'static str, value: f64) -> Result<f64> {
    if !value.is_finite() {
        Err(Error::NonFinite { what, value })
    } else if value <= 0.0 {
        Err(Error::NonPositive { what, value })
    } else {
        Ok(value)
    }
}

/// Checks that `value` is finite.
pub(crate) fn finite(what: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Error::NonFinite { what, value })
    }
}

/// Checks that a count is at least 1 ([`Error::InvalidCount`] otherwise).
pub(crate) fn at_least_one(what: &'static str, value: usize) -> Result<usize> {
    if value == 0 {
        return Err(Error::InvalidCount {
            what,
            value,
            requirement: ">= 1",
        });
    }
    Ok(value)
}

/// Checks that a count is at most `max` ([`Error::InvalidCount`] stating `requirement`).
pub(crate) fn at_most(
    what: &'static str,
    value: usize,
    max: usize,
    requirement: &'static str,
) -> Result<usize> {
    if value > max {
        return Err(Error::InvalidCount {
            what,
            value,
            requirement,
        });
    }
    Ok(value)
}

/// Checks that `value` is finite and `>= 0` ([`Error::OutOfRange`] with range `[0, inf)`).
pub(crate) fn nonnegative(what: &'static str, value: f64) -> Result<f64> {
    in_range(what, value, "[0, inf)", value.is_finite() && value >= 0.0)
}

/// `Ok(value)` when `holds`, else [`Error::OutOfRange`] naming `range`.
pub(crate) fn in_range(
    what: &'static str,
    value: f64,
    range: &'static str,
    holds: bool,
) -> Result<f64> {
    if holds {
        Ok(value)
    } else {
        Err(Error::OutOfRange { what, value, range })
    }
}

/// Checks that a slice has the length of another ([`Error::LengthMismatch`]).
pub(crate) fn same_len(what: &'static str, got: usize, expected: usize) -> Result<()> {
    if got != expected {
        return Err(Error::LengthMismatch {
            what,
            got,
            expected,
        });
    }
    Ok(())
}

/// Implements `Serialize` and `Deserialize` for a validated type through its settings:
/// serialising writes `$to` (an expression of `$s: &Self`), deserialising reads `$fields`
/// into `$f` and runs `$from`, a `crate::Result<Self>` (the type's constructors), whose
/// error becomes the deserialiser's message ([`de`]). So a value read from a scene or a
/// checkpoint passes the same checks as one built in code, and no check is written twice.
/// Generic types give their parameters in `impl[...]` and one bound list in `where [...]`
/// (both directions: `Serialize + DeserializeOwned`).
#[cfg(feature = "serde")]
macro_rules! serde_via {
    (impl[$($g:tt)*] $ty:ty, via $fields:ty, where [$($w:tt)*],
     |$s:ident| $to:expr, |$f:ident| $from:expr $(,)?) => {
        impl<$($g)*> serde::Serialize for $ty where $($w)* {
            fn serialize<Z: serde::Serializer>(
                &self,
                z: Z,
            ) -> std::result::Result<Z::Ok, Z::Error> {
                let $s = self;
                serde::Serialize::serialize(&$to, z)
            }
        }
        impl<'de, $($g)*> serde::Deserialize<'de> for $ty where $($w)* {
            fn deserialize<D: serde::Deserializer<'de>>(
                d: D,
            ) -> std::result::Result<Self, D::Error> {
                let $f = <$fields as serde::Deserialize<'de>>::deserialize(d)?;
                let made = move || -> crate::Result<Self> { $from };
                made().map_err(crate::error::de)
            }
        }
    };
    ($ty:ty, via $fields:ty, |$s:ident| $to:expr, |$f:ident| $from:expr $(,)?) => {
        crate::error::serde_via!(impl[] $ty, via $fields, where [], |$s| $to, |$f| $from);
    };
}
#[cfg(feature = "serde")]
pub(crate) use serde_via;

/// `Serialize` and `Deserialize` for a settings type with public fields and a
/// `validate()`: the type derives both with `#[serde(remote = "Self")]` (the field-by-field
/// code, as inherent functions), and these impls call them, deserialising through
/// `validate` so a value read passes the checks a value built in code does.
#[cfg(feature = "serde")]
macro_rules! serde_validated {
    ($ty:ty) => {
        impl serde::Serialize for $ty {
            fn serialize<Z: serde::Serializer>(
                &self,
                z: Z,
            ) -> std::result::Result<Z::Ok, Z::Error> {
                <$ty>::serialize(self, z)
            }
        }
        impl<'de> serde::Deserialize<'de> for $ty {
            fn deserialize<D: serde::Deserializer<'de>>(
                d: D,
            ) -> std::result::Result<Self, D::Error> {
                let v = <$ty>::deserialize(d)?;
                v.validate().map_err(crate::error::de)?;
                Ok(v)
            }
        }
    };
}
#[cfg(feature = "serde")]
pub(crate) use serde_validated;

/// A constructor's error as a deserialiser's (its message): the `Deserialize` impls next
/// to each validated type run its constructor and report through this.
#[cfg(feature = "serde")]
pub(crate) fn de<E: serde::de::Error>(e: Error) -> E {
    E::custom(e)
}
