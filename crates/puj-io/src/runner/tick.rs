//! One tick as named stages — read → check → estimate → update → limit → write → record — on the
//! runner's parts, and the loop's own records: the [`TickRecord`] every tick fills, the
//! [`EventRecord`] of a transition, and the [`Observer`] that receives both.

use nalgebra::Vector6;
use puj_core::Pose;
use puj_core::control::{
    ControllerState, Scratch, StepInfo, Target, TaskSpaceController, TickInput,
};

use crate::device::{Sink, Source};
use crate::error::{Error, Result};
use crate::measurement::Measurement;
use crate::reference::Reference;
use crate::safety::{Event, SafetyState, Supervisor, Verdict};

use super::report::VentStatus;

/// The fault causes of a failed device call, up to the error's text: replay reads them back to
/// fail the same call at the same tick ([`crate::replay`]).
pub(crate) mod cause {
    pub const SOURCE: &str = "source failed: ";
    pub const REFERENCE: &str = "reference failed: ";
    pub const SINK: &str = "sink failed: ";
    pub const VENT: &str = "vent failed: ";
    pub const PROGRAM: &str = "program failed: ";
}

/// Receives every tick and every event of a run (the recorder, a progress display).
pub trait Observer {
    /// Called once per tick after the write.
    fn tick(&mut self, record: &TickRecord) -> Result<()>;
    /// Called once per safety transition.
    fn event(&mut self, event: &Event) -> Result<()>;
}

/// An open-loop pressure program the runner commands instead of its controller
/// ([`super::Runner::run_program`]): bring-up measurements (a calibration's steps) that go
/// through the same supervisor (limits, slew, hold, vent), recorder and vents as a run.
pub trait Program {
    /// Writes the pressures to command (`n × 4` Pa, before the supervisor's limits) into
    /// `out`, which holds the previous command, at `elapsed_s` since the start, from this
    /// tick's record (its measurement, `fresh`, and the estimate `q_hat`). `Ok(false)`: the
    /// program is over (this tick writes `out`, then the run ends and vents). Called only on
    /// ticks the supervisor lets control; an error latches a fault (`program failed: …`).
    fn command(
        &mut self,
        elapsed_s: f64,
        record: &TickRecord,
        out: &mut [[f64; 4]],
    ) -> Result<bool>;
}

/// One control tick, everything replay needs. Times are seconds on the run's clock (see
/// [`crate::clock`]); pressures are gauge pressures in Pa, `n × [p1, p2, p3, p4]`.
#[derive(Debug, Clone, PartialEq)]
pub struct TickRecord {
    /// Index of the tick since the run started.
    pub tick: u64,
    /// Start of the tick on the run's clock (s).
    pub now_s: f64,
    /// Measured period handed to the controller (s).
    pub dt_s: f64,
    /// `now_s` minus the tick's deadline (s); ≥ 0 for a late tick.
    pub lateness_s: f64,
    /// Whether `read()` delivered a new measurement this tick.
    pub fresh: bool,
    /// The measurement the tick used: stamps (s), sequence number, `n + 1` frames, `n + 1`
    /// validity flags.
    pub measurement: Measurement,
    /// Target pose in the measurement's world frame (identity rotation for a position target).
    pub target: Pose,
    /// Whether the target is a full pose (else only its translation counts).
    pub target_is_pose: bool,
    /// Target velocity `[v; ω]` (m/s, rad/s, world frame), if the reference gives one.
    pub target_velocity: Option<[f64; 6]>,
    /// Whether the controller step ran this tick.
    pub controller_ran: bool,
    /// The configuration the controller's model estimated from the frames this tick (its
    /// estimate stage): `n × (d1, θ1, θ2, d2)` (m, rad; 4n) for the PUJ model, the PCC
    /// baseline's `n × (φ, ψ, l)` (rad, rad, m; 3n) for it; NaN where the estimate did not run or was
    /// rejected. `None` where the record has no estimate (recordings of layout version 1).
    pub q_hat: Option<Vec<f64>>,
    /// The controller's output before the safety limits (`n × 4` Pa; NaN where it did not run).
    pub command_raw: Vec<[f64; 4]>,
    /// What was written to the sink after the limits (`n × 4` Pa; zeros when vented).
    pub command: Vec<[f64; 4]>,
    /// Safety state after the tick: 0 run, 1 hold, 2 vented, 3 fault (latched).
    pub safety_state: u8,
    /// The controller's diagnostics (position error m, orientation error rad, damping λ,
    /// pressure- and rate-limit flags, the tip load it assumed kg); all zero where the
    /// controller did not run. `load_kg` is NaN where the record has none (recordings of
    /// layout versions 1 and 2).
    pub step: StepInfo,
    /// Wall time of the stages read, check, estimate, update, limit, write, record (ns), in
    /// the order of [`super::STAGES`].
    pub timings_ns: [u32; 7],
    /// True frames `{S0..Sn}` (`n + 1` poses) where the source knows them (simulation).
    pub truth: Option<Vec<Pose>>,
}

