//! Modbus TCP valve terminals (`backend = "modbus_tcp"`): one FC16 write of the whole output
//! block per tick, then, where the register map has them and `read_back` is on, one FC4 read of
//! the actual pressures. Synchronous (`tokio-modbus`'s blocking client on its own
//! single-threaded runtime): every request is bounded by `valves.timeout_s`.
//!
//! Slot-structured maps (a Festo VTEM) get a control word per slot: the pressure-regulation app
//! id and the enable bits, plus the acknowledge bits for one cycle after the read-back reported
//! the slot's error bits. Dropping the sink vents and then deactivates the slots (control
//! words 0).
//!
//! A lost connection (refused, reset, timed out) makes `write` fail with
//! [`Error::Disconnected`] or [`Error::Timeout`] naming the device; the next `vent` reconnects
//! once to write the zeros.

use std::net::{SocketAddr, ToSocketAddrs};
use std::time::Duration;

use puj_core::Config;
use puj_core::config::valves::RegisterMap;
use tokio_modbus::client::sync::{self, Reader, Writer};
use tokio_modbus::{ExceptionCode, Slave};

use super::ChannelMap;
use puj_io::device::Sink;
use puj_io::error::{Error, Result};

/// A Modbus TCP valve terminal.
pub struct ModbusSink {
    device: String,
    addr: SocketAddr,
    unit: u8,
    timeout: Duration,
    connect_timeout: Duration,
    ctx: Option<sync::Context>,
    map: RegisterMap,
    channels: ChannelMap,
    values: Vec<u16>,
    block: Vec<u16>,
    read_back: bool,
    raw_actual: Vec<u16>,
    actual: Vec<[f64; 4]>,
    has_actual: bool,
    acknowledge: Vec<bool>,
    requests: u64,
}

impl std::fmt::Debug for ModbusSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModbusSink")
            .field("device", &self.device)
            .field("connected", &self.ctx.is_some())
            .field("requests", &self.requests)
            .finish()
    }
}

fn io_error(device: &str, timeout: Duration, e: std::io::Error) -> Error {
    if e.kind() == std::io::ErrorKind::TimedOut {
        Error::Timeout {
            device: device.to_owned(),
            timeout_s: timeout.as_secs_f64(),
        }
    } else {
        Error::Disconnected {
            device: device.to_owned(),
            message: e.to_string(),
        }
    }
}

impl ModbusSink {
    /// Connects to the terminal of `config.valves.modbus` (validated config).
    pub fn open(config: &Config) -> Result<Self> {
        let v = &config.valves;
        let m = &v.modbus;
        let device = format!("modbus {}:{}", m.address, m.port);
        let addr = (m.address.as_str(), m.port)
            .to_socket_addrs()
            .map_err(|e| Error::device(&device, format!("cannot resolve the address: {e}")))?
            .next()
            .ok_or_else(|| Error::device(&device, "the address resolves to nothing"))?;
        let map = m.register_map()?;
        let channels = ChannelMap::new(config, map.channel_count())?;
        let slots = map.slots.as_ref().map_or(0, |s| usize::from(s.count));
        let mut sink = Self {
            device,
            addr,
            unit: m.unit_id,
            timeout: Duration::from_secs_f64(v.timeout_s),
            connect_timeout: Duration::from_secs_f64(v.connect_timeout_s),
            ctx: None,
            values: vec![0; map.channel_count()],
            block: vec![0; usize::from(map.register_count)],
            read_back: m.read_back && map.read_back_count() > 0,
            raw_actual: Vec::new(),
            actual: Vec::new(),
            has_actual: false,
            acknowledge: vec![true; slots],
            requests: 0,
            map,
            channels,
        };
        sink.connect()?;
        Ok(sink)
    }

    /// The device's name in errors (`"modbus 10.0.0.5:502"`).
    pub fn device(&self) -> &str {
        &self.device
    }

    /// Requests sent so far.
    pub fn requests(&self) -> u64 {
        self.requests
    }

    /// The raw output block of the last write (device units, control words included).
    pub fn block(&self) -> &[u16] {
        &self.block
    }

    fn connect(&mut self) -> Result<()> {
        self.ctx = None;
        let mut ctx = sync::tcp::connect_slave_with_timeout(
            self.addr,
            Slave(self.unit),
            Some(self.connect_timeout),
        )
        .map_err(|e| io_error(&self.device, self.connect_timeout, e))?;
        ctx.set_timeout(self.timeout);
        self.ctx = Some(ctx);
        // A fresh connection acknowledges pending slot errors once.
        self.acknowledge.iter_mut().for_each(|a| *a = true);
        Ok(())
    }

