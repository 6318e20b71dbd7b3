//! Tests of the recorder and reader: bit-exact round trips, the layout description against the
//! bytes, files cut at every byte offset, and the flush interval on a real file.

use std::sync::atomic::Ordering;

use nalgebra::{Matrix3, Rotation3, Translation3, Vector3};

use super::*;
use crate::Measurement;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use puj_core::Pose;
use puj_core::control::StepInfo;
use std::sync::atomic::AtomicUsize;

pub(super) const CONFIG: &str = "# a config\n[arm]\nn = 4 # µ → ü\n";

/// Every value of a record as bit patterns, in a traversal of its own (not the encoder's):
/// equal flattenings mean equal records, NaN payloads and signed zeros included.
pub(super) fn flatten(r: &TickRecord) -> Vec<u64> {
    let mut v = vec![
        r.tick,
        r.now_s.to_bits(),
        r.dt_s.to_bits(),
        r.lateness_s.to_bits(),
    ];
    let m = &r.measurement;
    v.push(m.stamp_s.to_bits());
    match m.device_stamp_s {
        Some(s) => v.extend([1, s.to_bits()]),
        None => v.push(0),
    }
    v.push(m.seq);
    let pose = |v: &mut Vec<u64>, p: &Pose| {
        v.extend(p.rotation.matrix().iter().map(|x| x.to_bits()));
        v.extend(p.translation.vector.iter().map(|x| x.to_bits()));
    };
    v.push(m.frames.len() as u64);
    m.frames.iter().for_each(|p| pose(&mut v, p));
    v.extend(m.valid.iter().map(|b| *b as u64));
    v.push(r.fresh as u64);
    pose(&mut v, &r.target);
    v.push(r.target_is_pose as u64);
    match r.target_velocity {
        Some(t) => {
            v.push(1);
            v.extend(t.iter().map(|x| x.to_bits()))
        }
        None => v.push(0),
    }
    v.push(r.controller_ran as u64);
    v.push(r.command.len() as u64);
    for c in r.command_raw.iter().chain(&r.command) {
        v.extend(c.iter().map(|x| x.to_bits()));
    }
    v.push(r.safety_state as u64);
    let s = &r.step;
    v.extend([
        s.position_error_m.to_bits(),
        s.orientation_error_rad.to_bits(),
        s.damping.to_bits(),
        s.pressure_limited as u64,
        s.rate_limited as u64,
        s.load_kg.to_bits(),
    ]);
    v.extend(r.timings_ns.iter().map(|t| *t as u64));
    match &r.q_hat {
        Some(q) => {
            v.push(q.len() as u64 + 1);
            v.extend(q.iter().map(|x| x.to_bits()));
        }
        None => v.push(0),
    }
    match &r.truth {
        Some(t) => {
            v.push(t.len() as u64 + 1);
            t.iter().for_each(|p| pose(&mut v, p));
        }
        None => v.push(0),
    }
    v
}

pub(super) fn temp_path(name: &str) -> std::path::PathBuf {
    static COUNT: AtomicUsize = AtomicUsize::new(0);
    let k = COUNT.fetch_add(1, Ordering::Relaxed);
    std::env::temp_dir().join(format!("puj-record-{}-{k}-{name}", std::process::id()))
}

pub(super) fn bits() -> impl Strategy<Value = f64> {
    any::<u64>().prop_map(f64::from_bits)
}

pub(super) fn pose() -> impl Strategy<Value = Pose> {
    proptest::collection::vec(bits(), 12).prop_map(|m| {
        Pose::from_parts(
            Translation3::from(Vector3::new(m[9], m[10], m[11])),
            Rotation3::from_matrix_unchecked(Matrix3::from_column_slice(&m[..9])),
        )
    })
}

