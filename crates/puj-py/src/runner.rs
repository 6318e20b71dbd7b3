//! `puj.io.Runner` and its `RunReport`: the shared Rust loop from Python, and the replay of a
//! recording.

use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::AtomicBool;

use numpy::PyArray1;
use puj_io::thread::lock;
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use puj_io::clock::{Paced, WallClock};
use puj_io::live::{LiveOptions, LiveView};
use puj_io::runner::{Devices, Observer, RunOptions, RunReport, Runner, STAGES};
use puj_io::session::Observed;
use puj_io::{Clock, ErrorKind, Reference, Sink, Source};

use crate::convert::new_array;
use crate::error::io_err;

use crate::devices::*;
use crate::measurement::PyMeasurement;
use crate::rig::PySimulatedRig;
use crate::trajectory::PyTrajectory;

/// The loop: read → check → update → limit → write → record at the controller's rate, with the
/// safety supervisor between the controller and the sink (see `docs/architecture.md`).
#[pyclass(name = "Runner", module = "puj._core")]
pub struct PyRunner {
    runner: Mutex<Runner>,
    source: Py<PyAny>,
    sink: Py<PyAny>,
    clock: Option<Py<PyAny>>,
    record: Option<PathBuf>,
    pace: bool,
    /// How the wall clock waits between ticks (`puj-ctl run --wait`).
    wait: WallClock,
    /// The live view (its host and port), serving from construction until the runner is
    /// deleted.
    live: Option<(String, u16, Mutex<LiveView>)>,
}

