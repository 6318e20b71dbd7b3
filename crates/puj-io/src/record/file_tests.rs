//! The recording as a file: chunks, cut files, flushes, write errors and corrupt chunks.

use std::collections::BTreeMap;
use std::io::Write;
use std::time::Duration;

use super::*;
use std::time::Instant;

use super::tests::*;

/// The MCAP records of a file, parsed by hand from the spec (magic, then `opcode u8, length
/// u64, body`): for each chunk its end offset and the number of tick and event messages in it
/// (checked to be the number of its transform, scene, pressure and log messages).
fn chunks_by_hand(bytes: &[u8]) -> (usize, Vec<(usize, usize, usize)>) {
    let u64_at = |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap());
    let u16_at = |b: &[u8], at: usize| u16::from_le_bytes(b[at..at + 2].try_into().unwrap());
    let u32_at = |b: &[u8], at: usize| u32::from_le_bytes(b[at..at + 4].try_into().unwrap());
    assert_eq!(&bytes[..8], b"\x89MCAP0\r\n");
    let mut pos = 8;
    let mut metadata_end = 0;
    let mut chunks = Vec::new();
    let mut topics: BTreeMap<u16, String> = BTreeMap::new();
    while pos + 9 <= bytes.len() {
        let (op, len) = (bytes[pos], u64_at(bytes, pos + 1) as usize);
        let body = &bytes[pos + 9..pos + 9 + len];
        let end = pos + 9 + len;
        match op {
            0x0C => metadata_end = end,
            0x06 => {
                // Chunk: start, end, uncompressed size, crc u32, compression string, records
                // length u64, records.
                let clen = u32_at(body, 28) as usize;
                assert_eq!(clen, 0, "uncompressed chunks");
                let mut p = 32 + 8;
                let (mut ticks, mut events) = (0, 0);
                // Per standard channel (transforms, scene, pressures, log): its messages.
                let mut standard = [0usize; 4];
                while p < body.len() {
                    let (iop, ilen) = (body[p], u64_at(body, p + 1) as usize);
                    let ib = &body[p + 9..p + 9 + ilen];
                    if iop == 0x04 {
                        let tlen = u32_at(ib, 4) as usize;
                        let topic = std::str::from_utf8(&ib[8..8 + tlen]).unwrap();
                        topics.insert(u16_at(ib, 0), topic.to_owned());
                    }
                    if iop == 0x05 {
                        match topics[&u16_at(ib, 0)].as_str() {
                            TICK_TOPIC => ticks += 1,
                            EVENT_TOPIC => events += 1,
                            t => {
                                let i = super::foxglove::standard_channels()
                                    .iter()
                                    .position(|c| c.topic == t)
                                    .unwrap_or_else(|| panic!("topic {t}"));
                                standard[i] += 1;
                            }
                        }
                    }
                    p += 9 + ilen;
                }
                // The standard messages of a chunk are those of its ticks and events.
                assert_eq!(
                    standard,
                    [ticks, ticks, ticks, events],
                    "chunk ending at {end}"
                );
                chunks.push((end, ticks, events));
            }
            0x0F => break, // data end
            _ => {}
        }
        pos = end;
    }
    (metadata_end, chunks)
}

/// A file cut at every byte offset reads back exactly the ticks and events of the chunks that
/// end before the cut (never a part of a chunk), never panics, and is reported incomplete;
/// before the header and the configuration it is an error naming the problem.
#[test]
fn cut_files_read_back_the_complete_chunks() {
    let n = 1;
    let mut rec = Recorder::new(Vec::new(), n, CONFIG, RecorderOptions::default()).unwrap();
    let mut ticks = Vec::new();
    for i in 0..14u64 {
        let t = synthetic_tick(n, false, 5, i);
        rec.record_tick(&t).unwrap();
        if i % 7 == 3 {
            rec.record_event(&synthetic_event(&t)).unwrap();
        }
        if i % 4 == 3 {
            rec.flush().unwrap();
        }
        ticks.push(t);
    }
    let bytes = rec.finish().unwrap();
    let (metadata_end, chunks) = chunks_by_hand(&bytes);
    assert!(chunks.len() >= 4, "{chunks:?}");
    assert_eq!(chunks.iter().map(|c| c.1).sum::<usize>(), ticks.len());
    // Every offset before the header's end: an error, no panic.
    for off in 0..metadata_end {
        let e = Recording::from_bytes(&bytes[..off]).unwrap_err();
        assert!(matches!(e, Error::Recording { .. }), "{e}");
    }
    // The last part: from the start of the third-last chunk to the end of the file.
    let from = chunks[chunks.len() - 3].0;
    for off in from..=bytes.len() {
        let back = Recording::from_bytes(&bytes[..off]).unwrap();
        let done: Vec<_> = chunks.iter().filter(|c| c.0 <= off).collect();
        let want_ticks: usize = done.iter().map(|c| c.1).sum();
        let want_events: usize = done.iter().map(|c| c.2).sum();
        assert_eq!(back.len(), want_ticks, "cut at {off} of {}", bytes.len());
        assert_eq!(back.events.len(), want_events, "cut at {off}");
        for (i, t) in ticks.iter().take(want_ticks).enumerate() {
            assert_eq!(flatten(&back.tick(i)), flatten(t));
        }
        assert_eq!(back.complete, off == bytes.len(), "cut at {off}");
        assert_eq!(back.config_text, CONFIG);
    }
}

