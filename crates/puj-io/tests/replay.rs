//! Replay of recorded runs that ended in a device fault: the failure is an input of the run, read
//! back from the recording's fault event, so the replay reproduces the vent and every command.

mod common;

use nalgebra::Vector3;
use puj_core::Config;
use puj_core::control::Target;
use puj_io::device::{Shared, Sink, Source};
use puj_io::record::{Recorder, RecorderOptions, Recording};
use puj_io::replay::{check, check_recording};
use puj_io::runner::{Devices, RunOptions, Runner};
use puj_io::{Error, Measurement, Result, SafetyState};
use puj_sim::{RigOptions, SimulatedRig};

/// The simulated rig's sink whose write fails from write `fail_at` on (and its vent too, when
/// `vent_fails`).
struct FailingSink<S> {
    inner: S,
    writes: usize,
    fail_at: usize,
    vent_fails: bool,
}

impl<S: Sink> Sink for FailingSink<S> {
    fn write(&mut self, pressures: &[[f64; 4]]) -> Result<()> {
        self.writes += 1;
        if self.writes > self.fail_at {
            return Err(Error::Disconnected {
                device: "modbus 127.0.0.1:1502".into(),
                message: "reset".into(),
            });
        }
        self.inner.write(pressures)
    }

    fn vent(&mut self) -> Result<()> {
        if self.vent_fails && self.writes > self.fail_at {
            return Err(Error::Timeout {
                device: "modbus 127.0.0.1:1502".into(),
                timeout_s: 0.1,
            });
        }
        self.inner.vent()
    }
}

/// The simulated rig's source whose read fails at read `fail_at`.
struct FailingSource<S> {
    inner: S,
    reads: usize,
    fail_at: usize,
}

impl<S: Source> Source for FailingSource<S> {
    fn read(&mut self, out: &mut Measurement) -> Result<bool> {
        self.reads += 1;
        if self.reads > self.fail_at {
            return Err(Error::device("natnet 127.0.0.1:1511", "undecodable reply"));
        }
        self.inner.read(out)
    }

    fn truth(&self, out: &mut [puj_core::Pose]) -> bool {
        self.inner.truth(out)
    }
}

/// Runs the paper arm on the simulated rig (0.5 mm noise, 10 ms latency) for 4 s through
/// `source` and `sink` (wrapping the rig), recording to memory; returns the recording read back.
fn record_run(
    source: impl FnOnce(Shared<SimulatedRig>) -> Box<dyn Source>,
    sink: impl FnOnce(Shared<SimulatedRig>) -> Box<dyn Sink>,
) -> Recording {
    let config = Config::paper_arm();
    let rig = Shared::new(
        SimulatedRig::new(
            &config,
            RigOptions {
                noise_m: 0.5e-3,
                latency_s: 0.01,
                seed: 4,
                ..RigOptions::default()
            },
        )
        .unwrap(),
    );
    let (mut source, mut sink, mut clock) = (source(rig.clone()), sink(rig.clone()), rig.clone());
    let options = RecorderOptions {
        truth: true,
        ..RecorderOptions::default()
    };
    let mut recorder = Recorder::new(Vec::new(), 4, "", options).unwrap();
    let mut runner = Runner::new(&config).unwrap();
    let report = runner
        .run(
            Devices {
                source: source.as_mut(),
                sink: sink.as_mut(),
                clock: &mut clock,
            },
            &mut Target::Position(Vector3::new(0.03, -0.02, 0.595)),
            RunOptions::for_duration(4.0),
            Some(&mut recorder),
            None,
        )
        .unwrap();
    let rec = Recording::from_bytes(&recorder.finish().unwrap()).unwrap();
    assert_eq!(rec.len() as u64, report.ticks);
    rec
}

#[test]
fn a_recorded_run_replays_bit_for_bit() {
    let rec = record_run(|rig| Box::new(rig), |rig| Box::new(rig));
    assert_eq!(rec.len(), 80);
    let config = Config::paper_arm();
    let (replayed, _) = check_recording(&mut Runner::new(&config).unwrap(), &rec).unwrap();
    assert!(replayed.exact(), "{replayed:?}");
    // A different controller does not reproduce the commands: the check can fail.
    let other = config.merged("[controller]\nkp = 0.7\n").unwrap();
    let (replayed, _) = check_recording(&mut Runner::new(&other).unwrap(), &rec).unwrap();
    assert!(
        !replayed.exact() && replayed.mismatches > 50,
        "{replayed:?}"
    );
}

