//! Criterion bench of the runner's overhead per tick over the bare controller tick (goal: the
//! runner adds ≤ 1 µs, recording on; the live view ≤ 0.3 µs more). Both sides run the same
//! controller on the same frames from the same start, tick after tick; the runner adds the
//! read, the supervisor, the limits, the sink write, the tick record and the timing of every
//! stage (mock clock, dummy devices). Then with the recorder (its writer thread on the other
//! core), and with the recorder and the live view, with no client and with a client that
//! subscribed to every channel and never reads ([`Live`]). The observers are the front ends' own ([`puj_io::session::run`]
//! with [`Observed`]).
//!
//! Every case, the bare tick included, pauses [`GAP`] after every [`GAP_EVERY`] ticks (a spin
//! on the loop's thread, not timed): the time between the ticks of a real loop, in which the
//! recorder's writer thread and the live view's thread do their work on the other core. At a
//! real rate they have ≥ 1 ms per tick; here 20 µs per tick (a 50 kHz loop), enough for the
//! recorder (13.8 µs per tick, `benches/record.rs`). `*_back_to_back` cases run without the
//! pauses (the bench before 2026-12-22): there the threads cannot keep up with ≈ 500 000 ticks
//! per second, their backlog grows without bound and the loop pays for its memory. Each case
//! also prints the runner's own median per stage over its last sample (the record stage is the
//! observers' loop side): on a loaded machine criterion's means move with every preemption, the
//! medians do not (`BENCHMARKS.md`, "The loop").
//!
//! ```text
//! cargo bench -p puj-io --bench runner -- --warm-up-time 1 --measurement-time 3
//! ```

use std::hint::black_box;
use std::net::TcpStream;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use puj_core::control::{Target, TaskSpaceController};
use puj_core::{Arm, Config, Pose};
use puj_io::Clock;
use puj_io::clock::ManualClock;
use puj_io::device::{NullSink, Source};
use puj_io::live::{LiveOptions, LiveView};
use puj_io::record::{Recorder, RecorderOptions};
use puj_io::runner::{Devices, Observer, RunOptions, Runner, STAGES};
use puj_io::session::Observed;
use puj_io::{Measurement, Result};
use tungstenite::client::IntoClientRequest;
use tungstenite::http::HeaderValue;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// A bent configuration of the paper arm (the frames every tick sees).
const Q: [f64; 16] = [
    0.07, 0.35, -0.25, 0.08, 0.08, -0.45, 0.15, 0.07, 0.075, 0.25, 0.3, 0.075, 0.07, -0.2, -0.5,
    0.08,
];

fn frames(config: &Config) -> Vec<Pose> {
    let arm = Arm::from_config(config).unwrap();
    let mut f = vec![Pose::identity(); 5];
    arm.forward_into(&Q, &mut f).unwrap();
    f
}

/// Ticks between two pauses.
const GAP_EVERY: u64 = 10;
/// One pause: the time the other threads get, 20 µs per tick on average.
const GAP: Duration = Duration::from_micros(200);

/// Spins `GAP` (untimed: returns how long it took) every `GAP_EVERY` calls when `on`.
#[derive(Default)]
struct Pauses {
    on: bool,
    calls: u64,
    paused: Duration,
}

impl Pauses {
    fn tick(&mut self) {
        if !self.on {
            return;
        }
        self.calls += 1;
        if self.calls % GAP_EVERY == 0 {
            let t = Instant::now();
            while t.elapsed() < GAP {
                std::hint::spin_loop();
            }
            self.paused += t.elapsed();
        }
    }
}

/// The mock clock, pausing after each tick's wait as [`Pauses`] says.
struct Gapped {
    clock: ManualClock,
    pauses: Pauses,
}

impl Clock for Gapped {
    fn now(&mut self) -> f64 {
        self.clock.now()
    }

    fn wait_until(&mut self, deadline_s: f64) {
        self.clock.wait_until(deadline_s);
        self.pauses.tick();
    }
}

/// The same frames every tick, stamped on the tick's time.
struct Repeat {
    frames: Vec<Pose>,
    period: f64,
    seq: u64,
}

impl Source for Repeat {
    fn read(&mut self, out: &mut Measurement) -> Result<bool> {
        out.stamp_s = self.seq as f64 * self.period;
        out.seq = self.seq;
        out.frames.copy_from_slice(&self.frames);
        out.valid.iter_mut().for_each(|v| *v = true);
        self.seq += 1;
        Ok(true)
    }
}

