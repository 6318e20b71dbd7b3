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
//! A lost connection makes `write` fail naming the device and what happened:
//! [`Error::Disconnected`] "refused", "reset by the peer" or "closed by the peer",
//! [`Error::Timeout`] with the seconds waited, or a reply that is no Modbus TCP frame; the next
//! `vent` reconnects once to write the zeros.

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

/// What went wrong with a connection, from an I/O error of connecting (`request` `None`) or
/// of the request named `request`, said as what happened: refused, reset or closed by the
/// peer (`Error::Disconnected`), no answer within `timeout` (`Error::Timeout`), or a reply that
/// is no Modbus TCP frame.
///
/// `tokio-modbus` reports the end of the stream (the peer closed, e.g. a killed server) with
/// `io::Error::last_os_error()`, the calling thread's stale errno, whatever that is
/// ("Inappropriate ioctl for device", "Operation now in progress", even EAGAIN): a raw OS error
/// of a request whose kind is none of a lost connection's is that end of the stream.
fn io_error(device: &str, timeout: Duration, request: Option<&str>, e: std::io::Error) -> Error {
    use std::io::ErrorKind as K;
    let disconnected = |message: String| Error::Disconnected {
        device: device.to_owned(),
        message,
    };
    let raw = e.raw_os_error().is_some();
    match (e.kind(), request) {
        (K::TimedOut, _) => Error::Timeout {
            device: device.to_owned(),
            timeout_s: timeout.as_secs_f64(),
        },
        (K::ConnectionRefused, _) => disconnected("refused".into()),
        (K::ConnectionReset | K::ConnectionAborted, _) => disconnected("reset by the peer".into()),
        (K::BrokenPipe | K::UnexpectedEof | K::NotConnected, _) => {
            disconnected("closed by the peer".into())
        }
        (K::HostUnreachable | K::NetworkUnreachable | K::NetworkDown, _) => {
            disconnected(e.to_string())
        }
        (K::InvalidData, Some(what)) => Error::device(
            device,
            format!("undecodable reply to the {what} (not Modbus TCP): {e}"),
        ),
        (_, Some(_)) if raw => disconnected("closed by the peer".into()),
        (_, Some(what)) => disconnected(format!("{what}: {e}")),
        (_, None) => disconnected(format!("connecting: {e}")),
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
        .map_err(|e| io_error(&self.device, self.connect_timeout, None, e))?;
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

    /// The error of a request (`what`) that failed in transport or protocol.
    fn transport(&self, what: &str, e: tokio_modbus::Error) -> Error {
        match e {
            tokio_modbus::Error::Transport(io) => {
                io_error(&self.device, self.timeout, Some(what), io)
            }
            tokio_modbus::Error::Protocol(p) => {
                Error::device(&self.device, format!("unexpected reply to the {what}: {p}"))
            }
        }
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
                Err(self.transport("FC16 write", e))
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
                return Err(self.transport("FC4 read", e));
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

#[cfg(test)]
mod tests {
    use std::io::Read;
    use std::net::TcpListener;
    use std::thread::JoinHandle;

    use super::*;

    fn config(port: u16) -> Config {
        Config::paper_arm()
            .merged(&format!(
                "[valves]\nbackend = \"modbus_tcp\"\ntimeout_s = 0.3\nconnect_timeout_s = 0.5\n\
                 [valves.modbus]\nport = {port}\n"
            ))
            .unwrap()
    }

    /// A listener on 127.0.0.1 whose one connection `serve` handles.
    fn peer(serve: impl FnOnce(std::net::TcpStream) + Send + 'static) -> (u16, JoinHandle<()>) {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = l.local_addr().unwrap().port();
        let t = std::thread::spawn(move || {
            if let Ok((s, _)) = l.accept() {
                serve(s);
            }
        });
        (port, t)
    }

    /// Reads one Modbus TCP request (the MBAP header's length says how much follows it).
    fn read_request(s: &mut std::net::TcpStream) {
        let mut head = [0u8; 6];
        s.read_exact(&mut head).unwrap();
        let mut rest = vec![0u8; usize::from(u16::from_be_bytes([head[4], head[5]]))];
        s.read_exact(&mut rest).unwrap();
    }

    fn write_error(port: u16) -> Error {
        let mut sink = ModbusSink::open(&config(port)).unwrap();
        sink.write(&[[1.0e5; 4]; 4]).unwrap_err()
    }

    #[test]
    fn no_listener_is_refused() {
        let port = TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let e = ModbusSink::open(&config(port)).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("modbus 127.0.0.1:{port}: connection lost: refused")
        );
        assert!(matches!(e, Error::Disconnected { .. }), "{e:?}");
    }

    /// A peer that reads the request and closes: the end of the stream is "closed by the
    /// peer", not the stale errno `tokio-modbus` hands over for it.
    #[test]
    fn peer_that_closes_after_the_request_is_closed_by_the_peer() {
        let (port, t) = peer(|mut s| read_request(&mut s));
        let e = write_error(port);
        t.join().unwrap();
        assert_eq!(
            e.to_string(),
            format!("modbus 127.0.0.1:{port}: connection lost: closed by the peer")
        );
    }

    /// A peer that accepts and closes at once (the request unread: a reset, or the end of the
    /// stream first) is reset or closed, never an OS error text.
    #[test]
    fn peer_that_accepts_and_closes_is_reset_or_closed() {
        let (port, t) = peer(drop);
        let mut sink = ModbusSink::open(&config(port)).unwrap();
        t.join().unwrap();
        std::thread::sleep(Duration::from_millis(20));
        let e = sink.write(&[[1.0e5; 4]; 4]).unwrap_err();
        let text = e.to_string();
        let prefix = format!("modbus 127.0.0.1:{port}: connection lost: ");
        assert!(
            text == prefix.clone() + "reset by the peer" || text == prefix + "closed by the peer",
            "{text}"
        );
        // The vent reconnects, and is refused: nothing listens any more.
        let e = sink.vent().unwrap_err();
        assert!(e.to_string().ends_with("connection lost: refused"), "{e}");
    }

    /// A peer that accepts and never answers is a timeout after `valves.timeout_s`.
    #[test]
    fn peer_that_never_answers_is_a_timeout_with_the_seconds() {
        let (done, wait) = std::sync::mpsc::channel::<()>();
        let (port, t) = peer(move |_s| {
            let _ = wait.recv_timeout(Duration::from_secs(5));
        });
        let t0 = std::time::Instant::now();
        let e = write_error(port);
        let elapsed = t0.elapsed().as_secs_f64();
        done.send(()).unwrap();
        t.join().unwrap();
        assert_eq!(
            e.to_string(),
            format!("modbus 127.0.0.1:{port}: no answer within 0.3 s")
        );
        assert!((0.25..2.0).contains(&elapsed), "{elapsed} s");
    }

    /// A peer that answers with bytes that are no Modbus TCP frame is named so.
    #[test]
    fn garbage_reply_is_undecodable() {
        let (port, t) = peer(|mut s| {
            read_request(&mut s);
            use std::io::Write;
            s.write_all(&[0xde, 0xad, 0xbe, 0xef, 0, 6, 1, 16, 0, 0, 0, 16])
                .unwrap();
            std::thread::sleep(Duration::from_millis(200));
        });
        let e = write_error(port);
        t.join().unwrap();
        assert!(
            e.to_string().starts_with(&format!(
                "modbus 127.0.0.1:{port}: undecodable reply to the FC16 write (not Modbus TCP): "
            )),
            "{e}"
        );
    }
}
