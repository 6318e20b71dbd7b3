//! The loop of `puj-ctl run` allocates nothing per tick after start-up: a counting global
//! allocator around [`puj_ctl::execute`] — the binary's run function — with the recorder on
//! (and on the simulated rig the live view) and run-time target messages (good and bad)
//! arriving over UDP while it runs. A clock wrapper
//! marks the allocation count at every wait, so each tick's allocations are counted on their
//! own. Counting is per thread (the sender's and the recorder's threads are not the loop).

use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::Vector3;
use puj_core::control::Target;
use puj_core::testing::{CountingAllocator, allocations, count_now, start_counting, stop_counting};
use puj_core::{Arm, Config, Pose};
use puj_ctl::{LiveTarget, LoopOptions, RecordTo};
use puj_io::clock::{WallClock, monotonic_s};
use puj_io::live::{LiveOptions, LiveView};
use puj_io::runner::Devices;
use puj_io::{Clock, Measurement, NullSink, Shared, Source};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Marks this thread's allocation count at every wait: `marks[k + 1] - marks[k]` is what tick
/// k + 1 allocated (its wait included).
struct Marking<C> {
    inner: C,
    marks: Vec<usize>,
}

impl<C: Clock> Clock for Marking<C> {
    fn now(&mut self) -> f64 {
        self.inner.now()
    }

    fn wait_until(&mut self, deadline_s: f64) {
        if self.marks.len() < self.marks.capacity() {
            self.marks.push(count_now());
        }
        self.inner.wait_until(deadline_s);
    }
}

/// Ticks after the first `warmup` that allocated, as (tick, allocations).
fn allocating_ticks(marks: &[usize], warmup: usize) -> Vec<(usize, usize)> {
    marks
        .windows(2)
        .enumerate()
        .skip(warmup)
        .filter(|(_, w)| w[1] != w[0])
        .map(|(k, w)| (k + 1, w[1] - w[0]))
        .collect()
}

/// Sends good and bad target messages to `port` until `done`.
fn planner(port: u16, done: Arc<AtomicBool>) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut sent = 0u64;
        let messages: [&[u8]; 3] = [b"0.02,0.01,0.58\n", b"0.02,x,0.58", b"0.03,0.0,0.585"];
        while !done.load(Ordering::Relaxed) && sent < 100_000 {
            tx.send_to(messages[sent as usize % 3], ("127.0.0.1", port))
                .unwrap();
            sent += 1;
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        sent
    })
}

fn scratch(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("puj-ctl-noalloc-{}-{name}", std::process::id()))
}

/// Runs [`puj_ctl::session::execute_with_view`] on `devices` towards `live` for `duration_s`,
/// recording to the scratch file `name` (true frames with `truth`) and serving `view`, while
/// [`planner`] sends target messages to `live`'s UDP port; counts this thread's allocations
/// during the run. Returns the outcome and the number of messages sent.
fn counted_run(
    runner: &mut puj_io::Runner,
    devices: Devices<'_>,
    live: &mut LiveTarget,
    duration_s: f64,
    (name, truth): (&str, bool),
    view: Option<&mut LiveView>,
) -> (puj_ctl::Outcome, u64) {
    live.listen_udp(0).unwrap();
    let done = Arc::new(AtomicBool::new(false));
    let sender = planner(live.udp_port().unwrap(), done.clone());
    let path = scratch(name);
    let options = LoopOptions {
        duration_s,
        record: Some(RecordTo {
            path: path.clone(),
            truth,
        }),
        realtime: None,
        wait: None,
    };
    start_counting();
    let outcome =
        puj_ctl::session::execute_with_view(runner, devices, live, &options, view, None).unwrap();
    stop_counting();
    done.store(true, Ordering::Relaxed);
    let sent = sender.join().unwrap();
    let _ = std::fs::remove_file(&path);
    (outcome, sent)
}

