//! NatNet decode time per packet, beside a same-run baseline: copying the packet's bytes.
//!
//! `cargo bench -p puj-io --bench natnet`. Packets: frame 162734 of the real NatNet 3.0 capture
//! (336 bytes, one rigid body, 6 labeled markers) and a NatNet 4.1 frame of our encoder with
//! 9 rigid bodies (an arm's n + 1 = 9 segment frames) and 36 labeled markers.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use puj_drivers::natnet::{self, FrameOfData, LabeledMarker, Message, RigidBody, Version};

fn real_frame() -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/natnet-3.0/mocapframe_packet_v3.bin");
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn arm_frame_4_1() -> Vec<u8> {
    let f = FrameOfData {
        frame_number: 1,
        rigid_bodies: (0..9)
            .map(|i| RigidBody {
                id: i,
                position: [0.0, 0.0, 0.15 * i as f32],
                rotation: [0.0, 0.0, 0.0, 1.0],
                mean_error: 1e-4,
                params: 1,
            })
            .collect(),
        labeled_markers: (0..36)
            .map(|i| LabeledMarker {
                id: i,
                size: 0.014,
                ..Default::default()
            })
            .collect(),
        ..Default::default()
    };
    natnet::encode(&Message::FrameOfData(Box::new(f)), Version::V4_1).unwrap()
}

fn bench(c: &mut Criterion) {
    for (name, packet, v) in [
        ("v3.0 capture frame 336 B", real_frame(), Version::V3_0),
        ("v4.1 arm frame 9 bodies", arm_frame_4_1(), Version::V4_1),
    ] {
        let mut g = c.benchmark_group(format!("natnet/{name}"));
        let mut copy = vec![0u8; packet.len()];
        g.bench_function("baseline: copy the packet", |b| {
            b.iter(|| {
                copy.copy_from_slice(black_box(&packet));
                black_box(&copy);
            })
        });
        let mut frame = FrameOfData::default();
        g.bench_function("decode_frame_into (reused buffer)", |b| {
            b.iter(|| natnet::decode_frame_into(black_box(&packet), v, &mut frame).unwrap())
        });
        g.bench_function("decode (allocating)", |b| {
            b.iter(|| natnet::decode(black_box(&packet), v).unwrap())
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
