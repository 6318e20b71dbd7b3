//! Recording of runs: one MCAP file per run with a record per control tick, the safety events
//! and the configuration, written so that a killed writer loses at most the last flush interval.
//!
//! The file (see `docs/recording.md` for the byte layout and how to read it from Python and
//! Foxglove):
//!
//! * metadata `puj.recording`: format name, [`LAYOUT_VERSION`], `n_segments`, whether ticks carry
//!   true frames, the tick layout as JSON, the puj version;
//! * metadata `puj.config`: the configuration text (TOML) the run used;
//! * channel [`TICK_TOPIC`]: one [`TickRecord`] per tick in a fixed little-endian layout
//!   ([`TickLayout`]) whose size depends only on `n` and on whether true frames are recorded;
//!   the schema's data is the layout as JSON (field names, dtypes, shapes, offsets, units), so
//!   the file describes itself;
//! * channel [`EVENT_TOPIC`]: one [`EventRecord`] per safety-state transition or notable event.
//!
//! A writer thread owns the MCAP writer; the loop hands records over without allocating or
//! making system calls. Chunks are uncompressed; the writer thread closes one and writes it,
//! in one piece, at least every [`RecorderOptions::flush_interval_s`] of wall time, so a file cut
//! anywhere (a killed writer) reads back every chunk before the cut ([`Recording::open`]).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use mcap::records::{MessageHeader, Metadata, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::write::NoSeek;
use nalgebra::{Matrix3, Rotation3, Translation3, Vector3};
use puj_core::Pose;
use serde::Serialize;

use crate::runner::{EventRecord, TickRecord};
use crate::{Error, Result};

/// Version of the tick and event layouts; the first field of every tick and event message.
pub const LAYOUT_VERSION: u32 = 1;
/// Topic of the per-tick channel.
pub const TICK_TOPIC: &str = "/puj/tick";
/// Topic of the event channel.
pub const EVENT_TOPIC: &str = "/puj/event";
/// Schema name of the tick channel.
pub const TICK_SCHEMA: &str = "puj.TickRecord";
/// Schema name of the event channel.
pub const EVENT_SCHEMA: &str = "puj.EventRecord";
/// Schema encoding: the schema's data is a JSON layout description ([`TickLayout::to_json`]).
pub const SCHEMA_ENCODING: &str = "puj-layout-json";
/// Message encoding: the fixed little-endian binary layout the schema describes.
pub const MESSAGE_ENCODING: &str = "puj-binary";
/// Name of the metadata record with the file's header (format, version, n, layout).
pub const HEADER_METADATA: &str = "puj.recording";
/// Name of the metadata record holding the configuration text (key `toml`).
pub const CONFIG_METADATA: &str = "puj.config";
/// Value of the header's `format` key.
pub const FORMAT_NAME: &str = "puj-recording";
/// Bytes of an event message before its cause text: version u32, from u8, to u8, reserved u16,
/// tick u64, now_s f64, cause length u32.
pub const EVENT_HEADER_SIZE: usize = 28;

// ------------------------------------------------------------------------------------------
// Layout
// ------------------------------------------------------------------------------------------

/// One field of the tick layout.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Field {
    /// Field name (as in [`TickRecord`], flattened).
    pub name: &'static str,
    /// numpy dtype string: `<f8`, `<u8`, `<u4` or `u1`.
    pub dtype: &'static str,
    /// Array shape (empty for a scalar).
    pub shape: Vec<usize>,
    /// Byte offset in the message.
    pub offset: usize,
    /// Unit or meaning of the values.
    pub unit: &'static str,
}

/// The fixed little-endian layout of a tick message for `n` segments: the fields in order,
/// packed without gaps (every `<f8`/`<u8` lies on an 8-byte boundary), padded with zeros to a
/// multiple of 8 bytes.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TickLayout {
    /// Schema name ([`TICK_SCHEMA`]).
    pub name: &'static str,
    /// [`LAYOUT_VERSION`].
    pub version: u32,
    /// Number of segments `n`.
    pub n_segments: usize,
    /// Whether the `truth` field is present.
    pub truth: bool,
    /// Always `"little"`.
    pub byte_order: &'static str,
    /// Message size in bytes.
    pub size: usize,
    /// The fields in byte order.
    pub fields: Vec<Field>,
}

