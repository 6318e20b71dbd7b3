//! The encoding of ticks and events into their messages and back, and the shape checks of a
//! record against its layout.

use nalgebra::{Matrix3, Rotation3, Translation3, Vector3};
use puj_core::Pose;

use super::{EVENT_HEADER_SIZE, EventRecord, LAYOUT_VERSION, TickLayout, TickRecord};
use crate::{Error, Result};

struct Put<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl Put<'_> {
    #[inline(always)]
    fn bytes<const K: usize>(&mut self, b: [u8; K]) {
        self.buf[self.pos..self.pos + K].copy_from_slice(&b);
        self.pos += K;
    }
    #[inline(always)]
    fn f64(&mut self, v: f64) {
        self.bytes(v.to_le_bytes());
    }
    #[inline(always)]
    fn u64(&mut self, v: u64) {
        self.bytes(v.to_le_bytes());
    }
    #[inline(always)]
    fn u32(&mut self, v: u32) {
        self.bytes(v.to_le_bytes());
    }
    #[inline(always)]
    fn u8(&mut self, v: u8) {
        self.buf[self.pos] = v;
        self.pos += 1;
    }
    #[inline(always)]
    fn pose(&mut self, p: &Pose) {
        let r = p.rotation.matrix();
        let t = &p.translation.vector;
        for i in 0..3 {
            self.f64(r[(i, 0)]);
            self.f64(r[(i, 1)]);
            self.f64(r[(i, 2)]);
            self.f64(t[i]);
        }
    }
}

struct Get<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl Get<'_> {
    #[inline(always)]
    fn bytes<const K: usize>(&mut self) -> [u8; K] {
        let b = self.buf[self.pos..self.pos + K]
            .try_into()
            .expect("slice of length K");
        self.pos += K;
        b
    }
    #[inline(always)]
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.bytes())
    }
    #[inline(always)]
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.bytes())
    }
    #[inline(always)]
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.bytes())
    }
    #[inline(always)]
    fn u8(&mut self) -> u8 {
        let v = self.buf[self.pos];
        self.pos += 1;
        v
    }
    #[inline(always)]
    fn pose(&mut self) -> Pose {
        let mut m = [0.0; 12];
        for v in &mut m {
            *v = self.f64();
        }
        let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
        Pose::from_parts(
            Translation3::from(Vector3::new(m[3], m[7], m[11])),
            Rotation3::from_matrix_unchecked(r),
        )
    }
}

fn shape_error(argument: &'static str, expected: usize, got: usize) -> Error {
    Error::Core(puj_core::Error::Shape {
        argument,
        expected: format!("{expected} entries"),
        got: format!("{got}"),
    })
}

/// Checks that `rec` has the sizes of `layout` (n + 1 frames and flags, n commands, truth
/// when the layout has it).
pub(crate) fn check_shape(layout: &TickLayout, rec: &TickRecord) -> Result<()> {
    let n = layout.n_segments;
    let m = &rec.measurement;
    if m.frames.len() != n + 1 {
        return Err(shape_error("measurement.frames", n + 1, m.frames.len()));
    }
    if m.valid.len() != n + 1 {
        return Err(shape_error("measurement.valid", n + 1, m.valid.len()));
    }
    if rec.command_raw.len() != n {
        return Err(shape_error("command_raw", n, rec.command_raw.len()));
    }
    if rec.command.len() != n {
        return Err(shape_error("command", n, rec.command.len()));
    }
    if let (Some(q), Some(len)) = (&rec.q_hat, layout.q_hat_len)
        && q.len() != len
    {
        return Err(shape_error("q_hat", len, q.len()));
    }
    match (&rec.truth, layout.truth) {
        (Some(t), true) if t.len() != n + 1 => Err(shape_error("truth", n + 1, t.len())),
        (Some(_), false) => Err(Error::Recording {
            path: String::new(),
            message: "truth: this recording was created without true frames \
                      (RecorderOptions::truth = false)"
                .into(),
        }),
        _ => Ok(()),
    }
}

