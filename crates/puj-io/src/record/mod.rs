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
//! * channel [`EVENT_TOPIC`]: one [`EventRecord`] per safety-state transition or notable event;
//! * the standard channels ([`foxglove`]): the same ticks and events in Foxglove's schemas
//!   (`/tf`, the scene, the pressures as JSON, the safety log), written by the writer thread
//!   from the puj messages into the same chunks.
//!
//! A writer thread owns the MCAP writer; the loop hands records over without allocating or
//! making system calls. Chunks are uncompressed; the writer thread closes one and writes it,
//! in one piece, at least every [`RecorderOptions::flush_interval_s`] of wall time, so a file cut
//! anywhere (a killed writer) reads back every chunk before the cut ([`Recording::open`]).
//!
//! The parts: `layout` (the tick layout and its JSON description), `codec` (the encoding of
//! ticks and events), [`foxglove`] (the standard channels), `writer` ([`Recorder`]), `reader`
//! ([`Recording`]) and, for tests and benches only (feature `test-util`), `synthetic`
//! (deterministic pseudo-random recordings).

mod codec;
pub mod foxglove;
mod layout;
mod reader;
#[cfg(any(test, feature = "test-util"))]
mod synthetic;
mod writer;

use puj_core::Pose;
use puj_core::control::StepInfo;

use crate::{Error, Measurement, Result};

// The live view queues ticks in the recording's layout.
#[cfg(feature = "live")]
pub(crate) use codec::{check_shape, decode_tick, encode_tick, log_time_ns};
pub use layout::{Field, TickLayout};
pub use reader::Recording;
#[cfg(any(test, feature = "test-util"))]
pub use synthetic::{SplitMix64, synthetic_event, synthetic_tick, write_synthetic};
pub use writer::{Recorder, RecorderOptions};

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

/// One control tick, everything replay needs. Times are seconds on the run's clock (see
/// [`crate::clock`]); pressures are gauge pressures in Pa, `n × [p1, p2, p3, p4]`.
#[derive(Debug, Clone, PartialEq)]
pub struct TickRecord {
    /// Index of the tick since the run started.
    pub tick: u64,
    /// Start of the tick on the run's clock (s).
    pub now_s: f64,
    /// Measured period handed to the controller (s).
    pub dt_s: f64,
    /// `now_s` minus the tick's deadline (s); ≥ 0 for a late tick.
    pub lateness_s: f64,
    /// Whether `read()` delivered a new measurement this tick.
    pub fresh: bool,
    /// The measurement the tick used: stamps (s), sequence number, `n + 1` frames, `n + 1`
    /// validity flags.
    pub measurement: Measurement,
    /// Target pose in the measurement's world frame (identity rotation for a position target).
    pub target: Pose,
    /// Whether the target is a full pose (else only its translation counts).
    pub target_is_pose: bool,
    /// Target velocity `[v; ω]` (m/s, rad/s, world frame), if the reference gives one.
    pub target_velocity: Option<[f64; 6]>,
    /// Whether the controller step ran this tick.
    pub controller_ran: bool,
    /// The controller's output before the safety limits (`n × 4` Pa; NaN where it did not run).
    pub command_raw: Vec<[f64; 4]>,
    /// What was written to the sink after the limits (`n × 4` Pa; zeros when vented).
    pub command: Vec<[f64; 4]>,
    /// Safety state after the tick: 0 run, 1 hold, 2 vented, 3 fault (latched).
    pub safety_state: u8,
    /// The controller's diagnostics (position error m, orientation error rad, damping λ,
    /// pressure- and rate-limit flags).
    pub step: StepInfo,
    /// Wall time of the stages read, check, update, limit, write, record (ns).
    pub timings_ns: [u32; 6],
    /// True frames `{S0..Sn}` (`n + 1` poses) where the source knows them (simulation).
    pub truth: Option<Vec<Pose>>,
}

impl TickRecord {
    /// A record for `n_segments` segments with every value zero / identity / false (the
    /// measurement as [`Measurement::empty`]), true frames allocated when `truth`: the buffer
    /// a runner fills every tick without allocating.
    pub fn new(n_segments: usize, truth: bool) -> Self {
        Self {
            tick: 0,
            now_s: 0.0,
            dt_s: 0.0,
            lateness_s: 0.0,
            fresh: false,
            measurement: Measurement::empty(n_segments + 1),
            target: Pose::identity(),
            target_is_pose: false,
            target_velocity: None,
            controller_ran: false,
            command_raw: vec![[0.0; 4]; n_segments],
            command: vec![[0.0; 4]; n_segments],
            safety_state: 0,
            step: StepInfo::default(),
            timings_ns: [0; 6],
            truth: truth.then(|| vec![Pose::identity(); n_segments + 1]),
        }
    }

    /// Number of segments `n` (the length of `command`).
    pub fn n_segments(&self) -> usize {
        self.command.len()
    }
}

/// A safety-state transition or another notable event.
#[derive(Debug, Clone, PartialEq)]
pub struct EventRecord {
    /// Tick at which it happened.
    pub tick: u64,
    /// Time on the run's clock (s).
    pub now_s: f64,
    /// Safety state before (0 run, 1 hold, 2 vented, 3 fault).
    pub from: u8,
    /// Safety state after.
    pub to: u8,
    /// What caused it, in words.
    pub cause: String,
}

/// A [`Error::Recording`] naming `path`.
fn mcap_error(path: &str, e: impl std::fmt::Display) -> Error {
    Error::Recording {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

#[cfg(test)]
mod tests;

impl<W: std::io::Write + Send + 'static> crate::runner::Observer for Recorder<W> {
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
