//! `puj._core`: thin PyO3 bindings over `puj-core`. This crate only converts types and errors;
//! every algorithm lives in the core.

use pyo3::prelude::*;

mod actuation;
mod arm;
mod config;
mod control;
mod convert;
mod devices;
mod emulate;
mod error;
mod linalg;
mod measurement;
mod natnet;
mod pcc;
mod rig;
mod runner;
mod sim;
mod trajectory;
mod valves;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("SIM_CAPTURE_HZ", puj_io::session::SIM_CAPTURE_HZ)?;
    m.add(
        "ConvergenceError",
        m.py().get_type::<convert::ConvergenceError>(),
    )?;
    error::register(m)?;
    m.add_class::<config::PyConfig>()?;
    m.add_class::<arm::PyArm>()?;
    m.add_class::<pcc::PyPccArm>()?;
    m.add_class::<control::PyTaskSpaceController>()?;
    m.add_function(wrap_pyfunction!(arm::segment_transform, m)?)?;
    m.add_function(wrap_pyfunction!(pcc::pcc_transform, m)?)?;
    m.add_function(wrap_pyfunction!(pcc::pcc_from_transform, m)?)?;
    m.add_function(wrap_pyfunction!(pcc::pcc_to_puj, m)?)?;
    m.add_function(wrap_pyfunction!(linalg::pinv, m)?)?;
    m.add_function(wrap_pyfunction!(actuation::chambers_from_components, m)?)?;
    sim::register(m)?;
    runner::register(m)?;
    valves::register(m)?;
    natnet::register(m)?;
    emulate::register(m)?;
    Ok(())
}
