//! The one error type of `puj-core`. Every variant carries the offending values so that a
//! message can name the argument, the index and the bound.

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in `puj-core`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// An input has the wrong length or shape.
    #[error("{argument}: expected {expected}, got {got}")]
    Shape {
        argument: &'static str,
        expected: String,
        got: String,
    },
    /// An input holds NaN or ±inf.
    #[error("{argument}{index} is not finite (got {value})")]
    NonFinite {
        argument: &'static str,
        /// Position inside the argument, formatted like `[2][0, 3]`.
        index: String,
        value: f64,
    },
    /// A value lies outside its allowed interval.
    #[error("{argument}{index} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        argument: &'static str,
        index: String,
        value: f64,
        min: f64,
        max: f64,
    },
    /// The rotation block of a pose is not orthonormal with determinant +1.
    #[error(
        "{argument}[{index}]: rotation is not orthonormal (max |RᵀR − I| or |det R − 1| is {deviation:.3e} > tolerance {tolerance:.1e})"
    )]
    NotOrthonormal {
        argument: &'static str,
        index: usize,
        deviation: f64,
        tolerance: f64,
    },
    /// The last row of a homogeneous matrix is not `[0, 0, 0, 1]`.
    #[error(
        "{argument}[{index}]: last row must be [0, 0, 0, 1] (deviation {deviation:.3e} > tolerance {tolerance:.1e})"
    )]
    NotHomogeneous {
        argument: &'static str,
        index: usize,
        deviation: f64,
        tolerance: f64,
    },
    /// A name (parametrization, method, …) that is not one of the known ones.
    #[error("{argument}: unknown value {value:?}; expected one of {expected}")]
    UnknownName {
        argument: &'static str,
        value: String,
        expected: &'static str,
    },
    /// Two settings that cannot be used together.
    #[error("{0}")]
    Incompatible(String),
    /// A configuration file or text that does not match the schema; the message names the key.
    #[error("config: {0}")]
    Config(String),
    /// An iterative solver stopped before meeting its tolerance.
    #[error(
        "{solver} did not converge: residual {residual:.3e} > tolerance {tolerance:.1e} after {iterations} iterations"
    )]
    NotConverged {
        solver: &'static str,
        iterations: usize,
        residual: f64,
        tolerance: f64,
    },
    /// An error of one item of a batch.
    #[error("batch item {index}: {source}")]
    Batch { index: usize, source: Box<Error> },
    /// Reading a file failed.
    #[error("{path}: {message}")]
    Io { path: String, message: String },
}

impl Error {
    /// Wraps `self` as the error of batch item `index`.
    pub fn in_batch(self, index: usize) -> Self {
        Error::Batch {
            index,
            source: Box::new(self),
        }
    }

    /// The error itself, below any batch wrapping.
    pub fn root(&self) -> &Error {
        match self {
            Error::Batch { source, .. } => source.root(),
            e => e,
        }
    }
}

/// Fails with [`Error::Shape`] unless `got == expected`.
#[inline]
pub fn check_len(argument: &'static str, got: usize, expected: usize) -> Result<()> {
    if got == expected {
        Ok(())
    } else {
        Err(shape_error(argument, got, expected))
    }
}

#[cold]
#[inline(never)]
fn shape_error(argument: &'static str, got: usize, expected: usize) -> Error {
    Error::Shape {
        argument,
        expected: format!("length {expected}"),
        got: format!("length {got}"),
    }
}

/// Bits of `v` that are set, folded over the values, iff some value is NaN or ±∞: its
/// exponent field plus one carries into the sign bit exactly when the field is all ones.
/// An OR over the values, with no branch (the compiler vectorises it); see [`all_finite`].
#[inline(always)]
pub(crate) fn non_finite_bits(values: &[f64]) -> u64 {
    const EXP: u64 = 0x7FF0_0000_0000_0000;
    values
        .iter()
        .fold(0, |acc, v| acc | (v.to_bits() & EXP).wrapping_add(1 << 52))
}

/// Whether every value is finite, by [`non_finite_bits`] (branch-free).
#[inline(always)]
pub(crate) fn all_finite(values: &[f64]) -> bool {
    non_finite_bits(values) >> 63 == 0
}

/// Fails with [`Error::OutOfRange`] (bounds `[0, ∞)`) unless `value` is finite and ≥ 0.
pub fn check_non_negative(argument: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(Error::OutOfRange {
            argument,
            index: String::new(),
            value,
            min: 0.0,
            max: f64::INFINITY,
        })
    }
}

/// Fails with [`Error::NonFinite`] naming the first non-finite entry of `values`.
#[inline]
pub fn check_finite(argument: &'static str, values: &[f64]) -> Result<()> {
    if all_finite(values) {
        return Ok(());
    }
    non_finite_error(argument, values)
}

#[cold]
#[inline(never)]
fn non_finite_error(argument: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::NonFinite {
            argument,
            index: format!("[{i}]"),
            value: values[i],
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::RngCore;

    /// [`all_finite`] is `iter().all(is_finite)`: on the edge values (every NaN sign, ±∞,
    /// ±MAX, subnormals, ±0) and on 10⁵ seeded random bit patterns, in slices of every length
    /// up to 9 (the vector body and the scalar tail).
    #[test]
    fn all_finite_is_is_finite() {
        let edges = [
            f64::NAN,
            -f64::NAN,
            f64::from_bits(0x7FF0_0000_0000_0001),
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            f64::MIN,
            f64::from_bits(1),
            f64::MIN_POSITIVE,
            0.0,
            -0.0,
            1.0,
        ];
        let mut rng = crate::testing::rng(0xF1);
        for case in 0..100_000 {
            let len = case % 10;
            let v: Vec<f64> = (0..len)
                .map(|_| match rng.next_u32() % 4 {
                    0 => edges[rng.next_u32() as usize % edges.len()],
                    // Finite more often than not: an exponent field below all ones.
                    1 | 2 => f64::from_bits(rng.next_u64() & !0x4000_0000_0000_0000),
                    _ => f64::from_bits(rng.next_u64()),
                })
                .collect();
            assert_eq!(all_finite(&v), v.iter().all(|x| x.is_finite()), "{v:?}");
        }
    }
}
