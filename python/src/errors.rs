//! The exception tree, mirroring [`viscomelt::Error`]: `Error` is the base, and each variant of
//! the Rust enum has its subclass.

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

create_exception!(viscomelt, Error, PyException, "Any viscomelt error.");
create_exception!(viscomelt, SceneError, Error, "A scene file or value is wrong (viscomelt::Error::Scene).");
create_exception!(viscomelt, MeshError, Error, "A mesh could not be read or used (viscomelt::Error::Mesh).");
create_exception!(
    viscomelt,
    SimulationError,
    Error,
    "The simulation could not be set up or became unstable (viscomelt::Error::Sim)."
);
create_exception!(viscomelt, ExportError, Error, "An output could not be written (viscomelt::Error::Export).");
create_exception!(
    viscomelt,
    CheckpointError,
    Error,
    "A checkpoint could not be written, read or matched to the scene (viscomelt::Error::Checkpoint)."
);

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("Error", py.get_type::<Error>())?;
    m.add("SceneError", py.get_type::<SceneError>())?;
    m.add("MeshError", py.get_type::<MeshError>())?;
    m.add("SimulationError", py.get_type::<SimulationError>())?;
    m.add("ExportError", py.get_type::<ExportError>())?;
    m.add("CheckpointError", py.get_type::<CheckpointError>())?;
    Ok(())
}

/// The message of `error` with the causes its Display does not already show.
fn message(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        let cause_text = cause.to_string();
        if !text.contains(&cause_text) {
            text.push_str(": ");
            text.push_str(&cause_text);
        }
        source = cause.source();
    }
    text
}

/// The Python exception for a library error.
pub fn to_py(error: viscomelt::Error) -> PyErr {
    let text = message(&error);
    match error {
        viscomelt::Error::Scene(_) => SceneError::new_err(text),
        viscomelt::Error::Mesh(_) | viscomelt::Error::Sim(viscomelt::sim::SimError::Mesh(_)) => MeshError::new_err(text),
        viscomelt::Error::Sim(_) => SimulationError::new_err(text),
        viscomelt::Error::Export(_) => ExportError::new_err(text),
        viscomelt::Error::Checkpoint(_) => CheckpointError::new_err(text),
        _ => Error::new_err(text),
    }
}

/// Shorthand for mapping any module error through [`viscomelt::Error`].
pub fn py_err(error: impl Into<viscomelt::Error>) -> PyErr {
    to_py(error.into())
}
