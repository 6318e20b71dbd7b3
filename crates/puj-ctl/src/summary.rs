//! The summary of a run: printed on exit and recorded as the last event of the recording
//! (JSON). Deadline statistics (ticks, overruns, the HDR histograms of the report: period
//! jitter, tick lateness, the age of a fresh measurement when its write starts), compute time
//! per stage, run-time target counts, safety events, what the real-time steps achieved, the loop thread's wait and CPU use.

use hdrhistogram::Histogram;
use puj_io::runner::{RunReport, STAGES};
use serde_json::{Value, json};

use crate::session::Outcome;

/// The quantiles printed and recorded of every histogram.
pub const QUANTILES: [(&str, f64); 3] = [("p50", 0.5), ("p99", 0.99), ("p99.9", 0.999)];

/// The report's histograms (ns) by name, in print order. A histogram added to the report is
/// summarised by adding it here.
pub fn histograms(report: &RunReport) -> Vec<(&'static str, &Histogram<u64>)> {
    vec![
        ("period jitter", &report.jitter_ns),
        ("tick lateness", &report.lateness_ns),
        ("input to write", &report.input_to_write_ns),
    ]
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

fn histogram_json(h: &Histogram<u64>) -> Value {
    let mut m = serde_json::Map::new();
    m.insert("count".into(), json!(h.len()));
    for (name, q) in QUANTILES {
        m.insert(format!("{name}_ns"), json!(h.value_at_quantile(q)));
    }
    m.insert("max_ns".into(), json!(h.max()));
    m.insert("mean_ns".into(), json!(h.mean()));
    Value::Object(m)
}

fn finite(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

/// How the loop waited and what its thread used: CPU time, its share of one core over the
/// run's wall time, context switches (given up: slept; taken away: preempted).
fn loop_thread_json(o: &Outcome) -> Value {
    let u = o.loop_usage;
    json!({
        "wait": o.wait.map(|w| w.name()),
        "wall_s": finite(o.wall_s),
        "cpu_s": u.map(|u| u.cpu_s),
        "cpu_share": u.map(|u| finite(u.cpu_s / o.wall_s)),
        "voluntary_switches": u.map(|u| u.voluntary_switches),
        "involuntary_switches": u.map(|u| u.involuntary_switches),
    })
}

/// The summary as JSON (the recorded summary event's payload, `--summary-json`).
pub fn json(o: &Outcome) -> Value {
    let r = &o.report;
    let hist: serde_json::Map<String, Value> = histograms(r)
        .into_iter()
        .map(|(name, h)| (name.replace(' ', "_"), histogram_json(h)))
        .collect();
    let stages: serde_json::Map<String, Value> = STAGES
        .iter()
        .zip(&r.stages)
        .map(|(name, s)| {
            (
                (*name).to_owned(),
                json!({"p50_ns": s.p50_ns, "p99_ns": s.p99_ns, "max_ns": s.max_ns}),
            )
        })
        .collect();
    let events: Vec<Value> = r
        .events
        .iter()
        .map(|e| {
            json!({"tick": e.tick, "time_s": e.now_s, "from": e.from.name(), "to": e.to.name(),
                   "cause": e.cause})
        })
        .collect();
    let t = &o.targets;
    json!({
        "ticks": r.ticks,
        "overruns": r.overruns,
        "rate_hz": o.rate_hz,
        "max_lateness_s": r.max_lateness_s,
        "histograms_ns": hist,
        "stages_ns": stages,
        "events": events,
        "final_state": r.final_state.name(),
        "fault": r.fault,
        "interrupted": r.interrupted,
        "vent": {"ok": r.vent.ok(), "attempts": r.vent.attempts, "error": r.vent.error},
        "final_error_m": finite(r.final_error_m),
        "final_true_error_m": r.final_true_error_m.map(finite),
        "targets": {
            "accepted": t.accepted,
            "bad": t.bad,
            "last_bad": t.last_bad.map(|(c, e)| format!("{}: {e}", c.name())),
        },
        "live_view": o.report.live_dropped.map(|d| json!({"dropped": d})),
        "loop_thread": loop_thread_json(o),
        "realtime": o.realtime.as_ref().map(|rt| {
            let m: serde_json::Map<String, Value> = rt
                .steps()
                .iter()
                .map(|(name, s)| {
                    ((*name).to_owned(), json!({"applied": s.applied(), "detail": s.text()}))
                })
                .collect();
            Value::Object(m)
        }),
    })
}

/// The summary as text (printed on exit).
pub fn text(o: &Outcome) -> String {
    let r = &o.report;
    let mut lines = vec![format!(
        "ticks {} at {} Hz, overruns {}, max lateness {:.3} ms, final state {}",
        r.ticks,
        o.rate_hz,
        r.overruns,
        r.max_lateness_s * 1e3,
        r.final_state.name()
    )];
    for (name, h) in histograms(r) {
        let q: Vec<String> = QUANTILES
            .iter()
            .map(|(n, q)| format!("{n} {:.1}", us(h.value_at_quantile(*q))))
            .collect();
        lines.push(format!(
            "{name} (µs): {}, max {:.1}",
            q.join(", "),
            us(h.max())
        ));
    }
    lines.push(format!(
        "compute per tick (µs, p50/p99/max): {}",
        STAGES
            .iter()
            .zip(&r.stages)
            .map(|(n, s)| format!(
                "{n} {:.1}/{:.1}/{:.1}",
                us(s.p50_ns),
                us(s.p99_ns),
                us(s.max_ns)
            ))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    if let Some(e) = r.final_true_error_m {
        lines.push(format!("final error (simulated arm): {:.2} mm", e * 1e3));
    }
    if r.final_error_m.is_finite() {
        lines.push(format!(
            "final error (measured): {:.2} mm",
            r.final_error_m * 1e3
        ));
    }
    let t = &o.targets;
    if t.accepted + t.bad > 0 {
        let mut s = format!(
            "run-time targets: {} accepted, {} bad (ignored)",
            t.accepted, t.bad
        );
        if let Some((c, e)) = t.last_bad {
            s.push_str(&format!("; last bad ({}): {e}", c.name()));
        }
        lines.push(s);
    }
    if let Some(u) = o.loop_usage {
        lines.push(format!(
            "loop thread: wait {}, CPU {:.2} s in {:.2} s ({:.1} % of a core), {} voluntary and {} involuntary context switches",
            o.wait.map_or("simulated time".into(), |w| w.name()),
            u.cpu_s,
            o.wall_s,
            100.0 * u.cpu_s / o.wall_s,
            u.voluntary_switches,
            u.involuntary_switches
        ));
    }
    if let Some(d) = o.report.live_dropped {
        lines.push(format!("live view: {d} messages dropped (queue full)"));
    }
    if let Some(rt) = &o.realtime {
        let parts: Vec<String> = rt
            .steps()
            .iter()
            .map(|(n, s)| {
                format!(
                    "{n} {}",
                    if s.applied() {
                        s.text().to_owned()
                    } else {
                        format!("NOT applied: {}", s.text())
                    }
                )
            })
            .collect();
        lines.push(format!("realtime: {}", parts.join("; ")));
    }
    lines.push(format!("safety events ({}):", r.events.len()));
    for e in &r.events {
        lines.push(format!(
            "  t={:.3} s tick {}: {} → {}: {}",
            e.now_s,
            e.tick,
            e.from.name(),
            e.to.name(),
            e.cause
        ));
    }
    if r.interrupted {
        lines.push(format!("interrupted: {}", r.vent.summary()));
    }
    if let Some(f) = &r.fault {
        lines.push(format!("FAULT: {f} ({})", r.vent.summary()));
    } else if !r.vent.ok() && !r.interrupted {
        lines.push(format!("VENT: {}", r.vent.summary()));
    }
    if let Some(p) = &o.recorded {
        lines.push(format!("recorded to {}", p.display()));
    }
    lines.join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::live::TargetStats;
    use nalgebra::Vector3;
    use puj_core::Config;
    use puj_core::control::Target;
    use puj_io::runner::{Devices, RunOptions, Runner};
    use puj_io::{ManualClock, Measurement, Sink, Source};

    /// Fresh frames of the arm at rest.
    struct Rest(Vec<puj_core::Pose>);

    impl Source for Rest {
        fn read(&mut self, out: &mut Measurement) -> puj_io::Result<bool> {
            out.frames.copy_from_slice(&self.0);
            out.valid.iter_mut().for_each(|v| *v = true);
            Ok(true)
        }
    }

    /// Valves whose vent never answers.
    struct Unventable;

    impl Sink for Unventable {
        fn write(&mut self, _pressures: &[[f64; 4]]) -> puj_io::Result<()> {
            Ok(())
        }

        fn vent(&mut self) -> puj_io::Result<()> {
            Err(puj_io::Error::device(
                "modbus 10.0.0.7:502",
                "no answer within 0.1 s",
            ))
        }
    }

    /// Never "vented" when every vent failed: the summary and its JSON say what the last attempt
    /// returned, naming the device.
    #[test]
    fn a_failed_vent_is_reported_not_called_vented() {
        let config = Config::paper_arm();
        let arm = puj_core::Arm::from_config(&config).unwrap();
        let mut frames = vec![puj_core::Pose::identity(); 5];
        arm.forward_into(&arm.rest_configuration(), &mut frames)
            .unwrap();
        let mut runner = Runner::new(&config).unwrap();
        let report = runner
            .run(
                Devices {
                    source: &mut Rest(frames),
                    sink: &mut Unventable,
                    clock: &mut ManualClock::at(0.0),
                },
                &mut Target::Position(Vector3::new(0.0, 0.0, 0.6)),
                RunOptions::for_duration(0.2),
                None,
                None,
            )
            .unwrap();
        let outcome = Outcome {
            report,
            targets: TargetStats::default(),
            realtime: None,
            wait: None,
            loop_usage: None,
            wall_s: 0.0,
            rate_hz: 20.0,
            recorded: None,
            end_s: 0.2,
        };
        let t = text(&outcome);
        assert!(!t.contains("were vented"), "{t}");
        assert!(
            t.contains("(venting FAILED after 2 attempts: modbus 10.0.0.7:502"),
            "{t}"
        );
        let j = json(&outcome);
        assert_eq!(j["vent"]["ok"], false);
        assert_eq!(j["vent"]["attempts"], 2);
        assert!(
            j["vent"]["error"]
                .as_str()
                .unwrap()
                .contains("modbus 10.0.0.7:502")
        );
    }
}
