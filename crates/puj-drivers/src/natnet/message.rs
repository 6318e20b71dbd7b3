//! The messages of NatNet (OptiTrack Motive's streaming protocol), as plain data.
//!
//! Units are the server's: metres (Motive's default), quaternions `[qx, qy, qz, qw]`, in the
//! server's world frame. Layouts per version are described in `docs/natnet.md`.

use std::fmt;

/// Message ids of the NatNet header (u16, little endian).
pub mod id {
    /// Client → server: connect (sender info).
    pub const CONNECT: u16 = 0;
    /// Server → client: answer to CONNECT.
    pub const SERVERINFO: u16 = 1;
    /// Client → server: a text command.
    pub const REQUEST: u16 = 2;
    /// Server → client: the answer to a REQUEST.
    pub const RESPONSE: u16 = 3;
    /// Client → server: ask for the model definitions.
    pub const REQUEST_MODELDEF: u16 = 4;
    /// Server → client: the model definitions.
    pub const MODELDEF: u16 = 5;
    /// Client → server: ask for one frame.
    pub const REQUEST_FRAMEOFDATA: u16 = 6;
    /// Server → client: one frame of data.
    pub const FRAMEOFDATA: u16 = 7;
    /// Server → client: a text message.
    pub const MESSAGESTRING: u16 = 8;
    /// Client → server: disconnect.
    pub const DISCONNECT: u16 = 9;
    /// Client → server: keep a unicast subscription alive.
    pub const KEEPALIVE: u16 = 10;
    /// Client → server: echo request (u64 client stamp).
    pub const ECHOREQUEST: u16 = 12;
    /// Server → client: echo response (u64 client stamp, u64 server stamp).
    pub const ECHORESPONSE: u16 = 13;
    /// Client → broadcast: server discovery (sender info).
    pub const DISCOVERY: u16 = 14;
    /// Server → client: the request was not recognized.
    pub const UNRECOGNIZED_REQUEST: u16 = 100;

    /// Whether `id` is a NatNet message id (0 through 14, and 100); 11 is the server's
    /// disconnect-by-timeout, which this library neither sends nor decodes.
    pub fn is_natnet(id: u16) -> bool {
        matches!(id, 0..=14 | UNRECOGNIZED_REQUEST)
    }
}

/// A NatNet protocol version (`major.minor.build.revision`, one byte each).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Version {
    pub major: u8,
    pub minor: u8,
    pub build: u8,
    pub revision: u8,
}

impl Version {
    /// NatNet 3.0 (Motive 2.0–2.1).
    pub const V3_0: Self = Self::new(3, 0);
    /// NatNet 3.1 (Motive 2.2–2.3).
    pub const V3_1: Self = Self::new(3, 1);
    /// NatNet 4.0 (Motive 3.0).
    pub const V4_0: Self = Self::new(4, 0);
    /// NatNet 4.1 (Motive 3.1): byte sizes after every section count, assets, precision stamps.
    pub const V4_1: Self = Self::new(4, 1);
    /// NatNet 4.2 (Motive 3.3): rigid-body descriptions carry a rotation offset.
    pub const V4_2: Self = Self::new(4, 2);
    /// The oldest version the decoder reads.
    pub const OLDEST: Self = Self::V3_0;

    /// `major.minor.0.0`.
    pub const fn new(major: u8, minor: u8) -> Self {
        Self {
            major,
            minor,
            build: 0,
            revision: 0,
        }
    }

    /// From the four bytes of a SERVERINFO.
    pub const fn from_bytes(b: [u8; 4]) -> Self {
        Self {
            major: b[0],
            minor: b[1],
            build: b[2],
            revision: b[3],
        }
    }

    /// The four wire bytes.
    pub const fn to_bytes(self) -> [u8; 4] {
        [self.major, self.minor, self.build, self.revision]
    }

    /// `(major, minor)`, the part that selects a layout.
    pub const fn major_minor(self) -> (u8, u8) {
        (self.major, self.minor)
    }

    /// Whether the decoder reads this version (3.0 through 4.x; 4.3+ is read with the 4.2
    /// layout, its per-section sizes skipping what it added).
    pub fn is_supported(self) -> bool {
        self.major == 3 || self.major == 4
    }

    /// From 4.1: an i32 byte size follows every frame section count and model-definition type.
    pub fn has_sizes(self) -> bool {
        self.major_minor() >= (4, 1)
    }

    /// From 4.1: the frame has an asset section and a precision timestamp.
    pub fn has_assets(self) -> bool {
        self.has_sizes()
    }

