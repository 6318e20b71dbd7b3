//! Criterion bench of recording one control tick (n = 4, with true frames: the simulated rig's
//! record, about 1.5 KB) beside a same-run baseline, a `memcpy` of the same number of bytes.
//! `tick_loop_side_*` time the loop's side of `Recorder::record_tick` (encode + hand-over to the
//! writer thread), with the writer thread draining between batches of 50 ticks (untimed), as
//! between the ticks of a real loop; `mcap_write_*` time the writer thread's per-message work
//! (the `mcap` crate's chunk writer, with and without CRCs and message indexes);
//! `tick_through_writer_dev_null` the loop's side and the writer thread's whole work per tick
//! (the puj message and the standard channels), one after the other: its inverse is the most
//! ticks per second the recorder keeps up with. `live_loop_side_no_client` times the loop's side
//! of the live view (`LiveView::record_tick`: the copy into a pooled record and the hand-over),
//! in batches of 200 ticks with a 300 µs untimed pause after each, in which its thread (every
//! 100 µs) hands the slots back, as between the ticks of a real loop (no client: nothing is
//! encoded).
//!
//! ```text
//! cargo bench -p puj-io --bench record -- --warm-up-time 1 --measurement-time 3
//! ```

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use std::io::Write;

use puj_io::live::{LiveOptions, LiveView};
use puj_io::record::{Recorder, RecorderOptions, synthetic_tick};
use puj_io::runner::TickRecord;

const N: usize = 4;
const FLUSH_EVERY: u64 = 50;

fn options() -> RecorderOptions {
    RecorderOptions {
        truth: true,
        ..RecorderOptions::default()
    }
}

fn record(c: &mut Criterion) {
    let mut tick = synthetic_tick(N, true, 1, 0);
    if tick.truth.is_none() {
        tick.truth = Some(tick.measurement.frames.clone());
    }
    let size = puj_io::record::TickLayout::new(N, true, 4 * N).size;

    let src = vec![0x5Au8; size];
    let mut dst = vec![0u8; size];
    c.bench_function("record/memcpy_baseline", |b| {
        b.iter(|| {
            dst.copy_from_slice(black_box(&src));
            black_box(&mut dst);
        })
    });

    c.bench_function("record/instant_now", |b| {
        b.iter(|| black_box(std::time::Instant::now()))
    });

    mcap_write(c, "record/mcap_write_only", writer_options(), &src);
    mcap_write(
        c,
        "record/mcap_write_no_crc",
        writer_options()
            .calculate_chunk_crcs(false)
            .calculate_data_section_crc(false),
        &src,
    );
    mcap_write(
        c,
        "record/mcap_write_no_crc_no_index",
        writer_options()
            .calculate_chunk_crcs(false)
            .calculate_data_section_crc(false)
            .emit_message_indexes(false),
        &src,
    );
    // The loop's side: record_tick only. The writer thread drains between batches of 50 ticks
    // (untimed), as it does between the ticks of a real loop.
    let sink = Recorder::new(std::io::sink(), N, "", options()).unwrap();
    loop_side(c, "record/tick_loop_side_sink", sink, &mut tick);
    let file = Recorder::create("/dev/null", N, "", options()).unwrap();
    loop_side(c, "record/tick_loop_side_dev_null", file, &mut tick);
    // The whole recorder: the loop's side and the writer thread's work (the puj message and
    // the standard channels) of every tick, one after the other (each batch's flush waits for
    // the writer). Its inverse is the most ticks per second the recorder keeps up with.
    let file = Recorder::create("/dev/null", N, "", options()).unwrap();
    through_writer(c, "record/tick_through_writer_dev_null", file, &mut tick);
    live_loop_side(c, "record/live_loop_side_no_client", &mut tick);
}

/// The live view's loop side with no client, on 127.0.0.1 at a free port. Its pool (4096
/// ticks) outlasts many batches; drops, if its thread lost its core for that long, are
/// printed (a dropped tick costs less than a queued one, so the figure is then too low).
fn live_loop_side(c: &mut Criterion, label: &str, tick: &mut TickRecord) {
    const BATCH: u64 = 200;
    const PAUSE: Duration = Duration::from_micros(300);
    let options = LiveOptions {
        port: 0,
        queue_ticks: 4096,
        poll_interval_s: 1e-4,
        ..LiveOptions::default()
    };
    let mut view = LiveView::start(N, true, 4 * N, &options).unwrap();
    batched(c, label, BATCH, tick, |t| match t {
        Some(t) => view.record_tick(t).unwrap(),
        None => {
            let pause = Instant::now();
            while pause.elapsed() < PAUSE {
                std::hint::spin_loop();
            }
        }
    });
    println!("{label}: {} ticks dropped", view.stop());
}

fn through_writer<W: Write + Send + 'static>(
    c: &mut Criterion,
    label: &str,
    mut rec: Recorder<W>,
    tick: &mut TickRecord,
) {
    c.bench_function(label, |b| {
        b.iter_custom(|iters| {
            let start = Instant::now();
            let mut left = iters;
            while left > 0 {
                let k = left.min(FLUSH_EVERY);
                for _ in 0..k {
                    tick.tick += 1;
                    rec.record_tick(black_box(&*tick)).unwrap();
                }
                rec.flush().unwrap();
                left -= k;
            }
            start.elapsed()
        })
    });
    rec.finish().unwrap();
}

/// The options every `mcap_write_*` case shares: uncompressed, no seeking, no chunk size.
fn writer_options() -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .compression(None)
        .disable_seeking(true)
        .chunk_size(None)
}

/// The writer thread's per-message work: `message` written by an `mcap` writer with `options`
/// to `io::sink()`, flushed every `FLUSH_EVERY` messages.
fn mcap_write(c: &mut Criterion, label: &str, options: mcap::WriteOptions, message: &[u8]) {
    let mut w = options
        .create(mcap::write::NoSeek::new(std::io::sink()))
        .unwrap();
    let schema = w.add_schema("s", "x", b"").unwrap();
    let channel = w
        .add_channel(schema, "/t", "x", &Default::default())
        .unwrap();
    let mut k = 0u64;
    c.bench_function(label, |b| {
        b.iter(|| {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: k as u32,
                log_time: k,
                publish_time: k,
            };
            w.write_to_known_channel(&header, black_box(message))
                .unwrap();
            k += 1;
            if k % FLUSH_EVERY == 0 {
                w.flush().unwrap();
            }
        })
    });
}

fn loop_side<W: Write + Send + 'static>(
    c: &mut Criterion,
    label: &str,
    mut rec: Recorder<W>,
    tick: &mut TickRecord,
) {
    batched(c, label, FLUSH_EVERY, tick, |t| match t {
        Some(t) => rec.record_tick(t).unwrap(),
        None => rec.flush().unwrap(),
    });
    rec.finish().unwrap();
}

/// Times `step(Some(tick))` over batches of `batch` ticks (the tick number counting up);
/// `step(None)` runs, untimed, after each batch (the pause between the ticks of a real loop).
fn batched(
    c: &mut Criterion,
    label: &str,
    batch: u64,
    tick: &mut TickRecord,
    mut step: impl FnMut(Option<&TickRecord>),
) {
    c.bench_function(label, |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            let mut left = iters;
            while left > 0 {
                let k = left.min(batch);
                let start = Instant::now();
                for _ in 0..k {
                    tick.tick += 1;
                    step(Some(black_box(&*tick)));
                }
                total += start.elapsed();
                left -= k;
                step(None);
            }
            total
        })
    });
}

criterion_group!(benches, record);
criterion_main!(benches);
