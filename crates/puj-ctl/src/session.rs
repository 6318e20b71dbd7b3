//! One run of `puj-ctl run`: the devices (the simulated rig of `puj run --sim`, or the
//! configured drivers), the recorder, the real-time steps, and the shared loop
//! ([`puj_io::Runner::run`]) between them. The binary's `main` only parses arguments and prints;
//! everything it runs is here, so tests (and benchmarks) call the same code with devices of
//! their own.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use puj_core::Config;
use puj_core::config::mocap::MocapBackend;
use puj_drivers::natnet::NatNetSource;
use puj_io::clock::WallClock;
use puj_io::live::LiveView;
use puj_io::runner::{Devices, EventRecord, Observer, RunOptions, RunReport, Runner};
use puj_io::session::Observed;
use puj_io::{Sink, Source};

use crate::error::{Error, Result};
use crate::live::{LiveTarget, TargetStats};
use crate::realtime::{RealtimeOptions, RealtimeReport, ThreadUsage};

pub use puj_io::session::{sim_setup, start_live};

/// The drivers of `config`: the `[mocap]` source (NatNet) and the `[valves]` sink, connected.
/// The valves open first; a source that then fails drops (and vents) them.
pub fn open_drivers(config: &Config) -> Result<(Box<dyn Source + Send>, Box<dyn Sink + Send>)> {
    let backend = config.mocap.backend;
    if backend != MocapBackend::Natnet {
        return Err(Error::from(puj_io::Error::Input {
            argument: "mocap.backend".into(),
            message: match backend {
                MocapBackend::None => "\"none\": a run on the arm needs backend = \"natnet\" (or use --sim for the simulated arm)".into(),
                other => format!("{other:?} is read by the Python package only (puj run); puj-ctl reads backend = \"natnet\""),
            },
        }));
    }
    let sink = puj_drivers::open_sink(config)?;
    let source = puj_drivers::open_source(config)?;
    Ok((source, sink))
}

/// The NatNet source of `config`'s `[mocap]` section, connected.
pub(crate) fn open_natnet(config: &Config) -> Result<NatNetSource> {
    Ok(NatNetSource::from_config(&config.mocap)?)
}

/// Where and how to record.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordTo {
    /// The MCAP file (created or truncated).
    pub path: PathBuf,
    /// Whether the source knows the true frames (the simulated rig).
    pub truth: bool,
}

/// How to run.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopOptions {
    /// Length of the run (s).
    pub duration_s: f64,
    /// Record to this file.
    pub record: Option<RecordTo>,
    /// Apply these real-time steps to the loop's thread before the first tick.
    pub realtime: Option<RealtimeOptions>,
    /// How the clock in the devices waits between ticks (`--wait`), for the summary; `None`
    /// on simulated time.
    pub wait: Option<WallClock>,
}

/// What a run did: the loop's report, the run-time target counts, what `--realtime` achieved.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub report: RunReport,
    pub targets: TargetStats,
    pub realtime: Option<RealtimeReport>,
    /// How the loop waited between ticks (`None`: simulated time).
    pub wait: Option<WallClock>,
    /// The loop thread's CPU time and context switches over the run (`None` off Linux).
    pub loop_usage: Option<ThreadUsage>,
    /// Wall time of the run (s), from the first tick to the vent.
    pub wall_s: f64,
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// The recording, if one was made.
    pub recorded: Option<PathBuf>,
    /// Time of the end of the run on the run's clock (s).
    pub end_s: f64,
}

/// Name of the summary event (the last event of a recording; its cause is this prefix and the
/// summary as JSON, see `docs/puj-ctl.md`).
pub const SUMMARY_EVENT: &str = "puj-ctl summary ";

/// Runs `runner` on `devices` towards `reference` as `puj-ctl run` does: creates the
/// recorder, applies `--realtime`, runs the shared loop until the duration is over, a fault
/// latches or `stop` is set (every way out vents), then records the summary as the last event
/// and finishes the file. Per tick nothing is allocated (the loop keeps no trace).
pub fn execute(
    runner: &mut Runner,
    devices: Devices<'_>,
    reference: &mut LiveTarget,
    options: &LoopOptions,
    stop: Option<&AtomicBool>,
) -> Result<Outcome> {
    execute_with_view(runner, devices, reference, options, None, stop)
}

/// [`execute`] with the live view (`--live`) observing every tick and event beside the
/// recorder; the report counts what the view dropped ([`RunReport::live_dropped`]).
pub fn execute_with_view(
    runner: &mut Runner,
    devices: Devices<'_>,
    reference: &mut LiveTarget,
    options: &LoopOptions,
    view: Option<&mut LiveView>,
    stop: Option<&AtomicBool>,
) -> Result<Outcome> {
    let mut recorder = match &options.record {
        Some(r) => Some(puj_io::session::create_recorder(&r.path, r.truth, runner)?),
        None => None,
    };
    let observed = Observed {
        recorder: recorder.as_mut().map(|r| r as &mut dyn Observer),
        view,
        other: None,
    };
    let realtime = options.realtime.as_ref().map(crate::realtime::apply);
    let usage0 = ThreadUsage::now();
    let wall0 = std::time::Instant::now();
    let result = puj_io::session::run(
        runner,
        devices,
        reference,
        RunOptions {
            duration_s: options.duration_s,
            max_ticks: None,
            keep_trace: false,
        },
        observed,
        stop,
    );
    let wall_s = wall0.elapsed().as_secs_f64();
    let loop_usage = ThreadUsage::now().zip(usage0).map(|(b, a)| b.since(&a));
    let report = match result {
        Ok(r) => r,
        Err(e) => {
            // The loop vented; keep what was recorded.
            if let Some(r) = recorder {
                let _ = r.finish();
            }
            return Err(e.into());
        }
    };
    let end_s = report.events.last().map_or(f64::NAN, |e| e.now_s);
    let mut outcome = Outcome {
        report,
        targets: reference.stats(),
        realtime,
        wait: options.wait,
        loop_usage,
        wall_s,
        rate_hz: 1.0 / runner.period_s(),
        recorded: options.record.as_ref().map(|r| r.path.clone()),
        end_s,
    };
    if let Some(mut r) = recorder {
        let state = outcome.report.final_state as u8;
        r.record_event(&EventRecord {
            tick: outcome.report.ticks,
            now_s: end_s,
            from: state,
            to: state,
            cause: format!("{SUMMARY_EVENT}{}", crate::summary::json(&outcome)),
        })?;
        r.finish()?;
    }
    outcome.targets = reference.stats();
    Ok(outcome)
}
