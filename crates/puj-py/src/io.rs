//! `puj.io`: the shared Rust loop from Python — `Measurement`, `SimulatedRig`, `Trajectory`,
//! `Runner` and its `RunReport`. Python objects with `read()` / `write()` / `vent()` (and
//! `now()` / `wait_until()`) work as devices: the runner calls back into Python for them and
//! holds the GIL only for those calls; native devices (the rig, `NatNetSource`, `Valves`) run
//! without Python.

use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Vector3, Vector6};
use numpy::{PyArray1, PyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use puj_core::control::Target;
use puj_core::so3::DEFAULT_ORTHONORMALITY_TOLERANCE;
use puj_core::{Config, Pose};
use puj_io::clock::WallClock;
use puj_io::record::{Recorder, RecorderOptions, Recording};
use puj_io::reference::Trajectory;
use puj_io::runner::{Devices, Observer, RunOptions, RunReport, Runner, STAGES, TickRecord};
use puj_io::{Clock, Event, Measurement, Reference, Shared, Sink, Source};
use puj_sim::{RigOptions, SimulatedRig, TipSpring};

use crate::convert::{
    IntoPy, array, err, new_array, read_pose, shape_error, with_slice, write_poses,
};

/// Converts a loop error: bad input → `ValueError`, device failures → `OSError`.
pub fn io_err(e: puj_io::Error) -> PyErr {
    match e {
        puj_io::Error::Core(c) => err(c),
        puj_io::Error::Input { .. } => PyValueError::new_err(e.to_string()),
        puj_io::Error::Device { .. } | puj_io::Error::Timeout { .. } => {
            PyOSError::new_err(e.to_string())
        }
        _ => PyRuntimeError::new_err(e.to_string()),
    }
}

fn vec3(obj: &Bound<'_, PyAny>, argument: &str) -> PyResult<Vector3<f64>> {
    let a = array(obj, argument)?;
    match a.shape() {
        [3] => with_slice(&a, |s| Vector3::new(s[0], s[1], s[2])),
        other => Err(shape_error(argument, "(3,)", other)),
    }
}

/// `(n, 4)` pressures (Pa) from an array.
fn read_pressures(obj: &Bound<'_, PyAny>, n: Option<usize>) -> PyResult<Vec<[f64; 4]>> {
    let a = array(obj, "pressures")?;
    match a.shape() {
        [m, 4] if n.is_none_or(|n| n == *m) => with_slice(&a, |s| {
            s.chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect()
        }),
        other => Err(shape_error(
            "pressures",
            &n.map_or("(n, 4)".to_owned(), |n| format!("({n}, 4)")),
            other,
        )),
    }
}

fn pressures_array<'py>(py: Python<'py>, p: &[[f64; 4]]) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    new_array(py, &[p.len(), 4], |o| o.copy_from_slice(p.as_flattened()))
}

fn frames_array<'py>(py: Python<'py>, f: &[Pose]) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    new_array(py, &[f.len(), 4, 4], |o| write_poses(f, o))
}

/// One capture of the segment-end frames: `stamp_s` (local monotonic receive time, s),
/// `frames` (n+1, 4, 4), `valid` (n+1,) bool, `seq`, and the device's own stamp if any.
#[pyclass(name = "Measurement", module = "puj._core", frozen)]
pub struct PyMeasurement {
    inner: Measurement,
}

impl PyMeasurement {
    /// Wraps a measurement a native source produced.
    pub(crate) fn from_inner(inner: Measurement) -> Self {
        Self { inner }
    }
}

