//! What the integration tests share: a run on the simulated rig of `--sim`, recorded as both
//! front ends record.

use std::path::Path;

use nalgebra::Vector3;
use puj_core::Config;
use puj_core::control::Target;
use puj_io::device::Shared;
use puj_io::record::{Recorder, RecorderOptions, Recording};
use puj_io::runner::{Devices, RunOptions, RunReport, Runner, TickRecord};
use puj_io::session::{create_recorder, sim_rig_options};
use puj_sim::rig::{RigOptions, SimulatedRig};

/// Runs `config` for `duration_s` toward `target` on the simulated rig of `--sim` (seed 7)
/// with `tip_mass_kg` at the tip, recorded with the true frames to `path`; the run must not
/// fault.
pub fn record_sim(
    config: &Config,
    tip_mass_kg: f64,
    target: Vector3<f64>,
    duration_s: f64,
    path: &Path,
) -> RunReport {
    let options = RigOptions {
        tip_mass_kg,
        ..sim_rig_options(7)
    };
    let rig = SimulatedRig::new(config, options).unwrap();
    let mut runner = Runner::new(config).unwrap();
    runner.start_from(rig.commanded()).unwrap();
    let rig = Shared::new(rig);
    let mut recorder = create_recorder(path, true, &runner).unwrap();
    let (mut source, mut sink, mut clock) = (rig.clone(), rig.clone(), rig);
    let report = runner
        .run(
            Devices {
                source: &mut source,
                sink: &mut sink,
                clock: &mut clock,
            },
            &mut Target::Position(target),
            RunOptions::for_duration(duration_s),
            Some(&mut recorder),
            None,
        )
        .unwrap();
    assert!(report.fault.is_none(), "{:?}", report.fault);
    recorder.finish().unwrap();
    report
}

/// `rec` written again to `path` with `ticks` in place of its own (its config, start pressures,
/// layout and events kept): a recording altered on purpose.
pub fn rewrite(rec: &Recording, ticks: &[TickRecord], path: &Path) {
    let options = RecorderOptions {
        truth: rec.has_truth(),
        start_pressures: rec.start_pressures.clone(),
        q_hat_len: rec.layout.q_hat_len,
        ..RecorderOptions::default()
    };
    let mut w = Recorder::create(path, rec.n_segments, &rec.config_text, options).unwrap();
    for t in ticks {
        w.record_tick(t).unwrap();
    }
    for e in &rec.events {
        w.record_event(e).unwrap();
    }
    w.finish().unwrap();
}
