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
/// 0.2 mm marker noise, 10 ms latency, seed 0). The target needs an S-shaped arm with a
/// chamber near its limit in three segments, so the solve must slide along the pressure limits
/// (`docs/math.md`, "Controller" step 4); it converges to below 10 mm in 8 s and 1 mm in 12 s.
#[test]
fn the_run_of_the_quick_start_converges() {
    let config = Config::paper_arm();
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

#[test]
fn a_recorded_run_replays_bit_for_bit() {
    let config = Config::paper_arm();
    let rig = Shared::new(
        SimulatedRig::new(
            &config,
            RigOptions {
                noise_m: 0.5e-3,
                latency_s: 0.01,
                seed: 9,
                ..RigOptions::default()
            },
        )
        .unwrap(),
    );
    let (mut source, mut sink, mut clock) = (rig.clone(), rig.clone(), rig.clone());
    let mut runner = Runner::new(&config).unwrap();
    let mut log = puj_io::replay::TickLog::default();
    let mut target = Target::Position(Vector3::new(0.03, -0.02, 0.595));
    runner
        .run(
            Devices {
                source: &mut source,
                sink: &mut sink,
                clock: &mut clock,
            },
            &mut target,
            RunOptions::for_duration(3.0),
            Some(&mut log),
            None,
        )
        .unwrap();
    assert_eq!(log.ticks.len(), 60);
    let mut again = Runner::new(&config).unwrap();
    let (check, _) = puj_io::replay::check(&mut again, log.ticks.clone()).unwrap();
    assert!(check.exact(), "{check:?}");
    // A different controller does not reproduce the commands: the check can fail.
    let other = config.merged("[controller]\nkp = 0.7\n").unwrap();
    let mut other = Runner::new(&other).unwrap();
    let (check, _) = puj_io::replay::check(&mut other, log.ticks).unwrap();
    assert!(!check.exact() && check.mismatches > 50, "{check:?}");
}
