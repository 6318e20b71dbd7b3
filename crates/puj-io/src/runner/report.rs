//! What a run did: the [`RunReport`], its stage timings, histograms, vent status and trace.

pub use hdrhistogram::Histogram;

use crate::safety::{Event, SafetyState, Supervisor};

use super::tick::TickRecord;

/// Names of the timed stages, in order.
pub const STAGES: [&str; 7] = [
    "read", "check", "estimate", "update", "limit", "write", "record",
];

/// Per-tick data kept for the caller (Python's `RunReport.trace`), one entry per tick.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    /// Time since the start (s).
    pub time_s: Vec<f64>,
    /// Measured tip position (m).
    pub tip_m: Vec<[f64; 3]>,
    /// True tip position (m), where the source knows it.
    pub true_tip_m: Vec<[f64; 3]>,
    /// Target position (m).
    pub target_m: Vec<[f64; 3]>,
    /// Written command (n × 4 Pa per tick).
    pub pressures_pa: Vec<Vec<[f64; 4]>>,
    /// The tip load the controller assumed (kg; the record's `step.load_kg`, 0 where the
    /// controller did not run).
    pub load_kg: Vec<f64>,
    /// Safety state after the tick.
    pub state: Vec<SafetyState>,
}

/// Percentiles of one stage's wall time (ns).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTiming {
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

/// What the run's vents returned: every way out of a run vents, and a failed vent is retried
/// once; this is the truth about the last attempt.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct VentStatus {
    /// Calls of the sink's `vent` during the run (retries included).
    pub attempts: u32,
    /// The error of the last attempt (the sink's message names the device); `None` when it
    /// succeeded.
    pub error: Option<String>,
}

impl VentStatus {
    /// Whether the last vent attempt succeeded (at least one was made).
    pub fn ok(&self) -> bool {
        self.attempts > 0 && self.error.is_none()
    }

    /// The one line both front ends print: `"the valves were vented"` or `"venting FAILED
    /// after N attempts: <error>"`.
    pub fn summary(&self) -> String {
        match &self.error {
            None if self.attempts > 0 => "the valves were vented".to_owned(),
            None => "the valves were not vented (no attempt)".to_owned(),
            Some(e) => format!(
                "venting FAILED after {} attempt{}: {e}",
                self.attempts,
                if self.attempts == 1 { "" } else { "s" }
            ),
        }
    }
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// Ticks executed.
    pub ticks: u64,
    /// Ticks skipped because a tick started a period or more late.
    pub overruns: u64,
    /// Largest lateness of a tick start after its deadline (s).
    pub max_lateness_s: f64,
    /// Lateness of tick starts (ns).
    pub lateness_ns: Histogram<u64>,
    /// Period jitter: |measured period − nominal period| (ns).
    pub jitter_ns: Histogram<u64>,
    /// Age of each fresh measurement when the write of its command starts (ns): from its
    /// `stamp_s` (receive time on the run's clock) to the sink call, the sink's own time
    /// (e.g. the Modbus round trip) excluded.
    pub input_to_write_ns: Histogram<u64>,
    /// Wall time per stage, in the order of [`STAGES`].
    pub stages: [StageTiming; 7],
    /// Safety transitions, in order.
    pub events: Vec<Event>,
    /// The supervisor's final state.
    pub final_state: SafetyState,
    /// The cause of a latched fault, if one ended the run.
    pub fault: Option<String>,
    /// Whether the run was stopped by a stop request.
    pub interrupted: bool,
    /// Distance of the measured tip from the target at the last controlled tick (m).
    pub final_error_m: f64,
    /// Distance of the true tip from the target at the end (m), where the source knows it.
    pub final_true_error_m: Option<f64>,
    /// What the last vent attempt returned, and how many were made.
    pub vent: VentStatus,
    /// Ticks and events the live view dropped during the run because its queue was full
    /// (`None`: no live view). Set by [`crate::session::run`]; the loop itself never waits
    /// for the view.
    pub live_dropped: Option<u64>,
    /// Per-tick data, if kept.
    pub trace: Trace,
}

pub(super) fn histogram() -> Histogram<u64> {
    // 1 ns … 1000 s at 3 significant digits; bounds are valid, so this cannot fail.
    Histogram::new_with_bounds(1, 1_000_000_000_000, 3)
        .unwrap_or_else(|_| Histogram::new(3).unwrap())
}

