//! The runner: read → check → estimate → update → limit → write → record at a fixed rate.
//!
//! The loop's parts, one file each: `schedule.rs` the deadlines and the overrun (skip) policy —
//! tick k is due at `t0 + k·period`, a tick that starts a whole period or more late skips the
//! ticks it missed (counted as overruns, never caught up in a burst); `tick.rs` one tick as
//! named, timed stages, the [`TickRecord`] it fills and the [`Observer`] it tells; `report.rs`
//! the [`RunReport`] (stage timings, histograms, vent status, trace); `mod.rs` the
//! [`Runner`] tying them together. The controller always gets the measured period since the
//! previous tick. Between the controller and the sink sits the [`Supervisor`]; every way out of
//! [`Runner::run`] vents the sink — normal end, an error, a stop request, and a panic (a guard
//! vents while unwinding) — and the report says what the last vent returned. See
//! `docs/loop.md` for the stages and `docs/recording.md` for the record.

mod report;
mod schedule;
mod tick;

pub(crate) use tick::cause;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use puj_core::control::{ControllerState, Scratch, Target, TaskSpaceController};
use puj_core::{Config, Pose};

use self::report::StageHistograms;
pub use self::report::{Histogram, RunReport, STAGES, StageTiming, Trace, VentStatus};
pub use self::schedule::{Schedule, Slot};
pub use self::tick::{EventRecord, Observer, Program, TickRecord};
use self::tick::{Observing, Tick, TickTiming};
use crate::clock::Clock;
use crate::device::{Sink, Source};
use crate::error::{Error, Result};
use crate::reference::Reference;
use crate::safety::{Limits, SafetyState, Supervisor, Verdict};

/// How long and how to run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// Length of the run (s); `round(duration · rate)` ticks are due.
    pub duration_s: f64,
    /// Stop after this many ticks even if the duration is not over (replay).
    pub max_ticks: Option<u64>,
    /// Keep the per-tick [`Trace`].
    pub keep_trace: bool,
}

impl RunOptions {
    /// `duration_s` with a trace.
    pub fn for_duration(duration_s: f64) -> Self {
        Self {
            duration_s,
            max_ticks: None,
            keep_trace: true,
        }
    }
}

/// The devices of one run.
pub struct Devices<'a> {
    pub source: &'a mut dyn Source,
    pub sink: &'a mut dyn Sink,
    pub clock: &'a mut dyn Clock,
}

/// Vents its sink when dropped unless disarmed: the way out of a panic.
struct VentGuard<'a> {
    sink: &'a mut dyn Sink,
    armed: bool,
}

impl Drop for VentGuard<'_> {
    fn drop(&mut self) {
        if self.armed {
            let _ = self.sink.vent();
        }
    }
}

/// The loop of one arm: its controller, the controller's state and buffers, and the supervisor
/// limits. One runner runs one run at a time; a second `run` continues from the controller
/// state the first left.
#[derive(Debug, Clone)]
pub struct Runner {
    config: Config,
    controller: TaskSpaceController,
    state: ControllerState,
    scratch: Scratch,
    period_s: f64,
}

fn ns(d: std::time::Duration) -> u32 {
    u32::try_from(d.as_nanos()).unwrap_or(u32::MAX)
}

impl Runner {
    /// The runner of `config`: its controller, at `[controller] rate_hz`.
    pub fn new(config: &Config) -> Result<Self> {
        let controller = TaskSpaceController::from_config(config)?;
        Ok(Self::with_controller(config, controller))
    }