impl TickRecord {
    /// A record for `n_segments` segments with every value zero / identity / false (the
    /// measurement as [`Measurement::empty`]), true frames allocated when `truth`, no estimate
    /// (see [`TickRecord::with_q_hat`]): the buffer a runner fills every tick without allocating.
    pub fn new(n_segments: usize, truth: bool) -> Self {
        Self {
            tick: 0,
            now_s: 0.0,
            dt_s: 0.0,
            lateness_s: 0.0,
            fresh: false,
            measurement: Measurement::empty(n_segments + 1),
            target: Pose::identity(),
            target_is_pose: false,
            target_velocity: None,
            controller_ran: false,
            q_hat: None,
            command_raw: vec![[0.0; 4]; n_segments],
            command: vec![[0.0; 4]; n_segments],
            safety_state: 0,
            step: StepInfo::default(),
            timings_ns: [0; 7],
            truth: truth.then(|| vec![Pose::identity(); n_segments + 1]),
        }
    }

    /// This record with room for an estimate of `len` values (the controller's
    /// [`TaskSpaceController::model_dof`]), all NaN.
    pub fn with_q_hat(mut self, len: usize) -> Self {
        self.q_hat = Some(vec![f64::NAN; len]);
        self
    }

    /// Number of segments `n` (the length of `command`).
    pub fn n_segments(&self) -> usize {
        self.command.len()
    }

    /// Copies `other` into `self`, without allocating when their shapes agree (a buffer
    /// [`TickRecord::new`] made for the same run).
    pub fn copy_from(&mut self, other: &TickRecord) {
        // Destructured, so that a new field cannot be left out.
        let TickRecord {
            tick,
            now_s,
            dt_s,
            lateness_s,
            fresh,
            measurement,
            target,
            target_is_pose,
            target_velocity,
            controller_ran,
            q_hat,
            command_raw,
            command,
            safety_state,
            step,
            timings_ns,
            truth,
        } = other;
        self.tick = *tick;
        self.now_s = *now_s;
        self.dt_s = *dt_s;
        self.lateness_s = *lateness_s;
        self.fresh = *fresh;
        self.measurement.copy_from(measurement);
        self.target = *target;
        self.target_is_pose = *target_is_pose;
        self.target_velocity = *target_velocity;
        self.controller_ran = *controller_ran;
        self.q_hat.clone_from(q_hat);
        self.command_raw.clone_from(command_raw);
        self.command.clone_from(command);
        self.safety_state = *safety_state;
        self.step = *step;
        self.timings_ns = *timings_ns;
        self.truth.clone_from(truth);
    }
}

/// A safety-state transition or another notable event.
#[derive(Debug, Clone, PartialEq)]
pub struct EventRecord {
    /// Tick at which it happened.
    pub tick: u64,
    /// Time on the run's clock (s).
    pub now_s: f64,
    /// Safety state before (0 run, 1 hold, 2 vented, 3 fault).
    pub from: u8,
    /// Safety state after.
    pub to: u8,
    /// What caused it, in words.
    pub cause: String,
}

