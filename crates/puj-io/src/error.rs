//! The one error type of `puj-io`. Variants carry the offending values and name the device.

/// Result alias of the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the loop and its devices.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// An error of the core (bad input, estimator rejection, config).
    #[error(transparent)]
    Core(#[from] puj_core::Error),
    /// A device (source or sink) failed; `device` names it (`"modbus 127.0.0.1:502"`, …).
    #[error("{device}: {message}")]
    Device { device: String, message: String },
    /// The connection to a device is gone (refused, reset, closed); `device` names it.
    #[error("{device}: connection lost: {message}")]
    Disconnected { device: String, message: String },
    /// A device did not answer within its timeout (s).
    #[error("{device}: no answer within {timeout_s} s")]
    Timeout { device: String, timeout_s: f64 },
    /// Bad input to the loop (a trajectory file, a recording, an option); `message` says where.
    #[error("{argument}: {message}")]
    Input { argument: String, message: String },
    /// Writing or reading a recording failed; `path` names the file.
    #[error("recording {path}: {message}")]
    Recording { path: String, message: String },
    /// A Python source or sink raised (the bindings put the exception's text here).
    #[error("{role} raised: {message}")]
    Callback { role: &'static str, message: String },
}

impl Error {
    /// A [`Error::Device`] error.
    pub fn device(device: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Device {
            device: device.into(),
            message: message.into(),
        }
    }
}

/// Checks that a source's frame count matches the loop's buffer (n + 1).
pub(crate) fn check_frames(expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(Error::Input {
            argument: "measurement".into(),
            message: format!("{got} frames from the source; the arm has {expected}"),
        })
    }
}
