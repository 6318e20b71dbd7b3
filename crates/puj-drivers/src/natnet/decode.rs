//! The NatNet decoder: bytes of one UDP packet → [`Message`], for NatNet 3.0 through 4.2.
//!
//! Every read is bounds-checked against the packet (and, from 4.1, against the byte size the
//! server declared for the section being read); a count is accepted only if the bytes left can
//! hold that many of the smallest item, so garbage never makes the decoder allocate much.
//! Errors name the byte offset from the start of the packet (header included) and what was
//! expected there. [`decode_frame_into`] fills a reusable [`FrameOfData`] without allocating
//! once its vectors have grown to the scene's size.

use super::message::*;

/// Why a packet could not be decoded. Offsets count from the first byte of the packet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Fewer bytes left (in the packet or the declared section) than the next field needs.
    #[error("NatNet packet byte {offset}: expected {expected} ({need} bytes), {left} left")]
    Truncated {
        offset: usize,
        expected: &'static str,
        need: usize,
        left: usize,
    },
    /// A count that is negative or larger than the bytes left can hold.
    #[error(
        "NatNet packet byte {offset}: {expected} count {count} is negative or needs more than \
         the {left} bytes left ({min_item} per item)"
    )]
    BadCount {
        offset: usize,
        expected: &'static str,
        count: i64,
        min_item: usize,
        left: usize,
    },
    /// A 4.1+ section byte size that is negative or runs past the end of the packet.
    #[error(
        "NatNet packet byte {offset}: {expected} byte size {size} is negative or exceeds the \
         {left} bytes left"
    )]
    BadSize {
        offset: usize,
        expected: &'static str,
        size: i64,
        left: usize,
    },
    /// A NUL-terminated string without its NUL before the end of its bytes.
    #[error(
        "NatNet packet byte {offset}: expected {expected} (NUL-terminated), no NUL before byte {end}"
    )]
    Unterminated {
        offset: usize,
        expected: &'static str,
        end: usize,
    },
    /// The header declares more payload bytes than the packet has.
    #[error(
        "NatNet packet byte 2: header declares {declared} payload bytes, the packet has {actual}"
    )]
    Length { declared: usize, actual: usize },
    /// Bytes left over after the message ended.
    #[error(
        "NatNet packet byte {offset}: expected the end of the {expected}, {extra} bytes remain"
    )]
    Trailing {
        offset: usize,
        expected: &'static str,
        extra: usize,
    },
    /// A model-definition entry of an unknown type, before 4.1 (no size to skip it by).
    #[error(
        "NatNet packet byte {offset}: model definition type {kind} is unknown to NatNet {version}"
    )]
    UnknownDescription {
        offset: usize,
        kind: i32,
        version: Version,
    },
    /// [`decode_frame_into`] was given another kind of message.
    #[error("NatNet packet byte 0: message id {id}, expected {expected}")]
    WrongMessage { id: u16, expected: &'static str },
    /// The version asked for is not one this decoder reads.
    #[error("NatNet version {version} is not supported (3.0 through 4.2)")]
    UnsupportedVersion { version: Version },
}

impl DecodeError {
    /// The byte of the packet the error names: the field that failed, 2 (the header's length)
    /// for [`DecodeError::Length`], 0 (the message id) for [`DecodeError::WrongMessage`], and 0
    /// for [`DecodeError::UnsupportedVersion`], which names none.
    pub fn offset(&self) -> usize {
        match self {
            Self::Truncated { offset, .. }
            | Self::BadCount { offset, .. }
            | Self::BadSize { offset, .. }
            | Self::Unterminated { offset, .. }
            | Self::Trailing { offset, .. }
            | Self::UnknownDescription { offset, .. } => *offset,
            Self::Length { .. } => 2,
            Self::WrongMessage { .. } | Self::UnsupportedVersion { .. } => 0,
        }
    }
}

type Result<T> = std::result::Result<T, DecodeError>;

/// A bounds-checked little-endian reader over a packet, with a movable end (the end of the
/// section being read).
struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
    end: usize,
}

impl<'a> Cursor<'a> {
    fn new(buf: &'a [u8], pos: usize) -> Self {
        Self {
            buf,
            pos,
            end: buf.len(),
        }
    }

    fn left(&self) -> usize {
        self.end.saturating_sub(self.pos)
    }

