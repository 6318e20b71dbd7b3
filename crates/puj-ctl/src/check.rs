//! `puj-ctl check`: the configuration is valid (the core's errors, naming the key), and each
//! configured device answers once: the NatNet handshake and a first frame of data, the Modbus
//! TCP connection or the serial port. Nothing is commanded; a valve driver that was opened
//! vents when it is dropped.

use std::time::Duration;

use puj_core::Config;
use puj_core::config::mocap::MocapBackend;
use puj_core::config::valves::ValveBackend;
use puj_drivers::natnet::NatNetSource;
use puj_io::{Measurement, Source};

use crate::error::{Error, Result};

/// Longest wait for the first NatNet frame after the handshake (s); the source's own
/// `mocap.stale_after_s` ends the wait earlier.
pub const FIRST_FRAME_TIMEOUT_S: f64 = 1.0;

/// The outcome of checking one device.
#[derive(Debug)]
pub struct DeviceCheck {
    /// `"mocap"` or `"valves"`.
    pub role: &'static str,
    /// What was found, or what failed (naming the device).
    pub result: Result<String>,
}

fn check_natnet(config: &Config) -> Result<String> {
    let mut source = crate::session::open_natnet(config)?;
    let client = source.feed();
    let info = client.server_info();
    let app = &info.sender;
    let v = app.app_version;
    let bodies: Vec<String> = client
        .model_defs()
        .rigid_bodies()
        .map(|b| format!("{:?} (id {})", b.name, b.id))
        .collect();
    let ids: Vec<i32> = source.bodies().iter().map(|b| b.id).collect();
    let mut found = format!(
        "{}: {} {}.{}.{}.{}, NatNet {}; rigid bodies {}; mocap.bodies → ids {ids:?}",
        client.name(),
        app.name,
        v[0],
        v[1],
        v[2],
        v[3],
        client.version(),
        if bodies.is_empty() {
            "none".to_owned()
        } else {
            bodies.join(", ")
        },
    );
    let mut m = Measurement::empty(ids.len());
    let start = std::time::Instant::now();
    loop {
        match source.read(&mut m) {
            Ok(true) => {
                let tracked = m.valid.iter().filter(|v| **v).count();
                found.push_str(&format!(
                    "; first frame #{} after {:.0} ms, {tracked}/{} bodies tracked",
                    m.seq,
                    start.elapsed().as_secs_f64() * 1e3,
                    m.valid.len()
                ));
                return Ok(found);
            }
            Ok(false) if start.elapsed().as_secs_f64() < FIRST_FRAME_TIMEOUT_S => {
                std::thread::sleep(Duration::from_millis(2));
            }
            Ok(false) => {
                return Err(Error::device(
                    client_name(&source),
                    format!("handshake ok, but no frame of data within {FIRST_FRAME_TIMEOUT_S} s"),
                ));
            }
            Err(e) => {
                return Err(Error::device(
                    client_name(&source),
                    format!("handshake ok, but no frame of data: {e}"),
                ));
            }
        }
    }
}

fn client_name(source: &NatNetSource) -> String {
    source.feed().name().to_owned()
}

fn check_mocap(config: &Config) -> Result<String> {
    match config.mocap.backend {
        MocapBackend::None => {
            Ok("none configured ([mocap] backend = \"none\"): only `run --sim` can run".into())
        }
        MocapBackend::Natnet => check_natnet(config),
        MocapBackend::Motioncapture => Err(Error::from(puj_io::Error::Input {
            argument: "mocap.backend".into(),
            message: "\"motioncapture\" is read by the Python package only (puj run); puj-ctl reads backend = \"natnet\"".into(),
        })),
    }
}

fn check_valves(config: &Config) -> Result<String> {
    let n = config.arm.segments;
    let channels = config.valves.channel_count(n).unwrap_or(4 * n);
    match config.valves.backend {
        ValveBackend::None => {
            Ok("none configured ([valves] backend = \"none\"): commands go nowhere".into())
        }
        ValveBackend::ModbusTcp => {
            let sink = puj_drivers::valves::modbus::ModbusSink::open(config)?;
            Ok(format!(
                "{}: connected; {n} segments on {channels} channels",
                sink.device()
            ))
        }
        ValveBackend::Serial => {
            let sink = puj_drivers::valves::serial::SerialSink::open(config)?;
            Ok(format!(
                "{}: opened; {n} segments on {channels} channels",
                sink.device()
            ))
        }
    }
}

/// Checks every configured device once (all of them, whatever fails).
pub fn check(config: &Config) -> Vec<DeviceCheck> {
    vec![
        DeviceCheck {
            role: "mocap",
            result: check_mocap(config),
        },
        DeviceCheck {
            role: "valves",
            result: check_valves(config),
        },
    ]
}
