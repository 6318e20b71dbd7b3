//! `puj._core.Valves` (the valve sink of `[valves]`) and `puj._core.ModbusServer` (the loopback
//! Modbus TCP server of the emulated arm). Conversion only; every request runs without the GIL.

use std::sync::{Arc, Mutex};

use numpy::{PyArrayDyn, PyUntypedArrayMethods};
use puj_io::thread::lock;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

use puj_emu::modbus_server::ModbusServer;
use puj_io::Sink;

use crate::config::PyConfig;
use crate::convert::{array, new_array, shape_error, to_vec};
use crate::devices::PyNativeDevice;
use crate::error::io_err;

struct Inner {
    sink: Box<dyn Sink + Send>,
    vents: u64,
    last_vent_error: Option<String>,
}

/// The open valve driver as the runner uses it natively (no Python in the loop): every call
/// locks the one driver; vents are counted and their last failure kept for the report.
#[derive(Clone)]
pub struct ValveHandle(Arc<Mutex<Inner>>);

impl ValveHandle {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        lock(&self.0)
    }
}

impl Sink for ValveHandle {
    fn write(&mut self, pressures: &[[f64; 4]]) -> puj_io::Result<()> {
        self.lock().sink.write(pressures)
    }

    fn vent(&mut self) -> puj_io::Result<()> {
        let mut g = self.lock();
        g.vents += 1;
        let r = g.sink.vent();
        g.last_vent_error = r.as_ref().err().map(ToString::to_string);
        r
    }
}

/// The valves of a configuration; see `puj.drivers.valves`.
#[pyclass(name = "Valves", module = "puj._core", frozen, extends = PyNativeDevice)]
pub struct PyValves {
    inner: ValveHandle,
    segments: usize,
    backend: &'static str,
    limit_pa: f64,
}

impl PyValves {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock()
    }

    /// The driver as a native sink of the runner.
    pub fn handle(&self) -> ValveHandle {
        self.inner.clone()
    }
}

#[pymethods]
impl PyValves {
    /// Connects to the valves `config.valves` describes (a no-op sink for backend "none").
    #[staticmethod]
    fn open(py: Python<'_>, config: &PyConfig) -> PyResult<Py<Self>> {
        let c = config.inner.clone();
        let sink = py.detach(|| puj_drivers::open_sink(&c)).map_err(io_err)?;
        let inner = ValveHandle(Arc::new(Mutex::new(Inner {
            sink,
            vents: 0,
            last_vent_error: None,
        })));
        let valves = Self {
            inner: inner.clone(),
            segments: c.arm.segments,
            backend: c.valves.backend.name(),
            limit_pa: c
                .valves
                .limit_pa(c.actuation.max_pressure_pa)
                .min(c.actuation.max_pressure_pa),
        };
        Py::new(
            py,
            PyClassInitializer::from(PyNativeDevice::sink(inner)).add_subclass(valves),
        )
    }