    fn take(&mut self, n: usize, expected: &'static str) -> Result<&'a [u8]> {
        let left = self.left();
        if n > left {
            return Err(DecodeError::Truncated {
                offset: self.pos,
                expected,
                need: n,
                left,
            });
        }
        let s = self
            .buf
            .get(self.pos..self.pos + n)
            .ok_or(DecodeError::Truncated {
                offset: self.pos,
                expected,
                need: n,
                left: 0,
            })?;
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, expected: &'static str) -> Result<[u8; N]> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N, expected)?);
        Ok(a)
    }

    fn u16(&mut self, e: &'static str) -> Result<u16> {
        Ok(u16::from_le_bytes(self.array(e)?))
    }
    fn i32(&mut self, e: &'static str) -> Result<i32> {
        Ok(i32::from_le_bytes(self.array(e)?))
    }
    fn u32(&mut self, e: &'static str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array(e)?))
    }
    fn u64(&mut self, e: &'static str) -> Result<u64> {
        Ok(u64::from_le_bytes(self.array(e)?))
    }
    fn f32(&mut self, e: &'static str) -> Result<f32> {
        Ok(f32::from_le_bytes(self.array(e)?))
    }
    fn f64(&mut self, e: &'static str) -> Result<f64> {
        Ok(f64::from_le_bytes(self.array(e)?))
    }
    fn vec3(&mut self, e: &'static str) -> Result<[f32; 3]> {
        let b: [u8; 12] = self.array(e)?;
        Ok(std::array::from_fn(|i| {
            f32::from_le_bytes([b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]])
        }))
    }
    fn quat(&mut self, e: &'static str) -> Result<[f32; 4]> {
        let b: [u8; 16] = self.array(e)?;
        Ok(std::array::from_fn(|i| {
            f32::from_le_bytes([b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]])
        }))
    }

    /// An i32 count whose items take at least `min_item` bytes each.
    fn count(&mut self, expected: &'static str, min_item: usize) -> Result<usize> {
        let offset = self.pos;
        let n = self.i32(expected)?;
        let left = self.left();
        if n < 0 || (n as usize).saturating_mul(min_item.max(1)) > left {
            return Err(DecodeError::BadCount {
                offset,
                expected,
                count: n.into(),
                min_item,
                left,
            });
        }
        Ok(n as usize)
    }

    /// A NUL-terminated string (the NUL consumed), as raw bytes.
    fn cstr(&mut self, expected: &'static str) -> Result<&'a [u8]> {
        let rest = self.buf.get(self.pos..self.end).unwrap_or(&[]);
        match rest.iter().position(|&b| b == 0) {
            Some(n) => {
                let s = &rest[..n];
                self.pos += n + 1;
                Ok(s)
            }
            None => Err(DecodeError::Unterminated {
                offset: self.pos,
                expected,
                end: self.end,
            }),
        }
    }

    fn string_into(&mut self, out: &mut String, expected: &'static str) -> Result<()> {
        let s = self.cstr(expected)?;
        out.clear();
        out.push_str(&String::from_utf8_lossy(s));
        Ok(())
    }

    fn string(&mut self, expected: &'static str) -> Result<String> {
        let mut s = String::new();
        self.string_into(&mut s, expected)?;
        Ok(s)
    }

    /// From 4.1: the i32 byte size after a count; narrows the end to the section and returns
    /// the outer end to restore with [`Cursor::leave`].
    fn enter(&mut self, sized: bool, expected: &'static str) -> Result<Option<usize>> {
        let outer = self.end;
        if !sized {
            return Ok(None);
        }
        {
            let offset = self.pos;
            let size = self.i32(expected)?;
            let left = self.left();
            if size < 0 || size as usize > left {
                return Err(DecodeError::BadSize {
                    offset,
                    expected,
                    size: size.into(),
                    left,
                });
            }
            self.end = self.pos + size as usize;
        }
        Ok(Some(outer))
    }

    /// Skips what is left of the section (fields of a newer version) and restores the end.
    fn leave(&mut self, outer: Option<usize>) {
        if let Some(outer) = outer {
            self.pos = self.pos.max(self.end);
            self.end = outer;
        }
    }

    fn finish(&self, expected: &'static str) -> Result<()> {
        match self.left() {
            0 => Ok(()),
            extra => Err(DecodeError::Trailing {
                offset: self.pos,
                expected,
                extra,
            }),
        }
    }
}

