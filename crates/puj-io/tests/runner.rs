//! The runner on the simulated rig and on scripted devices with a mock clock.

use std::panic::{AssertUnwindSafe, catch_unwind};

use nalgebra::Vector3;
use puj_core::control::Target;
use puj_core::{Arm, Config, Pose};
use puj_io::Clock;
use puj_io::clock::ManualClock;
use puj_io::device::{NullSink, Shared, Sink, Source};
use puj_io::runner::{Devices, RunOptions, RunReport, Runner};
use puj_io::{Error, Measurement, Result, SafetyState};
use puj_sim::{RigOptions, SimulatedRig};

/// Runs `runner` for `duration_s` on the devices towards `target`, with a trace, no observer.
fn run_for(
    runner: &mut Runner,
    source: &mut dyn Source,
    sink: &mut dyn Sink,
    clock: &mut dyn Clock,
    target: &mut Target,
    duration_s: f64,
) -> Result<RunReport> {
    runner.run(
        Devices {
            source,
            sink,
            clock,
        },
        target,
        RunOptions::for_duration(duration_s),
        None,
        None,
    )
}

fn rest_frames(config: &Config) -> Vec<Pose> {
    let arm = Arm::from_config(config).unwrap();
    let mut frames = vec![Pose::identity(); arm.n_segments() + 1];
    arm.forward_into(&arm.rest_configuration(), &mut frames)
        .unwrap();
    frames
}

/// Fresh rest-pose frames stamped with the clock's time until `stop_after_s`, then nothing new;
/// NaN frames from `nan_after_s`.
struct ScriptedArm {
    clock: Shared<ManualClock>,
    frames: Vec<Pose>,
    stop_after_s: f64,
    nan_after_s: f64,
    seq: u64,
}

impl Source for ScriptedArm {
    fn read(&mut self, out: &mut Measurement) -> Result<bool> {
        let now = self.clock.lock().now_s;
        if now > self.stop_after_s + 1e-9 {
            return Ok(false);
        }
        self.seq += 1;
        out.stamp_s = now;
        out.seq = self.seq;
        out.frames.copy_from_slice(&self.frames);
        if now > self.nan_after_s + 1e-9 {
            out.frames[2].translation.vector.x = f64::NAN;
        }
        out.valid.iter_mut().for_each(|v| *v = true);
        Ok(true)
    }
}

fn scripted(
    config: &Config,
    stop_after_s: f64,
    nan_after_s: f64,
) -> (ScriptedArm, Shared<ManualClock>) {
    let clock = Shared::new(ManualClock::at(100.0));
    let arm = ScriptedArm {
        clock: clock.clone(),
        frames: rest_frames(config),
        stop_after_s: 100.0 + stop_after_s,
        nan_after_s: 100.0 + nan_after_s,
        seq: 0,
    };
    (arm, clock)
}

/// A fresh runner of `config` on a [`scripted`] arm (`(stop_after_s, nan_after_s)`) whose
/// waits end `lateness_s` late, writing to `sink`, towards `target` for `duration_s`.
fn run_scripted(
    config: &Config,
    (stop_after_s, nan_after_s): (f64, f64),
    lateness_s: f64,
    sink: &mut NullSink,
    target: Vector3<f64>,
    duration_s: f64,
) -> RunReport {
    let (mut source, clock) = scripted(config, stop_after_s, nan_after_s);
    clock.lock().lateness_s = lateness_s;
    let mut clk = clock.clone();
    let mut runner = Runner::new(config).unwrap();
    let mut target = Target::Position(target);
    run_for(
        &mut runner,
        &mut source,
        sink,
        &mut clk,
        &mut target,
        duration_s,
    )
    .unwrap()
}

/// A fresh runner of `config` on a simulated rig with `options` (source, sink and clock),
/// towards `target` for `duration_s`: the report and the rig.
fn run_on_rig(
    config: &Config,
    options: RigOptions,
    mut target: Target,
    duration_s: f64,
) -> (RunReport, Shared<SimulatedRig>) {
    let rig = Shared::new(SimulatedRig::new(config, options).unwrap());
    let (mut source, mut sink, mut clock) = (rig.clone(), rig.clone(), rig.clone());
    let mut runner = Runner::new(config).unwrap();
    let report = run_for(
        &mut runner,
        &mut source,
        &mut sink,
        &mut clock,
        &mut target,
        duration_s,
    )
    .unwrap();
    (report, rig)
}

