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

/// What kind of failure an [`Error`] is, the one sorting both front ends code against: each
/// kind has its Python exception and its `puj-ctl` exit code (`docs/architecture.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// A bad argument, value or input file (trajectory, recording contents).
    Input,
    /// An invalid configuration (the key is named).
    Config,
    /// A solver did not converge.
    Convergence,
    /// A device did not answer within its timeout.
    Timeout,
    /// A connection was refused, reset or closed.
    Disconnected,
    /// Any other device failure (the device is named).
    Device,
    /// A recording could not be written or read.
    Recording,
    /// A Python source or sink raised.
    Callback,
}

impl Error {
    /// The kind of this error.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Self::Core(c) => match c.root() {
                puj_core::Error::Config(_) => ErrorKind::Config,
                puj_core::Error::NotConverged { .. } => ErrorKind::Convergence,
                _ => ErrorKind::Input,
            },
            Self::Device { .. } => ErrorKind::Device,
            Self::Disconnected { .. } => ErrorKind::Disconnected,
            Self::Timeout { .. } => ErrorKind::Timeout,
            Self::Input { .. } => ErrorKind::Input,
            Self::Recording { .. } => ErrorKind::Recording,
            Self::Callback { .. } => ErrorKind::Callback,
        }
    }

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_variant_has_its_kind() {
        let core = |e: puj_core::Error| Error::Core(e).kind();
        assert_eq!(
            core(puj_core::Error::Config("arm.segments".into())),
            ErrorKind::Config
        );
        assert_eq!(
            core(puj_core::Error::Batch {
                index: 2,
                source: Box::new(puj_core::Error::Config("x".into())),
            }),
            ErrorKind::Config,
            "a batch error has the kind of its root"
        );
        assert_eq!(
            core(puj_core::Error::Incompatible("x".into())),
            ErrorKind::Input
        );
        let stuck = puj_core::Error::NotConverged {
            solver: "dls",
            iterations: 3,
            residual: 1.0,
            tolerance: 0.1,
        };
        assert_eq!(core(stuck), ErrorKind::Convergence);
        let d = || "modbus 127.0.0.1:502".to_string();
        assert_eq!(Error::device(d(), "x").kind(), ErrorKind::Device);
        let lost = Error::Disconnected {
            device: d(),
            message: "reset".into(),
        };
        assert_eq!(lost.kind(), ErrorKind::Disconnected);
        let late = Error::Timeout {
            device: d(),
            timeout_s: 0.1,
        };
        assert_eq!(late.kind(), ErrorKind::Timeout);
        let input = Error::Input {
            argument: "trajectory".into(),
            message: "x".into(),
        };
        assert_eq!(input.kind(), ErrorKind::Input);
        let rec = Error::Recording {
            path: "a.mcap".into(),
            message: "x".into(),
        };
        assert_eq!(rec.kind(), ErrorKind::Recording);
        let cb = Error::Callback {
            role: "source",
            message: "x".into(),
        };
        assert_eq!(cb.kind(), ErrorKind::Callback);
    }
}
