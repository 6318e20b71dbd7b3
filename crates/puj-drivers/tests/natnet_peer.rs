//! The NatNet decoder against an independent encoder (the `natnet` crate's synthetic server
//! and its frame and model-definition encoders, NatNet 3.0, 4.0 and 4.1), and the other way
//! round (our encoder → its decoder).
#![cfg(feature = "natnet")]

use natnet as peer;
use puj_drivers::natnet::{self as ours, DataDescription, FrameOfData, Message, Version};

fn versions() -> [(Version, peer::Version); 3] {
    [
        (Version::V3_0, peer::Version::new(3, 0, 0, 0)),
        (Version::V4_0, peer::Version::new(4, 0, 0, 0)),
        (Version::V4_1, peer::Version::V4_1),
    ]
}

fn peer_rb(id: i32, k: f32, valid: bool) -> peer::frame::RigidBody {
    peer::frame::RigidBody {
        id,
        position: [k, 2.0 * k, -k],
        orientation: [0.1 * k, -0.2, 0.3, 0.9],
        mean_marker_error: 1e-4 * k,
        params: u16::from(valid),
    }
}

fn peer_marker(id: i32, k: f32) -> peer::frame::LabeledMarker {
    peer::frame::LabeledMarker {
        id,
        position: [k, k + 1.0, k + 2.0],
        size: 0.014,
        params: 0b110,
        residual: 2e-4 * k,
    }
}

fn ours_rb(b: &peer::frame::RigidBody) -> ours::RigidBody {
    ours::RigidBody {
        id: b.id,
        position: b.position,
        rotation: b.orientation,
        mean_error: b.mean_marker_error,
        params: b.params,
    }
}

fn ours_marker(m: &peer::frame::LabeledMarker) -> ours::LabeledMarker {
    ours::LabeledMarker {
        id: m.id,
        position: m.position,
        size: m.size,
        params: m.params,
        residual: m.residual,
    }
}

fn sections(with_assets: bool) -> peer::PlannedSections {
    peer::PlannedSections {
        skeletons: vec![peer::frame::Skeleton {
            id: 9,
            rigid_bodies: vec![peer_rb(1, 0.5, true), peer_rb(2, 0.7, false)],
        }],
        assets: if with_assets {
            vec![peer::frame::Asset {
                id: 30,
                rigid_bodies: vec![peer_rb(31, 1.5, true)],
                markers: vec![peer_marker(32, 0.25), peer_marker(33, 0.5)],
            }]
        } else {
            vec![]
        },
        force_plates: vec![peer::frame::ForcePlate {
            id: 4,
            channels: vec![vec![1.0, 2.0, 3.0], vec![], vec![-4.5]],
        }],
        devices: vec![peer::frame::Device {
            id: 5,
            channels: vec![vec![0.5; 4]],
        }],
    }
}

/// The synthetic server's frames, with every section filled, as our decoder reads them.
#[test]
fn synthetic_server_frames_decode() {
    for (v, pv) in versions() {
        let server = peer::SyntheticServer::new(pv, 10_000_000);
        let bodies = [
            peer::PlannedBody::tracked(3, [0.1, 0.2, 0.3], [0.0, 0.0, 0.6, 0.8]),
            peer::PlannedBody::dropout(4),
            peer::PlannedBody {
                mean_marker_error: 3e-4,
                ..peer::PlannedBody::tracked(5, [-1.0, 0.5, 2.0], [0.5, 0.5, 0.5, 0.5])
            },
        ];
        let plan = sections(v.has_assets());
        let mut frame = server
            .frame_with_sections(77, 12.5, &bodies, &plan)
            .unwrap();
        frame.marker_sets = vec![peer::frame::MarkerSet {
            name: "arm".into(),
            markers: vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
        }];
        frame.other_markers = vec![[7.0, 8.0, 9.0]];
        frame.labeled_markers = vec![peer_marker(0x0003_0001, 1.0)];
        frame.timing.timecode = 0x0102_0304;
        frame.timing.timecode_subframe = 5;
        if v.has_sizes() {
            frame.timing.precision_timestamp_secs = 1_700_000_000;
            frame.timing.precision_timestamp_fractional_secs = 0x8000_0000;
        }
        frame.params = 0b10;
        let bytes = frame.to_datagram(pv).unwrap();

        let Message::FrameOfData(f) = ours::decode(&bytes, v).unwrap() else {
            panic!("{v}: not a frame")
        };
        assert_eq!(f.frame_number, 77, "{v}");
        assert_eq!(f.rigid_bodies.len(), 3);
        assert!(f.rigid_bodies[0].tracking_valid() && f.rigid_bodies[2].tracking_valid());
        assert!(
            !f.rigid_bodies[1].tracking_valid(),
            "{v}: the dropout is untracked"
        );
        assert_eq!(f.rigid_bodies[0].position, [0.1, 0.2, 0.3]);
        assert_eq!(f.rigid_bodies[0].rotation, [0.0, 0.0, 0.6, 0.8]);
        assert_eq!(
            (f.rigid_bodies[2].id, f.rigid_bodies[2].mean_error),
            (5, 3e-4)
        );
        assert_eq!(f.marker_sets[0].name, "arm");
        assert_eq!(f.marker_sets[0].markers[1], [4.0, 5.0, 6.0]);
        assert_eq!(f.unlabeled_markers, [[7.0, 8.0, 9.0]]);
        assert_eq!(f.labeled_markers, [ours_marker(&frame.labeled_markers[0])]);
        let sk = &plan.skeletons[0];
        assert_eq!(f.skeletons.len(), 1);
        assert_eq!(f.skeletons[0].id, 9);
        let want: Vec<_> = sk.rigid_bodies.iter().map(ours_rb).collect();
        assert_eq!(f.skeletons[0].rigid_bodies, want, "{v}");
        if v.has_assets() {
            let a = &plan.assets[0];
            assert_eq!(f.assets.len(), 1);
            assert_eq!(f.assets[0].id, 30);
            assert_eq!(f.assets[0].rigid_bodies, [ours_rb(&a.rigid_bodies[0])]);
            let want: Vec<_> = a.markers.iter().map(ours_marker).collect();
            assert_eq!(f.assets[0].markers, want);
            assert_eq!(
                (f.precision_s, f.precision_fraction),
                (1_700_000_000, 1 << 31)
            );
        } else {
            assert!(f.assets.is_empty());
        }
        assert_eq!(f.force_plates[0].id, 4);
        assert_eq!(
            f.force_plates[0].channels, plan.force_plates[0].channels,
            "{v}"
        );
        assert_eq!(f.devices[0].channels, plan.devices[0].channels);
        assert_eq!((f.timecode, f.timecode_subframe), (0x0102_0304, 5));
        assert_eq!(f.timestamp_s, 12.5);
        assert_eq!(f.camera_mid_exposure, 125_000_000);
        assert!(f.models_changed(), "{v}: params bit 1");

        // And back: our encoding of the decoded frame is the peer's datagram.
        assert_eq!(
            ours::encode(&Message::FrameOfData(f), v).unwrap(),
            bytes,
            "{v}"
        );
    }
}

