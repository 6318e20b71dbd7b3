//! Writes a synthetic recording (`puj_io::record::write_synthetic`, feature `test-util`): the
//! test-only writer of `tests/test_recording.py`, which checks the Python reader against files
//! of the Rust recorder.
//!
//! ```text
//! cargo run -p puj-io --example write_synthetic --features test-util --release -- \
//!     PATH N_TICKS SEED [--n-segments N] [--no-truth] [--period-s S] [--config-text TEXT] [--progress]
//! ```
//!
//! `--progress` prints the index of each tick once it is recorded, one a line, flushed. The file
//! is finished (summary and footer) unless the process is killed.

use std::io::Write;
use std::process::ExitCode;

use puj_io::record::{Recorder, RecorderOptions, write_synthetic};

struct Args {
    path: String,
    n_ticks: u64,
    seed: u64,
    n_segments: usize,
    truth: bool,
    period_s: f64,
    config_text: String,
    progress: bool,
}

fn parse() -> Result<Args, String> {
    let mut it = std::env::args().skip(1);
    let mut positional = Vec::new();
    let mut args = Args {
        path: String::new(),
        n_ticks: 0,
        seed: 0,
        n_segments: 4,
        truth: true,
        period_s: 0.0,
        config_text: String::new(),
        progress: false,
    };
    while let Some(a) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        match a.as_str() {
            "--n-segments" => {
                let v = value("--n-segments")?;
                args.n_segments = v.parse().map_err(|e| format!("--n-segments {v}: {e}"))?;
            }
            "--period-s" => {
                let v = value("--period-s")?;
                args.period_s = v.parse().map_err(|e| format!("--period-s {v}: {e}"))?;
                if !(args.period_s.is_finite() && (0.0..=1.0).contains(&args.period_s)) {
                    return Err(format!("--period-s {v} is outside [0, 1]"));
                }
            }
            "--config-text" => args.config_text = value("--config-text")?,
            "--no-truth" => args.truth = false,
            "--progress" => args.progress = true,
            _ if a.starts_with("--") => return Err(format!("unknown option {a}")),
            _ => positional.push(a),
        }
    }
    let [path, n_ticks, seed] = <[String; 3]>::try_from(positional)
        .map_err(|p| format!("expected PATH N_TICKS SEED, got {} arguments", p.len()))?;
    args.n_ticks = n_ticks
        .parse()
        .map_err(|e| format!("N_TICKS {n_ticks}: {e}"))?;
    args.seed = seed.parse().map_err(|e| format!("SEED {seed}: {e}"))?;
    args.path = path;
    Ok(args)
}

fn run(args: Args) -> puj_io::Result<()> {
    let options = RecorderOptions {
        truth: args.truth,
        ..RecorderOptions::default()
    };
    let mut rec = Recorder::create(&args.path, args.n_segments, &args.config_text, options)?;
    let mut out = std::io::stdout().lock();
    write_synthetic(&mut rec, args.n_ticks, args.seed, args.period_s, |i| {
        if args.progress {
            writeln!(out, "{i}")
                .and_then(|()| out.flush())
                .map_err(|e| puj_io::Error::Input {
                    argument: "stdout".into(),
                    message: e.to_string(),
                })?;
        }
        Ok(())
    })?;
    rec.finish()?;
    Ok(())
}

fn main() -> ExitCode {
    let args = match parse() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("write_synthetic: {e}");
            return ExitCode::from(2);
        }
    };
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("write_synthetic: {e}");
            ExitCode::FAILURE
        }
    }
}
