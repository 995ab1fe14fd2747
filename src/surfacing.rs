//! `viscomelt surface`: the level sets, temperature grids and surface mesh of frames of a finished
//! point cache, as their own stage of a pipeline (a farm surfaces chunks of frames in parallel while
//! or after one task simulates).
//!
//! The files are the in-run export's, byte for byte: each frame's level set is built by the same
//! [`LevelSetBuilder`] from the same arrays (every object's points in id order, as the cache holds
//! them and as the run hands them over), written by the same [`VdbSequenceWriter`], and the mesh clips
//! by the same [`MeshCacheWriter`]. So are the stage links: the mesh stage lists the clips present,
//! and the point cache's `UsdVol.Volume` gains each frame's `.vdb` file and extent.
//!
//! Several processes may surface disjoint frame ranges of one cache at once. Each writes its own
//! frames' files (atomically, as everything here), then, one process at a time under an exclusive
//! lock on `.<stage file>.lock` beside the point cache, rewrites the mesh stage from the clips on disk
//! and adds its frames to the point cache's volume (read back from the stage as it is then). Whoever
//! relinks last lists every frame, whatever the order they finish in. A process killed at any moment
//! leaves complete files and stages; frames it had not linked yet are linked by the next process that
//! surfaces them. The cache must be finished (no run still writing its stage).

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::Vec3;

use crate::Error;
use crate::cache::{CacheFrame, PointCache};
use crate::export::surface::MeshCacheWriter;
use crate::export::vdb::{Colliders, LevelSetBuilder, LevelSetSettings, VdbSequenceWriter, stage_link, volume_fields, volume_padding};
use crate::export::{PointAttributes, StageSettings, UsdCacheWriter, requested_attributes};
use crate::scene::{MeshSpec, OutputSettings, Scene, VdbSpec};

/// Problems of a surfacing job that are not the writers' or the reader's.
#[derive(Debug, thiserror::Error)]
pub enum SurfacingError {
    /// Neither a level set nor a mesh was asked for.
    #[error("{}: nothing to surface: give a scene with [output] vdb or mesh, or --vdb / --mesh", cache.display())]
    NothingToDo { cache: PathBuf },
    /// A frame asked for is not in the cache.
    #[error("{}: frame {frame} is not in the cache ({available})", cache.display())]
    MissingFrame { cache: PathBuf, frame: i64, available: String },
    /// The level sets need a temperature grid but the cache has no temperatures.
    #[error("{}: [output] vdb field `temperature` needs the cache's primvars:temperature, which frame {frame} lacks (add \"temperature\" to [output] attributes)", cache.display())]
    NoTemperature { cache: PathBuf, frame: i64 },
    /// The scene's objects are not the cache's.
    #[error("{}: the cache holds the objects {cache_objects:?}, the scene {scene:?} describes {scene_objects:?}", cache.display())]
    ObjectsDiffer { cache: PathBuf, scene: String, cache_objects: Vec<String>, scene_objects: Vec<String> },
    /// The lock beside the cache could not be taken.
    #[error("cannot lock {}: {source}", path.display())]
    Lock { path: PathBuf, source: std::io::Error },
}

/// What to surface and how.
#[derive(Debug, Clone, Default)]
pub struct SurfaceOptions {
    /// The point cache's top-level stage.
    pub cache: PathBuf,
    /// First and last frame (inclusive); `None`: every frame of the cache.
    pub frames: Option<(i64, i64)>,
    /// Where the `.vdb` files and the mesh stage go; `None`: beside the cache.
    pub out_dir: Option<PathBuf>,
    /// The scene the cache was simulated from: its `[output] vdb` and `mesh`, its particle spacing
    /// and the stage settings come from it. Without one they come from the cache and the flags.
    pub scene: Option<Scene>,
    /// `[output] vdb` instead of the scene's.
    pub vdb: Option<VdbSpec>,
    /// `[output] mesh` instead of the scene's.
    pub mesh: Option<MeshSpec>,
}

/// What a surfacing job wrote.
#[derive(Debug, Clone)]
pub struct SurfaceSummary {
    /// The frames surfaced.
    pub frames: Vec<i64>,
    /// The `.vdb` file of each frame, when level sets were asked for.
    pub vdb_files: Vec<PathBuf>,
    /// The surface mesh stage, when asked for.
    pub mesh_stage: Option<PathBuf>,
    /// Wall time, s.
    pub wall_seconds: f64,
}

