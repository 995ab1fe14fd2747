//! Running a whole scene: set up, write frame 1, then advance and write frame after frame.
//! The CLI and the Python package both drive scenes through [`run_scene`].

use std::ops::ControlFlow;
use std::path::PathBuf;
use std::time::Instant;

use crate::Error;
use crate::interrupt::Interrupt;
use crate::resume::CheckpointStore;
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
    /// Continue from the newest checkpoint beside the cache ([`crate::resume`]) instead of frame 1;
    /// without one the run starts at frame 1.
    pub resume: bool,
    /// Leave `[output] vdb` and `mesh` out, to `viscomelt surface` ([`crate::surfacing`]) later.
    pub no_surface: bool,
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
    /// The checkpoint frame a resumed run continued after.
    pub resumed_from: Option<u32>,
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
        let name = &object.name;
        if report.reoriented[i] > 0 {
            notes.push(format!(
                "object {name:?}: {} triangles faced the other way from the rest of their shell \
                 and were flipped",
                report.reoriented[i]
            ));
        }
        let covered = report.covered[i];
        if covered.by_objects > 0 {
            notes.push(format!(
                "object {name:?}: {} particles started inside an earlier object and were left out",
                covered.by_objects
            ));
        }
        if covered.by_colliders > 0 {
            notes.push(format!(
                "object {name:?}: {} particles started inside a collider and were left out",
                covered.by_colliders
            ));
        }
    }
    if let Some(heat) = simulation.settings().heat
        && heat.time_scale != 1.0
    {
        let scale = heat.time_scale;
        notes.push(format!("thermal.time_scale = {scale}: heat flows {scale}× faster than physical"));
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
    let mut notes = setup_notes(&scene, &simulation);
    let checkpoints = CheckpointStore::new(&scene, &mut simulation);
    let restored = if options.resume { checkpoints.restore_newest(&mut simulation)? } else { None };
    match &restored {
        Some(r) => {
            notes.push(format!("resumed after frame {} from {}", r.frame, r.path.display()));
            notes.extend(r.skipped.iter().map(|s| format!("skipped {s}")));
        }
        None if options.resume => notes.push(format!("no checkpoint in {}: started at frame 1", checkpoints.dir().display())),
        None => checkpoints.clear()?,
    }
    let usd_path = scene.output.dir.join(&scene.output.usd);
    let frames = scene.scene.frames;
    // A run resumed at its last frame has nothing left to write: its outputs stay as they are (a farm
    // may run a finished task again; the level sets linked into its stage since must stay).
    let (export_times, cancelled, interrupted) = match &restored {
        Some(_) if simulation.finished() => (StageTimes::default(), false, None),
        _ => write_outputs(&scene, options, &mut simulation, restored.as_ref(), &checkpoints, progress)?,
    };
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
        resumed_from: restored.map(|r| r.frame),
        interrupted,
    })
}

/// Opens the outputs (fresh, or kept up to the restored checkpoint), writes frame 1 unless resumed,
/// then advances and writes frame after frame, with checkpoints; returns the export wall times,
/// whether `progress` cancelled the run and the interrupt that stopped it, if one did.
fn write_outputs(
    scene: &Scene,
    options: &RunOptions,
    simulation: &mut Simulation,
    restored: Option<&crate::resume::Restored>,
    checkpoints: &CheckpointStore,
    progress: &mut dyn FnMut(Progress<'_>) -> ControlFlow<()>,
) -> Result<(StageTimes, bool, Option<i32>), Error> {
    let kept_frames = restored.map(|r| i64::from(r.frame));
    let attributes = requested_attributes(scene);
    let usd_path = scene.output.dir.join(&scene.output.usd);
    let stage_settings =
        StageSettings { fps: scene.scene.fps, start_frame: 1, object_names: scene.objects.iter().map(|o| o.name.clone()).collect(), attributes };
    let mut writer = match kept_frames {
        Some(last) => UsdCacheWriter::reopen(&usd_path, stage_settings, Some(last)),
        None => UsdCacheWriter::create(&usd_path, stage_settings),
    }
    .map_err(crate::export::ExportError::from)?;
    if options.no_surface && kept_frames.is_some() {
        // Level sets surfaced before the run was cut off stay linked.
        writer.keep_volume().map_err(crate::export::ExportError::from)?;
    }
    #[cfg(feature = "openvdb")]
    let mut surfaces = if options.no_surface { None } else { crate::export::vdb::SurfaceExport::create(scene, &mut writer, kept_frames)? };
    #[cfg(feature = "openvdb")]
    let level_set_temperature = surfaces.as_ref().is_some_and(|s| s.wants_temperature());
    #[cfg(not(feature = "openvdb"))]
    let level_set_temperature = false;
    let gathered = crate::export::PointAttributes { temperature: attributes.temperature || level_set_temperature, ..attributes };
    let mut stats_writer = match &scene.output.stats {
        Some(name) => Some(StatsWriter::open(&scene.output.dir.join(name), restored.map(|r| r.frame))?),
        None => None,
    };
    let mut export = FrameExport::default();
    let width = scene.scene.particle_spacing as f32;
    let frames = scene.scene.frames;
    let mut export_times = StageTimes::default();
    let mut write_frame = |simulation: &Simulation, writer: &mut UsdCacheWriter| -> Result<(), Error> {
        let t = Instant::now();
        export.gather(simulation, gathered);
        // The level set's files land before the stage that names them.
        #[cfg(feature = "openvdb")]
        let volume_file = match surfaces.as_mut() {
            Some(surfaces) => surfaces.write_frame(i64::from(simulation.clock().frame), export.positions(), export.temperatures())?,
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
    let checkpoint_every = scene.output.checkpoint_every;
    let mut cancelled = false;
    if restored.is_none() {
        write_frame(simulation, &mut writer)?;
        cancelled = progress(Progress { frame: 1, frames, stats: simulation.frame_stats() }).is_break();
    }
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
        write_frame(simulation, &mut writer)?;
        // After every output of the frame has landed: a checkpoint vouches for the frames before it.
        if let Some(every) = checkpoint_every
            && (simulation.clock().frame % every == 0 || simulation.finished())
        {
            checkpoints.write(simulation)?;
        }
        cancelled = progress(Progress { frame: simulation.clock().frame, frames, stats: simulation.frame_stats() }).is_break();
    }
    Ok((export_times, cancelled, interrupted))
}
