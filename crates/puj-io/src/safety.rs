//! The safety supervisor: a pure state machine between the controller and any sink.
//!
//! Time is passed in (s, the run's time base), so every rule is tested on a mock clock. Per tick
//! the runner asks [`Supervisor::assess`] whether the measurement may be controlled on, passes
//! the controller's output through [`Supervisor::limit`], and reports faults (estimator
//! rejections, sink errors, overruns). The rules (`[safety]`, see `docs/architecture.md`):
//!
//! * every command that reaches a sink is finite, within `[0, max_pressure_pa]` and changes by
//!   at most `max_pressure_rate_pa_s · Δt` per chamber since the previous write — whatever the
//!   controller produced; a non-finite command vents and latches;
//! * a measurement older than `stale_after_periods` periods, or stamped more than
//!   [`FUTURE_TOLERANCE_S`] in the future, or with any frame not valid → [`SafetyState::Hold`]:
//!   the last good command is written again and the controller does not run (its integrators
//!   freeze); a valid, fresh measurement within `hold_s` resumes without a pressure jump; after
//!   `hold_s` the valves vent and the fault latches. The period that staleness counts is the
//!   longer of the control period and the source's own frame interval ([`FrameInterval`],
//!   measured from the stamps of new frames, at most `hold_s`), so a source slower than the
//!   loop is not stale between two of its frames;
//! * an estimator rejection, a source or sink error, or `max_overrun_streak` overruns in a row →
//!   vent at once and latch ([`SafetyState::Fault`]); only [`Supervisor::reset`] leaves it;
//! * every transition is an [`Event`] with its cause, except brief holds in a burst: a hold
//!   that starts within [`HOLD_EVENT_GAP_S`] of the last logged recovery, and its recovery, are
//!   not logged one by one; the next logged event says how many there were. A hold that does
//!   not recover is always logged (at its start) before the fault it becomes.

use puj_core::Config;

use crate::measurement::Measurement;

/// The supervisor's state; the `u8` values are those of the recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum SafetyState {
    /// Commands flow.
    Run = 0,
    /// Holding the last good command while measurements are stale or invalid.
    Hold = 1,
    /// The run ended normally; valves vented.
    Stopped = 2,
    /// A fault latched; valves vented until [`Supervisor::reset`].
    Fault = 3,
}

impl SafetyState {
    /// Lower-case name (`"run"`, `"hold"`, `"stopped"`, `"fault"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Run => "run",
            Self::Hold => "hold",
            Self::Stopped => "stopped",
            Self::Fault => "fault",
        }
    }
}

/// What the runner does this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Run the controller and write its (limited) command.
    Control,
    /// Write the last good command again; do not run the controller.
    Hold,
    /// Vent.
    Vent,
}

/// A state transition and its cause.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Tick index of the run.
    pub tick: u64,
    /// Time of the transition (s).
    pub now_s: f64,
    pub from: SafetyState,
    pub to: SafetyState,
    /// What caused it, for people.
    pub cause: String,
}

/// How far in the future a measurement's stamp may be (s) before it is invalid: stamps of other
/// processes on the same `CLOCK_MONOTONIC` differ from the loop's `now` by scheduling and
/// rounding only.
pub const FUTURE_TOLERANCE_S: f64 = 0.05;

/// Holds starting within this long (s) of the last logged recovery are coalesced in the event
/// log (see the module documentation).
pub const HOLD_EVENT_GAP_S: f64 = 1.0;

/// The numbers the supervisor enforces, resolved from a [`Config`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Highest pressure of any command (Pa).
    pub max_pressure_pa: f64,
    /// Largest change per chamber per second (Pa/s).
    pub max_pressure_rate_pa_s: f64,
    /// Age of a measurement beyond which it is stale (s), at the control period; a slower
    /// source stretches it to `stale_after_periods` of its frame interval.
    pub stale_after_s: f64,
    /// Periods (of the control loop or of the source, the longer) after which a measurement is
    /// stale.
    pub stale_after_periods: f64,
    /// How far in the future a stamp may be (s); see [`FUTURE_TOLERANCE_S`].
    pub future_tolerance_s: f64,
    /// Hold before venting (s).
    pub hold_s: f64,
    /// Overruns in a row that latch a fault.
    pub max_overrun_streak: u32,
}