/// Surfaces the frames of `options`, calling `progress(frame, done, total)` after each one;
/// `ControlFlow::Break` stops after that frame (what was written stays complete and linked).
pub fn surface_cache(options: &SurfaceOptions, progress: &mut dyn FnMut(i64, usize, usize) -> ControlFlow<()>) -> Result<SurfaceSummary, Error> {
    let started = Instant::now();
    let cache_path = &options.cache;
    let cache = PointCache::open(cache_path)?;
    let available = cache.frames();
    let describe = || match (available.first(), available.last()) {
        (Some(a), Some(b)) => format!("it has {} frames, {a} to {b}", available.len()),
        _ => "it has no frames".to_owned(),
    };
    let (first, last) = options.frames.unwrap_or((available.first().copied().unwrap_or(1), available.last().copied().unwrap_or(0)));
    let frames: Vec<i64> = (first..=last).collect();
    if let Some(&frame) = frames.iter().find(|f| available.binary_search(f).is_err()) {
        return Err(SurfacingError::MissingFrame { cache: cache_path.clone(), frame, available: describe() }.into());
    }

    let (vdb, mesh) = match &options.scene {
        Some(scene) => (options.vdb.clone().or_else(|| scene.output.vdb.clone()), options.mesh.clone().or_else(|| scene.output.mesh.clone())),
        None => (options.vdb.clone(), options.mesh.clone()),
    };
    if vdb.is_none() && mesh.is_none() {
        return Err(SurfacingError::NothingToDo { cache: cache_path.clone() }.into());
    }
    let first_frame = match frames.first() {
        Some(&f) => Some(cache.read_frame(f)?),
        None => None,
    };
    let particle_spacing = match (&options.scene, &first_frame) {
        (Some(scene), _) => scene.scene.particle_spacing,
        // `widths` holds the spacing as an f32; its shortest decimal is the scene's value whenever that
        // had at most 7 significant digits (0.01 rather than 0.009999999776).
        (None, Some(frame)) => frame.particle_spacing().map_or(0.0, |w| w.to_string().parse().unwrap_or(f64::from(w))),
        (None, None) => 0.0,
    };
    let cache_name = cache_path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let output = OutputSettings { usd: cache_name, vdb: vdb.clone(), mesh: mesh.clone(), ..OutputSettings::default() };
    let source = options.scene.as_ref().map_or_else(|| format!("{} (surface settings)", cache_path.display()), |s| s.source.display_name());
    output.validate_surface_outputs(particle_spacing, &source).map_err(Error::from)?;
    let stage_settings = stage_settings(&cache, options.scene.as_ref(), first_frame.as_ref())?;

    let stage_dir = cache_path.parent().map(Path::to_path_buf).unwrap_or_default();
    let out_dir = options.out_dir.clone().unwrap_or_else(|| stage_dir.clone());
    let settings = LevelSetSettings::new(&vdb.clone().unwrap_or_default(), particle_spacing);
    let vdb_writer = match &vdb {
        Some(spec) => Some(VdbSequenceWriter::reopen(&out_dir, &spec.pattern, None).map_err(crate::export::ExportError::from)?),
        None => None,
    };
    let mesh_path = mesh.as_ref().map(|m| out_dir.join(&m.file));
    let lock_path = stage_dir.join(format!(".{}.lock", cache_path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default()));
    let mesh_writer = match &mesh_path {
        Some(path) => Some(StageLock::hold(&lock_path, || MeshCacheWriter::reopen(path, cache.fps(), cache.start_frame(), None).map_err(|e| crate::export::ExportError::from(e).into()))?),
        None => None,
    };
    // The in-run export clips at the scene's colliders; without the scene there are none to clip at.
    let colliders = match &options.scene {
        Some(scene) => Colliders::for_scene(scene).map_err(|error| crate::export::ExportError::from(crate::export::vdb::VdbError::Collider { error }))?,
        None => Colliders::default(),
    };
    let builder = LevelSetBuilder::new(settings.clone()).map_err(crate::export::ExportError::from)?.with_colliders(colliders);

    let mut summary = SurfaceSummary { frames: Vec::new(), vdb_files: Vec::new(), mesh_stage: mesh_path.clone(), wall_seconds: 0.0 };
    let mut pending = first_frame;
    for (done, &frame) in frames.iter().enumerate() {
        let data = match pending.take() {
            Some(data) => data,
            None => cache.read_frame(frame)?,
        };
        let positions: Vec<Vec3> = data.objects.iter().flat_map(|o| o.positions.iter().copied()).collect();
        let temperatures: Option<Vec<f32>> = if settings.temperature {
            let mut all = Vec::with_capacity(positions.len());
            for object in &data.objects {
                match &object.temperature {
                    Some(t) => all.extend_from_slice(t),
                    None if object.positions.is_empty() => {}
                    None => return Err(SurfacingError::NoTemperature { cache: cache_path.clone(), frame }.into()),
                }
            }
            Some(all)
        } else {
            None
        };
        let level_set = builder.build(frame, &positions, temperatures.as_deref()).map_err(crate::export::ExportError::from)?;
        if let Some(vdb) = &vdb_writer {
            summary.vdb_files.push(vdb.write(frame, &level_set).map_err(crate::export::ExportError::from)?);
        }
        if let (Some(writer), Some(spec)) = (&mesh_writer, &mesh) {
            let surface = level_set.to_mesh(spec.adaptivity).map_err(|error| crate::export::vdb::VdbError::OpenVdb { frame, error }).map_err(crate::export::ExportError::from)?;
            writer.write_clip(frame, &surface).map_err(crate::export::ExportError::from)?;
        }
        StageLock::hold(&lock_path, || {
            if let Some(path) = &mesh_path {
                MeshCacheWriter::reopen(path, cache.fps(), cache.start_frame(), None).map_err(crate::export::ExportError::from)?;
            }
            if let (Some(vdb), Some(spec)) = (&vdb_writer, &vdb) {
                let mut stage = UsdCacheWriter::reopen(cache_path, stage_settings.clone(), None).map_err(crate::export::ExportError::from)?;
                stage.declare_volume(&volume_fields(spec), volume_padding(&settings)).map_err(crate::export::ExportError::from)?;
                stage.link_volume_file(frame, &stage_link(vdb, &stage_dir, &out_dir, frame), &positions).map_err(crate::export::ExportError::from)?;
            }
            Ok(())
        })?;
        summary.frames.push(frame);
        if progress(frame, done + 1, frames.len()).is_break() {
            break;
        }
    }
    summary.wall_seconds = started.elapsed().as_secs_f64();
    Ok(summary)
}

