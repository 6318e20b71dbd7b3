//! A NatNet server made of the library's encoder: the peer of [`puj_drivers::natnet::NatNetClient`] in the
//! tests and the motion capture of the emulated arm (`crate::emulate`).
//!
//! Command port (a background thread): CONNECT → SERVERINFO at the chosen NatNet version,
//! REQUEST_MODELDEF → MODELDEF, ECHOREQUEST → ECHORESPONSE, KEEPALIVE subscribes the address it
//! comes from to unicast frames (puj's client sends it from its data socket once at connect and
//! then every `keepalive_s`); a subscriber not heard from for `subscriber_timeout_s` is dropped.
//! Other requests are answered with UNRECOGNIZED_REQUEST, undecodable packets are counted and
//! ignored.
//!
//! Frames go out when the owner calls [`NatNetServer::send_frame`]: to every unicast subscriber
//! and, when `multicast` is set, to the group on the data port (sent on the interface
//! `address`, loopback delivery on, TTL 1).

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use puj_drivers::natnet::decode::decode;
use puj_drivers::natnet::encode::{encode, encode_frame_into};
use puj_drivers::natnet::message::*;
use puj_io::clock::monotonic_s;
use puj_io::error::{Error, Result};
use puj_io::thread::{StoppableThread, lock};

/// How a [`NatNetServer`] listens and what it says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct NatNetServerOptions {
    /// The NatNet version of every packet it sends (3.0 through 4.2).
    pub version: Version,
    /// Application name in SERVERINFO.
    pub name: String,
    /// Application version in SERVERINFO.
    pub app_version: [u8; 4],
    /// The address both sockets bind to (and the multicast interface).
    pub address: Ipv4Addr,
    /// The command port; 0 = an ephemeral port (see [`NatNetServer::command_port`]).
    pub command_port: u16,
    /// The data port frames are sent from (and, multicast, to); 0 = ephemeral.
    pub data_port: u16,
    /// Stream to the multicast group (besides unicast subscribers).
    pub multicast: bool,
    /// The multicast group.
    pub multicast_group: Ipv4Addr,
    /// Camera-clock ticks per second announced in SERVERINFO.
    pub clock_frequency_hz: u64,
    /// A unicast subscriber not heard from (KEEPALIVE) for this long is dropped (s).
    pub subscriber_timeout_s: f64,
}

impl Default for NatNetServerOptions {
    fn default() -> Self {
        Self {
            version: Version::V4_1,
            name: "puj NatNet server".into(),
            app_version: [0, 1, 0, 0],
            address: Ipv4Addr::LOCALHOST,
            command_port: 0,
            data_port: 0,
            multicast: false,
            multicast_group: Ipv4Addr::from(puj_drivers::natnet::MULTICAST_GROUP),
            clock_frequency_hz: 10_000_000,
            subscriber_timeout_s: 5.0,
        }
    }
}

/// Counters of a running server.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ServerStats {
    /// CONNECTs answered.
    pub connects: u64,
    /// REQUEST_MODELDEFs answered.
    pub model_requests: u64,
    /// KEEPALIVEs received.
    pub keepalives: u64,
    /// Command-port packets that did not decode.
    pub bad_packets: u64,
    /// FRAMEOFDATA packets sent (one per destination).
    pub frames_sent: u64,
    /// Unicast subscribers now.
    pub subscribers: usize,
}

#[derive(Debug)]
struct State {
    model_defs: Vec<u8>,
    subscribers: Vec<(SocketAddr, f64)>,
    stats: ServerStats,
    frame_buf: Vec<u8>,
}

/// A running NatNet server; [`NatNetServer::stop`] (or drop) ends its command thread.
#[derive(Debug)]
pub struct NatNetServer {
    options: NatNetServerOptions,
    command_port: u16,
    data_port: u16,
    data: UdpSocket,
    state: Arc<Mutex<State>>,
    command: StoppableThread,
}

