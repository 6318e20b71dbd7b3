//! `puj-ctl replay`: re-runs the controller of a recording (its config, its start pressures)
//! on the recorded ticks and compares every command bit for bit, as `puj replay` does.

use std::path::Path;

use puj_core::Config;
use puj_io::Runner;
use puj_io::record::Recording;
use puj_io::replay::ReplayCheck;

use crate::error::{Error, Result};

/// The outcome of a replay.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOutcome {
    pub check: ReplayCheck,
    /// Whether the file was complete (summary and footer); a cut file replays up to its last
    /// complete chunk.
    pub complete: bool,
    /// Why reading stopped early, for a cut file.
    pub stop_reason: Option<String>,
}

/// Replays the recording at `path`.
pub fn replay(path: &Path) -> Result<ReplayOutcome> {
    let rec = Recording::open(path).map_err(Error::Recording)?;
    if rec.is_empty() {
        return Err(Error::Recording(puj_io::Error::Recording {
            path: path.display().to_string(),
            message: "has no ticks to replay".into(),
        }));
    }
    let config = Config::from_toml(&rec.config_text).map_err(|e| {
        Error::Config(puj_io::Error::Recording {
            path: path.display().to_string(),
            message: format!("its configuration is invalid: {e}"),
        })
    })?;
    let mut runner = Runner::new(&config)?;
    if let Some(p) = &rec.start_pressures {
        runner.start_from(p)?;
    }
    let (check, _) = puj_io::replay::check_recording(&mut runner, &rec)?;
    Ok(ReplayOutcome {
        check,
        complete: rec.complete,
        stop_reason: rec.stop_reason.clone(),
    })
}
