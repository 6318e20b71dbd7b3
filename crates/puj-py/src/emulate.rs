//! `puj.io.Emulator`: the emulated arm (`puj_io::emulate`) from Python. Conversion only.

use std::sync::Mutex;

use numpy::PyArrayDyn;
use puj_io::thread::lock;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use puj_core::Config;
use puj_drivers::natnet::Version;
use puj_emu::emulate::{Emulator, EmulatorOptions};
use puj_sim::RigOptions;

use crate::convert::{new_array, write_poses};
use crate::error::io_err;

/// The simulated arm in real time behind a NatNet server and a Modbus TCP server on
/// 127.0.0.1 (see `docs/emulate.md`). Ports 0 are ephemeral; `ports` says which were bound.
#[pyclass(name = "Emulator", module = "puj._core", frozen)]
pub struct PyEmulator {
    inner: Mutex<Option<Emulator>>,
    mocap_rate_hz: f64,
}

fn version(v: (i64, i64)) -> PyResult<Version> {
    let b = |x: i64, what: &str| {
        u8::try_from(x).map_err(|_| {
            PyValueError::new_err(format!("natnet_version {what} = {x} must lie in [0, 255]"))
        })
    };
    let v = Version::new(b(v.0, "major")?, b(v.1, "minor")?);
    if !(Version::V3_0..=Version::V4_2).contains(&v) {
        return Err(PyValueError::new_err(format!(
            "natnet_version = {}.{} must lie in [3.0, 4.2]",
            v.major, v.minor
        )));
    }
    Ok(v)
}

impl PyEmulator {
    fn with<R>(&self, f: impl FnOnce(&Emulator) -> PyResult<R>) -> PyResult<R> {
        let g = lock(&self.inner);
        match g.as_ref() {
            Some(e) => f(e),
            None => Err(PyRuntimeError::new_err("the emulator was stopped")),
        }
    }
}

fn pressures<'py>(py: Python<'py>, p: &[[f64; 4]]) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    new_array(py, &[p.len(), 4], |o| o.copy_from_slice(p.as_flattened()))
}