/// Refills `v` with `n` items read by `read`, reusing the items (and their heap buffers)
/// already there. On error the contents are unspecified.
fn refill<T: Default>(
    v: &mut Vec<T>,
    n: usize,
    mut read: impl FnMut(&mut T) -> Result<()>,
) -> Result<()> {
    v.truncate(n);
    for i in 0..n {
        if i == v.len() {
            v.push(T::default());
        }
        read(&mut v[i])?;
    }
    Ok(())
}

fn check_version(version: Version) -> Result<()> {
    if version.is_supported() {
        Ok(())
    } else {
        Err(DecodeError::UnsupportedVersion { version })
    }
}

/// The message id of a packet (its first two bytes), if it has them.
pub fn message_id(packet: &[u8]) -> Option<u16> {
    Some(u16::from_le_bytes([*packet.first()?, *packet.get(1)?]))
}

/// Checks the 4-byte header against the packet's length; returns the message id and the
/// packet cut to the declared length. A datagram longer than declared is accepted, its rest
/// ignored, as Motive does (NaturalPoint's SDK clients send their KEEPALIVE as the header with
/// size 0 and a NUL); one shorter than declared is an error.
pub(super) fn header(packet: &[u8]) -> Result<(u16, &[u8])> {
    let mut c = Cursor::new(packet, 0);
    let id = c.u16("message id")?;
    let declared = usize::from(c.u16("payload byte count")?);
    let actual = packet.len() - 4;
    if declared > actual {
        return Err(DecodeError::Length { declared, actual });
    }
    Ok((id, &packet[..4 + declared]))
}

/// Decodes one packet (header included) sent by a server or client speaking `version`.
///
/// `version` matters for frames and model definitions only (SERVERINFO carries its own); it
/// is the server's NatNet version from the handshake.
pub fn decode(packet: &[u8], version: Version) -> Result<Message> {
    let (id, packet) = header(packet)?;
    let mut c = Cursor::new(packet, 4);
    Ok(match id {
        id::CONNECT => Message::Connect(sender_info(&mut c)?),
        id::DISCOVERY => Message::Discovery(sender_info(&mut c)?),
        id::SERVERINFO => Message::ServerInfo(server_info(&mut c)?),
        id::REQUEST => Message::Request(text(&packet[4..])),
        id::MESSAGESTRING => Message::MessageString(text(&packet[4..])),
        id::RESPONSE => Message::Response(packet[4..].to_vec()),
        id::REQUEST_MODELDEF => Message::RequestModelDef,
        id::REQUEST_FRAMEOFDATA => Message::RequestFrameOfData,
        id::DISCONNECT => Message::Disconnect,
        id::KEEPALIVE => Message::KeepAlive,
        id::UNRECOGNIZED_REQUEST => Message::UnrecognizedRequest,
        id::ECHOREQUEST => {
            let t = c.u64("echo request client stamp")?;
            c.finish("echo request")?;
            Message::EchoRequest(t)
        }
        id::ECHORESPONSE => {
            let request = c.u64("echo response client stamp")?;
            let server = c.u64("echo response server stamp")?;
            c.finish("echo response")?;
            Message::EchoResponse { request, server }
        }
        id::MODELDEF => {
            check_version(version)?;
            Message::ModelDefs(model_defs(&mut c, version)?)
        }
        id::FRAMEOFDATA => {
            let mut f = Box::<FrameOfData>::default();
            check_version(version)?;
            frame(&mut c, version, &mut f)?;
            Message::FrameOfData(f)
        }
        _ => Message::Unknown {
            id,
            payload: packet[4..].to_vec(),
        },
    })
}

/// Decodes a FRAMEOFDATA packet (header included) into `out`, reusing its buffers: no
/// allocation once they have grown to the scene's size. Other message kinds are an error
/// naming byte 0. On error `out` holds a partial frame.
pub fn decode_frame_into(packet: &[u8], version: Version, out: &mut FrameOfData) -> Result<()> {
    let (id, packet) = header(packet)?;
    if id != id::FRAMEOFDATA {
        return Err(DecodeError::WrongMessage {
            id,
            expected: "frame of data (id 7)",
        });
    }
    check_version(version)?;
    frame(&mut Cursor::new(packet, 4), version, out)
}

fn text(payload: &[u8]) -> String {
    let end = payload
        .iter()
        .position(|&b| b == 0)
        .unwrap_or(payload.len());
    String::from_utf8_lossy(&payload[..end]).into_owned()
}

