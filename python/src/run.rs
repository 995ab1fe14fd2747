//! `viscomelt.run`: a whole scene to its last frame through [`viscomelt::run`], with the GIL
//! released while simulating and re-acquired for the progress callback after each frame.

use std::ops::ControlFlow;
use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict};

use viscomelt::run::{Progress, RunOptions};

use crate::convert;
use crate::errors::to_py;
use crate::scene::Scene;

/// What a run did.
#[pyclass(module = "viscomelt._core", frozen, get_all)]
pub struct RunSummary {
    /// Simulated particles.
    particles: usize,
    /// Boundary particles of the colliders.
    boundary_particles: usize,
    /// Frames in the run (frame 1 included).
    frames: u32,
    /// The last frame written (less than `frames` when cancelled).
    last_frame: u32,
    /// Solver steps taken.
    steps: u64,
    /// Wall time of the whole run, s.
    wall_seconds: f64,
    /// The USD stage written.
    usd_path: PathBuf,
    /// Whether the progress callback, or a SIGINT whose Python handler did not raise, ended the run early
    /// (every frame written stays readable).
    cancelled: bool,
    /// Notes worth showing a user (open meshes, a thermal time scale).
    notes: Vec<String>,
    /// Statistics of the last frame written (the keys of a frame's stats dict).
    stats: Py<PyDict>,
    /// Wall time per stage over the run, s; None for a stage the scene does not run.
    stages: Py<PyDict>,
    /// The checkpoint frame a resumed run continued after (`resume=True`), or None.
    resumed_from: Option<u32>,
}

#[pymethods]
impl RunSummary {
    fn __repr__(&self) -> String {
        format!(
            "RunSummary(particles={}, frames={}, last_frame={}, steps={}, wall_seconds={:.3}, usd_path={:?}, cancelled={})",
            self.particles,
            self.frames,
            self.last_frame,
            self.steps,
            self.wall_seconds,
            self.usd_path.display().to_string(),
            if self.cancelled { "True" } else { "False" }
        )
    }
}

/// Runs `scene` to its last frame, writing its outputs frame by frame; with `resume`, from the newest
/// checkpoint beside the cache (`[output] checkpoint_every`), as `viscomelt run --resume` does; with
/// `surface=False` without the level sets and mesh, for `viscomelt.surface` (`--no-surface`).
#[pyfunction]
#[pyo3(signature = (scene, *, out_dir=None, frames=None, meshes=None, progress=None, resume=false, surface=true))]
pub fn run(
    scene: &Bound<'_, Scene>,
    out_dir: Option<PathBuf>,
    frames: Option<u32>,
    meshes: Option<&Bound<'_, PyDict>>,
    progress: Option<Py<PyAny>>,
    resume: bool,
    surface: bool,
) -> PyResult<RunSummary> {
    let py = scene.py();
    let scene = scene.get();
    if frames == Some(0) {
        return Err(crate::errors::SceneError::new_err("run(): frames must be at least 1"));
    }
    let meshes = convert::meshes_from_py(meshes, &scene.inner)?;
    let interrupt = viscomelt::interrupt::Interrupt::new();
    let signals = crate::simulation::sigint_guard(py, &interrupt)?;
    let options = RunOptions { out_dir, frames, resume, no_surface: !surface, interrupt: Some(interrupt) };
    let scene = scene.inner.clone();
    let mut raised: Option<PyErr> = None;
    let result = py.detach(|| {
        let mut on_frame = |p: Progress<'_>| -> ControlFlow<()> {
            Python::attach(|py| match report(py, progress.as_ref(), &p) {
                Ok(true) => ControlFlow::Continue(()),
                Ok(false) => ControlFlow::Break(()),
                Err(error) => {
                    raised = Some(error);
                    ControlFlow::Break(())
                }
            })
        };
        viscomelt::run::run_scene_with_meshes(&scene, &options, meshes, &mut on_frame)
    });
    drop(signals);
    if let Some(error) = raised {
        return Err(error);
    }
    let summary = result.map_err(to_py)?;
    // Ctrl-C stopped the run at a substep: Python's handler raises (KeyboardInterrupt by default); one that
    // does not leaves the run cancelled, its finished frames written.
    if summary.interrupted.is_some() {
        py.check_signals()?;
    }
    let last_frame = summary.last_frame.frame;
    Ok(RunSummary {
        particles: summary.particles,
        boundary_particles: summary.boundary_particles,
        frames: summary.frames,
        last_frame,
        steps: summary.steps,
        wall_seconds: summary.wall_seconds,
        usd_path: summary.usd_path,
        cancelled: summary.cancelled || summary.interrupted.is_some(),
        notes: summary.notes,
        stats: convert::stats_to_py(py, &summary.last_frame)?.unbind(),
        stages: convert::stages_to_py(py, &summary.stages)?.unbind(),
        resumed_from: summary.resumed_from,
    })
}

/// Calls `progress(frame, frames, stats)`; whether to go on. Ctrl-C (a pending signal) ends the
/// run with KeyboardInterrupt even without a callback.
fn report(py: Python<'_>, progress: Option<&Py<PyAny>>, p: &Progress<'_>) -> PyResult<bool> {
    py.check_signals()?;
    let Some(progress) = progress else { return Ok(true) };
    let stats = convert::stats_to_py(py, p.stats)?;
    let answer = progress.call1(py, (p.frame, p.frames, stats))?;
    let answer = answer.bind(py);
    Ok(!answer.is_instance_of::<PyBool>() || answer.is_truthy()?)
}