pub(super) fn tick_record(n: usize, truth: bool) -> impl Strategy<Value = TickRecord> {
    let measurement = (
        bits(),
        proptest::option::of(bits()),
        any::<u64>(),
        proptest::collection::vec(pose(), n + 1),
        proptest::collection::vec(any::<bool>(), n + 1),
    )
        .prop_map(
            |(stamp_s, device_stamp_s, seq, frames, valid)| Measurement {
                stamp_s,
                device_stamp_s,
                seq,
                frames,
                valid,
            },
        );
    let command = || proptest::collection::vec(proptest::array::uniform4(bits()), n);
    let step =
        (bits(), bits(), bits(), any::<bool>(), any::<bool>(), bits()).prop_map(|s| StepInfo {
            position_error_m: s.0,
            orientation_error_rad: s.1,
            damping: s.2,
            pressure_limited: s.3,
            rate_limited: s.4,
            load_kg: s.5,
        });
    let truth_strategy = if truth {
        proptest::option::of(proptest::collection::vec(pose(), n + 1)).boxed()
    } else {
        Just(None).boxed()
    };
    (
        (
            any::<u64>(),
            bits(),
            bits(),
            bits(),
            any::<bool>(),
            measurement,
        ),
        (
            pose(),
            any::<bool>(),
            proptest::option::of(proptest::array::uniform6(bits())),
            any::<bool>(),
            command(),
            command(),
        ),
        (
            0u8..4,
            step,
            proptest::array::uniform7(any::<u32>()),
            truth_strategy,
            proptest::collection::vec(bits(), 4 * n),
        ),
    )
        .prop_map(|(a, b, c)| TickRecord {
            tick: a.0,
            now_s: a.1,
            dt_s: a.2,
            lateness_s: a.3,
            fresh: a.4,
            measurement: a.5,
            target: b.0,
            target_is_pose: b.1,
            target_velocity: b.2,
            controller_ran: b.3,
            command_raw: b.4,
            command: b.5,
            safety_state: c.0,
            step: c.1,
            timings_ns: c.2,
            truth: c.3,
            q_hat: Some(c.4),
        })
}

