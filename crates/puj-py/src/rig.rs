//! `puj.io.SimulatedRig`: the simulated arm as source, sink and clock of a `Runner`.

use numpy::PyArrayDyn;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use puj_core::Config;
use puj_io::{Measurement, Shared, Source};
use puj_sim::{RigOptions, SimulatedRig, TipSpring};

use crate::convert::IntoPy;
use crate::error::io_err;

use crate::devices::PyNativeDevice;
use crate::measurement::{PyMeasurement, frames_array, pressures_array, read_pressures, vec3};

/// The simulated arm behind simulated motion capture and valves, on simulated time: source,
/// sink and clock of a `Runner` at once. Loads are unknown to the controller.
#[pyclass(name = "SimulatedRig", module = "puj._core", frozen, extends = PyNativeDevice)]
pub struct PySimulatedRig {
    pub(crate) rig: Shared<SimulatedRig>,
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

/// `config` as a `Config` (None: the paper arm).
fn resolve(config: Option<&Bound<'_, PyAny>>) -> PyResult<Config> {
    match config {
        None => Ok(Config::paper_arm()),
        Some(_) => crate::config::resolve(config, None, None),
    }
}

impl PySimulatedRig {
    fn start(
        py: Python<'_>,
        config: &Config,
        options: RigOptions,
    ) -> PyResult<PyClassInitializer<Self>> {
        let rig = Shared::new(py.detach(|| SimulatedRig::new(config, options)).py()?);
        Ok(PyClassInitializer::from(PyNativeDevice::both(rig.clone())).add_subclass(Self { rig }))
    }
}

#[pymethods]
impl PySimulatedRig {
    /// The rig of `config` (a `Config`, a TOML path, or None for the paper arm). Each option
    /// left `None` is that of `RigOptions::default()`: an ideal capture (no noise, no
    /// latency, one capture per `wait_until`), 5 cm marker rings on the segment centres, 50 ms
    /// valves, no load. `capture_hz` > 0 runs the cameras on their own clock.
    #[new]
    #[pyo3(signature = (config=None, *, tip_mass_kg=None, tip_spring=None, pivot_offset_m=None,
        marker_radius_m=None, noise_m=None, latency_s=None, capture_hz=None,
        valve_time_constant_s=None, start_pressures=None, seed=0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        config: Option<&Bound<'_, PyAny>>,
        tip_mass_kg: Option<f64>,
        tip_spring: Option<&Bound<'_, PyAny>>,
        pivot_offset_m: Option<f64>,
        marker_radius_m: Option<f64>,
        noise_m: Option<f64>,
        latency_s: Option<f64>,
        capture_hz: Option<f64>,
        valve_time_constant_s: Option<f64>,
        start_pressures: Option<&Bound<'_, PyAny>>,
        seed: u64,
    ) -> PyResult<PyClassInitializer<Self>> {
        let c = resolve(config)?;
        let d = RigOptions::default();
        let options = RigOptions {
            tip_mass_kg: tip_mass_kg.unwrap_or(d.tip_mass_kg),
            tip_spring: self::tip_spring(tip_spring)?,
            pivot_offset_m: pivot_offset_m.unwrap_or(d.pivot_offset_m),
            marker_radius_m: marker_radius_m.unwrap_or(d.marker_radius_m),
            noise_m: noise_m.unwrap_or(d.noise_m),
            latency_s: latency_s.unwrap_or(d.latency_s),
            capture_hz: capture_hz.unwrap_or(d.capture_hz),
            valve_time_constant_s: valve_time_constant_s.unwrap_or(d.valve_time_constant_s),
            start_pressures: start_pressures
                .map(|p| read_pressures(p, Some(c.arm.segments)))
                .transpose()?,
            seed,
        };
        Self::start(py, &c, options)
    }

    /// The rig of `puj run --sim` and `puj-ctl run --sim` for `config`
    /// (`puj_io::session::sim_rig_options`): 0.2 mm marker noise, cameras at `SIM_CAPTURE_HZ`
    /// (120 Hz) with 10 ms latency, 50 ms valves, seed `seed`.
    #[staticmethod]
    #[pyo3(signature = (config=None, *, seed=0))]
    fn for_sim_run(
        py: Python<'_>,
        config: Option<&Bound<'_, PyAny>>,
        seed: u64,
    ) -> PyResult<Py<Self>> {
        let c = resolve(config)?;
        let init = Self::start(py, &c, puj_io::session::sim_rig_options(seed))?;
        Py::new(py, init)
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
