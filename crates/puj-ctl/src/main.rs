//! `puj-ctl`: the standalone controller (`docs/puj-ctl.md`). Parses arguments, prints, and
//! calls the library (`puj_ctl`), which does the work.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Args, Parser, Subcommand};
use nalgebra::Vector3;
use puj_core::Config;
use puj_core::control::Target;
use puj_ctl::realtime::{Pin, RealtimeOptions};
use puj_ctl::session;
use puj_ctl::{Error, Exit, LiveTarget, LoopOptions, RecordTo};
use puj_io::clock::Paced;
use puj_io::clock::WallClock;
use puj_io::live::{LiveOptions, LiveView};
use puj_io::runner::Devices;
use puj_io::{Clock, Reference, Shared, Trajectory};

const EXIT_CODES: &str = "\
Exit codes:
  0  the run ended (its duration, or SIGINT/SIGTERM: vented, summary printed);
     check or replay passed
  1  a safety fault latched during the run (vented; the cause is printed)
  2  bad command-line usage
  3  the configuration or an input file (trajectory CSV) is invalid; the message names the key
  4  a device could not be opened or did not answer (motion capture, valves, the target port);
     the message names the device
  5  replay --check: a replayed command differs from the recorded one
  6  a recording could not be written or read

See docs/puj-ctl.md.";

/// puj's standalone controller: the shared control loop on the configured drivers
/// ([mocap] NatNet, [valves] Modbus TCP or serial) or on the simulated arm (--sim), from the
/// same TOML as the Python package, recording in the same MCAP format.
#[derive(Debug, Parser)]
#[command(name = "puj-ctl", version, after_help = EXIT_CODES)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the closed loop (--sim: on the simulated arm; else on the configured drivers).
    #[command(after_help = EXIT_CODES)]
    Run(Box<RunArgs>),
    /// Validate the configuration and connect to each configured device once.
    #[command(after_help = EXIT_CODES)]
    Check(CheckArgs),
    /// Re-run the controller on a recording and compare every command bit for bit.
    #[command(after_help = EXIT_CODES)]
    Replay(ReplayArgs),
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("goal").required(true).args(["target", "trajectory"])))]
struct RunArgs {
    /// Configuration TOML (default: the shipped paper arm, configs/paper_arm.toml).
    #[arg(long, value_name = "F")]
    config: Option<PathBuf>,
    /// Run on the simulated arm (the rig of `puj run --sim`: 0.2 mm marker noise, 10 ms
    /// latency) on simulated time, instead of the [mocap] and [valves] drivers.
    #[arg(long)]
    sim: bool,
    /// With --sim: advance simulated time no faster than wall time (so run-time targets steer
    /// the simulated arm live).
    #[arg(long, requires = "sim")]
    pace: bool,
    /// Seed of the simulated rig's noise (with --sim).
    #[arg(long, default_value_t = 0, value_name = "N")]
    seed: u64,
    /// Fixed tip target X,Y,Z in metres (the frame of the measurements).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_target, allow_hyphen_values = true)]
    target: Option<Vector3<f64>>,
    /// Reference trajectory: CSV with header t,x,y,z[,qx,qy,qz,qw] (s, m).
    #[arg(long, value_name = "F.csv")]
    trajectory: Option<PathBuf>,
    /// Length of the run in seconds (default: the trajectory's duration, else 8).
    #[arg(long, value_name = "S", value_parser = parse_positive)]
    duration: Option<f64>,
    /// Control rate in Hz (overrides [controller] rate_hz; the recording keeps it).
    #[arg(long, value_name = "HZ", value_parser = parse_positive)]
    rate: Option<f64>,
    /// Record every tick, the safety events and the summary to this MCAP file.
    #[arg(long, value_name = "F.mcap")]
    record: Option<PathBuf>,
    /// Serve the run live to Foxglove over its WebSocket protocol on [HOST:]PORT (host
    /// default 127.0.0.1); the summary counts the messages dropped.
    #[arg(long, value_name = "[HOST:]PORT")]
    live: Option<String>,
    /// How the loop waits for each tick: sleep (all the way; frees the core, wakes tens of µs
    /// late), hybrid:US (sleep to US µs before the deadline, then spin; default hybrid:200),
    /// spin (never sleep: keeps the core and its caches the loop's, costs a whole core). The
    /// summary states the loop thread's CPU use.
    #[arg(long, value_name = "MODE", value_parser = WallClock::parse, default_value = "hybrid:200")]
    wait: WallClock,
    /// Lock memory, ask for SCHED_FIFO and pin the loop to one CPU (--mlock, --rt-priority 50
    /// and --cpu together); says so and continues when not permitted.
    #[arg(long)]
    realtime: bool,
    /// Lock the process's memory (mlockall); says so and continues when not permitted.
    #[arg(long)]
    mlock: bool,
    /// Run the loop's thread at SCHED_FIFO priority P (1-99; with --realtime default 50); says
    /// so and continues when not permitted.
    #[arg(long, value_name = "P")]
    rt_priority: Option<i32>,
    /// Pin the loop's thread to CPU N (with --realtime default the highest-numbered allowed
    /// CPU); says so and continues when refused.
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
    /// Accept run-time targets as UDP datagrams on 127.0.0.1:PORT (x,y,z or
    /// x,y,z,qx,qy,qz,qw; see docs/puj-ctl.md).
    #[arg(long, value_name = "PORT")]
    target_udp: Option<u16>,
    /// Accept run-time targets as lines on standard input (same format as --target-udp).
    #[arg(long)]
    target_stdin: bool,
    /// Also write the summary as JSON to this file.
    #[arg(long, value_name = "F.json")]
    summary_json: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct CheckArgs {
    /// Configuration TOML.
    #[arg(long, value_name = "F")]
    config: PathBuf,
}

#[derive(Debug, Args)]
struct ReplayArgs {
    /// The MCAP recording.
    #[arg(value_name = "F.mcap")]
    recording: PathBuf,
    /// Exit with code 5 unless every command reproduces exactly.
    #[arg(long)]
    check: bool,
}

fn parse_target(text: &str) -> Result<Vector3<f64>, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected three numbers X,Y,Z in metres"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|x| x.is_finite()) => Ok(Vector3::new(*x, *y, *z)),
        _ => Err(format!(
            "{text:?}: expected three finite numbers X,Y,Z in metres"
        )),
    }
}