#[pymethods]
impl PyEmulator {
    /// Starts the emulated arm of `config` (a `Config`, a TOML path, or None for the paper
    /// arm): bodies named as `[mocap] bodies`, valves decoded through `[valves]`. The rig's
    /// options are those of `SimulatedRig`; each one left `None` is that of
    /// `EmulatorOptions::default()` (the rig of `puj run --sim`,
    /// `puj_io::session::sim_rig_options`). `dead_chambers`: `(segment, chamber)` pairs
    /// (0-based) whose valve is dead (held at 0 Pa).
    #[new]
    #[pyo3(signature = (config=None, *, command_port=0, data_port=0, modbus_port=0,
        mocap_rate_hz=None, natnet_version=None, multicast=false, noise_m=None,
        latency_s=None, valve_time_constant_s=None, pivot_offset_m=None, tip_mass_kg=None,
        seed=0, dead_chambers=Vec::new()))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        config: Option<&Bound<'_, PyAny>>,
        command_port: u16,
        data_port: u16,
        modbus_port: u16,
        mocap_rate_hz: Option<f64>,
        natnet_version: Option<(i64, i64)>,
        multicast: bool,
        noise_m: Option<f64>,
        latency_s: Option<f64>,
        valve_time_constant_s: Option<f64>,
        pivot_offset_m: Option<f64>,
        tip_mass_kg: Option<f64>,
        seed: u64,
        dead_chambers: Vec<(i64, i64)>,
    ) -> PyResult<Self> {
        let dead_chambers = dead_chambers
            .into_iter()
            .map(|(s, c)| match (usize::try_from(s), usize::try_from(c)) {
                (Ok(s), Ok(c)) => Ok((s, c)),
                _ => Err(PyValueError::new_err(format!(
                    "dead_chambers: ({s}, {c}) must be (segment, chamber), 0-based, ≥ 0"
                ))),
            })
            .collect::<PyResult<Vec<_>>>()?;
        let c = match config {
            None => Config::paper_arm(),
            Some(_) => crate::config::resolve(config, None, None)?,
        };
        let d = EmulatorOptions::default();
        let opts = EmulatorOptions {
            command_port,
            data_port,
            modbus_port,
            mocap_rate_hz: mocap_rate_hz.unwrap_or(d.mocap_rate_hz),
            natnet_version: natnet_version.map_or(Ok(d.natnet_version), version)?,
            multicast,
            rig: RigOptions {
                noise_m: noise_m.unwrap_or(d.rig.noise_m),
                latency_s: latency_s.unwrap_or(d.rig.latency_s),
                valve_time_constant_s: valve_time_constant_s.unwrap_or(d.rig.valve_time_constant_s),
                pivot_offset_m: pivot_offset_m.unwrap_or(d.rig.pivot_offset_m),
                tip_mass_kg: tip_mass_kg.unwrap_or(d.rig.tip_mass_kg),
                seed,
                ..d.rig
            },
            dead_chambers,
        };
        let mocap_rate_hz = opts.mocap_rate_hz;
        let emu = py.detach(|| Emulator::start(&c, opts)).map_err(io_err)?;
        Ok(Self {
            inner: Mutex::new(Some(emu)),
            mocap_rate_hz,
        })
    }

    /// The rate the frames are streamed at (Hz).
    #[getter]
    fn mocap_rate_hz(&self) -> f64 {
        self.mocap_rate_hz
    }

    /// `{"command": …, "data": …, "modbus": …}`: the bound ports (NatNet command and data,
    /// Modbus TCP).
    #[getter]
    fn ports<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = self.with(|e| Ok(e.ports()))?;
        let d = PyDict::new(py);
        d.set_item("command", p.command)?;
        d.set_item("data", p.data)?;
        d.set_item("modbus", p.modbus)?;
        Ok(d)
    }

    /// `[(name, id), …]`: the streamed rigid bodies, base first.
    #[getter]
    fn bodies(&self) -> PyResult<Vec<(String, i32)>> {
        self.with(|e| {
            let (names, ids) = e.bodies();
            Ok(names.iter().cloned().zip(ids.iter().copied()).collect())
        })
    }

    /// The Modbus holding registers (device units, as clients wrote them).
    fn registers(&self) -> PyResult<Vec<u16>> {
        self.with(|e| Ok(e.registers()))
    }

    /// The pressures the rig is commanded now, `(n, 4)` Pa.
    fn commanded<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let p = self.with(|e| Ok(e.commanded()))?;
        pressures(py, &p)
    }

    /// The rig's actual (lagged) pressures, `(n, 4)` Pa.
    fn actual<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let p = self.with(|e| Ok(e.actual()))?;
        pressures(py, &p)
    }

    /// The rig's true segment-end frames now, `(n+1, 4, 4)`.
    fn true_frames<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let f = self.with(|e| Ok(e.true_frames()))?;
        new_array(py, &[f.len(), 4, 4], |o| write_poses(&f, o))
    }

    /// Counters: `ticks`, `overruns`, `max_lateness_s`, `sim_time_s`, `frames_sent`,
    /// `subscribers`, `modbus_writes`, `error` (None unless the simulation failed).
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.with(|e| Ok(e.stats()))?;
        let d = PyDict::new(py);
        d.set_item("ticks", s.ticks)?;
        d.set_item("overruns", s.overruns)?;
        d.set_item("max_lateness_s", s.max_lateness_s)?;
        d.set_item("sim_time_s", s.sim_time_s)?;
        d.set_item("frames_sent", s.frames_sent)?;
        d.set_item("subscribers", s.subscribers)?;
        d.set_item("modbus_writes", s.modbus_writes)?;
        d.set_item("error", s.error)?;
        Ok(d)
    }

    /// Sets body `index`'s tracking-valid flag (cleared: streamed untracked, zero pose).
    fn set_tracked(&self, index: usize, tracked: bool) -> PyResult<()> {
        self.with(|e| e.set_tracked(index, tracked).map_err(io_err))
    }

    /// Pauses (False) or resumes the frame stream; the arm keeps moving.
    fn set_streaming(&self, on: bool) -> PyResult<()> {
        self.with(|e| {
            e.set_streaming(on);
            Ok(())
        })
    }

    /// Stops the emulation and both servers (idempotent).
    fn stop(&self, py: Python<'_>) {
        let e = lock(&self.inner).take();
        if let Some(e) = e {
            py.detach(|| e.stop());
        }
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    #[pyo3(signature = (*_args))]
    fn __exit__(&self, py: Python<'_>, _args: &Bound<'_, pyo3::types::PyTuple>) {
        self.stop(py);
    }
}

/// Adds the class to `puj._core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEmulator>()?;
    Ok(())
}
