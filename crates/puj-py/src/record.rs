//! Test-only binding: writes the synthetic recording of `puj_io::record::synthetic_tick` so that
//! the Python reader (`puj.recording`) is checked against files written by the Rust recorder.

use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;

use puj_io::record::{Recorder, RecorderOptions, write_synthetic};

fn io_err(e: puj_io::Error) -> PyErr {
    match e {
        puj_io::Error::Core(e) => crate::convert::err(e),
        e => PyOSError::new_err(e.to_string()),
    }
}

/// Writes `n_ticks` synthetic ticks (seed `seed`, `n_segments` segments, true frames when
/// `truth`) and their events to a new recording at `path`, sleeping `period_s` after each tick
/// and calling `progress(i)` after tick `i` is recorded. Leaves the file complete (footer
/// written) unless the process is killed.
#[pyfunction]
#[pyo3(name = "_write_test_recording")]
#[pyo3(signature = (path, n_ticks, seed, *, n_segments = 4, truth = true, period_s = 0.0, config_text = "", progress = None))]
#[allow(clippy::too_many_arguments)]
pub fn write_test_recording(
    py: Python<'_>,
    path: std::path::PathBuf,
    n_ticks: u64,
    seed: u64,
    n_segments: usize,
    truth: bool,
    period_s: f64,
    config_text: &str,
    progress: Option<Py<PyAny>>,
) -> PyResult<()> {
    if !(period_s.is_finite() && (0.0..=1.0).contains(&period_s)) {
        return Err(PyValueError::new_err(format!(
            "period_s = {period_s} is outside [0, 1]"
        )));
    }
    let options = RecorderOptions {
        truth,
        ..RecorderOptions::default()
    };
    let mut rec = Recorder::create(&path, n_segments, config_text, options).map_err(io_err)?;
    let mut raised: Option<PyErr> = None;
    let r = write_synthetic(&mut rec, n_ticks, seed, period_s, |i| match &progress {
        Some(f) => f.call1(py, (i,)).map(|_| ()).map_err(|e| {
            raised = Some(e);
            puj_io::Error::Callback {
                role: "progress",
                message: String::new(),
            }
        }),
        None => Ok(()),
    });
    if let Some(e) = raised {
        return Err(e);
    }
    r.map_err(io_err)?;
    rec.finish().map_err(io_err)?;
    Ok(())
}

/// Registers the binding.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(write_test_recording, m)?)
}
