//! The one error type of `puj-ctl` and the process exit codes (`docs/puj-ctl.md`).

use std::process::ExitCode;

/// Result alias of the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The exit codes of `puj-ctl`, one per cause.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Exit {
    /// The run ended (its duration, or SIGINT/SIGTERM: vented); the check or replay passed.
    Ok = 0,
    /// A safety fault latched during the run (the valves were vented); the cause is printed.
    Fault = 1,
    /// Bad command-line usage (clap's code).
    Usage = 2,
    /// The configuration or an input file (trajectory CSV) is invalid; the message names the
    /// key or line.
    Config = 3,
    /// A device could not be opened or did not answer (motion capture, valves, the run-time
    /// target port); the message names the device.
    Device = 4,
    /// `replay --check`: a replayed command differs from the recorded one.
    Mismatch = 5,
    /// A recording could not be written or read.
    Recording = 6,
}

impl Exit {
    /// The process exit code.
    pub fn code(self) -> ExitCode {
        ExitCode::from(self as u8)
    }
}

/// What can go wrong in `puj-ctl`, by cause; each cause has its exit code ([`Error::exit`]).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The configuration (or a file that goes with it: a trajectory) is invalid.
    #[error("{0}")]
    Config(puj_io::Error),
    /// A device failed to open or to answer; the inner error names it.
    #[error("{0}")]
    Device(puj_io::Error),
    /// A recording could not be written or read.
    #[error("{0}")]
    Recording(puj_io::Error),
    /// A bad argument combination that the argument parser cannot express.
    #[error("{argument}: {message}")]
    Usage { argument: String, message: String },
    /// `check`: this many devices failed (each printed with its cause).
    #[error("{failed} of {checked} devices failed the check")]
    Check { failed: usize, checked: usize },
}

impl Error {
    /// The exit code of this error.
    pub fn exit(&self) -> Exit {
        match self {
            Self::Config(_) => Exit::Config,
            Self::Device(_) | Self::Check { .. } => Exit::Device,
            Self::Recording(_) => Exit::Recording,
            Self::Usage { .. } => Exit::Usage,
        }
    }

    /// A device error with a message.
    pub fn device(device: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Device(puj_io::Error::device(device, message))
    }
}

impl From<puj_io::Error> for Error {
    /// Sorts a loop error by cause: the core's errors and bad input are configuration errors,
    /// recordings are recording errors, the rest are device errors.
    fn from(e: puj_io::Error) -> Self {
        match e {
            puj_io::Error::Core(_) | puj_io::Error::Input { .. } => Self::Config(e),
            puj_io::Error::Recording { .. } => Self::Recording(e),
            _ => Self::Device(e),
        }
    }
}

impl From<puj_core::Error> for Error {
    fn from(e: puj_core::Error) -> Self {
        Self::Config(e.into())
    }
}
