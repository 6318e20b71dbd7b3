//! The live view: the standard channels of a recording ([`crate::record::foxglove`]) served
//! while the arm moves, over the Foxglove WebSocket protocol (the `foxglove` crate's server),
//! so Foxglove shows the run as it happens. The protocol is `foxglove.websocket.v1` under its
//! current subprotocol name `foxglove.sdk.v1`, which a client must offer.
//!
//! [`LiveView`] is an [`Observer`]: per tick the loop copies the record into a free slot of a
//! bounded pool ([`TickRecord::copy_from`]) and queues it, under an uncontended lock, with no
//! allocation and no system call. A thread of its own takes the queued ticks every
//! [`LiveOptions::poll_interval_s`], encodes the standard messages (only while a client is
//! subscribed) and hands them to the server (an async runtime with one worker thread), which
//! queues them per client (its backlog drops the oldest for a client that does not read). When
//! no slot is free, the tick is dropped and counted ([`LiveView::dropped`]): a slow or absent
//! client, or a stalled thread, never delays a tick.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use foxglove::{PartialMetadata, RawChannel, Schema};

use crate::error::{Error, Result};
use crate::record::foxglove::{StandardEncoder, standard_channels};
use crate::record::{TickLayout, check_shape};
use crate::runner::Observer;
use crate::runner::{EventRecord, TickRecord};
use crate::thread::{StoppableThread, lock};

/// The device name in the live view's errors.
const DEVICE: &str = "live view";

/// Where and how to serve the live view.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    /// Host to bind (default `127.0.0.1`: this machine only).
    pub host: String,
    /// TCP port (0: any free port, see [`LiveView::port`]).
    pub port: u16,
    /// Ticks that can wait for the server thread (default 256); more are dropped.
    pub queue_ticks: usize,
    /// Wall time between two drains of the queue (s; default 0.005, in `(0, 1]`).
    pub poll_interval_s: f64,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            port: 8765,
            queue_ticks: 256,
            poll_interval_s: 0.005,
        }
    }
}

impl LiveOptions {
    /// Options for `[HOST:]PORT` (the front ends' `--live` value); the host defaults to
    /// `127.0.0.1`.
    pub fn parse(address: &str) -> Result<Self> {
        let bad = |message: String| Error::Input {
            argument: "--live".into(),
            message,
        };
        let (host, port) = match address.rsplit_once(':') {
            Some((h, p)) => (h.trim_matches(['[', ']']), p),
            None => ("127.0.0.1", address),
        };
        if host.is_empty() {
            return Err(bad(format!("{address:?}: the host before ':' is empty")));
        }
        let port = port.parse::<u16>().map_err(|e| {
            bad(format!(
                "{address:?}: the port {port:?} is not a number in [0, 65535] ({e})"
            ))
        })?;
        Ok(Self {
            host: host.into(),
            port,
            ..Self::default()
        })
    }
}

enum Item {
    Tick(Box<TickRecord>),
    Event(EventRecord),
}

struct Queue {
    /// Tick records of the run's shape not in use; boxed, so that a slot moves between the
    /// pool and the queue without allocating or copying.
    #[allow(clippy::vec_box)]
    free: Vec<Box<TickRecord>>,
    /// Ticks and events waiting for the server thread, oldest first (capacity reserved).
    ready: VecDeque<Item>,
}

struct Shared {
    queue: Mutex<Queue>,
    dropped: AtomicU64,
}

/// Serves a run's standard channels over the Foxglove WebSocket protocol: see the
/// [module documentation](self). Dropping it stops the server.
pub struct LiveView {
    layout: TickLayout,
    shared: Arc<Shared>,
    port: u16,
    thread: StoppableThread,
}

impl LiveView {
    /// Binds the server and starts its thread, for ticks of `n_segments` segments (with true
    /// frames when `truth`) whose estimate has `q_hat_len` values (the controller's
    /// `model_dof()`). A port that cannot be bound is a `Device` error.
    pub fn start(
        n_segments: usize,
        truth: bool,
        q_hat_len: usize,
        options: &LiveOptions,
    ) -> Result<Self> {
        let interval = options.poll_interval_s;
        if !(interval.is_finite() && interval > 0.0 && interval <= 1.0) {
            return Err(Error::Core(puj_core::Error::OutOfRange {
                argument: "poll_interval_s",
                index: String::new(),
                value: interval,
                min: 0.0,
                max: 1.0,
            }));
        }
        if options.queue_ticks == 0 {
            return Err(Error::Core(puj_core::Error::OutOfRange {
                argument: "queue_ticks",
                index: String::new(),
                value: 0.0,
                min: 1.0,
                max: f64::INFINITY,
            }));
        }
        let layout = TickLayout::new(n_segments, truth, q_hat_len);
        let device_error = |message: String| Error::Device {
            device: format!("{DEVICE} {}:{}", options.host, options.port),
            message,
        };
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("puj-live-server")
            .enable_all()
            .build()
            .map_err(|e| device_error(e.to_string()))?;
        let context = foxglove::Context::new();
        let mut channels = Vec::new();
        for c in standard_channels() {
            let channel = context
                .channel_builder(c.topic)
                .message_encoding(c.message_encoding)
                .schema(Schema::new(c.schema_name, c.schema_encoding, c.schema_data))
                .build_raw()
                .map_err(|e| device_error(e.to_string()))?;
            channels.push(channel);
        }
        let server = runtime
            .block_on(
                foxglove::WebSocketServer::new()
                    .name(format!("puj {}", env!("CARGO_PKG_VERSION")))
                    .bind(options.host.clone(), options.port)
                    .context(&context)
                    .tokio_runtime(runtime.handle())
                    .start(),
            )
            .map_err(|e| device_error(e.to_string()))?;
        let port = server.port();
        let slot = Box::new(TickRecord::new(n_segments, truth).with_q_hat(q_hat_len));
        let shared = Arc::new(Shared {
            queue: Mutex::new(Queue {
                free: vec![slot; options.queue_ticks],
                ready: VecDeque::with_capacity(options.queue_ticks),
            }),
            dropped: AtomicU64::new(0),
        });
        let drain = Drain {
            _context: context,
            shared: shared.clone(),
            channels,
            encoder: StandardEncoder::new(n_segments),
        };
        let period = Duration::from_secs_f64(interval);
        // Stopping drops the sender, which wakes the thread at once (not a period later).
        let (wake, woken) = channel::<()>();
        let thread = StoppableThread::spawn("puj-live", move |stop| {
            drain.run(stop, &woken, period);
            runtime.block_on(server.stop().wait());
        })
        .map_err(|e| device_error(e.to_string()))?
        .on_stop(move || drop(wake));
        Ok(Self {
            layout,
            shared,
            port,
            thread,
        })
    }

