//! The estimate stage on the record: every tick carries the `q̂` the controller's model estimated
//! (4n values for the PUJ model, 3n for the PCC baseline), the replay compares it bit for bit, a
//! recording whose `q̂` was altered is caught at that tick as "estimate", and recordings of layout
//! version 1 (before the estimate stage, without `q̂`) still read and replay exactly.

mod common;

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use puj_core::Config;
use puj_core::control::TaskSpaceController;
use puj_io::record::Recording;
use puj_io::runner::STAGES;
use puj_io::session::replay_file;

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("puj-estimate-{}-{name}", std::process::id()))
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn pcc() -> Config {
    Config::paper_arm()
        .merged("[controller]\nmodel = \"pcc\"\n")
        .unwrap()
}

/// Runs `config` on the simulated rig of `--sim` for 1.5 s toward a reachable target, recorded
/// (with the true frames) to `path` as both front ends record.
fn record_sim(config: &Config, path: &Path) {
    let report = common::record_sim(config, 0.0, Vector3::new(0.05, 0.02, 0.55), 1.5, path);
    assert_eq!(report.ticks, 30);
    assert_eq!(report.stages.len(), STAGES.len());
}

#[test]
fn each_tick_records_the_estimate_of_the_controllers_model() {
    for (name, config, dof) in [("puj", Config::paper_arm(), 16), ("pcc", pcc(), 12)] {
        let path = temp(&format!("{name}.mcap"));
        record_sim(&config, &path);
        let rec = Recording::open(&path).unwrap();
        assert_eq!(rec.version, puj_io::record::LAYOUT_VERSION);
        assert_eq!(rec.layout.q_hat_len, Some(dof), "{name}");
        assert_eq!(rec.header["q_hat_len"], dof.to_string());
        // What the controller's own estimate stage gives on the recorded frames, bit for bit.
        let ctl = TaskSpaceController::from_config(&config).unwrap();
        let mut scratch = ctl.scratch();
        let mut controlled = 0;
        for t in rec.ticks() {
            let q = t.q_hat.as_deref().unwrap();
            assert_eq!(q.len(), dof);
            if t.controller_ran {
                controlled += 1;
                ctl.estimate(&mut scratch, &t.measurement.frames).unwrap();
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(q), bits(&scratch.q), "{name}, tick {}", t.tick);
                assert!(t.timings_ns[2] > 0, "the estimate stage is timed");
            } else {
                assert!(q.iter().all(|v| v.is_nan()), "{name}, tick {}", t.tick);
            }
        }
        assert!(controlled > 20, "{name}: {controlled} controlled ticks");
        let outcome = replay_file(&path).unwrap();
        assert!(outcome.check.exact(), "{name}: {:?}", outcome.check);
        std::fs::remove_file(&path).unwrap();
    }
}

#[test]
fn a_recording_whose_estimate_was_altered_is_caught_at_that_tick() {
    for (name, config) in [("puj", Config::paper_arm()), ("pcc", pcc())] {
        let path = temp(&format!("altered-{name}-orig.mcap"));
        record_sim(&config, &path);
        let rec = Recording::open(&path).unwrap();
        let mut ticks: Vec<_> = rec.ticks().collect();
        let k = 12;
        assert!(ticks[k].controller_ran);
        // One ulp on one value of the estimate; the commands stay as recorded.
        let q = ticks[k].q_hat.as_mut().unwrap();
        q[1] = f64::from_bits(q[1].to_bits() + 1);
        let altered = temp(&format!("altered-{name}.mcap"));
        common::rewrite(&rec, &ticks, &altered);
        let check = replay_file(&altered).unwrap().check;
        assert!(!check.exact(), "{name}");
        assert_eq!(check.mismatches, 1, "{name}: {check:?}");
        assert_eq!(
            check.first_mismatch,
            Some((k as u64, "estimate".to_owned())),
            "{name}"
        );
        std::fs::remove_file(&path).unwrap();
        std::fs::remove_file(&altered).unwrap();
    }
}

/// The two files were recorded with layout version 1 (the paper arm, and its PCC baseline, 30
/// ticks on the simulated rig with true frames) before the estimate stage, by a controller law
/// that has since changed (`controller.bending_relaxation` became `effort_relaxation`, with the
/// effort-metric solve and the prediction, docs/math.md). They still read with their own
/// fields; replaying them is refused with an error naming the retired key, since today's law
/// would not reproduce their commands.
#[test]
fn recordings_of_layout_version_1_read_and_refuse_replay_by_a_newer_law() {
    for (file, model) in [
        ("v1_paper_arm.mcap", "puj"),
        ("v1_paper_arm_pcc.mcap", "pcc"),
    ] {
        let path = fixture(file);
        let rec = Recording::open(&path).unwrap();
        assert_eq!(rec.version, 1, "{file}");
        assert_eq!(rec.layout.q_hat_len, None);
        assert!(!rec.header.contains_key("q_hat_len"));
        assert!(
            rec.config_text.contains(&format!("model = \"{model}\"")),
            "{file}"
        );
        assert_eq!(rec.len(), 30);
        for t in rec.ticks() {
            assert_eq!(t.q_hat, None, "{file}, tick {}", t.tick);
            assert_eq!(t.timings_ns[2], 0, "no estimate stage in version 1");
        }
        assert!(rec.ticks().any(|t| t.timings_ns[3] > 0), "the update time");
        let e = Config::from_toml(&rec.config_text).unwrap_err();
        assert!(e.to_string().contains("bending_relaxation"), "{file}: {e}");
        let Err(e) = replay_file(&path) else {
            panic!("{file}: a newer law replayed it")
        };
        assert!(e.to_string().contains("bending_relaxation"), "{file}: {e}");
    }
}
