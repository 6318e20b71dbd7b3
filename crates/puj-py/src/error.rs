//! The one place where loop and driver errors become Python exceptions, by
//! [`puj_io::ErrorKind`] (the table in `docs/architecture.md`): bad input and configuration →
//! `ValueError`, non-convergence → `ConvergenceError`, no answer → `TimeoutError`, a lost
//! connection → `ConnectionError`, any other device failure → [`DeviceError`] (an `OSError`),
//! a recording → `OSError`. The core's own errors keep the core's mapping
//! ([`crate::convert::err`]).

use pyo3::exceptions::{
    PyConnectionError, PyOSError, PyRuntimeError, PyTimeoutError, PyValueError,
};
use pyo3::prelude::*;

use puj_io::ErrorKind;

pyo3::create_exception!(
    _core,
    DeviceError,
    pyo3::exceptions::PyOSError,
    "A device (motion capture, valves) failed; the message names it."
);

/// Converts a loop or driver error to its Python exception.
pub fn io_err(e: puj_io::Error) -> PyErr {
    let kind = e.kind();
    let msg = e.to_string();
    match (kind, e) {
        (_, puj_io::Error::Core(c)) => crate::convert::err(c),
        (ErrorKind::Input | ErrorKind::Config, _) => PyValueError::new_err(msg),
        (ErrorKind::Convergence, _) => crate::convert::ConvergenceError::new_err(msg),
        (ErrorKind::Timeout, _) => PyTimeoutError::new_err(msg),
        (ErrorKind::Disconnected, _) => PyConnectionError::new_err(msg),
        (ErrorKind::Device, _) => DeviceError::new_err(msg),
        (ErrorKind::Recording, _) => PyOSError::new_err(msg),
        // Where the exception itself was kept (`Runner.run`'s progress callback) it is raised
        // instead; here only its type and text are left ("ConnectionError: …").
        (ErrorKind::Callback, _) => PyRuntimeError::new_err(msg),
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("DeviceError", m.py().get_type::<DeviceError>())
}