#[pymethods]
impl PyMeasurement {
    /// Frames marked valid must be finite rigid transforms (orthonormal rotations, last row
    /// `[0, 0, 0, 1]`); frames marked invalid are not read.
    #[new]
    #[pyo3(signature = (stamp_s, frames, valid=None, seq=0, device_stamp_s=None))]
    fn new(
        stamp_s: f64,
        frames: &Bound<'_, PyAny>,
        valid: Option<Vec<bool>>,
        seq: u64,
        device_stamp_s: Option<f64>,
    ) -> PyResult<Self> {
        if !stamp_s.is_finite() {
            return Err(PyValueError::new_err(format!(
                "stamp_s = {stamp_s} must be finite"
            )));
        }
        let a = array(frames, "frames")?;
        let k = match a.shape() {
            [k, 4, 4] if *k >= 2 => *k,
            other => return Err(shape_error("frames", "(n+1, 4, 4)", other)),
        };
        let valid = valid.unwrap_or_else(|| vec![true; k]);
        if valid.len() != k {
            return Err(PyValueError::new_err(format!(
                "valid: expected {k} flags (one per frame), got {}",
                valid.len()
            )));
        }
        let frames = with_slice(&a, |s| {
            (0..k)
                .map(|i| {
                    if valid[i] {
                        read_pose(
                            &s[16 * i..16 * i + 16],
                            DEFAULT_ORTHONORMALITY_TOLERANCE,
                            "frames",
                            i,
                        )
                    } else {
                        Ok(Pose::identity())
                    }
                })
                .collect::<Result<Vec<_>, _>>()
        })?
        .py()?;
        Ok(Self {
            inner: Measurement {
                stamp_s,
                device_stamp_s,
                seq,
                frames,
                valid,
            },
        })
    }

    #[getter]
    fn stamp_s(&self) -> f64 {
        self.inner.stamp_s
    }

    #[getter]
    fn device_stamp_s(&self) -> Option<f64> {
        self.inner.device_stamp_s
    }

    #[getter]
    fn seq(&self) -> u64 {
        self.inner.seq
    }

    /// (n+1, 4, 4) float64.
    #[getter]
    fn frames<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        frames_array(py, &self.inner.frames)
    }

    /// (n+1,) bool.
    #[getter]
    fn valid<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_slice(py, &self.inner.valid)
    }

    fn __repr__(&self) -> String {
        format!(
            "Measurement(stamp_s={}, seq={}, frames={}, valid={}/{})",
            self.inner.stamp_s,
            self.inner.seq,
            self.inner.frames.len(),
            self.inner.valid.iter().filter(|v| **v).count(),
            self.inner.valid.len()
        )
    }
}

/// The simulated arm behind simulated motion capture and valves, on simulated time: source,
/// sink and clock of a `Runner` at once. Loads are unknown to the controller.
#[pyclass(name = "SimulatedRig", module = "puj._core", frozen)]
pub struct PySimulatedRig {
    rig: Shared<SimulatedRig>,
}

fn tip_spring(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<TipSpring>> {
    let Some(s) = obj else { return Ok(None) };
    if s.is_none() {
        return Ok(None);
    }
    let (anchor, k): (Bound<'_, PyAny>, f64) = s.extract().map_err(|_| {
        PyValueError::new_err("tip_spring: expected (anchor (3,) in m, stiffness in N/m) or None")
    })?;
    Ok(Some(TipSpring {
        anchor_m: vec3(&anchor, "tip_spring.anchor")?,
        stiffness_n_m: k,
    }))
}

