//! The reader: a recording read back front to back, complete or cut.

use std::collections::BTreeMap;
use std::path::Path;

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::codec::{decode_event, decode_tick};
use super::{
    CONFIG_METADATA, EVENT_TOPIC, EventRecord, FORMAT_NAME, HEADER_METADATA, LAYOUT_VERSION,
    TICK_TOPIC, TickLayout, TickRecord, mcap_error,
};
use crate::{Error, Result};

/// A recording read back: the header, the configuration text, the ticks and events in file
/// order. Reads complete files and files cut anywhere (killed writers): every chunk before the
/// cut comes back; a chunk cut in the middle is lost whole. A file that ends with its summary
/// and footer was finished, so it is not cut: every chunk's CRC must match, and a corrupt chunk
/// is an error naming it (index and byte offset).
///
/// The ticks are kept as their raw messages (one buffer, fixed stride) and decoded on access:
/// [`Recording::tick_into`] decodes into a caller's [`TickRecord`] without allocating.
#[derive(Debug, Clone)]
pub struct Recording {
    /// Number of segments `n`.
    pub n_segments: usize,
    /// Layout version of the file.
    pub version: u32,
    /// The configuration text (TOML) of the run.
    pub config_text: String,
    /// The pressures the valves held at the start (`n × [p1..p4]` Pa), if recorded.
    pub start_pressures: Option<Vec<[f64; 4]>>,
    /// The header metadata, as written (`format`, `version`, `n_segments`, `tick_layout`, …).
    pub header: BTreeMap<String, String>,
    /// The tick layout.
    pub layout: TickLayout,
    /// The events, in file order.
    pub events: Vec<EventRecord>,
    /// Whether the file ended with its footer and end magic (not cut).
    pub complete: bool,
    /// Why reading stopped early, for a file that is not complete.
    pub stop_reason: Option<String>,
    ticks: Vec<u8>,
}