/// The point cache's stage settings: the scene's (as the run wrote them), or read from the cache
/// (its prim names and fps, and the attributes `frame` holds).
fn stage_settings(cache: &PointCache, scene: Option<&Scene>, frame: Option<&CacheFrame>) -> Result<StageSettings, Error> {
    let start_frame = cache.start_frame();
    if let Some(scene) = scene {
        let object_names: Vec<String> = scene.objects.iter().map(|o| o.name.clone()).collect();
        let prims = crate::export::usd::unique_identifiers(&object_names);
        if prims != cache.objects() {
            let error = SurfacingError::ObjectsDiffer { cache: cache.path().to_path_buf(), scene: scene.source.display_name(), cache_objects: cache.objects().to_vec(), scene_objects: object_names };
            return Err(error.into());
        }
        return Ok(StageSettings { fps: scene.scene.fps, start_frame, object_names, attributes: requested_attributes(scene) });
    }
    let has = |get: fn(&crate::cache::CachedObject) -> bool| frame.is_some_and(|f| f.objects.iter().any(get));
    let attributes = PointAttributes {
        velocity: has(|o| o.velocities.is_some()),
        temperature: has(|o| o.temperature.is_some()),
        phase: has(|o| o.phase.is_some()),
    };
    Ok(StageSettings { fps: cache.fps(), start_frame, object_names: cache.objects().to_vec(), attributes })
}

/// An exclusive advisory lock (`flock`) on a file, held while a closure runs.
struct StageLock;

impl StageLock {
    fn hold<T>(path: &Path, work: impl FnOnce() -> Result<T, Error>) -> Result<T, Error> {
        let lock_error = |source| Error::from(SurfacingError::Lock { path: path.to_path_buf(), source });
        let file = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(path).map_err(lock_error)?;
        #[cfg(unix)]
        {
            use std::os::fd::AsRawFd;
            // SAFETY: `flock` on a descriptor this function owns; the lock goes with the descriptor
            // when `file` is dropped, also if `work` panics.
            if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX) } != 0 {
                return Err(lock_error(std::io::Error::last_os_error()));
            }
        }
        let result = work();
        drop(file);
        result
    }
}