impl Limits {
    /// The `[safety]` limits of `config` at control period `period_s`.
    pub fn from_config(config: &Config, period_s: f64) -> Self {
        let s = &config.safety;
        Self {
            max_pressure_pa: config.pressure_cap_pa(),
            max_pressure_rate_pa_s: s
                .max_pressure_rate_pa_s
                .unwrap_or(config.controller.max_pressure_rate_pa_s),
            stale_after_s: s.stale_after_periods * period_s,
            stale_after_periods: s.stale_after_periods,
            future_tolerance_s: FUTURE_TOLERANCE_S,
            hold_s: s.hold_s,
            max_overrun_streak: s.max_overrun_streak,
        }
    }
}

/// A robust running estimate of the interval between a source's new frames (s), from their
/// stamps: the mean of the first [`FrameInterval::WARM_UP`] intervals, then each new interval
/// moves the estimate by a quarter of its difference but by at most 1/16 of the estimate, so
/// single long gaps (or bursts) barely move it while a changed rate is followed within a few
/// dozen frames. O(1), no allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameInterval {
    last_stamp_s: f64,
    estimate_s: f64,
    intervals: u32,
}

impl Default for FrameInterval {
    fn default() -> Self {
        Self {
            last_stamp_s: f64::NAN,
            estimate_s: f64::NAN,
            intervals: 0,
        }
    }
}

impl FrameInterval {
    /// Intervals averaged before the estimate turns robust.
    pub const WARM_UP: u32 = 8;

    /// Takes the stamp of the newest measurement (a repeated stamp is no new frame).
    pub fn observe(&mut self, stamp_s: f64) {
        if !stamp_s.is_finite() || stamp_s == self.last_stamp_s {
            return;
        }
        let dt = stamp_s - self.last_stamp_s;
        self.last_stamp_s = stamp_s;
        if dt.is_nan() || dt <= 0.0 {
            return;
        }
        self.intervals = self.intervals.saturating_add(1);
        let e = self.estimate_s;
        self.estimate_s = if self.intervals == 1 {
            dt
        } else if self.intervals <= Self::WARM_UP {
            e + (dt - e) / f64::from(self.intervals)
        } else {
            e + (0.25 * (dt - e)).clamp(-e / 16.0, e / 16.0)
        };
    }

    /// The estimate (s); NaN before two frames.
    pub fn estimate_s(&self) -> f64 {
        self.estimate_s
    }
}

/// The safety supervisor of one run. See the module documentation for its rules.
#[derive(Debug, Clone)]
pub struct Supervisor {
    limits: Limits,
    frame_interval: FrameInterval,
    stale_after_s: f64,
    /// Start (tick, s) of a hold that is not logged (coalesced), until it recovers or faults.
    unlogged_hold: Option<(u64, f64)>,
    /// Holds not logged since the last logged event.
    unlogged_holds: u32,
    /// Time of the last logged recovery (s).
    last_recovery_s: f64,
    state: SafetyState,
    tick: u64,
    hold_since_s: f64,
    overrun_streak: u32,
    last: Vec<[f64; 4]>,
    last_write_s: f64,
    events: Vec<Event>,
}

/// Slack on time comparisons (s): stamps that are equal up to rounding count as equal.
const TIME_SLACK_S: f64 = 1e-9;

impl Supervisor {
    /// A supervisor for `n` segments, in [`SafetyState::Run`], whose last command is `initial`
    /// (n × `[p1..p4]` Pa: what the valves hold at the start), written at `now_s`.
    pub fn new(limits: Limits, initial: &[[f64; 4]], now_s: f64) -> Self {
        Self {
            limits,
            frame_interval: FrameInterval::default(),
            stale_after_s: limits.stale_after_s,
            unlogged_hold: None,
            unlogged_holds: 0,
            last_recovery_s: f64::NEG_INFINITY,
            state: SafetyState::Run,
            tick: 0,
            hold_since_s: f64::NAN,
            overrun_streak: 0,
            last: initial.to_vec(),
            last_write_s: now_s,
            events: Vec::with_capacity(16),
        }
    }

