//! The runner: read → check → update → limit → write → record at a fixed rate.
//!
//! Tick k is due at `t0 + k·period` on the run's [`Clock`]. A tick that starts a whole period
//! or more late skips the ticks it missed (counted as overruns, never caught up in a burst);
//! the controller always gets the measured period since the previous tick. Between the
//! controller and the sink sits the [`Supervisor`]; every way out of [`Runner::run`] vents the
//! sink — normal end, an error, a stop request, and a panic (a guard vents while unwinding).
//! See `docs/architecture.md` for the stages and `docs/recording.md` for the record.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

pub use hdrhistogram::Histogram;
use nalgebra::Vector6;
use puj_core::control::{ControllerState, Scratch, StepInfo, Target, TaskSpaceController};
use puj_core::{Config, Pose};

use crate::clock::Clock;
use crate::device::{Sink, Source};
use crate::error::{Error, Result};
pub use crate::record::TickRecord;
use crate::reference::Reference;
use crate::safety::{Event, Limits, SafetyState, Supervisor, Verdict};

/// Names of the timed stages, in order.
pub const STAGES: [&str; 6] = ["read", "check", "update", "limit", "write", "record"];

/// Receives every tick and every event of a run (the recorder, a progress display).
pub trait Observer {
    /// Called once per tick after the write.
    fn tick(&mut self, record: &TickRecord) -> Result<()>;
    /// Called once per safety transition.
    fn event(&mut self, event: &Event) -> Result<()>;
}

/// Per-tick data kept for the caller (Python's `RunReport.trace`), one entry per tick.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    /// Time since the start (s).
    pub time_s: Vec<f64>,
    /// Measured tip position (m).
    pub tip_m: Vec<[f64; 3]>,
    /// True tip position (m), where the source knows it.
    pub true_tip_m: Vec<[f64; 3]>,
    /// Target position (m).
    pub target_m: Vec<[f64; 3]>,
    /// Written command (n × 4 Pa per tick).
    pub pressures_pa: Vec<Vec<[f64; 4]>>,
    /// Safety state after the tick.
    pub state: Vec<SafetyState>,
}

/// Percentiles of one stage's wall time (ns).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTiming {
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// Ticks executed.
    pub ticks: u64,
    /// Ticks skipped because a tick started a period or more late.
    pub overruns: u64,
    /// Largest lateness of a tick start after its deadline (s).
    pub max_lateness_s: f64,
    /// Lateness of tick starts (ns).
    pub lateness_ns: Histogram<u64>,
    /// Period jitter: |measured period − nominal period| (ns).
    pub jitter_ns: Histogram<u64>,
    /// Age of each fresh measurement when the write of its command starts (ns): from its
    /// `stamp_s` (receive time on the run's clock) to the sink call, the sink's own time
    /// (e.g. the Modbus round trip) excluded.
    pub input_to_write_ns: Histogram<u64>,
    /// Wall time per stage, in the order of [`STAGES`].
    pub stages: [StageTiming; 6],
    /// Safety transitions, in order.
    pub events: Vec<Event>,
    /// The supervisor's final state.
    pub final_state: SafetyState,
    /// The cause of a latched fault, if one ended the run.
    pub fault: Option<String>,
    /// Whether the run was stopped by a stop request.
    pub interrupted: bool,
    /// Distance of the measured tip from the target at the last controlled tick (m).
    pub final_error_m: f64,
    /// Distance of the true tip from the target at the end (m), where the source knows it.
    pub final_true_error_m: Option<f64>,
    /// Per-tick data, if kept.
    pub trace: Trace,
}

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

