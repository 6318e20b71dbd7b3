//! The NatNet client: the command-port handshake, then frames received in a background
//! thread, newest kept, stamped on arrival with [`puj_io::clock::monotonic_s`].
//!
//! Handshake: CONNECT → SERVERINFO (the server's NatNet version selects the decoder) →
//! REQUEST_MODELDEF → MODELDEF (body names). Data: multicast (the data socket is bound to the
//! data port on 0.0.0.0 and joins the group on the configured local interface address) or
//! unicast (the data socket sends KEEPALIVE to the server's command port, and the server
//! answers to the address the keep-alives come from).

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::decode::{DecodeError, decode, decode_frame_into, header, message_id};
use super::encode::encode;
use super::message::*;
use puj_io::clock::monotonic_s;
use puj_io::error::{Error, Result};
use puj_io::thread::{StoppableThread, lock};

/// Where and how to connect.
#[derive(Debug, Clone, PartialEq)]
pub struct NatNetClientConfig {
    /// The server's address.
    pub server: Ipv4Addr,
    /// The local interface address (multicast is joined on it; sockets bind to it).
    pub local: Ipv4Addr,
    /// The server's command port.
    pub command_port: u16,
    /// The data port (multicast only; unicast data comes to the client's own socket).
    pub data_port: u16,
    /// Multicast (`true`) or unicast.
    pub multicast: bool,
    /// The multicast group.
    pub multicast_group: Ipv4Addr,
    /// How long each handshake step waits for its answer (s).
    pub handshake_timeout_s: f64,
    /// Unicast keep-alive period (s).
    pub keepalive_s: f64,
}

impl Default for NatNetClientConfig {
    fn default() -> Self {
        Self {
            server: Ipv4Addr::LOCALHOST,
            local: Ipv4Addr::LOCALHOST,
            command_port: super::COMMAND_PORT,
            data_port: super::DATA_PORT,
            multicast: true,
            multicast_group: Ipv4Addr::from(super::MULTICAST_GROUP),
            handshake_timeout_s: 2.0,
            keepalive_s: 1.0,
        }
    }
}

/// A frame as it arrived: the decoded frame and its local monotonic receive time.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReceivedFrame {
    pub frame: FrameOfData,
    /// [`monotonic_s`] when the packet was received (s).
    pub received_s: f64,
}

/// What the receiver thread shares with the client.
#[derive(Debug, Default)]
struct Slot {
    newest: ReceivedFrame,
    fresh: bool,
    frames: u64,
    bad_packets: u64,
    last_error: Option<DecodeError>,
    /// Packets that were no decodable frame since the last frame that was.
    bad_since_frame: u64,
    /// The size and first bytes of the last of them.
    last_bad: PacketHead,
    fatal: Option<String>,
}

impl Slot {
    /// [`NatNetClient::undecodable_since_frame`].
    fn undecodable_since_frame(&self) -> Option<String> {
        (self.bad_since_frame > 0).then(|| {
            let why = self
                .last_error
                .as_ref()
                .map_or(String::new(), |e| format!(": {e}"));
            let since = if self.frames > 0 {
                "since the last frame"
            } else {
                "since the start"
            };
            format!(
                "{} packet{} {since}, none a NatNet frame (the last: {}{why})",
                self.bad_since_frame,
                if self.bad_since_frame == 1 { "" } else { "s" },
                self.last_bad.describe()
            )
        })
    }
}

/// The size and first bytes of a packet, kept to show in an error without keeping the packet.
#[derive(Debug, Clone, Copy, Default)]
struct PacketHead {
    len: usize,
    bytes: [u8; SHOWN_BYTES],
}

impl PacketHead {
    fn of(packet: &[u8]) -> Self {
        let mut bytes = [0; SHOWN_BYTES];
        let n = packet.len().min(SHOWN_BYTES);
        bytes[..n].copy_from_slice(&packet[..n]);
        Self {
            len: packet.len(),
            bytes,
        }
    }

