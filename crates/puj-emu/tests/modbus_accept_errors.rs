//! The emulator's Modbus server outlives accept() errors. This test lowers the process's
//! open-file limit until the server's accept() fails (EMFILE), so it runs in a process of its
//! own (an integration test file of one test).

use std::net::TcpStream;
use std::time::{Duration, Instant};

use puj_core::Config;
use puj_drivers::valves::modbus::ModbusSink;
use puj_emu::modbus_server::ModbusServer;
use puj_io::device::Sink;

fn open_files() -> u64 {
    std::fs::read_dir("/proc/self/fd").unwrap().count() as u64
}

fn set_soft_limit(soft: u64) -> libc::rlimit {
    let mut old = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: plain system calls on a valid, initialised struct.
    unsafe {
        assert_eq!(libc::getrlimit(libc::RLIMIT_NOFILE, &mut old), 0);
        let new = libc::rlimit {
            rlim_cur: soft,
            rlim_max: old.rlim_max,
        };
        assert_eq!(libc::setrlimit(libc::RLIMIT_NOFILE, &new), 0);
    }
    old
}

#[test]
fn the_server_accepts_again_after_running_out_of_file_descriptors() {
    let server = ModbusServer::start(0, 16, 16).unwrap();
    let addr = server.local_addr();
    let config = Config::paper_arm()
        .merged(&format!(
            "[valves]\nbackend = \"modbus_tcp\"\ntimeout_s = 0.5\n[valves.modbus]\nport = {}\n",
            addr.port()
        ))
        .unwrap();
    // Room for a few more descriptors: the clients below take them, and the connections
    // they leave queued find none left when the server accepts them.
    let old = set_soft_limit(open_files() + 4);
    let mut clients = Vec::new();
    while let Ok(c) = TcpStream::connect_timeout(&addr, Duration::from_millis(200)) {
        clients.push(c);
        assert!(clients.len() < 64, "the limit did not bind");
    }
    // The server tries to accept the queued connections while no descriptor is free.
    std::thread::sleep(Duration::from_millis(200));
    drop(clients);
    set_soft_limit(old.rlim_cur);
    // A new client connects and writes: the server is still there.
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut p = vec![[0.0; 4]; 4];
    p[0] = [1.0e5, 0.0, 0.0, 0.0];
    let _sink = loop {
        // (A sink that is dropped vents: it is kept until the registers are read.)
        match ModbusSink::open(&config).and_then(|mut s| s.write(&p).map(|()| s)) {
            Ok(s) => break s,
            Err(e) => assert!(
                Instant::now() < deadline,
                "no server after the accept errors: {e}"
            ),
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(server.holding()[0], 1000);
}
