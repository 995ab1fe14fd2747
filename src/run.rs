//! Running a whole scene: set up, write frame 1, then advance and write frame after frame.
//! The CLI and the Python package both drive scenes through [`run_scene`].

use std::ops::ControlFlow;
use std::path::PathBuf;
use std::time::Instant;

use crate::Error;
use crate::interrupt::Interrupt;
use crate::export::{FrameExport, StageSettings, StatsWriter, UsdCacheWriter, requested_attributes};
use crate::scene::Scene;
use crate::sim::{FrameStats, SimError, Simulation, StageTimes};

/// Overrides of a scene's output settings for one run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Output directory instead of `[output] dir`.
    pub out_dir: Option<PathBuf>,
    /// Frame count instead of `[scene] frames`.
    pub frames: Option<u32>,
    /// Checked after every substep: once raised, the run stops there, drops the frame in progress and
    /// returns its summary with [`RunSummary::interrupted`] set (every finished frame stays written).
    pub interrupt: Option<Interrupt>,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Simulated particles.
    pub particles: usize,
    /// Boundary particles.
    pub boundary_particles: usize,
    /// Frames in the run (frame 1 included); `last_frame.frame` is the last one written.
    pub frames: u32,
    /// Steps taken.
    pub steps: u64,
    /// Wall time of the whole run, s.
    pub wall_seconds: f64,
    /// Wall time per stage.
    pub stages: StageTimes,
    /// The USD stage written.
    pub usd_path: PathBuf,
    /// Statistics of the last frame.
    pub last_frame: FrameStats,
    /// Notes worth showing a user (open meshes, thermal time scale).
    pub notes: Vec<String>,
    /// Whether the progress callback stopped the run before its last frame (every frame
    /// written so far stays readable).
    pub cancelled: bool,
    /// The signal number (or other value) of the [`RunOptions::interrupt`] that stopped the run at a
    /// substep; the frame in progress then was dropped.
    pub interrupted: Option<i32>,
}

/// Progress after each written frame.
#[derive(Debug, Clone, Copy)]
pub struct Progress<'a> {
    /// The frame just written.
    pub frame: u32,
    /// Frames in the run.
    pub frames: u32,
    /// Its statistics.
    pub stats: &'a FrameStats,
}

/// Applies `options` to a copy of `scene`.
pub fn with_options(scene: &Scene, options: &RunOptions) -> Scene {
    let mut scene = scene.clone();
    if let Some(dir) = &options.out_dir {
        scene.output.dir.clone_from(dir);
    }
    if let Some(frames) = options.frames {
        scene.scene.frames = frames.max(1);
    }
    scene
}

/// Notes about a set-up simulation that a user should see.
pub fn setup_notes(scene: &Scene, simulation: &Simulation) -> Vec<String> {
    let mut notes = Vec::new();
    let report = simulation.setup_report();
    for (i, object) in scene.objects.iter().enumerate() {
        if report.open_edges[i] > 0 {
            notes.push(format!(
                "object {:?}: the mesh is open ({} boundary edges); {:.2} % of the lattice points tested were undecidable",
                object.name,
                report.open_edges[i],
                100.0 * report.ambiguous_fraction[i]
            ));
        }
    }
    for (i, object) in scene.objects.iter().enumerate() {
        if report.reoriented[i] > 0 {
            notes.push(format!("object {:?}: {} triangles faced the other way from the rest of their shell and were flipped", object.name, report.reoriented[i]));
        }
        let covered = report.covered[i];
        if covered.by_objects > 0 {
            notes.push(format!("object {:?}: {} particles started inside an earlier object and were left out", object.name, covered.by_objects));
        }
        if covered.by_colliders > 0 {
            notes.push(format!("object {:?}: {} particles started inside a collider and were left out", object.name, covered.by_colliders));
        }
    }
    if let Some(heat) = simulation.settings().heat
        && heat.time_scale != 1.0
    {
        notes.push(format!("thermal.time_scale = {}: heat flows {}× faster than physical", heat.time_scale, heat.time_scale));
    }
    notes
}

