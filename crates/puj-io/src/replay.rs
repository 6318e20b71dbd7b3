//! Replay: re-runs the controller on recorded ticks and checks that every command comes out
//! bit for bit as recorded (the same build of the core, the same config).
//!
//! [`Replay`] is source, clock and reference at once (use it through [`crate::Shared`]): the
//! clock reads the recorded tick times (so lateness, skipped ticks and measured periods repeat),
//! the source delivers the recorded measurement on the ticks where one was fresh, and the
//! reference gives the recorded target. [`TickLog`] keeps the ticks of a run in memory.

use nalgebra::Vector6;
use puj_core::Pose;
use puj_core::control::Target;

use crate::clock::Clock;
use crate::device::{NullSink, Shared, Source};
use crate::error::{Error, Result};
use crate::measurement::Measurement;
use crate::reference::Reference;
use crate::runner::{Devices, Observer, RunOptions, Runner, TickRecord};
use crate::safety::Event;

/// An observer that keeps every tick and event in memory.
#[derive(Debug, Clone, Default)]
pub struct TickLog {
    pub ticks: Vec<TickRecord>,
    pub events: Vec<Event>,
}

impl Observer for TickLog {
    fn tick(&mut self, record: &TickRecord) -> Result<()> {
        self.ticks.push(record.clone());
        Ok(())
    }

    fn event(&mut self, event: &Event) -> Result<()> {
        self.events.push(event.clone());
        Ok(())
    }
}

/// Recorded ticks played back as source, clock and reference.
#[derive(Debug, Clone)]
pub struct Replay {
    ticks: Vec<TickRecord>,
    index: usize,
}

impl Replay {
    /// Plays `ticks` (in recorded order; at least one).
    pub fn new(ticks: Vec<TickRecord>) -> Result<Self> {
        if ticks.is_empty() {
            return Err(Error::Input {
                argument: "recording".into(),
                message: "has no ticks to replay".into(),
            });
        }
        Ok(Self { ticks, index: 0 })
    }

    fn current(&self) -> &TickRecord {
        &self.ticks[self.index.min(self.ticks.len() - 1)]
    }
}

impl Source for Replay {
    fn read(&mut self, out: &mut Measurement) -> Result<bool> {
        let t = self.current();
        if !t.fresh {
            return Ok(false);
        }
        crate::error::check_frames(out.frames.len(), t.measurement.frames.len())?;
        out.copy_from(&t.measurement);
        Ok(true)
    }

    fn truth(&self, out: &mut [Pose]) -> bool {
        match &self.current().truth {
            Some(t) if t.len() == out.len() => {
                out.copy_from_slice(t);
                true
            }
            _ => false,
        }
    }
}

impl Clock for Replay {
    fn now(&mut self) -> f64 {
        self.current().now_s
    }

    fn wait_until(&mut self, _deadline_s: f64) {
        self.index += 1;
    }
}

impl Reference for Replay {
    fn at(&mut self, _t_s: f64) -> Result<(Target, Option<Vector6<f64>>)> {
        let t = self.current();
        let target = if t.target_is_pose {
            Target::Pose(t.target)
        } else {
            Target::Position(t.target.translation.vector)
        };
        Ok((target, t.target_velocity.map(Vector6::from)))
    }
}

/// The outcome of replaying a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayCheck {
    /// Ticks recorded.
    pub recorded: usize,
    /// Ticks the replay produced.
    pub replayed: usize,
    /// Ticks whose command (raw or limited) or safety state differ in any bit.
    pub mismatches: usize,
    /// The first differing tick: (tick, what differed).
    pub first_mismatch: Option<(u64, String)>,
}

impl ReplayCheck {
    /// Whether every tick was reproduced exactly.
    pub fn exact(&self) -> bool {
        self.mismatches == 0 && self.recorded == self.replayed
    }
}

fn same(a: &[[f64; 4]], b: &[[f64; 4]]) -> bool {
    a.len() == b.len()
        && a.as_flattened()
            .iter()
            .zip(b.as_flattened())
            .all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Re-runs `runner` (built from the recording's config, started from the recorded start
/// pressures) on the recorded `ticks` and compares each command bit for bit.
pub fn check(runner: &mut Runner, ticks: Vec<TickRecord>) -> Result<(ReplayCheck, TickLog)> {
    let n_ticks = ticks.len() as u64;
    let (first, last) = match (ticks.first(), ticks.last()) {
        (Some(a), Some(b)) => (a.now_s, b.now_s),
        _ => (0.0, 0.0), // rejected by `Replay::new` below
    };
    let replay = Shared::new(Replay::new(ticks)?);
    let (mut source, mut clock, mut reference) = (replay.clone(), replay.clone(), replay.clone());
    let mut sink = NullSink::default();
    let mut log = TickLog::default();
    // Enough slots for every recorded tick (skipped slots included); stop at the last one.
    let duration_s = last - first + 2.0 * runner.period_s();
    runner.run(
        Devices {
            source: &mut source,
            sink: &mut sink,
            clock: &mut clock,
        },
        &mut reference,
        RunOptions {
            duration_s,
            max_ticks: Some(u64::MAX),
            keep_trace: false,
        },
        Some(&mut log),
        None,
    )?;
    // The replay only moves its index over the ticks: compare against them, not a copy.
    let replay = replay.lock();
    let recorded = &replay.ticks;
    let mut out = ReplayCheck {
        recorded: recorded.len(),
        replayed: log.ticks.len().min(n_ticks as usize),
        mismatches: 0,
        first_mismatch: None,
    };
    for (r, p) in recorded.iter().zip(&log.ticks) {
        let what = if !same(&r.command, &p.command) {
            Some("command")
        } else if !same(&r.command_raw, &p.command_raw) {
            Some("command_raw")
        } else if r.safety_state != p.safety_state {
            Some("safety_state")
        } else {
            None
        };
        if let Some(w) = what {
            out.mismatches += 1;
            out.first_mismatch.get_or_insert((r.tick, w.to_owned()));
        }
    }
    log.ticks.truncate(recorded.len());
    Ok((out, log))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_recording_is_an_error_not_a_panic() {
        let mut runner = Runner::new(&puj_core::Config::paper_arm()).unwrap();
        let e = check(&mut runner, Vec::new()).unwrap_err();
        assert!(e.to_string().contains("has no ticks to replay"), "{e}");
    }
}