#[pymethods]
impl PySimulatedRig {
    #[new]
    #[pyo3(signature = (config=None, *, tip_mass_kg=0.0, tip_spring=None, pivot_offset_m=0.0,
        marker_radius_m=0.05, noise_m=0.0, latency_s=0.0, valve_time_constant_s=0.05,
        start_pressures=None, seed=0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        config: Option<&Bound<'_, PyAny>>,
        tip_mass_kg: f64,
        tip_spring: Option<&Bound<'_, PyAny>>,
        pivot_offset_m: f64,
        marker_radius_m: f64,
        noise_m: f64,
        latency_s: f64,
        valve_time_constant_s: f64,
        start_pressures: Option<&Bound<'_, PyAny>>,
        seed: u64,
    ) -> PyResult<Self> {
        let c = match config {
            None => Config::paper_arm(),
            Some(_) => crate::config::resolve(config, None, None)?,
        };
        let options = RigOptions {
            tip_mass_kg,
            tip_spring: self::tip_spring(tip_spring)?,
            pivot_offset_m,
            marker_radius_m,
            noise_m,
            latency_s,
            valve_time_constant_s,
            start_pressures: start_pressures
                .map(|p| read_pressures(p, Some(c.arm.segments)))
                .transpose()?,
            seed,
        };
        let rig = py.detach(|| SimulatedRig::new(&c, options)).py()?;
        Ok(Self {
            rig: Shared::new(rig),
        })
    }

    /// Number of segments n.
    #[getter]
    fn n_segments(&self) -> usize {
        self.rig.lock().n_segments()
    }

    /// Simulated time (s).
    fn now(&self) -> f64 {
        self.rig.lock().time()
    }

    /// Advances the simulation to `deadline_s` (s).
    fn wait_until(&self, py: Python<'_>, deadline_s: f64) -> PyResult<()> {
        let rig = self.rig.clone();
        py.detach(|| rig.lock().advance_to(deadline_s)).py()
    }

    /// The newest measurement at least `latency_s` old, or None if it was read already.
    fn read(&self) -> PyResult<Option<PyMeasurement>> {
        let mut rig = self.rig.lock();
        let mut m = Measurement::empty(rig.n_segments() + 1);
        m.seq = u64::MAX;
        match rig.read(&mut m).map_err(io_err)? {
            true => Ok(Some(PyMeasurement { inner: m })),
            false => Ok(None),
        }
    }

    /// Commands pressures (n, 4) Pa; non-finite or out-of-range values raise `ValueError`.
    fn write(&self, pressures: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut rig = self.rig.lock();
        let p = read_pressures(pressures, Some(rig.n_segments()))?;
        rig.command(&p).py()
    }

    /// Commands zero gauge pressure on every chamber.
    fn vent(&self) {
        self.rig.lock().vent();
    }

    /// True segment-end frames now (n+1, 4, 4).
    fn true_frames<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        frames_array(py, self.rig.lock().true_frames())
    }

    /// The commanded pressures (n, 4) Pa.
    #[getter]
    fn commanded<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        pressures_array(py, self.rig.lock().commanded())
    }

    /// The valves' actual pressures (n, 4) Pa.
    #[getter]
    fn actual<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        pressures_array(py, self.rig.lock().actual())
    }

    /// Changes the loads mid-run: a tip mass (kg; None keeps it) and a tip spring
    /// `(anchor (3,) m, stiffness N/m)` or None.
    #[pyo3(signature = (tip_mass_kg=None, tip_spring=None))]
    fn set_loads(
        &self,
        tip_mass_kg: Option<f64>,
        tip_spring: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let spring = self::tip_spring(tip_spring)?;
        let mut rig = self.rig.lock();
        let m = tip_mass_kg.unwrap_or(rig.options().tip_mass_kg);
        rig.set_loads(m, spring).py()
    }
}

/// A piecewise-linear trajectory of tip positions (optionally poses) from a CSV file or text
/// with a header `t,x,y,z` or `t,x,y,z,qx,qy,qz,qw` (s, m, unit quaternion).
#[pyclass(name = "Trajectory", module = "puj._core", frozen)]
pub struct PyTrajectory {
    inner: Trajectory,
}

#[pymethods]
impl PyTrajectory {
    /// Parses CSV text.
    #[staticmethod]
    fn from_csv(text: &str) -> PyResult<Self> {
        Ok(Self {
            inner: Trajectory::from_csv(text).map_err(io_err)?,
        })
    }

    /// Reads a CSV file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let text = std::fs::read_to_string(&path)
            .map_err(|e| PyOSError::new_err(format!("{}: {e}", path.display())))?;
        Trajectory::from_csv(&text)
            .map(|inner| Self { inner })
            .map_err(|e| PyValueError::new_err(format!("{}: {e}", path.display())))
    }

    /// Duration from the first to the last sample (s).
    #[getter]
    fn duration_s(&self) -> f64 {
        self.inner.duration_s()
    }

    /// `(target, velocity)` at `t_s`: a position (3,) or pose (4, 4), and `[v; ω]` (6,).
    fn at<'py>(
        &self,
        py: Python<'py>,
        t_s: f64,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyArrayDyn<f64>>)> {
        let (t, v) = self.inner.clone().at(t_s).map_err(io_err)?;
        let v = v.unwrap_or_else(Vector6::zeros);
        let target = match t {
            Target::Position(p) => new_array(py, &[3], |o| o.copy_from_slice(p.as_slice()))?,
            Target::Pose(p) => new_array(py, &[4, 4], |o| crate::convert::write_pose(&p, o))?,
        };
        Ok((
            target.into_any(),
            new_array(py, &[6], |o| o.copy_from_slice(v.as_slice()))?,
        ))
    }
}

// ---- Python objects as devices ------------------------------------------------------------

fn callback_error(role: &'static str, e: PyErr) -> puj_io::Error {
    puj_io::Error::Callback {
        role,
        // `PyErr`'s text starts with the exception's type: "ConnectionError: …".
        message: e.to_string(),
    }
}

