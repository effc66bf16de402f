//! Python bindings of oism (`oism._oism`): conversion only, no maths.
//!
//! Every input is converted and validated here or by the design crate, which returns
//! `oism_core::Error` for shapes, NaN and definiteness; [`errors::to_py`] maps each variant to
//! one Python class. Long work runs with the GIL released ([`errors::detached`]), and a Rust
//! panic (a bug) is caught there and raised as `oism.DesignError`, never as a `PanicException`.
// The doc comments of the Python API are numpydoc for `help()` (Python literals such as `[0, 1]`),
// not rustdoc links.
#![allow(rustdoc::broken_intra_doc_links)]
pub mod args;
pub mod control;
pub mod convert;
pub mod design;
pub mod errors;
pub mod export;
pub mod gamma;
pub mod model;
pub mod pyjson;
pub mod sim;

use pyo3::prelude::*;

pub use errors::to_py;

/// The extension module.
#[pymodule]
fn _oism(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MAX_FILE_BYTES", oism_design::io::MAX_FILE_BYTES)?;
    m.add_class::<model::PyPlant>()?;
    m.add_class::<model::PyMultiPlant>()?;
    m.add_class::<design::PyMinMaxDesign>()?;
    m.add_class::<design::PyLqSchedule>()?;
    m.add_class::<control::PyController>()?;
    m.add_class::<sim::PyTrajectory>()?;
    m.add_class::<gamma::PyConstant>()?;
    m.add_class::<gamma::PySine>()?;
    m.add_class::<gamma::PySines>()?;
    m.add("SumOfSines", m.getattr("Sines")?)?;
    m.add_class::<gamma::PyRandomBounded>()?;
    m.add_class::<gamma::PyTanhState>()?;
    m.add_function(wrap_pyfunction!(sim::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(sim::sweep_runs, m)?)?;
    m.add_function(wrap_pyfunction!(sim::replay_run, m)?)?;
    m.add_function(wrap_pyfunction!(design::minmax_lq, m)?)?;
    m.add_function(wrap_pyfunction!(design::finite_horizon_lq, m)?)?;
    m.add_function(wrap_pyfunction!(design::paper_example, m)?)?;
    // Test hooks (`_raise_error`, `_panic`): only in a build with `--features test-hooks`.
    #[cfg(feature = "test-hooks")]
    {
        m.add_function(wrap_pyfunction!(errors::raise_error, m)?)?;
        m.add_function(wrap_pyfunction!(errors::panic_hook, m)?)?;
    }
    Ok(())
}
