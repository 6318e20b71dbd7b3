//! The devices of a `Runner`: Python objects with `read()` / `write()` / `vent()` (and
//! `now()` / `wait_until()`), called back with the GIL held only for those calls, and the native
//! devices (the rig, `NatNetSource`, `Valves`) the loop runs without Python.

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Vector3, Vector6};
use numpy::PyUntypedArrayMethods;
use pyo3::exceptions::{PyKeyboardInterrupt, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use puj_core::control::Target;
use puj_core::so3::DEFAULT_ORTHONORMALITY_TOLERANCE;
use puj_io::runner::{Observer, Program, TickRecord};
use puj_io::{Clock, Event, Measurement, Reference, Shared, Sink, Source};
use puj_sim::SimulatedRig;

use crate::convert::{IntoPy, array, read_pose, shape_error, with_slice};

use crate::measurement::{PyMeasurement, pressures_array, read_pressures};
use crate::rig::PySimulatedRig;

// ---- Python objects as devices ------------------------------------------------------------

pub(crate) fn callback_error(role: &'static str, e: &PyErr) -> puj_io::Error {
    puj_io::Error::Callback {
        role,
        // `PyErr`'s text starts with the exception's type: "ConnectionError: …".
        message: e.to_string(),
    }
}

pub(crate) struct PySource(pub(crate) Py<PyAny>);

impl Source for PySource {
    fn read(&mut self, out: &mut Measurement) -> puj_io::Result<bool> {
        Python::attach(|py| {
            let r = self.0.bind(py).call_method0("read")?;
            if r.is_none() {
                return Ok(false);
            }
            let m = r.cast::<PyMeasurement>().map_err(|_| {
                PyTypeError::new_err(format!(
                    "read() must return a puj.io.Measurement or None, got {}",
                    r.get_type()
                        .name()
                        .map(|n| n.to_string())
                        .unwrap_or_default()
                ))
            })?;
            let m = &m.get().inner;
            if m.frames.len() != out.frames.len() {
                return Err(PyValueError::new_err(format!(
                    "read() gave {} frames; the arm has {}",
                    m.frames.len(),
                    out.frames.len()
                )));
            }
            out.copy_from(m);
            Ok(true)
        })
        .map_err(|e| callback_error("source.read()", &e))
    }
}

pub(crate) struct PySink(pub(crate) Py<PyAny>);

impl Sink for PySink {
    fn write(&mut self, pressures: &[[f64; 4]]) -> puj_io::Result<()> {
        Python::attach(|py| {
            let a = pressures_array(py, pressures)?;
            self.0.bind(py).call_method1("write", (a,))?;
            Ok(())
        })
        .map_err(|e| callback_error("sink.write()", &e))
    }

    fn vent(&mut self) -> puj_io::Result<()> {
        Python::attach(|py| {
            self.0.bind(py).call_method0("vent")?;
            Ok(())
        })
        .map_err(|e| callback_error("sink.vent()", &e))
    }
}

pub(crate) struct PyClock(pub(crate) Py<PyAny>);

impl Clock for PyClock {
    fn now(&mut self) -> f64 {
        Python::attach(|py| {
            self.0
                .bind(py)
                .call_method0("now")
                .and_then(|t| t.extract::<f64>())
                .unwrap_or(f64::NAN)
        })
    }

    fn wait_until(&mut self, deadline_s: f64) {
        Python::attach(|py| {
            let _ = self.0.bind(py).call_method1("wait_until", (deadline_s,));
        });
    }
}

/// Wraps the run's clock: after every wait, lets Python run its signal handlers; a
/// `KeyboardInterrupt` (Ctrl-C, or SIGTERM turned into one by the CLI) requests a stop, and the
/// runner vents. A second Ctrl-C cannot skip the vent: it happens in Rust.
pub(crate) struct SignalClock<'a> {
    pub(crate) inner: &'a mut dyn Clock,
    pub(crate) stop: &'a AtomicBool,
    pub(crate) interrupt: Option<PyErr>,
}

