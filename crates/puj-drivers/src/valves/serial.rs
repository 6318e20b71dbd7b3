//! A microcontroller on a serial port speaking puj's frame ([`super::frame`],
//! `docs/serial-protocol.md`), `backend = "serial"`: one set-point frame per `write`, then its
//! acknowledgement within `valves.timeout_s`. A missing ack is [`Error::Timeout`]; an ack with a
//! bad CRC, the wrong sequence number or a "not applied" status is [`Error::Device`]; both name
//! the port. `vent` sends zeros and reopens the port once if that fails.

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use puj_core::Config;
use serialport::{ClearBuffer, SerialPort};

use super::ChannelMap;
use super::frame::{self, Ack, Frame, status};
use puj_io::device::Sink;
use puj_io::error::{Error, Result};

/// The board behind a serial port.
pub struct SerialSink {
    device: String,
    path: String,
    baud: u32,
    timeout: Duration,
    vent_timeout_ms: u16,
    port: Option<Box<dyn SerialPort>>,
    channels: ChannelMap,
    values: Vec<u16>,
    seq: u16,
    tx: Vec<u8>,
    rx: Vec<u8>,
    gaps: u64,
    board_vents: u64,
}

impl std::fmt::Debug for SerialSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialSink")
            .field("device", &self.device)
            .field("seq", &self.seq)
            .finish()
    }
}

impl SerialSink {
    /// Opens `config.valves.serial.port` (validated config).
    pub fn open(config: &Config) -> Result<Self> {
        let v = &config.valves;
        let s = &v.serial;
        let n = v.channel_count(config.arm.segments)?;
        let mut sink = Self {
            device: format!("serial {}", s.port),
            path: s.port.clone(),
            baud: s.baud,
            timeout: Duration::from_secs_f64(v.timeout_s),
            vent_timeout_ms: (s.vent_timeout_s * 1000.0).round() as u16,
            port: None,
            channels: ChannelMap::new(config, n)?,
            values: vec![0; n],
            seq: 0,
            tx: Vec::with_capacity(frame::setpoints_len(n)),
            rx: Vec::with_capacity(64),
            gaps: 0,
            board_vents: 0,
        };
        sink.reopen()?;
        Ok(sink)
    }

    /// The device's name in errors (`"serial /dev/ttyACM0"`).
    pub fn device(&self) -> &str {
        &self.device
    }

    /// Sequence number of the last frame sent.
    pub fn seq(&self) -> u16 {
        self.seq
    }

    /// Acknowledgements that reported a sequence gap, and ones that reported the board's vent
    /// timeout had fired.
    pub fn board_reports(&self) -> (u64, u64) {
        (self.gaps, self.board_vents)
    }

    fn reopen(&mut self) -> Result<()> {
        self.port = None;
        let port = serialport::new(&self.path, self.baud)
            .timeout(self.timeout)
            .open()
            .map_err(|e| Error::Disconnected {
                device: self.device.clone(),
                message: e.to_string(),
            })?;
        self.port = Some(port);
        Ok(())
    }

    fn lost(&mut self, e: std::io::Error) -> Error {
        self.port = None;
        Error::Disconnected {
            device: self.device.clone(),
            message: e.to_string(),
        }
    }

    /// Sends `self.values` as the next frame and waits for its ack.
    fn transact(&mut self) -> Result<()> {
        let seq = self.seq.wrapping_add(1);
        self.tx.clear();
        frame::encode_setpoints(seq, self.vent_timeout_ms, &self.values, &mut self.tx);
        let Some(port) = self.port.as_mut() else {
            return Err(Error::Disconnected {
                device: self.device.clone(),
                message: "not open since an earlier failure (vent reopens)".into(),
            });
        };
        // Stale bytes (a late ack of an earlier frame) must not answer this one.
        let _ = port.clear(ClearBuffer::Input);
        self.rx.clear();
        if let Err(e) = port.write_all(&self.tx).and_then(|()| port.flush()) {
            return Err(self.lost(e));
        }
        self.seq = seq;
        let ack = self.read_ack()?;
        if ack.seq != seq {
            return Err(Error::device(
                &self.device,
                format!(
                    "acknowledgement for frame {} while waiting for {seq}",
                    ack.seq
                ),
            ));
        }
        if ack.status & (status::REJECTED | status::STALE) != 0 {
            return Err(Error::device(
                &self.device,
                format!(
                    "board did not apply frame {seq} (status {:#04x}: {})",
                    ack.status,
                    if ack.status & status::REJECTED != 0 {
                        "channel count differs from the board's"
                    } else {
                        "sequence number not newer than the last applied"
                    }
                ),
            ));
        }
        self.gaps += u64::from(ack.status & status::GAP != 0);
        self.board_vents += u64::from(ack.status & status::VENTED != 0);
        Ok(())
    }

    fn read_ack(&mut self) -> Result<Ack> {
        let deadline = Instant::now() + self.timeout;
        let mut chunk = [0u8; 64];
        loop {
            let (used, found) = frame::next_frame(&self.rx);
            self.rx.drain(..used);
            match found {
                Some(Ok(Frame::Ack(a))) => return Ok(a),
                Some(Ok(Frame::SetPoints(_))) => {
                    return Err(Error::device(
                        &self.device,
                        "received a set-point frame instead of an acknowledgement (echo on the line?)",
                    ));
                }
                Some(Err(e)) => {
                    return Err(Error::device(
                        &self.device,
                        format!("bad acknowledgement: {e}"),
                    ));
                }
                None => {}
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(Error::Timeout {
                    device: self.device.clone(),
                    timeout_s: self.timeout.as_secs_f64(),
                });
            }
            let Some(port) = self.port.as_mut() else {
                return Err(Error::Disconnected {
                    device: self.device.clone(),
                    message: "port closed while waiting for the acknowledgement".into(),
                });
            };
            let _ = port.set_timeout(left);
            match port.read(&mut chunk) {
                Ok(0) => {}
                Ok(k) => self.rx.extend_from_slice(&chunk[..k]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.lost(e)),
            }
        }
    }
}

impl Sink for SerialSink {
    fn write(&mut self, pressures: &[[f64; 4]]) -> Result<()> {
        self.channels.encode(pressures, &mut self.values)?;
        self.transact()
    }

    fn vent(&mut self) -> Result<()> {
        let zero = self.channels.device_value(0.0);
        self.values.fill(zero);
        if self.port.is_some() && self.transact().is_ok() {
            return Ok(());
        }
        self.reopen()?;
        self.transact()
    }
}

impl Drop for SerialSink {
    fn drop(&mut self) {
        if self.port.is_some() {
            let _ = self.vent();
        }
    }
}