    /// `"64 bytes, first bytes 1f 8b … "`: the size and up to [`SHOWN_BYTES`] bytes in hex.
    fn describe(&self) -> String {
        let shown = self.len.min(SHOWN_BYTES);
        let hex: Vec<String> = self.bytes[..shown]
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        let more = if self.len > SHOWN_BYTES { " …" } else { "" };
        format!("{} bytes, first bytes {}{more}", self.len, hex.join(" "))
    }
}

/// A connected NatNet client. Dropping it stops its receiver thread.
#[derive(Debug)]
pub struct NatNetClient {
    name: String,
    server_info: ServerInfo,
    version: Version,
    model_defs: ModelDefs,
    slot: Arc<Mutex<Slot>>,
    receiver: StoppableThread,
    command: UdpSocket,
    server_command: SocketAddr,
}

fn io_error(device: &str, what: &str, e: std::io::Error) -> Error {
    Error::device(device, format!("{what}: {e}"))
}

/// Whether a receive error only means "nothing yet": a timeout, an interrupted call, or the
/// ECONNREFUSED that an ICMP port-unreachable of an earlier send (no server there yet, or a
/// unicast reply to a closed port) leaves on the socket.
fn is_transient(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::Interrupted
            | std::io::ErrorKind::ConnectionRefused
    )
}

/// The CONNECT a puj client sends (it speaks up to NatNet 4.2).
fn connect_message() -> Message {
    Message::Connect(SenderInfo {
        name: "puj".into(),
        app_version: [0, 1, 0, 0],
        natnet_version: Version::V4_2,
    })
}

/// How often a request still unanswered is sent again within its timeout (s): a server that
/// comes up after the client, or a datagram lost on the way, still gets an answer in time.
const RESEND_S: f64 = 0.25;

/// How many leading bytes of an undecodable reply an error shows.
const SHOWN_BYTES: usize = 16;

/// The error of a reply that is no NatNet message: its length, first bytes in hex, and why.
fn undecodable(device: &str, what: &str, packet: &[u8], why: &str) -> Error {
    Error::device(
        device,
        format!(
            "undecodable reply to {what} ({}): {why}",
            PacketHead::of(packet).describe()
        ),
    )
}

/// Sends `request` (named `what` in errors) to `to`, again every [`RESEND_S`] while no answer
/// came, and waits up to `timeout_s` for the message with id `want`, decoded at `version`.
///
/// Other NatNet messages (a late answer to an earlier request) are skipped. A reply that is no
/// NatNet message (a bad header, an unknown id, or the wanted message not decoding) fails at
/// once with [`undecodable`]: the peer answers, but not in NatNet.
#[allow(clippy::too_many_arguments)]
fn ask(
    sock: &UdpSocket,
    to: SocketAddr,
    request: &Message,
    what: &str,
    want: u16,
    version: Version,
    timeout_s: f64,
    device: &str,
) -> Result<Message> {
    let bytes = encode(request, Version::V4_2)?;
    let start = monotonic_s();
    let deadline = start + timeout_s;
    let mut next_send = start;
    let mut buf = vec![0u8; 65536];
    loop {
        let now = monotonic_s();
        if now >= deadline {
            return Err(Error::Timeout {
                device: device.to_owned(),
                timeout_s,
            });
        }
        if now >= next_send {
            match sock.send_to(&bytes, to) {
                Ok(_) => {}
                // The ICMP port-unreachable of an earlier send: no server there yet.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {}
                Err(e) => return Err(io_error(device, "sending to the command port", e)),
            }
            next_send = now + RESEND_S;
        }
        let wait = deadline.min(next_send) - now;
        sock.set_read_timeout(Some(Duration::from_secs_f64(wait.max(1e-3))))
            .map_err(|e| io_error(device, "setting a timeout", e))?;
        let n = match sock.recv_from(&mut buf) {
            Ok((n, _)) => n,
            Err(e) if is_transient(&e) => continue,
            Err(e) => return Err(io_error(device, "receiving on the command port", e)),
        };
        let packet = &buf[..n];
        let bad = |why: &str| undecodable(device, what, packet, why);
        match header(packet) {
            Err(e) => return Err(bad(&e.to_string())),
            Ok((id, _)) if id == want => {
                return decode(packet, version).map_err(|e| bad(&e.to_string()));
            }
            Ok(_) => {
                if let Ok(Message::Unknown { id, .. }) = decode(packet, version) {
                    return Err(bad(&format!("message id {id} is not a NatNet message")));
                }
            }
        }
    }
}

