//! # puj-emu
//!
//! The peers of puj's drivers, for tests and for an arm that is not there:
//!
//! * [`natnet_server`]: a NatNet server made of the drivers' encoder;
//! * [`modbus_server`]: a Modbus TCP server on loopback whose holding registers are valve
//!   set-points;
//! * [`emulate`]: the emulated arm, a simulated rig in real time behind both servers
//!   (`docs/emulate.md`).
//!
//! Nothing here is linked into `puj-ctl`; it takes this crate only for its tests.

pub mod emulate;
pub mod modbus_server;
pub mod natnet_server;

pub use emulate::{Emulator, EmulatorOptions};
pub use modbus_server::ModbusServer;
pub use natnet_server::{NatNetServer, NatNetServerOptions, ServerStats};