#[test]
fn converges_on_the_simulated_rig() {
    let config = Config::paper_arm();
    // A reachable target: the tip of the static equilibrium under a known set of pressures.
    let mut sim = puj_sim::SoftArmSim::from_config(&config).unwrap();
    let loads = sim.loads();
    let goal = sim
        .solve_static(&[[6.0e4, 1.0e4, 7.0e4, 0.0]; 4], &loads)
        .unwrap();
    let goal = goal.frames[4].translation.vector;
    let (report, rig) = run_on_rig(
        &config,
        RigOptions {
            noise_m: 0.2e-3,
            latency_s: 0.01,
            seed: 3,
            ..RigOptions::default()
        },
        Target::Position(goal),
        8.0,
    );
    assert_eq!(report.ticks, 160);
    assert_eq!(report.overruns, 0);
    let e = report.final_true_error_m.unwrap();
    assert!(e < 2e-3, "final error {e} m");
    assert_eq!(report.final_state, SafetyState::Stopped);
    assert_eq!(rig.lock().commanded(), &[[0.0; 4]; 4], "vented at the end");
}

/// The run of `puj run --sim --target 0.1,0,0.55 --duration 8` (the rig of `puj run --sim`:
/// 0.2 mm marker noise, 10 ms latency, seed 0) with eq. (7) as printed
/// (`controller.axial_coupling = false`). The target needs an S-shaped arm with a chamber near
/// its limit in three segments, so the solve must slide along the pressure limits
/// (`docs/math.md`, "Controller" step 4); it converges to below 10 mm in 8 s and 1 mm in 12 s.
/// With the coupling (the default) the same run stops ≈ 50 mm short: the lengthening the
/// bending pressures bring cancels the curl that would shorten the arm, a local minimum of the
/// step (`docs/math.md`, "Actuation").
#[test]
fn the_run_of_the_quick_start_converges() {
    let config = Config::paper_arm()
        .merged("[controller]\naxial_coupling = false\n")
        .unwrap();
    for (duration_s, bound_m) in [(8.0, 10e-3), (12.0, 1e-3)] {
        let (report, _) = run_on_rig(
            &config,
            RigOptions {
                noise_m: 0.2e-3,
                latency_s: 0.01,
                seed: 0,
                ..RigOptions::default()
            },
            Target::Position(Vector3::new(0.1, 0.0, 0.55)),
            duration_s,
        );
        let e = report.final_true_error_m.unwrap();
        assert!(e < bound_m, "after {duration_s} s: {e} m");
        assert_eq!(report.final_state, SafetyState::Stopped);
    }
}

#[test]
fn a_source_that_stops_holds_then_vents_within_hold_s_plus_two_periods() {
    let config = Config::paper_arm();
    let mut sink = NullSink::default();
    let report = run_scripted(
        &config,
        (1.0, f64::INFINITY),
        0.0,
        &mut sink,
        Vector3::new(0.0, 0.0, 0.6),
        3.0,
    );
    let to: Vec<_> = report.events.iter().map(|e| e.to).collect();
    assert_eq!(to, [SafetyState::Hold, SafetyState::Fault]);
    let period = 1.0 / config.controller.rate_hz;
    let first_missing = 100.0 + 1.0 + period;
    let vent = report.events[1].now_s;
    assert!(
        vent - first_missing <= config.safety.hold_s + 2.0 * period + 1e-9,
        "vented {:.3} s after the first missing measurement",
        vent - first_missing
    );
    assert!(report.fault.unwrap().contains("stale"));
    assert_eq!(sink.last, vec![[0.0; 4]; 4]);
    assert!(sink.vents >= 1);
}

#[test]
fn nan_frames_vent_and_latch() {
    let config = Config::paper_arm();
    let mut sink = NullSink::default();
    let report = run_scripted(
        &config,
        (f64::INFINITY, 0.5),
        0.0,
        &mut sink,
        Vector3::new(0.05, 0.0, 0.58),
        2.0,
    );
    assert_eq!(report.final_state, SafetyState::Fault);
    let cause = report.fault.unwrap();
    assert!(cause.contains("not finite"), "{cause}");
    assert!(
        report.ticks < 13,
        "stopped at the fault, after {} ticks",
        report.ticks
    );
    assert_eq!(sink.last, vec![[0.0; 4]; 4]);
}