/// Where the stage times of a message go in [`TickRecord::timings_ns`]: all seven in order, or
/// for version 1 (no estimate stage, its time left 0) read, check, update, limit, write, record.
fn stage_indices(layout: &TickLayout) -> &'static [usize] {
    if layout.stage_count() == 7 {
        &[0, 1, 2, 3, 4, 5, 6]
    } else {
        &[0, 1, 3, 4, 5, 6]
    }
}

/// Encodes `rec` into `buf` (exactly `layout.size` bytes). The shapes must have been checked.
pub(crate) fn encode_tick(layout: &TickLayout, rec: &TickRecord, buf: &mut [u8]) {
    let n = layout.n_segments;
    let m = &rec.measurement;
    let mut w = Put { buf, pos: 0 };
    w.u32(layout.version);
    w.u32(n as u32);
    w.u64(rec.tick);
    w.f64(rec.now_s);
    w.f64(rec.dt_s);
    w.f64(rec.lateness_s);
    w.f64(m.stamp_s);
    w.f64(m.device_stamp_s.unwrap_or(f64::NAN));
    w.u64(m.seq);
    for f in &m.frames {
        w.pose(f);
    }
    w.pose(&rec.target);
    for v in rec.target_velocity.unwrap_or([f64::NAN; 6]) {
        w.f64(v);
    }
    for c in rec.command_raw.iter().chain(&rec.command) {
        for v in c {
            w.f64(*v);
        }
    }
    w.f64(rec.step.position_error_m);
    w.f64(rec.step.orientation_error_rad);
    w.f64(rec.step.damping);
    if layout.has_load_kg() {
        w.f64(rec.step.load_kg);
    }
    if let Some(len) = layout.q_hat_len {
        match &rec.q_hat {
            Some(q) => q.iter().for_each(|v| w.f64(*v)),
            None => (0..len).for_each(|_| w.f64(f64::NAN)),
        }
    }
    if layout.truth {
        match &rec.truth {
            Some(t) => t.iter().for_each(|p| w.pose(p)),
            None => (0..(n + 1) * 12).for_each(|_| w.f64(f64::NAN)),
        }
    }
    for &i in stage_indices(layout) {
        w.u32(rec.timings_ns[i]);
    }
    w.u8(rec.safety_state);
    w.u8(rec.fresh as u8);
    w.u8(rec.target_is_pose as u8);
    w.u8(rec.target_velocity.is_some() as u8);
    w.u8(rec.controller_ran as u8);
    w.u8(m.device_stamp_s.is_some() as u8);
    w.u8(rec.step.pressure_limited as u8);
    w.u8(rec.step.rate_limited as u8);
    w.u8(rec.truth.is_some() as u8);
    for v in &m.valid {
        w.u8(*v as u8);
    }
    let end = w.pos;
    w.buf[end..].fill(0);
}