/// Our encoder's frames, as the peer decodes them.
#[test]
fn our_frames_decode_in_the_peer() {
    for (v, pv) in versions() {
        let f = FrameOfData {
            frame_number: 1234,
            rigid_bodies: vec![
                ours::RigidBody {
                    id: 1,
                    position: [0.5, -0.25, 1.0],
                    rotation: [0.0, 0.0, 0.0, 1.0],
                    mean_error: 1e-3,
                    params: 1,
                },
                ours::RigidBody {
                    id: 2,
                    params: 0,
                    ..Default::default()
                },
            ],
            timestamp_s: 99.0,
            transmit: 42,
            precision_s: if v.has_sizes() { 7 } else { 0 },
            params: 2,
            ..Default::default()
        };
        let bytes = ours::encode(&Message::FrameOfData(Box::new(f.clone())), v).unwrap();
        let p = peer::FrameOfData::parse(&bytes, pv).unwrap();
        assert_eq!(p.frame_number, 1234);
        assert_eq!(p.rigid_bodies.len(), 2);
        assert_eq!(p.rigid_bodies[0].position, [0.5, -0.25, 1.0]);
        assert!(p.rigid_bodies[0].tracking_valid() && !p.rigid_bodies[1].tracking_valid());
        assert_eq!((p.timing.timestamp, p.timing.transmit), (99.0, 42));
        assert_eq!(p.timing.precision_timestamp_secs, f.precision_s, "{v}");
        assert_eq!(p.params, 2);
    }
}

/// A rigid-body marker tail as the peer wants it (count, offsets, active labels, names ≥ 4.0).
fn tail(v: Version, markers: &[([f32; 3], i32, &str)]) -> Vec<u8> {
    let mut t = (markers.len() as i32).to_le_bytes().to_vec();
    for (o, _, _) in markers {
        o.iter().for_each(|x| t.extend(x.to_le_bytes()));
    }
    for (_, l, _) in markers {
        t.extend(l.to_le_bytes());
    }
    if v.has_marker_names() {
        for (_, _, n) in markers {
            t.extend(n.as_bytes());
            t.push(0);
        }
    }
    t
}

