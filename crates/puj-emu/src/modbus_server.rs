//! A Modbus TCP server on 127.0.0.1 in a background thread: holding registers that clients
//! write (the valve set-points), input registers the owner fills (actual pressures). The
//! emulated arm stands behind it; tests use it as a terminal.
//!
//! Serves FC3 (read holding), FC4 (read input), FC6 (write single), FC16 (write multiple) and
//! FC23 (read/write multiple); other functions get `IllegalFunction`, addresses beyond the
//! register banks `IllegalDataAddress`. Any unit id is accepted.

use std::future::{Ready, ready};
use std::net::{Ipv4Addr, SocketAddr, TcpListener};
use std::sync::{Arc, Mutex, MutexGuard};

use tokio_modbus::server::Service;
use tokio_modbus::server::tcp::{Server, accept_tcp_connection};
use tokio_modbus::{ExceptionCode, Request, Response};

use puj_io::error::{Error, Result};
use puj_io::thread::{StoppableThread, lock};

#[derive(Debug, Default)]
struct Banks {
    holding: Vec<u16>,
    input: Vec<u16>,
    writes: u64,
}

#[derive(Debug, Clone)]
struct Registers(Arc<Mutex<Banks>>);

impl Registers {
    fn lock(&self) -> MutexGuard<'_, Banks> {
        lock(&self.0)
    }
}

fn range(
    len: usize,
    addr: u16,
    count: usize,
) -> std::result::Result<std::ops::Range<usize>, ExceptionCode> {
    let a = usize::from(addr);
    if count == 0 || a + count > len {
        Err(ExceptionCode::IllegalDataAddress)
    } else {
        Ok(a..a + count)
    }
}

impl Registers {
    fn answer(&self, req: Request<'static>) -> std::result::Result<Response, ExceptionCode> {
        let mut b = self.lock();
        match req {
            Request::ReadHoldingRegisters(a, n) => {
                let r = range(b.holding.len(), a, usize::from(n))?;
                Ok(Response::ReadHoldingRegisters(b.holding[r].to_vec()))
            }
            Request::ReadInputRegisters(a, n) => {
                let r = range(b.input.len(), a, usize::from(n))?;
                Ok(Response::ReadInputRegisters(b.input[r].to_vec()))
            }
            Request::WriteSingleRegister(a, v) => {
                let r = range(b.holding.len(), a, 1)?;
                b.holding[r.start] = v;
                b.writes += 1;
                Ok(Response::WriteSingleRegister(a, v))
            }
            Request::WriteMultipleRegisters(a, words) => {
                let r = range(b.holding.len(), a, words.len())?;
                b.holding[r].copy_from_slice(&words);
                b.writes += 1;
                Ok(Response::WriteMultipleRegisters(a, words.len() as u16))
            }
            Request::ReadWriteMultipleRegisters(ra, rn, wa, words) => {
                let w = range(b.holding.len(), wa, words.len())?;
                let r = range(b.holding.len(), ra, usize::from(rn))?;
                b.holding[w].copy_from_slice(&words);
                b.writes += 1;
                Ok(Response::ReadWriteMultipleRegisters(b.holding[r].to_vec()))
            }
            _ => Err(ExceptionCode::IllegalFunction),
        }
    }
}

impl Service for Registers {
    type Request = Request<'static>;
    type Response = Response;
    type Exception = ExceptionCode;
    type Future = Ready<std::result::Result<Response, ExceptionCode>>;

    fn call(&self, req: Self::Request) -> Self::Future {
        ready(self.answer(req))
    }
}

/// The pause after an accept() error before the server accepts again.
const ACCEPT_RETRY: std::time::Duration = std::time::Duration::from_millis(10);

/// A running server; [`ModbusServer::stop`] (or drop) ends it and closes its connections.
#[derive(Debug)]
pub struct ModbusServer {
    addr: SocketAddr,
    registers: Registers,
    thread: StoppableThread,
}

