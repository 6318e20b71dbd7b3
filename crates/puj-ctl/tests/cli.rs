//! The built `puj-ctl` binary, run as a user runs it: convergence on the simulated arm, exit
//! codes and messages for missing devices and bad configs, SIGTERM, record → replay, run-time
//! targets over UDP and stdin, `--realtime`.

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use puj_core::Config;
use puj_io::record::{Recorder, RecorderOptions, Recording};
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_puj-ctl");

/// A fresh scratch directory for one test.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("puj-ctl-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ctl(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// `puj-ctl run --sim --target 0,0,0.6 --duration D --summary-json S` with `flags`, which must
/// exit 0.
fn sim_run(duration: &str, summary: &Path, flags: &[&str]) -> Output {
    let summary = summary.to_str().unwrap();
    let mut args = vec![
        "run",
        "--sim",
        "--target",
        "0,0,0.6",
        "--duration",
        duration,
    ];
    args.extend_from_slice(flags);
    args.extend_from_slice(&["--summary-json", summary]);
    let out = ctl(&args);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    out
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// A reachable target: the tip of the simulated arm's static equilibrium under a known set of
/// pressures (as `puj-io`'s runner tests), as `X,Y,Z` text that parses back to the same bits.
fn reachable_target(config: &Config) -> String {
    let mut sim = puj_sim::SoftArmSim::from_config(config).unwrap();
    let loads = sim.loads();
    let eq = sim
        .solve_static(&[[6.0e4, 1.0e4, 7.0e4, 0.0]; 4], &loads)
        .unwrap();
    let p = eq.frames[4].translation.vector;
    format!("{:?},{:?},{:?}", p.x, p.y, p.z)
}

#[test]
fn sim_run_converges_to_a_reachable_target() {
    let dir = scratch("converge");
    let summary = dir.join("summary.json");
    let target = reachable_target(&Config::paper_arm());
    let out = ctl(&[
        "run",
        "--sim",
        "--target",
        &target,
        "--duration",
        "8",
        "--summary-json",
        summary.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let s = json(&summary);
    assert_eq!(s["ticks"], 160, "8 s at the paper arm's 20 Hz");
    assert_eq!(s["overruns"], 0);
    assert_eq!(s["final_state"], "stopped");
    let e = s["final_true_error_m"].as_f64().unwrap();
    assert!(e < 2e-3, "final error {e} m");
    // The ticks that wrote the command of a fresh measurement are timed from its stamp.
    let fresh = s["histograms_ns"]["input_to_write"]["count"]
        .as_u64()
        .unwrap();
    assert!(fresh > 100, "fresh measurements written: {fresh}");
    // Every stage of the tick is timed, the estimate on its own between check and update.
    let stages = s["stages_ns"].as_object().unwrap();
    for stage in puj_io::runner::STAGES {
        assert!(stages[stage]["max_ns"].as_u64().unwrap() > 0, "{stage}");
    }
    assert_eq!(stages.len(), 7);
    let stdout = text(&out.stdout);
    let compute = stdout
        .lines()
        .find(|l| l.starts_with("compute per tick"))
        .unwrap_or_default();
    let at = |stage: &str| compute.find(&format!(" {stage} ")).unwrap_or(usize::MAX);
    assert!(
        at("check") < at("estimate") && at("estimate") < at("update") && at("update") < at("limit"),
        "{compute}"
    );
    for want in [
        "ticks 160",
        "period jitter (µs): p50",
        "input to write (µs): p50",
        "p99.9",
        "compute per tick",
        "end of run",
    ] {
        assert!(stdout.contains(want), "{want:?} missing from:\n{stdout}");
    }
}

/// A port on 127.0.0.1 that nothing listens on (bound, then released).
fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn free_tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn check_names_each_absent_device_with_the_device_exit_code() {
    let dir = scratch("check-absent");
    let (natnet, modbus) = (free_udp_port(), free_tcp_port());
    let config = dir.join("rig.toml");
    std::fs::write(
        &config,
        format!(
            "{}\n[mocap]\nbackend = \"natnet\"\nserver = \"127.0.0.1\"\nlocal = \"127.0.0.1\"\n\
             multicast = false\ncommand_port = {natnet}\nbodies = [1, 2, 3, 4, 5]\n\n\
             [valves]\nbackend = \"modbus_tcp\"\nconnect_timeout_s = 0.5\n\n\
             [valves.modbus]\naddress = \"127.0.0.1\"\nport = {modbus}\npreset = \"generic\"\n",
            puj_core::config::PAPER_ARM_TOML
        ),
    )
    .unwrap();
    let out = ctl(&["check", "--config", config.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(4), "{}", text(&out.stdout));
    let all = text(&out.stdout) + &text(&out.stderr);
    assert!(all.contains("config"), "{all}");
    assert!(
        all.contains(&format!("mocap: FAILED: natnet 127.0.0.1:{natnet}")),
        "{all}"
    );
    assert!(
        all.contains(&format!("valves: FAILED: modbus 127.0.0.1:{modbus}")),
        "{all}"
    );
    // `run` on the same config: the same device exit code, nothing run.
    let out = ctl(&[
        "run",
        "--config",
        config.to_str().unwrap(),
        "--target",
        "0,0,0.55",
    ]);
    assert_eq!(out.status.code(), Some(4), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains(&format!("modbus 127.0.0.1:{modbus}")),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn check_with_no_devices_configured_passes() {
    let dir = scratch("check-none");
    let config = dir.join("arm.toml");
    std::fs::write(&config, puj_core::config::PAPER_ARM_TOML).unwrap();
    let out = ctl(&["check", "--config", config.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("mocap: ok: none configured"), "{stdout}");
    assert!(stdout.contains("valves: ok: none configured"), "{stdout}");
}

#[test]
fn a_bad_config_gives_the_config_exit_code_naming_the_key() {
    let dir = scratch("bad-config");
    let cases = [
        ("[arm]\nsegments = 4\nsegmnets = 4\n", "segmnets"),
        (
            "[arm]\nsegments = 4\n[mocap]\nstale_after_s = -1.0\n",
            "mocap.stale_after_s",
        ),
    ];
    for (i, (toml, key)) in cases.iter().enumerate() {
        let config = dir.join(format!("bad{i}.toml"));
        std::fs::write(&config, toml).unwrap();
        let c = config.to_str().unwrap();
        for args in [
            vec!["check", "--config", c],
            vec!["run", "--sim", "--config", c, "--target", "0,0,0.55"],
        ] {
            let out = ctl(&args);
            let stderr = text(&out.stderr);
            assert_eq!(out.status.code(), Some(3), "{args:?}: {stderr}");
            assert!(stderr.contains(key), "{args:?}: {key:?} not in {stderr}");
        }
    }
    // A --rate the controller section refuses names the key too.
    let out = ctl(&["run", "--sim", "--target", "0,0,0.55", "--rate", "1e9"]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("rate_hz"),
        "{}",
        text(&out.stderr)
    );
    // A bad trajectory file names the line.
    let csv = dir.join("bad.csv");
    std::fs::write(&csv, "t,x,y,z\n0,0,0,0.5\n0,0,0,0.5\n").unwrap();
    let out = ctl(&["run", "--sim", "--trajectory", csv.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("line 3"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn bad_usage_gives_the_usage_exit_code() {
    for args in [
        vec!["run", "--sim"],
        vec!["run", "--sim", "--target", "1,2"],
        vec!["run", "--sim", "--target", "0,0,0.5", "--duration", "-1"],
        vec!["run", "--pace", "--target", "0,0,0.5"],
        vec!["launch"],
    ] {
        let out = ctl(&args);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            text(&out.stderr)
        );
    }
    let out = ctl(&["--help"]);
    assert_eq!(out.status.code(), Some(0));
    assert!(
        text(&out.stdout).contains("Exit codes"),
        "{}",
        text(&out.stdout)
    );
}

/// Spawns `puj-ctl run ...` and returns it once it printed its "running" line (returned).
fn spawn_running(args: &[&str], stdin: Stdio) -> (std::process::Child, String) {
    let mut child = Command::new(BIN)
        .args(args)
        .stdin(stdin)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    for _ in 0..10 {
        line.clear();
        if err.read_line(&mut line).unwrap() == 0 || line.contains("running") {
            break;
        }
    }
    assert!(line.contains("running"), "no running line: {line:?}");
    // Keep draining stderr so the child never blocks on a full pipe.
    std::thread::spawn(move || std::io::copy(&mut err, &mut std::io::sink()));
    (child, line)
}

#[test]
fn sigterm_vents_prints_the_summary_and_exits_zero() {
    let dir = scratch("sigterm");
    let rec = dir.join("run.mcap");
    let (child, _) = spawn_running(
        &[
            "run",
            "--sim",
            "--target",
            "0.02,0.0,0.58",
            "--duration",
            "100000",
            "--record",
            rec.to_str().unwrap(),
        ],
        Stdio::null(),
    );
    std::thread::sleep(std::time::Duration::from_millis(300));
    // SAFETY: signals a child process this test started.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let out = child.wait_with_output().unwrap();
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.contains("interrupted: the valves were vented"),
        "{stdout}"
    );
    assert!(stdout.contains("stop requested (vented)"), "{stdout}");
    assert!(stdout.contains("period jitter"), "{stdout}");
    // The recording is complete and ends with the stop and the summary.
    let r = Recording::open(&rec).unwrap();
    assert!(r.complete);
    assert!(!r.is_empty() && (r.len() as f64) < 100000.0 * 20.0);
    let n = r.events.len();
    assert!(n >= 2, "{:?}", r.events);
    assert!(
        r.events[n - 2].cause.contains("stop requested"),
        "{:?}",
        r.events
    );
    assert_eq!(r.events[n - 2].to, 2, "stopped (vented)");
    let summary = r.events[n - 1]
        .cause
        .strip_prefix(puj_ctl::session::SUMMARY_EVENT)
        .unwrap();
    let s: Value = serde_json::from_str(summary).unwrap();
    assert_eq!(s["ticks"].as_u64().unwrap(), r.len() as u64);
    assert_eq!(s["interrupted"], true);
}

#[test]
fn a_recording_made_by_puj_ctl_replays_bit_for_bit() {
    let dir = scratch("replay");
    let rec = dir.join("run.mcap");
    let csv = dir.join("traj.csv");
    std::fs::write(
        &csv,
        "t,x,y,z\n0,0.0,0.0,0.59\n1.5,0.03,-0.02,0.58\n3,0.0,0.03,0.585\n",
    )
    .unwrap();
    let out = ctl(&[
        "run",
        "--sim",
        "--trajectory",
        csv.to_str().unwrap(),
        "--rate",
        "50",
        "--seed",
        "7",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let r = Recording::open(&rec).unwrap();
    assert_eq!(r.len(), 150, "3 s of the trajectory at --rate 50");
    assert!(r.has_truth());
    assert!(r.config_text.contains("rate_hz = 50"), "{}", r.config_text);
    let out = ctl(&["replay", rec.to_str().unwrap(), "--check"]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.contains("150 ticks recorded, 150 replayed"),
        "{stdout}"
    );
    assert!(
        stdout.contains("every command reproduced exactly"),
        "{stdout}"
    );

    // A copy of the recording with one thing changed (rewritten by the recorder, so that the
    // file's CRCs hold) no longer replays: --check fails with 5 and names what differs first.
    let copy = |name: &str, start: &[[f64; 4]], q_hat_at: Option<usize>| {
        let path = dir.join(name);
        let options = RecorderOptions {
            truth: r.has_truth(),
            start_pressures: Some(start.to_vec()),
            q_hat_len: r.layout.q_hat_len,
            ..RecorderOptions::default()
        };
        let mut w = Recorder::create(&path, r.n_segments, &r.config_text, options).unwrap();
        for mut t in r.ticks() {
            if q_hat_at == Some(t.tick as usize) {
                let q = t.q_hat.as_mut().unwrap();
                q[0] = f64::from_bits(q[0].to_bits() + 1);
            }
            w.record_tick(&t).unwrap();
        }
        for e in &r.events {
            w.record_event(e).unwrap();
        }
        w.finish().unwrap();
        let out = ctl(&["replay", path.to_str().unwrap(), "--check"]);
        assert_eq!(out.status.code(), Some(5), "{}", text(&out.stdout));
        text(&out.stdout)
    };
    // The rig starts vented; the copy starts the first segment at 1 Pa in every chamber.
    let mut start = r.start_pressures.clone().unwrap();
    assert_eq!(start[0], [0.0; 4]);
    start[0] = [1.0; 4];
    let stdout = copy("edited.mcap", &start, None);
    assert!(stdout.contains("ticks differ"), "{stdout}");
    // One ulp of the estimate at tick 20: the estimator, replayed on its own, differs there.
    let stdout = copy(
        "estimate.mcap",
        r.start_pressures.as_ref().unwrap(),
        Some(20),
    );
    assert!(
        stdout.contains("1 ticks differ; first: tick 20 (estimate)"),
        "{stdout}"
    );

    let out = ctl(&["replay", dir.join("missing.mcap").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(6), "{}", text(&out.stderr));
}

#[test]
fn udp_targets_steer_the_paced_simulation_and_bad_ones_are_counted() {
    let dir = scratch("udp");
    let rec = dir.join("run.mcap");
    let summary = dir.join("summary.json");
    let (child, line) = spawn_running(
        &[
            "run",
            "--sim",
            "--pace",
            "--target",
            "0,0,0.6",
            "--duration",
            "2",
            "--target-udp",
            "0",
            "--record",
            rec.to_str().unwrap(),
            "--summary-json",
            summary.to_str().unwrap(),
        ],
        Stdio::null(),
    );
    let port: u16 = line
        .split("udp 127.0.0.1:")
        .nth(1)
        .and_then(|s| s.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no port in {line:?}"));
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    // Let the first ticks run on the start target.
    std::thread::sleep(std::time::Duration::from_millis(300));
    for m in ["0.02,0.01,0.58\n", "0.02,abc,0.58", "1,2", "20,10,580"] {
        tx.send_to(m.as_bytes(), ("127.0.0.1", port)).unwrap();
    }
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stdout));
    let s = json(&summary);
    assert_eq!(s["targets"]["accepted"], 1, "{s}");
    assert_eq!(s["targets"]["bad"], 3, "{s}");
    assert!(
        s["targets"]["last_bad"]
            .as_str()
            .unwrap()
            .contains("beyond"),
        "{s}"
    );
    assert!(
        text(&out.stdout).contains("1 accepted, 3 bad"),
        "{}",
        text(&out.stdout)
    );
    // The recording's target switched from the start target to the message's, never to a bad
    // one.
    let r = Recording::open(&rec).unwrap();
    let targets: Vec<[f64; 3]> = r
        .ticks()
        .map(|t| t.target.translation.vector.into())
        .collect();
    assert_eq!(targets[0], [0.0, 0.0, 0.6]);
    assert_eq!(*targets.last().unwrap(), [0.02, 0.01, 0.58]);
    assert!(
        targets
            .iter()
            .all(|t| *t == [0.0, 0.0, 0.6] || *t == [0.02, 0.01, 0.58]),
        "only the start and the good message"
    );
}

#[test]
fn stdin_targets_set_the_pose_target() {
    let dir = scratch("stdin");
    let summary = dir.join("summary.json");
    let rec = dir.join("run.mcap");
    let (mut child, _) = spawn_running(
        &[
            "run",
            "--sim",
            "--pace",
            "--target",
            "0,0,0.6",
            "--duration",
            "1",
            "--target-stdin",
            "--record",
            rec.to_str().unwrap(),
            "--summary-json",
            summary.to_str().unwrap(),
        ],
        Stdio::piped(),
    );
    let mut stdin = child.stdin.take().unwrap();
    stdin
        .write_all(b"# from a planner\n0.01,0,0.59,0,0,0,1\nnot a target\n")
        .unwrap();
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stdout));
    let s = json(&summary);
    assert_eq!(
        (
            s["targets"]["accepted"].as_u64(),
            s["targets"]["bad"].as_u64()
        ),
        (Some(1), Some(1))
    );
    let r = Recording::open(&rec).unwrap();
    let last = r.tick(r.len() - 1);
    assert!(last.target_is_pose, "a pose target from the 7-field line");
    assert_eq!(last.target.translation.vector.x, 0.01);
}

#[test]
fn realtime_is_applied_or_refused_with_a_reason_and_the_run_continues() {
    let dir = scratch("realtime");
    let summary = dir.join("summary.json");
    let out = sim_run("0.5", &summary, &["--realtime"]);
    let s = json(&summary);
    let rt = &s["realtime"];
    let stderr = text(&out.stderr);
    for step in ["mlockall", "SCHED_FIFO", "CPU affinity"] {
        let applied = rt[step]["applied"].as_bool().unwrap();
        let detail = rt[step]["detail"].as_str().unwrap();
        assert!(!detail.is_empty());
        if !applied {
            assert!(
                stderr.contains(&format!("--realtime: {step}: {detail}; continuing")),
                "{stderr}"
            );
        }
    }
    assert_eq!(s["ticks"], 10);
}

/// Each step asked for on its own is applied or refused alone, the refusal named by its own
/// flag, and the run continues; the other steps are not attempted.
#[test]
fn each_realtime_step_alone_is_reported_by_its_flag_and_the_run_continues() {
    let dir = scratch("realtime-alone");
    let summary = dir.join("summary.json");
    let out = sim_run("0.5", &summary, &["--cpu", "100000"]);
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("puj-ctl: --cpu: CPU affinity: CPU 100000 is not one this process may use")
            && stderr.contains("continuing without it"),
        "{stderr}"
    );
    let s = json(&summary);
    let rt = s["realtime"].as_object().unwrap();
    assert_eq!(rt.keys().collect::<Vec<_>>(), ["CPU affinity"]);
    assert_eq!(rt["CPU affinity"]["applied"], false);
    assert_eq!(s["ticks"], 10);

    // A priority out of range is refused by --rt-priority alone; nothing else is attempted.
    let out = sim_run("0.5", &summary, &["--rt-priority", "1000"]);
    assert!(
        text(&out.stderr)
            .contains("puj-ctl: --rt-priority: SCHED_FIFO: priority 1000 is outside [1, 99]"),
        "{}",
        text(&out.stderr)
    );
    let s = json(&summary);
    let rt = s["realtime"].as_object().unwrap();
    assert_eq!(rt.keys().collect::<Vec<_>>(), ["SCHED_FIFO"]);

    // Nothing asked for: no real-time section at all.
    sim_run("0.5", &summary, &[]);
    assert!(json(&summary)["realtime"].is_null());
}

/// `--wait` reaches the clock and the summary states it with the loop thread's CPU use; a bad
/// mode is a usage error naming the flag and what it takes.
#[test]
fn the_wait_mode_is_applied_stated_and_checked() {
    let dir = scratch("wait");
    let summary = dir.join("summary.json");
    for mode in ["sleep", "hybrid:100", "spin"] {
        let out = sim_run("0.2", &summary, &["--pace", "--wait", mode]);
        let stdout = text(&out.stdout);
        assert!(
            stdout.contains(&format!("loop thread: wait {mode}, CPU ")),
            "{stdout}"
        );
        let s = json(&summary);
        let l = &s["loop_thread"];
        assert_eq!(l["wait"], mode);
        assert!(l["cpu_s"].as_f64().unwrap() >= 0.0);
        // Paced: the last of the 4 ticks at 20 Hz starts 3 periods after the first.
        assert!(l["wall_s"].as_f64().unwrap() >= 0.15, "{l}");
        assert_eq!(s["ticks"], 4);
    }
    // On simulated time there is no wait.
    sim_run("0.2", &summary, &[]);
    assert!(json(&summary)["loop_thread"]["wait"].is_null());
    for bad in ["warm", "hybrid:-5"] {
        let out = ctl(&["run", "--sim", "--target", "0,0,0.6", "--wait", bad]);
        assert_eq!(out.status.code(), Some(2));
        let e = text(&out.stderr);
        assert!(e.contains("--wait") && e.contains("hybrid:US"), "{e}");
    }
}

/// The uid and gid of `nobody`.
const NOBODY: u32 = 65534;

/// A copy of the binary that `nobody` can execute, in a fresh 0755 directory (removed on drop):
/// the build's own may sit under a directory only root can enter (a clone in `/root` or in a
/// 0700 `mktemp -d`).
struct NobodysCopy {
    dir: PathBuf,
    bin: PathBuf,
}

impl NobodysCopy {
    /// The first of the temporary directory and `/tmp` under which `nobody` can run the copy,
    /// or why neither does.
    fn new() -> Result<Self, String> {
        use std::os::unix::fs::PermissionsExt;
        use std::os::unix::process::CommandExt;
        let mut tried = Vec::new();
        for base in [std::env::temp_dir(), PathBuf::from("/tmp")] {
            let dir = base.join(format!("puj-ctl-nobody-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            let copy = Self {
                bin: dir.join("puj-ctl"),
                dir,
            };
            std::fs::create_dir_all(&copy.dir).unwrap();
            let mode =
                |p: &Path| std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o755));
            mode(&copy.dir).unwrap();
            std::fs::copy(BIN, &copy.bin).unwrap();
            mode(&copy.bin).unwrap();
            let probe = Command::new(&copy.bin)
                .arg("--help")
                .uid(NOBODY)
                .gid(NOBODY)
                .current_dir(&copy.dir)
                .output();
            match probe {
                Ok(out) if out.status.success() => return Ok(copy),
                Ok(out) => tried.push(format!("{}: {}", copy.bin.display(), out.status)),
                Err(e) => tried.push(format!("{}: {e}", copy.bin.display())),
            }
        }
        Err(tried.join("; "))
    }
}

impl Drop for NobodysCopy {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[test]
fn realtime_refused_without_privileges_says_why_and_continues() {
    use std::os::unix::process::CommandExt;
    // SAFETY: reads the effective user id.
    if unsafe { libc::geteuid() } != 0 {
        // Whether an unprivileged user may use SCHED_FIFO depends on its limits; the run
        // continuing either way is the test above.
        return;
    }
    // As root, run the binary as `nobody`: no CAP_SYS_NICE and RLIMIT_RTPRIO 0 unless the
    // system raised it for everyone.
    let copy = match NobodysCopy::new() {
        Ok(c) => c,
        Err(why) => {
            eprintln!("skipped: no copy of {BIN} is executable by nobody: {why}");
            return;
        }
    };
    let out = Command::new(&copy.bin)
        .args([
            "run",
            "--sim",
            "--target",
            "0,0,0.6",
            "--duration",
            "0.5",
            "--realtime",
        ])
        .uid(NOBODY)
        .gid(NOBODY)
        .current_dir(&copy.dir)
        .output()
        .unwrap();
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let stdout = text(&out.stdout);
    assert!(stdout.contains("ticks 10 "), "{stdout}");
    assert!(
        stderr.contains("--realtime: SCHED_FIFO: priority 50 not permitted")
            && stderr.contains("CAP_SYS_NICE")
            && stderr.contains("continuing without it"),
        "{stderr}"
    );
    assert!(stdout.contains("SCHED_FIFO NOT applied"), "{stdout}");
}
