//! The recorder: the loop's side (encode and hand over) and the writer thread that owns the MCAP
//! writer.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use mcap::records::{MessageHeader, Metadata};
use mcap::write::NoSeek;

use super::codec::{check_shape, encode_event, encode_tick, log_time_ns};
use super::foxglove::StandardMcap;
use super::layout::event_layout_json;
use super::{
    CONFIG_METADATA, EVENT_SCHEMA, EVENT_TOPIC, EventRecord, FORMAT_NAME, HEADER_METADATA,
    LAYOUT_VERSION, MESSAGE_ENCODING, SCHEMA_ENCODING, TICK_SCHEMA, TICK_TOPIC, TickLayout,
    TickRecord, mcap_error,
};
use crate::thread::lock;
use crate::{Error, Result};

/// Options of a [`Recorder`].
#[derive(Debug, Clone, PartialEq)]
pub struct RecorderOptions {
    /// Longest wall time from a record to its chunk being in the file (s): the writer thread
    /// wakes every half interval, writes what arrived as one chunk and flushes the file, so a
    /// `kill -9` loses at most about this much. In `(0, 0.1]`; default 0.05.
    pub flush_interval_s: f64,
    /// Whether ticks carry true frames (the simulated rig). Default false.
    pub truth: bool,
    /// The pressures the valves held when the run started (`n × [p1..p4]` Pa): the controller's
    /// starting command, which replay needs. Stored beside the configuration text.
    pub start_pressures: Option<Vec<[f64; 4]>>,
    /// Length of each tick's estimate `q_hat`: the controller's
    /// [`model_dof`](puj_core::control::TaskSpaceController::model_dof) (4n for the PUJ model,
    /// 3n for the PCC baseline). Default `None`: 4n.
    pub q_hat_len: Option<usize>,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            flush_interval_s: 0.05,
            truth: false,
            start_pressures: None,
            q_hat_len: None,
        }
    }
}

/// Bytes before a record in the hand-over buffer: kind u8 (0 tick, 1 event), length u32,
/// log time u64.
const ENTRY_HEADER: usize = 13;
const KIND_TICK: u8 = 0;
const KIND_EVENT: u8 = 1;
/// Initial capacity of each hand-over buffer (bytes): half a flush interval of ticks at
/// several kHz, so the buffers do not grow in normal runs.
const HANDOVER_CAPACITY: usize = 1 << 18;
/// Most bytes waiting for the writer thread before records are refused (a stalled disk).
const MAX_HANDOVER: usize = 64 << 20;

/// What the loop and the writer thread share.
struct Shared {
    /// Records handed over by the loop, framed as `ENTRY_HEADER` + message.
    front: Mutex<Vec<u8>>,
    /// Set by the writer thread when a write failed; the message is in `error`.
    failed: AtomicBool,
    error: Mutex<Option<String>>,
}

enum Command {
    Flush(mpsc::Sender<()>),
    Finish,
}

/// Writes a run's recording: see the [module documentation](crate::record).
///
/// The loop's side of a tick is an encode into a reused buffer and one copy into a hand-over
/// buffer under an uncontended lock (no allocation, no system call). A writer thread owns the
/// MCAP writer: every half flush interval it swaps the hand-over buffer for its own, writes the
/// records as one chunk and flushes the file to the OS. Dropping the recorder finishes the file
/// (summary and footer; errors then are ignored — call [`Recorder::finish`] to see them).
pub struct Recorder<W: Write + Send + 'static = BufWriter<File>> {
    layout: TickLayout,
    buf: Vec<u8>,
    event_buf: Vec<u8>,
    shared: Arc<Shared>,
    commands: Option<mpsc::Sender<Command>>,
    thread: Option<std::thread::JoinHandle<std::result::Result<W, String>>>,
    path: String,
}

impl Recorder<BufWriter<File>> {
    /// Creates (truncates) the file at `path` and writes the header, the configuration text and
    /// the channels.
    pub fn create(
        path: impl AsRef<Path>,
        n_segments: usize,
        config_text: &str,
        options: RecorderOptions,
    ) -> Result<Self> {
        let p = path.as_ref();
        let name = p.display().to_string();
        let file = File::create(p).map_err(|e| mcap_error(&name, e))?;
        Self::with_name(
            BufWriter::with_capacity(1 << 16, file),
            name,
            n_segments,
            config_text,
            options,
        )
    }
}

