//! # puj-ctl
//!
//! The standalone controller of puj: the shared loop of `puj-io` on the configured drivers
//! (NatNet motion capture, Modbus TCP or serial valves) or on the simulated rig of
//! `puj run --sim`, driven by the same TOML as the Python package and recording in the same
//! MCAP format. The binary (`src/main.rs`) parses arguments and prints; what it runs is here:
//!
//! * [`session`]: one run — devices, recorder, `--realtime`, the loop ([`session::execute`]);
//! * [`live`]: run-time targets over local UDP or stdin, as a [`puj_io::Reference`];
//! * [`check`]: `puj-ctl check`, each configured device once;
//! * [`realtime`]: memory lock, `SCHED_FIFO`, CPU affinity;
//! * [`summary`]: the deadline statistics printed and recorded on exit;
//! * [`error`]: the error type and the exit codes.
//!
//! See `docs/puj-ctl.md`.

pub mod check;
pub mod error;
pub mod live;
pub mod realtime;
pub mod session;
pub mod summary;

pub use error::{Error, Exit, Result};
pub use live::LiveTarget;
pub use session::{LoopOptions, Outcome, RecordTo, execute};