    /// `"modbus_tcp"`, `"serial"` or `"none"`.
    #[getter]
    fn backend(&self) -> &'static str {
        self.backend
    }

    /// Segments (rows of a command).
    #[getter]
    fn segments(&self) -> usize {
        self.segments
    }

    /// Commands are clamped to `[0, limit_pa]` (Pa): the smaller of `valves.max_pressure_pa`
    /// and `actuation.max_pressure_pa`.
    #[getter]
    fn limit_pa(&self) -> f64 {
        self.limit_pa
    }

    /// Commands `(n, 4)` chamber pressures (Pa): clamped, scaled and sent in one request.
    fn write(&self, py: Python<'_>, pressures: &Bound<'_, PyAny>) -> PyResult<()> {
        let a = array(pressures, "pressures")?;
        let n = self.segments;
        if a.shape() != [n, 4] {
            return Err(shape_error("pressures", &format!("({n}, 4)"), a.shape()));
        }
        let v = to_vec(&a)?;
        let p: Vec<[f64; 4]> = v
            .chunks_exact(4)
            .map(|r| [r[0], r[1], r[2], r[3]])
            .collect();
        py.detach(|| self.lock().sink.write(&p)).map_err(io_err)
    }

    /// Vents every chamber (reconnects once if needed).
    fn vent(&self, py: Python<'_>) -> PyResult<()> {
        let mut h = self.handle();
        py.detach(move || h.vent()).map_err(io_err)
    }

    /// Vents attempted so far (by `vent()`, `close()` or a run on these valves).
    #[getter]
    fn vent_attempts(&self) -> u64 {
        self.lock().vents
    }

    /// The error of the last vent attempt, or None if it succeeded (or none was made).
    #[getter]
    fn last_vent_error(&self) -> Option<String> {
        self.lock().last_vent_error.clone()
    }

    /// Vents, then releases the device (a slot terminal's slots are deactivated); later calls
    /// go to a no-op sink.
    fn close(&self, py: Python<'_>) -> PyResult<()> {
        py.detach(|| {
            let mut g = self.lock();
            g.vents += 1;
            let r = g.sink.vent();
            g.last_vent_error = r.as_ref().err().map(ToString::to_string);
            g.sink = Box::new(puj_io::NullSink::default());
            r
        })
        .map_err(io_err)
    }

    /// The actual pressures read back at the last write, `(n, 4)` Pa, or None.
    fn actual<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArrayDyn<f64>>>> {
        let g = self.lock();
        let Some(a) = g.sink.actual() else {
            return Ok(None);
        };
        let flat: Vec<f64> = a.iter().flatten().copied().collect();
        new_array(py, &[a.len(), 4], |o| o.copy_from_slice(&flat)).map(Some)
    }
}

/// A Modbus TCP server on 127.0.0.1 in a background thread.
#[pyclass(name = "ModbusServer", module = "puj._core", frozen)]
pub struct PyModbusServer {
    inner: Mutex<Option<ModbusServer>>,
}

impl PyModbusServer {
    fn with<R>(&self, f: impl FnOnce(&ModbusServer) -> PyResult<R>) -> PyResult<R> {
        let g = lock(&self.inner);
        match g.as_ref() {
            Some(s) => f(s),
            None => Err(PyRuntimeError::new_err("the Modbus server was stopped")),
        }
    }
}

#[pymethods]
impl PyModbusServer {
    /// Listens on 127.0.0.1:`port` (0: a free port) with `holding` holding and `input` input
    /// registers.
    #[new]
    #[pyo3(signature = (port=0, holding=16, input=16))]
    fn new(port: u16, holding: usize, input: usize) -> PyResult<Self> {
        for (name, v) in [("holding", holding), ("input", input)] {
            if v > 65_536 {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "{name} = {v} must be ≤ 65536"
                )));
            }
        }
        Ok(Self {
            inner: Mutex::new(Some(
                ModbusServer::start(port, holding, input).map_err(io_err)?,
            )),
        })
    }

    /// The port it listens on.
    #[getter]
    fn port(&self) -> PyResult<u16> {
        self.with(|s| Ok(s.local_addr().port()))
    }

    /// The holding registers (what clients wrote).
    fn holding(&self) -> PyResult<Vec<u16>> {
        self.with(|s| Ok(s.holding()))
    }

    /// Write requests served so far.
    #[getter]
    fn writes(&self) -> PyResult<u64> {
        self.with(|s| Ok(s.writes()))
    }

    /// Sets input registers from `start` on.
    fn set_input(&self, start: usize, values: Vec<u16>) -> PyResult<()> {
        self.with(|s| {
            s.set_input(start, &values)
                .map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))
        })
    }

    /// Stops the server and closes its connections (idempotent).
    fn stop(&self, py: Python<'_>) {
        let s = lock(&self.inner).take();
        if let Some(s) = s {
            py.detach(|| s.stop());
        }
    }
}

/// Adds the classes of this module to `puj._core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyValves>()?;
    m.add_class::<PyModbusServer>()?;
    Ok(())
}
