//! `viscomelt._core`: the Python face of the viscomelt library. A thin layer: scenes, runs and
//! simulations are the library's own ([`viscomelt::Scene`], [`viscomelt::run`],
//! [`viscomelt::Simulation`]); this crate converts arguments, releases the GIL while the solver
//! works, and maps [`viscomelt::Error`] onto the Python exception tree.

mod convert;
mod errors;
mod run;
mod scene;
mod simulation;
mod surface;

use pyo3::prelude::*;

/// Runs the `viscomelt` command line with `argv` (program name first); returns its exit code.
#[pyfunction]
fn main(py: Python<'_>, argv: Vec<String>) -> u8 {
    py.detach(move || viscomelt::cli::exit_status_with_args(argv))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(m)?;
    m.add_class::<scene::Scene>()?;
    m.add_class::<run::RunSummary>()?;
    m.add_class::<simulation::Simulation>()?;
    m.add_class::<simulation::FieldBuffer>()?;
    m.add_function(wrap_pyfunction!(run::run, m)?)?;
    m.add_function(wrap_pyfunction!(surface::surface, m)?)?;
    m.add_function(wrap_pyfunction!(main, m)?)?;
    Ok(())
}
