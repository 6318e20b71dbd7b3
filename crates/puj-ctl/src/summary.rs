//! The summary of a run: printed on exit and recorded as the last event of the recording
//! (JSON). Deadline statistics (ticks, overruns, the HDR histograms of the report: period
//! jitter, tick lateness, the age of a fresh measurement when its write starts), compute time
//! per stage, run-time target counts, safety events, what `--realtime` achieved.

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
        "final_error_m": finite(r.final_error_m),
        "final_true_error_m": r.final_true_error_m.map(finite),
        "targets": {
            "accepted": t.accepted,
            "bad": t.bad,
            "last_bad": t.last_bad.map(|(c, e)| format!("{}: {e}", c.name())),
        },
        "live_view": o.live_dropped.map(|d| json!({"dropped": d})),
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
    if let Some(d) = o.live_dropped {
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
        lines.push("interrupted: the valves were vented".into());
    }
    if let Some(f) = &r.fault {
        lines.push(format!("FAULT: {f} (the valves were vented)"));
    }
    if let Some(p) = &o.recorded {
        lines.push(format!("recorded to {}", p.display()));
    }
    lines.join("\n")
}