impl NatNetServer {
    /// Binds the command and data sockets and starts answering on the command port with
    /// `model_defs` as the model definitions. Fails (naming the address) if a port is taken or
    /// the version is one the encoder does not write.
    pub fn start(options: NatNetServerOptions, model_defs: &ModelDefs) -> Result<Self> {
        use socket2::{Domain, Protocol, Socket, Type};
        let device = format!("natnet server {}:{}", options.address, options.command_port);
        let fail = |what: &str, e: std::io::Error| Error::device(&device, format!("{what}: {e}"));
        let defs = encode(&Message::ModelDefs(model_defs.clone()), options.version)?;
        let command = UdpSocket::bind(SocketAddrV4::new(options.address, options.command_port))
            .map_err(|e| fail("binding the command port", e))?;
        command
            .set_read_timeout(Some(Duration::from_millis(20)))
            .map_err(|e| fail("setting a timeout", e))?;
        let command_port = command
            .local_addr()
            .map_err(|e| fail("reading the command port", e))?
            .port();
        let data = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))
            .map_err(|e| fail("creating the data socket", e))?;
        // SO_REUSEADDR: a multicast client on this machine binds the same port on 0.0.0.0.
        data.set_reuse_address(true)
            .map_err(|e| fail("SO_REUSEADDR", e))?;
        let at = SocketAddrV4::new(options.address, options.data_port);
        data.bind(&at.into())
            .map_err(|e| fail(&format!("binding the data port {at}"), e))?;
        if options.multicast {
            data.set_multicast_if_v4(&options.address)
                .map_err(|e| fail("IP_MULTICAST_IF", e))?;
            data.set_multicast_loop_v4(true)
                .map_err(|e| fail("IP_MULTICAST_LOOP", e))?;
            data.set_multicast_ttl_v4(1)
                .map_err(|e| fail("IP_MULTICAST_TTL", e))?;
        }
        let data: UdpSocket = data.into();
        let data_port = data
            .local_addr()
            .map_err(|e| fail("reading the data port", e))?
            .port();
        let state = Arc::new(Mutex::new(State {
            model_defs: defs,
            subscribers: Vec::new(),
            stats: ServerStats::default(),
            frame_buf: Vec::new(),
        }));
        let mut resolved = options;
        resolved.command_port = command_port;
        resolved.data_port = data_port;
        let info = encode(
            &Message::ServerInfo(ServerInfo {
                sender: SenderInfo {
                    name: resolved.name.clone(),
                    app_version: resolved.app_version,
                    natnet_version: resolved.version,
                },
                connection: Some(ConnectionInfo {
                    clock_frequency_hz: resolved.clock_frequency_hz,
                    data_port,
                    multicast: resolved.multicast,
                    multicast_group: resolved.multicast_group.octets(),
                }),
            }),
            resolved.version,
        )?;
        let command = {
            let state = Arc::clone(&state);
            let version = resolved.version;
            StoppableThread::spawn(format!("natnet-server-{command_port}"), move |stop| {
                serve(command, version, info, &state, stop)
            })
            .map_err(|e| fail("starting the command thread", e))?
        };
        Ok(Self {
            options: resolved,
            command_port,
            data_port,
            data,
            state,
            command,
        })
    }

    /// The options, with the bound ports filled in.
    pub fn options(&self) -> &NatNetServerOptions {
        &self.options
    }

    /// The command port it listens on.
    pub fn command_port(&self) -> u16 {
        self.command_port
    }

    /// The data port (frames are sent from it; multicast frames to it).
    pub fn data_port(&self) -> u16 {
        self.data_port
    }

    /// The NatNet version it speaks.
    pub fn version(&self) -> Version {
        self.options.version
    }

    /// Replaces the model definitions answered from now on.
    pub fn set_model_defs(&self, defs: &ModelDefs) -> Result<()> {
        let bytes = encode(&Message::ModelDefs(defs.clone()), self.options.version)?;
        lock(&self.state).model_defs = bytes;
        Ok(())
    }

    /// Counters so far.
    pub fn stats(&self) -> ServerStats {
        lock(&self.state).stats
    }

    /// Encodes `frame` once and sends it to every live unicast subscriber and, if multicast,
    /// to the group. Returns the number of destinations. A send that fails (a subscriber that
    /// went away) is skipped; an encoding failure is an error.
    pub fn send_frame(&self, frame: &FrameOfData) -> Result<usize> {
        let mut s = lock(&self.state);
        let State {
            frame_buf,
            subscribers,
            stats,
            ..
        } = &mut *s;
        encode_frame_into(frame, self.options.version, frame_buf)?;
        let now = monotonic_s();
        let timeout = self.options.subscriber_timeout_s;
        subscribers.retain(|(_, seen)| now - seen <= timeout);
        let mut sent = 0;
        for (to, _) in subscribers.iter() {
            if self.data.send_to(frame_buf, to).is_ok() {
                sent += 1;
            }
        }
        if self.options.multicast {
            let group = SocketAddrV4::new(self.options.multicast_group, self.data_port);
            if self.data.send_to(frame_buf, group).is_ok() {
                sent += 1;
            }
        }
        stats.frames_sent += sent as u64;
        stats.subscribers = subscribers.len();
        Ok(sent)
    }

    /// Stops the command thread (idempotent through drop).
    pub fn stop(mut self) {
        self.command.stop();
    }
}