#[pymethods]
impl PyRunner {
    /// `config`: a `Config` or TOML path; `source`: an object with `read() -> Measurement |
    /// None`; `sink`: with `write(pressures (n, 4) Pa)` and `vent()`; `clock`: with `now()` and
    /// `wait_until(t)` (default: the source when it is a `SimulatedRig`, else the monotonic
    /// wall clock); `controller`: a `TaskSpaceController` (for the same arm) whose config and
    /// state the run uses (default: a new one from `config`, starting from the pressures the
    /// rig holds); `record`: an MCAP path; `live`: `"[HOST:]PORT"`, the live view (the
    /// recording's standard channels over the Foxglove WebSocket protocol, host default
    /// `127.0.0.1`, port 0 for any free one; see `live_address`), serving from now until the
    /// runner is deleted; `pace`: hold the clock (a simulated one) to wall time, so the
    /// simulated arm moves in real time; `wait`: how the wall clock (and `pace`) waits for each
    /// tick, `"sleep"`, `"hybrid:US"` (default `"hybrid:200"`) or `"spin"` (as `puj-ctl run
    /// --wait`).
    #[new]
    #[pyo3(signature = (config, source, sink, *, clock=None, controller=None, record=None,
        live=None, pace=false, wait=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        config: &Bound<'_, PyAny>,
        source: &Bound<'_, PyAny>,
        sink: &Bound<'_, PyAny>,
        clock: Option<&Bound<'_, PyAny>>,
        controller: Option<&Bound<'_, crate::control::PyTaskSpaceController>>,
        record: Option<PathBuf>,
        live: Option<&str>,
        pace: bool,
        wait: Option<&str>,
    ) -> PyResult<Self> {
        let wait = match wait {
            Some(text) => {
                WallClock::parse(text).map_err(|e| PyValueError::new_err(format!("wait: {e}")))?
            }
            None => WallClock::default(),
        };
        let c = crate::config::resolve(Some(config), None, None)?;
        let runner = match controller {
            Some(ctl) => {
                let (ctl_config, state) = ctl.get().snapshot();
                if ctl_config.arm != c.arm {
                    return Err(PyValueError::new_err(
                        "controller: built for another arm ([arm] differs from config's)",
                    ));
                }
                // The controller's own config is the run's (and the recording's).
                let mut r = Runner::new(&ctl_config).map_err(io_err)?;
                r.set_state(state).map_err(io_err)?;
                r
            }
            None => {
                let mut r = Runner::new(&c).map_err(io_err)?;
                if let Ok(rig) = sink.cast::<PySimulatedRig>() {
                    let p = rig.get().rig.lock().commanded().to_vec();
                    r.start_from(&p).map_err(io_err)?;
                }
                r
            }
        };
        for (role, obj, methods) in [
            ("source", source, &["read"][..]),
            ("sink", sink, &["write", "vent"][..]),
        ] {
            for m in methods {
                if !obj.hasattr(*m)? {
                    return Err(PyTypeError::new_err(format!(
                        "{role}: {} has no {m}() method",
                        obj.get_type().name()?
                    )));
                }
            }
        }
        let live = match live {
            Some(address) => {
                let options = LiveOptions::parse(address).map_err(io_err)?;
                let truth = matches!(device(source), Device::Rig(_));
                let view = py
                    .detach(|| puj_io::session::start_live(&runner, truth, &options))
                    .map_err(io_err)?;
                Some((options.host, view.port(), Mutex::new(view)))
            }
            None => None,
        };
        Ok(Self {
            runner: Mutex::new(runner),
            source: source.clone().unbind(),
            sink: sink.clone().unbind(),
            clock: clock.map(|c| c.clone().unbind()),
            record,
            pace,
            wait,
            live,
        })
    }

    /// `(host, port)` the live view listens on, or None without one.
    #[getter]
    fn live_address(&self) -> Option<(String, u16)> {
        self.live
            .as_ref()
            .map(|(host, port, _)| (host.clone(), *port))
    }

    /// Runs for `duration_s` towards `reference`: a position (3,), a pose (4, 4), a
    /// `Trajectory`, or a callable `t -> target` or `t -> (target, velocity | None)` (t in s
    /// since the start). `progress(tick, total)` is called every `progress_every` ticks; an
    /// exception it raises ends the run (vented) and is raised from here as it was.
    /// Every way out vents the sink; Ctrl-C stops the run (vented) and the report says
    /// `interrupted`.
    #[pyo3(signature = (reference, duration_s, *, progress=None, progress_every=10))]
    fn run(
        &self,
        py: Python<'_>,
        reference: &Bound<'_, PyAny>,
        duration_s: f64,
        progress: Option<Py<PyAny>>,
        progress_every: u64,
    ) -> PyResult<PyRunReport> {
        let mut reference: Box<dyn Reference + Send> =
            if let Ok(t) = reference.cast::<PyTrajectory>() {
                Box::new(t.get().inner.clone())
            } else if reference.is_callable() {
                Box::new(PyReference(reference.clone().unbind()))
            } else {
                Box::new(read_target(reference)?)
            };
        self.drive(
            py,
            duration_s,
            progress,
            progress_every,
            None,
            move |runner, devices, observed, stop| {
                puj_io::session::run(
                    runner,
                    devices,
                    reference.as_mut(),
                    RunOptions::for_duration(duration_s),
                    observed,
                    Some(stop),
                )
            },
        )
    }

    /// Runs `program` instead of the controller, like `run` otherwise (the supervisor's
    /// limits, slew and vents, the recording, Ctrl-C): every tick the supervisor lets control
    /// calls `program(elapsed_s, measurement, fresh, q_hat)` (the tick's `Measurement`,
    /// whether it is new, the model's estimate from it) for the pressures `(n, 4)` Pa to
    /// command, or None when the program is over (the run ends, vented). An exception it
    /// raises ends the run (vented) and is raised from here as it was; a `KeyboardInterrupt`
    /// (Ctrl-C while it ran) stops the run like a Ctrl-C between ticks (`interrupted`).
    #[pyo3(signature = (program, duration_s, *, progress=None, progress_every=10))]
    fn run_program(
        &self,
        py: Python<'_>,
        program: Py<PyAny>,
        duration_s: f64,
        progress: Option<Py<PyAny>>,
        progress_every: u64,
    ) -> PyResult<PyRunReport> {
        let raised = std::sync::Arc::new(Mutex::new(None));
        let out = std::sync::Arc::clone(&raised);
        self.drive(
            py,
            duration_s,
            progress,
            progress_every,
            Some(raised),
            move |runner, devices, mut observed, stop| {
                let mut program = PyProgram {
                    callback: program,
                    raised: None,
                    stop,
                };
                let r = runner.run_program(
                    devices,
                    &mut program,
                    RunOptions::for_duration(duration_s),
                    Some(&mut observed),
                    Some(stop),
                );
                *lock(&out) = program.raised.take();
                r
            },
        )
    }
}

