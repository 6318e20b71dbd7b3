//! # puj-drivers
//!
//! The real devices of puj, behind the [`puj_io::Source`] and [`puj_io::Sink`] traits:
//!
//! * [`natnet`] (feature `natnet`): the NatNet (OptiTrack Motive) decoder, encoder and client,
//!   and [`natnet::NatNetSource`], the motion-capture source of the loop;
//! * [`valves`]: the valve sinks, Modbus TCP (feature `modbus`) and puj's serial frame
//!   (feature `serial`), and [`valves::open`], the sink `[valves]` asks for.
//!
//! Driver errors are [`puj_io::Error`] values naming the device.

#[cfg(feature = "natnet")]
pub mod natnet;
pub mod valves;

use puj_core::Config;
#[cfg(feature = "natnet")]
use puj_core::config::mocap::MocapBackend;
use puj_io::{Result, Sink, Source};

/// The motion-capture source `[mocap]` asks for, connected (NatNet, `backend = "natnet"`; the
/// other backends are read by the Python package). Errors name the key or the device.
pub fn open_source(config: &Config) -> Result<Box<dyn Source + Send>> {
    #[cfg(feature = "natnet")]
    if config.mocap.backend == MocapBackend::Natnet {
        return Ok(Box::new(natnet::NatNetSource::from_config(&config.mocap)?));
    }
    Err(puj_io::Error::Input {
        argument: "mocap.backend".into(),
        message: format!(
            "{:?} has no source in the Rust drivers (they read backend = \"natnet\", cargo \
             feature natnet)",
            config.mocap.backend
        ),
    })
}

/// The valve sink `[valves]` asks for, connected ([`valves::open`]).
pub fn open_sink(config: &Config) -> Result<Box<dyn Sink + Send>> {
    valves::open(config)
}