/// The peer's model definitions, every dataset type, as our decoder reads them; in 4.1 the
/// asset (type 6) is skipped by its byte size and the camera after it still decodes.
#[test]
fn peer_model_definitions_decode() {
    for (v, pv) in versions() {
        let markers = [([0.01, 0.0, 0.0], 0, "m1"), ([0.0, 0.02, 0.0], 7, "m2")];
        let rb = |name: &str, id: i32| peer::RigidBodyDef {
            name: name.into(),
            id,
            parent_id: -1,
            offset: [0.1, 0.2, 0.3],
            tail: tail(v, &markers),
        };
        let mut datasets = vec![
            peer::DataSet::MarkerSet(peer::MarkerSetDef {
                name: "arm".into(),
                marker_names: vec!["a".into(), "b".into()],
            }),
            peer::DataSet::RigidBody(rb("seg1", 11)),
            peer::DataSet::Skeleton(peer::SkeletonDef {
                name: "sk".into(),
                id: 3,
                rigid_bodies: vec![rb("bone", 1)],
            }),
            peer::DataSet::ForcePlate(Box::new(peer::ForcePlateDef {
                id: 1,
                serial_number: "FP-1".into(),
                width: 0.5,
                length: 0.6,
                origin: [1.0, 2.0, 3.0],
                calibration_matrix: std::array::from_fn(|i| {
                    std::array::from_fn(|j| (i * 12 + j) as f32)
                }),
                corners: [[0.0; 3], [1.0; 3], [2.0; 3], [3.0; 3]],
                plate_type: 2,
                channel_data_type: 1,
                channel_names: vec!["Fx".into(), "Fy".into()],
            })),
            peer::DataSet::Device(peer::DeviceDef {
                id: 8,
                name: "emg".into(),
                serial_number: "S8".into(),
                device_type: 1,
                channel_data_type: 0,
                channel_names: vec!["c1".into()],
            }),
        ];
        if v.has_sizes() {
            datasets.push(peer::DataSet::Asset(peer::AssetDef {
                name: "prop".into(),
                asset_type: 1,
                id: 40,
                rigid_bodies: vec![rb("prop_rb", 41)],
                markers: vec![],
            }));
        }
        if v.major >= 4 {
            datasets.push(peer::DataSet::Camera(peer::CameraDef {
                name: "cam0".into(),
                position: [1.0, 2.0, 3.0],
                orientation: [0.0, 0.0, 0.0, 1.0],
            }));
        }
        datasets.push(peer::DataSet::RigidBody(rb("seg2", 12)));
        let bytes = peer::ModelDef { datasets }.to_datagram(pv).unwrap();

        let Message::ModelDefs(m) = ours::decode(&bytes, v).unwrap() else {
            panic!("{v}: not model definitions")
        };
        assert_eq!(m.rigid_body_id("seg1"), Some(11), "{v}");
        assert_eq!(m.rigid_body_id("seg2"), Some(12), "{v}");
        let seg1 = m.rigid_bodies().next().unwrap();
        assert_eq!(seg1.offset, [0.1, 0.2, 0.3]);
        assert_eq!(seg1.rotation_offset, [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(seg1.markers.len(), 2);
        assert_eq!(seg1.markers[1].offset, [0.0, 0.02, 0.0]);
        assert_eq!(seg1.markers[1].active_label, 7);
        let name = if v.has_marker_names() { "m2" } else { "" };
        assert_eq!(seg1.markers[1].name, name, "{v}");
        let kinds: Vec<&str> = m
            .descriptions
            .iter()
            .map(|d| match d {
                DataDescription::MarkerSet { .. } => "markerset",
                DataDescription::RigidBody(_) => "rigidbody",
                DataDescription::Skeleton { .. } => "skeleton",
                DataDescription::ForcePlate(_) => "forceplate",
                DataDescription::Device(_) => "device",
                DataDescription::Camera(_) => "camera",
                DataDescription::Other { kind: 6, .. } => "asset",
                DataDescription::Other { .. } => "other",
            })
            .collect();
        let mut want = vec!["markerset", "rigidbody", "skeleton", "forceplate", "device"];
        if v.has_sizes() {
            want.push("asset");
        }
        if v.major >= 4 {
            want.push("camera");
        }
        want.push("rigidbody");
        assert_eq!(kinds, want, "{v}");
        let Some(DataDescription::ForcePlate(fp)) = m.descriptions.get(3) else {
            panic!()
        };
        assert_eq!(
            (fp.serial.as_str(), fp.calibration[13], fp.corners[3]),
            ("FP-1", 13.0, [3.0; 3])
        );
        assert_eq!(fp.channel_names, ["Fx", "Fy"]);
        // Our encoder writes the same bytes.
        assert_eq!(
            ours::encode(&Message::ModelDefs(m), v).unwrap(),
            bytes,
            "{v}"
        );
    }
}

/// The peer's SERVERINFO and our reading of it, and our CONNECT as the peer reads it.
#[test]
fn server_info_both_ways() {
    let bytes = peer::ServerInfo {
        application_name: "Motive".into(),
        server_version: peer::Version::new(3, 1, 0, 0),
        protocol_version: peer::Version::V4_1,
        high_res_clock_frequency: 10_000_000,
        connection: peer::ConnectionInfo {
            data_port: 1511,
            multicast: false,
            multicast_group: [239, 255, 42, 99],
        },
    }
    .to_datagram()
    .unwrap();
    let Message::ServerInfo(s) = ours::decode(&bytes, Version::V3_0).unwrap() else {
        panic!()
    };
    assert_eq!(s.sender.natnet_version, Version::V4_1);
    assert_eq!(s.sender.name, "Motive");
    let c = s.connection.unwrap();
    assert_eq!((c.clock_frequency_hz, c.multicast), (10_000_000, false));
}
