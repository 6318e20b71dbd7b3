//! The NatNet encoder (server side, and client commands): [`Message`] → bytes of one packet
//! for a chosen version. Used by the emulated arm and the tests; [`super::decode()`] reads back
//! exactly what this writes (`decode(encode(m, v), v) == m` for messages valid at `v`).

use super::message::*;

/// Why a message could not be encoded for a version.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The payload does not fit the header's u16 byte count.
    #[error("NatNet payload of {bytes} bytes exceeds the 65535 a packet can carry")]
    TooLong { bytes: usize },
    /// A string with an interior NUL (it would end early on the wire).
    #[error("NatNet {what} {value:?} contains a NUL byte")]
    Nul { what: &'static str, value: String },
    /// A sender name longer than its 255-byte field.
    #[error("NatNet sender name has {bytes} bytes, at most 255 fit")]
    NameTooLong { bytes: usize },
    /// A field the version cannot carry (assets or raw descriptions before 4.1, …).
    #[error("NatNet {version} cannot carry {what}")]
    NotInVersion {
        version: Version,
        what: &'static str,
    },
    /// A force-plate calibration matrix that is not 12 × 12.
    #[error("NatNet force plate calibration has {len} values, expected 144")]
    Calibration { len: usize },
    /// A count beyond i32.
    #[error("NatNet {what} count {count} exceeds i32")]
    Count { what: &'static str, count: usize },
    /// The version is not one the encoder writes.
    #[error("NatNet version {version} is not supported (3.0 through 4.2)")]
    UnsupportedVersion { version: Version },
}

type Result<T> = std::result::Result<T, EncodeError>;

struct Writer<'a> {
    out: &'a mut Vec<u8>,
}