fn parse_positive(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!("{text:?}: expected a finite number > 0")),
    }
}

/// The steps `--realtime`, `--mlock`, `--rt-priority` and `--cpu` ask for.
fn realtime_options(args: &RunArgs) -> RealtimeOptions {
    if args.realtime {
        return RealtimeOptions::all(args.rt_priority.unwrap_or(50), args.cpu);
    }
    RealtimeOptions {
        lock_memory: args.mlock,
        priority: args.rt_priority,
        cpu: args.cpu.map(Pin::Cpu),
    }
}

/// The flag that asked for the step `name` (as [`puj_ctl::realtime::RealtimeReport::steps`]
/// names it).
fn step_flag(realtime: bool, name: &str) -> &'static str {
    match (realtime, name) {
        (true, _) => "--realtime",
        (_, "mlockall") => "--mlock",
        (_, "SCHED_FIFO") => "--rt-priority",
        _ => "--cpu",
    }
}

fn fail(e: &Error) -> Exit {
    eprintln!("puj-ctl: error: {e}");
    e.exit()
}

fn load_config(path: Option<&PathBuf>, rate: Option<f64>) -> Result<Config, Error> {
    let c = match path {
        Some(p) => Config::load(p)?,
        None => Config::paper_arm(),
    };
    match rate {
        Some(hz) => Ok(c.merged(&format!("[controller]\nrate_hz = {hz:?}\n"))?),
        None => Ok(c),
    }
}