impl<W: Write + Send + 'static> Recorder<W> {
    /// A recorder writing to `writer` (a file, a pipe, a buffer).
    pub fn new(
        writer: W,
        n_segments: usize,
        config_text: &str,
        options: RecorderOptions,
    ) -> Result<Self> {
        Self::with_name(writer, "<writer>".into(), n_segments, config_text, options)
    }

    fn with_name(
        writer: W,
        path: String,
        n_segments: usize,
        config_text: &str,
        options: RecorderOptions,
    ) -> Result<Self> {
        let interval = options.flush_interval_s;
        if !(interval.is_finite() && interval > 0.0 && interval <= 0.1) {
            return Err(Error::Core(puj_core::Error::OutOfRange {
                argument: "flush_interval_s",
                index: String::new(),
                value: interval,
                min: 0.0,
                max: 0.1,
            }));
        }
        if n_segments == 0 || n_segments > u32::MAX as usize - 1 {
            return Err(Error::Core(puj_core::Error::OutOfRange {
                argument: "n_segments",
                index: String::new(),
                value: n_segments as f64,
                min: 1.0,
                max: (u32::MAX - 1) as f64,
            }));
        }
        let e = |err| mcap_error(&path, err);
        let q_hat_len = options.q_hat_len.unwrap_or(4 * n_segments);
        if q_hat_len == 0 || q_hat_len > 4 * n_segments {
            return Err(Error::Core(puj_core::Error::OutOfRange {
                argument: "q_hat_len",
                index: String::new(),
                value: q_hat_len as f64,
                min: 1.0,
                max: (4 * n_segments) as f64,
            }));
        }
        let layout = TickLayout::new(n_segments, options.truth, q_hat_len);
        let opts = mcap::WriteOptions::new()
            .compression(None)
            .profile("puj")
            .library(format!("puj {}", env!("CARGO_PKG_VERSION")))
            .disable_seeking(true)
            .chunk_size(None);
        let mut writer = opts.create(NoSeek::new(writer)).map_err(e)?;
        let layout_json = layout.to_json();
        let header = BTreeMap::from([
            ("format".to_owned(), FORMAT_NAME.to_owned()),
            ("version".to_owned(), LAYOUT_VERSION.to_string()),
            ("n_segments".to_owned(), n_segments.to_string()),
            ("truth".to_owned(), options.truth.to_string()),
            ("q_hat_len".to_owned(), q_hat_len.to_string()),
            ("tick_layout".to_owned(), layout_json.clone()),
            (
                "puj_version".to_owned(),
                env!("CARGO_PKG_VERSION").to_owned(),
            ),
            ("tick_topic".to_owned(), TICK_TOPIC.to_owned()),
            ("event_topic".to_owned(), EVENT_TOPIC.to_owned()),
        ]);
        writer
            .write_metadata(&Metadata {
                name: HEADER_METADATA.into(),
                metadata: header,
            })
            .map_err(e)?;
        writer
            .write_metadata(&Metadata {
                name: CONFIG_METADATA.into(),
                metadata: {
                    let mut m = BTreeMap::from([("toml".to_owned(), config_text.to_owned())]);
                    if let Some(p) = &options.start_pressures {
                        m.insert(
                            "start_pressures_pa".to_owned(),
                            serde_json::to_string(p).map_err(|err| mcap_error(&path, err))?,
                        );
                    }
                    m
                },
            })
            .map_err(e)?;
        let tick_schema = writer
            .add_schema(TICK_SCHEMA, SCHEMA_ENCODING, layout_json.as_bytes())
            .map_err(e)?;
        let event_schema = writer
            .add_schema(
                EVENT_SCHEMA,
                SCHEMA_ENCODING,
                event_layout_json().as_bytes(),
            )
            .map_err(e)?;
        let tick_channel = writer
            .add_channel(tick_schema, TICK_TOPIC, MESSAGE_ENCODING, &BTreeMap::new())
            .map_err(e)?;
        let event_channel = writer
            .add_channel(
                event_schema,
                EVENT_TOPIC,
                MESSAGE_ENCODING,
                &BTreeMap::new(),
            )
            .map_err(e)?;
        let standard = StandardMcap::add(&mut writer, &layout).map_err(e)?;
        // Schemas and channels go out with the first chunk, so the file is readable from here.
        writer.flush().map_err(e)?;
        let shared = Arc::new(Shared {
            front: Mutex::new(Vec::with_capacity(HANDOVER_CAPACITY)),
            failed: AtomicBool::new(false),
            error: Mutex::new(None),
        });
        let (tx, rx) = mpsc::channel();
        let worker = Worker {
            writer,
            channels: [tick_channel, event_channel],
            standard,
            shared: shared.clone(),
            wake: Duration::from_secs_f64(interval / 2.0),
        };
        let thread = std::thread::Builder::new()
            .name("puj-recorder".into())
            .spawn(move || worker.run(rx))
            .map_err(|err| mcap_error(&path, err))?;
        let mut buf = vec![0; ENTRY_HEADER + layout.size];
        buf[0] = KIND_TICK;
        buf[1..5].copy_from_slice(&(layout.size as u32).to_le_bytes());
        Ok(Self {
            buf,
            layout,
            event_buf: Vec::with_capacity(256),
            shared,
            commands: Some(tx),
            thread: Some(thread),
            path,
        })
    }

    /// The tick layout of this recording.
    pub fn layout(&self) -> &TickLayout {
        &self.layout
    }

    fn check_failed(&self) -> Result<()> {
        if self.shared.failed.load(Ordering::Acquire) {
            let message = lock(&self.shared.error)
                .clone()
                .unwrap_or_else(|| "the writer thread stopped".into());
            return Err(mcap_error(&self.path, message));
        }
        Ok(())
    }

    fn hand_over(&self, entry: &[u8]) -> Result<()> {
        let mut front = lock(&self.shared.front);
        if front.len() + entry.len() > MAX_HANDOVER {
            return Err(mcap_error(
                &self.path,
                format!(
                    "the writer thread falls behind: {} bytes wait to be written (limit {MAX_HANDOVER})",
                    front.len()
                ),
            ));
        }
        front.extend_from_slice(entry);
        Ok(())
    }

    /// Hands one tick to the writer thread. Shapes are checked (n + 1 frames and flags, n
    /// commands; truth only when the recorder has it); an error of the writer thread is
    /// reported here.
    pub fn record_tick(&mut self, rec: &TickRecord) -> Result<()> {
        self.check_failed()?;
        check_shape(&self.layout, rec).map_err(|e| match e {
            Error::Recording { message, .. } => mcap_error(&self.path, message),
            e => e,
        })?;
        self.buf[5..ENTRY_HEADER].copy_from_slice(&log_time_ns(rec.now_s).to_le_bytes());
        encode_tick(&self.layout, rec, &mut self.buf[ENTRY_HEADER..]);
        self.hand_over(&self.buf)
    }

    /// Hands one event to the writer thread (not for the per-tick path: it copies the text).
    pub fn record_event(&mut self, ev: &EventRecord) -> Result<()> {
        self.check_failed()?;
        let mut entry = std::mem::take(&mut self.event_buf);
        encode_event(ev, &mut entry);
        let len = (entry.len() as u32).to_le_bytes();
        let mut head = [0u8; ENTRY_HEADER];
        head[0] = KIND_EVENT;
        head[1..5].copy_from_slice(&len);
        head[5..].copy_from_slice(&log_time_ns(ev.now_s).to_le_bytes());
        entry.splice(0..0, head);
        let r = self.hand_over(&entry);
        self.event_buf = entry;
        r
    }

    /// Writes everything recorded so far as a chunk and flushes the file; blocks until done.
    pub fn flush(&mut self) -> Result<()> {
        self.check_failed()?;
        let (ack, done) = mpsc::channel();
        let sent = self
            .commands
            .as_ref()
            .is_some_and(|c| c.send(Command::Flush(ack)).is_ok());
        if !sent || done.recv().is_err() {
            self.check_failed()?;
            return Err(mcap_error(&self.path, "the writer thread stopped"));
        }
        self.check_failed()
    }

    /// Writes the last records, the summary and the footer, flushes and returns the writer.
    pub fn finish(mut self) -> Result<W> {
        if let Some(c) = self.commands.take() {
            let _ = c.send(Command::Finish);
        }
        let thread = self
            .thread
            .take()
            .expect("the thread is joined only here or on drop");
        match thread.join() {
            Ok(r) => r.map_err(|m| mcap_error(&self.path, m)),
            Err(_) => Err(mcap_error(&self.path, "the writer thread panicked")),
        }
    }
}