    /// The limits in force.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The current state.
    pub fn state(&self) -> SafetyState {
        self.state
    }

    /// Every transition so far.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// The last command that was let through (zeros after a vent).
    pub fn last_command(&self) -> &[[f64; 4]] {
        &self.last
    }

    /// Sets the tick index that events carry.
    pub fn begin_tick(&mut self, tick: u64) {
        self.tick = tick;
    }

    /// The age beyond which a measurement is stale now (s): see the module documentation.
    pub fn stale_after_s(&self) -> f64 {
        self.stale_after_s
    }

    /// The source's frame interval as estimated so far (s; NaN before two frames).
    pub fn frame_interval_s(&self) -> f64 {
        self.frame_interval.estimate_s()
    }

    fn go(&mut self, now_s: f64, to: SafetyState, mut cause: String) {
        if self.state == to {
            return;
        }
        if self.unlogged_holds > 0 {
            use std::fmt::Write;
            let n = self.unlogged_holds;
            let _ = write!(
                cause,
                " ({n} brief hold{} before not logged one by one)",
                if n == 1 { "" } else { "s" }
            );
            self.unlogged_holds = 0;
        }
        self.events.push(Event {
            tick: self.tick,
            now_s,
            from: self.state,
            to,
            cause,
        });
        self.state = to;
    }

    /// Judges the newest measurement `m` at `now_s`.
    pub fn assess(&mut self, now_s: f64, m: &Measurement) -> Verdict {
        if matches!(self.state, SafetyState::Fault | SafetyState::Stopped) {
            return Verdict::Vent;
        }
        if m.stamp_s.is_finite() && m.stamp_s != self.frame_interval.last_stamp_s {
            self.frame_interval.observe(m.stamp_s);
            let interval = self.frame_interval.estimate_s();
            self.stale_after_s = if interval.is_nan() {
                self.limits.stale_after_s
            } else {
                let interval = interval.min(self.limits.hold_s);
                self.limits
                    .stale_after_s
                    .max(self.limits.stale_after_periods * interval)
            };
        }
        let age = now_s - m.stamp_s;
        let stale_after_s = self.stale_after_s;
        let stale = age.is_nan() || age > stale_after_s + TIME_SLACK_S;
        let tolerance_s = self.limits.future_tolerance_s;
        let future = age < -(tolerance_s + TIME_SLACK_S);
        let invalid = if stale || future {
            None
        } else {
            m.valid.iter().position(|v| !v)
        };
        // The cause text, built only for a transition (a hold tick would discard it).
        let cause = || {
            if future {
                format!(
                    "measurement stamped {:.3} s in the future (> {:.3} s tolerance)",
                    -age, tolerance_s
                )
            } else if !stale {
                let i = invalid.unwrap_or_default();
                format!("frame {i} not valid (not tracked)")
            } else if m.stamp_s.is_finite() {
                format!(
                    "measurement stale: {:.1} ms old > {:.1} ms",
                    age * 1e3,
                    stale_after_s * 1e3
                )
            } else {
                "no measurement yet".to_owned()
            }
        };
        let problem = stale || future || invalid.is_some();
        match (problem, self.state) {
            (false, SafetyState::Hold) => {
                if self.unlogged_hold.take().is_some() {
                    self.state = SafetyState::Run;
                } else {
                    let held = now_s - self.hold_since_s;
                    self.go(
                        now_s,
                        SafetyState::Run,
                        format!("recovered after {:.1} ms", held * 1e3),
                    );
                    self.last_recovery_s = now_s;
                }
                Verdict::Control
            }
            (false, _) => Verdict::Control,
            (true, SafetyState::Run) => {
                self.hold_since_s = now_s;
                if now_s - self.last_recovery_s < HOLD_EVENT_GAP_S && self.limits.hold_s > 0.0 {
                    self.unlogged_hold = Some((self.tick, now_s));
                    self.unlogged_holds = self.unlogged_holds.saturating_add(1);
                    self.state = SafetyState::Hold;
                } else {
                    self.go(now_s, SafetyState::Hold, cause());
                }
                self.hold_or_vent(now_s)
            }
            (true, _) => {
                if self.hold_or_vent(now_s) == Verdict::Vent {
                    self.log_unlogged_hold(cause());
                    self.fault(
                        now_s,
                        format!(
                            "no good measurement for {:.1} ms ≥ hold_s: {}",
                            (now_s - self.hold_since_s) * 1e3,
                            cause()
                        ),
                    );
                    return Verdict::Vent;
                }
                Verdict::Hold
            }
        }
    }