impl Recording {
    /// Reads the recording at `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let p = path.as_ref();
        let name = p.display().to_string();
        let bytes = std::fs::read(p).map_err(|e| mcap_error(&name, e))?;
        Self::from_bytes(&bytes).map_err(|e| match e {
            Error::Recording { message, .. } => Error::Recording {
                path: name,
                message,
            },
            e => e,
        })
    }

    /// Reads a recording from its bytes (possibly cut; a file with its footer must be whole).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let bad = |message: String| Error::Recording {
            path: "<bytes>".into(),
            message,
        };
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_prevalidate_chunk_crcs(true)
                .with_validate_data_section_crc(true)
                .with_validate_summary_section_crc(true)
                .with_record_length_limit(bytes.len().max(1 << 16)),
        );
        let mut pos = 0usize;
        let mut header: Option<BTreeMap<String, String>> = None;
        let mut layout: Option<TickLayout> = None;
        let mut config_text: Option<String> = None;
        let mut start_pressures: Option<Vec<[f64; 4]>> = None;
        let mut channels: BTreeMap<u16, String> = BTreeMap::new();
        let mut ticks: Vec<u8> = Vec::new();
        let mut events = Vec::new();
        let mut complete = false;
        let mut stop_reason = None;
        loop {
            let event = match reader.next_event() {
                None => {
                    complete = true;
                    break;
                }
                Some(Err(e)) => {
                    stop_reason = Some(if pos >= bytes.len() {
                        format!("cut at byte {pos}: {e}")
                    } else {
                        format!("at byte {pos}: {e}")
                    });
                    break;
                }
                Some(Ok(event)) => event,
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let k = need.min(bytes.len() - pos);
                    reader.insert(k).copy_from_slice(&bytes[pos..pos + k]);
                    reader.notify_read(k);
                    pos += k;
                }
                LinearReadEvent::Record { opcode, data } => {
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(r) => r,
                        Err(e) => {
                            stop_reason = Some(format!("bad record before byte {pos}: {e}"));
                            break;
                        }
                    };
                    match record {
                        Record::Metadata(m) if m.name == HEADER_METADATA => {
                            let l = parse_header(&m.metadata).map_err(bad)?;
                            layout = Some(l);
                            header = Some(m.metadata);
                        }
                        Record::Metadata(m) if m.name == CONFIG_METADATA => {
                            config_text = m.metadata.get("toml").cloned();
                            start_pressures = m
                                .metadata
                                .get("start_pressures_pa")
                                .and_then(|j| serde_json::from_str(j).ok());
                        }
                        Record::Channel(c) => {
                            channels.insert(c.id, c.topic);
                        }
                        Record::Message { header: h, data } => {
                            let Some(l) = &layout else {
                                return Err(bad(format!(
                                    "message before the {HEADER_METADATA} header"
                                )));
                            };
                            match channels.get(&h.channel_id).map(String::as_str) {
                                Some(TICK_TOPIC) => {
                                    check_tick_message(l, &data).map_err(|m| {
                                        bad(format!("tick {}: {m}", ticks.len() / l.size))
                                    })?;
                                    ticks.extend_from_slice(&data);
                                }
                                Some(EVENT_TOPIC) => {
                                    events.push(decode_event(&data).map_err(|m| {
                                        bad(format!("event {}: {m}", events.len()))
                                    })?);
                                }
                                _ => {}
                            }
                        }
                        _ => {}
                    }
                }
            }
        }
        if let Some(reason) = &stop_reason
            && has_summary(bytes)
        {
            return Err(bad(format!(
                "corrupt: {}, {reason}; the file has its summary and footer, so it was \
                 finished, not cut",
                where_in(bytes, pos)
            )));
        }
        let (Some(header), Some(layout)) = (header, layout) else {
            return Err(bad(format!(
                "not a puj recording: no {HEADER_METADATA} metadata in {} bytes{}",
                bytes.len(),
                stop_reason.map(|r| format!(" ({r})")).unwrap_or_default()
            )));
        };
        let Some(config_text) = config_text else {
            return Err(bad(format!(
                "no {CONFIG_METADATA} metadata with a `toml` entry in {} bytes",
                bytes.len()
            )));
        };
        Ok(Self {
            n_segments: layout.n_segments,
            version: layout.version,
            config_text,
            start_pressures,
            header,
            layout,
            events,
            complete,
            stop_reason,
            ticks,
        })
    }

    /// Number of ticks.
    pub fn len(&self) -> usize {
        self.ticks.len() / self.layout.size
    }

    /// Whether there are no ticks.
    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }

    /// Whether ticks carry true frames.
    pub fn has_truth(&self) -> bool {
        self.layout.truth
    }

    /// The raw message of tick `i` (`layout.size` bytes). Panics if `i >= len()`.
    pub fn raw_tick(&self, i: usize) -> &[u8] {
        let s = self.layout.size;
        &self.ticks[i * s..(i + 1) * s]
    }

    /// Decodes tick `i` into `out` (vectors resized to the recording's n; no allocation when
    /// `out` came from [`TickRecord::new`] with the same n and truth, and
    /// [`TickRecord::with_q_hat`] with the layout's `q_hat_len`). Panics if `i >= len()`.
    pub fn tick_into(&self, i: usize, out: &mut TickRecord) {
        decode_tick(&self.layout, self.raw_tick(i), out);
    }

    /// Tick `i`, decoded. Panics if `i >= len()`.
    pub fn tick(&self, i: usize) -> TickRecord {
        let mut out = TickRecord::new(self.n_segments, self.layout.truth);
        if let Some(q) = self.layout.q_hat_len {
            out = out.with_q_hat(q);
        }
        self.tick_into(i, &mut out);
        out
    }

    /// The ticks in order, each decoded into a new record (use [`Recording::tick_into`] to
    /// reuse one).
    pub fn ticks(&self) -> impl ExactSizeIterator<Item = TickRecord> + '_ {
        (0..self.len()).map(|i| self.tick(i))
    }
}

/// The MCAP magic, at both ends of a file.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
const OP_FOOTER: u8 = 0x02;
const OP_CHUNK: u8 = 0x06;

