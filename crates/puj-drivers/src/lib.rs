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