impl From<&Event> for EventRecord {
    /// The record of a supervisor's event, states as their codes.
    fn from(event: &Event) -> Self {
        Self {
            tick: event.tick,
            now_s: event.now_s,
            from: event.from as u8,
            to: event.to as u8,
            cause: event.cause.clone(),
        }
    }
}

/// Vents `sink`, counting the attempt and keeping its result in `status`.
pub(super) fn vent(sink: &mut dyn Sink, status: &mut VentStatus) -> Result<()> {
    status.attempts = status.attempts.saturating_add(1);
    let r = sink.vent();
    status.error = r.as_ref().err().map(ToString::to_string);
    r
}

/// One tick's work on the runner's parts; the stages run in order, each a method, and the
/// runner times them.
pub(super) struct Tick<'a, 'p> {
    pub controller: &'a TaskSpaceController,
    pub state: &'a mut ControllerState,
    pub scratch: &'a mut Scratch,
    pub supervisor: &'a mut Supervisor,
    pub rec: &'a mut TickRecord,
    /// Start of the tick (s).
    pub now: f64,
    /// What the tick does; each stage may make it stricter.
    pub verdict: Verdict,
    /// The reference's target and velocity (set by `check`).
    pub target: Target,
    pub velocity: Option<Vector6<f64>>,
    /// The open-loop program that replaces the controller's step, and the time since the start.
    pub program: Option<(&'a mut (dyn Program + 'p), f64)>,
    /// Set when the program said it is over.
    pub program_done: bool,
}

impl Tick<'_, '_> {
    /// read: the newest measurement; a source error latches a fault.
    pub fn read(&mut self, source: &mut dyn Source) {
        self.rec.fresh = match source.read(&mut self.rec.measurement) {
            Ok(f) => f,
            Err(e) => {
                self.supervisor
                    .fault(self.now, format!("{}{e}", cause::SOURCE));
                false
            }
        };
    }

    /// check: the supervisor's verdict on the measurement (vent after an overrun fault) and the
    /// reference's target at `elapsed_s` since the start.
    pub fn check(&mut self, overrun_fault: bool, reference: &mut dyn Reference, elapsed_s: f64) {
        self.verdict = if overrun_fault {
            Verdict::Vent
        } else {
            self.supervisor.assess(self.now, &self.rec.measurement)
        };
        (self.target, self.velocity) = match reference.at(elapsed_s) {
            Ok(r) => r,
            Err(e) => {
                self.supervisor
                    .fault(self.now, format!("{}{e}", cause::REFERENCE));
                self.verdict = Verdict::Vent;
                (Target::Position(self.rec.target.translation.vector), None)
            }
        };
    }

    /// estimate: the controller's estimate stage (`q̂` from the
    /// measured frames) when the verdict allows control, `q̂` copied into the record; an
    /// estimator rejection latches a fault and vents.
    pub fn estimate(&mut self) {
        if let Some(q) = self.rec.q_hat.as_mut() {
            q.iter_mut().for_each(|v| *v = f64::NAN);
        }
        if self.supervisor.state() == SafetyState::Fault || self.verdict != Verdict::Control {
            return;
        }
        match self
            .controller
            .estimate(self.scratch, &self.rec.measurement.frames)
        {
            Ok(()) => {
                if let Some(q) = self.rec.q_hat.as_mut() {
                    q.copy_from_slice(&self.scratch.q);
                }
            }
            Err(e) => self.reject(e),
        }
    }