impl Clock for SignalClock<'_> {
    fn now(&mut self) -> f64 {
        self.inner.now()
    }

    fn wait_until(&mut self, deadline_s: f64) {
        self.inner.wait_until(deadline_s);
        if self.interrupt.is_none()
            && let Err(e) = Python::attach(|py| py.check_signals())
        {
            self.interrupt = Some(e);
            self.stop.store(true, Ordering::Relaxed);
        }
    }
}

pub(crate) struct PyReference(pub(crate) Py<PyAny>);

pub(crate) fn read_target(obj: &Bound<'_, PyAny>) -> PyResult<Target> {
    let a = array(obj, "target")?;
    match a.shape() {
        [3] => with_slice(&a, |s| Target::Position(Vector3::new(s[0], s[1], s[2]))),
        [4, 4] => Ok(Target::Pose(
            with_slice(&a, |s| {
                read_pose(s, DEFAULT_ORTHONORMALITY_TOLERANCE, "target", 0)
            })?
            .py()?,
        )),
        other => Err(shape_error("target", "(3,) or (4, 4)", other)),
    }
}

impl Reference for PyReference {
    fn at(&mut self, t_s: f64) -> puj_io::Result<(Target, Option<Vector6<f64>>)> {
        Python::attach(|py| {
            let r = self.0.bind(py).call1((t_s,))?;
            let (t, v) = match r.cast::<PyTuple>() {
                Ok(tup) if tup.len() == 2 => (tup.get_item(0)?, Some(tup.get_item(1)?)),
                _ => (r, None),
            };
            let target = read_target(&t)?;
            let velocity = match v {
                Some(v) if !v.is_none() => {
                    let a = array(&v, "target_velocity")?;
                    Some(match a.shape() {
                        [3] => with_slice(&a, |s| Vector6::new(s[0], s[1], s[2], 0.0, 0.0, 0.0))?,
                        [6] => with_slice(&a, Vector6::from_column_slice)?,
                        other => return Err(shape_error("target_velocity", "(3,) or (6,)", other)),
                    })
                }
                _ => None,
            };
            Ok((target, velocity))
        })
        .map_err(|e| callback_error("reference(t)", &e))
    }
}

/// Calls a Python `progress(tick, total)` every `every` ticks. The exception it raises ends
/// the run and is kept in `raised`, for the run to re-raise it as it was.
pub(crate) struct Progress {
    pub(crate) callback: Py<PyAny>,
    pub(crate) total: u64,
    pub(crate) every: u64,
    pub(crate) raised: Option<PyErr>,
}

impl Observer for Progress {
    fn tick(&mut self, record: &TickRecord) -> puj_io::Result<()> {
        if record.tick % self.every == 0 {
            let called = Python::attach(|py| {
                self.callback
                    .bind(py)
                    .call1((record.tick, self.total))
                    .map(|_| ())
            });
            if let Err(e) = called {
                let error = callback_error("progress", &e);
                self.raised = Some(e);
                return Err(error);
            }
        }
        Ok(())
    }

    fn event(&mut self, _event: &Event) -> puj_io::Result<()> {
        Ok(())
    }
}

/// A Python callable as the runner's open-loop program (`Runner.run_program`): called with
/// `(elapsed_s, measurement, fresh, q_hat)`, it returns the pressures `(n, 4)` Pa or None
/// (over). The exception it raised is kept in `raised` for the caller to raise as it was; a
/// `KeyboardInterrupt` (Ctrl-C while it ran) is a stop request instead, as between ticks.
pub(crate) struct PyProgram<'s> {
    pub(crate) callback: Py<PyAny>,
    pub(crate) raised: Option<PyErr>,
    pub(crate) stop: &'s AtomicBool,
}