fn overhead(c: &mut Criterion) {
    let config = Config::paper_arm()
        .merged("[safety]\nmax_overrun_streak = 1000000\n")
        .unwrap();
    let f = frames(&config);
    // The frames' own tip: the controller does its whole tick (estimate, Jacobian, solve,
    // mapping) with the same work every tick and never saturates, so the two sides differ by
    // the runner alone.
    let target = Target::Position(f[4].translation.vector);
    let ctl = TaskSpaceController::from_config(&config).unwrap();
    let period = 1.0 / ctl.config().rate_hz;

    c.bench_function("controller_tick_bare", |b| {
        b.iter_custom(|iters| {
            let mut state = ctl.state();
            let mut scratch = ctl.scratch();
            let mut pauses = Pauses {
                on: true,
                ..Pauses::default()
            };
            let t = Instant::now();
            for _ in 0..iters {
                let _ = black_box(ctl.update(
                    &mut state,
                    &mut scratch,
                    black_box(&f),
                    &target,
                    None,
                    period,
                ));
                pauses.tick();
            }
            (t.elapsed() - pauses.paused).max(Duration::from_nanos(1))
        })
    });

    for (name, recording, live, gaps) in [
        ("runner_tick", false, None, true),
        ("runner_tick_recording", true, None, true),
        (
            "runner_tick_recording_live",
            true,
            Some(Live::NoClient),
            true,
        ),
        (
            "runner_tick_recording_live_idle_client",
            true,
            Some(Live::IdleClient),
            true,
        ),
        ("runner_tick_recording_back_to_back", true, None, false),
        (
            "runner_tick_recording_live_idle_client_back_to_back",
            true,
            Some(Live::IdleClient),
            false,
        ),
    ] {
        let mut stages = Vec::new();
        c.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut runner = Runner::new(&config).unwrap();
                let mut source = Repeat {
                    frames: f.clone(),
                    period,
                    seq: 0,
                };
                let mut sink = NullSink::default();
                let mut clock = Gapped {
                    clock: ManualClock::at(0.0),
                    pauses: Pauses {
                        on: gaps,
                        ..Pauses::default()
                    },
                };
                let mut reference = target;
                let mut recorder = recording.then(|| {
                    Recorder::new(
                        std::io::sink(),
                        4,
                        &config.to_toml(),
                        RecorderOptions::default(),
                    )
                    .unwrap()
                });
                // The live view on a free port, its thread draining every 5 ms (the default)
                // while the loop runs; the queue holds the whole sample, so that no tick is
                // dropped however far the thread falls behind (dropping is cheaper than queueing).
                let mut view = live.map(|_| {
                    let options = LiveOptions {
                        port: 0,
                        queue_ticks: iters as usize + 1,
                        ..LiveOptions::default()
                    };
                    LiveView::start(4, false, 16, &options).unwrap()
                });
                let _client = match (live, &view) {
                    (Some(Live::IdleClient), Some(v)) => Some(subscribe_all(v.port())),
                    _ => None,
                };
                let observed = Observed {
                    recorder: recorder.as_mut().map(|r| r as &mut dyn Observer),
                    view: view.as_mut(),
                    other: None,
                };
                let t = Instant::now();
                let r = puj_io::session::run(
                    &mut runner,
                    Devices {
                        source: &mut source,
                        sink: &mut sink,
                        clock: &mut clock,
                    },
                    &mut reference,
                    RunOptions {
                        duration_s: iters as f64 * period,
                        max_ticks: None,
                        keep_trace: false,
                    },
                    observed,
                    None,
                );
                let elapsed = t.elapsed() - clock.pauses.paused;
                let r = r.unwrap();
                assert_eq!(r.ticks, iters);
                assert_eq!(r.live_dropped.unwrap_or(0), 0);
                stages = r.stages.to_vec();
                elapsed.max(Duration::from_nanos(1))
            })
        });
        // The runner's own per-stage medians of the last sample: unlike the mean per tick
        // above, a median does not move when the thread loses its core for a while (a loaded
        // machine); the record stage is the observers' loop side (recorder, view).
        let p50: Vec<String> = STAGES
            .iter()
            .zip(&stages)
            .map(|(n, s)| format!("{n} {}", s.p50_ns))
            .collect();
        println!("{name}: stage p50 (ns): {}", p50.join(", "));
    }
}

/// The live view's cases.
#[derive(Clone, Copy)]
enum Live {
    /// No client: the loop's side (encode into a free slot and queue) and a thread that only
    /// hands the slots back.
    NoClient,
    /// A client subscribed to every channel that never reads: the thread also encodes every
    /// message and the server queues it for the client (dropping the oldest), competing with
    /// the loop and the recorder's writer for the two cores.
    IdleClient,
}

/// A Foxglove WebSocket client of the view on `port` that subscribes to every channel and then
/// never reads (kept open until dropped).
fn subscribe_all(port: u16) -> WebSocket<MaybeTlsStream<TcpStream>> {
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_static("foxglove.sdk.v1"),
    );
    let (mut client, _) = tungstenite::connect(request).unwrap();
    let ids = loop {
        if let Message::Text(t) = client.read().unwrap() {
            let msg: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
            if msg["op"] == "advertise" {
                let channels = msg["channels"].as_array().unwrap();
                break channels.iter().map(|c| c["id"].clone()).collect::<Vec<_>>();
            }
        }
    };
    let subscriptions: Vec<_> = ids
        .iter()
        .enumerate()
        .map(|(i, id)| serde_json::json!({"id": i, "channelId": id}))
        .collect();
    let subscribe = serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
    client.send(Message::text(subscribe.to_string())).unwrap();
    // Time for the server to take the subscription before the timed part.
    std::thread::sleep(Duration::from_millis(20));
    client
}

criterion_group!(benches, overhead);
criterion_main!(benches);