/// A copy of the file taken while the recorder is still open holds every tick recorded at
/// least 100 ms (twice the default flush interval) before the copy began.
#[test]
fn flush_interval_bounds_what_a_kill_loses() {
    let path = temp_path("flush.mcap");
    let mut rec = Recorder::create(&path, 2, CONFIG, RecorderOptions::default()).unwrap();
    let start = Instant::now();
    let mut done_at = Vec::new();
    let mut i = 0;
    while start.elapsed() < Duration::from_millis(350) {
        rec.record_tick(&synthetic_tick(2, false, 1, i)).unwrap();
        done_at.push(Instant::now());
        i += 1;
        std::thread::sleep(Duration::from_micros(500));
    }
    let copy_begin = Instant::now();
    let copy = std::fs::read(&path).unwrap();
    let back = Recording::from_bytes(&copy).unwrap();
    assert!(!back.complete);
    let must = done_at
        .iter()
        .filter(|t| **t + Duration::from_millis(100) <= copy_begin)
        .count();
    assert!(must > 0);
    assert!(
        back.len() >= must,
        "{} ticks in the copy, {must} due",
        back.len()
    );
    assert!(back.len() <= done_at.len());
    for k in 0..back.len() {
        assert_eq!(
            flatten(&back.tick(k)),
            flatten(&synthetic_tick(2, false, 1, k as u64))
        );
    }
    rec.finish().unwrap();
    let back = Recording::open(&path).unwrap();
    assert!(back.complete);
    assert_eq!(back.len(), done_at.len());
    std::fs::remove_file(&path).unwrap();
}

/// Dropping a recorder finishes the file.
#[test]
fn drop_finishes_the_file() {
    let path = temp_path("drop.mcap");
    {
        let mut rec = Recorder::create(&path, 1, CONFIG, RecorderOptions::default()).unwrap();
        for i in 0..5 {
            rec.record_tick(&synthetic_tick(1, false, 2, i)).unwrap();
        }
    }
    let back = Recording::open(&path).unwrap();
    assert!(back.complete && back.len() == 5);
    std::fs::remove_file(&path).unwrap();
}