impl RunReport {
    /// An empty report whose trace has room for `ticks` ticks when `keep_trace`.
    pub(super) fn new(ticks: u64, keep_trace: bool) -> Self {
        let mut report = Self {
            ticks: 0,
            overruns: 0,
            max_lateness_s: 0.0,
            lateness_ns: histogram(),
            jitter_ns: histogram(),
            input_to_write_ns: histogram(),
            stages: [StageTiming::default(); 7],
            events: Vec::new(),
            final_state: SafetyState::Run,
            fault: None,
            interrupted: false,
            final_error_m: f64::NAN,
            final_true_error_m: None,
            vent: VentStatus::default(),
            live_dropped: None,
            trace: Trace::default(),
        };
        if keep_trace {
            let cap = ticks.min(10_000_000) as usize;
            let tr = &mut report.trace;
            tr.time_s.reserve(cap);
            tr.tip_m.reserve(cap);
            tr.target_m.reserve(cap);
            tr.pressures_pa.reserve(cap);
            tr.load_kg.reserve(cap);
            tr.state.reserve(cap);
        }
        report
    }

    /// Counts a tick start `lateness_s` after its deadline, `skipped` slots late, whose measured
    /// period is `dt_s` (`None` for the first tick).
    pub(super) fn tick_started(
        &mut self,
        skipped: u64,
        lateness_s: f64,
        dt_s: Option<f64>,
        period_s: f64,
    ) {
        self.overruns += skipped;
        self.max_lateness_s = self.max_lateness_s.max(lateness_s);
        self.lateness_ns
            .saturating_record((lateness_s.max(0.0) * 1e9) as u64);
        if let Some(dt) = dt_s {
            self.jitter_ns
                .saturating_record(((dt - period_s).abs() * 1e9) as u64);
        }
    }

    /// Keeps what the caller sees of tick `rec` (its trace entry, the true tip's error).
    pub(super) fn tick_done(
        &mut self,
        rec: &TickRecord,
        t0_s: f64,
        state: SafetyState,
        keep_trace: bool,
    ) {
        let n = rec.n_segments();
        if keep_trace {
            let tr = &mut self.trace;
            tr.time_s.push(rec.now_s - t0_s);
            let tip = rec.measurement.frames[n].translation.vector;
            tr.tip_m.push([tip.x, tip.y, tip.z]);
            if let Some(t) = &rec.truth {
                let p = t[n].translation.vector;
                tr.true_tip_m.push([p.x, p.y, p.z]);
            }
            let p = rec.target.translation.vector;
            tr.target_m.push([p.x, p.y, p.z]);
            tr.pressures_pa.push(rec.command.clone());
            tr.load_kg.push(rec.step.load_kg);
            tr.state.push(state);
        }
        if let Some(t) = &rec.truth {
            self.final_true_error_m =
                Some((t[n].translation.vector - rec.target.translation.vector).norm());
        }
    }

    /// Completes the report of a run of `ticks` ticks: stage percentiles, the supervisor's
    /// final state, fault and events.
    pub(super) fn finish(&mut self, ticks: u64, stages: &StageHistograms, supervisor: &Supervisor) {
        for (s, h) in self.stages.iter_mut().zip(&stages.0) {
            *s = StageTiming {
                p50_ns: h.value_at_quantile(0.5),
                p99_ns: h.value_at_quantile(0.99),
                max_ns: h.max(),
            };
        }
        self.ticks = ticks;
        self.final_state = supervisor.state();
        self.fault = supervisor
            .events()
            .iter()
            .rev()
            .find(|e| e.to == SafetyState::Fault)
            .map(|e| e.cause.clone());
        self.events = supervisor.events().to_vec();
    }
}

/// One histogram of wall time per stage (ns), in the order of [`STAGES`].
pub(super) struct StageHistograms([Histogram<u64>; 7]);

impl StageHistograms {
    pub(super) fn new() -> Self {
        Self(std::array::from_fn(|_| histogram()))
    }

    /// Counts one tick's stage times.
    pub(super) fn record(&mut self, timings_ns: &[u32; 7]) {
        for (h, &v) in self.0.iter_mut().zip(timings_ns) {
            h.saturating_record(u64::from(v.max(1)));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vent_status_says_what_the_last_attempt_returned() {
        let ok = VentStatus {
            attempts: 1,
            error: None,
        };
        assert!(ok.ok());
        assert_eq!(ok.summary(), "the valves were vented");
        let failed = VentStatus {
            attempts: 4,
            error: Some("modbus 127.0.0.1:5020: no answer within 0.1 s".into()),
        };
        assert!(!failed.ok());
        assert_eq!(
            failed.summary(),
            "venting FAILED after 4 attempts: modbus 127.0.0.1:5020: no answer within 0.1 s"
        );
        assert!(!VentStatus::default().ok());
    }
}