impl TickLayout {
    /// The layout for `n_segments` segments, with or without true frames.
    pub fn new(n_segments: usize, truth: bool) -> Self {
        let n = n_segments;
        let mut fields = Vec::new();
        let mut offset = 0;
        let mut add = |name, dtype: &'static str, shape: Vec<usize>, unit| {
            let item = match dtype {
                "<f8" | "<u8" => 8,
                "<u4" => 4,
                _ => 1,
            };
            let size = item * shape.iter().product::<usize>();
            fields.push(Field {
                name,
                dtype,
                shape,
                offset,
                unit,
            });
            offset += size;
        };
        let pose = "rows 0..2 of the 4x4 homogeneous matrix [R | t] (t in m)";
        let flag = "0 or 1";
        add("version", "<u4", vec![], "layout version");
        add("n_segments", "<u4", vec![], "n");
        add("tick", "<u8", vec![], "index since the run started");
        add("now_s", "<f8", vec![], "s, tick start on the run's clock");
        add(
            "dt_s",
            "<f8",
            vec![],
            "s, measured period handed to the controller",
        );
        add(
            "lateness_s",
            "<f8",
            vec![],
            "s, now_s minus the tick's deadline",
        );
        add("stamp_s", "<f8", vec![], "s, local monotonic receive time");
        add(
            "device_stamp_s",
            "<f8",
            vec![],
            "s, device clock; NaN when absent",
        );
        add("seq", "<u8", vec![], "measurement sequence number");
        add("frames", "<f8", vec![n + 1, 3, 4], pose);
        add("target", "<f8", vec![3, 4], pose);
        add(
            "target_velocity",
            "<f8",
            vec![6],
            "[v; w] m/s, rad/s; NaN when absent",
        );
        add(
            "command_raw",
            "<f8",
            vec![n, 4],
            "Pa, before the safety limits",
        );
        add("command", "<f8", vec![n, 4], "Pa, written to the sink");
        add("position_error_m", "<f8", vec![], "m");
        add("orientation_error_rad", "<f8", vec![], "rad");
        add("damping", "<f8", vec![], "damping lambda of the solve");
        if truth {
            add("truth", "<f8", vec![n + 1, 3, 4], pose);
        }
        add(
            "timings_ns",
            "<u4",
            vec![6],
            "ns: read, check, update, limit, write, record",
        );
        add(
            "safety_state",
            "u1",
            vec![],
            "0 run, 1 hold, 2 vented, 3 fault",
        );
        add("fresh", "u1", vec![], flag);
        add("target_is_pose", "u1", vec![], flag);
        add("has_target_velocity", "u1", vec![], flag);
        add("controller_ran", "u1", vec![], flag);
        add("has_device_stamp", "u1", vec![], flag);
        add("pressure_limited", "u1", vec![], flag);
        add("rate_limited", "u1", vec![], flag);
        add("has_truth", "u1", vec![], flag);
        add("valid", "u1", vec![n + 1], "per frame, 0 or 1");
        let size = offset.div_ceil(8) * 8;
        Self {
            name: TICK_SCHEMA,
            version: LAYOUT_VERSION,
            n_segments: n,
            truth,
            byte_order: "little",
            size,
            fields,
        }
    }

    /// The layout as JSON (the tick schema's data).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a layout always serializes")
    }
}

/// The event layout as JSON (the event schema's data).
fn event_layout_json() -> String {
    serde_json::json!({
        "name": EVENT_SCHEMA,
        "version": LAYOUT_VERSION,
        "byte_order": "little",
        "size": "28 + cause_len",
        "fields": [
            {"name": "version", "dtype": "<u4", "shape": [], "offset": 0, "unit": "layout version"},
            {"name": "from", "dtype": "u1", "shape": [], "offset": 4, "unit": "safety state"},
            {"name": "to", "dtype": "u1", "shape": [], "offset": 5, "unit": "safety state"},
            {"name": "reserved", "dtype": "<u2", "shape": [], "offset": 6, "unit": "0"},
            {"name": "tick", "dtype": "<u8", "shape": [], "offset": 8, "unit": "tick index"},
            {"name": "now_s", "dtype": "<f8", "shape": [], "offset": 16, "unit": "s"},
            {"name": "cause_len", "dtype": "<u4", "shape": [], "offset": 24, "unit": "bytes"},
            {"name": "cause", "dtype": "utf-8", "shape": ["cause_len"], "offset": 28, "unit": "text"}
        ]
    })
    .to_string()
}