impl Program for PyProgram<'_> {
    fn command(
        &mut self,
        elapsed_s: f64,
        record: &TickRecord,
        out: &mut [[f64; 4]],
    ) -> puj_io::Result<bool> {
        let called = Python::attach(|py| -> PyResult<bool> {
            let m = PyMeasurement::from_inner(record.measurement.clone());
            let q = record
                .q_hat
                .as_ref()
                .map(|q| numpy::PyArray1::from_slice(py, q));
            let r = match self
                .callback
                .bind(py)
                .call1((elapsed_s, m, record.fresh, q))
            {
                Err(e) if e.is_instance_of::<PyKeyboardInterrupt>(py) => {
                    self.stop.store(true, Ordering::Relaxed);
                    return Ok(true); // the previous command this tick; the loop stops next
                }
                r => r?,
            };
            if r.is_none() {
                return Ok(false);
            }
            out.copy_from_slice(&read_pressures(&r, Some(out.len()))?);
            Ok(true)
        });
        called.map_err(|e| {
            let error = callback_error("program", &e);
            self.raised = Some(e);
            error
        })
    }
}

pub(crate) enum Device {
    Rig(Shared<SimulatedRig>),
    Py(Py<PyAny>),
}

pub(crate) fn device(obj: &Bound<'_, PyAny>) -> Device {
    match obj.cast::<PySimulatedRig>() {
        Ok(r) => Device::Rig(r.get().rig.clone()),
        Err(_) => Device::Py(obj.clone().unbind()),
    }
}

type SourceOf = Box<dyn Fn() -> Box<dyn Source + Send> + Send + Sync>;
type SinkOf = Box<dyn Fn() -> Box<dyn Sink + Send> + Send + Sync>;

/// `puj._core.NativeDevice`, the base class of the devices the loop runs without Python (the
/// simulated rig, `NatNetSource`, `Valves`): each extends it with the Rust source and/or sink
/// it is, and the runner finds them through it.
#[pyclass(name = "NativeDevice", module = "puj._core", subclass, frozen)]
pub struct PyNativeDevice {
    source: Option<SourceOf>,
    sink: Option<SinkOf>,
}

impl PyNativeDevice {
    /// A native source.
    pub fn source<S: Source + Clone + Send + Sync + 'static>(s: S) -> Self {
        Self {
            source: Some(Box::new(move || Box::new(s.clone()))),
            sink: None,
        }
    }

    /// A native sink.
    pub fn sink<S: Sink + Clone + Send + Sync + 'static>(s: S) -> Self {
        Self {
            source: None,
            sink: Some(Box::new(move || Box::new(s.clone()))),
        }
    }

    /// One device in both roles (handles to it are clones).
    pub fn both<D: Source + Sink + Clone + Send + Sync + 'static>(d: D) -> Self {
        let e = d.clone();
        Self {
            source: Some(Box::new(move || Box::new(d.clone()))),
            sink: Some(Box::new(move || Box::new(e.clone()))),
        }
    }
}

/// The native device `obj` is, or whose `_inner` it is (a Python facade such as
/// `puj.drivers.valves.Valves`).
fn native<'py>(obj: &Bound<'py, PyAny>) -> Option<Bound<'py, PyNativeDevice>> {
    obj.cast::<PyNativeDevice>().ok().cloned().or_else(|| {
        let inner = obj.getattr("_inner").ok()?;
        inner.cast::<PyNativeDevice>().ok().cloned()
    })
}

/// A source the loop reads without Python.
pub(crate) fn native_source(obj: &Bound<'_, PyAny>) -> Option<Box<dyn Source + Send>> {
    native(obj)?.get().source.as_ref().map(|f| f())
}

/// A sink the loop writes without Python.
pub(crate) fn native_sink(obj: &Bound<'_, PyAny>) -> Option<Box<dyn Sink + Send>> {
    native(obj)?.get().sink.as_ref().map(|f| f())
}