/// Decodes a tick message of `layout.size` bytes (checked by the caller) into `out`,
/// resizing its vectors to the layout (no allocation when they already fit).
pub(crate) fn decode_tick(layout: &TickLayout, buf: &[u8], out: &mut TickRecord) {
    let n = layout.n_segments;
    let mut r = Get { buf, pos: 8 };
    out.tick = r.u64();
    out.now_s = r.f64();
    out.dt_s = r.f64();
    out.lateness_s = r.f64();
    let m = &mut out.measurement;
    m.stamp_s = r.f64();
    let device_stamp = r.f64();
    m.seq = r.u64();
    m.frames.resize(n + 1, Pose::identity());
    for f in &mut m.frames {
        *f = r.pose();
    }
    out.target = r.pose();
    let mut velocity = [0.0; 6];
    for v in &mut velocity {
        *v = r.f64();
    }
    out.command_raw.resize(n, [0.0; 4]);
    out.command.resize(n, [0.0; 4]);
    for c in out.command_raw.iter_mut().chain(out.command.iter_mut()) {
        for v in c {
            *v = r.f64();
        }
    }
    out.step.position_error_m = r.f64();
    out.step.orientation_error_rad = r.f64();
    out.step.damping = r.f64();
    // NaN: not recorded (versions 1 and 2).
    out.step.load_kg = if layout.has_load_kg() {
        r.f64()
    } else {
        f64::NAN
    };
    match layout.q_hat_len {
        Some(len) => {
            let q = out.q_hat.get_or_insert_with(Vec::new);
            q.resize(len, f64::NAN);
            for v in q.iter_mut() {
                *v = r.f64();
            }
        }
        None => out.q_hat = None,
    }
    let truth_at = r.pos;
    if layout.truth {
        r.pos += (n + 1) * 12 * 8;
    }
    out.timings_ns = [0; 7];
    for &i in stage_indices(layout) {
        out.timings_ns[i] = r.u32();
    }
    out.safety_state = r.u8();
    out.fresh = r.u8() != 0;
    out.target_is_pose = r.u8() != 0;
    let has_velocity = r.u8() != 0;
    out.controller_ran = r.u8() != 0;
    let has_device_stamp = r.u8() != 0;
    out.step.pressure_limited = r.u8() != 0;
    out.step.rate_limited = r.u8() != 0;
    let has_truth = r.u8() != 0;
    let m = &mut out.measurement;
    m.valid.resize(n + 1, false);
    for v in &mut m.valid {
        *v = r.u8() != 0;
    }
    m.device_stamp_s = has_device_stamp.then_some(device_stamp);
    out.target_velocity = has_velocity.then_some(velocity);
    if layout.truth && has_truth {
        let t = out.truth.get_or_insert_with(Vec::new);
        t.resize(n + 1, Pose::identity());
        let mut r = Get { buf, pos: truth_at };
        for p in t.iter_mut() {
            *p = r.pose();
        }
    } else {
        out.truth = None;
    }
}

pub(super) fn encode_event(ev: &EventRecord, buf: &mut Vec<u8>) {
    buf.clear();
    buf.extend_from_slice(&LAYOUT_VERSION.to_le_bytes());
    buf.push(ev.from);
    buf.push(ev.to);
    buf.extend_from_slice(&0u16.to_le_bytes());
    buf.extend_from_slice(&ev.tick.to_le_bytes());
    buf.extend_from_slice(&ev.now_s.to_le_bytes());
    buf.extend_from_slice(&(ev.cause.len() as u32).to_le_bytes());
    buf.extend_from_slice(ev.cause.as_bytes());
}

pub(super) fn decode_event(buf: &[u8]) -> std::result::Result<EventRecord, String> {
    if buf.len() < EVENT_HEADER_SIZE {
        return Err(format!(
            "event message of {} bytes, expected at least {EVENT_HEADER_SIZE}",
            buf.len()
        ));
    }
    let mut r = Get { buf, pos: 0 };
    let version = r.u32();
    if !(1..=LAYOUT_VERSION).contains(&version) {
        return Err(format!(
            "event layout version {version}, this reader knows 1 to {LAYOUT_VERSION}"
        ));
    }
    let from = r.u8();
    let to = r.u8();
    r.pos += 2;
    let tick = r.u64();
    let now_s = r.f64();
    let len = r.u32() as usize;
    let text = &buf[EVENT_HEADER_SIZE..];
    if text.len() != len {
        return Err(format!(
            "event cause of {} bytes, its length field says {len}",
            text.len()
        ));
    }
    let cause = std::str::from_utf8(text)
        .map_err(|e| format!("event cause is not UTF-8: {e}"))?
        .to_owned();
    Ok(EventRecord {
        tick,
        now_s,
        from,
        to,
        cause,
    })
}

/// MCAP log time (ns) of a time on the run's clock (s): 0 for negative or non-finite times.
pub(crate) fn log_time_ns(now_s: f64) -> u64 {
    if now_s.is_finite() && now_s > 0.0 {
        (now_s * 1e9) as u64
    } else {
        0
    }
}