struct PySource(Py<PyAny>);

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
        .map_err(|e| callback_error("source.read()", e))
    }
}

struct PySink(Py<PyAny>);

impl Sink for PySink {
    fn write(&mut self, pressures: &[[f64; 4]]) -> puj_io::Result<()> {
        Python::attach(|py| {
            let a = pressures_array(py, pressures)?;
            self.0.bind(py).call_method1("write", (a,))?;
            Ok(())
        })
        .map_err(|e| callback_error("sink.write()", e))
    }

    fn vent(&mut self) -> puj_io::Result<()> {
        Python::attach(|py| {
            self.0.bind(py).call_method0("vent")?;
            Ok(())
        })
        .map_err(|e| callback_error("sink.vent()", e))
    }
}

struct PyClock(Py<PyAny>);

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
struct SignalClock<'a> {
    inner: &'a mut dyn Clock,
    stop: &'a AtomicBool,
    interrupt: Option<PyErr>,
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

struct PyReference(Py<PyAny>);

fn read_target(obj: &Bound<'_, PyAny>) -> PyResult<Target> {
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
        .map_err(|e| callback_error("reference(t)", e))
    }
}

/// Calls a Python `progress(tick, total)` every `every` ticks.
struct Progress {
    callback: Py<PyAny>,
    total: u64,
    every: u64,
}

impl Observer for Progress {
    fn tick(&mut self, record: &TickRecord) -> puj_io::Result<()> {
        if record.tick % self.every == 0 {
            Python::attach(|py| {
                self.callback
                    .bind(py)
                    .call1((record.tick, self.total))
                    .map(|_| ())
            })
            .map_err(|e| callback_error("progress", e))?;
        }
        Ok(())
    }

    fn event(&mut self, _event: &Event) -> puj_io::Result<()> {
        Ok(())
    }
}

/// Several observers as one.
struct Observers<'a>(Vec<&'a mut dyn Observer>);

impl Observer for Observers<'_> {
    fn tick(&mut self, record: &TickRecord) -> puj_io::Result<()> {
        self.0.iter_mut().try_for_each(|o| o.tick(record))
    }

    fn event(&mut self, event: &Event) -> puj_io::Result<()> {
        self.0.iter_mut().try_for_each(|o| o.event(event))
    }
}

enum Device {
    Rig(Shared<SimulatedRig>),
    Py(Py<PyAny>),
}

fn device(obj: &Bound<'_, PyAny>) -> Device {
    match obj.cast::<PySimulatedRig>() {
        Ok(r) => Device::Rig(r.get().rig.clone()),
        Err(_) => Device::Py(obj.clone().unbind()),
    }
}

/// A source the loop reads without Python: the rig, or the NatNet source.
fn native_source(obj: &Bound<'_, PyAny>) -> Option<Box<dyn Source + Send>> {
    if let Ok(r) = obj.cast::<PySimulatedRig>() {
        return Some(Box::new(r.get().rig.clone()));
    }
    if let Ok(s) = obj.cast::<crate::natnet::PyNatNetSource>() {
        return Some(Box::new(s.get().source.clone()));
    }
    None
}

/// A sink the loop writes without Python: the rig, or valves opened from `[valves]` (also
/// behind the `puj.drivers.valves.Valves` facade, whose `_inner` they are).
fn native_sink(obj: &Bound<'_, PyAny>) -> Option<Box<dyn Sink + Send>> {
    if let Ok(r) = obj.cast::<PySimulatedRig>() {
        return Some(Box::new(r.get().rig.clone()));
    }
    let valves = |o: &Bound<'_, PyAny>| {
        o.cast::<crate::valves::PyValves>()
            .ok()
            .map(|v| Box::new(v.get().handle()) as Box<dyn Sink + Send>)
    };
    valves(obj).or_else(|| obj.getattr("_inner").ok().and_then(|i| valves(&i)))
}

/// The loop: read → check → update → limit → write → record at the controller's rate, with the
/// safety supervisor between the controller and the sink (see `docs/architecture.md`).
#[pyclass(name = "Runner", module = "puj._core")]
pub struct PyRunner {
    runner: Mutex<Runner>,
    source: Py<PyAny>,
    sink: Py<PyAny>,
    clock: Option<Py<PyAny>>,
    record: Option<PathBuf>,
}

