use std::net::TcpStream;
use std::time::{Duration, Instant};

use foxglove::Decode;
use foxglove::schemas::FrameTransforms;
use tungstenite::client::IntoClientRequest;
use tungstenite::http::HeaderValue;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

use super::*;
use crate::record::synthetic_tick;

type Client = WebSocket<MaybeTlsStream<TcpStream>>;

fn connect(port: u16) -> Client {
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_static("foxglove.websocket.v1, foxglove.sdk.v1"),
    );
    let (client, response) = tungstenite::connect(request).expect("the live view accepts");
    assert_eq!(
        response.headers()["Sec-WebSocket-Protocol"],
        "foxglove.sdk.v1",
        "the protocol's current name"
    );
    if let MaybeTlsStream::Plain(s) = client.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    }
    client
}

fn next_json(client: &mut Client) -> serde_json::Value {
    loop {
        match client.read().expect("a message within 5 s") {
            Message::Text(t) => return serde_json::from_str(t.as_str()).unwrap(),
            Message::Ping(_) | Message::Pong(_) => {}
            other => panic!("expected a JSON message, got {other:?}"),
        }
    }
}

/// A tick with real rotations: frame `i` rotated about z by `0.1 · i + 0.01 · k`.
fn tick(n: usize, k: u64) -> TickRecord {
    let mut rec = TickRecord::new(n, false);
    rec.tick = k;
    rec.now_s = k as f64 * 1e-3;
    for (i, f) in rec.measurement.frames.iter_mut().enumerate() {
        *f = Pose::from_parts(
            nalgebra::Translation3::new(0.01 * i as f64, 0.002 * k as f64, -0.05 * i as f64),
            nalgebra::Rotation3::from_axis_angle(
                &nalgebra::Vector3::z_axis(),
                0.1 * i as f64 + 0.01 * k as f64,
            ),
        );
    }
    rec
}

use puj_core::Pose;

#[test]
fn a_client_gets_server_info_the_tf_channel_and_every_tick() {
    let options = LiveOptions {
        port: 0,
        poll_interval_s: 0.002,
        ..LiveOptions::default()
    };
    let mut live = LiveView::start(2, false, 8, &options).unwrap();
    let mut client = connect(live.port());
    let info = next_json(&mut client);
    assert_eq!(info["op"], "serverInfo");
    let advertise = next_json(&mut client);
    assert_eq!(advertise["op"], "advertise");
    let channels = advertise["channels"].as_array().unwrap();
    let tf = channels
        .iter()
        .find(|c| c["topic"] == "/tf")
        .expect("the /tf channel is advertised");
    assert_eq!(tf["schemaName"], "foxglove.FrameTransforms");
    assert_eq!(tf["encoding"], "protobuf");
    let topics: Vec<_> = channels.iter().map(|c| c["topic"].clone()).collect();
    for t in ["/puj/scene", "/puj/pressures", "/puj/log"] {
        assert!(topics.contains(&t.into()), "{t} in {topics:?}");
    }
    let subscribe = serde_json::json!({"op": "subscribe",
        "subscriptions": [{"id": 7, "channelId": tf["id"]}]});
    client.send(Message::text(subscribe.to_string())).unwrap();
    // The subscription reaches the server's task asynchronously: wait for it by sending ticks
    // until one arrives, then send a numbered batch at the loop's pace.
    let start = Instant::now();
    let first = loop {
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "no message arrived"
        );
        live.record_tick(&tick(2, 0)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
        if let MaybeTlsStream::Plain(s) = client.get_ref() {
            s.set_nonblocking(true).unwrap();
        }
        let got = client.read();
        if let MaybeTlsStream::Plain(s) = client.get_ref() {
            s.set_nonblocking(false).unwrap();
        }
        if let Ok(Message::Binary(b)) = got {
            break b;
        }
    };
    assert_eq!(first[0], 1, "message data opcode");
    assert_eq!(u32::from_le_bytes(first[1..5].try_into().unwrap()), 7);
    // Drain what the warm-up left, then 200 ticks at 1 kHz arrive, in order.
    std::thread::sleep(Duration::from_millis(50));
    if let MaybeTlsStream::Plain(s) = client.get_ref() {
        s.set_nonblocking(true).unwrap();
    }
    while client.read().is_ok() {}
    if let MaybeTlsStream::Plain(s) = client.get_ref() {
        s.set_nonblocking(false).unwrap();
    }
    let n_ticks = 200;
    for k in 1..=n_ticks {
        live.record_tick(&tick(2, k)).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    for k in 1..=n_ticks {
        let Message::Binary(b) = client.read().expect("a tick within 5 s") else {
            panic!("expected binary message data");
        };
        let stamp = u64::from_le_bytes(b[5..13].try_into().unwrap());
        assert_eq!(stamp, crate::record::log_time_ns(k as f64 * 1e-3));
        let tf = FrameTransforms::decode(&b[13..]).unwrap();
        let names: Vec<_> = tf
            .transforms
            .iter()
            .map(|t| t.child_frame_id.as_str())
            .collect();
        assert_eq!(names, ["base", "segment1", "segment2", "target"]);
        let want = tick(2, k);
        for (t, f) in tf.transforms.iter().zip(&want.measurement.frames) {
            assert_eq!(t.parent_frame_id, "world");
            let p = t.translation.unwrap();
            assert_eq!([p.x, p.y, p.z], f.translation.vector.as_slice());
            let q = t.rotation.unwrap();
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                q.w, q.x, q.y, q.z,
            ));
            assert!((q.to_rotation_matrix().matrix() - f.rotation.matrix()).amax() < 1e-12);
        }
    }
    assert_eq!(live.stop(), 0);
}