    /// update: the rest of the controller step on the estimate when the verdict allows it;
    /// returns the position error it reached.
    pub fn update(&mut self, dt: f64) -> Option<f64> {
        self.rec.controller_ran = false;
        self.rec.step = StepInfo::default();
        let faulted = self.supervisor.state() == SafetyState::Fault;
        if faulted {
            self.verdict = Verdict::Vent;
            return None;
        }
        if self.verdict != Verdict::Control {
            return None;
        }
        if let Some((program, elapsed_s)) = self.program.as_mut() {
            match program.command(*elapsed_s, self.rec, &mut self.state.pressures) {
                Ok(go_on) => {
                    self.rec.controller_ran = true;
                    self.program_done = !go_on;
                }
                Err(e) => {
                    self.supervisor
                        .fault(self.now, format!("{}{e}", cause::PROGRAM));
                    self.verdict = Verdict::Vent;
                }
            }
            return None;
        }
        let input = TickInput {
            frames: &self.rec.measurement.frames,
            target: &self.target,
            target_velocity: self.velocity.as_ref(),
            dt,
        };
        match self
            .controller
            .update_estimated(self.state, self.scratch, &input)
        {
            Ok(info) => {
                self.rec.controller_ran = true;
                self.rec.step = info;
                Some(info.position_error_m)
            }
            Err(e) => {
                self.reject(e);
                None
            }
        }
    }

    /// The controller refused the tick (its estimate or its step): a latched fault, vent.
    fn reject(&mut self, e: puj_core::Error) {
        self.supervisor
            .fault(self.now, format!("controller rejected the tick: {e}"));
        self.verdict = Verdict::Vent;
    }

    /// limit: the controller's command through the supervisor's limits.
    pub fn limit(&mut self) {
        if self.rec.controller_ran {
            self.rec.command_raw.copy_from_slice(&self.state.pressures);
            let (v, _) =
                self.supervisor
                    .limit(self.now, &self.state.pressures, &mut self.rec.command);
            self.verdict = v;
        } else {
            self.rec
                .command_raw
                .iter_mut()
                .for_each(|p| *p = [f64::NAN; 4]);
        }
    }

    /// write: the command (or the held one) to the sink, or a vent; a failed write latches a
    /// fault and vents, a failed vent is retried once.
    pub fn write(&mut self, sink: &mut dyn Sink, vent_status: &mut VentStatus) {
        let now = self.now;
        if matches!(self.verdict, Verdict::Control | Verdict::Hold) {
            if self.verdict == Verdict::Hold {
                self.rec
                    .command
                    .copy_from_slice(self.supervisor.last_command());
                self.supervisor.held(now);
            }
            if let Err(e) = sink.write(&self.rec.command) {
                self.supervisor.fault(now, format!("{}{e}", cause::SINK));
                self.verdict = Verdict::Vent;
            }
        }
        if self.verdict == Verdict::Vent {
            self.rec.command.iter_mut().for_each(|p| *p = [0.0; 4]);
            if let Err(e) = vent(sink, vent_status) {
                // Try once more; the fault is latched either way.
                self.supervisor.fault(now, format!("{}{e}", cause::VENT));
                let _ = vent(sink, vent_status);
            }
            self.supervisor.vented(now);
        }
    }

    /// record: completes the tick record (times, target, state, stage times, the true frames
    /// where the source knows them) and hands the new events and the record to `observing`.
    /// One true-frames buffer moves between the record and `spare_truth`: no allocation.
    pub fn record(
        &mut self,
        timing: &TickTiming,
        source: &mut dyn Source,
        spare_truth: &mut Vec<Pose>,
        observing: &mut Observing<'_>,
    ) {
        let rec = &mut *self.rec;
        rec.tick = timing.tick;
        rec.now_s = self.now;
        rec.dt_s = timing.dt_s;
        rec.lateness_s = timing.lateness_s;
        let (target_pose, is_pose) = match self.target {
            Target::Position(p) => (Pose::from_parts(p.into(), Default::default()), false),
            Target::Pose(p) => (p, true),
        };
        rec.target = target_pose;
        rec.target_is_pose = is_pose;
        rec.target_velocity = self
            .velocity
            .map(|v: Vector6<f64>| [v[0], v[1], v[2], v[3], v[4], v[5]]);
        rec.safety_state = self.supervisor.state() as u8;
        rec.timings_ns = timing.stages_ns;
        let mut buf = rec
            .truth
            .take()
            .unwrap_or_else(|| std::mem::take(spare_truth));
        if source.truth(&mut buf) {
            rec.truth = Some(buf);
        } else {
            *spare_truth = buf;
        }
        observing.events(self.supervisor);
        observing.tick(rec);
    }
}