/// A failing writer is reported on the next record, not swallowed.
#[test]
fn write_errors_are_reported() {
    struct Failing(usize);
    impl Write for Failing {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            if self.0 < b.len() {
                return Err(std::io::Error::other("disk full"));
            }
            self.0 -= b.len();
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let mut rec = Recorder::new(Failing(20_000), 1, CONFIG, RecorderOptions::default()).unwrap();
    let mut err = None;
    for i in 0..200 {
        let r = rec
            .record_tick(&synthetic_tick(1, false, 2, i))
            .and_then(|_| rec.flush());
        if let Err(e) = r {
            err = Some(e.to_string());
            break;
        }
    }
    let e = err.expect("the write error comes back");
    assert!(e.contains("disk full") && e.contains("<writer>"), "{e}");
    assert!(rec.finish().is_err());
}

/// A finished 160-tick recording (summary and footer) in at least eight chunks, its chunks, and
/// the chunk in the middle of the file with an offset in the middle of its messages.
fn finished_160_ticks() -> (Vec<u8>, Chunks, usize, usize) {
    let mut rec = Recorder::new(Vec::new(), 2, CONFIG, RecorderOptions::default()).unwrap();
    for i in 0..160u64 {
        rec.record_tick(&synthetic_tick(2, false, 8, i)).unwrap();
        if i % 20 == 19 {
            rec.flush().unwrap();
        }
    }
    let bytes = rec.finish().unwrap();
    let (_, chunks) = chunks_by_hand(&bytes);
    assert!(chunks.len() >= 8, "{chunks:?}");
    let index = chunks.iter().position(|c| c.0 > bytes.len() / 2).unwrap();
    assert!(chunks[index].1 >= 2, "{chunks:?}");
    // The last message of the chunk ends its records; 200 bytes before is inside it.
    (bytes, chunks.clone(), index, chunks[index].0 - 200)
}

fn flip_64(bytes: &mut [u8], at: usize) {
    bytes[at..at + 64].iter_mut().for_each(|b| *b ^= 0xFF);
}

/// A finished file with 64 bytes flipped in the middle is corrupt, not cut: an error naming the
/// chunk whose CRC fails, never the ticks before it.
#[test]
fn a_corrupt_chunk_in_a_finished_file_is_an_error_naming_it() {
    let (mut bytes, chunks, index, at) = finished_160_ticks();
    flip_64(&mut bytes, at);
    let e = Recording::from_bytes(&bytes).unwrap_err();
    let m = e.to_string();
    assert!(matches!(e, Error::Recording { .. }), "{m}");
    assert!(
        m.contains(&format!("corrupt: chunk {index} (bytes ")),
        "{m}"
    );
    assert!(m.contains(&format!("..{})", chunks[index].0)), "{m}");
    assert!(m.to_lowercase().contains("crc"), "{m}");
    // Through a file: the path is named too.
    let path = temp_path("corrupt.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let m = Recording::open(&path).unwrap_err().to_string();
    assert!(
        m.contains(&path.display().to_string()) && m.contains("corrupt: chunk"),
        "{m}"
    );
    std::fs::remove_file(&path).unwrap();
}

/// The same corrupt file without its summary and footer (cut by a crash) reads up to its last
/// complete chunk before the corrupt one; the intact file cut there reads every chunk.
#[test]
fn a_file_without_its_footer_reads_up_to_its_last_complete_chunk() {
    let (bytes, chunks, index, at) = finished_160_ticks();
    let data_end = chunks.last().unwrap().0;
    let back = Recording::from_bytes(&bytes[..data_end]).unwrap();
    assert!(!back.complete && back.stop_reason.is_some());
    assert_eq!(back.len(), 160);
    let mut corrupt = bytes[..data_end].to_vec();
    flip_64(&mut corrupt, at);
    let back = Recording::from_bytes(&corrupt).unwrap();
    assert!(!back.complete && back.stop_reason.is_some());
    assert_eq!(
        back.len(),
        chunks[..index].iter().map(|c| c.1).sum::<usize>()
    );
    assert!(back.len() >= 60, "{}", back.len());
    for i in 0..back.len() {
        assert_eq!(
            flatten(&back.tick(i)),
            flatten(&synthetic_tick(2, false, 8, i as u64))
        );
    }
}

/// A recording of layout version 2 (before the tick recorded the load estimate), written here
/// by hand with the `mcap` crate: the header and tick schema of version 2, each tick the
/// version-3 message with its `load_kg` cut out and 2 in its version field (version 2 is
/// version 3 without that field, `docs/recording.md`), an event of version 2. It reads back
/// complete, every value of the ticks bit for bit with `step.load_kg` NaN (not recorded), the
/// event too; cut before its summary it reads the same ticks.
#[test]
fn a_version_2_file_reads_with_its_load_not_recorded() {
    use super::codec::{encode_event, encode_tick};
    use super::layout::event_layout_json;
    use mcap::records::{MessageHeader, Metadata};

    for (n, truth) in [(1, false), (4, true), (3, false)] {
        let q = 4 * n;
        let (v3, v2) = (
            TickLayout::new(n, truth, q),
            TickLayout::version_2(n, truth, q),
        );
        let at = v3
            .fields
            .iter()
            .find(|f| f.name == "load_kg")
            .unwrap()
            .offset;
        let header = BTreeMap::from([
            ("format".to_owned(), FORMAT_NAME.to_owned()),
            ("version".to_owned(), "2".to_owned()),
            ("n_segments".to_owned(), n.to_string()),
            ("truth".to_owned(), truth.to_string()),
            ("q_hat_len".to_owned(), q.to_string()),
            ("tick_layout".to_owned(), v2.to_json()),
        ]);
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .create(std::io::Cursor::new(Vec::new()))
            .unwrap();
        for (name, metadata) in [
            (HEADER_METADATA, header),
            (
                CONFIG_METADATA,
                BTreeMap::from([("toml".to_owned(), CONFIG.to_owned())]),
            ),
        ] {
            w.write_metadata(&Metadata {
                name: name.into(),
                metadata,
            })
            .unwrap();
        }
        let event_json =
            event_layout_json().replace(&format!("\"version\":{LAYOUT_VERSION}"), "\"version\":2");
        assert!(event_json.contains("\"version\":2"));
        let schemas = [
            w.add_schema(TICK_SCHEMA, SCHEMA_ENCODING, v2.to_json().as_bytes())
                .unwrap(),
            w.add_schema(
                EVENT_SCHEMA,
                SCHEMA_ENCODING,
                event_layout_json().as_bytes(),
            )
            .unwrap(),
        ];
        let none = BTreeMap::new();
        let ticks_channel = w
            .add_channel(schemas[0], TICK_TOPIC, MESSAGE_ENCODING, &none)
            .unwrap();
        let events_channel = w
            .add_channel(schemas[1], EVENT_TOPIC, MESSAGE_ENCODING, &none)
            .unwrap();
        let ticks: Vec<_> = (0..20).map(|i| synthetic_tick(n, truth, 17, i)).collect();
        let mut v3_message = vec![0u8; v3.size];
        let put = |w: &mut mcap::Writer<_>, channel_id, sequence: u32, data: &[u8]| {
            let header = MessageHeader {
                channel_id,
                sequence,
                log_time: sequence.into(),
                publish_time: sequence.into(),
            };
            w.write_to_known_channel(&header, data).unwrap();
        };
        for (i, t) in ticks.iter().enumerate() {
            encode_tick(&v3, t, &mut v3_message);
            let mut message = [&v3_message[..at], &v3_message[at + 8..]].concat();
            assert_eq!(message.len(), v2.size);
            message[..4].copy_from_slice(&2u32.to_le_bytes());
            put(&mut w, ticks_channel, i as u32, &message);
        }
        let event = synthetic_event(&ticks[3]);
        let mut message = Vec::new();
        encode_event(&event, &mut message);
        message[..4].copy_from_slice(&2u32.to_le_bytes());
        put(&mut w, events_channel, 20, &message);
        w.finish().unwrap();
        let bytes = w.into_inner().into_inner();
        let (chunks, data_end) = chunks_by_hand_puj_only(&bytes);
        assert!(chunks >= 1);
        let back = Recording::from_bytes(&bytes).unwrap();
        assert!(back.complete, "{:?}", back.stop_reason);
        assert_eq!((back.version, back.layout.clone()), (2, v2.clone()));
        assert!(!back.layout.has_load_kg());
        assert_eq!(back.len(), ticks.len());
        for (i, t) in ticks.iter().enumerate() {
            let got = back.tick(i);
            assert!(got.step.load_kg.is_nan(), "n = {n}, tick {i}");
            let mut want = t.clone();
            want.step.load_kg = got.step.load_kg;
            assert_eq!(flatten(&got), flatten(&want), "n = {n}, tick {i}");
        }
        assert_eq!(back.events, [event]);
        // Without its summary and footer (cut after the last chunk): the same ticks.
        let cut = Recording::from_bytes(&bytes[..data_end]).unwrap();
        assert!(!cut.complete);
        assert_eq!(cut.len(), ticks.len());
        assert_eq!(flatten(&cut.tick(19)), flatten(&back.tick(19)));
    }
}

/// The number of chunks of a file and the end of its last one (the top-level records, walked
/// as in [`chunks_by_hand`], which also counts the standard channels' messages).
fn chunks_by_hand_puj_only(bytes: &[u8]) -> (usize, usize) {
    let mut pos = 8;
    let (mut count, mut end) = (0, 0);
    while pos + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if bytes[pos] == 0x06 {
            count += 1;
            end = pos + 9 + len;
        }
        pos += 9 + len;
    }
    (count, end)
}