pub(super) fn case() -> impl Strategy<Value = (usize, bool, Vec<TickRecord>, Vec<EventRecord>)> {
    (1usize..=5, any::<bool>()).prop_flat_map(|(n, truth)| {
        let event = (any::<u64>(), bits(), any::<u8>(), any::<u8>(), ".{0,40}").prop_map(
            |(tick, now_s, from, to, cause)| EventRecord {
                tick,
                now_s,
                from,
                to,
                cause,
            },
        );
        (
            Just(n),
            Just(truth),
            proptest::collection::vec(tick_record(n, truth), 0..12),
            proptest::collection::vec(event, 0..4),
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 64,
        rng_seed: RngSeed::Fixed(8),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// Random records (floats from random bits: NaN payloads, ±0, ±inf, subnormals) and
    /// events come back bit for bit, in order, with explicit flushes between some of them.
    #[test]
    fn random_records_round_trip_bit_exact((n, truth, ticks, events) in case()) {
        let options = RecorderOptions { truth, ..RecorderOptions::default() };
        let mut rec = Recorder::new(Vec::new(), n, CONFIG, options).unwrap();
        for (i, t) in ticks.iter().enumerate() {
            rec.record_tick(t).unwrap();
            if let Some(e) = events.get(i) {
                rec.record_event(e).unwrap();
            }
            if i % 5 == 4 {
                rec.flush().unwrap();
            }
        }
        for e in events.iter().skip(ticks.len()) {
            rec.record_event(e).unwrap();
        }
        let bytes = rec.finish().unwrap();
        let back = Recording::from_bytes(&bytes).unwrap();
        prop_assert!(back.complete, "{:?}", back.stop_reason);
        prop_assert_eq!(back.n_segments, n);
        prop_assert_eq!(back.has_truth(), truth);
        prop_assert_eq!(&back.config_text, CONFIG);
        prop_assert_eq!(back.len(), ticks.len());
        let mut out = TickRecord::new(n, truth).with_q_hat(4 * n);
        for (i, t) in ticks.iter().enumerate() {
            back.tick_into(i, &mut out);
            prop_assert_eq!(flatten(&out), flatten(t), "tick {}", i);
        }
        prop_assert_eq!(back.events.len(), events.len());
        for (a, b) in back.events.iter().zip(&events) {
            prop_assert_eq!((a.tick, a.now_s.to_bits(), a.from, a.to, &a.cause),
                            (b.tick, b.now_s.to_bits(), b.from, b.to, &b.cause));
        }
    }
}

/// The layout description (the schema's JSON) locates every value: reading each field at its
/// stated offset, dtype and shape gives the record's values.
#[test]
fn layout_json_locates_every_value() {
    for (n, truth) in [(1, false), (4, true), (3, false)] {
        let layout = TickLayout::new(n, truth, 4 * n);
        let json: serde_json::Value = serde_json::from_str(&layout.to_json()).unwrap();
        assert_eq!(json["size"].as_u64().unwrap() as usize, layout.size);
        assert_eq!(layout.size % 8, 0);
        let mut rec = Recorder::new(
            Vec::new(),
            n,
            CONFIG,
            RecorderOptions {
                truth,
                ..Default::default()
            },
        )
        .unwrap();
        let mut ticks = Vec::new();
        for i in 0..40 {
            let t = synthetic_tick(n, truth, 99, i);
            rec.record_tick(&t).unwrap();
            ticks.push(t);
        }
        let back = Recording::from_bytes(&rec.finish().unwrap()).unwrap();
        let mut covered = vec![false; layout.size];
        for (i, t) in ticks.iter().enumerate() {
            let raw = back.raw_tick(i);
            let field = |name: &str| -> Vec<u64> {
                let f = json["fields"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|f| f["name"] == name)
                    .unwrap_or_else(|| panic!("no field {name}"));
                let count: u64 = f["shape"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|d| d.as_u64().unwrap())
                    .product();
                let size = match f["dtype"].as_str().unwrap() {
                    "<f8" | "<u8" => 8,
                    "<u4" => 4,
                    "u1" => 1,
                    d => panic!("dtype {d}"),
                };
                let off = f["offset"].as_u64().unwrap() as usize;
                (0..count as usize)
                    .map(|k| {
                        let b = &raw[off + k * size..off + (k + 1) * size];
                        let mut w = [0u8; 8];
                        w[..size].copy_from_slice(b);
                        u64::from_le_bytes(w)
                    })
                    .collect()
            };
            let pose_rows = |p: &Pose| -> Vec<u64> {
                let r = p.rotation.matrix();
                let t = p.translation.vector;
                (0..3)
                    .flat_map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)], t[i]])
                    .map(f64::to_bits)
                    .collect()
            };
            let m = &t.measurement;
            assert_eq!(field("version"), [LAYOUT_VERSION as u64]);
            assert_eq!(field("n_segments"), [n as u64]);
            assert_eq!(field("tick"), [t.tick]);
            assert_eq!(field("now_s"), [t.now_s.to_bits()]);
            assert_eq!(field("dt_s"), [t.dt_s.to_bits()]);
            assert_eq!(field("lateness_s"), [t.lateness_s.to_bits()]);
            assert_eq!(field("stamp_s"), [m.stamp_s.to_bits()]);
            assert_eq!(
                field("has_device_stamp"),
                [m.device_stamp_s.is_some() as u64]
            );
            if let Some(s) = m.device_stamp_s {
                assert_eq!(field("device_stamp_s"), [s.to_bits()]);
            }
            assert_eq!(field("seq"), [m.seq]);
            assert_eq!(
                field("frames"),
                m.frames.iter().flat_map(pose_rows).collect::<Vec<_>>()
            );
            assert_eq!(
                field("valid"),
                m.valid.iter().map(|v| *v as u64).collect::<Vec<_>>()
            );
            assert_eq!(field("target"), pose_rows(&t.target));
            assert_eq!(
                field("has_target_velocity"),
                [t.target_velocity.is_some() as u64]
            );
            if let Some(v) = t.target_velocity {
                assert_eq!(field("target_velocity"), v.map(f64::to_bits));
            }
            let cmd = |c: &[[f64; 4]]| c.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(field("command_raw"), cmd(&t.command_raw));
            assert_eq!(field("command"), cmd(&t.command));
            assert_eq!(
                field("position_error_m"),
                [t.step.position_error_m.to_bits()]
            );
            assert_eq!(
                field("orientation_error_rad"),
                [t.step.orientation_error_rad.to_bits()]
            );
            assert_eq!(field("damping"), [t.step.damping.to_bits()]);
            assert_eq!(field("load_kg"), [t.step.load_kg.to_bits()]);
            assert_eq!(field("pressure_limited"), [t.step.pressure_limited as u64]);
            assert_eq!(field("rate_limited"), [t.step.rate_limited as u64]);
            assert_eq!(field("timings_ns"), t.timings_ns.map(u64::from));
            assert_eq!(
                field("q_hat"),
                t.q_hat
                    .as_ref()
                    .unwrap()
                    .iter()
                    .map(|x| x.to_bits())
                    .collect::<Vec<_>>()
            );
            assert_eq!(field("safety_state"), [t.safety_state as u64]);
            assert_eq!(field("fresh"), [t.fresh as u64]);
            assert_eq!(field("target_is_pose"), [t.target_is_pose as u64]);
            assert_eq!(field("controller_ran"), [t.controller_ran as u64]);
            assert_eq!(field("has_truth"), [t.truth.is_some() as u64]);
            if let Some(tr) = &t.truth {
                assert_eq!(
                    field("truth"),
                    tr.iter().flat_map(pose_rows).collect::<Vec<_>>()
                );
            }
            assert_eq!(flatten(&back.tick(i)), flatten(t));
        }
        // The fields tile the message without overlap up to the padding.
        for f in &layout.fields {
            let item = if f.dtype == "u1" {
                1
            } else if f.dtype == "<u4" {
                4
            } else {
                8
            };
            let len = item * f.shape.iter().product::<usize>();
            for c in &mut covered[f.offset..f.offset + len] {
                assert!(!*c, "{} overlaps", f.name);
                *c = true;
            }
        }
        let used = covered.iter().rposition(|c| *c).unwrap() + 1;
        assert!(covered[..used].iter().all(|c| *c));
        assert!(layout.size - used < 8);
    }
}

