//! Replay: re-runs the controller on recorded ticks and checks that every estimate `q̂` and
//! every tip-load estimate (where the recording has them) and every command comes out bit for
//! bit as recorded (the same build of the core, the same config).
//!
//! [`Replay`] is source, sink, clock and reference at once (use it through [`crate::Shared`]):
//! the clock reads the recorded tick times (so lateness, skipped ticks and measured periods
//! repeat), the source delivers the recorded measurement on the ticks where one was fresh, and
//! the reference gives the recorded target. A device failure is an input of the run: the fault
//! events of a recording say at which tick the source, the reference, the sink's write or its
//! vent failed, and the replay fails there too ([`Replay::with_events`]), so a run that ended in
//! a device fault replays exactly. [`TickLog`] keeps the ticks of a run in memory.

use std::collections::BTreeMap;

use nalgebra::Vector6;
use puj_core::Pose;
use puj_core::control::Target;

use crate::clock::Clock;
use crate::device::{Shared, Sink, Source};
use crate::error::{Error, Result};
use crate::measurement::Measurement;
use crate::record::Recording;
use crate::reference::Reference;
use crate::runner::{Devices, EventRecord, Observer, RunOptions, Runner, TickRecord, cause};
use crate::safety::{Event, SafetyState};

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

/// The device calls of a tick, each of which a recorded run can have seen fail.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Call {
    Source,
    Reference,
    Write,
    Vent,
}

impl Call {
    /// The cause the runner gives the fault of a failed call, up to the error's text.
    const CAUSES: [(Call, &'static str); 4] = [
        (Call::Source, cause::SOURCE),
        (Call::Reference, cause::REFERENCE),
        (Call::Write, cause::SINK),
        (Call::Vent, cause::VENT),
    ];
}

/// Recorded ticks played back as source, sink, clock and reference.
#[derive(Debug, Clone)]
pub struct Replay {
    ticks: Vec<TickRecord>,
    index: usize,
    /// The failed call of a tick and the recorded error's text, by tick.
    failures: BTreeMap<u64, (Call, String)>,
}

impl Replay {
    /// Plays `ticks` (in recorded order; at least one), every device call succeeding.
    pub fn new(ticks: Vec<TickRecord>) -> Result<Self> {
        if ticks.is_empty() {
            return Err(Error::Input {
                argument: "recording".into(),
                message: "has no ticks to replay".into(),
            });
        }
        Ok(Self {
            ticks,
            index: 0,
            failures: BTreeMap::new(),
        })
    }

    /// Fails the device calls that failed in the recorded run: a fault event (to state 3)
    /// whose cause is a failed source, reference, sink write or vent fails that call at the
    /// event's tick. Other events change nothing.
    pub fn with_events(mut self, events: &[EventRecord]) -> Self {
        for e in events.iter().filter(|e| e.to == SafetyState::Fault as u8) {
            if let Some((call, rest)) = Call::CAUSES
                .iter()
                .find_map(|(c, p)| e.cause.strip_prefix(p).map(|r| (*c, r)))
            {
                self.failures.insert(e.tick, (call, rest.to_owned()));
            }
        }
        self
    }

    fn current(&self) -> &TickRecord {
        &self.ticks[self.index.min(self.ticks.len() - 1)]
    }

    /// The recorded failure of `call` at the current tick, if it failed there.
    fn failure(&self, call: Call) -> Result<()> {
        match self.failures.get(&self.current().tick) {
            Some((c, message)) if *c == call => Err(Error::Device {
                device: "replay".into(),
                message: format!("as recorded: {message}"),
            }),
            _ => Ok(()),
        }
    }
}

impl Source for Replay {
    fn read(&mut self, out: &mut Measurement) -> Result<bool> {
        self.failure(Call::Source)?;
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

impl Sink for Replay {
    fn write(&mut self, _pressures: &[[f64; 4]]) -> Result<()> {
        self.failure(Call::Write)
    }

    fn vent(&mut self) -> Result<()> {
        self.failure(Call::Vent)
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
        self.failure(Call::Reference)?;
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
    /// Ticks whose estimate or load estimate (where the recording has them), command (raw or
    /// limited) or safety state differ in any bit.
    pub mismatches: usize,
    /// The first differing tick: (tick, what differed: `"estimate"`, `"load"`, `"command_raw"`,
    /// `"command"` or `"safety_state"`, the earliest stage of the tick that differs).
    pub first_mismatch: Option<(u64, String)>,
}

impl ReplayCheck {
    /// Whether every tick was reproduced exactly.
    pub fn exact(&self) -> bool {
        self.mismatches == 0 && self.recorded == self.replayed
    }
}

fn same(a: &[[f64; 4]], b: &[[f64; 4]]) -> bool {
    same_bits(a.as_flattened(), b.as_flattened())
}

fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Whether the replayed estimate is the recorded one; a record without an estimate (layout
/// version 1) is not compared.
fn same_estimate(recorded: Option<&[f64]>, replayed: Option<&[f64]>) -> bool {
    match (recorded, replayed) {
        (Some(a), Some(b)) => same_bits(a, b),
        (Some(_), None) => false,
        (None, _) => true,
    }
}

/// Whether the replayed load estimate (`step.load_kg`) is the recorded one; a record without
/// one (NaN: layout versions 1 and 2 — the runner records 0 or a finite estimate) is not
/// compared.
fn same_load(recorded: f64, replayed: f64) -> bool {
    recorded.is_nan() || recorded.to_bits() == replayed.to_bits()
}

/// Re-runs `runner` (built from the recording's config, started from the recorded start
/// pressures) on the recorded `ticks` and compares each command bit for bit; every device call
/// succeeds (use [`check_recording`] for a run that can have ended in a device fault).
pub fn check(runner: &mut Runner, ticks: Vec<TickRecord>) -> Result<(ReplayCheck, TickLog)> {
    check_replay(runner, Replay::new(ticks)?)
}

/// Re-runs `runner` (built from the recording's config, started from the recorded start
/// pressures) on the ticks of `recording`, the device calls failing where they failed in the
/// recorded run ([`Replay::with_events`]), and compares each command bit for bit.
pub fn check_recording(
    runner: &mut Runner,
    recording: &Recording,
) -> Result<(ReplayCheck, TickLog)> {
    let replay = Replay::new(recording.ticks().collect())?.with_events(&recording.events);
    check_replay(runner, replay)
}

fn check_replay(runner: &mut Runner, replay: Replay) -> Result<(ReplayCheck, TickLog)> {
    let n_ticks = replay.ticks.len() as u64;
    // `Replay::new` refused an empty list.
    let (first, last) = (
        replay.ticks[0].now_s,
        replay.ticks[n_ticks as usize - 1].now_s,
    );
    let replay = Shared::new(replay);
    let (mut source, mut clock, mut reference) = (replay.clone(), replay.clone(), replay.clone());
    let mut sink = replay.clone();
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
        let what = if !same_estimate(r.q_hat.as_deref(), p.q_hat.as_deref()) {
            Some("estimate")
        } else if !same_load(r.step.load_kg, p.step.load_kg) {
            Some("load")
        } else if !same(&r.command_raw, &p.command_raw) {
            Some("command_raw")
        } else if !same(&r.command, &p.command) {
            Some("command")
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