fn data_socket(cfg: &NatNetClientConfig, device: &str) -> Result<UdpSocket> {
    use socket2::{Domain, Protocol, Socket, Type};
    let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))
        .map_err(|e| io_error(device, "creating the data socket", e))?;
    if cfg.multicast {
        s.set_reuse_address(true)
            .map_err(|e| io_error(device, "SO_REUSEADDR", e))?;
        // Bound to the port on any address, not to the unicast address: on Linux a socket
        // bound to the interface's unicast address never sees the group's datagrams.
        let any = SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, cfg.data_port);
        s.bind(&any.into())
            .map_err(|e| io_error(device, &format!("binding the data socket to {any}"), e))?;
        s.join_multicast_v4(&cfg.multicast_group, &cfg.local)
            .map_err(|e| {
                io_error(
                    device,
                    &format!("joining {} on interface {}", cfg.multicast_group, cfg.local),
                    e,
                )
            })?;
    } else {
        let local = SocketAddrV4::new(cfg.local, 0);
        s.bind(&local.into())
            .map_err(|e| io_error(device, &format!("binding the data socket to {local}"), e))?;
    }
    s.set_read_timeout(Some(Duration::from_millis(20)))
        .map_err(|e| io_error(device, "setting a timeout", e))?;
    Ok(s.into())
}

impl NatNetClient {
    /// Connects: handshake on the command port, model definitions, then the data socket and
    /// its receiver thread. Fails with a typed error naming the server on timeout, an
    /// unsupported version, or an undecodable answer.
    pub fn connect(cfg: &NatNetClientConfig) -> Result<Self> {
        let name = format!("natnet {}:{}", cfg.server, cfg.command_port);
        let server_command = SocketAddr::V4(SocketAddrV4::new(cfg.server, cfg.command_port));
        let command = UdpSocket::bind(SocketAddrV4::new(cfg.local, 0))
            .map_err(|e| io_error(&name, "binding the command socket", e))?;
        let t = cfg.handshake_timeout_s;
        let info = ask(
            &command,
            server_command,
            &connect_message(),
            "CONNECT",
            id::SERVERINFO,
            Version::V3_0,
            t,
            &name,
        )?;
        let Message::ServerInfo(server_info) = info else {
            return Err(Error::device(
                &name,
                format!("expected SERVERINFO, got {info:?}"),
            ));
        };
        let version = server_info.sender.natnet_version;
        if !version.is_supported() {
            return Err(DecodeError::UnsupportedVersion { version }.into());
        }
        let model_defs = match ask(
            &command,
            server_command,
            &Message::RequestModelDef,
            "REQUEST_MODELDEF",
            id::MODELDEF,
            version,
            t,
            &name,
        )? {
            Message::ModelDefs(m) => m,
            other => {
                return Err(Error::device(
                    &name,
                    format!("expected MODELDEF, got {other:?}"),
                ));
            }
        };
        let data = data_socket(cfg, &name)?;
        let slot = Arc::new(Mutex::new(Slot::default()));
        let keepalive = (!cfg.multicast).then_some((server_command, cfg.keepalive_s));
        if let Some((to, _)) = keepalive {
            let ka = encode(&Message::KeepAlive, version)?;
            data.send_to(&ka, to)
                .map_err(|e| io_error(&name, "sending KEEPALIVE", e))?;
        }
        let receiver = {
            let slot = Arc::clone(&slot);
            StoppableThread::spawn("puj-natnet", move |stop| {
                receive(data, version, keepalive, &slot, stop)
            })
            .map_err(|e| io_error(&name, "starting the receiver thread", e))?
        };
        Ok(Self {
            name,
            server_info,
            version,
            model_defs,
            slot,
            receiver,
            command,
            server_command,
        })
    }

