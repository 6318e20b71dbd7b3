//! The NatNet client and source over real sockets on 127.0.0.1, against the library's server
//! ([`NatNetServer`], made of our encoder; unicast, and multicast on `lo`), and the source's
//! frame mapping against a feed double. Every server here stops within a few seconds.

use std::net::{Ipv4Addr, UdpSocket};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use nalgebra::{Rotation3, Translation3, Vector3};
use puj_core::Pose;
use puj_core::config::mocap::{BodyRef, MocapBackend, MocapConfig, TransformConfig};
use puj_drivers::natnet::source::FrameFeed;
use puj_drivers::natnet::*;
use puj_emu::natnet_server::{NatNetServer, NatNetServerOptions};
use puj_io::thread::StoppableThread;
use puj_io::{Error, Measurement, Source};

const GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 42, 199);

fn model_defs() -> ModelDefs {
    let rb = |name: &str, id| {
        DataDescription::RigidBody(RigidBodyDescription {
            name: name.into(),
            id,
            parent_id: -1,
            rotation_offset: [0.0, 0.0, 0.0, 1.0],
            ..Default::default()
        })
    };
    ModelDefs {
        descriptions: vec![rb("base", 10), rb("tip", 20)],
    }
}

/// Frame `n`: body 10 at (n, 0, 0) mm, body 20 at (0, 0, 0.3) m, untracked on odd frames.
fn frame(n: i32) -> FrameOfData {
    FrameOfData {
        frame_number: n,
        rigid_bodies: vec![
            RigidBody {
                id: 10,
                position: [n as f32 * 1e-3, 0.0, 0.0],
                rotation: [0.0, 0.0, 0.0, 1.0],
                mean_error: 1e-4,
                params: 1,
            },
            RigidBody {
                id: 20,
                position: [0.0, 0.0, 0.3],
                rotation: [0.0, 0.0, 0.0, 1.0],
                mean_error: 1e-4,
                params: u16::from(n % 2 == 0),
            },
        ],
        timestamp_s: f64::from(n) / 120.0,
        precision_s: 5,
        ..Default::default()
    }
}

/// The library's NatNet 4.1 server on 127.0.0.1, with a thread that streams `frame(n)` every
/// 2 ms to its unicast subscribers (those that sent KEEPALIVE) or to the multicast group, for
/// at most `for_s`.
struct TestServer {
    command_port: u16,
    data_port: u16,
    // Dropping it stops the streaming thread.
    _streaming: StoppableThread,
}

impl TestServer {
    fn start(multicast: bool, for_s: f64) -> Self {
        let server = NatNetServer::start(
            NatNetServerOptions {
                version: Version::V4_1,
                name: "puj test server".into(),
                app_version: [3, 1, 0, 0],
                multicast,
                multicast_group: GROUP,
                ..NatNetServerOptions::default()
            },
            &model_defs(),
        )
        .unwrap();
        let (command_port, data_port) = (server.command_port(), server.data_port());
        let streaming = StoppableThread::spawn("test-natnet-stream", move |stop| {
            let started = Instant::now();
            let mut n = 0;
            while !stop.load(Ordering::Relaxed) && started.elapsed().as_secs_f64() < for_s {
                n += 1;
                server.send_frame(&frame(n)).unwrap();
                std::thread::sleep(Duration::from_millis(2));
            }
            server.stop();
        })
        .unwrap();
        Self {
            command_port,
            data_port,
            _streaming: streaming,
        }
    }
}

fn client_config(server: &TestServer, multicast: bool) -> NatNetClientConfig {
    NatNetClientConfig {
        command_port: server.command_port,
        data_port: server.data_port,
        multicast,
        multicast_group: GROUP,
        keepalive_s: 0.05,
        ..NatNetClientConfig::default()
    }
}

