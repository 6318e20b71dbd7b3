//! NatNet, the streaming protocol of OptiTrack Motive: a decoder and encoder for NatNet 3.0
//! through 4.2, the client (command-port handshake, unicast and multicast data),
//! and [`NatNetSource`], which maps rigid bodies to the arm's segment-end frames. The server side
//! (the emulated arm's motion capture, the tests' peer) is `puj_emu::natnet_server`.
//!
//! The protocol, its versions and the choices made here are described in `docs/natnet.md`.

pub mod client;
pub mod decode;
pub mod encode;
pub mod message;
pub mod source;

pub use client::{NatNetClient, NatNetClientConfig, ReceivedFrame};
pub use decode::{DecodeError, decode, decode_frame_into, message_id};
pub use encode::{EncodeError, encode, encode_frame_into, encode_into};
pub use message::*;
pub use source::{NatNetSource, SourceBody};

/// Default command port of a NatNet server.
pub const COMMAND_PORT: u16 = 1510;
/// Default data port.
pub const DATA_PORT: u16 = 1511;
/// Default multicast group.
pub const MULTICAST_GROUP: [u8; 4] = [239, 255, 42, 99];

impl From<DecodeError> for puj_io::Error {
    /// A packet that could not be decoded is bad input (the offset and expectation inside).
    fn from(e: DecodeError) -> Self {
        Self::Input {
            argument: "NatNet packet".into(),
            message: e.to_string(),
        }
    }
}

impl From<EncodeError> for puj_io::Error {
    /// A message that could not be encoded is bad input.
    fn from(e: EncodeError) -> Self {
        Self::Input {
            argument: "NatNet message".into(),
            message: e.to_string(),
        }
    }
}