const NAME_BYTES: usize = 256;

fn sender_info(c: &mut Cursor) -> Result<SenderInfo> {
    let name = c.take(NAME_BYTES, "sender name (256 bytes)")?;
    let app_version = c.array("application version")?;
    let natnet_version = Version::from_bytes(c.array("NatNet version")?);
    Ok(SenderInfo {
        name: text(name),
        app_version,
        natnet_version,
    })
}

fn server_info(c: &mut Cursor) -> Result<ServerInfo> {
    let sender = sender_info(c)?;
    let connection = if c.left() == 0 {
        None
    } else {
        let clock_frequency_hz = c.u64("clock frequency")?;
        let data_port = c.u16("data port")?;
        let multicast = c.array::<1>("multicast flag")?[0] != 0;
        let multicast_group = c.array("multicast group")?;
        c.finish("server info")?;
        Some(ConnectionInfo {
            clock_frequency_hz,
            data_port,
            multicast,
            multicast_group,
        })
    };
    Ok(ServerInfo { sender, connection })
}

// Smallest wire sizes of the frame's items (bytes), for the count checks.
const RIGID_BODY_BYTES: usize = 4 + 12 + 16 + 4 + 2;
const LABELED_MARKER_BYTES: usize = 4 + 12 + 4 + 2 + 4;

fn rigid_body(c: &mut Cursor, b: &mut RigidBody) -> Result<()> {
    b.id = c.i32("rigid body id")?;
    b.position = c.vec3("rigid body position")?;
    b.rotation = c.quat("rigid body rotation")?;
    b.mean_error = c.f32("rigid body mean error")?;
    b.params = c.u16("rigid body params")?;
    Ok(())
}

fn labeled_marker(c: &mut Cursor, m: &mut LabeledMarker) -> Result<()> {
    m.id = c.i32("labeled marker id")?;
    m.position = c.vec3("labeled marker position")?;
    m.size = c.f32("labeled marker size")?;
    m.params = c.u16("labeled marker params")?;
    m.residual = c.f32("labeled marker residual")?;
    Ok(())
}

fn analog(c: &mut Cursor, a: &mut Analog, what: &'static str) -> Result<()> {
    a.id = c.i32(what)?;
    let n = c.count("analog channel", 4)?;
    refill(&mut a.channels, n, |ch| {
        let k = c.count("analog sample", 4)?;
        ch.clear();
        for _ in 0..k {
            ch.push(c.f32("analog sample")?);
        }
        Ok(())
    })
}

/// Reads one frame section: a count (items of at least `min_item` bytes), from 4.1 a byte
/// size, then the items.
fn section<T: Default>(
    c: &mut Cursor,
    sized: bool,
    what: &'static str,
    min_item: usize,
    v: &mut Vec<T>,
    mut read: impl FnMut(&mut Cursor, &mut T) -> Result<()>,
) -> Result<()> {
    // The count is checked after the size narrowed the end, so read it first, raw.
    let count_at = c.pos;
    let n = c.i32(what)?;
    let outer = c.enter(sized, what)?;
    let left = c.left();
    if n < 0 || (n as usize).saturating_mul(min_item) > left {
        return Err(DecodeError::BadCount {
            offset: count_at,
            expected: what,
            count: n.into(),
            min_item,
            left,
        });
    }
    refill(v, n as usize, |item| read(c, item))?;
    c.leave(outer);
    Ok(())
}

