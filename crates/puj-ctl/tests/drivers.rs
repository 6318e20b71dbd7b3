//! The built binary on its real drivers over loopback: a NatNet server made of puj-io's encoder
//! (streaming the arm's rest pose, unicast) and puj-io's Modbus TCP server. `check` reports
//! what it found; `run` commands the valves on the wall clock, and SIGTERM leaves every valve
//! register at zero (vented) with exit code 0.

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use puj_core::{Arm, Config};
use puj_io::natnet::*;
use puj_io::valves::modbus_server::ModbusServer;

const BIN: &str = env!("CARGO_BIN_EXE_puj-ctl");

/// A NatNet 4.1 server on 127.0.0.1: answers CONNECT and REQUEST_MODELDEF and streams the
/// paper arm's rest pose (bodies 1..=5, base first) every 2 ms to the clients that sent
/// KEEPALIVE, for at most `for_s`.
struct RestPoseServer {
    command_port: u16,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl RestPoseServer {
    fn start(for_s: f64) -> Self {
        let v = Version::V4_1;
        let config = Config::paper_arm();
        let arm = Arm::from_config(&config).unwrap();
        let mut frames = vec![puj_core::Pose::identity(); arm.n_segments() + 1];
        arm.forward_into(&arm.rest_configuration(), &mut frames)
            .unwrap();
        let bodies: Vec<RigidBody> = frames
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let q = nalgebra::UnitQuaternion::from_rotation_matrix(&f.rotation);
                let p = f.translation.vector;
                RigidBody {
                    id: i as i32 + 1,
                    position: [p.x as f32, p.y as f32, p.z as f32],
                    rotation: [q.i as f32, q.j as f32, q.k as f32, q.w as f32],
                    mean_error: 1e-4,
                    params: 1,
                }
            })
            .collect();
        let defs = ModelDefs {
            descriptions: (1..=bodies.len() as i32)
                .map(|id| {
                    DataDescription::RigidBody(RigidBodyDescription {
                        name: format!("body{id}"),
                        id,
                        parent_id: -1,
                        rotation_offset: [0.0, 0.0, 0.0, 1.0],
                        ..Default::default()
                    })
                })
                .collect(),
        };
        let cmd = UdpSocket::bind("127.0.0.1:0").unwrap();
        cmd.set_read_timeout(Some(Duration::from_millis(2)))
            .unwrap();
        let command_port = cmd.local_addr().unwrap().port();
        let stop = Arc::new(AtomicBool::new(false));
        let stop2 = stop.clone();
        let thread = std::thread::spawn(move || {
            let started = Instant::now();
            let mut subscribers: Vec<SocketAddr> = Vec::new();
            let mut buf = [0u8; 2048];
            let mut n = 0;
            while !stop2.load(Ordering::Relaxed) && started.elapsed().as_secs_f64() < for_s {
                if let Ok((len, from)) = cmd.recv_from(&mut buf) {
                    let reply = match decode(&buf[..len], v) {
                        Ok(Message::Connect(_)) => Some(Message::ServerInfo(ServerInfo {
                            sender: SenderInfo {
                                name: "rest pose server".into(),
                                app_version: [3, 1, 0, 0],
                                natnet_version: v,
                            },
                            connection: Some(ConnectionInfo {
                                clock_frequency_hz: 10_000_000,
                                data_port: command_port,
                                multicast: false,
                                multicast_group: [239, 255, 42, 99],
                            }),
                        })),
                        Ok(Message::RequestModelDef) => Some(Message::ModelDefs(defs.clone())),
                        Ok(Message::KeepAlive) => {
                            if !subscribers.contains(&from) {
                                subscribers.push(from);
                            }
                            None
                        }
                        _ => None,
                    };
                    if let Some(r) = reply {
                        let _ = cmd.send_to(&encode(&r, v).unwrap(), from);
                    }
                }
                n += 1;
                let frame = FrameOfData {
                    frame_number: n,
                    rigid_bodies: bodies.clone(),
                    timestamp_s: started.elapsed().as_secs_f64(),
                    ..Default::default()
                };
                let p = encode(&Message::FrameOfData(Box::new(frame)), v).unwrap();
                for s in &subscribers {
                    let _ = cmd.send_to(&p, s);
                }
            }
        });
        Self {
            command_port,
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for RestPoseServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn rig_config(dir: &std::path::Path, natnet: u16, modbus: u16) -> std::path::PathBuf {
    let path = dir.join("rig.toml");
    std::fs::write(
        &path,
        format!(
            "{}\n[mocap]\nbackend = \"natnet\"\nserver = \"127.0.0.1\"\nlocal = \"127.0.0.1\"\n\
             multicast = false\ncommand_port = {natnet}\nbodies = [\"body1\", 2, 3, 4, \"body5\"]\n\n\
             [valves]\nbackend = \"modbus_tcp\"\n\n\
             [valves.modbus]\naddress = \"127.0.0.1\"\nport = {modbus}\npreset = \"generic\"\n",
            puj_core::config::PAPER_ARM_TOML
        ),
    )
    .unwrap();
    path
}

#[test]
fn check_and_run_on_the_drivers_and_sigterm_leaves_the_valves_at_zero() {
    let dir = std::env::temp_dir().join(format!("puj-ctl-drivers-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let natnet = RestPoseServer::start(60.0);
    let modbus = ModbusServer::start(0, 16, 16).unwrap();
    let config = rig_config(&dir, natnet.command_port, modbus.local_addr().port());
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
        format!("mocap: ok: natnet 127.0.0.1:{}", natnet.command_port),
        "rest pose server 3.1.0.0, NatNet 4.1".to_owned(),
        "mocap.bodies → ids [1, 2, 3, 4, 5]".to_owned(),
        "5/5 bodies tracked".to_owned(),
        format!("valves: ok: modbus {}: connected", modbus.local_addr()),
    ] {
        assert!(stdout.contains(&want), "{want:?} not in:\n{stdout}");
    }
    assert!(
        modbus.holding().iter().all(|&v| v == 0),
        "check commands nothing"
    );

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
    // Wait (bounded) until the controller has commanded pressure.
    let t0 = Instant::now();
    while modbus.holding().iter().all(|&v| v == 0) && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        modbus.holding().iter().any(|&v| v > 0),
        "the loop commanded pressure: {:?}",
        modbus.holding()
    );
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
    assert_eq!(modbus.holding(), vec![0; 16], "every valve register vented");
    modbus.stop();
}

#[test]
fn motion_capture_that_stops_latches_a_fault_exits_1_and_vents() {
    let dir = std::env::temp_dir().join(format!("puj-ctl-drivers-fault-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Streams for 1.5 s, then falls silent.
    let natnet = RestPoseServer::start(1.5);
    let modbus = ModbusServer::start(0, 16, 16).unwrap();
    let config = rig_config(&dir, natnet.command_port, modbus.local_addr().port());
    let out = Command::new(BIN)
        .args(["run", "--config", config.to_str().unwrap()])
        .args(["--target", "0.05,0.0,0.58", "--duration", "30"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("FAULT: "), "{stdout}");
    assert!(
        stdout.contains(&format!("natnet 127.0.0.1:{}", natnet.command_port)),
        "the cause names the device: {stdout}"
    );
    assert_eq!(modbus.holding(), vec![0; 16], "every valve register vented");
    modbus.stop();
}
