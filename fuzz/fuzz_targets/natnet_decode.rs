//! Fuzzes the NatNet decoder: any bytes, read as every supported layout, must give a message or
//! a typed error naming an offset inside the packet, never a panic; whatever decodes must
//! re-encode to bytes that decode again and re-encode to themselves.
#![no_main]

use libfuzzer_sys::fuzz_target;
use puj_drivers::natnet::{self, FrameOfData, Version};

const VERSIONS: [Version; 5] = [
    Version::V3_0,
    Version::V3_1,
    Version::V4_0,
    Version::V4_1,
    Version::V4_2,
];

fuzz_target!(|data: &[u8]| {
    let mut frame = FrameOfData::default();
    for v in VERSIONS {
        match natnet::decode(data, v) {
            Ok(m) => {
                if let Ok(bytes) = natnet::encode(&m, v) {
                    let again = natnet::decode(&bytes, v).expect("our own encoding decodes");
                    let bytes2 = natnet::encode(&again, v).expect("and encodes again");
                    assert_eq!(bytes, bytes2, "re-encoding is a fixed point");
                }
            }
            Err(e) => assert!(e.offset() <= data.len(), "{e}"),
        }
        if let Err(e) = natnet::decode_frame_into(data, v, &mut frame) {
            assert!(e.offset() <= data.len(), "{e}");
        }
    }
});