impl ModbusServer {
    /// Listens on `127.0.0.1:port` (0: a free port, see [`ModbusServer::local_addr`]) with
    /// `holding` holding and `input` input registers, all 0.
    pub fn start(port: u16, holding: usize, input: usize) -> Result<Self> {
        let device = format!("modbus server 127.0.0.1:{port}");
        let fail = |e: std::io::Error| Error::device(&device, e.to_string());
        let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, port)).map_err(fail)?;
        listener.set_nonblocking(true).map_err(fail)?;
        let addr = listener.local_addr().map_err(fail)?;
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .enable_time()
            .build()
            .map_err(fail)?;
        let registers = Registers(Arc::new(Mutex::new(Banks {
            holding: vec![0; holding],
            input: vec![0; input],
            writes: 0,
        })));
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let service = registers.clone();
        let thread = StoppableThread::spawn(format!("modbus-server-{}", addr.port()), move |_| {
            runtime.block_on(async move {
                let Ok(listener) = tokio::net::TcpListener::from_std(listener) else {
                    return;
                };
                let on_connected = |stream, peer| {
                    let service = service.clone();
                    async move {
                        accept_tcp_connection(stream, peer, |_| Ok(Some(service.clone())))
                    }
                };
                let server = Server::new(listener);
                let mut stopped = stopped;
                loop {
                    tokio::select! {
                        served = server.serve(&on_connected, |_| {}) => {
                            if served.is_ok() {
                                return;
                            }
                            // `serve` returns on any accept() error (too many open files, a
                            // connection reset before it was accepted), and its connections
                            // end with it. The listener stays: serve on after a pause, so that
                            // clients can connect again.
                            tokio::time::sleep(ACCEPT_RETRY).await;
                        }
                        _ = &mut stopped => return,
                    }
                }
            });
        })
        .map_err(fail)?
        .on_stop(move || {
            let _ = stop.send(());
        });
        Ok(Self {
            addr,
            registers,
            thread,
        })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The holding registers (what clients wrote).
    pub fn holding(&self) -> Vec<u16> {
        self.registers.lock().holding.clone()
    }

    /// Copies the holding registers into `out`, reusing its allocation (a per-tick reader).
    pub fn holding_into(&self, out: &mut Vec<u16>) {
        out.clone_from(&self.registers.lock().holding);
    }

    /// Write requests served so far.
    pub fn writes(&self) -> u64 {
        self.registers.lock().writes
    }

    /// Sets input registers from `start` on (what clients read with FC4).
    pub fn set_input(&self, start: usize, values: &[u16]) -> Result<()> {
        let mut b = self.registers.lock();
        let len = b.input.len();
        if start + values.len() > len {
            return Err(Error::device(
                format!("modbus server {}", self.addr),
                format!(
                    "input registers {start}..{} exceed the {len} registers",
                    start + values.len()
                ),
            ));
        }
        b.input[start..start + values.len()].copy_from_slice(values);
        Ok(())
    }

    /// Stops listening, closes every connection and joins the thread.
    pub fn stop(mut self) {
        self.thread.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use puj_core::Config;
    use puj_drivers::valves::modbus::ModbusSink;
    use puj_io::device::Sink;

    fn config(port: u16, extra: &str) -> Config {
        Config::paper_arm()
            .merged(&format!(
                "[valves]\nbackend = \"modbus_tcp\"\ntimeout_s = 0.5\n{extra}\n[valves.modbus]\nport = {port}\n"
            ))
            .unwrap()
    }

    #[test]
    fn sink_writes_through_the_server_and_reads_back() {
        let server = ModbusServer::start(0, 16, 16).unwrap();
        let port = server.local_addr().port();
        let mut sink = ModbusSink::open(&config(port, "")).unwrap();
        let mut p = vec![[0.0; 4]; 4];
        p[1] = [1.0e5, 2.0e5, 0.0, 1234.0];
        server.set_input(4, &[990, 1980, 0, 12]).unwrap();
        sink.write(&p).unwrap();
        let h = server.holding();
        assert_eq!(&h[4..8], &[1000, 2000, 0, 12]);
        assert!(h[..4].iter().chain(&h[8..]).all(|&v| v == 0));
        let a = sink.actual().unwrap();
        assert_eq!(a[1], [0.99e5, 1.98e5, 0.0, 1200.0]);
        sink.vent().unwrap();
        assert!(server.holding().iter().all(|&v| v == 0));
        assert_eq!(server.writes(), 2);
    }

    #[test]
    fn vtem_control_words_acknowledge_then_run_then_deactivate() {
        let server = ModbusServer::start(0, 24, 24).unwrap();
        let port = server.local_addr().port();
        let c = config(port, "")
            .merged("[valves.modbus]\npreset = \"festo_vtem\"\n")
            .unwrap();
        let mut sink = ModbusSink::open(&c).unwrap();
        let run = (3 << 8) | 1;
        let mut p = vec![[0.0; 4]; 4];
        p[0] = [1.0e5, 0.5e5, 0.0, 0.0]; // channels 0, 1 = slot 0's set-points
        sink.write(&p).unwrap();
        let h = server.holding();
        assert_eq!(&h[0..3], &[run | 2, 1000, 500], "first cycle acknowledges");
        assert!((0..8).all(|s| h[3 * s] == run | 2));
        // Slot 5 reports an error: the next cycle acknowledges it, then no more.
        server.set_input(15, &[0x0080]).unwrap();
        sink.write(&p).unwrap();
        assert_eq!(server.holding()[15], run);
        server.set_input(15, &[0]).unwrap();
        sink.write(&p).unwrap();
        let h = server.holding();
        assert_eq!((h[0], h[15]), (run, run | 2));
        sink.write(&p).unwrap();
        assert_eq!(server.holding()[15], run);
        drop(sink);
        let h = server.holding();
        assert!(h.iter().all(|&v| v == 0), "vented and deactivated: {h:?}");
        assert_eq!(server.writes(), 6, "4 writes, a vent, a deactivation");
    }

    #[test]
    fn lost_server_is_a_typed_error_and_vent_reconnects_once() {
        let server = ModbusServer::start(0, 16, 16).unwrap();
        let port = server.local_addr().port();
        let mut sink = ModbusSink::open(&config(port, "")).unwrap();
        sink.write(&[[1.0e5; 4]; 4]).unwrap();
        server.stop();
        let e = sink.write(&[[1.0e5; 4]; 4]).unwrap_err();
        assert!(
            matches!(&e, Error::Disconnected { device, .. } | Error::Timeout { device, .. }
                if device == &format!("modbus 127.0.0.1:{port}")),
            "{e:?}"
        );
        let e = sink.vent().unwrap_err();
        assert!(matches!(e, Error::Disconnected { .. }), "{e:?}");
        // A server back on the same port: the vent's reconnect reaches it.
        let server = ModbusServer::start(port, 16, 16).unwrap();
        server.set_input(0, &[0; 16]).unwrap();
        let before = sink.requests();
        sink.vent().unwrap();
        assert_eq!(sink.requests(), before + 1);
        assert_eq!(server.writes(), 1);
    }

    #[test]
    fn out_of_range_requests_get_exceptions() {
        let server = ModbusServer::start(0, 8, 8).unwrap();
        let port = server.local_addr().port();
        let e = ModbusSink::open(&config(port, ""))
            .and_then(|mut s| s.write(&[[0.0; 4]; 4]))
            .unwrap_err();
        assert!(e.to_string().contains("IllegalDataAddress"), "{e}");
    }
}
