//! The NatNet decoder against real Motive 2.1 / NatNet 3.0 traffic (../shared/data/natnet-3.0)
//! and NaturalPoint's SampleClient output of the same session as an answer key.
#![cfg(feature = "natnet")]

use std::path::PathBuf;

use puj_drivers::natnet::{self, DataDescription, FrameOfData, Message, Version, decode, encode};

fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/natnet-3.0")
}

fn read(name: &str) -> Vec<u8> {
    let p = data_dir().join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The UDP payloads of the capture, in order (Ethernet / IPv4 / UDP).
fn udp_payloads() -> Vec<Vec<u8>> {
    use pcap_file::pcapng::{Block, PcapNgReader};
    let file = std::fs::File::open(data_dir().join("traffic.pcapng")).expect("traffic.pcapng");
    let mut reader = PcapNgReader::new(file).expect("a pcapng file");
    let mut out = Vec::new();
    while let Some(block) = reader.next_block() {
        let data = match block.expect("a well-formed block") {
            Block::EnhancedPacket(p) => p.data.into_owned(),
            Block::SimplePacket(p) => p.data.into_owned(),
            _ => continue,
        };
        // Ethernet II, IPv4, UDP.
        if data.len() < 14 + 20 + 8 || data[12..14] != [0x08, 0x00] {
            continue;
        }
        let ip = &data[14..];
        let ihl = usize::from(ip[0] & 0x0f) * 4;
        if ip[9] != 17 {
            continue;
        }
        let total = usize::from(u16::from_be_bytes([ip[2], ip[3]]));
        let udp = &ip[ihl..total];
        let len = usize::from(u16::from_be_bytes([udp[4], udp[5]]));
        out.push(udp[8..len].to_vec());
    }
    out
}

fn frame(m: Message) -> FrameOfData {
    match m {
        Message::FrameOfData(f) => *f,
        other => panic!("expected a frame, got {other:?}"),
    }
}

#[test]
fn frame_162734_known_values() {
    let f = frame(decode(&read("mocapframe_packet_v3.bin"), Version::V3_0).unwrap());
    assert_eq!(f.frame_number, 162734);
    assert_eq!(f.rigid_bodies.len(), 1);
    let b = f.rigid_bodies[0];
    assert_eq!(b.id, 2);
    // The README's values are printed to 7 or 8 significant digits.
    let near = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-7);
    assert!(
        near(&b.position, &[0.1744466, 1.4471314, -0.734_304]),
        "{:?}",
        b.position
    );
    assert!(
        near(
            &b.rotation,
            &[-0.05459423, 0.5099482, 0.04370357, -0.8573577]
        ),
        "{:?}",
        b.rotation
    );
    assert!((b.mean_error - 0.0005152203).abs() < 1e-10);
    assert!(b.tracking_valid());
    // SampleClient: 5 other markers, 6 labeled ones, timestamp 1356.12 s.
    assert_eq!(f.unlabeled_markers.len(), 5);
    assert_eq!(f.labeled_markers.len(), 6);
    assert!((f.timestamp_s - 1356.12).abs() < 0.005, "{}", f.timestamp_s);
    assert!(!f.models_changed());
    // Stamps are camera-clock ticks in order: mid-exposure ≤ received ≤ transmit.
    assert!(f.camera_mid_exposure <= f.camera_data_received);
    assert!(f.camera_data_received <= f.transmit);
}

/// The "occluded" capture: its rigid body (id 7) is still tracked (params = 1 on the wire);
/// what is occluded is one of its markers (labeled marker 7:2, params bit 0 set).
#[test]
fn occluded_frame_flags_the_occluded_marker() {
    let f = frame(decode(&read("mocapframe_packet_occluded_v3.bin"), Version::V3_0).unwrap());
    assert_eq!(f.frame_number, 269007);
    assert_eq!(f.rigid_bodies.len(), 1);
    assert_eq!((f.rigid_bodies[0].id, f.rigid_bodies[0].params), (7, 1));
    let occluded: Vec<i32> = f
        .labeled_markers
        .iter()
        .filter(|m| m.params & 1 != 0)
        .map(|m| m.id)
        .collect();
    assert_eq!(occluded, [7 << 16 | 2]);
}