fn run(args: RunArgs) -> Result<Exit, Error> {
    let config = load_config(args.config.as_ref(), args.rate)?;
    let (start, trajectory_s): (Box<dyn Reference + Send>, Option<f64>) =
        match (&args.target, &args.trajectory) {
            (Some(p), _) => (Box::new(Target::Position(*p)), None),
            (None, Some(path)) => {
                let bad = |e: &dyn std::fmt::Display| {
                    Error::from(puj_io::Error::Input {
                        argument: "--trajectory".into(),
                        message: format!("{}: {e}", path.display()),
                    })
                };
                let text = std::fs::read_to_string(path).map_err(|e| bad(&e))?;
                let t = Trajectory::from_csv(&text).map_err(|e| bad(&e))?;
                let d = t.duration_s();
                (Box::new(t), Some(d))
            }
            (None, None) => unreachable!("clap requires --target or --trajectory"),
        };
    let duration_s = args.duration.or(trajectory_s).unwrap_or(8.0);
    let mut live = LiveTarget::new(start, LiveTarget::reach_limit_m(&config.segment_lengths()));
    if let Some(port) = args.target_udp {
        live.listen_udp(port)?;
    }
    if args.target_stdin {
        live.read_lines(std::io::BufReader::new(std::io::stdin()))?;
    }

    // Signals only set the stop flag: the loop sees it at the next tick and vents; a second
    // signal cannot skip the vent.
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())
            .map_err(|e| Error::device("signals", e.to_string()))?;
    }

    let realtime_flag = args.realtime;
    let options = LoopOptions {
        duration_s,
        record: args.record.clone().map(|path| RecordTo {
            path,
            truth: args.sim,
        }),
        realtime: Some(realtime_options(&args)).filter(RealtimeOptions::any),
        wait: (!args.sim || args.pace).then_some(args.wait),
    };
    let view_options = args
        .live
        .as_deref()
        .map(LiveOptions::parse)
        .transpose()
        .map_err(Error::Run)?;
    let start_view = |runner: &puj_io::Runner| -> Result<Option<LiveView>, Error> {
        let Some(o) = &view_options else {
            return Ok(None);
        };
        let view = session::start_live(runner, args.sim, o)?;
        eprintln!(
            "puj-ctl: live view on ws://{}:{} (Foxglove WebSocket)",
            o.host,
            view.port()
        );
        Ok(Some(view))
    };
    let what = if args.sim {
        "the simulated arm"
    } else {
        "the configured drivers"
    };
    let started = |rate: f64| {
        let port = live
            .udp_port()
            .map_or(String::new(), |p| format!(", targets on udp 127.0.0.1:{p}"));
        eprintln!(
            "puj-ctl: running on {what} at {rate} Hz for {duration_s} s{port} (SIGINT/SIGTERM stops and vents)"
        );
    };
    let outcome = if args.sim {
        let (rig, mut runner) = session::sim_setup(&config, args.seed)?;
        let rig = Shared::new(rig);
        let (mut source, mut sink) = (rig.clone(), rig.clone());
        let mut clock: Box<dyn Clock> = if args.pace {
            Box::new(Paced::with_wait(rig.clone(), args.wait))
        } else {
            Box::new(rig.clone())
        };
        started(1.0 / runner.period_s());
        if stop.load(Ordering::Relaxed) {
            eprintln!("puj-ctl: stopped before the start");
            return Ok(Exit::Ok);
        }
        let mut view = start_view(&runner)?;
        let devices = Devices {
            source: &mut source,
            sink: &mut sink,
            clock: clock.as_mut(),
        };
        let view = view.as_mut();
        session::execute_with_view(&mut runner, devices, &mut live, &options, view, Some(&stop))?
    } else {
        let (mut source, mut sink) = session::open_drivers(&config)?;
        let mut runner = puj_io::Runner::new(&config)?;
        let mut clock = args.wait;
        started(1.0 / runner.period_s());
        if stop.load(Ordering::Relaxed) {
            eprintln!("puj-ctl: stopped before the start (nothing was commanded)");
            return Ok(Exit::Ok);
        }
        let mut view = start_view(&runner)?;
        let devices = Devices {
            source: source.as_mut(),
            sink: sink.as_mut(),
            clock: &mut clock,
        };
        let view = view.as_mut();
        session::execute_with_view(&mut runner, devices, &mut live, &options, view, Some(&stop))?
    };
    if let Some(rt) = &outcome.realtime {
        for (name, step) in rt.steps() {
            if !step.applied() {
                eprintln!(
                    "puj-ctl: {}: {name}: {}; continuing without it",
                    step_flag(realtime_flag, name),
                    step.text()
                );
            }
        }
    }
    println!("{}", puj_ctl::summary::text(&outcome));
    if let Some(path) = &args.summary_json {
        let text = puj_ctl::summary::json(&outcome).to_string();
        std::fs::write(path, text + "\n").map_err(|e| {
            Error::from(puj_io::Error::Recording {
                path: path.display().to_string(),
                message: e.to_string(),
            })
        })?;
    }
    let vent = &outcome.report.vent;
    Ok(if !vent.ok() {
        // Never a clean exit while the valves may hold pressure; the error names the device.
        eprintln!("puj-ctl: the valves may not be vented: {}", vent.summary());
        Exit::Device
    } else if outcome.report.fault.is_some() {
        Exit::Fault
    } else {
        Exit::Ok
    })
}

