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
pub fn check_len(argument: &'static str, got: usize, expected: usize) -> Result<()> {
    if got == expected {
        Ok(())
    } else {
        Err(Error::Shape {
            argument,
            expected: format!("length {expected}"),
            got: format!("length {got}"),
        })
    }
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
pub fn check_finite(argument: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::NonFinite {
            argument,
            index: format!("[{i}]"),
            value: values[i],
        }),
    }
}