/// Polls `latest` (which never blocks) until a frame arrives, for at most 3 s.
fn next_frame(c: &mut NatNetClient) -> ReceivedFrame {
    let mut r = ReceivedFrame::default();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        if c.latest(&mut r).unwrap() {
            return r;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    panic!("no frame within 3 s ({:?})", c.stats());
}

fn handshake_and_stream(multicast: bool) {
    let server = TestServer::start(multicast, 5.0);
    let mut c = NatNetClient::connect(&client_config(&server, multicast)).unwrap();
    assert_eq!(c.version(), Version::V4_1, "SERVERINFO selects the decoder");
    assert_eq!(c.server_info().sender.name, "puj test server");
    assert_eq!(c.model_defs().rigid_body_id("tip"), Some(20));
    let before = puj_io::clock::monotonic_s();
    let a = next_frame(&mut c);
    let b = next_frame(&mut c);
    let after = puj_io::clock::monotonic_s();
    assert!(b.frame.frame_number > a.frame.frame_number);
    assert!(before - 3.0 <= a.received_s && a.received_s <= b.received_s && b.received_s <= after);
    assert_eq!(b.frame, frame(b.frame.frame_number), "decoded as sent");
    assert_eq!(b.frame.precision_s, 5);
}

#[test]
fn unicast_handshake_keepalive_and_frames() {
    handshake_and_stream(false);
}

#[test]
fn multicast_on_loopback() {
    handshake_and_stream(true);
}

#[test]
fn no_server_is_a_timeout_naming_it() {
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let e = NatNetClient::connect(&NatNetClientConfig {
        command_port: port,
        multicast: false,
        handshake_timeout_s: 0.2,
        ..NatNetClientConfig::default()
    })
    .unwrap_err();
    assert!(
        e.to_string().contains(&format!("natnet 127.0.0.1:{port}")),
        "{e}"
    );
}

#[test]
fn source_from_config_over_unicast() {
    let server = TestServer::start(false, 5.0);
    let cfg = MocapConfig {
        backend: MocapBackend::Natnet,
        command_port: server.command_port,
        data_port: server.data_port,
        multicast: false,
        bodies: vec![BodyRef::Name("base".into()), BodyRef::Id(20)],
        stale_after_s: 2.0,
        ..MocapConfig::default()
    };
    let mut src = NatNetSource::from_config(&cfg).unwrap();
    let mut m = Measurement::empty(2);
    let t0 = Instant::now();
    let (mut saw_valid, mut saw_invalid) = (false, false);
    while t0.elapsed() < Duration::from_secs(3) && !(saw_valid && saw_invalid) {
        if src.read(&mut m).unwrap() {
            assert!(m.valid[0]);
            assert_eq!(m.device_stamp_s, Some(m.seq as f64 / 120.0));
            let x = m.frames[0].translation.vector.x;
            assert!(
                (x - m.seq as f64 * 1e-3).abs() < 1e-6,
                "{x} for frame {}",
                m.seq
            );
            if m.valid[1] {
                saw_valid = true;
                assert!((m.frames[1].translation.vector.z - 0.3).abs() < 1e-7);
            } else {
                saw_invalid = true;
                assert_eq!(
                    m.frames[1],
                    Pose::identity(),
                    "an untracked body is not a pose"
                );
            }
        }
    }
    assert!(saw_valid && saw_invalid);
    let mut bad = cfg.clone();
    bad.bodies[1] = BodyRef::Name("elbow".into());
    let e = NatNetSource::from_config(&bad).err().unwrap();
    assert!(e.to_string().contains("mocap.bodies[1] = \"elbow\""), "{e}");
}

/// A feed of scripted frames.
struct Script(Vec<ReceivedFrame>);
impl FrameFeed for Script {
    fn latest(&mut self, out: &mut ReceivedFrame) -> puj_io::Result<bool> {
        if self.0.is_empty() {
            return Ok(false);
        }
        *out = self.0.remove(0);
        Ok(true)
    }
    fn name(&self) -> &str {
        "script"
    }
}

#[test]
fn source_maps_offsets_and_registration_and_never_repeats_a_pose() {
    let rb = |id, p: [f32; 3], q: [f32; 4], params| RigidBody {
        id,
        position: p,
        rotation: q,
        mean_error: 0.0,
        params,
    };
    let s = std::f32::consts::FRAC_1_SQRT_2;
    // Body 1 at (1, 2, 3) turned 90° about z; body 2 at the origin.
    let f1 = FrameOfData {
        frame_number: 1,
        timestamp_s: 0.5,
        rigid_bodies: vec![
            rb(1, [1.0, 2.0, 3.0], [0.0, 0.0, s, s], 1),
            rb(2, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], 1),
        ],
        ..Default::default()
    };
    // Frame 2: body 1 untracked, body 2 missing.
    let f2 = FrameOfData {
        frame_number: 2,
        rigid_bodies: vec![rb(1, [1.0, 2.0, 3.0], [0.0, 0.0, s, s], 0)],
        ..Default::default()
    };
    let now = puj_io::clock::monotonic_s();
    let feed = Script(vec![
        ReceivedFrame {
            frame: f1,
            received_s: now,
        },
        ReceivedFrame {
            frame: f2,
            received_s: now + 1e-3,
        },
    ]);
    // Pivot 10 mm along the segment frame's x; registration: mocap world shifted by −1 m in z
    // and turned −90° about z.
    let offset = Pose::from_parts(Translation3::new(0.01, 0.0, 0.0), Rotation3::identity());
    let reg = Pose::from_parts(
        Translation3::new(0.0, 0.0, -1.0),
        Rotation3::from_axis_angle(&Vector3::z_axis(), -std::f64::consts::FRAC_PI_2),
    );
    let bodies = vec![
        SourceBody { id: 1, offset },
        SourceBody {
            id: 2,
            offset: Pose::identity(),
        },
    ];
    let mut src = NatNetSource::new(feed, bodies, reg, 0.05);
    let mut m = Measurement::empty(2);
    assert!(src.read(&mut m).unwrap());
    assert_eq!((m.seq, m.stamp_s, m.device_stamp_s), (1, now, Some(0.5)));
    // S = reg · T_body · offset⁻¹: the body's x axis is world y; the pivot sits 10 mm along
    // the segment's x, so the segment origin is at (1, 2 − 0.01, 3) in the mocap world, then
    // rotated −90° about z: (2 − 0.01, −1, 3), shifted: (1.99, −1, 2); orientation identity.
    let t = m.frames[0].translation.vector;
    assert!((t - Vector3::new(1.99, -1.0, 2.0)).norm() < 1e-6, "{t}");
    assert!((m.frames[0].rotation.matrix() - nalgebra::Matrix3::identity()).norm() < 1e-6);
    assert!(m.all_valid());
    assert!(src.read(&mut m).unwrap());
    assert_eq!(m.valid, [false, false]);
    assert_eq!(m.frames, [Pose::identity(); 2], "never the previous pose");
    // Nothing new: false, then a timeout once stale_after_s has passed.
    assert!(!src.read(&mut m).unwrap());
    std::thread::sleep(Duration::from_millis(80));
    let e = src.read(&mut m).unwrap_err();
    assert!(
        matches!(e, Error::Timeout { ref device, timeout_s } if device == "script" && timeout_s == 0.05),
        "{e}"
    );
    // A wrong-sized measurement is an error naming both sizes.
    let e = src.read(&mut Measurement::empty(3)).unwrap_err();
    assert!(
        e.to_string().contains("3 frames") && e.to_string().contains("has 2"),
        "{e}"
    );
    let _ = TransformConfig::default();
}
