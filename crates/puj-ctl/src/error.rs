//! The one error type of `puj-ctl` and the process exit codes (`docs/puj-ctl.md`).

use std::process::ExitCode;

use puj_io::ErrorKind;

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

/// What can go wrong in `puj-ctl`; each error has its exit code ([`Error::exit`]).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An error of the loop, its devices or its files; its [`ErrorKind`] sets the exit code.
    #[error("{0}")]
    Run(puj_io::Error),
    /// A bad argument combination that the argument parser cannot express.
    #[error("{argument}: {message}")]
    Usage { argument: String, message: String },
    /// `check`: this many devices failed (each printed with its cause).
    #[error("{failed} of {checked} devices failed the check")]
    Check { failed: usize, checked: usize },
}

impl Exit {
    /// The exit code of an error of `kind`: bad input, configuration and non-convergence are
    /// [`Exit::Config`], every device failure is [`Exit::Device`], recordings
    /// [`Exit::Recording`] (the table in `docs/architecture.md`).
    pub fn of(kind: ErrorKind) -> Self {
        match kind {
            ErrorKind::Input | ErrorKind::Config | ErrorKind::Convergence => Self::Config,
            ErrorKind::Timeout
            | ErrorKind::Disconnected
            | ErrorKind::Device
            | ErrorKind::Callback => Self::Device,
            ErrorKind::Recording => Self::Recording,
        }
    }
}

impl Error {
    /// The exit code of this error.
    pub fn exit(&self) -> Exit {
        match self {
            Self::Run(e) => Exit::of(e.kind()),
            Self::Check { .. } => Exit::Device,
            Self::Usage { .. } => Exit::Usage,
        }
    }

    /// A device error with a message.
    pub fn device(device: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Run(puj_io::Error::device(device, message))
    }
}

impl From<puj_io::Error> for Error {
    fn from(e: puj_io::Error) -> Self {
        Self::Run(e)
    }
}

impl From<puj_core::Error> for Error {
    fn from(e: puj_core::Error) -> Self {
        Self::Run(e.into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_follow_the_kinds() {
        let code = |e: puj_io::Error| Error::from(e).exit() as u8;
        assert_eq!(
            code(puj_core::Error::Config("arm.segments".into()).into()),
            3
        );
        let input = puj_io::Error::Input {
            argument: "trajectory".into(),
            message: "x".into(),
        };
        assert_eq!(code(input), 3);
        let d = || "modbus 127.0.0.1:502".to_string();
        assert_eq!(
            code(puj_io::Error::Timeout {
                device: d(),
                timeout_s: 0.1
            }),
            4
        );
        let lost = puj_io::Error::Disconnected {
            device: d(),
            message: "reset".into(),
        };
        assert_eq!(code(lost), 4);
        assert_eq!(code(puj_io::Error::device(d(), "exception")), 4);
        let rec = puj_io::Error::Recording {
            path: "a.mcap".into(),
            message: "x".into(),
        };
        assert_eq!(code(rec), 6);
    }
}
