//! The NatNet decoder on bad input (≥ 10⁶ seeded mutations of real and 4.1 packets: no panic,
//! every error inside the packet), on 4.1/4.2 packets built by hand from the published layout,
//! and the encoder/decoder round trip as a property.
#![cfg(feature = "natnet")]

use std::path::PathBuf;

use proptest::prelude::*;
use puj_drivers::natnet::{self, DataDescription, DecodeError, FrameOfData, Message, Version};

fn data(name: &str) -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/natnet-3.0")
        .join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Little-endian packet builder for the hand-made packets.
#[derive(Default)]
struct B(Vec<u8>);
impl B {
    fn i32(&mut self, v: i32) -> &mut Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    fn u16(&mut self, v: u16) -> &mut Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    fn u64(&mut self, v: u64) -> &mut Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    fn f32s(&mut self, v: &[f32]) -> &mut Self {
        v.iter().for_each(|x| self.0.extend(x.to_le_bytes()));
        self
    }
    fn f64(&mut self, v: f64) -> &mut Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    fn cstr(&mut self, s: &str) -> &mut Self {
        self.0.extend(s.as_bytes());
        self.0.push(0);
        self
    }
    fn raw(&mut self, b: &[u8]) -> &mut Self {
        self.0.extend(b);
        self
    }
    /// A 4.1 section: count, byte size, items.
    fn section(&mut self, count: i32, items: &[u8]) -> &mut Self {
        self.i32(count).i32(items.len() as i32).raw(items)
    }
    fn packet(&self, id: u16) -> Vec<u8> {
        let mut p = id.to_le_bytes().to_vec();
        p.extend((self.0.len() as u16).to_le_bytes());
        p.extend(&self.0);
        p
    }
}

/// A NatNet 4.1 frame by hand: one rigid body (untracked), one asset, every section sized,
/// the labeled-marker section declaring 6 bytes more than its one marker (a newer server's
/// extension, to be skipped), precision stamps.
fn frame_4_1_by_hand() -> Vec<u8> {
    let mut rb = B::default();
    rb.i32(21)
        .f32s(&[1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0, 5e-4])
        .u16(0);
    let mut asset = B::default();
    asset.i32(60).i32(1).raw(&rb.0).i32(1);
    asset
        .i32(61)
        .f32s(&[4.0, 5.0, 6.0, 0.02])
        .u16(1)
        .f32s(&[1e-3]);
    let mut marker = B::default();
    marker
        .i32(0x0001_0002)
        .f32s(&[7.0, 8.0, 9.0, 0.015])
        .u16(4)
        .f32s(&[2e-4]);
    marker.raw(&[0xAA; 6]);
    let mut b = B::default();
    b.i32(500);
    b.section(0, &[]); // marker sets
    b.section(0, &[]); // unlabeled markers
    b.section(1, &rb.0);
    b.section(0, &[]); // skeletons
    b.section(1, &asset.0);
    b.section(1, &marker.0);
    b.section(0, &[]); // force plates
    b.section(0, &[]); // devices
    b.u32(11).u32(12).f64(3.25).u64(100).u64(200).u64(300);
    b.u32(1_700_000_001).u32(0x4000_0000);
    b.u16(2).i32(0);
    b.packet(7)
}

#[test]
fn hand_built_4_1_frame() {
    let p = frame_4_1_by_hand();
    let Message::FrameOfData(f) = natnet::decode(&p, Version::V4_1).unwrap() else {
        panic!()
    };
    assert_eq!(f.frame_number, 500);
    assert_eq!(f.rigid_bodies.len(), 1);
    assert!(!f.rigid_bodies[0].tracking_valid());
    assert_eq!(f.rigid_bodies[0].position, [1.0, 2.0, 3.0]);
    assert_eq!(f.assets[0].id, 60);
    assert_eq!(f.assets[0].rigid_bodies[0].id, 21);
    assert_eq!(f.assets[0].markers[0].position, [4.0, 5.0, 6.0]);
    assert_eq!(
        f.labeled_markers.len(),
        1,
        "the 6 extension bytes are skipped"
    );
    assert_eq!(f.labeled_markers[0].residual, 2e-4);
    assert_eq!(
        (f.timecode, f.timecode_subframe, f.timestamp_s),
        (11, 12, 3.25)
    );
    assert_eq!(
        (f.camera_mid_exposure, f.camera_data_received, f.transmit),
        (100, 200, 300)
    );
    assert_eq!(
        (f.precision_s, f.precision_fraction),
        (1_700_000_001, 1 << 30)
    );
    assert!(f.models_changed());
    // The same bytes are not a 4.0 frame (no sizes, no assets, no precision stamps).
    assert!(natnet::decode(&p, Version::V4_0).is_err());
}