    /// Logs the hold in progress that was coalesced, at its start: it did not stay brief.
    fn log_unlogged_hold(&mut self, cause: String) {
        if let Some((tick, now_s)) = self.unlogged_hold.take() {
            self.unlogged_holds -= 1;
            self.state = SafetyState::Run;
            let t = self.tick;
            self.tick = tick;
            self.go(now_s, SafetyState::Hold, cause);
            self.tick = t;
        }
    }

    fn hold_or_vent(&mut self, now_s: f64) -> Verdict {
        if now_s - self.hold_since_s + TIME_SLACK_S >= self.limits.hold_s {
            if self.state == SafetyState::Hold && self.limits.hold_s == 0.0 {
                self.fault(now_s, "no good measurement and hold_s = 0".to_owned());
            }
            Verdict::Vent
        } else {
            Verdict::Hold
        }
    }

    /// Latches a fault with `cause` (the runner vents).
    pub fn fault(&mut self, now_s: f64, cause: String) {
        if self.state != SafetyState::Fault {
            if self.unlogged_hold.is_some() {
                self.log_unlogged_hold("a brief hold".to_owned());
            }
            self.go(now_s, SafetyState::Fault, cause);
        }
    }

    /// Clears a latched fault: back to [`SafetyState::Run`] from vented valves.
    pub fn reset(&mut self, now_s: f64) {
        if self.state == SafetyState::Fault {
            self.last.iter_mut().for_each(|p| *p = [0.0; 4]);
            self.last_write_s = now_s;
            self.go(now_s, SafetyState::Run, "reset".to_owned());
        }
    }

    /// Ends the run normally (the runner vents).
    pub fn stop(&mut self, now_s: f64, cause: &str) {
        if self.state != SafetyState::Fault {
            if self.unlogged_hold.is_some() {
                self.log_unlogged_hold("a brief hold".to_owned());
            }
            self.go(now_s, SafetyState::Stopped, cause.to_owned());
        }
    }

    /// Records that the valves were vented at `now_s`.
    pub fn vented(&mut self, now_s: f64) {
        self.last.iter_mut().for_each(|p| *p = [0.0; 4]);
        self.last_write_s = now_s;
    }

    /// Passes the controller's `raw` command through the limits into `out` (both n × 4 Pa) and
    /// returns whether to write it ([`Verdict::Control`]; `out` then holds the command) or to
    /// vent (a non-finite value latched a fault). `out` becomes the last command, written at
    /// `now_s`. Returns also whether any limit changed a value.
    pub fn limit(&mut self, now_s: f64, raw: &[[f64; 4]], out: &mut [[f64; 4]]) -> (Verdict, bool) {
        if let Some((i, k, v)) = raw.iter().enumerate().find_map(|(i, p)| {
            p.iter()
                .enumerate()
                .find(|(_, v)| !v.is_finite())
                .map(|(k, v)| (i, k, *v))
        }) {
            self.fault(
                now_s,
                format!("non-finite command refused: pressures[{i}, {k}] = {v}"),
            );
            return (Verdict::Vent, false);
        }
        let dt = (now_s - self.last_write_s).max(0.0);
        let step = self.limits.max_pressure_rate_pa_s * dt;
        let hi = self.limits.max_pressure_pa;
        let mut limited = false;
        for ((o, r), l) in out.iter_mut().zip(raw).zip(&self.last) {
            for k in 0..4 {
                let v = r[k].clamp(0.0, hi).clamp(l[k] - step, l[k] + step);
                limited |= v != r[k];
                o[k] = v;
            }
        }
        self.last.copy_from_slice(out);
        self.last_write_s = now_s;
        (Verdict::Control, limited)
    }