/// Runs `scene` to its last frame, writing the USD cache (and statistics if asked) frame by
/// frame, and calling `progress` after every frame; `progress` returning `ControlFlow::Break`
/// ends the run after that frame.
pub fn run_scene(
    scene: &Scene,
    options: &RunOptions,
    progress: &mut dyn FnMut(Progress<'_>) -> ControlFlow<()>,
) -> Result<RunSummary, Error> {
    run_scene_with_meshes(scene, options, Vec::new(), progress)
}

/// [`run_scene`] with meshes given as arrays for some objects (by object index).
pub fn run_scene_with_meshes(
    scene: &Scene,
    options: &RunOptions,
    meshes: Vec<(usize, crate::mesh::TriMesh)>,
    progress: &mut dyn FnMut(Progress<'_>) -> ControlFlow<()>,
) -> Result<RunSummary, Error> {
    let started = Instant::now();
    let scene = with_options(scene, options);
    let mut simulation = Simulation::with_meshes(&scene, meshes)?;
    let notes = setup_notes(&scene, &simulation);
    let attributes = requested_attributes(&scene);
    let usd_path = scene.output.dir.join(&scene.output.usd);
    let mut writer = UsdCacheWriter::create(
        &usd_path,
        StageSettings { fps: scene.scene.fps, start_frame: 1, object_names: scene.objects.iter().map(|o| o.name.clone()).collect(), attributes },
    )
    .map_err(crate::export::ExportError::from)?;
    #[cfg(feature = "openvdb")]
    let mut surfaces = crate::export::vdb::SurfaceExport::create(&scene, &mut writer)?;
    let mut stats_writer = match &scene.output.stats {
        Some(name) => Some(StatsWriter::create(&scene.output.dir.join(name))?),
        None => None,
    };
    let mut export = FrameExport::default();
    let width = scene.scene.particle_spacing as f32;
    let frames = scene.scene.frames;
    let mut export_times = StageTimes::default();
    let mut write_frame = |simulation: &Simulation, writer: &mut UsdCacheWriter| -> Result<(), Error> {
        let t = Instant::now();
        export.gather(simulation, attributes);
        // The level set's files land before the stage that names them.
        #[cfg(feature = "openvdb")]
        let volume_file = match surfaces.as_mut() {
            Some(surfaces) => surfaces.write_frame(simulation)?,
            None => None,
        };
        #[cfg(not(feature = "openvdb"))]
        let volume_file: Option<String> = None;
        writer
            .write_frame_with_volume(i64::from(simulation.clock().frame), &export.objects(width), volume_file.as_deref())
            .map_err(crate::export::ExportError::from)?;
        if let Some(w) = stats_writer.as_mut() {
            w.write(simulation.frame_stats())?;
        }
        export_times.add(crate::sim::Stage::Export, t.elapsed().as_secs_f64());
        Ok(())
    };
    write_frame(&simulation, &mut writer)?;
    let mut cancelled = progress(Progress { frame: 1, frames, stats: simulation.frame_stats() }).is_break();
    let pending = || options.interrupt.as_ref().and_then(Interrupt::pending);
    let interrupt = options.interrupt.clone();
    let mut stop_at_substep = move |simulation: &mut Simulation| match interrupt.as_ref().and_then(Interrupt::pending) {
        Some(_) => Err(SimError::Interrupted { frame: simulation.clock().frame + 1 }),
        None => Ok(()),
    };
    let mut interrupted = None;
    while !cancelled && !simulation.finished() {
        if let Some(signal) = pending() {
            interrupted = Some(signal);
            break;
        }
        match simulation.advance_frame_with(&mut stop_at_substep) {
            Ok(_) => {}
            Err(SimError::Interrupted { .. }) => {
                interrupted = pending();
                break;
            }
            Err(error) => return Err(error.into()),
        }
        write_frame(&simulation, &mut writer)?;
        cancelled = progress(Progress { frame: simulation.clock().frame, frames, stats: simulation.frame_stats() }).is_break();
    }
    let mut stages = *simulation.run_times();
    stages.accumulate(&export_times);
    Ok(RunSummary {
        particles: simulation.particles().len(),
        boundary_particles: simulation.boundary().len(),
        frames,
        steps: simulation.clock().steps,
        wall_seconds: started.elapsed().as_secs_f64(),
        stages,
        usd_path,
        last_frame: simulation.frame_stats().clone(),
        notes,
        cancelled,
        interrupted,
    })
}