/// Offset of the rigid body's params in frame 162734 (header 4, frame number 4, marker-set
/// count 4, unlabeled count 4 + 5 × 12, rigid-body count 4, id 4, pose 28, error 4).
const PARAMS_AT: usize = 4 + 4 + 4 + 4 + 60 + 4 + 4 + 28 + 4;

#[test]
fn cleared_valid_bit_reads_as_untracked() {
    let mut p = read("mocapframe_packet_v3.bin");
    assert_eq!(p[PARAMS_AT..PARAMS_AT + 2], [1, 0]);
    p[PARAMS_AT] = 0;
    let f = frame(decode(&p, Version::V3_0).unwrap());
    assert!(!f.rigid_bodies[0].tracking_valid());
}

#[test]
fn server_info_and_model_definitions() {
    let Message::ServerInfo(s) = decode(&read("serverinfo_packet_v3.bin"), Version::V3_0).unwrap()
    else {
        panic!("not a server info")
    };
    assert_eq!(s.sender.name, "Motive");
    assert_eq!(s.sender.app_version, [2, 1, 0, 0]);
    assert_eq!(s.sender.natnet_version, Version::V3_0);
    let c = s.connection.unwrap();
    assert_eq!(
        (c.data_port, c.multicast, c.multicast_group),
        (1511, true, [239, 255, 42, 99])
    );
    assert_eq!(c.clock_frequency_hz, 3_312_787);

    let Message::ModelDefs(m) = decode(&read("modeldef_packet_v3.bin"), Version::V3_0).unwrap()
    else {
        panic!("not model definitions")
    };
    assert_eq!(m.descriptions.len(), 3);
    assert_eq!(m.rigid_body_id("RaceQuad"), Some(2));
    let rb = m.rigid_bodies().next().unwrap();
    assert_eq!((rb.parent_id, rb.markers.len()), (-1, 5));
    let DataDescription::MarkerSet { name, markers } = &m.descriptions[2] else {
        panic!("not a marker set")
    };
    assert_eq!(name, "all");
    assert_eq!(markers[4], "RaceQuad_5");

    for (file, want) in [
        ("connect_packet_v3.bin", "connect"),
        ("discovery_packet_v3.bin", "discovery"),
        ("echorequest_packet_v3.bin", "echo request"),
        ("echoresponse_packet_v3.bin", "echo response"),
        ("requestmodeldef_packet_v3.bin", "model definition request"),
    ] {
        let m = decode(&read(file), Version::V3_0).unwrap();
        let ok = match &m {
            Message::Connect(s) | Message::Discovery(s) => {
                s.name == "NatNetLib" && s.natnet_version == Version::V3_0
            }
            Message::EchoRequest(_) | Message::EchoResponse { .. } => true,
            Message::RequestModelDef => true,
            _ => false,
        };
        assert!(ok, "{file}: expected a {want}, got {m:?}");
    }
}

#[test]
fn every_packet_of_the_capture_decodes_and_reencodes_byte_exact() {
    let packets = udp_payloads();
    let mut frames = Vec::new();
    for (i, p) in packets.iter().enumerate() {
        let m = decode(p, Version::V3_0).unwrap_or_else(|e| panic!("packet {i}: {e}"));
        assert!(!matches!(m, Message::Unknown { .. }), "packet {i}: {m:?}");
        // Our encoder reproduces the server's frames and model definitions byte for byte
        // (sender names are not: Motive leaves stale bytes after the NUL of the name field).
        if matches!(m, Message::FrameOfData(_) | Message::ModelDefs(_)) {
            assert_eq!(&encode(&m, Version::V3_0).unwrap(), p, "packet {i}");
        }
        if let Message::FrameOfData(f) = m {
            frames.push(*f);
        }
    }
    assert_eq!(frames.len(), 518);
    let numbers: Vec<i32> = frames.iter().map(|f| f.frame_number).collect();
    assert_eq!(numbers, (162734..=163251).collect::<Vec<_>>());
    // The software clock runs at the capture's 120 Hz.
    let dt = (frames[517].timestamp_s - frames[0].timestamp_s) / 517.0;
    assert!((dt - 1.0 / 120.0).abs() < 1e-4, "{dt}");
}