#[test]
fn a_failing_sink_vents_with_a_clear_cause() {
    let config = Config::paper_arm();
    let mut sink = NullSink {
        fail_writes: Some("connection reset by peer".into()),
        ..NullSink::default()
    };
    let report = run_scripted(
        &config,
        (f64::INFINITY, f64::INFINITY),
        0.0,
        &mut sink,
        Vector3::new(0.05, 0.0, 0.58),
        1.0,
    );
    let cause = report.fault.unwrap();
    assert!(
        cause.contains("sink failed") && cause.contains("connection reset"),
        "{cause}"
    );
    assert_eq!(report.ticks, 1);
    assert!(sink.vents >= 1);
}

#[test]
fn overruns_are_skipped_and_counted_not_caught_up() {
    let config = Config::paper_arm();
    let mut sink = NullSink::default();
    let period = 1.0 / config.controller.rate_hz;
    let config = config
        .merged("[safety]\nmax_overrun_streak = 1000\n")
        .unwrap();
    // Every wait lands 1.5 periods late: each tick skips one slot.
    let report = run_scripted(
        &config,
        (f64::INFINITY, f64::INFINITY),
        1.5 * period,
        &mut sink,
        Vector3::new(0.0, 0.0, 0.6),
        2.0,
    );
    // 40 slots; tick 0 on time, then every wait ends 1.5 periods late and skips one slot.
    assert_eq!((report.ticks, report.overruns), (20, 20));
    assert!((report.max_lateness_s - 0.5 * period).abs() < 1e-9);
    assert_eq!(report.final_state, SafetyState::Stopped);
}

#[test]
fn an_overrun_streak_latches_a_fault() {
    let config = Config::paper_arm();
    let mut sink = NullSink::default();
    let report = run_scripted(
        &config,
        (f64::INFINITY, f64::INFINITY),
        1.5 / config.controller.rate_hz,
        &mut sink,
        Vector3::new(0.0, 0.0, 0.6),
        5.0,
    );
    assert_eq!(report.final_state, SafetyState::Fault);
    assert_eq!(
        report.ticks,
        1 + u64::from(config.safety.max_overrun_streak)
    );
    assert!(report.fault.unwrap().contains("overruns in a row"));
}

struct PanickingSource;

impl Source for PanickingSource {
    fn read(&mut self, _out: &mut Measurement) -> Result<bool> {
        panic!("driver bug");
    }
}

#[test]
fn a_panic_inside_the_loop_still_vents() {
    let config = Config::paper_arm();
    let sink = Shared::new(NullSink::default());
    let mut s = sink.clone();
    s.write(&[[1.0e4; 4]; 4]).unwrap();
    let r = catch_unwind(AssertUnwindSafe(|| {
        let mut runner = Runner::new(&config).unwrap();
        let mut clock = ManualClock::at(0.0);
        let mut target = Target::Position(Vector3::new(0.0, 0.0, 0.6));
        let _ = runner.run(
            Devices {
                source: &mut PanickingSource,
                sink: &mut s,
                clock: &mut clock,
            },
            &mut target,
            RunOptions::for_duration(1.0),
            None,
            None,
        );
    }));
    assert!(r.is_err());
    let sink = sink.lock();
    assert_eq!((sink.vents, sink.last[0]), (1, [0.0; 4]));
}

#[test]
fn bad_duration_is_an_error_naming_it() {
    let config = Config::paper_arm();
    let mut runner = Runner::new(&config).unwrap();
    let (mut source, clock) = scripted(&config, 1.0, 1.0);
    let mut clk = clock.clone();
    let mut sink = NullSink::default();
    let e = runner
        .run(
            Devices {
                source: &mut source,
                sink: &mut sink,
                clock: &mut clk,
            },
            &mut Target::Position(Vector3::zeros()),
            RunOptions::for_duration(f64::NAN),
            None,
            None,
        )
        .unwrap_err();
    assert!(
        matches!(e, Error::Input { .. }) && e.to_string().contains("duration_s"),
        "{e}"
    );
}

