//! # puj-io
//!
//! The loop every front end of puj shares (Python's `puj.io`, the `puj-ctl` binary):
//! measurement → estimate → controller → safety supervisor → valves, read → update → write at a
//! fixed rate with the measured period passed in. See `docs/architecture.md`.
//!
//! * [`measurement`]: [`Measurement`], what a motion-capture source reports per frame;
//! * [`device`]: the [`Source`], [`Sink`] and [`Clock`] traits, a dummy of each, and
//!   [`Shared`] (one device behind several roles, e.g. the simulated rig);
//! * [`clock`]: the process-wide monotonic time base and the wall and manual clocks.
//!
//! Times are seconds (f64) on one monotonic time base per run: [`clock::monotonic_s`] for real
//! devices, simulated time for the simulated rig, recorded time on replay. Pressures are
//! `n × [p1, p2, p3, p4]` gauge pressures in Pa.

pub mod clock;
pub mod device;
pub mod error;
pub mod measurement;
#[cfg(feature = "natnet")]
pub mod natnet;

pub use clock::{Clock, ManualClock, WallClock};
pub use device::{NullSink, ScriptedSource, Shared, Sink, Source};
pub use error::{Error, Result};
pub use measurement::Measurement;
