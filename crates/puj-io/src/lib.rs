//! # puj-io
//!
//! The loop every front end of puj shares (Python's `puj.io`, the `puj-ctl` binary):
//! measurement → estimate → controller → safety supervisor → valves, read → update → write at a
//! fixed rate with the measured period passed in. See `docs/architecture.md`.
//!
//! * [`measurement`]: [`Measurement`], what a motion-capture source reports per frame;
//! * [`device`]: the [`Source`], [`Sink`] and [`Clock`] traits, a dummy of each, and
//!   [`Shared`] (one device behind several roles, e.g. the simulated rig);
//! * [`clock`]: the process-wide monotonic time base and the wall and manual clocks;
//! * [`thread`]: [`thread::StoppableThread`] (stop flag, joined on drop) and [`thread::lock`],
//!   the poison-ignoring lock of the devices' shared state;
//! * [`session`]: what both front ends assemble around a run (the `--sim` rig, the recorder,
//!   replay from a file);
//! * [`record`]: the MCAP recording of a run ([`record::Recorder`]) and its reader
//!   ([`record::Recording`]), with the standard channels in Foxglove's schemas
//!   ([`record::foxglove`]);
//! * `live` (feature `live`): the live view, the standard channels served over the Foxglove
//!   WebSocket protocol while the loop runs.
//!
//! Times are seconds (f64) on one monotonic time base per run: [`clock::monotonic_s`] for real
//! devices, simulated time for the simulated rig, recorded time on replay. Pressures are
//! `n × [p1, p2, p3, p4]` gauge pressures in Pa.

pub mod clock;
pub mod device;
pub mod error;
#[cfg(feature = "live")]
pub mod live;
pub mod measurement;
pub mod record;
pub mod reference;
pub mod replay;
pub mod rig;
pub mod runner;
pub mod safety;
pub mod session;
pub mod thread;

pub use clock::{Clock, ManualClock, WallClock};
pub use device::{NullSink, ScriptedSource, Shared, Sink, Source};
pub use error::{Error, ErrorKind, Result};
pub use measurement::Measurement;
pub use record::{Recorder, Recording};
pub use reference::{Reference, Trajectory};
pub use runner::{Devices, Observer, RunOptions, RunReport, Runner, TickRecord};
pub use safety::{Event, SafetyState, Supervisor};

/// Shared helpers of the unit tests.
#[cfg(test)]
pub(crate) use puj_core::testing;