impl Writer<'_> {
    fn bytes(&mut self, b: &[u8]) {
        self.out.extend_from_slice(b);
    }
    fn u16(&mut self, v: u16) {
        self.bytes(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.bytes(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.bytes(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.bytes(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.bytes(&v.to_le_bytes());
    }
    fn floats(&mut self, v: &[f32]) {
        v.iter().for_each(|x| self.f32(*x));
    }
    fn count(&mut self, n: usize, what: &'static str) -> Result<()> {
        let n = i32::try_from(n).map_err(|_| EncodeError::Count { what, count: n })?;
        self.i32(n);
        Ok(())
    }
    fn string(&mut self, s: &str, what: &'static str) -> Result<()> {
        if s.as_bytes().contains(&0) {
            return Err(EncodeError::Nul {
                what,
                value: s.to_owned(),
            });
        }
        self.bytes(s.as_bytes());
        self.bytes(&[0]);
        Ok(())
    }
    /// From 4.1: a placeholder byte size to patch with [`Writer::end_sized`].
    fn begin_sized(&mut self, sized: bool) -> Option<usize> {
        sized.then(|| {
            self.i32(0);
            self.out.len()
        })
    }
    fn end_sized(&mut self, at: Option<usize>) -> Result<()> {
        if let Some(at) = at {
            let size = self.out.len() - at;
            let size = i32::try_from(size).map_err(|_| EncodeError::Count {
                what: "section byte",
                count: size,
            })?;
            self.out[at - 4..at].copy_from_slice(&size.to_le_bytes());
        }
        Ok(())
    }
    /// A frame section: count, (4.1+) size, items.
    fn section<T>(
        &mut self,
        sized: bool,
        items: &[T],
        what: &'static str,
        mut each: impl FnMut(&mut Self, &T) -> Result<()>,
    ) -> Result<()> {
        self.count(items.len(), what)?;
        let at = self.begin_sized(sized);
        for it in items {
            each(self, it)?;
        }
        self.end_sized(at)
    }
}

/// Encodes `message` as one packet (header included) for `version`.
pub fn encode(message: &Message, version: Version) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    encode_into(message, version, &mut out)?;
    Ok(out)
}

/// Encodes `message` into `out` (cleared first), reusing its capacity.
pub fn encode_into(message: &Message, version: Version, out: &mut Vec<u8>) -> Result<()> {
    if !version.is_supported() {
        return Err(EncodeError::UnsupportedVersion { version });
    }
    out.clear();
    out.extend_from_slice(&[0; 4]);
    let mut w = Writer { out };
    let id = match message {
        Message::Connect(s) => {
            sender_info(&mut w, s)?;
            id::CONNECT
        }
        Message::Discovery(s) => {
            sender_info(&mut w, s)?;
            id::DISCOVERY
        }
        Message::ServerInfo(s) => {
            sender_info(&mut w, &s.sender)?;
            if let Some(c) = &s.connection {
                w.u64(c.clock_frequency_hz);
                w.u16(c.data_port);
                w.bytes(&[u8::from(c.multicast)]);
                w.bytes(&c.multicast_group);
            }
            id::SERVERINFO
        }
        Message::Request(s) => {
            w.string(s, "request")?;
            id::REQUEST
        }
        Message::MessageString(s) => {
            w.string(s, "message string")?;
            id::MESSAGESTRING
        }
        Message::Response(b) => {
            w.bytes(b);
            id::RESPONSE
        }
        Message::RequestModelDef => id::REQUEST_MODELDEF,
        Message::RequestFrameOfData => id::REQUEST_FRAMEOFDATA,
        Message::Disconnect => id::DISCONNECT,
        Message::KeepAlive => id::KEEPALIVE,
        Message::UnrecognizedRequest => id::UNRECOGNIZED_REQUEST,
        Message::EchoRequest(t) => {
            w.u64(*t);
            id::ECHOREQUEST
        }
        Message::EchoResponse { request, server } => {
            w.u64(*request);
            w.u64(*server);
            id::ECHORESPONSE
        }
        Message::ModelDefs(m) => {
            model_defs(&mut w, m, version)?;
            id::MODELDEF
        }
        Message::FrameOfData(f) => {
            frame(&mut w, f, version)?;
            id::FRAMEOFDATA
        }
        Message::Unknown { id, payload } => {
            w.bytes(payload);
            *id
        }
    };
    let bytes = out.len() - 4;
    let n = u16::try_from(bytes).map_err(|_| EncodeError::TooLong { bytes })?;
    out[0..2].copy_from_slice(&id.to_le_bytes());
    out[2..4].copy_from_slice(&n.to_le_bytes());
    Ok(())
}

/// Encodes one FRAMEOFDATA packet of `f` into `out` (cleared first), without building a
/// [`Message`] (no copy of the frame): what a server calls per frame.
pub fn encode_frame_into(f: &FrameOfData, version: Version, out: &mut Vec<u8>) -> Result<()> {
    if !version.is_supported() {
        return Err(EncodeError::UnsupportedVersion { version });
    }
    out.clear();
    out.extend_from_slice(&[0; 4]);
    frame(&mut Writer { out }, f, version)?;
    let bytes = out.len() - 4;
    let n = u16::try_from(bytes).map_err(|_| EncodeError::TooLong { bytes })?;
    out[0..2].copy_from_slice(&id::FRAMEOFDATA.to_le_bytes());
    out[2..4].copy_from_slice(&n.to_le_bytes());
    Ok(())
}

fn sender_info(w: &mut Writer, s: &SenderInfo) -> Result<()> {
    let name = s.name.as_bytes();
    if name.len() > 255 {
        return Err(EncodeError::NameTooLong { bytes: name.len() });
    }
    if name.contains(&0) {
        return Err(EncodeError::Nul {
            what: "sender name",
            value: s.name.clone(),
        });
    }
    let mut field = [0u8; 256];
    field[..name.len()].copy_from_slice(name);
    w.bytes(&field);
    w.bytes(&s.app_version);
    w.bytes(&s.natnet_version.to_bytes());
    Ok(())
}

fn rigid_body(w: &mut Writer, b: &RigidBody) -> Result<()> {
    w.i32(b.id);
    w.floats(&b.position);
    w.floats(&b.rotation);
    w.f32(b.mean_error);
    w.u16(b.params);
    Ok(())
}

fn labeled_marker(w: &mut Writer, m: &LabeledMarker) -> Result<()> {
    w.i32(m.id);
    w.floats(&m.position);
    w.f32(m.size);
    w.u16(m.params);
    w.f32(m.residual);
    Ok(())
}

fn analog(w: &mut Writer, a: &Analog) -> Result<()> {
    w.i32(a.id);
    w.count(a.channels.len(), "analog channel")?;
    for ch in &a.channels {
        w.count(ch.len(), "analog sample")?;
        w.floats(ch);
    }
    Ok(())
}

fn frame(w: &mut Writer, f: &FrameOfData, version: Version) -> Result<()> {
    let sized = version.has_sizes();
    w.i32(f.frame_number);
    w.section(sized, &f.marker_sets, "marker set", |w, s| {
        w.string(&s.name, "marker set name")?;
        w.count(s.markers.len(), "marker")?;
        s.markers.iter().for_each(|m| w.floats(m));
        Ok(())
    })?;
    w.section(sized, &f.unlabeled_markers, "unlabeled marker", |w, m| {
        w.floats(m);
        Ok(())
    })?;
    w.section(sized, &f.rigid_bodies, "rigid body", rigid_body)?;
    w.section(sized, &f.skeletons, "skeleton", |w, s| {
        w.i32(s.id);
        w.count(s.rigid_bodies.len(), "skeleton rigid body")?;
        s.rigid_bodies.iter().try_for_each(|b| rigid_body(w, b))
    })?;
    if version.has_assets() {
        w.section(sized, &f.assets, "asset", |w, a| {
            w.i32(a.id);
            w.count(a.rigid_bodies.len(), "asset rigid body")?;
            a.rigid_bodies.iter().try_for_each(|b| rigid_body(w, b))?;
            w.count(a.markers.len(), "asset marker")?;
            a.markers.iter().try_for_each(|m| labeled_marker(w, m))
        })?;
    } else if !f.assets.is_empty() {
        return Err(EncodeError::NotInVersion {
            version,
            what: "assets",
        });
    }
    w.section(sized, &f.labeled_markers, "labeled marker", labeled_marker)?;
    w.section(sized, &f.force_plates, "force plate", analog)?;
    w.section(sized, &f.devices, "device", analog)?;
    w.u32(f.timecode);
    w.u32(f.timecode_subframe);
    w.f64(f.timestamp_s);
    w.u64(f.camera_mid_exposure);
    w.u64(f.camera_data_received);
    w.u64(f.transmit);
    if version.has_sizes() {
        w.u32(f.precision_s);
        w.u32(f.precision_fraction);
    }
    w.u16(f.params);
    w.i32(0);
    Ok(())
}

fn names(w: &mut Writer, names: &[String], what: &'static str) -> Result<()> {
    w.count(names.len(), what)?;
    names.iter().try_for_each(|n| w.string(n, what))
}

fn rigid_body_description(w: &mut Writer, b: &RigidBodyDescription, v: Version) -> Result<()> {
    w.string(&b.name, "rigid body name")?;
    w.i32(b.id);
    w.i32(b.parent_id);
    w.floats(&b.offset);
    if v.has_rotation_offset() {
        w.floats(&b.rotation_offset);
    }
    w.count(b.markers.len(), "rigid body marker")?;
    b.markers.iter().for_each(|m| w.floats(&m.offset));
    b.markers.iter().for_each(|m| w.i32(m.active_label));
    if v.has_marker_names() {
        b.markers
            .iter()
            .try_for_each(|m| w.string(&m.name, "rigid body marker name"))?;
    }
    Ok(())
}

fn model_defs(w: &mut Writer, m: &ModelDefs, v: Version) -> Result<()> {
    w.count(m.descriptions.len(), "model definition")?;
    for d in &m.descriptions {
        let kind = match d {
            DataDescription::MarkerSet { .. } => 0,
            DataDescription::RigidBody(_) => 1,
            DataDescription::Skeleton { .. } => 2,
            DataDescription::ForcePlate(_) => 3,
            DataDescription::Device(_) => 4,
            DataDescription::Camera(_) => 5,
            DataDescription::Other { kind, .. } => *kind,
        };
        w.i32(kind);
        let at = w.begin_sized(v.has_sizes());
        match d {
            DataDescription::MarkerSet { name, markers } => {
                w.string(name, "marker set name")?;
                names(w, markers, "marker set marker name")?;
            }
            DataDescription::RigidBody(b) => rigid_body_description(w, b, v)?,
            DataDescription::Skeleton {
                name,
                id,
                rigid_bodies,
            } => {
                w.string(name, "skeleton name")?;
                w.i32(*id);
                w.count(rigid_bodies.len(), "skeleton rigid body")?;
                rigid_bodies
                    .iter()
                    .try_for_each(|b| rigid_body_description(w, b, v))?;
            }
            DataDescription::ForcePlate(p) => {
                if p.calibration.len() != 144 {
                    return Err(EncodeError::Calibration {
                        len: p.calibration.len(),
                    });
                }
                w.i32(p.id);
                w.string(&p.serial, "force plate serial")?;
                w.f32(p.width);
                w.f32(p.length);
                w.floats(&p.origin);
                w.floats(&p.calibration);
                p.corners.iter().for_each(|c| w.floats(c));
                w.i32(p.plate_type);
                w.i32(p.channel_data_type);
                names(w, &p.channel_names, "force plate channel name")?;
            }
            DataDescription::Device(d) => {
                w.i32(d.id);
                w.string(&d.name, "device name")?;
                w.string(&d.serial, "device serial")?;
                w.i32(d.device_type);
                w.i32(d.channel_data_type);
                names(w, &d.channel_names, "device channel name")?;
            }
            DataDescription::Camera(c) => {
                w.string(&c.name, "camera name")?;
                w.floats(&c.position);
                w.floats(&c.orientation);
            }
            DataDescription::Other { bytes, .. } => {
                if !v.has_sizes() {
                    return Err(EncodeError::NotInVersion {
                        version: v,
                        what: "model definitions of unknown type",
                    });
                }
                w.bytes(bytes);
            }
        }
        w.end_sized(at)?;
    }
    Ok(())
}