// ------------------------------------------------------------------------------------------
// Encoding
// ------------------------------------------------------------------------------------------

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
fn check_shape(layout: &TickLayout, rec: &TickRecord) -> Result<()> {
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

/// Encodes `rec` into `buf` (exactly `layout.size` bytes). The shapes must have been checked.
fn encode_tick(layout: &TickLayout, rec: &TickRecord, buf: &mut [u8]) {
    let n = layout.n_segments;
    let m = &rec.measurement;
    let mut w = Put { buf, pos: 0 };
    w.u32(LAYOUT_VERSION);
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
    if layout.truth {
        match &rec.truth {
            Some(t) => t.iter().for_each(|p| w.pose(p)),
            None => (0..(n + 1) * 12).for_each(|_| w.f64(f64::NAN)),
        }
    }
    for t in rec.timings_ns {
        w.u32(t);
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
fn decode_tick(layout: &TickLayout, buf: &[u8], out: &mut TickRecord) {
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
    let truth_at = r.pos;
    if layout.truth {
        r.pos += (n + 1) * 12 * 8;
    }
    for t in &mut out.timings_ns {
        *t = r.u32();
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

fn encode_event(ev: &EventRecord, buf: &mut Vec<u8>) {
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

fn decode_event(buf: &[u8]) -> std::result::Result<EventRecord, String> {
    if buf.len() < EVENT_HEADER_SIZE {
        return Err(format!(
            "event message of {} bytes, expected at least {EVENT_HEADER_SIZE}",
            buf.len()
        ));
    }
    let mut r = Get { buf, pos: 0 };
    let version = r.u32();
    if version != LAYOUT_VERSION {
        return Err(format!(
            "event layout version {version}, this reader knows {LAYOUT_VERSION}"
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
fn log_time_ns(now_s: f64) -> u64 {
    if now_s.is_finite() && now_s > 0.0 {
        (now_s * 1e9) as u64
    } else {
        0
    }
}

// ------------------------------------------------------------------------------------------
// Recorder
// ------------------------------------------------------------------------------------------

/// Options of a [`Recorder`].
#[derive(Debug, Clone, PartialEq)]
pub struct RecorderOptions {
    /// Longest wall time from a record to its chunk being in the file (s): the writer thread
    /// wakes every half interval, writes what arrived as one chunk and flushes the file, so a
    /// `kill -9` loses at most about this much. In `(0, 0.1]`; default 0.05.
    pub flush_interval_s: f64,
    /// Whether ticks carry true frames (the simulated rig). Default false.
    pub truth: bool,
    /// The pressures the valves held when the run started (`n × [p1..p4]` Pa): the controller's
    /// starting command, which replay needs. Stored beside the configuration text.
    pub start_pressures: Option<Vec<[f64; 4]>>,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            flush_interval_s: 0.05,
            truth: false,
            start_pressures: None,
        }
    }
}

/// Bytes before a record in the hand-over buffer: kind u8 (0 tick, 1 event), length u32,
/// log time u64.
const ENTRY_HEADER: usize = 13;
const KIND_TICK: u8 = 0;
const KIND_EVENT: u8 = 1;
/// Initial capacity of each hand-over buffer (bytes): half a flush interval of ticks at
/// several kHz, so the buffers do not grow in normal runs.
const HANDOVER_CAPACITY: usize = 1 << 18;
/// Most bytes waiting for the writer thread before records are refused (a stalled disk).
const MAX_HANDOVER: usize = 64 << 20;

/// What the loop and the writer thread share.
struct Shared {
    /// Records handed over by the loop, framed as `ENTRY_HEADER` + message.
    front: Mutex<Vec<u8>>,
    /// Set by the writer thread when a write failed; the message is in `error`.
    failed: AtomicBool,
    error: Mutex<Option<String>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

enum Command {
    Flush(mpsc::Sender<()>),
    Finish,
}

/// Writes a run's recording: see the [module documentation](self).
///
/// The loop's side of a tick is an encode into a reused buffer and one copy into a hand-over
/// buffer under an uncontended lock (no allocation, no system call). A writer thread owns the
/// MCAP writer: every half flush interval it swaps the hand-over buffer for its own, writes the
/// records as one chunk and flushes the file to the OS. Dropping the recorder finishes the file
/// (summary and footer; errors then are ignored — call [`Recorder::finish`] to see them).
pub struct Recorder<W: Write + Send + 'static = BufWriter<File>> {
    layout: TickLayout,
    buf: Vec<u8>,
    event_buf: Vec<u8>,
    shared: Arc<Shared>,
    commands: Option<mpsc::Sender<Command>>,
    thread: Option<std::thread::JoinHandle<std::result::Result<W, String>>>,
    path: String,
}

fn mcap_error(path: &str, e: impl std::fmt::Display) -> Error {
    Error::Recording {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

impl Recorder<BufWriter<File>> {
    /// Creates (truncates) the file at `path` and writes the header, the configuration text and
    /// the channels.
    pub fn create(
        path: impl AsRef<Path>,
        n_segments: usize,
        config_text: &str,
        options: RecorderOptions,
    ) -> Result<Self> {
        let p = path.as_ref();
        let name = p.display().to_string();
        let file = File::create(p).map_err(|e| mcap_error(&name, e))?;
        Self::with_name(
            BufWriter::with_capacity(1 << 16, file),
            name,
            n_segments,
            config_text,
            options,
        )
    }
}

impl<W: Write + Send + 'static> Recorder<W> {
    /// A recorder writing to `writer` (a file, a pipe, a buffer).
    pub fn new(
        writer: W,
        n_segments: usize,
        config_text: &str,
        options: RecorderOptions,
    ) -> Result<Self> {
        Self::with_name(writer, "<writer>".into(), n_segments, config_text, options)
    }

    fn with_name(
        writer: W,
        path: String,
        n_segments: usize,
        config_text: &str,
        options: RecorderOptions,
    ) -> Result<Self> {
        let interval = options.flush_interval_s;
        if !(interval.is_finite() && interval > 0.0 && interval <= 0.1) {
            return Err(Error::Core(puj_core::Error::OutOfRange {
                argument: "flush_interval_s",
                index: String::new(),
                value: interval,
                min: 0.0,
                max: 0.1,
            }));
        }
        if n_segments == 0 || n_segments > u32::MAX as usize - 1 {
            return Err(Error::Core(puj_core::Error::OutOfRange {
                argument: "n_segments",
                index: String::new(),
                value: n_segments as f64,
                min: 1.0,
                max: (u32::MAX - 1) as f64,
            }));
        }
        let e = |err| mcap_error(&path, err);
        let layout = TickLayout::new(n_segments, options.truth);
        let opts = mcap::WriteOptions::new()
            .compression(None)
            .profile("puj")
            .library(format!("puj {}", env!("CARGO_PKG_VERSION")))
            .disable_seeking(true)
            .chunk_size(None);
        let mut writer = opts.create(NoSeek::new(writer)).map_err(e)?;
        let layout_json = layout.to_json();
        let header = BTreeMap::from([
            ("format".to_owned(), FORMAT_NAME.to_owned()),
            ("version".to_owned(), LAYOUT_VERSION.to_string()),
            ("n_segments".to_owned(), n_segments.to_string()),
            ("truth".to_owned(), options.truth.to_string()),
            ("tick_layout".to_owned(), layout_json.clone()),
            (
                "puj_version".to_owned(),
                env!("CARGO_PKG_VERSION").to_owned(),
            ),
            ("tick_topic".to_owned(), TICK_TOPIC.to_owned()),
            ("event_topic".to_owned(), EVENT_TOPIC.to_owned()),
        ]);
        writer
            .write_metadata(&Metadata {
                name: HEADER_METADATA.into(),
                metadata: header,
            })
            .map_err(e)?;
        writer
            .write_metadata(&Metadata {
                name: CONFIG_METADATA.into(),
                metadata: {
                    let mut m = BTreeMap::from([("toml".to_owned(), config_text.to_owned())]);
                    if let Some(p) = &options.start_pressures {
                        m.insert(
                            "start_pressures_pa".to_owned(),
                            serde_json::to_string(p).map_err(|err| mcap_error(&path, err))?,
                        );
                    }
                    m
                },
            })
            .map_err(e)?;
        let tick_schema = writer
            .add_schema(TICK_SCHEMA, SCHEMA_ENCODING, layout_json.as_bytes())
            .map_err(e)?;
        let event_schema = writer
            .add_schema(
                EVENT_SCHEMA,
                SCHEMA_ENCODING,
                event_layout_json().as_bytes(),
            )
            .map_err(e)?;
        let tick_channel = writer
            .add_channel(tick_schema, TICK_TOPIC, MESSAGE_ENCODING, &BTreeMap::new())
            .map_err(e)?;
        let event_channel = writer
            .add_channel(
                event_schema,
                EVENT_TOPIC,
                MESSAGE_ENCODING,
                &BTreeMap::new(),
            )
            .map_err(e)?;
        // Schemas and channels go out with the first chunk, so the file is readable from here.
        writer.flush().map_err(e)?;
        let shared = Arc::new(Shared {
            front: Mutex::new(Vec::with_capacity(HANDOVER_CAPACITY)),
            failed: AtomicBool::new(false),
            error: Mutex::new(None),
        });
        let (tx, rx) = mpsc::channel();
        let worker = Worker {
            writer,
            channels: [tick_channel, event_channel],
            shared: shared.clone(),
            wake: Duration::from_secs_f64(interval / 2.0),
        };
        let thread = std::thread::Builder::new()
            .name("puj-recorder".into())
            .spawn(move || worker.run(rx))
            .map_err(|err| mcap_error(&path, err))?;
        let mut buf = vec![0; ENTRY_HEADER + layout.size];
        buf[0] = KIND_TICK;
        buf[1..5].copy_from_slice(&(layout.size as u32).to_le_bytes());
        Ok(Self {
            buf,
            layout,
            event_buf: Vec::with_capacity(256),
            shared,
            commands: Some(tx),
            thread: Some(thread),
            path,
        })
    }

    /// The tick layout of this recording.
    pub fn layout(&self) -> &TickLayout {
        &self.layout
    }

    fn check_failed(&self) -> Result<()> {
        if self.shared.failed.load(Ordering::Acquire) {
            let message = lock(&self.shared.error)
                .clone()
                .unwrap_or_else(|| "the writer thread stopped".into());
            return Err(mcap_error(&self.path, message));
        }
        Ok(())
    }

    fn hand_over(&self, entry: &[u8]) -> Result<()> {
        let mut front = lock(&self.shared.front);
        if front.len() + entry.len() > MAX_HANDOVER {
            return Err(mcap_error(
                &self.path,
                format!(
                    "the writer thread falls behind: {} bytes wait to be written (limit {MAX_HANDOVER})",
                    front.len()
                ),
            ));
        }
        front.extend_from_slice(entry);
        Ok(())
    }

    /// Hands one tick to the writer thread. Shapes are checked (n + 1 frames and flags, n
    /// commands; truth only when the recorder has it); an error of the writer thread is
    /// reported here.
    pub fn record_tick(&mut self, rec: &TickRecord) -> Result<()> {
        self.check_failed()?;
        check_shape(&self.layout, rec).map_err(|e| match e {
            Error::Recording { message, .. } => mcap_error(&self.path, message),
            e => e,
        })?;
        self.buf[5..ENTRY_HEADER].copy_from_slice(&log_time_ns(rec.now_s).to_le_bytes());
        encode_tick(&self.layout, rec, &mut self.buf[ENTRY_HEADER..]);
        self.hand_over(&self.buf)
    }

    /// Hands one event to the writer thread (not for the per-tick path: it copies the text).
    pub fn record_event(&mut self, ev: &EventRecord) -> Result<()> {
        self.check_failed()?;
        let mut entry = std::mem::take(&mut self.event_buf);
        encode_event(ev, &mut entry);
        let len = (entry.len() as u32).to_le_bytes();
        let mut head = [0u8; ENTRY_HEADER];
        head[0] = KIND_EVENT;
        head[1..5].copy_from_slice(&len);
        head[5..].copy_from_slice(&log_time_ns(ev.now_s).to_le_bytes());
        entry.splice(0..0, head);
        let r = self.hand_over(&entry);
        self.event_buf = entry;
        r
    }

    /// Writes everything recorded so far as a chunk and flushes the file; blocks until done.
    pub fn flush(&mut self) -> Result<()> {
        self.check_failed()?;
        let (ack, done) = mpsc::channel();
        let sent = self
            .commands
            .as_ref()
            .is_some_and(|c| c.send(Command::Flush(ack)).is_ok());
        if !sent || done.recv().is_err() {
            self.check_failed()?;
            return Err(mcap_error(&self.path, "the writer thread stopped"));
        }
        self.check_failed()
    }

    /// Writes the last records, the summary and the footer, flushes and returns the writer.
    pub fn finish(mut self) -> Result<W> {
        if let Some(c) = self.commands.take() {
            let _ = c.send(Command::Finish);
        }
        let thread = self
            .thread
            .take()
            .expect("the thread is joined only here or on drop");
        match thread.join() {
            Ok(r) => r.map_err(|m| mcap_error(&self.path, m)),
            Err(_) => Err(mcap_error(&self.path, "the writer thread panicked")),
        }
    }
}

impl<W: Write + Send + 'static> Drop for Recorder<W> {
    fn drop(&mut self) {
        if let Some(c) = self.commands.take() {
            let _ = c.send(Command::Finish);
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// An error with its sources: `outer: inner: …`.
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut source = e.source();
    while let Some(inner) = source {
        s.push_str(": ");
        s.push_str(&inner.to_string());
        source = inner.source();
    }
    s
}

/// Records a failure of the writer thread for the loop to report.
fn fail(shared: &Shared, message: String) -> String {
    *lock(&shared.error) = Some(message.clone());
    shared.failed.store(true, Ordering::Release);
    message
}

/// The writer thread: owns the MCAP writer.
struct Worker<W: Write> {
    writer: mcap::Writer<NoSeek<W>>,
    channels: [u16; 2],
    shared: Arc<Shared>,
    wake: Duration,
}

impl<W: Write> Worker<W> {
    fn run(mut self, commands: mpsc::Receiver<Command>) -> std::result::Result<W, String> {
        if let Err(m) = self.serve(&commands) {
            return Err(fail(&self.shared, m));
        }
        let shared = self.shared.clone();
        let mut inner = self.writer.into_inner().into_inner();
        inner.flush().map_err(|e| fail(&shared, e.to_string()))?;
        Ok(inner)
    }

    fn serve(&mut self, commands: &mpsc::Receiver<Command>) -> std::result::Result<(), String> {
        let mut back = Vec::with_capacity(HANDOVER_CAPACITY);
        let mut sequence = 0u32;
        loop {
            let command = commands.recv_timeout(self.wake);
            match self.step(&command, &mut back, &mut sequence) {
                Ok(false) => {}
                Ok(true) => return Ok(()),
                // Record the failure while `command` (a flush's acknowledgement channel) is
                // still alive, so that the waiting loop finds the cause when it wakes.
                Err(m) => {
                    let m = fail(&self.shared, m);
                    drop(command);
                    return Err(m);
                }
            }
        }
    }

    /// Writes what was handed over and serves `command`; `Ok(true)` once the file is finished.
    fn step(
        &mut self,
        command: &std::result::Result<Command, mpsc::RecvTimeoutError>,
        back: &mut Vec<u8>,
        sequence: &mut u32,
    ) -> std::result::Result<bool, String> {
        std::mem::swap(&mut *lock(&self.shared.front), back);
        let wrote = !back.is_empty();
        self.write_entries(back, sequence)?;
        back.clear();
        match command {
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if wrote {
                    self.writer.flush().map_err(|e| chain(&e))?;
                }
                Ok(false)
            }
            Ok(Command::Flush(ack)) => {
                self.writer.flush().map_err(|e| chain(&e))?;
                let _ = ack.send(());
                Ok(false)
            }
            Ok(Command::Finish) | Err(mpsc::RecvTimeoutError::Disconnected) => {
                self.writer.finish().map_err(|e| chain(&e))?;
                Ok(true)
            }
        }
    }

    fn write_entries(
        &mut self,
        mut entries: &[u8],
        sequence: &mut u32,
    ) -> std::result::Result<(), String> {
        while entries.len() >= ENTRY_HEADER {
            let kind = entries[0];
            let len = u32::from_le_bytes(entries[1..5].try_into().expect("4 bytes")) as usize;
            let log_time = u64::from_le_bytes(entries[5..13].try_into().expect("8 bytes"));
            let data = &entries[ENTRY_HEADER..ENTRY_HEADER + len];
            let header = MessageHeader {
                channel_id: self.channels[(kind == KIND_EVENT) as usize],
                sequence: *sequence,
                log_time,
                publish_time: log_time,
            };
            *sequence = sequence.wrapping_add(1);
            self.writer
                .write_to_known_channel(&header, data)
                .map_err(|e| chain(&e))?;
            entries = &entries[ENTRY_HEADER + len..];
        }
        Ok(())
    }
}

// ------------------------------------------------------------------------------------------
// Reading
// ------------------------------------------------------------------------------------------

/// A recording read back: the header, the configuration text, the ticks and events in file
/// order. Reads complete files and files cut anywhere (killed writers): every chunk before the
/// cut comes back; a chunk cut in the middle is lost whole.
///
/// The ticks are kept as their raw messages (one buffer, fixed stride) and decoded on access:
/// [`Recording::tick_into`] decodes into a caller's [`TickRecord`] without allocating.
#[derive(Debug, Clone)]
pub struct Recording {
    /// Number of segments `n`.
    pub n_segments: usize,
    /// Layout version of the file.
    pub version: u32,
    /// The configuration text (TOML) of the run.
    pub config_text: String,
    /// The pressures the valves held at the start (`n × [p1..p4]` Pa), if recorded.
    pub start_pressures: Option<Vec<[f64; 4]>>,
    /// The header metadata, as written (`format`, `version`, `n_segments`, `tick_layout`, …).
    pub header: BTreeMap<String, String>,
    /// The tick layout.
    pub layout: TickLayout,
    /// The events, in file order.
    pub events: Vec<EventRecord>,
    /// Whether the file ended with its footer and end magic (not cut).
    pub complete: bool,
    /// Why reading stopped early, for a file that is not complete.
    pub stop_reason: Option<String>,
    ticks: Vec<u8>,
}

impl Recording {
    /// Reads the recording at `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let p = path.as_ref();
        let name = p.display().to_string();
        let bytes = std::fs::read(p).map_err(|e| mcap_error(&name, e))?;
        Self::from_bytes(&bytes).map_err(|e| match e {
            Error::Recording { message, .. } => Error::Recording {
                path: name,
                message,
            },
            e => e,
        })
    }

    /// Reads a recording from its bytes (possibly cut).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let bad = |message: String| Error::Recording {
            path: "<bytes>".into(),
            message,
        };
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_prevalidate_chunk_crcs(true)
                .with_record_length_limit(bytes.len().max(1 << 16)),
        );
        let mut pos = 0usize;
        let mut header: Option<BTreeMap<String, String>> = None;
        let mut layout: Option<TickLayout> = None;
        let mut config_text: Option<String> = None;
        let mut start_pressures: Option<Vec<[f64; 4]>> = None;
        let mut channels: BTreeMap<u16, String> = BTreeMap::new();
        let mut ticks: Vec<u8> = Vec::new();
        let mut events = Vec::new();
        let mut complete = false;
        let mut stop_reason = None;
        loop {
            let event = match reader.next_event() {
                None => {
                    complete = true;
                    break;
                }
                Some(Err(e)) => {
                    stop_reason = Some(if pos >= bytes.len() {
                        format!("cut at byte {pos}: {e}")
                    } else {
                        format!("at byte {pos}: {e}")
                    });
                    break;
                }
                Some(Ok(event)) => event,
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let k = need.min(bytes.len() - pos);
                    reader.insert(k).copy_from_slice(&bytes[pos..pos + k]);
                    reader.notify_read(k);
                    pos += k;
                }
                LinearReadEvent::Record { opcode, data } => {
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(r) => r,
                        Err(e) => {
                            stop_reason = Some(format!("bad record before byte {pos}: {e}"));
                            break;
                        }
                    };
                    match record {
                        Record::Metadata(m) if m.name == HEADER_METADATA => {
                            let l = parse_header(&m.metadata).map_err(bad)?;
                            layout = Some(l);
                            header = Some(m.metadata);
                        }
                        Record::Metadata(m) if m.name == CONFIG_METADATA => {
                            config_text = m.metadata.get("toml").cloned();
                            start_pressures = m
                                .metadata
                                .get("start_pressures_pa")
                                .and_then(|j| serde_json::from_str(j).ok());
                        }
                        Record::Channel(c) => {
                            channels.insert(c.id, c.topic);
                        }
                        Record::Message { header: h, data } => {
                            let Some(l) = &layout else {
                                return Err(bad(format!(
                                    "message before the {HEADER_METADATA} header"
                                )));
                            };
                            match channels.get(&h.channel_id).map(String::as_str) {
                                Some(TICK_TOPIC) => {
                                    check_tick_message(l, &data).map_err(|m| {
                                        bad(format!("tick {}: {m}", ticks.len() / l.size))
                                    })?;
                                    ticks.extend_from_slice(&data);
                                }
                                Some(EVENT_TOPIC) => {
                                    events.push(decode_event(&data).map_err(|m| {
                                        bad(format!("event {}: {m}", events.len()))
                                    })?);
                                }
                                _ => {}
                            }
                        }
                        _ => {}
                    }
                }
            }
        }
        let (Some(header), Some(layout)) = (header, layout) else {
            return Err(bad(format!(
                "not a puj recording: no {HEADER_METADATA} metadata in {} bytes{}",
                bytes.len(),
                stop_reason.map(|r| format!(" ({r})")).unwrap_or_default()
            )));
        };
        let Some(config_text) = config_text else {
            return Err(bad(format!(
                "no {CONFIG_METADATA} metadata with a `toml` entry in {} bytes",
                bytes.len()
            )));
        };
        Ok(Self {
            n_segments: layout.n_segments,
            version: layout.version,
            config_text,
            start_pressures,
            header,
            layout,
            events,
            complete,
            stop_reason,
            ticks,
        })
    }

    /// Number of ticks.
    pub fn len(&self) -> usize {
        self.ticks.len() / self.layout.size
    }

    /// Whether there are no ticks.
    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }

    /// Whether ticks carry true frames.
    pub fn has_truth(&self) -> bool {
        self.layout.truth
    }

    /// The raw message of tick `i` (`layout.size` bytes). Panics if `i >= len()`.
    pub fn raw_tick(&self, i: usize) -> &[u8] {
        let s = self.layout.size;
        &self.ticks[i * s..(i + 1) * s]
    }

    /// Decodes tick `i` into `out` (vectors resized to the recording's n; no allocation when
    /// `out` came from [`TickRecord::new`] with the same n and truth). Panics if `i >= len()`.
    pub fn tick_into(&self, i: usize, out: &mut TickRecord) {
        decode_tick(&self.layout, self.raw_tick(i), out);
    }

    /// Tick `i`, decoded. Panics if `i >= len()`.
    pub fn tick(&self, i: usize) -> TickRecord {
        let mut out = TickRecord::new(self.n_segments, self.layout.truth);
        self.tick_into(i, &mut out);
        out
    }

    /// The ticks in order, each decoded into a new record (use [`Recording::tick_into`] to
    /// reuse one).
    pub fn ticks(&self) -> impl ExactSizeIterator<Item = TickRecord> + '_ {
        (0..self.len()).map(|i| self.tick(i))
    }
}

fn parse_header(m: &BTreeMap<String, String>) -> std::result::Result<TickLayout, String> {
    let get = |k: &str| {
        m.get(k)
            .ok_or_else(|| format!("{HEADER_METADATA} metadata has no `{k}`"))
    };
    let format = get("format")?;
    if format != FORMAT_NAME {
        return Err(format!("format {format:?}, expected {FORMAT_NAME:?}"));
    }
    let version: u32 = get("version")?
        .parse()
        .map_err(|e| format!("version: {e}"))?;
    if version != LAYOUT_VERSION {
        return Err(format!(
            "layout version {version}; this reader knows version {LAYOUT_VERSION}"
        ));
    }
    let n: usize = get("n_segments")?
        .parse()
        .map_err(|e| format!("n_segments: {e}"))?;
    if n == 0 || n >= u32::MAX as usize {
        return Err(format!("n_segments = {n} is outside [1, {}]", u32::MAX - 1));
    }
    let truth: bool = get("truth")?.parse().map_err(|e| format!("truth: {e}"))?;
    let layout = TickLayout::new(n, truth);
    if get("tick_layout")? != &layout.to_json() {
        return Err(format!(
            "tick_layout differs from layout version {version} for n = {n} (truth = {truth})"
        ));
    }
    Ok(layout)
}

fn check_tick_message(layout: &TickLayout, data: &[u8]) -> std::result::Result<(), String> {
    if data.len() != layout.size {
        return Err(format!(
            "message of {} bytes, the layout has {}",
            data.len(),
            layout.size
        ));
    }
    let version = u32::from_le_bytes(data[0..4].try_into().expect("4 bytes"));
    let n = u32::from_le_bytes(data[4..8].try_into().expect("4 bytes"));
    if version != LAYOUT_VERSION || n as usize != layout.n_segments {
        return Err(format!(
            "version {version}, n = {n}; the header says version {LAYOUT_VERSION}, n = {}",
            layout.n_segments
        ));
    }
    Ok(())
}

// ------------------------------------------------------------------------------------------
// Synthetic records (tests of readers)
// ------------------------------------------------------------------------------------------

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
/// (b); `timings_ns` (6 × low 32 bits); if `truth`: `b` then `truth` ((n+1)·12 f) if set.
/// `tick = i`.
pub fn synthetic_tick(n_segments: usize, truth: bool, seed: u64, i: u64) -> TickRecord {
    let n = n_segments;
    let mut g = SplitMix64(seed ^ i.wrapping_mul(0xD1B5_4A32_D192_ED03));
    let mut r = TickRecord::new(n, truth);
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
    let (n, truth) = (recorder.layout.n_segments, recorder.layout.truth);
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

#[cfg(test)]
mod tests;

impl<W: Write + Send + 'static> crate::runner::Observer for Recorder<W> {
    fn tick(&mut self, record: &TickRecord) -> Result<()> {
        self.record_tick(record)
    }

    fn event(&mut self, event: &crate::safety::Event) -> Result<()> {
        self.record_event(&EventRecord {
            tick: event.tick,
            now_s: event.now_s,
            from: event.from as u8,
            to: event.to as u8,
            cause: event.cause.clone(),
        })
    }
}
