//! Synthetic recordings (feature `test-util`): deterministic pseudo-random ticks and events, the
//! reference data of the reader tests in Rust and Python and of the recording bench.

use std::io::Write;
use std::time::Duration;

use nalgebra::{Matrix3, Rotation3, Translation3, Vector3};
use puj_core::Pose;

use super::{EventRecord, Recorder, TickRecord};
use crate::Result;

/// SplitMix64 (Steele, Lea & Flood 2014): the generator of [`synthetic_tick`].
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// A float with 64 random bits: any value, NaNs with payloads, ±inf and subnormals.
    fn f64(&mut self) -> f64 {
        f64::from_bits(self.next_u64())
    }
    fn flag(&mut self) -> bool {
        self.next_u64() & 1 == 1
    }
    fn pose(&mut self) -> Pose {
        let m: [f64; 12] = std::array::from_fn(|_| self.f64());
        Pose::from_parts(
            Translation3::from(Vector3::new(m[3], m[7], m[11])),
            Rotation3::from_matrix_unchecked(Matrix3::new(
                m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10],
            )),
        )
    }
}

/// Tick `i` of a deterministic pseudo-random recording for `n_segments` (seed `seed`): the
/// reference data of the reader tests in Rust and Python (`tests/test_recording.py` draws the
/// same values independently). The generator is [`SplitMix64`] started at
/// `seed ^ (i · 0xD1B54A32D192ED03)`; draws, in order (`f` = a float from 64 random bits,
/// `b` = the lowest bit of a draw):
/// `now_s, dt_s, lateness_s, stamp_s` (f); `b` then `device_stamp_s` (f) if set; `seq` (64
/// bits); `frames` ((n+1)·12 f, rows 0..2 of `[R | t]`); `valid` ((n+1) b); `fresh` (b);
/// `target` (12 f); `target_is_pose` (b); `b` then `target_velocity` (6 f) if set;
/// `controller_ran` (b); `command_raw`, `command` (n·4 f each); `safety_state` (draw mod 4);
/// `position_error_m, orientation_error_rad, damping` (f); `pressure_limited, rate_limited`
/// (b); `timings_ns` (7 × low 32 bits); if `truth`: `b` then `truth` ((n+1)·12 f) if set;
/// `q_hat` (4n f); `load_kg` (f). `tick = i`.
pub fn synthetic_tick(n_segments: usize, truth: bool, seed: u64, i: u64) -> TickRecord {
    let n = n_segments;
    let mut g = SplitMix64(seed ^ i.wrapping_mul(0xD1B5_4A32_D192_ED03));
    let mut r = TickRecord::new(n, truth).with_q_hat(4 * n);
    r.tick = i;
    r.now_s = g.f64();
    r.dt_s = g.f64();
    r.lateness_s = g.f64();
    let m = &mut r.measurement;
    m.stamp_s = g.f64();
    m.device_stamp_s = if g.flag() { Some(g.f64()) } else { None };
    m.seq = g.next_u64();
    for f in &mut m.frames {
        *f = g.pose();
    }
    for v in &mut m.valid {
        *v = g.flag();
    }
    r.fresh = g.flag();
    r.target = g.pose();
    r.target_is_pose = g.flag();
    r.target_velocity = if g.flag() {
        Some(std::array::from_fn(|_| g.f64()))
    } else {
        None
    };
    r.controller_ran = g.flag();
    for c in r.command_raw.iter_mut().chain(r.command.iter_mut()) {
        *c = std::array::from_fn(|_| g.f64());
    }
    r.safety_state = (g.next_u64() % 4) as u8;
    r.step.position_error_m = g.f64();
    r.step.orientation_error_rad = g.f64();
    r.step.damping = g.f64();
    r.step.pressure_limited = g.flag();
    r.step.rate_limited = g.flag();
    r.timings_ns = std::array::from_fn(|_| g.next_u64() as u32);
    r.truth = if truth && g.flag() {
        Some((0..=n).map(|_| g.pose()).collect())
    } else {
        None
    };
    if let Some(q) = r.q_hat.as_mut() {
        q.iter_mut().for_each(|v| *v = g.f64());
    }
    r.step.load_kg = g.f64();
    r
}

/// Event of tick `i` in the synthetic recording (written after every tick with `i % 7 == 3`):
/// `from = i % 4`, `to = (i + 1) % 4`, `now_s` = that tick's `now_s`, cause
/// `"synthetic event {i} → {to}"`.
pub fn synthetic_event(tick: &TickRecord) -> EventRecord {
    let i = tick.tick;
    EventRecord {
        tick: i,
        now_s: tick.now_s,
        from: (i % 4) as u8,
        to: ((i + 1) % 4) as u8,
        cause: format!("synthetic event {i} → {}", (i + 1) % 4),
    }
}

/// Writes `n_ticks` ticks of the synthetic recording ([`synthetic_tick`], and
/// [`synthetic_event`] after ticks with `i % 7 == 3`) to `recorder`, sleeping `period_s`
/// after each tick and calling `progress(i)` after tick `i` is recorded.
pub fn write_synthetic<W: Write + Send + 'static>(
    recorder: &mut Recorder<W>,
    n_ticks: u64,
    seed: u64,
    period_s: f64,
    mut progress: impl FnMut(u64) -> Result<()>,
) -> Result<()> {
    let (n, truth) = (recorder.layout().n_segments, recorder.layout().truth);
    for i in 0..n_ticks {
        let t = synthetic_tick(n, truth, seed, i);
        recorder.record_tick(&t)?;
        if i % 7 == 3 {
            recorder.record_event(&synthetic_event(&t))?;
        }
        progress(i)?;
        if period_s > 0.0 {
            std::thread::sleep(Duration::from_secs_f64(period_s));
        }
    }
    Ok(())
}