/// The recording replays exactly, and would not without its fault event.
fn assert_replays_exactly(rec: &Recording, faulted_tick: u64) {
    let config = Config::paper_arm();
    assert_eq!(rec.len() as u64, faulted_tick + 1);
    assert_eq!(rec.tick(faulted_tick as usize).safety_state, 3);
    assert!(
        rec.tick(faulted_tick as usize)
            .command
            .iter()
            .all(|c| *c == [0.0; 4])
    );
    let (replayed, log) = check_recording(&mut Runner::new(&config).unwrap(), rec).unwrap();
    assert!(replayed.exact(), "{replayed:?}");
    assert_eq!(replayed.replayed, rec.len());
    let fault = log
        .events
        .iter()
        .find(|e| e.to == SafetyState::Fault)
        .unwrap();
    assert_eq!(fault.tick, faulted_tick);
    // Every device call succeeding, the faulted tick comes out differently.
    let ticks: Vec<_> = rec.ticks().collect();
    let (blind, _) = check(&mut Runner::new(&config).unwrap(), ticks).unwrap();
    assert!(!blind.exact(), "{blind:?}");
    assert_eq!(blind.first_mismatch.unwrap().0, faulted_tick);
}

/// Records a run whose sink fails from write `fail_at` on (and cannot vent, when
/// `vent_fails`), and checks that it replays exactly.
fn sink_failure_replays_exactly(fail_at: usize, vent_fails: bool) {
    let rec = record_run(
        |rig| Box::new(rig),
        |rig| {
            Box::new(FailingSink {
                inner: rig,
                writes: 0,
                fail_at,
                vent_fails,
            })
        },
    );
    assert_replays_exactly(&rec, fail_at as u64);
}

#[test]
fn a_run_whose_sink_fails_replays_exactly() {
    sink_failure_replays_exactly(40, false);
}

#[test]
fn a_run_whose_sink_fails_and_cannot_vent_replays_exactly() {
    sink_failure_replays_exactly(25, true);
}

#[test]
fn a_run_whose_source_errors_replays_exactly() {
    let rec = record_run(
        |rig| {
            Box::new(FailingSource {
                inner: rig,
                reads: 0,
                fail_at: 30,
            })
        },
        |rig| Box::new(rig),
    );
    assert_replays_exactly(&rec, 30);
}

/// A replay names the earliest stage of a tick that differs: the controller's output
/// (`command_raw`) comes before what the limits let through to the valves (`command`).
#[test]
fn a_mismatch_is_named_by_the_earliest_stage_that_differs() {
    let dir = std::env::temp_dir();
    let path = dir.join(format!("puj-replay-{}-stages.mcap", std::process::id()));
    let target = Vector3::new(0.05, 0.02, 0.55);
    common::record_sim(&Config::paper_arm(), 0.0, target, 1.5, &path);
    let rec = Recording::open(&path).unwrap();
    let k = 12;
    let bump = |v: &mut f64| *v = f64::from_bits(v.to_bits() + 1);
    for (raw, written, named) in [
        (true, true, "command_raw"),
        (true, false, "command_raw"),
        (false, true, "command"),
    ] {
        let mut ticks: Vec<_> = rec.ticks().collect();
        assert!(ticks[k].controller_ran);
        if raw {
            bump(&mut ticks[k].command_raw[0][0]);
        }
        if written {
            bump(&mut ticks[k].command[0][0]);
        }
        let altered = dir.join(format!("puj-replay-{}-{named}.mcap", std::process::id()));
        common::rewrite(&rec, &ticks, &altered);
        let check = puj_io::session::replay_file(&altered).unwrap().check;
        assert_eq!(
            check.first_mismatch,
            Some((k as u64, named.to_owned())),
            "raw {raw}, written {written}: {check:?}"
        );
        std::fs::remove_file(&altered).unwrap();
    }
    std::fs::remove_file(&path).unwrap();
}