    /// From 4.0: rigid-body descriptions name their markers.
    pub fn has_marker_names(self) -> bool {
        self.major >= 4
    }

    /// From 4.2: rigid-body descriptions carry a rotation offset.
    pub fn has_rotation_offset(self) -> bool {
        self.major_minor() >= (4, 2)
    }
}

impl fmt::Display for Version {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}.{}.{}.{}",
            self.major, self.minor, self.build, self.revision
        )
    }
}

/// Who sent a CONNECT, DISCOVERY or SERVERINFO: a 256-byte NUL-padded name and two versions.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SenderInfo {
    /// Application name (at most 255 bytes on the wire).
    pub name: String,
    /// Application version.
    pub app_version: [u8; 4],
    /// NatNet version the sender speaks.
    pub natnet_version: Version,
}

/// The connection part of a SERVERINFO (present from NatNet 3.0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ConnectionInfo {
    /// Ticks per second of the camera clock (the u64 stamps of a frame).
    pub clock_frequency_hz: u64,
    /// The server's data port.
    pub data_port: u16,
    /// Whether the server streams multicast.
    pub multicast: bool,
    /// The multicast group (IPv4 octets).
    pub multicast_group: [u8; 4],
}

/// SERVERINFO: the server's answer to CONNECT.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ServerInfo {
    pub sender: SenderInfo,
    /// `None` for servers older than NatNet 3.0.
    pub connection: Option<ConnectionInfo>,
}

/// A rigid body of a frame (also inside skeletons and assets).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigidBody {
    /// Streaming id.
    pub id: i32,
    /// Pivot position (m).
    pub position: [f32; 3],
    /// Orientation quaternion `[qx, qy, qz, qw]`.
    pub rotation: [f32; 4],
    /// Mean marker error (m).
    pub mean_error: f32,
    /// Flags; bit 0 = tracking valid.
    pub params: u16,
}

impl RigidBody {
    /// Params bit 0: the body was tracked in this frame.
    pub fn tracking_valid(&self) -> bool {
        self.params & 1 != 0
    }
}

/// A named marker set of a frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MarkerSet {
    pub name: String,
    /// Marker positions (m).
    pub markers: Vec<[f32; 3]>,
}

/// A labeled marker (also the markers of an asset).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LabeledMarker {
    /// `model id << 16 | marker id`.
    pub id: i32,
    /// Position (m).
    pub position: [f32; 3],
    /// Marker size (m).
    pub size: f32,
    /// Flags (bit 0 occluded, bit 1 point-cloud solved, bit 2 model solved, …).
    pub params: u16,
    /// Residual (m).
    pub residual: f32,
}

/// A skeleton of a frame: its bones as rigid bodies.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Skeleton {
    pub id: i32,
    pub rigid_bodies: Vec<RigidBody>,
}

/// An asset of a frame (NatNet ≥ 4.1): its rigid bodies and markers.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Asset {
    pub id: i32,
    pub rigid_bodies: Vec<RigidBody>,
    pub markers: Vec<LabeledMarker>,
}

/// A force plate or device of a frame: per channel, the analog samples of this frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Analog {
    pub id: i32,
    /// `channels[c]` = the samples of channel `c`.
    pub channels: Vec<Vec<f32>>,
}

/// One frame of data (FRAMEOFDATA).
///
/// Stamps: `timestamp_s` is the server's software time (s since Motive started);
/// `camera_mid_exposure`, `camera_data_received` and `transmit` are camera-clock ticks
/// (ticks per second in [`ConnectionInfo::clock_frequency_hz`]); the precision timestamp
/// (≥ 4.1, else zero) is PTP-style seconds and a fraction of 2³².
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameOfData {
    pub frame_number: i32,
    pub marker_sets: Vec<MarkerSet>,
    /// The legacy "other markers" (unlabeled) section (m).
    pub unlabeled_markers: Vec<[f32; 3]>,
    pub rigid_bodies: Vec<RigidBody>,
    pub skeletons: Vec<Skeleton>,
    /// Empty before 4.1.
    pub assets: Vec<Asset>,
    pub labeled_markers: Vec<LabeledMarker>,
    pub force_plates: Vec<Analog>,
    pub devices: Vec<Analog>,
    pub timecode: u32,
    pub timecode_subframe: u32,
    /// Server software time (s).
    pub timestamp_s: f64,
    pub camera_mid_exposure: u64,
    pub camera_data_received: u64,
    pub transmit: u64,
    /// Precision timestamp, whole seconds (≥ 4.1).
    pub precision_s: u32,
    /// Precision timestamp, fraction of a second in units of 2⁻³² s (≥ 4.1).
    pub precision_fraction: u32,
    /// Flags; bit 0 = recording, bit 1 = tracked models changed.
    pub params: u16,
}