/// One frame of SampleClient_output.txt.
#[derive(Debug, Default)]
struct KeyFrame {
    id: i32,
    timestamp: f64,
    other_markers: usize,
    body: Option<(i32, bool, [f64; 7])>,
    labeled: usize,
}

fn answer_key() -> Vec<KeyFrame> {
    let text = std::fs::read_to_string(data_dir().join("SampleClient_output.txt")).unwrap();
    let mut out: Vec<KeyFrame> = Vec::new();
    let mut lines = text.lines().peekable();
    while let Some(line) = lines.next() {
        let line = line.trim();
        if let Some(v) = line.strip_prefix("FrameID : ") {
            out.push(KeyFrame {
                id: v.trim().parse().unwrap(),
                ..KeyFrame::default()
            });
        }
        let Some(k) = out.last_mut() else { continue };
        if let Some(v) = line.strip_prefix("Timestamp : ") {
            k.timestamp = v.trim().parse().unwrap();
        } else if let Some(v) = line.strip_prefix("Other Markers [Count=") {
            k.other_markers = v.trim_end_matches(']').parse().unwrap();
        } else if let Some(v) = line.strip_prefix("Labeled Markers [Count=") {
            k.labeled = v.trim_end_matches(']').parse().unwrap();
        } else if let Some(v) = line.strip_prefix("Rigid Body [ID=") {
            let id: i32 = v.split_whitespace().next().unwrap().parse().unwrap();
            let valid = v.contains("Valid=1");
            lines.next(); // the column header
            let vals: Vec<f64> = lines
                .next()
                .unwrap()
                .split_whitespace()
                .map(|x| x.parse().unwrap())
                .collect();
            k.body = Some((id, valid, vals.try_into().unwrap()));
        }
    }
    out
}

#[test]
fn sample_client_output_is_an_answer_key_for_frames_162734_to_162984() {
    let key = answer_key();
    assert_eq!(key.first().map(|k| k.id), Some(162734));
    assert_eq!(key.last().map(|k| k.id), Some(162984));
    let frames: Vec<FrameOfData> = udp_payloads()
        .iter()
        .filter_map(|p| match decode(p, Version::V3_0).ok()? {
            Message::FrameOfData(f) => Some(*f),
            _ => None,
        })
        .collect();
    let mut checked = 0;
    let mut invalid = 0;
    for k in &key {
        let f = frames
            .iter()
            .find(|f| f.frame_number == k.id)
            .unwrap_or_else(|| panic!("frame {} not in the capture", k.id));
        assert!(
            (f.timestamp_s - k.timestamp).abs() <= 0.005 + 1e-9,
            "frame {}",
            k.id
        );
        assert_eq!(f.unlabeled_markers.len(), k.other_markers, "frame {}", k.id);
        assert_eq!(f.labeled_markers.len(), k.labeled, "frame {}", k.id);
        let (id, valid, v) = k.body.expect("one rigid body per frame");
        let b = f.rigid_body(id).unwrap();
        assert_eq!(b.tracking_valid(), valid, "frame {}", k.id);
        invalid += usize::from(!valid);
        let got = [
            b.position[0],
            b.position[1],
            b.position[2],
            b.rotation[0],
            b.rotation[1],
            b.rotation[2],
            b.rotation[3],
        ];
        for (j, (g, w)) in got.iter().zip(v).enumerate() {
            // Printed to two decimals (a printed "-0.00" may be a tiny positive value).
            assert!(
                (f64::from(*g) - w).abs() <= 0.005 + 1e-6,
                "frame {} value {j}: decoded {g}, SampleClient {w}",
                k.id
            );
        }
        checked += 1;
    }
    assert_eq!(checked, 251);
    assert_eq!(invalid, 0, "the answer key has no untracked frame");
}

#[test]
fn frame_buffer_is_reused() {
    let packets = udp_payloads();
    let mut f = FrameOfData::default();
    for p in packets.iter().filter(|p| natnet::message_id(p) == Some(7)) {
        natnet::decode_frame_into(p, Version::V3_0, &mut f).unwrap();
        let again = frame(decode(p, Version::V3_0).unwrap());
        assert_eq!(f, again);
    }
}