fn frame(c: &mut Cursor, version: Version, f: &mut FrameOfData) -> Result<()> {
    let sized = version.has_sizes();
    f.frame_number = c.i32("frame number")?;
    section(c, sized, "marker set", 5, &mut f.marker_sets, |c, s| {
        c.string_into(&mut s.name, "marker set name")?;
        let n = c.count("marker set marker", 12)?;
        s.markers.clear();
        for _ in 0..n {
            s.markers.push(c.vec3("marker position")?);
        }
        Ok(())
    })?;
    section(
        c,
        sized,
        "unlabeled marker",
        12,
        &mut f.unlabeled_markers,
        |c, m| {
            *m = c.vec3("unlabeled marker position")?;
            Ok(())
        },
    )?;
    section(
        c,
        sized,
        "rigid body",
        RIGID_BODY_BYTES,
        &mut f.rigid_bodies,
        rigid_body,
    )?;
    section(c, sized, "skeleton", 8, &mut f.skeletons, |c, s| {
        s.id = c.i32("skeleton id")?;
        let n = c.count("skeleton rigid body", RIGID_BODY_BYTES)?;
        refill(&mut s.rigid_bodies, n, |b| rigid_body(c, b))
    })?;
    if version.has_assets() {
        section(c, sized, "asset", 12, &mut f.assets, |c, a| {
            a.id = c.i32("asset id")?;
            let n = c.count("asset rigid body", RIGID_BODY_BYTES)?;
            refill(&mut a.rigid_bodies, n, |b| rigid_body(c, b))?;
            let n = c.count("asset marker", LABELED_MARKER_BYTES)?;
            refill(&mut a.markers, n, |m| labeled_marker(c, m))
        })?;
    } else {
        f.assets.clear();
    }
    section(
        c,
        sized,
        "labeled marker",
        LABELED_MARKER_BYTES,
        &mut f.labeled_markers,
        labeled_marker,
    )?;
    section(c, sized, "force plate", 8, &mut f.force_plates, |c, a| {
        analog(c, a, "force plate id")
    })?;
    section(c, sized, "device", 8, &mut f.devices, |c, a| {
        analog(c, a, "device id")
    })?;
    f.timecode = c.u32("timecode")?;
    f.timecode_subframe = c.u32("timecode subframe")?;
    f.timestamp_s = c.f64("timestamp (f64 s)")?;
    f.camera_mid_exposure = c.u64("camera mid-exposure stamp")?;
    f.camera_data_received = c.u64("camera data-received stamp")?;
    f.transmit = c.u64("transmit stamp")?;
    if version.has_sizes() {
        f.precision_s = c.u32("precision timestamp seconds")?;
        f.precision_fraction = c.u32("precision timestamp fraction")?;
    } else {
        f.precision_s = 0;
        f.precision_fraction = 0;
    }
    f.params = c.u16("frame params")?;
    c.i32("end-of-data marker")?;
    c.finish("frame of data")
}

// Smallest wire sizes of model-definition items (bytes).
const DESCRIPTION_BYTES: usize = 4;

fn rigid_body_description(c: &mut Cursor, version: Version) -> Result<RigidBodyDescription> {
    let name = c.string("rigid body name")?;
    let id = c.i32("rigid body id")?;
    let parent_id = c.i32("rigid body parent id")?;
    let offset = c.vec3("rigid body offset")?;
    let rotation_offset = if version.has_rotation_offset() {
        c.quat("rigid body rotation offset")?
    } else {
        [0.0, 0.0, 0.0, 1.0]
    };
    let per_marker = 16 + usize::from(version.has_marker_names());
    let n = c.count("rigid body marker", per_marker)?;
    let mut markers = vec![RigidBodyMarker::default(); n];
    for m in &mut markers {
        m.offset = c.vec3("rigid body marker offset")?;
    }
    for m in &mut markers {
        m.active_label = c.i32("rigid body marker active label")?;
    }
    if version.has_marker_names() {
        for m in &mut markers {
            m.name = c.string("rigid body marker name")?;
        }
    }
    Ok(RigidBodyDescription {
        name,
        id,
        parent_id,
        offset,
        rotation_offset,
        markers,
    })
}

fn names(c: &mut Cursor, what: &'static str) -> Result<Vec<String>> {
    let n = c.count(what, 1)?;
    (0..n).map(|_| c.string(what)).collect()
}