/// When a tick ran and how long its stages took.
pub(super) struct TickTiming {
    /// Index of the tick since the start.
    pub tick: u64,
    /// Measured period handed to the controller (s).
    pub dt_s: f64,
    /// Start minus deadline (s).
    pub lateness_s: f64,
    /// Wall time of the stages, in the order of [`super::STAGES`] (the record stage's is the
    /// previous tick's).
    pub stages_ns: [u32; 7],
}

/// The run's observer, the events it has been told, and its first error (which ends the run).
pub(super) struct Observing<'o> {
    observer: Option<&'o mut dyn Observer>,
    events_seen: usize,
    /// The observer's first error.
    pub error: Option<Error>,
}

impl<'o> Observing<'o> {
    pub fn new(observer: Option<&'o mut dyn Observer>) -> Self {
        Self {
            observer,
            events_seen: 0,
            error: None,
        }
    }

    /// Hands the supervisor's events since the last call to the observer.
    pub fn events(&mut self, supervisor: &Supervisor) {
        if let Some(obs) = self.observer.as_deref_mut() {
            for e in &supervisor.events()[self.events_seen..] {
                if let Err(err) = obs.event(e) {
                    self.error.get_or_insert(err);
                }
            }
        }
        self.events_seen = supervisor.events().len();
    }

    /// Hands a tick's record to the observer.
    pub fn tick(&mut self, rec: &TickRecord) {
        if let Some(obs) = self.observer.as_deref_mut()
            && let Err(err) = obs.tick(rec)
        {
            self.error.get_or_insert(err);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, Vector3};

    /// A record of `n` segments in which every field differs from [`TickRecord::new`]'s.
    fn filled(n: usize) -> TickRecord {
        let mut r = TickRecord::new(n, true).with_q_hat(4 * n);
        r.tick = 7;
        r.now_s = 1.25;
        r.dt_s = 0.05;
        r.lateness_s = 1e-4;
        r.fresh = true;
        r.measurement.stamp_s = 1.24;
        r.measurement.device_stamp_s = Some(3.5);
        r.measurement.seq = 99;
        r.measurement.valid.fill(true);
        for (k, f) in r.measurement.frames.iter_mut().enumerate() {
            f.translation = Translation3::new(0.0, 0.01 * k as f64, 0.15 * k as f64);
        }
        r.target.translation = Translation3::new(0.1, 0.0, 0.55);
        r.target_is_pose = true;
        r.target_velocity = Some([0.01, 0.0, -0.02, 0.0, 0.0, 0.1]);
        r.controller_ran = true;
        r.q_hat.as_mut().unwrap().fill(0.2);
        r.command_raw.fill([1.0e4, 2.0e4, 3.0e4, 4.0e4]);
        r.command.fill([1.0e4, 2.0e4, 3.0e4, 0.0]);
        r.safety_state = 1;
        r.step.position_error_m = 0.003;
        r.step.load_kg = 0.25;
        r.timings_ns = [1, 2, 3, 4, 5, 6, 7];
        for (k, f) in r.truth.as_mut().unwrap().iter_mut().enumerate() {
            f.translation.vector = Vector3::new(0.001, 0.0, 0.15 * k as f64);
        }
        r
    }

    #[test]
    fn copy_from_copies_every_field_into_the_same_buffers() {
        let source = filled(4);
        let mut slot = TickRecord::new(4, true).with_q_hat(16);
        assert_ne!(slot, source);
        let buffers = |r: &TickRecord| {
            (
                r.measurement.frames.as_ptr() as usize,
                r.command.as_ptr() as usize,
                r.command_raw.as_ptr() as usize,
                r.q_hat.as_ref().unwrap().as_ptr() as usize,
                r.truth.as_ref().unwrap().as_ptr() as usize,
            )
        };
        let before = buffers(&slot);
        slot.copy_from(&source);
        assert_eq!(slot, source);
        assert_eq!(buffers(&slot), before, "copied in place, not reallocated");
    }
}