impl PyRunner {
    /// The devices, clock, recorder and observers of a run, `work` on them with the GIL
    /// released, and its report (or the exception a callback raised: the progress's, or the
    /// one `raised` holds after the run).
    fn drive(
        &self,
        py: Python<'_>,
        duration_s: f64,
        progress: Option<Py<PyAny>>,
        progress_every: u64,
        raised: Option<std::sync::Arc<Mutex<Option<PyErr>>>>,
        work: impl FnOnce(
            &mut Runner,
            Devices<'_>,
            Observed<'_>,
            &AtomicBool,
        ) -> puj_io::Result<RunReport>
        + Send,
    ) -> PyResult<PyRunReport> {
        let mut source: Box<dyn Source + Send> = native_source(self.source.bind(py))
            .unwrap_or_else(|| Box::new(PySource(self.source.clone_ref(py))));
        let mut sink: Box<dyn Sink + Send> = native_sink(self.sink.bind(py))
            .unwrap_or_else(|| Box::new(PySink(self.sink.clone_ref(py))));
        let mut clock: Box<dyn Clock + Send> = match (&self.clock, device(self.source.bind(py))) {
            (Some(c), _) => match device(c.bind(py)) {
                Device::Rig(r) => Box::new(r),
                Device::Py(o) => Box::new(PyClock(o)),
            },
            (None, Device::Rig(r)) => Box::new(r),
            (None, Device::Py(_)) => Box::new(self.wait),
        };
        if self.pace {
            clock = Box::new(Paced::with_wait(clock, self.wait));
        }
        let is_rig = matches!(device(self.source.bind(py)), Device::Rig(_));
        let mut recorder = match &self.record {
            Some(path) => {
                let runner = lock(&self.runner);
                let r = puj_io::session::create_recorder(path, is_rig, &runner).map_err(io_err)?;
                Some(r)
            }
            None => None,
        };
        let mut view_guard = self.live.as_ref().map(|(_, _, v)| lock(v));
        let view: Option<&mut LiveView> = view_guard.as_deref_mut();
        let mut runner = lock(&self.runner);
        let total = (duration_s * runner.controller().config().rate_hz)
            .round()
            .max(0.0) as u64;
        let mut progress = progress.map(|callback| Progress {
            callback,
            total,
            every: progress_every.max(1),
            raised: None,
        });
        let stop = AtomicBool::new(false);
        let runner: &mut Runner = &mut runner;
        let (result, interrupt) = py.detach(|| {
            let mut clock = SignalClock {
                inner: clock.as_mut(),
                stop: &stop,
                interrupt: None,
            };
            let observed = Observed {
                recorder: recorder.as_mut().map(|r| r as &mut dyn Observer),
                view,
                other: progress.as_mut().map(|p| p as &mut dyn Observer),
            };
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                work(
                    runner,
                    Devices {
                        source: source.as_mut(),
                        sink: sink.as_mut(),
                        clock: &mut clock,
                    },
                    observed,
                    &stop,
                )
            }));
            (r, clock.interrupt.take())
        });
        if let Some(r) = recorder.take() {
            r.finish().map_err(io_err)?;
        }
        if let Some(e) = raised.and_then(|r| lock(&r).take()) {
            return Err(e);
        }
        let report = match result {
            Ok(Ok(r)) => r,
            // The progress callback raised: its own exception, not its text.
            Ok(Err(e)) => {
                let raised = progress.as_mut().and_then(|p| p.raised.take());
                return Err(match raised {
                    Some(original) if e.kind() == ErrorKind::Callback => original,
                    _ => io_err(e),
                });
            }
            Err(_) => {
                return Err(PyRuntimeError::new_err(
                    "internal error in the loop (a panic); the sink was vented",
                ));
            }
        };
        let _ = interrupt; // Reported as `interrupted`; the run already vented.
        PyRunReport::from_report(py, report)
    }
}

/// What a run did: `ticks`, `overruns`, `max_lateness_s`, `events`, `final_error_m`
/// (measured), `final_true_error_m` (simulation), `fault`, `interrupted`, `final_state`,
/// `stages`, `jitter` and `input_to_write` percentiles (ns), `vent` (what the last vent
/// returned: `{"ok", "attempts", "error", "summary"}`), `live_dropped` (ticks and events the
/// live view dropped because its queue was full; None without a live view), and the per-tick
/// `trace` (`time_s`, `tip_m`, `target_m`, `true_tip_m` on the simulated arm, `pressures_pa`
/// written, `load_kg` the tip load the controller assumed, `state`).
#[pyclass(name = "RunReport", module = "puj._core", frozen, get_all)]
pub struct PyRunReport {
    ticks: u64,
    overruns: u64,
    max_lateness_s: f64,
    final_error_m: f64,
    final_true_error_m: Option<f64>,
    fault: Option<String>,
    interrupted: bool,
    final_state: String,
    events: Py<PyList>,
    stages: Py<PyDict>,
    jitter: Py<PyDict>,
    input_to_write: Py<PyDict>,
    vent: Py<PyDict>,
    live_dropped: Option<u64>,
    trace: Py<PyDict>,
}

/// `{"p50_ns", "p99_ns", "p999_ns", "max_ns", "count"}` of a histogram.
fn percentiles<'py>(
    py: Python<'py>,
    h: &puj_io::runner::Histogram<u64>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, q) in [("p50_ns", 0.5), ("p99_ns", 0.99), ("p999_ns", 0.999)] {
        d.set_item(k, h.value_at_quantile(q))?;
    }
    d.set_item("max_ns", h.max())?;
    d.set_item("count", h.len())?;
    Ok(d)
}