impl FrameOfData {
    /// Params bit 1: the tracked models changed (re-request the model definitions).
    pub fn models_changed(&self) -> bool {
        self.params & 2 != 0
    }

    /// The rigid body with streaming id `id`, if present.
    pub fn rigid_body(&self, id: i32) -> Option<&RigidBody> {
        self.rigid_bodies.iter().find(|b| b.id == id)
    }
}

/// A marker of a rigid-body description.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RigidBodyMarker {
    /// Offset from the body's pivot (m).
    pub offset: [f32; 3],
    /// Active label (0 for passive markers).
    pub active_label: i32,
    /// Name (≥ 4.0; empty before).
    pub name: String,
}

/// A rigid-body description.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RigidBodyDescription {
    pub name: String,
    /// Streaming id (the `id` of [`RigidBody`]).
    pub id: i32,
    /// Parent id (−1: none).
    pub parent_id: i32,
    /// Position offset from the parent (m).
    pub offset: [f32; 3],
    /// Rotation offset `[qx, qy, qz, qw]` (≥ 4.2; identity before).
    pub rotation_offset: [f32; 4],
    pub markers: Vec<RigidBodyMarker>,
}

/// A force-plate description.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ForcePlateDescription {
    pub id: i32,
    pub serial: String,
    /// Width and length (m… in the server's units).
    pub width: f32,
    pub length: f32,
    pub origin: [f32; 3],
    /// 12 × 12 calibration matrix, row major.
    pub calibration: Vec<f32>,
    /// 4 corners × xyz.
    pub corners: [[f32; 3]; 4],
    pub plate_type: i32,
    pub channel_data_type: i32,
    pub channel_names: Vec<String>,
}

/// A peripheral-device description.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DeviceDescription {
    pub id: i32,
    pub name: String,
    pub serial: String,
    pub device_type: i32,
    pub channel_data_type: i32,
    pub channel_names: Vec<String>,
}

/// A camera description.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraDescription {
    pub name: String,
    pub position: [f32; 3],
    /// `[qx, qy, qz, qw]`.
    pub orientation: [f32; 4],
}

/// One entry of the model definitions.
#[derive(Debug, Clone, PartialEq)]
pub enum DataDescription {
    /// Type 0: a marker set and its marker names.
    MarkerSet { name: String, markers: Vec<String> },
    /// Type 1.
    RigidBody(RigidBodyDescription),
    /// Type 2: a skeleton and its bones.
    Skeleton {
        name: String,
        id: i32,
        rigid_bodies: Vec<RigidBodyDescription>,
    },
    /// Type 3.
    ForcePlate(ForcePlateDescription),
    /// Type 4.
    Device(DeviceDescription),
    /// Type 5.
    Camera(CameraDescription),
    /// Any other type (assets, type 6, and types of newer versions), kept as raw bytes: only
    /// from 4.1, whose per-entry sizes let the decoder skip it.
    Other { kind: i32, bytes: Vec<u8> },
}

/// MODELDEF: the model definitions.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModelDefs {
    pub descriptions: Vec<DataDescription>,
}

impl ModelDefs {
    /// The rigid-body descriptions (top level only), in order.
    pub fn rigid_bodies(&self) -> impl Iterator<Item = &RigidBodyDescription> {
        self.descriptions.iter().filter_map(|d| match d {
            DataDescription::RigidBody(b) => Some(b),
            _ => None,
        })
    }

    /// The streaming id of the top-level rigid body named `name`.
    pub fn rigid_body_id(&self, name: &str) -> Option<i32> {
        self.rigid_bodies().find(|b| b.name == name).map(|b| b.id)
    }
}

/// A decoded NatNet message.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    Connect(SenderInfo),
    ServerInfo(ServerInfo),
    /// A text command (NUL-terminated on the wire).
    Request(String),
    /// The raw answer to a REQUEST (its meaning depends on the request: text or an i32).
    Response(Vec<u8>),
    RequestModelDef,
    ModelDefs(ModelDefs),
    RequestFrameOfData,
    FrameOfData(Box<FrameOfData>),
    MessageString(String),
    Disconnect,
    KeepAlive,
    EchoRequest(u64),
    EchoResponse {
        request: u64,
        server: u64,
    },
    Discovery(SenderInfo),
    UnrecognizedRequest,
    /// An id this decoder does not know, with its raw payload.
    Unknown {
        id: u16,
        payload: Vec<u8>,
    },
}