    /// Stops the receiver thread and releases its socket (idempotent); no frame arrives
    /// after it.
    pub fn close(&mut self) {
        self.receiver.stop();
    }

    /// The device name used in errors (`"natnet 10.0.0.2:1510"`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The server's SERVERINFO.
    pub fn server_info(&self) -> &ServerInfo {
        &self.server_info
    }

    /// The NatNet version the frames are decoded with.
    pub fn version(&self) -> Version {
        self.version
    }

    /// The model definitions received at connect (or by the last [`Self::refresh_model_defs`]).
    pub fn model_defs(&self) -> &ModelDefs {
        &self.model_defs
    }

    /// Requests the model definitions again (after a frame with `models_changed`). Blocks up
    /// to `timeout_s`.
    pub fn refresh_model_defs(&mut self, timeout_s: f64) -> Result<&ModelDefs> {
        if let Message::ModelDefs(m) = ask(
            &self.command,
            self.server_command,
            &Message::RequestModelDef,
            "REQUEST_MODELDEF",
            id::MODELDEF,
            self.version,
            timeout_s,
            &self.name,
        )? {
            self.model_defs = m;
        }
        Ok(&self.model_defs)
    }

    /// Moves the newest frame received since the previous call into `out` (swapping buffers,
    /// no allocation) and returns `true`; `false` when nothing new arrived. Never blocks for
    /// longer than the receiver holds its lock (a swap). Fails if the receiver thread died.
    pub fn latest(&mut self, out: &mut ReceivedFrame) -> Result<bool> {
        let mut s = lock(&self.slot);
        if let Some(f) = &s.fatal {
            return Err(Error::device(&self.name, f.clone()));
        }
        if !s.fresh {
            return Ok(false);
        }
        std::mem::swap(out, &mut s.newest);
        s.fresh = false;
        Ok(true)
    }

    /// Frames received, packets that failed to decode, and the last decode error.
    pub fn stats(&self) -> (u64, u64, Option<DecodeError>) {
        let s = lock(&self.slot);
        (s.frames, s.bad_packets, s.last_error.clone())
    }

    /// What arrived instead of frames, if packets came since the last frame that decoded but
    /// none of them was one: their count and the last one's size, first bytes and decode error
    /// (`"37 packets since the last frame, none a NatNet frame (the last: 93 bytes, first bytes
    /// … : …)"`). `None` when nothing but frames came. A silent stream and one that turned to
    /// garbage are different faults; this tells them apart.
    pub fn undecodable_since_frame(&self) -> Option<String> {
        let s = self.slot.lock().unwrap_or_else(|e| e.into_inner());
        s.undecodable_since_frame()
    }
}