    /// Marks the last command as written again at `now_s` (a hold tick).
    pub fn held(&mut self, now_s: f64) {
        self.last_write_s = now_s;
    }

    /// Counts `skipped` overrun ticks at `now_s` (0: the tick was on time, the streak ends).
    /// Returns `true` when the streak reached `max_overrun_streak` and a fault latched.
    pub fn overrun(&mut self, now_s: f64, skipped: u64) -> bool {
        if skipped == 0 {
            self.overrun_streak = 0;
            return false;
        }
        self.overrun_streak = self.overrun_streak.saturating_add(1);
        if self.overrun_streak >= self.limits.max_overrun_streak {
            self.fault(
                now_s,
                format!(
                    "{} overruns in a row (max_overrun_streak = {})",
                    self.overrun_streak, self.limits.max_overrun_streak
                ),
            );
            return true;
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::{Clock, ManualClock};
    use proptest::prelude::*;
    use puj_core::Pose;

    const PERIOD: f64 = 0.05;

    fn limits() -> Limits {
        Limits {
            max_pressure_pa: 2.0e5,
            max_pressure_rate_pa_s: 1.0e5,
            stale_after_s: 2.0 * PERIOD,
            stale_after_periods: 2.0,
            future_tolerance_s: FUTURE_TOLERANCE_S,
            hold_s: 0.25,
            max_overrun_streak: 3,
        }
    }

    fn measurement(stamp_s: f64) -> Measurement {
        Measurement::new(stamp_s, 0, vec![Pose::identity(); 3])
    }

    fn supervisor(now: f64) -> Supervisor {
        Supervisor::new(limits(), &[[1.0e4; 4]; 2], now)
    }

    #[test]
    fn limits_resolve_from_config_defaults() {
        let c = Config::paper_arm();
        let l = Limits::from_config(&c, 0.05);
        assert_eq!(l.max_pressure_pa, c.actuation.max_pressure_pa);
        assert_eq!(
            l.max_pressure_rate_pa_s,
            c.controller.max_pressure_rate_pa_s
        );
        assert!((l.stale_after_s - 0.1).abs() < 1e-15);
    }

    #[test]
    fn stale_after_exactly_stale_after_periods() {
        let mut clock = ManualClock::at(10.0);
        let mut s = supervisor(clock.now());
        let m = measurement(10.0);
        // On ticks of the control period, the measurement is fresh up to two periods old …
        for _ in 0..2 {
            clock.advance(PERIOD);
            assert_eq!(s.assess(clock.now(), &m), Verdict::Control);
        }
        assert_eq!(s.state(), SafetyState::Run);
        // … and stale the instant it is older.
        clock.advance(1e-6);
        assert_eq!(s.assess(clock.now(), &m), Verdict::Hold);
        assert_eq!(s.state(), SafetyState::Hold);
        assert!(s.events()[0].cause.contains("stale"), "{:?}", s.events());
    }

    /// The hold and the fault name the problem of the measurement that caused them.
    #[test]
    fn hold_and_fault_causes_name_the_problem() {
        let mut clock = ManualClock::at(0.0);
        let mut s = supervisor(0.0);
        let mut m = measurement(0.0);
        m.valid[1] = false;
        while clock.now() < 0.25 {
            m.stamp_s = clock.now();
            assert_eq!(s.assess(clock.now(), &m), Verdict::Hold);
            clock.advance(PERIOD);
        }
        m.stamp_s = clock.now();
        assert_eq!(s.assess(clock.now(), &m), Verdict::Vent);
        let causes: Vec<_> = s.events().iter().map(|e| e.cause.as_str()).collect();
        assert_eq!(
            causes,
            [
                "frame 1 not valid (not tracked)",
                "no good measurement for 250.0 ms ≥ hold_s: frame 1 not valid (not tracked)",
            ]
        );
    }

    #[test]
    fn vents_after_hold_s_and_latches() {
        let mut clock = ManualClock::at(0.0);
        let mut s = supervisor(0.0);
        let m = measurement(0.0);
        clock.advance(0.1 + 1e-6);
        assert_eq!(s.assess(clock.now(), &m), Verdict::Hold);
        let hold_start = clock.now();
        while clock.now() + PERIOD < hold_start + 0.25 - 1e-6 {
            clock.advance(PERIOD);
            assert_eq!(
                s.assess(clock.now(), &m),
                Verdict::Hold,
                "t = {}",
                clock.now()
            );
        }
        clock.now_s = hold_start + 0.25;
        assert_eq!(s.assess(clock.now(), &m), Verdict::Vent);
        assert_eq!(s.state(), SafetyState::Fault);
        // Latched: fresh, valid measurements do not resume.
        clock.advance(PERIOD);
        assert_eq!(
            s.assess(clock.now(), &measurement(clock.now())),
            Verdict::Vent
        );
        s.reset(clock.now());
        assert_eq!(s.state(), SafetyState::Run);
        assert_eq!(
            s.last_command(),
            &[[0.0; 4]; 2],
            "after a reset the valves are vented"
        );
        assert_eq!(
            s.assess(clock.now(), &measurement(clock.now())),
            Verdict::Control
        );
        let to: Vec<_> = s.events().iter().map(|e| e.to).collect();
        assert_eq!(
            to,
            [SafetyState::Hold, SafetyState::Fault, SafetyState::Run]
        );
    }

    #[test]
    fn recovery_within_hold_is_bumpless() {
        let mut s = supervisor(0.0);
        let mut out = [[0.0; 4]; 2];
        assert_eq!(
            s.limit(0.05, &[[2.0e4; 4]; 2], &mut out).0,
            Verdict::Control
        );
        let good = out;
        // Frame 1 drops out for 0.15 s: hold the last good command.
        let mut m = measurement(0.1);
        m.valid[1] = false;
        assert_eq!(s.assess(0.1, &m), Verdict::Hold);
        assert!(s.events()[0].cause.contains("frame 1"), "{:?}", s.events());
        s.held(0.1);
        assert_eq!(s.last_command(), &good);
        assert_eq!(s.assess(0.2, &m), Verdict::Hold);
        s.held(0.2);
        // Back within hold_s: control resumes from the held command, rate-limited from it.
        assert_eq!(s.assess(0.25, &measurement(0.25)), Verdict::Control);
        assert_eq!(s.state(), SafetyState::Run);
        let (_, limited) = s.limit(0.25, &[[2.0e5; 4]; 2], &mut out);
        assert!(limited);
        for (o, g) in out.iter().zip(&good) {
            for k in 0..4 {
                assert!((o[k] - g[k] - 1.0e5 * 0.05).abs() < 1e-6, "{o:?} vs {g:?}");
            }
        }
    }

    #[test]
    fn non_finite_command_vents_and_latches() {
        let mut s = supervisor(0.0);
        let mut out = [[0.0; 4]; 2];
        let (v, _) = s.limit(0.05, &[[1.0, 2.0, f64::NAN, 3.0], [0.0; 4]], &mut out);
        assert_eq!(v, Verdict::Vent);
        assert_eq!(s.state(), SafetyState::Fault);
        assert!(
            s.events()[0].cause.contains("pressures[0, 2] = NaN"),
            "{:?}",
            s.events()
        );
    }

    #[test]
    fn overrun_streak_latches() {
        let mut s = supervisor(0.0);
        assert!(!s.overrun(0.1, 1));
        assert!(!s.overrun(0.2, 0), "an on-time tick ends the streak");
        assert!(!s.overrun(0.3, 1));
        assert!(!s.overrun(0.4, 2));
        assert!(s.overrun(0.5, 1));
        assert_eq!(s.state(), SafetyState::Fault);
        assert!(
            s.events()[0].cause.contains("3 overruns"),
            "{:?}",
            s.events()
        );
    }

    #[test]
    fn no_measurement_yet_holds_then_vents() {
        let mut s = supervisor(0.0);
        let m = Measurement::empty(3);
        assert_eq!(s.assess(0.0, &m), Verdict::Hold);
        assert!(s.events()[0].cause.contains("no measurement yet"));
        assert_eq!(s.assess(0.3, &m), Verdict::Vent);
    }

    #[test]
    fn frame_interval_follows_the_rate_and_shrugs_off_single_gaps() {
        let mut f = FrameInterval::default();
        assert!(f.estimate_s().is_nan());
        let mut t = 0.0;
        for _ in 0..50 {
            f.observe(t);
            f.observe(t); // a repeated stamp is no new frame
            t += 1.0 / 240.0;
        }
        assert!(
            (f.estimate_s() - 1.0 / 240.0).abs() < 1e-9,
            "{}",
            f.estimate_s()
        );
        // A 100 ms gap, then the stream again: the estimate moves by at most 1/16.
        t += 0.1;
        f.observe(t);
        assert!(f.estimate_s() <= 1.0 / 240.0 * (1.0 + 1.0 / 16.0) + 1e-12);
        for _ in 0..100 {
            t += 1.0 / 240.0;
            f.observe(t);
        }
        assert!(
            (f.estimate_s() - 1.0 / 240.0).abs() < 1e-6,
            "{}",
            f.estimate_s()
        );
        // A slower rate is followed.
        for _ in 0..100 {
            t += 0.01;
            f.observe(t);
        }
        assert!((f.estimate_s() - 0.01).abs() < 1e-4, "{}", f.estimate_s());
    }

    /// A source slower than the loop (3 control periods per frame) is stale only after
    /// `stale_after_periods` of its own frames.
    #[test]
    fn staleness_counts_the_source_s_frame_interval() {
        let mut s = supervisor(0.0);
        let frame = 3.0 * PERIOD;
        for k in 0..20 {
            let m = measurement(f64::from(k / 3) * frame);
            assert_eq!(
                s.assess(f64::from(k) * PERIOD, &m),
                Verdict::Control,
                "tick {k}"
            );
        }
        assert!((s.frame_interval_s() - frame).abs() < 1e-12);
        assert!((s.stale_after_s() - 2.0 * frame).abs() < 1e-12);
        let last = 6.0 * frame;
        assert_eq!(
            s.assess(last + 2.0 * frame, &measurement(last)),
            Verdict::Control
        );
        assert_eq!(
            s.assess(last + 2.0 * frame + 1e-6, &measurement(last)),
            Verdict::Hold
        );
        assert!(s.events()[0].cause.contains("stale"), "{:?}", s.events());
    }

    /// The frame interval counts up to `hold_s`: a source that sends a frame a second does not
    /// stretch staleness to seconds.
    #[test]
    fn the_frame_interval_counts_up_to_hold_s() {
        let mut s = supervisor(0.0);
        for k in 0..4 {
            s.assess(f64::from(k), &measurement(f64::from(k)));
        }
        assert!(
            (s.stale_after_s() - 2.0 * 0.25).abs() < 1e-12,
            "{}",
            s.stale_after_s()
        );
    }

    #[test]
    fn a_stamp_in_the_future_holds_then_vents_saying_so() {
        let mut s = supervisor(0.0);
        let m = measurement(FUTURE_TOLERANCE_S);
        assert_eq!(s.assess(0.0, &m), Verdict::Control, "within the tolerance");
        let m = measurement(2.5);
        assert_eq!(s.assess(0.0, &m), Verdict::Hold);
        assert_eq!(s.assess(0.25, &m), Verdict::Vent);
        let causes: Vec<_> = s.events().iter().map(|e| e.cause.as_str()).collect();
        assert_eq!(
            causes,
            [
                "measurement stamped 2.500 s in the future (> 0.050 s tolerance)",
                "no good measurement for 250.0 ms ≥ hold_s: measurement stamped 2.250 s in the \
                 future (> 0.050 s tolerance)",
            ]
        );
    }

    /// Brief holds in a burst are coalesced: one logged hold and recovery per
    /// `HOLD_EVENT_GAP_S`, the next logged event counts the others; a hold that does not
    /// recover is logged at its start before its fault.
    #[test]
    fn brief_holds_in_a_burst_do_not_flood_the_event_log() {
        let mut s = supervisor(0.0);
        let mut m = measurement(0.0);
        // 4 s at the control period; every 5th tick a frame is not valid.
        for k in 0..81 {
            let now = f64::from(k) * PERIOD;
            m.stamp_s = now;
            m.valid[1] = k % 5 != 4;
            let v = s.assess(now, &m);
            assert_eq!(v == Verdict::Hold, k % 5 == 4, "tick {k}");
        }
        let holds = s
            .events()
            .iter()
            .filter(|e| e.to == SafetyState::Hold)
            .count();
        assert!(
            (3..=5).contains(&holds),
            "{holds} holds logged: {:?}",
            s.events()
        );
        assert_eq!(s.events().len(), 2 * holds);
        let counted: Vec<_> = s
            .events()
            .iter()
            .filter(|e| e.cause.contains("brief hold"))
            .collect();
        assert!(!counted.is_empty(), "{:?}", s.events());
        assert!(
            counted[0].cause.contains("brief holds before not logged"),
            "{:?}",
            counted
        );
        // Now a coalesced hold that lasts: logged at its start, then the fault.
        let start = 81.0 * PERIOD;
        m.stamp_s = start;
        m.valid[1] = false;
        let n = s.events().len();
        assert_eq!(s.assess(start, &m), Verdict::Hold);
        assert_eq!(s.events().len(), n, "coalesced while it may still be brief");
        assert_eq!(s.assess(start + 0.25, &m), Verdict::Vent);
        let tail: Vec<_> = s.events()[n..]
            .iter()
            .map(|e| (e.from, e.to, e.now_s))
            .collect();
        assert_eq!(
            tail,
            [
                (SafetyState::Run, SafetyState::Hold, start),
                (SafetyState::Hold, SafetyState::Fault, start + 0.25),
            ]
        );
    }

    fn any_value() -> impl Strategy<Value = f64> {
        prop_oneof![
            8 => -5.0e5..5.0e5f64,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(f64::NEG_INFINITY),
            1 => Just(0.0),
            1 => Just(2.0e5),
        ]
    }

    #[test]
    fn commands_stay_inside_limits_for_any_controller_output() {
        // 10⁵ random controller outputs (NaN and ±∞ among them) at random periods.
        let mut runner = crate::testing::runner(100_000, 17);
        let case = (
            proptest::collection::vec(any_value(), 8),
            1e-4..0.2f64,
            proptest::collection::vec(0.0..2.0e5f64, 8),
        );
        runner
            .run(&case, |(raw, dt, start)| {
                let initial = [
                    [start[0], start[1], start[2], start[3]],
                    [start[4], start[5], start[6], start[7]],
                ];
                let mut s = Supervisor::new(limits(), &initial, 0.0);
                let raw = [
                    [raw[0], raw[1], raw[2], raw[3]],
                    [raw[4], raw[5], raw[6], raw[7]],
                ];
                let mut out = [[f64::NAN; 4]; 2];
                let (v, _) = s.limit(dt, &raw, &mut out);
                let finite = raw.as_flattened().iter().all(|v| v.is_finite());
                prop_assert_eq!(v == Verdict::Control, finite);
                if v == Verdict::Control {
                    for (o, p) in out.as_flattened().iter().zip(initial.as_flattened()) {
                        prop_assert!(o.is_finite() && *o >= 0.0 && *o <= 2.0e5);
                        prop_assert!((o - p).abs() <= 1.0e5 * dt * (1.0 + 1e-12));
                    }
                }
                Ok(())
            })
            .unwrap();
    }
}