/// The command thread.
fn serve(
    sock: UdpSocket,
    version: Version,
    server_info: Vec<u8>,
    state: &Mutex<State>,
    stop: &AtomicBool,
) {
    let mut buf = vec![0u8; 65536];
    let unrecognized = encode(&Message::UnrecognizedRequest, version).unwrap_or_default();
    while !stop.load(Ordering::Relaxed) {
        let (n, from) = match sock.recv_from(&mut buf) {
            Ok(r) => r,
            // Timeouts let the loop see `stop`; ICMP errors of an earlier reply are not ours.
            Err(_) => continue,
        };
        let reply: Option<Vec<u8>> = match decode(&buf[..n], version) {
            Ok(Message::Connect(_)) => {
                lock(state).stats.connects += 1;
                Some(server_info.clone())
            }
            Ok(Message::RequestModelDef) => {
                let mut s = lock(state);
                s.stats.model_requests += 1;
                Some(s.model_defs.clone())
            }
            Ok(Message::KeepAlive) => {
                let now = monotonic_s();
                let mut s = lock(state);
                s.stats.keepalives += 1;
                match s.subscribers.iter_mut().find(|(a, _)| *a == from) {
                    Some(e) => e.1 = now,
                    None => s.subscribers.push((from, now)),
                }
                s.stats.subscribers = s.subscribers.len();
                None
            }
            Ok(Message::EchoRequest(t)) => encode(
                &Message::EchoResponse {
                    request: t,
                    server: (monotonic_s() * 1e9) as u64,
                },
                version,
            )
            .ok(),
            Ok(Message::Disconnect) => {
                let mut s = lock(state);
                s.subscribers.retain(|(a, _)| *a != from);
                s.stats.subscribers = s.subscribers.len();
                None
            }
            Ok(Message::Request(_) | Message::RequestFrameOfData) => Some(unrecognized.clone()),
            Ok(_) => None,
            Err(_) => {
                lock(state).stats.bad_packets += 1;
                None
            }
        };
        if let Some(r) = reply {
            let _ = sock.send_to(&r, from);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use puj_drivers::natnet::decode::message_id;

    fn defs() -> ModelDefs {
        ModelDefs {
            descriptions: vec![DataDescription::RigidBody(RigidBodyDescription {
                name: "tip".into(),
                id: 7,
                parent_id: -1,
                rotation_offset: [0.0, 0.0, 0.0, 1.0],
                ..Default::default()
            })],
        }
    }

    fn ask(sock: &UdpSocket, to: u16, m: &Message, v: Version) -> Vec<u8> {
        sock.send_to(&encode(m, v).unwrap(), ("127.0.0.1", to))
            .unwrap();
        let mut buf = vec![0u8; 65536];
        let (n, _) = sock.recv_from(&mut buf).unwrap();
        buf.truncate(n);
        buf
    }

    /// The server's answers decode, by the library's decoder, to what it was given; a
    /// keep-alive subscribes; frames reach the subscriber and nobody else.
    #[test]
    fn answers_the_handshake_and_streams_to_subscribers() {
        for v in [Version::V3_0, Version::V4_0, Version::V4_1, Version::V4_2] {
            let server = NatNetServer::start(
                NatNetServerOptions {
                    version: v,
                    ..Default::default()
                },
                &defs(),
            )
            .unwrap();
            let c = UdpSocket::bind("127.0.0.1:0").unwrap();
            c.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
            let connect = Message::Connect(SenderInfo::default());
            let info = ask(&c, server.command_port(), &connect, v);
            let Message::ServerInfo(info) = decode(&info, Version::V3_0).unwrap() else {
                panic!("not SERVERINFO")
            };
            assert_eq!(info.sender.natnet_version, v);
            assert_eq!(info.connection.unwrap().data_port, server.data_port());
            let m = ask(&c, server.command_port(), &Message::RequestModelDef, v);
            assert_eq!(decode(&m, v).unwrap(), Message::ModelDefs(defs()));
            let r = ask(&c, server.command_port(), &Message::Request("x".into()), v);
            assert_eq!(message_id(&r), Some(id::UNRECOGNIZED_REQUEST));
            assert_eq!(server.send_frame(&FrameOfData::default()).unwrap(), 0);
            let data = UdpSocket::bind("127.0.0.1:0").unwrap();
            data.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
            data.send_to(
                &encode(&Message::KeepAlive, v).unwrap(),
                ("127.0.0.1", server.command_port()),
            )
            .unwrap();
            let t0 = monotonic_s();
            while server.stats().subscribers == 0 && monotonic_s() - t0 < 2.0 {
                std::thread::sleep(Duration::from_millis(1));
            }
            let f = FrameOfData {
                frame_number: 42,
                rigid_bodies: vec![RigidBody {
                    id: 7,
                    position: [0.1, 0.2, 0.3],
                    rotation: [0.0, 0.0, 0.0, 1.0],
                    mean_error: 1e-4,
                    params: 1,
                }],
                ..Default::default()
            };
            assert_eq!(server.send_frame(&f).unwrap(), 1);
            let mut buf = vec![0u8; 65536];
            let (n, from) = data.recv_from(&mut buf).unwrap();
            assert_eq!(from.port(), server.data_port());
            assert_eq!(
                decode(&buf[..n], v).unwrap(),
                Message::FrameOfData(Box::new(f))
            );
            let s = server.stats();
            assert_eq!((s.connects, s.model_requests, s.frames_sent), (1, 1, 1));
        }
    }

    fn wait_for(server: &NatNetServer, done: impl Fn(ServerStats) -> bool) -> ServerStats {
        let t0 = monotonic_s();
        while !done(server.stats()) && monotonic_s() - t0 < 2.0 {
            std::thread::sleep(Duration::from_millis(1));
        }
        server.stats()
    }

    /// NaturalPoint's SDK clients send KEEPALIVE as the header with size 0 plus a NUL: it
    /// subscribes like any keep-alive. A declared size beyond the datagram is still refused.
    #[test]
    fn keepalive_with_a_trailing_nul_subscribes_a_declared_size_beyond_the_datagram_does_not() {
        let server = NatNetServer::start(NatNetServerOptions::default(), &defs()).unwrap();
        let to = ("127.0.0.1", server.command_port());
        let liar = UdpSocket::bind("127.0.0.1:0").unwrap();
        liar.send_to(&[10, 0, 2, 0, 0], to).unwrap();
        let s = wait_for(&server, |s| s.bad_packets == 1);
        assert_eq!((s.bad_packets, s.keepalives, s.subscribers), (1, 0, 0));
        let sdk = UdpSocket::bind("127.0.0.1:0").unwrap();
        sdk.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        sdk.send_to(&[10, 0, 0, 0, 0], to).unwrap();
        let s = wait_for(&server, |s| s.subscribers == 1);
        assert_eq!((s.bad_packets, s.keepalives, s.subscribers), (1, 1, 1));
        let f = FrameOfData {
            frame_number: 9,
            ..Default::default()
        };
        assert_eq!(server.send_frame(&f).unwrap(), 1);
        let mut buf = vec![0u8; 65536];
        let (n, _) = sdk.recv_from(&mut buf).unwrap();
        assert_eq!(
            decode(&buf[..n], server.version()).unwrap(),
            Message::FrameOfData(Box::new(f))
        );
    }

    /// A client started before its server connects once the server comes up within the
    /// handshake timeout (its CONNECT is sent again until answered).
    #[test]
    fn client_connects_to_a_server_that_comes_up_after_it() {
        use puj_drivers::natnet::{NatNetClient, NatNetClientConfig};
        let port = UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let late = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            let options = NatNetServerOptions {
                command_port: port,
                ..Default::default()
            };
            NatNetServer::start(options, &defs()).unwrap()
        });
        let t0 = monotonic_s();
        let client = NatNetClient::connect(&NatNetClientConfig {
            command_port: port,
            multicast: false,
            handshake_timeout_s: 2.0,
            ..Default::default()
        });
        let elapsed = monotonic_s() - t0;
        let server = late.join().unwrap();
        let client = client.unwrap();
        assert_eq!(client.model_defs(), &defs());
        assert!((0.3..1.5).contains(&elapsed), "connected after {elapsed} s");
        assert!(server.stats().connects >= 1);
    }

    #[test]
    fn a_taken_port_is_an_error_naming_it() {
        let a = NatNetServer::start(NatNetServerOptions::default(), &defs()).unwrap();
        let e = NatNetServer::start(
            NatNetServerOptions {
                command_port: a.command_port(),
                ..Default::default()
            },
            &defs(),
        )
        .unwrap_err();
        assert!(
            e.to_string()
                .contains(&format!("natnet server 127.0.0.1:{}", a.command_port())),
            "{e}"
        );
    }
}
