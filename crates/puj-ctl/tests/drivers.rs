//! The built binary on its real drivers over loopback, against the emulated arm
//! (`puj_emu::emulate::Emulator`: the simulated arm in real time behind puj-io's NatNet server
//! and Modbus TCP server, configured by `configs/emulated.toml`). `check` reports what it
//! found; `run` commands the valves on the wall clock (the registers drive the simulated
//! chambers), and SIGTERM leaves every valve register and the arm's command at zero (vented)
//! with exit code 0; a stream that pauses latches a fault naming the device, exit 1, vented.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use puj_core::Config;
use puj_emu::emulate::{Emulator, EmulatorOptions};

const BIN: &str = env!("CARGO_BIN_EXE_puj-ctl");
const EMULATED_TOML: &str = include_str!("../../../configs/emulated.toml");

/// The emulated arm on ephemeral ports, and `configs/emulated.toml` pointed at them, written
/// to `dir`.
fn emulated(dir: &std::path::Path) -> (Emulator, std::path::PathBuf) {
    std::fs::create_dir_all(dir).unwrap();
    let config = Config::from_toml(EMULATED_TOML).unwrap();
    let emu = Emulator::start(&config, EmulatorOptions::default()).unwrap();
    let p = emu.ports();
    let at_ports = config
        .merged(&format!(
            "[mocap]\ncommand_port = {}\ndata_port = {}\n[valves.modbus]\nport = {}\n",
            p.command, p.data, p.modbus
        ))
        .unwrap();
    let path = dir.join("rig.toml");
    std::fs::write(&path, at_ports.to_toml()).unwrap();
    (emu, path)
}

fn all_zero(emu: &Emulator) -> bool {
    emu.registers().iter().all(|&v| v == 0)
}

/// Waits (bounded) until the controller has commanded pressure; kills `child` and fails if it
/// never does.
fn wait_for_pressure(emu: &Emulator, child: &mut Child) {
    let t0 = Instant::now();
    while all_zero(emu) && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(20));
    }
    if all_zero(emu) {
        child.kill().unwrap();
        panic!("the loop never commanded pressure");
    }
}

#[test]
fn check_and_run_on_the_drivers_and_sigterm_leaves_the_valves_at_zero() {
    let dir = std::env::temp_dir().join(format!("puj-ctl-drivers-{}", std::process::id()));
    let (emu, config) = emulated(&dir);
    let ports = emu.ports();
    let c = config.to_str().unwrap();

    let out = Command::new(BIN)
        .args(["check", "--config", c])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for want in [
        format!("mocap: ok: natnet 127.0.0.1:{}", ports.command),
        "puj emulated arm 0.1.0.0, NatNet 4.1".to_owned(),
        "mocap.bodies → ids [1, 2, 3, 4, 5]".to_owned(),
        "5/5 bodies tracked".to_owned(),
        format!("valves: ok: modbus 127.0.0.1:{}: connected", ports.modbus),
    ] {
        assert!(stdout.contains(&want), "{want:?} not in:\n{stdout}");
    }
    assert!(all_zero(&emu), "check commands nothing");

    let mut child = Command::new(BIN)
        .args([
            "run",
            "--config",
            c,
            "--target",
            "0.05,0.0,0.58",
            "--duration",
            "60",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    err.read_line(&mut line).unwrap();
    assert!(
        line.contains("running on the configured drivers at 20 Hz"),
        "{line}"
    );
    std::thread::spawn(move || std::io::copy(&mut err, &mut std::io::sink()));
    wait_for_pressure(&emu, &mut child);
    // The registers reach the simulated chambers.
    let t0 = Instant::now();
    while emu.commanded().iter().flatten().all(|&p| p == 0.0)
        && t0.elapsed() < Duration::from_secs(5)
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(emu.commanded().iter().flatten().any(|&p| p > 0.0));
    // SAFETY: signals a child process this test started.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.contains("interrupted: the valves were vented"),
        "{stdout}"
    );
    assert!(!stdout.contains("FAULT"), "{stdout}");
    assert_eq!(emu.registers(), vec![0; 16], "every valve register vented");
    let t0 = Instant::now();
    while emu.commanded().iter().flatten().any(|&p| p != 0.0)
        && t0.elapsed() < Duration::from_secs(5)
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        emu.commanded().iter().flatten().all(|&p| p == 0.0),
        "the arm's chambers are commanded to zero"
    );
    assert_eq!(emu.stats().error, None);
}

#[test]
fn motion_capture_that_stops_latches_a_fault_exits_1_and_vents() {
    let dir = std::env::temp_dir().join(format!("puj-ctl-drivers-fault-{}", std::process::id()));
    let (emu, config) = emulated(&dir);
    let ports = emu.ports();
    let mut child = Command::new(BIN)
        .args(["run", "--config", config.to_str().unwrap()])
        .args(["--target", "0.05,0.0,0.58", "--duration", "30"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_pressure(&emu, &mut child);
    // Pause the stream: the source goes stale.
    emu.set_streaming(false);
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("FAULT: "), "{stdout}");
    assert!(
        stdout.contains(&format!("natnet 127.0.0.1:{}", ports.command)),
        "the cause names the device: {stdout}"
    );
    assert_eq!(emu.registers(), vec![0; 16], "every valve register vented");
}