/// Records of the wrong shape are refused with the argument and sizes named.
#[test]
fn wrong_shapes_are_refused() {
    let mut rec = Recorder::new(Vec::new(), 3, CONFIG, RecorderOptions::default()).unwrap();
    let mut t = TickRecord::new(3, false);
    rec.record_tick(&t).unwrap();
    t.command.pop();
    let e = rec.record_tick(&t).unwrap_err().to_string();
    assert!(
        e.contains("command") && e.contains("expected 3") && e.contains('2'),
        "{e}"
    );
    let mut t = TickRecord::new(3, false);
    t.measurement.valid.push(true);
    let e = rec.record_tick(&t).unwrap_err().to_string();
    assert!(
        e.contains("measurement.valid") && e.contains("expected 4"),
        "{e}"
    );
    let t = TickRecord::new(3, true);
    let e = rec.record_tick(&t).unwrap_err().to_string();
    assert!(e.contains("truth"), "{e}");
    // The recorder's estimate is 4n = 12 values unless told otherwise (3n for PCC).
    rec.record_tick(&TickRecord::new(3, false).with_q_hat(12))
        .unwrap();
    let t = TickRecord::new(3, false).with_q_hat(9);
    let e = rec.record_tick(&t).unwrap_err().to_string();
    assert!(
        e.contains("q_hat") && e.contains("expected 12") && e.contains('9'),
        "{e}"
    );
    for bad in [0, 13] {
        let e = Recorder::new(
            Vec::new(),
            3,
            CONFIG,
            RecorderOptions {
                q_hat_len: Some(bad),
                ..Default::default()
            },
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("q_hat_len") && e.contains("12"), "{e}");
    }
    let e = Recorder::new(
        Vec::new(),
        3,
        CONFIG,
        RecorderOptions {
            flush_interval_s: 0.5,
            ..Default::default()
        },
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("flush_interval_s") && e.contains("0.5"), "{e}");
    let e = Recording::from_bytes(b"not an mcap file")
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a puj recording"), "{e}");
    let e = Recording::open(temp_path("missing.mcap"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.mcap"), "{e}");
}

/// A reused record decodes without allocating: its buffers keep their addresses.
#[test]
fn tick_into_reuses_the_buffers() {
    let mut rec = Recorder::new(
        Vec::new(),
        4,
        CONFIG,
        RecorderOptions {
            truth: true,
            ..Default::default()
        },
    )
    .unwrap();
    for i in 0..10 {
        rec.record_tick(&synthetic_tick(4, true, 3, i)).unwrap();
    }
    let back = Recording::from_bytes(&rec.finish().unwrap()).unwrap();
    let mut out = TickRecord::new(4, true).with_q_hat(16);
    let q_ptr = |out: &TickRecord| out.q_hat.as_ref().unwrap().as_ptr();
    let ptrs = (
        out.measurement.frames.as_ptr(),
        out.command.as_ptr(),
        q_ptr(&out),
    );
    for i in 0..back.len() {
        back.tick_into(i, &mut out);
        assert_eq!(
            (
                out.measurement.frames.as_ptr(),
                out.command.as_ptr(),
                q_ptr(&out)
            ),
            ptrs
        );
    }
    assert_eq!(back.ticks().count(), 10);
}

/// The offsets of `docs/recording.md`'s table shared by all versions, up to `damping`.
pub(super) fn common_offsets(f: usize, n: usize) -> Vec<(&'static str, usize)> {
    vec![
        ("version", 0),
        ("n_segments", 4),
        ("tick", 8),
        ("now_s", 16),
        ("dt_s", 24),
        ("lateness_s", 32),
        ("stamp_s", 40),
        ("device_stamp_s", 48),
        ("seq", 56),
        ("frames", 64),
        ("target", 64 + 96 * f),
        ("target_velocity", 160 + 96 * f),
        ("command_raw", 208 + 96 * f),
        ("command", 208 + 96 * f + 32 * n),
        ("position_error_m", 208 + 96 * f + 64 * n),
        ("orientation_error_rad", 216 + 96 * f + 64 * n),
        ("damping", 224 + 96 * f + 64 * n),
    ]
}

/// The layout is the table of `docs/recording.md`, and version 2 (which the reader still
/// reads) the same without `load_kg`: every field after `damping` 8 bytes earlier.
#[test]
fn layout_matches_the_documented_table() {
    for n in 1..7 {
        for truth in [false, true] {
            for q in [3 * n, 4 * n] {
                let versions = [
                    (8, TickLayout::new(n, truth, q)),
                    (0, TickLayout::version_2(n, truth, q)),
                ];
                for (load, l) in versions {
                    let f = n + 1;
                    let t = if truth { 96 * f } else { 0 };
                    let b = 96 * f + 64 * n + 8 * q + t + load;
                    let off =
                        |name: &str| l.fields.iter().find(|x| x.name == name).map(|x| x.offset);
                    let mut expected = common_offsets(f, n);
                    if load > 0 {
                        expected.push(("load_kg", 232 + 96 * f + 64 * n));
                    }
                    expected.extend([
                        ("q_hat", 232 + load + 96 * f + 64 * n),
                        ("timings_ns", 232 + b),
                        ("safety_state", 260 + b),
                        ("fresh", 261 + b),
                        ("target_is_pose", 262 + b),
                        ("has_target_velocity", 263 + b),
                        ("controller_ran", 264 + b),
                        ("has_device_stamp", 265 + b),
                        ("pressure_limited", 266 + b),
                        ("rate_limited", 267 + b),
                        ("has_truth", 268 + b),
                        ("valid", 269 + b),
                    ]);
                    let v = l.version;
                    for &(name, o) in &expected {
                        assert_eq!(
                            off(name),
                            Some(o),
                            "{name}, version {v}, n = {n}, truth = {truth}, q = {q}"
                        );
                    }
                    let q_field = &l.fields.iter().find(|x| x.name == "q_hat").unwrap();
                    assert_eq!(q_field.shape, [q]);
                    assert_eq!(
                        off("truth"),
                        truth.then_some(232 + load + 96 * f + 64 * n + 8 * q)
                    );
                    assert_eq!(l.fields.len(), expected.len() + truth as usize);
                    assert_eq!(l.size, (269 + b + f).div_ceil(8) * 8);
                    assert_eq!(l.has_load_kg(), load > 0);
                    assert_eq!(l.to_json().contains("load_kg"), load > 0);
                }
            }
        }
    }
    assert_eq!(TickLayout::new(4, false, 16).size, 1152);
    assert_eq!(TickLayout::new(4, true, 16).size, 1632);
    assert_eq!(TickLayout::new(4, false, 12).size, 1120);
    assert_eq!(TickLayout::version_2(4, false, 16).size, 1144);
    assert_eq!(TickLayout::version_2(4, true, 16).size, 1624);
    assert_eq!(TickLayout::version_2(4, false, 12).size, 1112);
}

/// Version 1 (before the estimate stage), which the reader still reads, is the table of
/// `docs/recording.md`'s section on it: no `q_hat`, six stage times.
#[test]
fn version_1_layout_matches_the_documented_table() {
    for n in 1..7 {
        for truth in [false, true] {
            let l = TickLayout::version_1(n, truth);
            let f = n + 1;
            let t = if truth { 96 * f } else { 0 };
            let b = 96 * f + 64 * n + t;
            let off = |name: &str| l.fields.iter().find(|x| x.name == name).map(|x| x.offset);
            let mut expected = common_offsets(f, n);
            expected.extend([
                ("timings_ns", 232 + b),
                ("safety_state", 256 + b),
                ("fresh", 257 + b),
                ("target_is_pose", 258 + b),
                ("has_target_velocity", 259 + b),
                ("controller_ran", 260 + b),
                ("has_device_stamp", 261 + b),
                ("pressure_limited", 262 + b),
                ("rate_limited", 263 + b),
                ("has_truth", 264 + b),
                ("valid", 265 + b),
            ]);
            for &(name, o) in &expected {
                assert_eq!(off(name), Some(o), "{name}, n = {n}, truth = {truth}");
            }
            assert_eq!(off("q_hat"), None);
            assert_eq!(off("truth"), truth.then_some(232 + 96 * f + 64 * n));
            assert_eq!(l.fields.len(), expected.len() + truth as usize);
            assert_eq!(l.size, (265 + b + f).div_ceil(8) * 8);
            assert!(!l.to_json().contains("q_hat"));
            assert!(!l.has_load_kg() && !l.to_json().contains("load_kg"));
        }
    }
    assert_eq!(TickLayout::version_1(4, false).size, 1008);
    assert_eq!(TickLayout::version_1(4, true).size, 1488);
}

/// Each chunk's end offset and its numbers of tick and event messages ([`chunks_by_hand`]).
pub(super) type Chunks = Vec<(usize, usize, usize)>;
