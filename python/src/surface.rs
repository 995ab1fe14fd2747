//! `viscomelt.surface`: level sets, temperature grids and the surface mesh of frames of a finished
//! point cache, through [`viscomelt::surfacing::surface_cache`] (what `viscomelt surface` runs), with
//! the GIL released while it works.

use std::ops::ControlFlow;
use std::path::PathBuf;

use pyo3::prelude::*;

use crate::errors::to_py;
use crate::scene::Scene;

/// Surfaces frames `frames = (first, last)` (default: all) of the point cache `cache` with the
/// `[output] vdb` / `mesh` settings of `scene` (a `Scene` or a scene file), into `out_dir` (default:
/// beside the cache). `progress(frame, done, total)` is called after each frame; returning False
/// stops. Returns the frames surfaced.
#[pyfunction]
#[pyo3(signature = (cache, *, scene=None, frames=None, out_dir=None, progress=None))]
pub fn surface(
    py: Python<'_>,
    cache: PathBuf,
    scene: Option<&Bound<'_, PyAny>>,
    frames: Option<(i64, i64)>,
    out_dir: Option<PathBuf>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Vec<i64>> {
    let scene = match scene {
        None => None,
        Some(value) => match value.cast::<Scene>() {
            Ok(scene) => Some(scene.get().inner.clone()),
            Err(_) => {
                let path: PathBuf = value.extract()?;
                Some(viscomelt::scene::from_toml_file(&path).map_err(crate::errors::py_err)?)
            }
        },
    };
    let options = viscomelt::surfacing::SurfaceOptions { cache, frames, out_dir, scene, vdb: None, mesh: None };
    let mut raised: Option<PyErr> = None;
    let result = py.detach(|| {
        viscomelt::surfacing::surface_cache(&options, &mut |frame, done, total| {
            Python::attach(|py| {
                let answer = py.check_signals().and_then(|()| match &progress {
                    Some(callback) => callback.call1(py, (frame, done, total)).and_then(|answer| {
                        let answer = answer.bind(py);
                        Ok(!answer.is_instance_of::<pyo3::types::PyBool>() || answer.is_truthy()?)
                    }),
                    None => Ok(true),
                });
                match answer {
                    Ok(true) => ControlFlow::Continue(()),
                    Ok(false) => ControlFlow::Break(()),
                    Err(error) => {
                        raised = Some(error);
                        ControlFlow::Break(())
                    }
                }
            })
        })
    });
    if let Some(error) = raised {
        return Err(error);
    }
    Ok(result.map_err(to_py)?.frames)
}