impl<W: Write + Send + 'static> Drop for Recorder<W> {
    fn drop(&mut self) {
        if let Some(c) = self.commands.take() {
            let _ = c.send(Command::Finish);
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// An error with its sources: `outer: inner: …`.
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut source = e.source();
    while let Some(inner) = source {
        s.push_str(": ");
        s.push_str(&inner.to_string());
        source = inner.source();
    }
    s
}

/// Records a failure of the writer thread for the loop to report.
fn fail(shared: &Shared, message: String) -> String {
    *lock(&shared.error) = Some(message.clone());
    shared.failed.store(true, Ordering::Release);
    message
}

/// The writer thread: owns the MCAP writer.
struct Worker<W: Write> {
    writer: mcap::Writer<NoSeek<W>>,
    channels: [u16; 2],
    /// The standard channels, written beside each puj message.
    standard: StandardMcap,
    shared: Arc<Shared>,
    wake: Duration,
}

impl<W: Write> Worker<W> {
    fn run(mut self, commands: mpsc::Receiver<Command>) -> std::result::Result<W, String> {
        if let Err(m) = self.serve(&commands) {
            return Err(fail(&self.shared, m));
        }
        let shared = self.shared.clone();
        let mut inner = self.writer.into_inner().into_inner();
        inner.flush().map_err(|e| fail(&shared, e.to_string()))?;
        Ok(inner)
    }

    fn serve(&mut self, commands: &mpsc::Receiver<Command>) -> std::result::Result<(), String> {
        let mut back = Vec::with_capacity(HANDOVER_CAPACITY);
        let mut sequence = 0u32;
        loop {
            let command = commands.recv_timeout(self.wake);
            match self.step(&command, &mut back, &mut sequence) {
                Ok(false) => {}
                Ok(true) => return Ok(()),
                // Record the failure while `command` (a flush's acknowledgement channel) is
                // still alive, so that the waiting loop finds the cause when it wakes.
                Err(m) => {
                    let m = fail(&self.shared, m);
                    drop(command);
                    return Err(m);
                }
            }
        }
    }

    /// Writes what was handed over and serves `command`; `Ok(true)` once the file is finished.
    fn step(
        &mut self,
        command: &std::result::Result<Command, mpsc::RecvTimeoutError>,
        back: &mut Vec<u8>,
        sequence: &mut u32,
    ) -> std::result::Result<bool, String> {
        std::mem::swap(&mut *lock(&self.shared.front), back);
        let wrote = !back.is_empty();
        self.write_entries(back, sequence)?;
        back.clear();
        match command {
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if wrote {
                    self.writer.flush().map_err(|e| chain(&e))?;
                }
                Ok(false)
            }
            Ok(Command::Flush(ack)) => {
                self.writer.flush().map_err(|e| chain(&e))?;
                let _ = ack.send(());
                Ok(false)
            }
            Ok(Command::Finish) | Err(mpsc::RecvTimeoutError::Disconnected) => {
                self.writer.finish().map_err(|e| chain(&e))?;
                Ok(true)
            }
        }
    }

    fn write_entries(
        &mut self,
        mut entries: &[u8],
        sequence: &mut u32,
    ) -> std::result::Result<(), String> {
        while entries.len() >= ENTRY_HEADER {
            let kind = entries[0];
            let len = u32::from_le_bytes(entries[1..5].try_into().expect("4 bytes")) as usize;
            let log_time = u64::from_le_bytes(entries[5..13].try_into().expect("8 bytes"));
            let data = &entries[ENTRY_HEADER..ENTRY_HEADER + len];
            let header = MessageHeader {
                channel_id: self.channels[(kind == KIND_EVENT) as usize],
                sequence: *sequence,
                log_time,
                publish_time: log_time,
            };
            *sequence = sequence.wrapping_add(1);
            self.writer
                .write_to_known_channel(&header, data)
                .map_err(|e| chain(&e))?;
            self.standard
                .write(&mut self.writer, kind == KIND_EVENT, data, log_time)?;
            entries = &entries[ENTRY_HEADER + len..];
        }
        Ok(())
    }
}