#[pymethods]
impl PyRunner {
    /// `config`: a `Config` or TOML path; `source`: an object with `read() -> Measurement |
    /// None`; `sink`: with `write(pressures (n, 4) Pa)` and `vent()`; `clock`: with `now()` and
    /// `wait_until(t)` (default: the source when it is a `SimulatedRig`, else the monotonic
    /// wall clock); `controller`: a `TaskSpaceController` (for the same arm) whose config and
    /// state the run uses (default: a new one from `config`, starting from the pressures the
    /// rig holds); `record`: an MCAP path.
    #[new]
    #[pyo3(signature = (config, source, sink, *, clock=None, controller=None, record=None))]
    fn new(
        config: &Bound<'_, PyAny>,
        source: &Bound<'_, PyAny>,
        sink: &Bound<'_, PyAny>,
        clock: Option<&Bound<'_, PyAny>>,
        controller: Option<&Bound<'_, crate::control::PyTaskSpaceController>>,
        record: Option<PathBuf>,
    ) -> PyResult<Self> {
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
        Ok(Self {
            runner: Mutex::new(runner),
            source: source.clone().unbind(),
            sink: sink.clone().unbind(),
            clock: clock.map(|c| c.clone().unbind()),
            record,
        })
    }

    /// Runs for `duration_s` towards `reference`: a position (3,), a pose (4, 4), a
    /// `Trajectory`, or a callable `t -> target` or `t -> (target, velocity | None)` (t in s
    /// since the start). `progress(tick, total)` is called every `progress_every` ticks.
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
            (None, Device::Py(_)) => Box::new(WallClock::default()),
        };
        let is_rig = matches!(device(self.source.bind(py)), Device::Rig(_));
        let mut recorder = match &self.record {
            Some(path) => {
                let runner = self.runner.lock().unwrap_or_else(|e| e.into_inner());
                let options = RecorderOptions {
                    truth: is_rig,
                    start_pressures: Some(runner.state().pressures.clone()),
                    ..RecorderOptions::default()
                };
                let r = Recorder::create(
                    path,
                    runner.controller().n_segments(),
                    &runner.config().to_toml(),
                    options,
                )
                .map_err(io_err)?;
                Some(r)
            }
            None => None,
        };
        let mut runner = self.runner.lock().unwrap_or_else(|e| e.into_inner());
        let total = (duration_s * runner.controller().config().rate_hz)
            .round()
            .max(0.0) as u64;
        let mut progress = progress.map(|callback| Progress {
            callback,
            total,
            every: progress_every.max(1),
        });
        let stop = AtomicBool::new(false);
        let runner: &mut Runner = &mut runner;
        let (result, interrupt) = py.detach(|| {
            let mut clock = SignalClock {
                inner: clock.as_mut(),
                stop: &stop,
                interrupt: None,
            };
            let mut observers = Vec::<&mut dyn Observer>::new();
            if let Some(r) = recorder.as_mut() {
                observers.push(r);
            }
            if let Some(p) = progress.as_mut() {
                observers.push(p);
            }
            let mut observers = Observers(observers);
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                runner.run(
                    Devices {
                        source: source.as_mut(),
                        sink: sink.as_mut(),
                        clock: &mut clock,
                    },
                    reference.as_mut(),
                    RunOptions::for_duration(duration_s),
                    Some(&mut observers),
                    Some(&stop),
                )
            }));
            (r, clock.interrupt.take())
        });
        if let Some(r) = recorder.take() {
            r.finish().map_err(io_err)?;
        }
        let report = match result {
            Ok(r) => r.map_err(io_err)?,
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
/// returned: `{"ok", "attempts", "error", "summary"}`), and the per-tick `trace`.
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
    let (check, complete) = py
        .detach(|| -> puj_io::Result<_> {
            let rec = Recording::open(&path)?;
            let config = Config::from_toml(&rec.config_text)?;
            let mut runner = Runner::new(&config)?;
            if let Some(p) = &rec.start_pressures {
                runner.start_from(p)?;
            }
            let ticks: Vec<_> = rec.ticks().collect();
            let (check, _) = puj_io::replay::check(&mut runner, ticks)?;
            Ok((check, rec.complete))
        })
        .map_err(io_err)?;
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
    m.add_class::<PyMeasurement>()?;
    m.add_class::<PySimulatedRig>()?;
    m.add_class::<PyTrajectory>()?;
    m.add_class::<PyRunner>()?;
    m.add_class::<PyRunReport>()?;
    Ok(())
}
