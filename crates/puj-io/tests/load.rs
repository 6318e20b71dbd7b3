//! The tip-load estimate on the record: every tick carries the load its step assumed
//! (`StepInfo::load_kg`, `controller.load_estimation_s`), what a controller stepped on its own
//! over the recorded inputs reports, bit for bit; the replay compares it, so a recording whose
//! load was altered is caught at that tick as "load"; and a recording of layout version 2
//! (before the tick recorded the load, written by that recorder) still reads, with the load
//! not recorded (NaN), and replays exactly.

mod common;

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use puj_core::Config;
use puj_core::control::{Target, TaskSpaceController};
use puj_io::record::{LAYOUT_VERSION, Recording, TickLayout};
use puj_io::replay::check_recording;
use puj_io::runner::Runner;
use puj_io::session::replay_file;

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("puj-load-{}-{name}", std::process::id()))
}

/// Runs `config` on the simulated rig of `--sim` with `tip_mass_kg` at the tip for 10 s toward
/// a bent target, recorded (with the true frames) to `path`.
fn record_sim(config: &Config, tip_mass_kg: f64, path: &Path) {
    let target = Vector3::new(0.08, 0.03, 0.55);
    assert_eq!(
        common::record_sim(config, tip_mass_kg, target, 10.0, path).ticks,
        200
    );
}

/// The load each controlled tick of `rec` recorded, and what the config's controller reports
/// (`StepInfo::load_kg` of `TaskSpaceController::update`) when stepped from the recorded start
/// pressures over the recorded frames, targets and periods of those ticks.
fn recorded_and_stepped(rec: &Recording) -> Vec<(f64, f64)> {
    let config = Config::from_toml(&rec.config_text).unwrap();
    let ctl = TaskSpaceController::from_config(&config).unwrap();
    let (mut state, mut scratch) = (ctl.state(), ctl.scratch());
    state
        .start_from(ctl.actuation(), rec.start_pressures.as_ref().unwrap())
        .unwrap();
    let mut out = Vec::new();
    for t in rec.ticks() {
        if !t.controller_ran {
            assert_eq!(t.step.load_kg.to_bits(), 0, "tick {}", t.tick);
            continue;
        }
        let target = if t.target_is_pose {
            Target::Pose(t.target)
        } else {
            Target::Position(t.target.translation.vector)
        };
        let velocity = t.target_velocity.map(nalgebra::Vector6::from);
        let info = ctl
            .update(
                &mut state,
                &mut scratch,
                &t.measurement.frames,
                &target,
                velocity.as_ref(),
                t.dt_s,
            )
            .unwrap();
        out.push((t.step.load_kg, info.load_kg));
    }
    out
}

/// With 0.5 kg at the tip and without, each controlled tick records the load the controller
/// reports for it when stepped on its own over the same inputs, bit for bit; the loaded run's
/// last estimate exceeds the unloaded one's by 0.5 kg within 0.15 (measured 0.55: −0.12 and
/// 0.43 kg after 10 s bent toward one target, a third of the 30 s the estimate forgets over).
/// With the estimate off every tick records 0. Each recording replays exactly, the load
/// compared.
#[test]
fn each_tick_records_the_load_its_step_assumed() {
    let mut last = Vec::new();
    for (name, config, mass) in [
        ("unloaded", Config::paper_arm(), 0.0),
        ("loaded", Config::paper_arm(), 0.5),
        (
            "off",
            Config::paper_arm()
                .merged("[controller]\nload_estimation_s = 0.0\n")
                .unwrap(),
            0.5,
        ),
    ] {
        let path = temp(&format!("{name}.mcap"));
        record_sim(&config, mass, &path);
        let rec = Recording::open(&path).unwrap();
        assert_eq!(rec.version, LAYOUT_VERSION);
        assert!(rec.layout.has_load_kg());
        let pairs = recorded_and_stepped(&rec);
        assert!(
            pairs.len() > 190,
            "{name}: {} controlled ticks",
            pairs.len()
        );
        for (k, (recorded, stepped)) in pairs.iter().enumerate() {
            assert_eq!(recorded.to_bits(), stepped.to_bits(), "{name}, tick {k}");
            if name == "off" {
                assert_eq!(recorded.to_bits(), 0, "{name}, tick {k}");
            }
        }
        last.push(pairs.last().unwrap().0);
        let outcome = replay_file(&path).unwrap();
        assert!(outcome.check.exact(), "{name}: {:?}", outcome.check);
        std::fs::remove_file(&path).unwrap();
    }
    let (unloaded, loaded) = (last[0], last[1]);
    assert!(
        (loaded - unloaded - 0.5).abs() < 0.15,
        "unloaded {unloaded} kg, loaded {loaded} kg"
    );
}

#[test]
fn a_recording_whose_load_was_altered_is_caught_at_that_tick() {
    let path = temp("altered-orig.mcap");
    record_sim(&Config::paper_arm(), 0.5, &path);
    let rec = Recording::open(&path).unwrap();
    let mut ticks: Vec<_> = rec.ticks().collect();
    let k = 120;
    assert!(ticks[k].controller_ran && ticks[k].step.load_kg != 0.0);
    // One ulp on the load alone; the estimate and the commands stay as recorded.
    let load = &mut ticks[k].step.load_kg;
    *load = f64::from_bits(load.to_bits() + 1);
    let altered = temp("altered.mcap");
    common::rewrite(&rec, &ticks, &altered);
    let check = replay_file(&altered).unwrap().check;
    assert_eq!(check.mismatches, 1, "{check:?}");
    assert_eq!(check.first_mismatch, Some((k as u64, "load".to_owned())));
    std::fs::remove_file(&path).unwrap();
    std::fs::remove_file(&altered).unwrap();
}

/// `tests/data/v2_paper_arm.mcap` was recorded by `puj-ctl run --sim --target 0.05,0.02,0.55
/// --duration 1.5 --record …` with layout version 2 (the recorder before the tick recorded the
/// load; the same controller law). Its header's tick layout is [`TickLayout::version_2`]'s (the
/// reader checks it); every tick reads with its estimate and the load NaN (not recorded), and
/// it replays exactly, the replayed ticks carrying the load their steps assumed.
#[test]
fn a_recording_of_layout_version_2_reads_and_replays_exactly() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/v2_paper_arm.mcap");
    let rec = Recording::open(&path).unwrap();
    assert!(rec.complete);
    assert_eq!(rec.version, 2);
    assert_eq!(rec.layout, TickLayout::version_2(4, true, 16));
    assert_eq!(rec.header["tick_layout"], rec.layout.to_json());
    assert!(!rec.layout.to_json().contains("load_kg"));
    assert_eq!(rec.len(), 30);
    for t in rec.ticks() {
        assert!(t.step.load_kg.is_nan(), "tick {}", t.tick);
        assert_eq!(t.q_hat.as_ref().map(Vec::len), Some(16));
        assert!(t.controller_ran, "tick {}", t.tick);
    }
    let outcome = replay_file(&path).unwrap();
    assert!(outcome.complete);
    assert!(outcome.check.exact(), "{:?}", outcome.check);
    let config = Config::from_toml(&rec.config_text).unwrap();
    let mut runner = Runner::new(&config).unwrap();
    runner
        .start_from(rec.start_pressures.as_ref().unwrap())
        .unwrap();
    let (check, log) = check_recording(&mut runner, &rec).unwrap();
    assert!(check.exact(), "{check:?}");
    assert!(log.ticks.iter().all(|t| t.step.load_kg.is_finite()));
}
