//! The pressure limits compose: the supervisor clamps every command to the smallest limit any
//! section declares (`Config::pressure_cap_pa`), whatever the controller asks for.

use nalgebra::Vector3;
use puj_core::control::Target;
use puj_core::{Arm, Config, Pose};
use puj_io::clock::ManualClock;
use puj_io::device::{Shared, Sink, Source};
use puj_io::runner::{Devices, RunOptions, Runner};
use puj_io::{Measurement, Result};

/// Fresh rest-pose frames stamped with the clock's time: the arm never moves, so the
/// controller keeps raising the pressures towards an unreachable target.
struct RestArm {
    clock: Shared<ManualClock>,
    frames: Vec<Pose>,
    seq: u64,
}

impl Source for RestArm {
    fn read(&mut self, out: &mut Measurement) -> Result<bool> {
        self.seq += 1;
        out.stamp_s = self.clock.lock().now_s;
        out.seq = self.seq;
        out.frames.copy_from_slice(&self.frames);
        out.valid.iter_mut().for_each(|v| *v = true);
        Ok(true)
    }
}

/// Records the highest pressure of any command written.
#[derive(Default)]
struct PeakSink {
    peak_pa: f64,
    writes: u64,
}

impl Sink for PeakSink {
    fn write(&mut self, pressures: &[[f64; 4]]) -> Result<()> {
        for p in pressures.iter().flatten() {
            self.peak_pa = self.peak_pa.max(*p);
        }
        self.writes += 1;
        Ok(())
    }

    fn vent(&mut self) -> Result<()> {
        Ok(())
    }
}

/// The highest command that reaches the sink in 3 s towards a far target on an arm at rest.
fn peak_command(config: &Config) -> f64 {
    let arm = Arm::from_config(config).unwrap();
    let mut frames = vec![Pose::identity(); arm.n_segments() + 1];
    arm.forward_into(&arm.rest_configuration(), &mut frames)
        .unwrap();
    let clock = Shared::new(ManualClock::at(100.0));
    let mut source = RestArm {
        clock: clock.clone(),
        frames,
        seq: 0,
    };
    let mut sink = PeakSink::default();
    let mut clk = clock.clone();
    let mut runner = Runner::new(config).unwrap();
    let mut target = Target::Position(Vector3::new(0.4, 0.0, 0.3));
    runner
        .run(
            Devices {
                source: &mut source,
                sink: &mut sink,
                clock: &mut clk,
            },
            &mut target,
            RunOptions::for_duration(3.0),
            None,
            None,
        )
        .unwrap();
    assert!(sink.writes > 10, "{} writes", sink.writes);
    sink.peak_pa
}

#[test]
fn the_supervisor_clamps_commands_to_the_smallest_declared_limit() {
    let base = "[arm]\nsegments = 4\n[actuation]\nmax_pressure_pa = 3e5\n";
    // Only [actuation]: the controller goes above every cap below, within its own limit.
    let config = Config::from_toml(base).unwrap();
    let peak = peak_command(&config);
    assert!(peak > 2.1e5 && peak <= 3.0e5, "peak {peak} Pa");
    // [safety] and [valves] below it: the smallest wins, whichever section declares it.
    for (extra, cap) in [
        ("[safety]\nmax_pressure_pa = 2e5\n", 2.0e5),
        ("[valves]\nmax_pressure_pa = 1.5e5\n", 1.5e5),
        (
            "[safety]\nmax_pressure_pa = 2e5\n[valves]\nmax_pressure_pa = 1.8e5\n",
            1.8e5,
        ),
        (
            "[safety]\nmax_pressure_pa = 1.6e5\n[valves]\nmax_pressure_pa = 1.9e5\n",
            1.6e5,
        ),
    ] {
        let config = Config::from_toml(&format!("{base}{extra}")).unwrap();
        assert_eq!(config.pressure_cap_pa(), cap);
        let peak = peak_command(&config);
        assert!(peak > cap - 1.0 && peak <= cap, "{extra}: peak {peak} Pa");
    }
}

#[test]
fn an_absurd_pressure_limit_is_refused() {
    let e =
        Config::from_toml("[arm]\nsegments = 4\n[actuation]\nmax_pressure_pa = 1e9\n").unwrap_err();
    assert!(e.to_string().contains("actuation.max_pressure_pa"), "{e}");
}