    /// The port the server listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Ticks and events dropped so far because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// Queues one tick (dropped and counted when the queue is full). Shapes are checked as by
    /// the recorder.
    pub fn record_tick(&mut self, rec: &TickRecord) -> Result<()> {
        check_shape(&self.layout, rec).map_err(|e| match e {
            Error::Recording { message, .. } => Error::Input {
                argument: "tick".into(),
                message,
            },
            e => e,
        })?;
        let mut q = lock(&self.shared.queue);
        match q.free.pop() {
            Some(mut slot) => {
                slot.copy_from(rec);
                q.ready.push_back(Item::Tick(slot));
            }
            None => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
        Ok(())
    }

    /// Queues one event (not for the per-tick path: it copies the text).
    pub fn record_event(&mut self, ev: &EventRecord) {
        let mut q = lock(&self.shared.queue);
        if q.ready.len() < q.ready.capacity() {
            q.ready.push_back(Item::Event(ev.clone()));
        } else {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Sends what is queued, stops the server and returns the number of dropped messages.
    pub fn stop(mut self) -> u64 {
        self.thread.stop();
        self.dropped()
    }
}

impl Observer for LiveView {
    fn tick(&mut self, record: &TickRecord) -> Result<()> {
        self.record_tick(record)
    }

    fn event(&mut self, event: &crate::safety::Event) -> Result<()> {
        self.record_event(&EventRecord::from(event));
        Ok(())
    }
}

/// The server thread's side: takes the queued records and logs their standard messages.
struct Drain {
    /// The server's context (it holds only a weak reference).
    _context: Arc<foxglove::Context>,
    shared: Arc<Shared>,
    channels: Vec<Arc<RawChannel>>,
    encoder: StandardEncoder,
}

impl Drain {
    /// Drains the queue every `period` until `stop` is set; `woken` ends a wait early.
    fn run(mut self, stop: &AtomicBool, woken: &Receiver<()>, period: Duration) {
        let capacity = lock(&self.shared.queue).ready.capacity();
        let mut taken = VecDeque::with_capacity(capacity);
        // The slots going back to the pool (`append` empties it and keeps its room).
        let mut done = Vec::with_capacity(capacity);
        loop {
            let stop = stop.load(Ordering::Relaxed);
            std::mem::swap(&mut lock(&self.shared.queue).ready, &mut taken);
            for item in taken.drain(..) {
                if let Some(slot) = self.send(item) {
                    done.push(slot);
                }
            }
            lock(&self.shared.queue).free.append(&mut done);
            if stop {
                return;
            }
            // Returns at once when stopping (the flag is set before the sender is dropped).
            let _ = woken.recv_timeout(period);
        }
    }

    /// Logs the standard messages of one item; returns a tick's slot for reuse.
    fn send(&mut self, item: Item) -> Option<Box<TickRecord>> {
        let log_time = |now_s: f64| PartialMetadata {
            log_time: Some(crate::record::log_time_ns(now_s)),
        };
        match item {
            Item::Tick(tick) => {
                // With no client subscribed there is nothing to encode: the slot goes back.
                if self.channels.iter().any(|c| c.has_sinks()) {
                    let meta = log_time(tick.now_s);
                    let channels = &self.channels;
                    let _ = self.encoder.tick(&tick, |topic, data| {
                        channels[topic as usize].log_with_meta(data, meta);
                        Ok::<(), ()>(())
                    });
                }
                Some(tick)
            }
            Item::Event(ev) => {
                let meta = log_time(ev.now_s);
                let data = self.encoder.event(&ev);
                self.channels[crate::record::foxglove::StandardTopic::Log as usize]
                    .log_with_meta(data, meta);
                None
            }
        }
    }
}

#[cfg(test)]
mod tests;
