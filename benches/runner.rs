//! Criterion bench of the runner's overhead per tick over the bare controller tick (goal: the
//! runner adds ≤ 1 µs, recording on; the live view ≤ 0.3 µs more). Both sides run the same controller on the same frames
//! from the same start, tick after tick; the runner adds the read, the supervisor, the limits,
//! the sink write, the tick record and the timing of every stage (mock clock, dummy devices).
//!
//! ```text
//! cargo bench -p puj-io --bench runner -- --warm-up-time 1 --measurement-time 3
//! ```

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use puj_core::control::{Target, TaskSpaceController};
use puj_core::{Arm, Config, Pose};
use puj_io::clock::ManualClock;
use puj_io::device::{NullSink, Source};
use puj_io::live::{LiveOptions, LiveView};
use puj_io::record::{Recorder, RecorderOptions};
use puj_io::runner::{Devices, Observer, RunOptions, Runner, TickRecord};
use puj_io::{Event, Measurement, Result};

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
            }
            t.elapsed()
        })
    });

    for (name, recording, live) in [
        ("runner_tick", false, false),
        ("runner_tick_recording", true, false),
        ("runner_tick_recording_live", true, true),
    ] {
        c.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut runner = Runner::new(&config).unwrap();
                let mut source = Repeat {
                    frames: f.clone(),
                    period,
                    seq: 0,
                };
                let mut sink = NullSink::default();
                let mut clock = ManualClock::at(0.0);
                let mut reference = target;
                let recorder = recording.then(|| {
                    Recorder::new(
                        std::io::sink(),
                        4,
                        &config.to_toml(),
                        RecorderOptions::default(),
                    )
                    .unwrap()
                });
                // The live view on a free port, no client. Its thread is kept out of the timed
                // part: the queue holds the whole sample and the thread wakes once a second
                // (it sends the sample when the view is dropped, untimed), so this is the
                // loop's side: encode into a free slot and queue.
                let live = live.then(|| {
                    let options = LiveOptions {
                        port: 0,
                        queue_ticks: iters as usize + 1,
                        poll_interval_s: 1.0,
                        ..LiveOptions::default()
                    };
                    LiveView::start(4, false, 16, &options).unwrap()
                });
                let mut observers = Observers(recorder, live);
                let observer = recording.then_some(&mut observers as &mut dyn Observer);
                let t = Instant::now();
                let r = runner.run(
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
                    observer,
                    None,
                );
                let elapsed = t.elapsed();
                assert_eq!(r.unwrap().ticks, iters);
                elapsed.max(Duration::from_nanos(1))
            })
        });
    }
}

/// The recorder and the live view, each if present.
struct Observers(Option<Recorder<std::io::Sink>>, Option<LiveView>);

impl Observer for Observers {
    fn tick(&mut self, record: &TickRecord) -> Result<()> {
        if let Some(r) = &mut self.0 {
            r.tick(record)?;
        }
        if let Some(l) = &mut self.1 {
            l.tick(record)?;
        }
        Ok(())
    }

    fn event(&mut self, event: &Event) -> Result<()> {
        if let Some(r) = &mut self.0 {
            r.event(event)?;
        }
        if let Some(l) = &mut self.1 {
            l.event(event)?;
        }
        Ok(())
    }
}

criterion_group!(benches, overhead);
criterion_main!(benches);