/// Rest-pose frames at `rate_hz` on the clock, as a motion-capture stream delivers them: frame
/// 0 arrives at `t0`, frame k at `t0 + 0.1 ms + k / rate_hz` plus a delay of up to 1 ms (pseudo-random, the
/// network and the camera's own phase), stamped with its arrival time (`ahead_s` in the future),
/// until `stop_after_s`. A read returns the newest frame that has arrived.
struct PeriodicSource {
    clock: Shared<ManualClock>,
    frames: Vec<Pose>,
    interval_s: f64,
    next_s: f64,
    stop_after_s: f64,
    ahead_s: f64,
    seq: u64,
    /// State of the delay generator (an LCG).
    lcg: u64,
    /// Arrival time of the next frame (s).
    arrival_s: f64,
    /// Arrival time of the newest frame delivered (s).
    delivered_s: f64,
}

impl PeriodicSource {
    fn new(config: &Config, clock: &Shared<ManualClock>, rate_hz: f64, stop_after_s: f64) -> Self {
        let t0 = clock.lock().now_s;
        Self {
            clock: clock.clone(),
            frames: rest_frames(config),
            interval_s: 1.0 / rate_hz,
            next_s: t0 + 1e-4,
            stop_after_s: t0 + stop_after_s,
            ahead_s: 0.0,
            seq: 0,
            lcg: 7,
            arrival_s: t0,
            delivered_s: f64::NAN,
        }
    }

    /// Moves to the next frame: its nominal time and its arrival.
    fn advance(&mut self) {
        self.next_s += self.interval_s;
        self.lcg = self
            .lcg
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        self.arrival_s = self.next_s + (self.lcg >> 11) as f64 / (1u64 << 53) as f64 * 1e-3;
    }
}

impl Source for PeriodicSource {
    fn read(&mut self, out: &mut Measurement) -> Result<bool> {
        let now = self.clock.lock().now_s;
        let mut newest = None;
        while self.arrival_s <= now && self.next_s <= self.stop_after_s {
            newest = Some(self.arrival_s);
            self.advance();
        }
        let Some(arrival_s) = newest else {
            return Ok(false);
        };
        self.seq += 1;
        self.delivered_s = arrival_s;
        out.stamp_s = arrival_s + self.ahead_s;
        out.seq = self.seq;
        out.frames.copy_from_slice(&self.frames);
        out.valid.iter_mut().for_each(|v| *v = true);
        Ok(true)
    }
}

fn run_periodic(config: &Config, source: &mut PeriodicSource, duration_s: f64) -> RunReport {
    let mut clock = source.clock.clone();
    let mut sink = NullSink::default();
    let mut runner = Runner::new(config).unwrap();
    let mut target = Target::Position(Vector3::new(0.0, 0.0, 0.6));
    run_for(
        &mut runner,
        source,
        &mut sink,
        &mut clock,
        &mut target,
        duration_s,
    )
    .unwrap()
}

fn config_at_500_hz() -> Config {
    Config::paper_arm()
        .merged("[controller]\nrate_hz = 500.0\n")
        .unwrap()
}

/// A healthy 240 Hz motion capture under a 500 Hz loop: a measurement up to one frame interval
/// (4.2 ms, more than two control periods) old between frames is no fault.
#[test]
fn a_240_hz_source_under_a_500_hz_loop_never_holds() {
    let config = config_at_500_hz();
    let clock = Shared::new(ManualClock::at(100.0));
    let mut source = PeriodicSource::new(&config, &clock, 240.0, f64::INFINITY);
    let report = run_periodic(&config, &mut source, 4.0);
    assert_eq!(report.ticks, 2000);
    let to: Vec<_> = report.events.iter().map(|e| e.to).collect();
    assert_eq!(to, [SafetyState::Stopped], "{:?}", report.events);
    assert!(report.trace.state.iter().all(|s| *s == SafetyState::Run));
}