#[test]
fn the_run_on_the_simulated_rig_allocates_nothing_per_tick() {
    assert!(
        allocations(|| drop(std::hint::black_box(vec![0u8; 16]))) >= 1,
        "the counter counts"
    );
    let config = Config::paper_arm()
        .merged("[controller]\nrate_hz = 100.0\n")
        .unwrap();
    let (rig, mut runner) = puj_ctl::session::sim_setup(&config, 1).unwrap();
    let options = LiveOptions::parse("127.0.0.1:0").unwrap();
    let mut view = puj_ctl::session::start_live(&runner, true, &options).unwrap();
    let rig = Shared::new(rig);
    let (mut source, mut sink) = (rig.clone(), rig.clone());
    let ticks = 150;
    let mut clock = Marking {
        inner: puj_io::clock::Paced::new(rig.clone()),
        marks: Vec::with_capacity(ticks + 8),
    };
    let mut live = LiveTarget::new(
        Box::new(Target::Position(Vector3::new(0.0, 0.0, 0.6))),
        LiveTarget::reach_limit_m(&config.segment_lengths()),
    );
    let (outcome, sent) = counted_run(
        &mut runner,
        Devices {
            source: &mut source,
            sink: &mut sink,
            clock: &mut clock,
        },
        &mut live,
        ticks as f64 / 100.0,
        ("sim.mcap", true),
        Some(&mut view),
    );
    assert_eq!(outcome.report.ticks, ticks as u64);
    assert_eq!(outcome.report.live_dropped, Some(0));
    assert!(
        outcome.targets.accepted > 0 && outcome.targets.bad > 0,
        "messages arrived while it ran: {:?} of {sent}",
        outcome.targets
    );
    assert_eq!(clock.marks.len(), ticks - 1);
    let bad = allocating_ticks(&clock.marks, 3);
    assert!(
        bad.is_empty(),
        "ticks that allocated (tick, count): {bad:?}"
    );
}

/// Rest-pose frames stamped with the monotonic clock at every read: a source that is always
/// fresh on the wall clock; with `knows_truth` it also reports them as the true frames.
struct FreshRest {
    frames: Vec<Pose>,
    seq: u64,
    knows_truth: bool,
}

impl Source for FreshRest {
    fn read(&mut self, out: &mut Measurement) -> puj_io::Result<bool> {
        self.seq += 1;
        out.stamp_s = monotonic_s();
        out.device_stamp_s = None;
        out.seq = self.seq;
        out.frames.copy_from_slice(&self.frames);
        out.valid.iter_mut().for_each(|v| *v = true);
        Ok(true)
    }

    fn truth(&self, out: &mut [Pose]) -> bool {
        if self.knows_truth && out.len() == self.frames.len() {
            out.copy_from_slice(&self.frames);
        }
        self.knows_truth
    }
}

/// Runs `execute` at 200 Hz on the wall clock with a [`FreshRest`] source, a null sink, the
/// recorder and UDP targets arriving; returns the ticks that allocated after a warm-up.
fn wall_clock_run(knows_truth: bool) -> Vec<(usize, usize)> {
    let config = Config::paper_arm()
        .merged("[controller]\nrate_hz = 200.0\n")
        .unwrap();
    let arm = Arm::from_config(&config).unwrap();
    let mut frames = vec![Pose::identity(); arm.n_segments() + 1];
    arm.forward_into(&arm.rest_configuration(), &mut frames)
        .unwrap();
    let mut source = FreshRest {
        frames,
        seq: 0,
        knows_truth,
    };
    let mut sink = NullSink::default();
    let mut runner = puj_io::Runner::new(&config).unwrap();
    let ticks = 200;
    let mut clock = Marking {
        inner: WallClock::default(),
        marks: Vec::with_capacity(ticks + 8),
    };
    let mut live = LiveTarget::new(
        Box::new(Target::Position(Vector3::new(0.01, 0.0, 0.59))),
        LiveTarget::reach_limit_m(&config.segment_lengths()),
    );
    let (outcome, _) = counted_run(
        &mut runner,
        Devices {
            source: &mut source,
            sink: &mut sink,
            clock: &mut clock,
        },
        &mut live,
        ticks as f64 / 200.0,
        (&format!("wall-{knows_truth}.mcap"), knows_truth),
        None,
    );
    assert!(outcome.report.ticks > 0);
    assert!(sink.writes > 0, "commands reached the sink");
    // Overruns on a loaded machine skip ticks; whatever ran is counted.
    assert!(clock.marks.len() >= 4);
    allocating_ticks(&clock.marks, 3)
}

#[test]
fn the_run_on_the_wall_clock_with_a_null_sink_allocates_nothing_per_tick() {
    let bad = wall_clock_run(true);
    assert!(
        bad.is_empty(),
        "ticks that allocated (tick, count): {bad:?}"
    );
}

/// Real drivers know no true frames: the runner keeps the truth buffer across ticks for such a
/// source too.
#[test]
fn the_run_with_a_source_without_true_frames_allocates_nothing_per_tick() {
    let bad = wall_clock_run(false);
    assert!(
        bad.is_empty(),
        "ticks that allocated (tick, count): {bad:?}"
    );
}