#[test]
fn a_stalled_server_thread_drops_and_counts_ticks_without_delaying_one() {
    // A client that never reads, and a drain that wakes once a second: the 8 slots fill, the
    // rest of 10 000 ticks are dropped and counted, and no tick waits.
    let options = LiveOptions {
        port: 0,
        queue_ticks: 8,
        poll_interval_s: 1.0,
        ..LiveOptions::default()
    };
    let mut live = LiveView::start(4, true, 16, &options).unwrap();
    let _silent = connect(live.port());
    std::thread::sleep(Duration::from_millis(20)); // the drain's first pass is over
    let rec = synthetic_tick(4, true, 3, 0);
    let mut slowest = Duration::ZERO;
    let n = 10_000;
    for _ in 0..n {
        let t = Instant::now();
        live.record_tick(&rec).unwrap();
        slowest = slowest.max(t.elapsed());
    }
    assert_eq!(live.dropped(), n - 8);
    assert!(
        slowest < Duration::from_millis(5),
        "a tick waited {slowest:?}"
    );
    // A wrong shape is an input error naming the field.
    let err = live
        .record_tick(&synthetic_tick(3, true, 3, 0))
        .unwrap_err();
    assert!(err.to_string().contains("frames"), "{err}");
}

#[test]
fn the_address_is_host_and_port_or_a_port_on_this_machine() {
    let o = LiveOptions::parse("9000").unwrap();
    assert_eq!((o.host.as_str(), o.port), ("127.0.0.1", 9000));
    let o = LiveOptions::parse("0.0.0.0:8765").unwrap();
    assert_eq!((o.host.as_str(), o.port), ("0.0.0.0", 8765));
    let o = LiveOptions::parse("[::1]:8765").unwrap();
    assert_eq!((o.host.as_str(), o.port), ("::1", 8765));
    let err = LiveOptions::parse("localhost:99999")
        .unwrap_err()
        .to_string();
    assert!(err.contains("--live") && err.contains("99999"), "{err}");
    assert!(LiveOptions::parse(":80").is_err());
}