fn description(c: &mut Cursor, version: Version, kind: i32, at: usize) -> Result<DataDescription> {
    Ok(match kind {
        0 => DataDescription::MarkerSet {
            name: c.string("marker set name")?,
            markers: names(c, "marker set marker name")?,
        },
        1 => DataDescription::RigidBody(rigid_body_description(c, version)?),
        2 => {
            let name = c.string("skeleton name")?;
            let id = c.i32("skeleton id")?;
            let n = c.count("skeleton rigid body", 25)?;
            let rigid_bodies = (0..n)
                .map(|_| rigid_body_description(c, version))
                .collect::<Result<_>>()?;
            DataDescription::Skeleton {
                name,
                id,
                rigid_bodies,
            }
        }
        3 => {
            let id = c.i32("force plate id")?;
            let serial = c.string("force plate serial")?;
            let width = c.f32("force plate width")?;
            let length = c.f32("force plate length")?;
            let origin = c.vec3("force plate origin")?;
            let calibration = (0..144)
                .map(|_| c.f32("force plate calibration matrix"))
                .collect::<Result<_>>()?;
            let mut corners = [[0.0; 3]; 4];
            for k in &mut corners {
                *k = c.vec3("force plate corner")?;
            }
            DataDescription::ForcePlate(ForcePlateDescription {
                id,
                serial,
                width,
                length,
                origin,
                calibration,
                corners,
                plate_type: c.i32("force plate type")?,
                channel_data_type: c.i32("force plate channel data type")?,
                channel_names: names(c, "force plate channel name")?,
            })
        }
        4 => DataDescription::Device(DeviceDescription {
            id: c.i32("device id")?,
            name: c.string("device name")?,
            serial: c.string("device serial")?,
            device_type: c.i32("device type")?,
            channel_data_type: c.i32("device channel data type")?,
            channel_names: names(c, "device channel name")?,
        }),
        5 => DataDescription::Camera(CameraDescription {
            name: c.string("camera name")?,
            position: c.vec3("camera position")?,
            orientation: c.quat("camera orientation")?,
        }),
        _ if version.has_sizes() => {
            let bytes = c.take(c.left(), "model definition bytes")?.to_vec();
            DataDescription::Other { kind, bytes }
        }
        _ => {
            return Err(DecodeError::UnknownDescription {
                offset: at,
                kind,
                version,
            });
        }
    })
}

fn model_defs(c: &mut Cursor, version: Version) -> Result<ModelDefs> {
    let n = c.count("model definition", DESCRIPTION_BYTES)?;
    let mut descriptions = Vec::with_capacity(n.min(64));
    for _ in 0..n {
        let at = c.pos;
        let kind = c.i32("model definition type")?;
        let outer = c.enter(version.has_sizes(), "model definition")?;
        descriptions.push(description(c, version, kind, at)?);
        c.leave(outer);
    }
    c.finish("model definitions")?;
    Ok(ModelDefs { descriptions })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::natnet::encode::encode;

    /// A datagram longer than its header declares is read up to the declared size, as Motive
    /// does: NaturalPoint's SDK clients send KEEPALIVE as the header with size 0 and a NUL.
    #[test]
    fn bytes_after_the_declared_size_are_ignored() {
        assert_eq!(
            decode(&[10, 0, 0, 0, 0], Version::V3_0),
            Ok(Message::KeepAlive)
        );
        let f = FrameOfData {
            frame_number: 5,
            rigid_bodies: vec![RigidBody {
                id: 3,
                position: [0.1, 0.2, 0.3],
                rotation: [0.0, 0.0, 0.0, 1.0],
                ..Default::default()
            }],
            ..Default::default()
        };
        let mut p = encode(&Message::FrameOfData(Box::new(f.clone())), Version::V4_1).unwrap();
        p.extend_from_slice(&[0, 0xff, 7]);
        assert_eq!(
            decode(&p, Version::V4_1),
            Ok(Message::FrameOfData(Box::new(f.clone())))
        );
        let mut out = FrameOfData::default();
        decode_frame_into(&p, Version::V4_1, &mut out).unwrap();
        assert_eq!(out, f);
    }

    /// A declared size beyond the datagram is an error naming both sizes; a frame that ends
    /// before its declared payload does is still one (the trailing bytes are inside it).
    #[test]
    fn a_declared_size_beyond_the_datagram_is_an_error() {
        assert_eq!(
            decode(&[10, 0, 1, 0], Version::V3_0),
            Err(DecodeError::Length {
                declared: 1,
                actual: 0
            })
        );
        let f = Message::FrameOfData(Box::default());
        let p = encode(&f, Version::V4_1).unwrap();
        let e = decode(&p[..p.len() - 1], Version::V4_1).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "NatNet packet byte 2: header declares {} payload bytes, the packet has {}",
                p.len() - 4,
                p.len() - 5
            )
        );
        let mut padded = p.clone();
        padded.push(0);
        let n = (padded.len() - 4) as u16;
        padded[2..4].copy_from_slice(&n.to_le_bytes());
        assert!(
            matches!(
                decode(&padded, Version::V4_1),
                Err(DecodeError::Trailing { extra: 1, .. })
            ),
            "{:?}",
            decode(&padded, Version::V4_1)
        );
    }
}