impl PyRunReport {
    fn from_report(py: Python<'_>, r: RunReport) -> PyResult<Self> {
        let events = PyList::empty(py);
        for e in &r.events {
            let d = PyDict::new(py);
            d.set_item("tick", e.tick)?;
            d.set_item("time_s", e.now_s)?;
            d.set_item("from", e.from.name())?;
            d.set_item("to", e.to.name())?;
            d.set_item("cause", &e.cause)?;
            events.append(d)?;
        }
        let stages = PyDict::new(py);
        for (name, s) in STAGES.iter().zip(&r.stages) {
            let d = PyDict::new(py);
            d.set_item("p50_ns", s.p50_ns)?;
            d.set_item("p99_ns", s.p99_ns)?;
            d.set_item("max_ns", s.max_ns)?;
            stages.set_item(*name, d)?;
        }
        let jitter = percentiles(py, &r.jitter_ns)?;
        let input_to_write = percentiles(py, &r.input_to_write_ns)?;
        let vent = PyDict::new(py);
        vent.set_item("ok", r.vent.ok())?;
        vent.set_item("attempts", r.vent.attempts)?;
        vent.set_item("error", &r.vent.error)?;
        vent.set_item("summary", r.vent.summary())?;
        let tr = &r.trace;
        let t = tr.time_s.len();
        let trace = PyDict::new(py);
        trace.set_item("time_s", PyArray1::from_slice(py, &tr.time_s))?;
        let xyz =
            |v: &[[f64; 3]]| new_array(py, &[v.len(), 3], |o| o.copy_from_slice(v.as_flattened()));
        trace.set_item("tip_m", xyz(&tr.tip_m)?)?;
        trace.set_item("target_m", xyz(&tr.target_m)?)?;
        if !tr.true_tip_m.is_empty() {
            trace.set_item("true_tip_m", xyz(&tr.true_tip_m)?)?;
        }
        let n = tr.pressures_pa.first().map_or(0, Vec::len);
        trace.set_item(
            "pressures_pa",
            new_array(py, &[t, n, 4], |o| {
                for (k, p) in tr.pressures_pa.iter().enumerate() {
                    o[k * 4 * n..(k + 1) * 4 * n].copy_from_slice(p.as_flattened());
                }
            })?,
        )?;
        trace.set_item("load_kg", PyArray1::from_slice(py, &tr.load_kg))?;
        let states: Vec<u8> = tr.state.iter().map(|s| *s as u8).collect();
        trace.set_item("state", PyArray1::from_slice(py, &states))?;
        Ok(Self {
            ticks: r.ticks,
            overruns: r.overruns,
            max_lateness_s: r.max_lateness_s,
            final_error_m: r.final_error_m,
            final_true_error_m: r.final_true_error_m,
            fault: r.fault,
            interrupted: r.interrupted,
            final_state: r.final_state.name().to_owned(),
            events: events.unbind(),
            stages: stages.unbind(),
            jitter: jitter.unbind(),
            input_to_write: input_to_write.unbind(),
            vent: vent.unbind(),
            live_dropped: r.live_dropped,
            trace: trace.unbind(),
        })
    }
}

#[pymethods]
impl PyRunReport {
    fn __repr__(&self) -> String {
        format!(
            "RunReport(ticks={}, overruns={}, final_state={:?}, final_error_m={:.3e}, fault={:?})",
            self.ticks, self.overruns, self.final_state, self.final_error_m, self.fault
        )
    }
}

/// Re-runs the controller of the recording at `path` (its config, its start pressures) on its
/// recorded ticks and compares every command bit for bit. Returns `{"recorded", "replayed",
/// "mismatches", "first_mismatch", "exact", "complete"}`.
#[pyfunction]
pub fn replay_recording(py: Python<'_>, path: PathBuf) -> PyResult<Py<PyDict>> {
    let r = py
        .detach(|| puj_io::session::replay_file(&path))
        .map_err(io_err)?;
    let (check, complete) = (r.check, r.complete);
    let d = PyDict::new(py);
    d.set_item("recorded", check.recorded)?;
    d.set_item("replayed", check.replayed)?;
    d.set_item("mismatches", check.mismatches)?;
    d.set_item("first_mismatch", check.first_mismatch.clone())?;
    d.set_item("exact", check.exact())?;
    d.set_item("complete", complete)?;
    Ok(d.unbind())
}

/// Seconds on `CLOCK_MONOTONIC` (`puj_io::clock::monotonic_s`), equal to `time.monotonic()`:
/// what the drivers stamp received data with and the runner's wall clock reads. Python sources
/// stamp with either.
#[pyfunction]
fn monotonic_s() -> f64 {
    puj_io::clock::monotonic_s()
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(replay_recording, m)?)?;
    m.add_function(wrap_pyfunction!(monotonic_s, m)?)?;
    m.add_class::<crate::devices::PyNativeDevice>()?;
    m.add_class::<PyMeasurement>()?;
    m.add_class::<PySimulatedRig>()?;
    m.add_class::<PyTrajectory>()?;
    m.add_class::<PyRunner>()?;
    m.add_class::<PyRunReport>()?;
    Ok(())
}