    /// The runner of `config` with a given controller (built from the same config).
    pub fn with_controller(config: &Config, controller: TaskSpaceController) -> Self {
        let period_s = 1.0 / controller.config().rate_hz;
        Self {
            state: controller.state(),
            scratch: controller.scratch(),
            controller,
            config: config.clone(),
            period_s,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The controller.
    pub fn controller(&self) -> &TaskSpaceController {
        &self.controller
    }

    /// The controller's state (its `pressures` are the last command it produced).
    pub fn state(&self) -> &ControllerState {
        &self.state
    }

    /// Control period (s).
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Restarts the controller from `pressures` (n × 4 Pa): what the valves hold now.
    pub fn start_from(&mut self, pressures: &[[f64; 4]]) -> Result<()> {
        self.state
            .start_from(self.controller.actuation(), pressures)
            .map_err(Error::from)
    }

    /// Replaces the controller state (e.g. one carried over from a Python controller).
    pub fn set_state(&mut self, state: ControllerState) -> Result<()> {
        if state.pressures.len() != self.controller.n_segments() {
            return Err(Error::Input {
                argument: "state".into(),
                message: format!(
                    "{} segments, the controller has {}",
                    state.pressures.len(),
                    self.controller.n_segments()
                ),
            });
        }
        self.state = state;
        Ok(())
    }

    /// Runs the loop on `devices` towards `reference` for `options.duration_s`, telling
    /// `observer` every tick and event, until the duration is over, a fault latches, or `stop`
    /// becomes true. The sink is vented on every way out. Errors are returned only for bad
    /// arguments and for an observer that fails (after venting); device and controller failures
    /// latch a fault and end the run with a report.
    pub fn run(
        &mut self,
        devices: Devices<'_>,
        reference: &mut dyn Reference,
        options: RunOptions,
        observer: Option<&mut dyn Observer>,
        stop: Option<&AtomicBool>,
    ) -> Result<RunReport> {
        self.run_with(devices, reference, None, options, observer, stop)
    }

    /// Runs `program` instead of the controller's step, like [`Runner::run`] otherwise: the
    /// same stages (the estimate too: `q_hat` is recorded), supervisor, observer and vents; the
    /// run also ends when the program says it is over. The record's target is the origin
    /// (there is none); a replay of such a recording does not reproduce its commands.
    pub fn run_program(
        &mut self,
        devices: Devices<'_>,
        program: &mut dyn Program,
        options: RunOptions,
        observer: Option<&mut dyn Observer>,
        stop: Option<&AtomicBool>,
    ) -> Result<RunReport> {
        let mut origin = Target::Position(Default::default());
        self.run_with(devices, &mut origin, Some(program), options, observer, stop)
    }

    fn run_with<'p>(
        &mut self,
        devices: Devices<'_>,
        reference: &mut dyn Reference,
        mut program: Option<&mut (dyn Program + 'p)>,
        options: RunOptions,
        observer: Option<&mut dyn Observer>,
        stop: Option<&AtomicBool>,
    ) -> Result<RunReport> {
        if !(options.duration_s.is_finite() && options.duration_s >= 0.0) {
            return Err(Error::Input {
                argument: "duration_s".into(),
                message: format!("{} must be a finite number ≥ 0", options.duration_s),
            });
        }
        let Devices {
            source,
            sink,
            clock,
        } = devices;
        let mut guard = VentGuard { sink, armed: true };
        let n = self.controller.n_segments();
        let period = self.period_s;
        let slots = (options.duration_s / period).round() as u64;
        let slots = options.max_ticks.map_or(slots, |m| slots.min(m));

        let t0 = clock.now();
        let mut schedule = Schedule::new(t0, period);
        let limits = Limits::from_config(&self.config, period);
        let mut supervisor = Supervisor::new(limits, &self.state.pressures, t0);
        let mut rec = TickRecord::new(n, false).with_q_hat(self.controller.model_dof());
        // The true frames' buffer while the source reports none (`rec.truth` holds it else).
        let mut spare_truth = vec![Pose::identity(); n + 1];
        let mut report = RunReport::new(slots, options.keep_trace);
        let mut stage_hist = StageHistograms::new();
        let mut observing = Observing::new(observer);
        let mut last_now = t0 - period;
        let mut record_ns = 0u32;
        let mut tick = 0u64;

        while schedule.next_slot() < slots {
            if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
                report.interrupted = true;
                break;
            }
            // The first tick is the start (`t0`), so that a replay, whose clock starts at the
            // first recorded tick, sees the same time since the start on every tick.
            let now = if tick == 0 { t0 } else { clock.now() };
            let slot = schedule.start(now);
            if slot.index >= slots {
                report.overruns += slot.skipped;
                break;
            }
            let lateness = slot.lateness_s;
            supervisor.begin_tick(tick);
            let overrun_fault = supervisor.overrun(now, slot.skipped);
            let dt = if tick == 0 { period } else { now - last_now };
            report.tick_started(slot.skipped, lateness, (tick > 0).then_some(dt), period);
            last_now = now;

            let mut t = Tick {
                controller: &self.controller,
                state: &mut self.state,
                scratch: &mut self.scratch,
                supervisor: &mut supervisor,
                rec: &mut rec,
                now,
                verdict: Verdict::Control,
                target: Target::Position(Default::default()),
                velocity: None,
                program: program.as_deref_mut().map(|p| (p, now - t0)),
                program_done: false,
            };
            // Stage times are differences of one mark per stage boundary.
            let marks_start = Instant::now();
            t.read(&mut *source);
            let mark_read = Instant::now();
            t.check(overrun_fault, reference, now - t0);
            let mark_check = Instant::now();
            t.estimate();
            let mark_estimate = Instant::now();
            if let Some(e) = t.update(dt) {
                report.final_error_m = e;
            }
            let mark_update = Instant::now();
            t.limit();
            let mark_limit = Instant::now();
            if t.rec.fresh && t.verdict != Verdict::Vent {
                // The tick's clock reading plus the time spent since it, minus the stamp.
                let age =
                    now + (mark_limit - marks_start).as_secs_f64() - t.rec.measurement.stamp_s;
                report
                    .input_to_write_ns
                    .saturating_record((age.max(0.0) * 1e9) as u64);
            }
            t.write(&mut *guard.sink, &mut report.vent);
            let program_done = t.program_done;
            let mark_write = Instant::now();
            let timing = TickTiming {
                tick,
                dt_s: dt,
                lateness_s: lateness,
                stages_ns: [
                    ns(mark_read - marks_start),
                    ns(mark_check - mark_read),
                    ns(mark_estimate - mark_check),
                    ns(mark_update - mark_estimate),
                    ns(mark_limit - mark_update),
                    ns(mark_write - mark_limit),
                    record_ns,
                ],
            };
            t.record(&timing, &mut *source, &mut spare_truth, &mut observing);
            // The record stage (this tick's record, truth and observer) is reported next tick.
            record_ns = ns(mark_write.elapsed());
            stage_hist.record(&timing.stages_ns);
            report.tick_done(&rec, t0, supervisor.state(), options.keep_trace);
            tick += 1;
            if supervisor.state() == SafetyState::Fault || observing.error.is_some() || program_done
            {
                break;
            }
            if schedule.next_slot() < slots {
                clock.wait_until(schedule.next_deadline_s());
            }
        }

        // ---- every way out vents ---------------------------------------------------------
        let end = clock.now();
        supervisor.begin_tick(tick);
        if report.interrupted {
            supervisor.stop(end, "stop requested (vented)");
        } else {
            supervisor.stop(end, "end of run (vented)");
        }
        if let Err(e) = tick::vent(&mut *guard.sink, &mut report.vent) {
            supervisor.fault(end, format!("vent at the end failed: {e}"));
            let _ = tick::vent(&mut *guard.sink, &mut report.vent);
        }
        guard.armed = false;
        observing.events(&supervisor);
        report.finish(tick, &stage_hist, &supervisor);
        match observing.error {
            Some(e) => Err(e),
            None => Ok(report),
        }
    }
}