fn check(args: CheckArgs) -> Result<Exit, Error> {
    let config = Config::load(&args.config)?;
    println!(
        "config {}: ok ({} segments, controller {} at {} Hz)",
        args.config.display(),
        config.arm.segments,
        config.controller.model.name(),
        config.controller.rate_hz
    );
    let checks = puj_ctl::check::check(&config);
    let mut failed = 0;
    let mut worst = Exit::Ok;
    for c in &checks {
        match &c.result {
            Ok(found) => println!("{}: ok: {found}", c.role),
            Err(e) => {
                failed += 1;
                if worst == Exit::Ok || e.exit() == Exit::Device {
                    worst = e.exit();
                }
                println!("{}: FAILED: {e}", c.role);
                eprintln!("puj-ctl: error: {}: {e}", c.role);
            }
        }
    }
    if failed > 0 {
        eprintln!(
            "puj-ctl: error: {}",
            Error::Check {
                failed,
                checked: checks.len()
            }
        );
    }
    Ok(worst)
}

fn replay(args: ReplayArgs) -> Result<Exit, Error> {
    let r = puj_io::session::replay_file(&args.recording)?;
    let c = &r.check;
    let cut = if r.complete {
        String::new()
    } else {
        format!(
            " (the file was cut: read up to its last complete chunk; {})",
            r.stop_reason.as_deref().unwrap_or("no footer")
        )
    };
    println!(
        "{}: {} ticks recorded{cut}, {} replayed",
        args.recording.display(),
        c.recorded,
        c.replayed
    );
    if c.exact() {
        println!("every command reproduced exactly");
        return Ok(Exit::Ok);
    }
    match &c.first_mismatch {
        Some((tick, what)) => {
            println!("{} ticks differ; first: tick {tick} ({what})", c.mismatches)
        }
        None => println!(
            "{} ticks differ; {} of {} ticks replayed",
            c.mismatches, c.replayed, c.recorded
        ),
    }
    Ok(if args.check { Exit::Mismatch } else { Exit::Ok })
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(a) => run(*a),
        Command::Check(a) => check(a),
        Command::Replay(a) => replay(a),
    };
    match result {
        Ok(exit) => exit.code(),
        Err(e) => fail(&e).code(),
    }
}