    fn exception(&self, what: &str, e: ExceptionCode) -> Error {
        Error::device(
            &self.device,
            format!("{what} answered with exception {e:?}"),
        )
    }

    /// Fills the output block from `self.values`, with control words `enabled` or 0.
    fn fill_block(&mut self, enabled: bool) {
        self.block.fill(0);
        for c in 0..self.values.len() {
            self.block[self.map.setpoint_offset(c)] = self.values[c];
        }
        if let Some(s) = &self.map.slots {
            for (i, ack) in self.acknowledge.iter_mut().enumerate() {
                let mut w = 0u16;
                if enabled {
                    w = (s.app_id << s.app_id_shift) | s.enable_mask;
                    if *ack {
                        w |= s.acknowledge_mask;
                        *ack = false;
                    }
                }
                self.block[i * usize::from(s.stride) + usize::from(s.control_offset)] = w;
            }
        }
    }

    /// Sends the output block; a transport failure drops the connection.
    fn send(&mut self) -> Result<()> {
        let Some(ctx) = self.ctx.as_mut() else {
            return Err(Error::Disconnected {
                device: self.device.clone(),
                message: "not connected since an earlier failure (vent reconnects)".into(),
            });
        };
        self.requests += 1;
        match ctx.write_multiple_registers(self.map.setpoint_start, &self.block) {
            Ok(Ok(())) => Ok(()),
            Ok(Err(code)) => Err(self.exception("FC16 write", code)),
            Err(e) => {
                self.ctx = None;
                Err(match e {
                    tokio_modbus::Error::Transport(io) => io_error(&self.device, self.timeout, io),
                    other => Error::device(&self.device, other.to_string()),
                })
            }
        }
    }

    fn read_actual(&mut self) -> Result<()> {
        let (Some(start), Some(ctx)) = (self.map.actual_start, self.ctx.as_mut()) else {
            return Ok(());
        };
        let count = self.map.read_back_count() as u16;
        self.requests += 1;
        let regs = match ctx.read_input_registers(start, count) {
            Ok(Ok(r)) => r,
            Ok(Err(code)) => return Err(self.exception("FC4 read", code)),
            Err(e) => {
                self.ctx = None;
                return Err(match e {
                    tokio_modbus::Error::Transport(io) => io_error(&self.device, self.timeout, io),
                    other => Error::device(&self.device, other.to_string()),
                });
            }
        };
        if regs.len() != usize::from(count) {
            return Err(Error::device(
                &self.device,
                format!("FC4 read returned {} registers, asked {count}", regs.len()),
            ));
        }
        self.raw_actual = regs;
        if let Some(s) = &self.map.slots
            && let Some(so) = s.status_offset
        {
            for (i, ack) in self.acknowledge.iter_mut().enumerate() {
                let st = self.raw_actual[i * usize::from(s.stride) + usize::from(so)];
                *ack |= st & s.status_error_mask != 0;
            }
        }
        let (raw, map) = (&self.raw_actual, &self.map);
        self.channels
            .decode(|c| map.actual_offset(c).map(|o| raw[o]), &mut self.actual);
        self.has_actual = true;
        Ok(())
    }

    fn write_zeros(&mut self, enabled: bool) -> Result<()> {
        let zero = self.channels.device_value(0.0);
        self.values.fill(zero);
        self.fill_block(enabled);
        self.send()
    }
}

impl Sink for ModbusSink {
    fn write(&mut self, pressures: &[[f64; 4]]) -> Result<()> {
        self.channels.encode(pressures, &mut self.values)?;
        self.fill_block(true);
        self.send()?;
        if self.read_back {
            self.read_actual()?;
        }
        Ok(())
    }

    /// Writes 0 Pa to every channel (slots stay enabled so that the terminal exhausts); if the
    /// connection is gone or the write fails, reconnects once and tries again.
    fn vent(&mut self) -> Result<()> {
        if self.ctx.is_some() && self.write_zeros(true).is_ok() {
            return Ok(());
        }
        self.connect()?;
        self.write_zeros(true)
    }

    fn actual(&self) -> Option<&[[f64; 4]]> {
        self.has_actual.then_some(self.actual.as_slice())
    }
}

impl Drop for ModbusSink {
    /// Vents, then deactivates the slots (control words 0), on a live connection only.
    fn drop(&mut self) {
        if self.ctx.is_some() && self.write_zeros(true).is_ok() && self.map.slots.is_some() {
            let _ = self.write_zeros(false);
        }
    }
}