#[test]
fn section_size_lies_are_errors_naming_the_offset() {
    let mut p = frame_4_1_by_hand();
    // The rigid-body section's size (after frame number and two empty sections) claims more
    // bytes than the packet has.
    let at = 4 + 4 + 8 + 8 + 4;
    p[at..at + 4].copy_from_slice(&10_000i32.to_le_bytes());
    let e = natnet::decode(&p, Version::V4_1).unwrap_err();
    assert!(
        matches!(e, DecodeError::BadSize { offset, expected: "rigid body", size: 10_000, .. } if offset == at),
        "{e}"
    );
    // Too small: the rigid body does not fit the declared 10 bytes.
    p[at..at + 4].copy_from_slice(&10i32.to_le_bytes());
    let e = natnet::decode(&p, Version::V4_1).unwrap_err();
    assert!(
        matches!(
            e,
            DecodeError::BadCount {
                expected: "rigid body",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains(&format!("byte {}", at - 4)), "{e}");
}

/// NatNet 4.2 model definitions by hand: a rigid body with its rotation offset (after the
/// position offset), marker offsets, active labels and names; 4.1 sizes on every entry; a
/// type-9 entry from the future that the size skips.
#[test]
fn hand_built_4_2_model_definitions() {
    let mut rb = B::default();
    rb.cstr("tip").i32(5).i32(-1).f32s(&[0.0, 0.0, 0.02]);
    rb.f32s(&[0.0, 0.0, 0.70710677, 0.70710677]); // rotation offset
    rb.i32(2)
        .f32s(&[0.01, 0.0, 0.0, 0.0, 0.01, 0.0])
        .i32(0)
        .i32(3);
    rb.cstr("tip_1").cstr("tip_2");
    let mut ms = B::default();
    ms.cstr("tip").i32(2).cstr("tip_1").cstr("tip_2");
    let mut b = B::default();
    b.i32(3);
    b.i32(1).i32(rb.0.len() as i32).raw(&rb.0);
    b.i32(9).i32(5).raw(&[1, 2, 3, 4, 5]);
    b.i32(0).i32(ms.0.len() as i32).raw(&ms.0);
    let p = b.packet(5);
    let Message::ModelDefs(m) = natnet::decode(&p, Version::V4_2).unwrap() else {
        panic!()
    };
    let DataDescription::RigidBody(r) = &m.descriptions[0] else {
        panic!()
    };
    assert_eq!((r.name.as_str(), r.id, r.parent_id), ("tip", 5, -1));
    assert_eq!(r.offset, [0.0, 0.0, 0.02]);
    assert_eq!(r.rotation_offset, [0.0, 0.0, 0.70710677, 0.70710677]);
    assert_eq!(r.markers.len(), 2);
    assert_eq!(r.markers[1].offset, [0.0, 0.01, 0.0]);
    assert_eq!(
        (r.markers[1].active_label, r.markers[1].name.as_str()),
        (3, "tip_2")
    );
    assert_eq!(
        m.descriptions[1],
        DataDescription::Other {
            kind: 9,
            bytes: vec![1, 2, 3, 4, 5]
        }
    );
    assert!(
        matches!(&m.descriptions[2], DataDescription::MarkerSet { name, markers } if name == "tip" && markers.len() == 2)
    );
    // Read as 4.1 (no rotation offset), the rotation's first float is taken for the marker
    // count: the version from the handshake matters.
    let Message::ModelDefs(m41) = natnet::decode(&p, Version::V4_1).unwrap() else {
        panic!()
    };
    assert_ne!(m41, m);
    // Our encoder writes the same bytes.
    assert_eq!(
        natnet::encode(&Message::ModelDefs(m), Version::V4_2).unwrap(),
        p
    );
}

struct XorShift(u64);
impl XorShift {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Mutates `p` in place: bit flips, truncation, extension, a lying count or size, a lying
/// header byte count.
fn mutate(rng: &mut XorShift, p: &mut Vec<u8>) {
    for _ in 0..1 + rng.below(3) {
        match rng.below(6) {
            0 => {
                let i = rng.below(p.len());
                if let Some(b) = p.get_mut(i) {
                    *b ^= 1 << rng.below(8);
                }
            }
            1 => p.truncate(rng.below(p.len() + 1)),
            2 => {
                let n = 1 + rng.below(64);
                p.extend((0..n).map(|_| rng.next() as u8));
            }
            3 | 4 => {
                // An i32 field (count or size) set to a lie.
                if p.len() >= 8 {
                    let i = 4 + rng.below((p.len() - 7) / 4) * 4;
                    let v: i32 = match rng.below(5) {
                        0 => -1,
                        1 => i32::MAX,
                        2 => rng.below(16) as i32,
                        3 => i32::MIN,
                        _ => rng.next() as i32,
                    };
                    p[i..i + 4].copy_from_slice(&v.to_le_bytes());
                }
            }
            _ => {
                // The header's byte count fixed up to the new length, so the body is parsed.
                if p.len() >= 4 {
                    let n = (p.len() - 4).min(65535) as u16;
                    p[2..4].copy_from_slice(&n.to_le_bytes());
                }
            }
        }
    }
    if rng.below(2) == 0 && p.len() >= 4 {
        let n = (p.len() - 4).min(65535) as u16;
        p[2..4].copy_from_slice(&n.to_le_bytes());
    }
}

#[test]
fn a_million_seeded_mutations_never_panic() {
    let mut seeds: Vec<(Vec<u8>, Version)> = [
        "mocapframe_packet_v3.bin",
        "mocapframe_packet_occluded_v3.bin",
        "modeldef_packet_v3.bin",
        "serverinfo_packet_v3.bin",
        "connect_packet_v3.bin",
        "echoresponse_packet_v3.bin",
    ]
    .iter()
    .map(|f| (data(f), Version::V3_0))
    .collect();
    seeds.push((frame_4_1_by_hand(), Version::V4_1));
    // A 4.1 frame with every section from our encoder.
    let f = FrameOfData {
        frame_number: 3,
        marker_sets: vec![natnet::MarkerSet {
            name: "a".into(),
            markers: vec![[1.0; 3]; 2],
        }],
        skeletons: vec![natnet::Skeleton {
            id: 1,
            rigid_bodies: vec![natnet::RigidBody::default(); 2],
        }],
        force_plates: vec![natnet::Analog {
            id: 1,
            channels: vec![vec![1.0; 3]; 2],
        }],
        ..Default::default()
    };
    seeds.push((
        natnet::encode(&Message::FrameOfData(Box::new(f)), Version::V4_1).unwrap(),
        Version::V4_1,
    ));
    let n: usize = if cfg!(debug_assertions) {
        100_000
    } else {
        1_000_000
    };
    let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
    let mut frame = FrameOfData::default();
    let mut packet = Vec::new();
    let (mut ok, mut err) = (0usize, 0usize);
    let versions = [Version::V3_0, Version::V4_0, Version::V4_1, Version::V4_2];
    for i in 0..n {
        let (seed, v) = &seeds[i % seeds.len()];
        packet.clear();
        packet.extend_from_slice(seed);
        mutate(&mut rng, &mut packet);
        // Mostly the packet's own version, sometimes the wrong one.
        let v = if rng.below(8) == 0 {
            versions[rng.below(4)]
        } else {
            *v
        };
        let r = if natnet::message_id(&packet) == Some(7) && i % 2 == 0 {
            natnet::decode_frame_into(&packet, v, &mut frame).map(|_| ())
        } else {
            natnet::decode(&packet, v).map(|_| ())
        };
        match r {
            Ok(()) => ok += 1,
            Err(e) => {
                assert!(
                    e.offset() <= packet.len(),
                    "{e} for a {}-byte packet",
                    packet.len()
                );
                err += 1;
            }
        }
    }
    assert_eq!(ok + err, n);
    assert!(err > n / 2 && ok > 0, "ok {ok}, errors {err}");
}

// ---- decode(encode(x)) == x ----

fn f32s<const N: usize>() -> impl Strategy<Value = [f32; N]> {
    prop::array::uniform::<_, N>(-1e4f32..1e4)
}

fn rigid_body() -> impl Strategy<Value = natnet::RigidBody> {
    (
        any::<i32>(),
        f32s::<3>(),
        f32s::<4>(),
        0f32..1.0,
        any::<u16>(),
    )
        .prop_map(
            |(id, position, rotation, mean_error, params)| natnet::RigidBody {
                id,
                position,
                rotation,
                mean_error,
                params,
            },
        )
}

fn marker() -> impl Strategy<Value = natnet::LabeledMarker> {
    (
        any::<i32>(),
        f32s::<3>(),
        0f32..1.0,
        any::<u16>(),
        0f32..1.0,
    )
        .prop_map(
            |(id, position, size, params, residual)| natnet::LabeledMarker {
                id,
                position,
                size,
                params,
                residual,
            },
        )
}

fn analog() -> impl Strategy<Value = natnet::Analog> {
    (
        any::<i32>(),
        prop::collection::vec(prop::collection::vec(-1e3f32..1e3, 0..4), 0..3),
    )
        .prop_map(|(id, channels)| natnet::Analog { id, channels })
}

fn frame(v: Version) -> impl Strategy<Value = FrameOfData> {
    let v41 = v.has_sizes();
    (
        (
            any::<i32>(),
            prop::collection::vec(
                (
                    "[a-zA-Z0-9_]{0,8}",
                    prop::collection::vec(f32s::<3>(), 0..4),
                )
                    .prop_map(|(name, markers)| natnet::MarkerSet { name, markers }),
                0..3,
            ),
            prop::collection::vec(f32s::<3>(), 0..3),
            prop::collection::vec(rigid_body(), 0..4),
            prop::collection::vec(
                (any::<i32>(), prop::collection::vec(rigid_body(), 0..3))
                    .prop_map(|(id, rigid_bodies)| natnet::Skeleton { id, rigid_bodies }),
                0..2,
            ),
            prop::collection::vec(
                (
                    any::<i32>(),
                    prop::collection::vec(rigid_body(), 0..2),
                    prop::collection::vec(marker(), 0..3),
                )
                    .prop_map(|(id, rigid_bodies, markers)| natnet::Asset {
                        id,
                        rigid_bodies,
                        markers,
                    }),
                if v41 { 0..3 } else { 0..1 },
            ),
        ),
        (
            prop::collection::vec(marker(), 0..4),
            prop::collection::vec(analog(), 0..2),
            prop::collection::vec(analog(), 0..2),
            any::<(u32, u32, u64, u64, u64, u32, u32, u16)>(),
            -1e6f64..1e6,
        ),
    )
        .prop_map(
            move |((n, ms, um, rb, sk, assets), (lm, fp, dev, s, ts))| FrameOfData {
                frame_number: n,
                marker_sets: ms,
                unlabeled_markers: um,
                rigid_bodies: rb,
                skeletons: sk,
                assets,
                labeled_markers: lm,
                force_plates: fp,
                devices: dev,
                timecode: s.0,
                timecode_subframe: s.1,
                timestamp_s: ts,
                camera_mid_exposure: s.2,
                camera_data_received: s.3,
                transmit: s.4,
                precision_s: if v41 { s.5 } else { 0 },
                precision_fraction: if v41 { s.6 } else { 0 },
                params: s.7,
            },
        )
}

fn rb_description(v: Version) -> impl Strategy<Value = natnet::RigidBodyDescription> {
    (
        "[a-z]{1,8}",
        any::<i32>(),
        any::<i32>(),
        f32s::<3>(),
        f32s::<4>(),
        prop::collection::vec((f32s::<3>(), any::<i32>(), "[a-z0-9]{0,6}"), 0..4),
    )
        .prop_map(move |(name, id, parent_id, offset, rot, markers)| {
            natnet::RigidBodyDescription {
                name,
                id,
                parent_id,
                offset,
                rotation_offset: if v.has_rotation_offset() {
                    rot
                } else {
                    [0.0, 0.0, 0.0, 1.0]
                },
                markers: markers
                    .into_iter()
                    .map(|(offset, active_label, name)| natnet::RigidBodyMarker {
                        offset,
                        active_label,
                        name: if v.has_marker_names() {
                            name
                        } else {
                            String::new()
                        },
                    })
                    .collect(),
            }
        })
}

fn description(v: Version) -> impl Strategy<Value = DataDescription> {
    let other = if v.has_sizes() {
        (6i32..100, prop::collection::vec(any::<u8>(), 0..12))
            .prop_map(|(kind, bytes)| DataDescription::Other { kind, bytes })
            .boxed()
    } else {
        rb_description(v)
            .prop_map(DataDescription::RigidBody)
            .boxed()
    };
    prop_oneof![
        ("[a-z]{0,6}", prop::collection::vec("[a-z]{0,6}", 0..3))
            .prop_map(|(name, markers)| DataDescription::MarkerSet { name, markers }),
        rb_description(v).prop_map(DataDescription::RigidBody),
        (
            "[a-z]{0,6}",
            any::<i32>(),
            prop::collection::vec(rb_description(v), 0..3)
        )
            .prop_map(|(name, id, rigid_bodies)| DataDescription::Skeleton {
                name,
                id,
                rigid_bodies
            }),
        (
            any::<i32>(),
            "[A-Z0-9]{0,6}",
            f32s::<3>(),
            any::<(i32, i32)>(),
            prop::collection::vec("[a-z]{1,4}", 0..3)
        )
            .prop_map(
                |(id, serial, o, (t, c), channel_names)| DataDescription::ForcePlate(
                    natnet::ForcePlateDescription {
                        id,
                        serial,
                        width: o[0],
                        length: o[1],
                        origin: o,
                        calibration: (0..144).map(|i| i as f32 * o[2]).collect(),
                        corners: [o, [o[1]; 3], [o[2]; 3], [0.0; 3]],
                        plate_type: t,
                        channel_data_type: c,
                        channel_names,
                    }
                )
            ),
        (
            any::<i32>(),
            "[a-z]{0,6}",
            "[A-Z0-9]{0,6}",
            any::<(i32, i32)>(),
            prop::collection::vec("[a-z]{1,4}", 0..3)
        )
            .prop_map(
                |(id, name, serial, (t, c), channel_names)| DataDescription::Device(
                    natnet::DeviceDescription {
                        id,
                        name,
                        serial,
                        device_type: t,
                        channel_data_type: c,
                        channel_names,
                    }
                )
            ),
        ("[a-z]{0,6}", f32s::<3>(), f32s::<4>()).prop_map(|(name, position, orientation)| {
            DataDescription::Camera(natnet::CameraDescription {
                name,
                position,
                orientation,
            })
        }),
        other,
    ]
}

fn version() -> impl Strategy<Value = Version> {
    prop_oneof![
        Just(Version::V3_0),
        Just(Version::V3_1),
        Just(Version::V4_0),
        Just(Version::V4_1),
        Just(Version::V4_2)
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, rng_seed: proptest::test_runner::RngSeed::Fixed(9), ..ProptestConfig::default() })]

    #[test]
    fn frames_round_trip((v, f) in version().prop_flat_map(|v| (Just(v), frame(v)))) {
        let m = Message::FrameOfData(Box::new(f));
        let bytes = natnet::encode(&m, v).unwrap();
        prop_assert_eq!(natnet::decode(&bytes, v).unwrap(), m);
    }

    #[test]
    fn model_definitions_round_trip(
        (v, d) in version().prop_flat_map(|v| (Just(v), prop::collection::vec(description(v), 0..5)))
    ) {
        let m = Message::ModelDefs(natnet::ModelDefs { descriptions: d });
        let bytes = natnet::encode(&m, v).unwrap();
        prop_assert_eq!(natnet::decode(&bytes, v).unwrap(), m);
    }

    #[test]
    fn server_info_round_trips(
        name in "[ -~]{0,255}", app in any::<[u8; 4]>(), nn in any::<[u8; 4]>(),
        conn in prop::option::of(any::<(u64, u16, bool, [u8; 4])>())
    ) {
        let m = Message::ServerInfo(natnet::ServerInfo {
            sender: natnet::SenderInfo { name: name.trim_end_matches('\0').into(), app_version: app, natnet_version: Version::from_bytes(nn) },
            connection: conn.map(|(f, p, mc, g)| natnet::ConnectionInfo { clock_frequency_hz: f, data_port: p, multicast: mc, multicast_group: g }),
        });
        let bytes = natnet::encode(&m, Version::V3_0).unwrap();
        prop_assert_eq!(natnet::decode(&bytes, Version::V3_0).unwrap(), m);
    }
}