fn histogram() -> Histogram<u64> {
    // 1 ns … 1000 s at 3 significant digits; bounds are valid, so this cannot fail.
    Histogram::new_with_bounds(1, 1_000_000_000_000, 3)
        .unwrap_or_else(|_| Histogram::new(3).unwrap())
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
        mut observer: Option<&mut dyn Observer>,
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
        let limits = Limits::from_config(&self.config, period);
        let mut supervisor = Supervisor::new(limits, &self.state.pressures, t0);
        let mut rec = TickRecord::new(n, false);
        // The true frames' buffer while the source reports none (`rec.truth` holds it else).
        let mut spare_truth = vec![Pose::identity(); n + 1];
        let mut events_seen = 0;
        let mut report = RunReport {
            ticks: 0,
            overruns: 0,
            max_lateness_s: 0.0,
            lateness_ns: histogram(),
            jitter_ns: histogram(),
            input_to_write_ns: histogram(),
            stages: [StageTiming::default(); 6],
            events: Vec::new(),
            final_state: SafetyState::Run,
            fault: None,
            interrupted: false,
            final_error_m: f64::NAN,
            final_true_error_m: None,
            trace: Trace::default(),
        };
        if options.keep_trace {
            let cap = slots.min(10_000_000) as usize;
            report.trace.time_s.reserve(cap);
            report.trace.tip_m.reserve(cap);
            report.trace.target_m.reserve(cap);
            report.trace.pressures_pa.reserve(cap);
            report.trace.state.reserve(cap);
        }
        let mut stage_hist: Vec<Histogram<u64>> = (0..6).map(|_| histogram()).collect();
        let mut last_now = t0 - period;
        let mut record_ns = 0u32;
        let mut slot = 0u64;
        let mut tick = 0u64;
        let mut observer_error = None;

        while slot < slots {
            if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
                report.interrupted = true;
                break;
            }
            // The first tick is the start (`t0`), so that a replay, whose clock starts at the
            // first recorded tick, sees the same time since the start on every tick.
            let mut now = if tick == 0 { t0 } else { clock.now() };
            let mut deadline = t0 + slot as f64 * period;
            let mut lateness = now - deadline;
            let skipped = if lateness >= period {
                (lateness / period).floor() as u64
            } else {
                0
            };
            if skipped > 0 {
                report.overruns += skipped;
                slot += skipped;
                if slot >= slots {
                    break;
                }
                deadline += skipped as f64 * period;
                lateness = now - deadline;
            }
            supervisor.begin_tick(tick);
            let overrun_fault = supervisor.overrun(now, skipped);
            report.max_lateness_s = report.max_lateness_s.max(lateness);
            report
                .lateness_ns
                .saturating_record((lateness.max(0.0) * 1e9) as u64);
            let dt = if tick == 0 { period } else { now - last_now };
            if tick > 0 {
                report
                    .jitter_ns
                    .saturating_record(((dt - period).abs() * 1e9) as u64);
            }
            last_now = now;

            // Stage times are differences of one mark per stage boundary.
            let marks_start = Instant::now();

            // ---- read ----------------------------------------------------------------
            rec.fresh = match source.read(&mut rec.measurement) {
                Ok(f) => f,
                Err(e) => {
                    supervisor.fault(now, format!("source failed: {e}"));
                    false
                }
            };
            let mark_read = Instant::now();

            // ---- check ---------------------------------------------------------------
            let mut verdict = if overrun_fault {
                Verdict::Vent
            } else {
                supervisor.assess(now, &rec.measurement)
            };
            let (target, velocity) = match reference.at(now - t0) {
                Ok(r) => r,
                Err(e) => {
                    supervisor.fault(now, format!("reference failed: {e}"));
                    verdict = Verdict::Vent;
                    (Target::Position(rec.target.translation.vector), None)
                }
            };
            let mark_check = Instant::now();

            // ---- update --------------------------------------------------------------
            rec.controller_ran = false;
            rec.step = StepInfo::default();
            if verdict == Verdict::Control && supervisor.state() != SafetyState::Fault {
                match self.controller.update(
                    &mut self.state,
                    &mut self.scratch,
                    &rec.measurement.frames,
                    &target,
                    velocity.as_ref(),
                    dt,
                ) {
                    Ok(info) => {
                        rec.controller_ran = true;
                        rec.step = info;
                        report.final_error_m = info.position_error_m;
                    }
                    Err(e) => {
                        supervisor.fault(now, format!("controller rejected the tick: {e}"));
                        verdict = Verdict::Vent;
                    }
                }
            } else if supervisor.state() == SafetyState::Fault {
                verdict = Verdict::Vent;
            }
            let mark_update = Instant::now();

            // ---- limit ---------------------------------------------------------------
            if rec.controller_ran {
                rec.command_raw.copy_from_slice(&self.state.pressures);
                let (v, _) = supervisor.limit(now, &self.state.pressures, &mut rec.command);
                verdict = v;
            } else {
                rec.command_raw.iter_mut().for_each(|p| *p = [f64::NAN; 4]);
            }
            let mark_limit = Instant::now();

            // ---- write ---------------------------------------------------------------
            if rec.fresh && verdict != Verdict::Vent {
                // The tick's clock reading plus the time spent since it, minus the stamp.
                let age = now + (mark_limit - marks_start).as_secs_f64() - rec.measurement.stamp_s;
                report
                    .input_to_write_ns
                    .saturating_record((age.max(0.0) * 1e9) as u64);
            }
            match verdict {
                Verdict::Control | Verdict::Hold => {
                    if verdict == Verdict::Hold {
                        rec.command.copy_from_slice(supervisor.last_command());
                        supervisor.held(now);
                    }
                    if let Err(e) = guard.sink.write(&rec.command) {
                        supervisor.fault(now, format!("sink failed: {e}"));
                        verdict = Verdict::Vent;
                    }
                }
                Verdict::Vent => {}
            }
            if verdict == Verdict::Vent {
                rec.command.iter_mut().for_each(|p| *p = [0.0; 4]);
                if let Err(e) = guard.sink.vent() {
                    // Try once more; the fault is latched either way.
                    supervisor.fault(now, format!("vent failed: {e}"));
                    let _ = guard.sink.vent();
                }
                supervisor.vented(now);
            }
            let mark_write = Instant::now();

            // ---- record --------------------------------------------------------------
            rec.tick = tick;
            rec.now_s = now;
            rec.dt_s = dt;
            rec.lateness_s = lateness;
            let (target_pose, is_pose) = match target {
                Target::Position(p) => (Pose::from_parts(p.into(), Default::default()), false),
                Target::Pose(p) => (p, true),
            };
            rec.target = target_pose;
            rec.target_is_pose = is_pose;
            rec.target_velocity =
                velocity.map(|v: Vector6<f64>| [v[0], v[1], v[2], v[3], v[4], v[5]]);
            rec.safety_state = supervisor.state() as u8;
            rec.timings_ns = [
                ns(mark_read - marks_start),
                ns(mark_check - mark_read),
                ns(mark_update - mark_check),
                ns(mark_limit - mark_update),
                ns(mark_write - mark_limit),
                record_ns,
            ];
            // One buffer moves between the record and `spare_truth`: no allocation per tick.
            let mut buf = rec
                .truth
                .take()
                .unwrap_or_else(|| std::mem::take(&mut spare_truth));
            if source.truth(&mut buf) {
                rec.truth = Some(buf);
            } else {
                spare_truth = buf;
            }
            if let Some(obs) = observer.as_deref_mut() {
                for e in &supervisor.events()[events_seen..] {
                    if let Err(err) = obs.event(e) {
                        observer_error.get_or_insert(err);
                    }
                }
                if let Err(err) = obs.tick(&rec) {
                    observer_error.get_or_insert(err);
                }
            }
            events_seen = supervisor.events().len();
            // The record stage (this tick's record, truth and observer) is reported next tick.
            record_ns = ns(mark_write.elapsed());
            for (h, v) in stage_hist.iter_mut().zip(rec.timings_ns) {
                h.saturating_record(u64::from(v.max(1)));
            }
            if options.keep_trace {
                let tr = &mut report.trace;
                tr.time_s.push(now - t0);
                let tip = rec.measurement.frames[n].translation.vector;
                tr.tip_m.push([tip.x, tip.y, tip.z]);
                if let Some(t) = &rec.truth {
                    let p = t[n].translation.vector;
                    tr.true_tip_m.push([p.x, p.y, p.z]);
                }
                let p = rec.target.translation.vector;
                tr.target_m.push([p.x, p.y, p.z]);
                tr.pressures_pa.push(rec.command.clone());
                tr.state.push(supervisor.state());
            }
            if let Some(t) = &rec.truth {
                report.final_true_error_m =
                    Some((t[n].translation.vector - rec.target.translation.vector).norm());
            }
            tick += 1;
            slot += 1;
            if supervisor.state() == SafetyState::Fault || observer_error.is_some() {
                break;
            }
            if slot < slots {
                now = t0 + slot as f64 * period;
                clock.wait_until(now);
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
        if let Err(e) = guard.sink.vent() {
            supervisor.fault(end, format!("vent at the end failed: {e}"));
            let _ = guard.sink.vent();
        }
        guard.armed = false;
        if let Some(obs) = observer {
            for e in &supervisor.events()[events_seen..] {
                if let Err(err) = obs.event(e) {
                    observer_error.get_or_insert(err);
                }
            }
        }
        for (s, h) in report.stages.iter_mut().zip(&stage_hist) {
            *s = StageTiming {
                p50_ns: h.value_at_quantile(0.5),
                p99_ns: h.value_at_quantile(0.99),
                max_ns: h.max(),
            };
        }
        report.ticks = tick;
        report.final_state = supervisor.state();
        report.fault = supervisor
            .events()
            .iter()
            .rev()
            .find(|e| e.to == SafetyState::Fault)
            .map(|e| e.cause.clone());
        report.events = supervisor.events().to_vec();
        match observer_error {
            Some(e) => Err(e),
            None => Ok(report),
        }
    }
}