/// The receiver thread: decode each FRAMEOFDATA into a spare buffer, swap it into the slot.
fn receive(
    sock: UdpSocket,
    version: Version,
    keepalive: Option<(SocketAddr, f64)>,
    slot: &Mutex<Slot>,
    stop: &AtomicBool,
) {
    let mut buf = vec![0u8; 65536];
    let mut spare = ReceivedFrame::default();
    let ka = encode(&Message::KeepAlive, version).unwrap_or_default();
    let mut next_keepalive = monotonic_s() + keepalive.map_or(f64::INFINITY, |k| k.1);
    while !stop.load(Ordering::Relaxed) {
        if let Some((to, period)) = keepalive {
            let now = monotonic_s();
            if now >= next_keepalive {
                let _ = sock.send_to(&ka, to);
                next_keepalive = now + period;
            }
        }
        let n = match sock.recv_from(&mut buf) {
            Ok((n, _)) => n,
            Err(e) if is_transient(&e) => continue,
            Err(e) => {
                let mut s = lock(slot);
                s.fatal = Some(format!("receiving frames: {e}"));
                return;
            }
        };
        let received_s = monotonic_s();
        let packet = &buf[..n];
        // Another NatNet message (a model definition a server broadcasts) is not for this
        // reader; anything else is a frame or a packet that is none (counted, not dropped).
        if matches!(message_id(packet), Some(i) if i != id::FRAMEOFDATA && id::is_natnet(i)) {
            continue;
        }
        let result = decode_frame_into(packet, version, &mut spare.frame);
        let mut s = lock(slot);
        match result {
            Ok(()) => {
                spare.received_s = received_s;
                std::mem::swap(&mut spare, &mut s.newest);
                s.fresh = true;
                s.frames += 1;
                s.bad_since_frame = 0;
            }
            Err(e) => {
                s.bad_packets += 1;
                s.bad_since_frame += 1;
                s.last_error = Some(e);
                s.last_bad = PacketHead::of(packet);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::thread::JoinHandle;

    /// A peer on the command port that answers the first packet it receives with `reply`.
    fn peer_answering(reply: Vec<u8>) -> (u16, JoinHandle<()>) {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let port = sock.local_addr().unwrap().port();
        let t = std::thread::spawn(move || {
            let mut buf = [0u8; 2048];
            if let Ok((_, from)) = sock.recv_from(&mut buf) {
                sock.send_to(&reply, from).unwrap();
            }
        });
        (port, t)
    }

    fn config(port: u16) -> NatNetClientConfig {
        NatNetClientConfig {
            command_port: port,
            multicast: false,
            handshake_timeout_s: 2.0,
            ..Default::default()
        }
    }

    /// A peer that answers CONNECT with bytes that are no NatNet message is reported as such,
    /// at once and with the bytes it sent, not as a peer that did not answer.
    #[test]
    fn garbage_reply_to_connect_is_an_undecodable_reply_with_its_first_bytes() {
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let garbage: Vec<u8> = (0..64)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                x as u8
            })
            .collect();
        assert!(header(&garbage).is_err(), "the garbage has a NatNet header");
        let (port, peer) = peer_answering(garbage.clone());
        let t0 = monotonic_s();
        let e = NatNetClient::connect(&config(port)).unwrap_err();
        let elapsed = monotonic_s() - t0;
        peer.join().unwrap();
        let first: Vec<String> = garbage[..16].iter().map(|b| format!("{b:02x}")).collect();
        let text = e.to_string();
        assert!(
            text.starts_with(&format!(
                "natnet 127.0.0.1:{port}: undecodable reply to CONNECT"
            )),
            "{text}"
        );
        assert!(
            text.contains(&format!("64 bytes, first bytes {} …", first.join(" "))),
            "{text}"
        );
        assert!(elapsed < 1.0, "failed after {elapsed} s, not at once");
    }

    /// A packet with a NatNet header but an id NatNet does not have is no answer either.
    #[test]
    fn unknown_message_id_in_reply_is_undecodable() {
        let (port, peer) = peer_answering(vec![0x34, 0x12, 0, 0]);
        let e = NatNetClient::connect(&config(port)).unwrap_err();
        peer.join().unwrap();
        assert!(
            e.to_string().contains(
                "undecodable reply to CONNECT (4 bytes, first bytes 34 12 00 00): message id 4660 \
                 is not a NatNet message"
            ),
            "{e}"
        );
    }

    /// Packets on the data socket that are no frame (garbage, a truncated frame, an id NatNet
    /// does not have) are counted and described, so that a stream that turned to garbage is
    /// told from a silent one; other NatNet messages are ignored, and a frame that decodes
    /// clears the count.
    #[test]
    fn packets_that_are_no_frame_are_described_until_a_frame_decodes() {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let to = sock.local_addr().unwrap();
        let slot = Arc::new(Mutex::new(Slot::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let receiver = {
            let (slot, stop) = (Arc::clone(&slot), Arc::clone(&stop));
            std::thread::spawn(move || receive(sock, Version::V4_1, None, &slot, &stop))
        };
        let wait = |done: &dyn Fn(&Slot) -> bool| {
            let t0 = monotonic_s();
            while !done(&slot.lock().unwrap()) {
                assert!(monotonic_s() - t0 < 3.0, "{:?}", slot.lock().unwrap());
                std::thread::sleep(Duration::from_millis(1));
            }
        };
        let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
        assert_eq!(slot.lock().unwrap().undecodable_since_frame(), None);
        // A model definition (a NatNet message, not a frame) is not counted.
        let defs = encode(&Message::ModelDefs(ModelDefs::default()), Version::V4_1).unwrap();
        peer.send_to(&defs, to).unwrap();
        peer.send_to(&[0x34, 0x12, 0, 0], to).unwrap(); // id 4660: no NatNet message
        let garbage: Vec<u8> = (0..40u8).map(|i| i.wrapping_mul(37) ^ 0xa5).collect();
        peer.send_to(&garbage, to).unwrap();
        wait(&|s| s.bad_since_frame == 2);
        let text = slot.lock().unwrap().undecodable_since_frame().unwrap();
        let first: Vec<String> = garbage[..16].iter().map(|b| format!("{b:02x}")).collect();
        assert!(
            text.starts_with(&format!(
                "2 packets since the start, none a NatNet frame (the last: 40 bytes, first \
                 bytes {} …: NatNet packet byte 2:",
                first.join(" ")
            )),
            "{text}"
        );
        let frame = FrameOfData {
            frame_number: 1,
            ..FrameOfData::default()
        };
        let frame = encode(&Message::FrameOfData(Box::new(frame)), Version::V4_1).unwrap();
        peer.send_to(&frame, to).unwrap();
        wait(&|s| s.frames == 1);
        assert_eq!(slot.lock().unwrap().undecodable_since_frame(), None);
        peer.send_to(&frame[..frame.len() - 1], to).unwrap(); // one byte short
        wait(&|s| s.bad_since_frame == 1);
        let text = slot.lock().unwrap().undecodable_since_frame().unwrap();
        assert!(
            text.starts_with("1 packet since the last frame, none a NatNet frame"),
            "{text}"
        );
        assert_eq!(slot.lock().unwrap().bad_packets, 3);
        stop.store(true, Ordering::Relaxed);
        receiver.join().unwrap();
    }

    /// A peer that never answers is a timeout naming the server and the seconds waited, after
    /// CONNECT was sent more than once.
    #[test]
    fn silent_peer_is_a_timeout_after_resends() {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let port = sock.local_addr().unwrap().port();
        let e = NatNetClient::connect(&NatNetClientConfig {
            handshake_timeout_s: 0.6,
            ..config(port)
        })
        .unwrap_err();
        assert!(
            matches!(&e, Error::Timeout { device, timeout_s }
                if device == &format!("natnet 127.0.0.1:{port}") && *timeout_s == 0.6),
            "{e:?}"
        );
        sock.set_nonblocking(true).unwrap();
        let mut buf = [0u8; 2048];
        let mut connects = 0;
        while let Ok((n, _)) = sock.recv_from(&mut buf) {
            assert_eq!(message_id(&buf[..n]), Some(id::CONNECT));
            connects += 1;
        }
        assert!((2..=4).contains(&connects), "{connects} CONNECTs in 0.6 s");
    }
}
