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

use crate::runner::{EventRecord, TickRecord};
use crate::{Error, Result};

// The live view queues ticks in the recording's layout.
#[cfg(feature = "live")]
pub(crate) use codec::{check_shape, log_time_ns};
pub use layout::{Field, TickLayout};
pub use reader::Recording;
#[cfg(any(test, feature = "test-util"))]
pub use synthetic::{SplitMix64, synthetic_event, synthetic_tick, write_synthetic};
pub use writer::{Recorder, RecorderOptions};

/// Version of the tick and event layouts written; the first field of every tick and event
/// message. Version 2 added the estimate `q_hat` and the estimate stage's time, version 3 the
/// load estimate `load_kg`; the reader also reads versions 1 and 2
/// ([`TickLayout::version_1`], [`TickLayout::version_2`]), whose ticks decode with
/// `step.load_kg` NaN (not recorded). The event layout is the same in every version.
pub const LAYOUT_VERSION: u32 = 3;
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

/// A [`Error::Recording`] naming `path`.
fn mcap_error(path: &str, e: impl std::fmt::Display) -> Error {
    Error::Recording {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

#[cfg(test)]
mod file_tests;
#[cfg(test)]
mod tests;

impl<W: std::io::Write + Send + 'static> crate::runner::Observer for Recorder<W> {
    fn tick(&mut self, record: &TickRecord) -> Result<()> {
        self.record_tick(record)
    }

    fn event(&mut self, event: &crate::safety::Event) -> Result<()> {
        self.record_event(&EventRecord::from(event))
    }
}
