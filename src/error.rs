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
}

/// Result type of the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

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
