//! What both front ends (`puj.io`, `puj-ctl`) assemble around one run, written once: the
//! simulated rig of `--sim` and its defaults, the recorder of a run, and the replay of a
//! recording file. Opening the configured drivers is `puj_drivers::open_source` /
//! `puj_drivers::open_sink` (the drivers depend on this crate, not the reverse).

use std::path::Path;

use puj_core::Config;
use puj_sim::{RigOptions, SimulatedRig};

use crate::error::{Error, Result};
use crate::record::{Recorder, RecorderOptions, Recording};
use crate::replay::ReplayCheck;
use crate::runner::Runner;

/// The simulated arm of `puj run --sim`, `puj-ctl run --sim` and the emulator: 0.2 mm marker
/// noise, 10 ms latency, the default 50 ms valves, seed `seed`.
pub fn sim_rig_options(seed: u64) -> RigOptions {
    RigOptions {
        noise_m: 0.2e-3,
        latency_s: 0.01,
        seed,
        ..RigOptions::default()
    }
}

/// The simulated rig of `--sim` for `config` ([`sim_rig_options`]), and a runner that starts
/// from the pressures the rig holds.
pub fn sim_setup(config: &Config, seed: u64) -> Result<(SimulatedRig, Runner)> {
    let rig = SimulatedRig::new(config, sim_rig_options(seed))?;
    let mut runner = Runner::new(config)?;
    runner.start_from(rig.commanded())?;
    Ok((rig, runner))
}

/// The recorder of a run of `runner` into `path`: its configuration, segments and starting
/// pressures, and the simulation's truth when `truth` (a run on the simulated rig).
pub fn create_recorder(path: &Path, truth: bool, runner: &Runner) -> Result<Recorder> {
    let options = RecorderOptions {
        truth,
        start_pressures: Some(runner.state().pressures.clone()),
        q_hat_len: Some(runner.controller().model_dof()),
        ..RecorderOptions::default()
    };
    Recorder::create(
        path,
        runner.controller().n_segments(),
        &runner.config().to_toml(),
        options,
    )
}

/// What replaying a recording file found.
#[derive(Debug, Clone)]
pub struct ReplayOutcome {
    /// The replayed commands against the recorded ones.
    pub check: ReplayCheck,
    /// Whether the file was complete (summary and footer); a cut file replays up to its last
    /// complete chunk.
    pub complete: bool,
    /// Why reading stopped early, for a cut file.
    pub stop_reason: Option<String>,
}

/// Replays the recording at `path` through a runner built from its own configuration and
/// starting pressures. A file with no ticks is a [`Error::Recording`]; an invalid recorded
/// configuration is an [`Error::Input`] naming the file.
pub fn replay_file(path: &Path) -> Result<ReplayOutcome> {
    let rec = Recording::open(path)?;
    if rec.is_empty() {
        return Err(Error::Recording {
            path: path.display().to_string(),
            message: "has no ticks to replay".into(),
        });
    }
    let config = Config::from_toml(&rec.config_text).map_err(|e| Error::Input {
        argument: format!("recording {}", path.display()),
        message: format!("its configuration is invalid: {e}"),
    })?;
    let mut runner = Runner::new(&config)?;
    if let Some(p) = &rec.start_pressures {
        runner.start_from(p)?;
    }
    let (check, _) = crate::replay::check_recording(&mut runner, &rec)?;
    Ok(ReplayOutcome {
        check,
        complete: rec.complete,
        stop_reason: rec.stop_reason.clone(),
    })
}