/// The same stream stopping: hold within two frame intervals (plus a control period) of the
/// last frame, vent `hold_s` later.
#[test]
fn a_240_hz_source_that_stops_holds_then_vents_on_time() {
    let config = config_at_500_hz();
    let clock = Shared::new(ManualClock::at(100.0));
    let mut source = PeriodicSource::new(&config, &clock, 240.0, 1.5);
    let last_frame = {
        let report = run_periodic(&config, &mut source, 3.0);
        let to: Vec<_> = report.events.iter().map(|e| e.to).collect();
        assert_eq!(
            to,
            [SafetyState::Hold, SafetyState::Fault],
            "{:?}",
            report.events
        );
        let last = source.delivered_s;
        let (hold, vent) = (report.events[0].now_s, report.events[1].now_s);
        let period = 1.0 / 500.0;
        // Stale after two frame intervals (+1 ms of arrival jitter), seen on the next tick.
        assert!(
            hold - last <= 2.0 / 240.0 + 1e-3 + period + 1e-9,
            "held {:.4} s after the last frame",
            hold - last
        );
        assert!(
            hold - last > 2.0 / 240.0,
            "held {:.4} s after it",
            hold - last
        );
        assert!(
            vent - hold <= config.safety.hold_s + period + 1e-9,
            "vented {:.4} s after the hold",
            vent - hold
        );
        assert!(report.fault.unwrap().contains("stale"));
        last
    };
    assert!((101.49..101.5 + 1e-3).contains(&last_frame), "{last_frame}");
}

/// A measurement stamped in the future (another time base, a wrong clock) is not fresh
/// forever: it holds, then vents, and the cause says so.
#[test]
fn a_measurement_stamped_in_the_future_holds_then_vents() {
    let config = Config::paper_arm();
    let clock = Shared::new(ManualClock::at(100.0));
    let mut source = PeriodicSource::new(&config, &clock, config.controller.rate_hz, 0.2);
    source.ahead_s = 10.0;
    let report = run_periodic(&config, &mut source, 2.0);
    let to: Vec<_> = report.events.iter().map(|e| e.to).collect();
    assert_eq!(
        to,
        [SafetyState::Hold, SafetyState::Fault],
        "{:?}",
        report.events
    );
    assert_eq!(report.events[0].now_s, 100.0, "held on the first tick");
    assert_eq!(report.events[0].tick, 0);
    assert!(
        report.events[0]
            .cause
            .contains("stamped 10.000 s in the future"),
        "{:?}",
        report.events
    );
    let fault = report.fault.unwrap();
    assert!(fault.contains("in the future"), "{fault}");
    assert!((report.events[1].now_s - 100.0 - config.safety.hold_s).abs() < 1e-9);
}

/// Stamps a little ahead of the loop's clock (another process, rounding) are within the
/// tolerance.
#[test]
fn a_stamp_within_the_future_tolerance_is_fresh() {
    let config = Config::paper_arm();
    let clock = Shared::new(ManualClock::at(100.0));
    let mut source = PeriodicSource::new(&config, &clock, config.controller.rate_hz, 10.0);
    source.ahead_s = 0.9 * puj_io::safety::FUTURE_TOLERANCE_S;
    let report = run_periodic(&config, &mut source, 1.0);
    let to: Vec<_> = report.events.iter().map(|e| e.to).collect();
    assert_eq!(to, [SafetyState::Stopped], "{:?}", report.events);
}

/// A sink whose every vent fails.
struct UnventableSink(NullSink);

impl Sink for UnventableSink {
    fn write(&mut self, pressures: &[[f64; 4]]) -> Result<()> {
        self.0.write(pressures)
    }

    fn vent(&mut self) -> Result<()> {
        self.0.vents += 1;
        Err(Error::device(
            "valves 10.0.0.7:502",
            "no answer within 0.1 s",
        ))
    }
}

/// The report says what the last vent returned: never "vented" when every attempt failed.
#[test]
fn the_report_says_when_venting_failed() {
    let config = Config::paper_arm();
    let (mut source, clock) = scripted(&config, f64::INFINITY, f64::INFINITY);
    let mut clk = clock.clone();
    let mut sink = UnventableSink(NullSink::default());
    let mut runner = Runner::new(&config).unwrap();
    let mut target = Target::Position(Vector3::new(0.0, 0.0, 0.6));
    let report = run_for(
        &mut runner,
        &mut source,
        &mut sink,
        &mut clk,
        &mut target,
        0.5,
    )
    .unwrap();
    assert_eq!(report.vent.attempts, 2, "the end vent and its retry");
    assert_eq!(u64::from(report.vent.attempts), sink.0.vents);
    let error = report.vent.error.as_deref().unwrap();
    assert!(
        error.contains("valves 10.0.0.7:502") && error.contains("no answer"),
        "{error}"
    );
    assert!(!report.vent.ok());
    assert!(
        report
            .vent
            .summary()
            .starts_with("venting FAILED after 2 attempts")
    );
    assert!(report.fault.unwrap().contains("vent at the end failed"));

    // A sink that vents reports it.
    let (mut source, clock) = scripted(&config, f64::INFINITY, f64::INFINITY);
    let mut clk = clock.clone();
    let mut sink = NullSink::default();
    let report = run_for(
        &mut runner,
        &mut source,
        &mut sink,
        &mut clk,
        &mut target,
        0.5,
    )
    .unwrap();
    assert_eq!(
        report.vent,
        puj_io::runner::VentStatus {
            attempts: 1,
            error: None
        }
    );
}

