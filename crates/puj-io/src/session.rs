//! What both front ends (`puj.io`, `puj-ctl`) assemble around one run, written once: the
//! simulated rig of `--sim` and its defaults, the recorder of a run, the live view of a run,
//! the run with its observers ([`run`]), and the replay of a recording file. Opening the configured drivers is `puj_drivers::open_source` /
//! `puj_drivers::open_sink` (the drivers depend on this crate, not the reverse).

use std::path::Path;
use std::sync::atomic::AtomicBool;

use puj_core::Config;
use puj_sim::{RigOptions, SimulatedRig};

use crate::error::{Error, Result};
#[cfg(feature = "live")]
use crate::live::{LiveOptions, LiveView};
use crate::record::{Recorder, RecorderOptions, Recording};
use crate::reference::Reference;
use crate::replay::ReplayCheck;
use crate::runner::{Devices, Observer, RunOptions, RunReport, Runner, TickRecord};
use crate::safety::Event;

/// The frame rate of the simulated rig's cameras (Hz): a common camera rate, and
/// `puj emulate`'s default. A loop at 20 Hz then reads a capture 10 ms + up to one frame old.
pub const SIM_CAPTURE_HZ: f64 = 120.0;

/// The simulated arm of `puj run --sim`, `puj-ctl run --sim` and the emulator: 0.2 mm marker
/// noise, cameras at 120 Hz with 10 ms latency, the default 50 ms valves, seed `seed`.
pub fn sim_rig_options(seed: u64) -> RigOptions {
    RigOptions {
        noise_m: 0.2e-3,
        latency_s: 0.01,
        capture_hz: SIM_CAPTURE_HZ,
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

/// The live view of a run of `runner` (its segments and estimate), with the simulation's true
/// frames when `truth`, served as `options` say.
#[cfg(feature = "live")]
pub fn start_live(runner: &Runner, truth: bool, options: &LiveOptions) -> Result<LiveView> {
    let controller = runner.controller();
    LiveView::start(
        controller.n_segments(),
        truth,
        controller.model_dof(),
        options,
    )
}

/// Who watches a run, each if present: the recorder, the live view and one more observer
/// (Python's progress callback). It is the loop's one [`Observer`], telling each in this order;
/// the first error ends the run.
#[derive(Default)]
pub struct Observed<'a> {
    pub recorder: Option<&'a mut dyn Observer>,
    #[cfg(feature = "live")]
    pub view: Option<&'a mut LiveView>,
    pub other: Option<&'a mut dyn Observer>,
}

impl Observed<'_> {
    /// Calls `f` on each observer present, in order, until one fails.
    fn each(&mut self, mut f: impl FnMut(&mut dyn Observer) -> Result<()>) -> Result<()> {
        if let Some(r) = self.recorder.as_deref_mut() {
            f(r)?;
        }
        #[cfg(feature = "live")]
        if let Some(v) = self.view.as_deref_mut() {
            f(v)?;
        }
        if let Some(o) = self.other.as_deref_mut() {
            f(o)?;
        }
        Ok(())
    }

    fn is_empty(&self) -> bool {
        #[cfg(feature = "live")]
        let view = self.view.is_some();
        #[cfg(not(feature = "live"))]
        let view = false;
        self.recorder.is_none() && !view && self.other.is_none()
    }
}

impl Observer for Observed<'_> {
    fn tick(&mut self, record: &TickRecord) -> Result<()> {
        self.each(|o| o.tick(record))
    }

    fn event(&mut self, event: &Event) -> Result<()> {
        self.each(|o| o.event(event))
    }
}

/// Runs `runner` ([`Runner::run`]) with `observed` watching every tick and event; the report
/// counts what the live view dropped during this run ([`RunReport::live_dropped`]).
pub fn run(
    runner: &mut Runner,
    devices: Devices<'_>,
    reference: &mut dyn Reference,
    options: RunOptions,
    mut observed: Observed<'_>,
    stop: Option<&AtomicBool>,
) -> Result<RunReport> {
    #[cfg(feature = "live")]
    let dropped_before = observed.view.as_deref().map(LiveView::dropped);
    let observer = (!observed.is_empty()).then_some(&mut observed as &mut dyn Observer);
    #[allow(unused_mut)]
    let mut report = runner.run(devices, reference, options, observer, stop)?;
    #[cfg(feature = "live")]
    {
        report.live_dropped = observed
            .view
            .as_deref()
            .zip(dropped_before)
            .map(|(v, before)| v.dropped() - before);
    }
    Ok(report)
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

#[cfg(all(test, feature = "live"))]
mod tests {
    use super::*;
    use crate::device::Shared;
    use puj_core::control::Target;

    #[derive(Default)]
    struct Count {
        ticks: u64,
        events: usize,
    }

    impl Observer for Count {
        fn tick(&mut self, _: &TickRecord) -> Result<()> {
            self.ticks += 1;
            Ok(())
        }

        fn event(&mut self, _: &Event) -> Result<()> {
            self.events += 1;
            Ok(())
        }
    }

    /// Every observer sees every tick and event, and the report counts what the live view
    /// dropped in that run only: a view whose drain sleeps (1 s) and whose queue holds 4
    /// ticks drops the rest of the first run and all of the second.
    #[test]
    fn a_run_tells_each_observer_and_counts_the_views_drops_of_that_run() {
        let config = Config::paper_arm();
        let (rig, mut runner) = sim_setup(&config, 0).unwrap();
        let rig = Shared::new(rig);
        let options = LiveOptions {
            port: 0,
            queue_ticks: 4,
            poll_interval_s: 1.0,
            ..LiveOptions::default()
        };
        let mut view = start_live(&runner, true, &options).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(20)); // the drain's first pass
        let mut count = Count::default();
        let mut queued = 4;
        let mut seen = (0, 0);
        for _ in 0..2 {
            let (mut source, mut sink, mut clock) = (rig.clone(), rig.clone(), rig.clone());
            let mut target = Target::Position(nalgebra::Vector3::new(0.03, -0.01, 0.585));
            let report = run(
                &mut runner,
                Devices {
                    source: &mut source,
                    sink: &mut sink,
                    clock: &mut clock,
                },
                &mut target,
                RunOptions::for_duration(1.0),
                Observed {
                    view: Some(&mut view),
                    other: Some(&mut count),
                    ..Observed::default()
                },
                None,
            )
            .unwrap();
            assert_eq!(report.ticks, 20);
            seen = (seen.0 + report.ticks, seen.1 + report.events.len());
            assert_eq!((count.ticks, count.events), seen);
            let sent = report.ticks + report.events.len() as u64;
            assert_eq!(report.live_dropped, Some(sent - queued));
            queued = 0;
        }
        // Without a view, nothing is counted.
        let (mut source, mut sink, mut clock) = (rig.clone(), rig.clone(), rig.clone());
        let report = run(
            &mut runner,
            Devices {
                source: &mut source,
                sink: &mut sink,
                clock: &mut clock,
            },
            &mut Target::Position(nalgebra::Vector3::new(0.03, -0.01, 0.585)),
            RunOptions::for_duration(0.1),
            Observed::default(),
            None,
        )
        .unwrap();
        assert_eq!((report.ticks, report.live_dropped), (2, None));
    }
}