/// Whether `bytes` end with a footer record (opcode, length 20) and the end magic, and the
/// footer points at a summary section: a file the recorder finished.
fn has_summary(bytes: &[u8]) -> bool {
    let footer = 1 + 8 + 20;
    let Some(at) = bytes.len().checked_sub(footer + MAGIC.len()) else {
        return false;
    };
    let u64_at = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().expect("8 bytes"));
    bytes.len() >= 2 * MAGIC.len() + footer
        && &bytes[bytes.len() - MAGIC.len()..] == MAGIC
        && bytes[at] == OP_FOOTER
        && u64_at(at + 1) == 20
        && u64_at(at + 9) != 0
}

/// Names what holds byte `pos` (where reading stopped): the chunk whose records end there or
/// around it (walking the top-level records from the start magic), else the byte offset.
fn where_in(bytes: &[u8], pos: usize) -> String {
    let mut at = MAGIC.len();
    let mut index = 0usize;
    let mut found = None;
    while at + 9 <= bytes.len() && at < pos {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("8 bytes"));
        let end = (at as u64 + 9).saturating_add(len);
        if bytes[at] == OP_CHUNK {
            found = Some((index, at, end));
            index += 1;
        }
        if end > bytes.len() as u64 {
            break;
        }
        at = end as usize;
    }
    match found {
        Some((i, start, end)) if pos as u64 <= end => {
            format!("chunk {i} (bytes {start}..{end})")
        }
        _ => format!("the record before byte {pos}"),
    }
}

fn parse_header(m: &BTreeMap<String, String>) -> std::result::Result<TickLayout, String> {
    let get = |k: &str| {
        m.get(k)
            .ok_or_else(|| format!("{HEADER_METADATA} metadata has no `{k}`"))
    };
    let format = get("format")?;
    if format != FORMAT_NAME {
        return Err(format!("format {format:?}, expected {FORMAT_NAME:?}"));
    }
    let version: u32 = get("version")?
        .parse()
        .map_err(|e| format!("version: {e}"))?;
    if !(1..=LAYOUT_VERSION).contains(&version) {
        return Err(format!(
            "layout version {version}; this reader knows versions 1 to {LAYOUT_VERSION}"
        ));
    }
    let n: usize = get("n_segments")?
        .parse()
        .map_err(|e| format!("n_segments: {e}"))?;
    if n == 0 || n >= u32::MAX as usize {
        return Err(format!("n_segments = {n} is outside [1, {}]", u32::MAX - 1));
    }
    let truth: bool = get("truth")?.parse().map_err(|e| format!("truth: {e}"))?;
    let layout = if version == 1 {
        TickLayout::version_1(n, truth)
    } else {
        let q: usize = get("q_hat_len")?
            .parse()
            .map_err(|e| format!("q_hat_len: {e}"))?;
        if q == 0 || q > 4 * n {
            return Err(format!("q_hat_len = {q} is outside [1, {}]", 4 * n));
        }
        if version == 2 {
            TickLayout::version_2(n, truth, q)
        } else {
            TickLayout::new(n, truth, q)
        }
    };
    if get("tick_layout")? != &layout.to_json() {
        return Err(format!(
            "tick_layout differs from layout version {version} for n = {n} (truth = {truth})"
        ));
    }
    Ok(layout)
}

fn check_tick_message(layout: &TickLayout, data: &[u8]) -> std::result::Result<(), String> {
    if data.len() != layout.size {
        return Err(format!(
            "message of {} bytes, the layout has {}",
            data.len(),
            layout.size
        ));
    }
    let version = u32::from_le_bytes(data[0..4].try_into().expect("4 bytes"));
    let n = u32::from_le_bytes(data[4..8].try_into().expect("4 bytes"));
    if version != layout.version || n as usize != layout.n_segments {
        return Err(format!(
            "version {version}, n = {n}; the header says version {}, n = {}",
            layout.version, layout.n_segments
        ));
    }
    Ok(())
}