/// A step program: 0 Pa for `at_s`, then `to` in chamber 1 of segment 1, over after `end_s`.
struct Step {
    at_s: f64,
    end_s: f64,
    to: f64,
    calls: u64,
    saw_estimate: bool,
}

impl puj_io::runner::Program for Step {
    fn command(
        &mut self,
        elapsed_s: f64,
        record: &puj_io::TickRecord,
        out: &mut [[f64; 4]],
    ) -> Result<bool> {
        self.calls += 1;
        self.saw_estimate |= record
            .q_hat
            .as_ref()
            .is_some_and(|q| q.iter().all(|v| v.is_finite()));
        out.iter_mut().for_each(|p| *p = [0.0; 4]);
        if elapsed_s >= self.at_s {
            out[0][0] = self.to;
        }
        Ok(elapsed_s < self.end_s)
    }
}

/// A program's step goes through the supervisor: clamped to the pressure cap, slew-limited at
/// the configured rate; the program ends the run, which vents; a program error latches a fault
/// naming it.
#[test]
fn a_program_runs_through_the_supervisor_and_ends_the_run() {
    let config = Config::paper_arm()
        .merged("[safety]\nmax_pressure_pa = 1.0e5\nmax_pressure_rate_pa_s = 2.0e5\n")
        .unwrap();
    let rig = Shared::new(SimulatedRig::new(&config, RigOptions::default()).unwrap());
    let (mut source, mut sink, mut clock) = (rig.clone(), rig.clone(), rig.clone());
    let mut runner = Runner::new(&config).unwrap();
    let mut step = Step {
        at_s: 0.5,
        end_s: 2.0,
        to: 3.0e5,
        calls: 0,
        saw_estimate: false,
    };
    let report = runner
        .run_program(
            Devices {
                source: &mut source,
                sink: &mut sink,
                clock: &mut clock,
            },
            &mut step,
            RunOptions::for_duration(10.0),
            None,
            None,
        )
        .unwrap();
    // 20 Hz: ticks at 0, 0.05, …, 2.0 s; the tick at 2.0 s is the program's last.
    assert_eq!(report.ticks, 41);
    assert_eq!(step.calls, 41);
    assert!(step.saw_estimate);
    let p: Vec<f64> = report.trace.pressures_pa.iter().map(|p| p[0][0]).collect();
    // 2e5 Pa/s at 20 Hz: 1e4 Pa per tick from 0.5 s, up to the 1e5 Pa cap.
    assert_eq!(p[9], 0.0);
    for (k, v) in p.iter().enumerate().take(20).skip(10) {
        assert!((v - 1.0e4 * (k - 9) as f64).abs() < 1e-6, "tick {k}: {v}");
    }
    assert!(p[20..].iter().all(|&v| (v - 1.0e5).abs() < 1e-6));
    assert_eq!(report.final_state, SafetyState::Stopped);
    assert_eq!(rig.lock().commanded(), &[[0.0; 4]; 4], "vented at the end");

    struct Failing;
    impl puj_io::runner::Program for Failing {
        fn command(&mut self, t: f64, _: &puj_io::TickRecord, _: &mut [[f64; 4]]) -> Result<bool> {
            if t > 0.2 {
                return Err(Error::Input {
                    argument: "step".into(),
                    message: "no".into(),
                });
            }
            Ok(true)
        }
    }
    let report = Runner::new(&config)
        .unwrap()
        .run_program(
            Devices {
                source: &mut source,
                sink: &mut sink,
                clock: &mut clock,
            },
            &mut Failing,
            RunOptions::for_duration(10.0),
            None,
            None,
        )
        .unwrap();
    assert!(
        report
            .fault
            .as_deref()
            .unwrap()
            .starts_with("program failed: "),
        "{:?}",
        report.fault
    );
    assert!(report.ticks < 10);
}
