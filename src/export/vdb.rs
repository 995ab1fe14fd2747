//! OpenVDB level sets of the particles, one `.vdb` file per frame (DESIGN §5 VDB).
//!
//! # What a frame's file holds
//!
//! - `surface`: a `FloatGrid` of class level set, transform a uniform scale by `voxel_size` (index
//!   (i, j, k) sits at (i, j, k) × voxel_size metres), narrow band of [`HALF_WIDTH_VOXELS`] voxels
//!   on each side of the zero crossing, built as follows:
//!   1. [`raster::sphere_union_band`] computes, straight into the grid's leaf buffers, the signed
//!      distance to the union of spheres of `particle_radius` (default the particle spacing, so the
//!      spheres of neighbouring lattice particles overlap and the union has no holes) around every
//!      particle of every object, on the band only. Where the
//!      melt meets a collider the distance is clipped to the collider's ([`clip`]), so that the
//!      surface there ends up on the collider's surface rather than inside it.
//!   2. `LevelSetFilter` smooths it: `smoothing` passes of `filter` (default one Gaussian pass of
//!      width 1), each of which leaves a signed distance on the band.
//!   3. The surface is moved inward by [`calibrated_erosion`] (a shift of the signed distance, whose
//!      band a `LevelSetTracker` pass then restores; see [`LevelSet::filter`]): the union of spheres
//!      sits about
//!      `particle_radius` outside the outermost particle centres, but the sampled solid ended half a
//!      spacing out (each lattice particle stands for a cube of spacing³). The erosion is measured
//!      once per run on a small lattice block built with the same settings, so a flat face lands
//!      where the solid's face was and the enclosed volume matches N × spacing³ whatever the
//!      filter.
//! - `temperature` (optional, °C, class fog volume): same transform and the same active voxels as
//!   `surface`; each voxel holds a Shepard (normalised-weight) average of the particle temperatures
//!   within the SPH support radius 2 × spacing, weight w(d) = (1 − d²/R²)³, so a constant
//!   temperature field comes back exactly and values stay between the particles' extremes. A voxel
//!   with no particle within R takes the nearest particle's temperature (searched over the next
//!   cells); with no particle at all nearby it gets the background, the particles' mean.
//!
//! Files are blosc-compressed (Debian's OpenVDB 10.0.1 is built with blosc) with full-precision
//! floats, and land atomically: written to `.<name>.tmp` in the same directory, fsynced, renamed.

use std::fs::{self, File};
use std::path::{Path, PathBuf};

use glam::{Vec3, Vec4};
use rayon::prelude::*;
use viscomelt_openvdb::{FilterOperation, LeafBuffer, LevelSet, OpenVdbError};

pub mod clip;
pub mod raster;

pub use clip::Colliders;
use raster::{BandLeaf, SphereBand};

use crate::scene::{Scene, SmoothingFilter, VdbSpec};

/// Narrow band half width, voxels (OpenVDB's `LEVEL_SET_HALF_WIDTH`).
pub const HALF_WIDTH_VOXELS: f64 = 3.0;

/// Problems building or writing a level set.
#[derive(Debug, thiserror::Error)]
pub enum VdbError {
    /// OpenVDB failed for a frame.
    #[error("[output] vdb: frame {frame}: {error}")]
    OpenVdb { frame: i64, error: OpenVdbError },
    /// The file or its directory could not be written.
    #[error("[output] field `vdb`: cannot write {}: {error}", path.display())]
    Io { path: PathBuf, error: std::io::Error },
    /// A mesh collider, needed to clip the level set, could not be read.
    #[error("[[collider]] field `mesh`: {error}")]
    Collider { error: crate::mesh::MeshError },
}

/// The level-set parameters in force for a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct LevelSetSettings {
    /// Particle spacing of the scene, m.
    pub particle_spacing: f64,
    /// Voxel edge, m.
    pub voxel_size: f64,
    /// Rasterised sphere radius, m.
    pub particle_radius: f64,
    /// Smoothing passes.
    pub smoothing: u32,
    /// Smoothing filter.
    pub filter: SmoothingFilter,
    /// Filter kernel width, voxels.
    pub filter_width: u32,
    /// Whether to add the temperature grid.
    pub temperature: bool,
}

impl LevelSetSettings {
    /// The settings of `spec` (defaults filled in) for a scene with `particle_spacing`.
    pub fn new(spec: &VdbSpec, particle_spacing: f64) -> Self {
        Self {
            particle_spacing,
            voxel_size: spec.voxel_size.unwrap_or(0.5 * particle_spacing),
            particle_radius: spec.particle_radius.unwrap_or(particle_spacing),
            smoothing: spec.smoothing,
            filter: spec.filter,
            filter_width: spec.filter_width,
            temperature: spec.temperature,
        }
    }

    /// The settings a scene asks for: from `[output] vdb`, or the defaults when only
    /// `[output] mesh` is set; `None` when neither is.
    pub fn for_scene(scene: &Scene) -> Option<Self> {
        let output = &scene.output;
        if output.vdb.is_none() && output.mesh.is_none() {
            return None;
        }
        Some(Self::new(&output.vdb.clone().unwrap_or_default(), scene.scene.particle_spacing))
    }
}

/// Particles per side of the calibration block of [`calibrated_erosion`].
const CALIBRATION_PARTICLES: usize = 10;

/// How far to move the filtered union-of-spheres surface inward, m, so that a flat face of a lattice
/// block lands half a spacing outside the outer particle centres (where the sampled solid's face
/// was). The union sits about `particle_radius` out, and how far smoothing pulls it back depends on
/// the filter, so the distance is measured: a block of 10³ lattice particles is rasterised and
/// filtered with `settings`, and the signed distance is sampled on a 16 × 16 grid over the middle
/// 2 × 2 cells of each of its six faces at the face's true position (two Newton steps on the height
/// along the normal, |∇φ| = 1). Runs once per run.
pub fn calibrated_erosion(settings: &LevelSetSettings) -> Result<f64, OpenVdbError> {
    let s = settings.particle_spacing;
    let m = CALIBRATION_PARTICLES;
    let mut block = Vec::with_capacity(m * m * m);
    for i in 0..m {
        for j in 0..m {
            for k in 0..m {
                block.push(Vec3::new(((i as f64 + 0.5) * s) as f32, ((j as f64 + 0.5) * s) as f32, ((k as f64 + 0.5) * s) as f32));
            }
        }
    }
    let mut level_set = union_level_set(&block, settings, 0.0, &Colliders::default())?;
    level_set.filter(filter_operation(settings.filter), settings.filter_width, settings.smoothing, 0.0)?;
    let side = m as f64 * s;
    const SAMPLES: usize = 16;
    // Points on the six true faces (axis, side) with the outward normal.
    let mut points = Vec::new();
    let mut normals = Vec::new();
    for axis in 0..3 {
        for (face, normal) in [(0.0, -1.0), (side, 1.0)] {
            for a in 0..SAMPLES {
                for b in 0..SAMPLES {
                    let u = 0.5 * side + ((a as f64 + 0.5) / SAMPLES as f64 - 0.5) * 2.0 * s;
                    let v = 0.5 * side + ((b as f64 + 0.5) / SAMPLES as f64 - 0.5) * 2.0 * s;
                    let mut p = [0.0; 3];
                    p[axis] = face;
                    p[(axis + 1) % 3] = u;
                    p[(axis + 2) % 3] = v;
                    points.push(p);
                    let mut n = [0.0; 3];
                    n[axis] = normal;
                    normals.push(n);
                }
            }
        }
    }
    // Outward displacement of the surface from each true face point.
    let mut displacement = vec![0.0f64; points.len()];
    for _ in 0..2 {
        let probes: Vec<[f64; 3]> = points
            .iter()
            .zip(&normals)
            .zip(&displacement)
            .map(|((p, n), &d)| [p[0] + d * n[0], p[1] + d * n[1], p[2] + d * n[2]])
            .collect();
        let phi = level_set.sample(&probes)?;
        for (d, &phi) in displacement.iter_mut().zip(&phi) {
            *d -= f64::from(phi);
        }
    }
    Ok(displacement.iter().sum::<f64>() / displacement.len() as f64)
}

/// The band of the union of spheres of `settings.particle_radius` around `positions` ([`raster`]),
/// as an OpenVDB level set. Where a collider is within reach, the level set is at least −ψ −
/// `erosion` (ψ the collider's signed distance), so that after the erosion it is at least −ψ: the
/// melt's surface against a collider is the collider's.
fn union_level_set(positions: &[Vec3], settings: &LevelSetSettings, erosion: f64, colliders: &Colliders) -> Result<LevelSet, OpenVdbError> {
    let band = SphereBand {
        voxel_size: settings.voxel_size,
        particle_radius: settings.particle_radius,
        half_width_voxels: HALF_WIDTH_VOXELS,
        offset: 0.0,
    };
    let erosion = erosion as f32;
    let leaves: Vec<BandLeaf> = if colliders.is_empty() {
        raster::sphere_union_band(positions, &band, &|_, _| None)
    } else {
        raster::sphere_union_band(positions, &band, &|x, reach| colliders.lower_bound(x, reach + erosion).map(|b| b - erosion))
    };
    let buffers: Vec<LeafBuffer<'_>> = leaves.iter().map(|l| LeafBuffer { origin: l.origin, values: &l.values, active: l.active }).collect();
    LevelSet::from_leaves(&buffers, settings.voxel_size, HALF_WIDTH_VOXELS)
}

fn filter_operation(filter: SmoothingFilter) -> FilterOperation {
    match filter {
        SmoothingFilter::Mean => FilterOperation::Mean,
        SmoothingFilter::Gaussian => FilterOperation::Gaussian,
        SmoothingFilter::Median => FilterOperation::Median,
        SmoothingFilter::MeanCurvature => FilterOperation::MeanCurvature,
        SmoothingFilter::Laplacian => FilterOperation::Laplacian,
    }
}

/// Builds level sets with fixed settings and the erosion measured for them, clipped at colliders.
#[derive(Debug)]
pub struct LevelSetBuilder {
    settings: LevelSetSettings,
    erosion: f64,
    colliders: Colliders,
}

impl LevelSetBuilder {
    /// Measures the erosion for `settings` ([`calibrated_erosion`]); clips at no collider.
    pub fn new(settings: LevelSetSettings) -> Result<Self, VdbError> {
        let erosion = calibrated_erosion(&settings).map_err(|error| VdbError::OpenVdb { frame: 0, error })?;
        Ok(Self { settings, erosion, colliders: Colliders::default() })
    }

    /// The same builder, clipping every level set at `colliders` ([`clip`]).
    pub fn with_colliders(self, colliders: Colliders) -> Self {
        Self { colliders, ..self }
    }

    /// The settings in force.
    pub fn settings(&self) -> &LevelSetSettings {
        &self.settings
    }

    /// How far the filtered surface is moved inward, m.
    pub fn erosion(&self) -> f64 {
        self.erosion
    }

    /// Builds frame `frame`'s level set of `positions` (m); with `temperatures` (°C, one per
    /// position) and `settings.temperature`, adds the temperature grid.
    pub fn build(&self, frame: i64, positions: &[Vec3], temperatures: Option<&[f32]>) -> Result<LevelSet, VdbError> {
        let mut level_set = self.rasterise(frame, positions)?;
        self.smooth(frame, &mut level_set)?;
        if let Some(temperatures) = temperatures {
            self.add_temperature(frame, &mut level_set, positions, temperatures)?;
        }
        Ok(level_set)
    }

    /// Step 1 of [`LevelSetBuilder::build`]: the signed distance to the union of spheres, clipped
    /// at the colliders ([`raster`]).
    pub fn rasterise(&self, frame: i64, positions: &[Vec3]) -> Result<LevelSet, VdbError> {
        union_level_set(positions, &self.settings, self.erosion, &self.colliders).map_err(|error| VdbError::OpenVdb { frame, error })
    }

    /// Steps 2 and 3: the `smoothing` passes of the filter, then the erosion, then the clip at the
    /// colliders once more ([`Colliders::clip`]).
    pub fn smooth(&self, frame: i64, level_set: &mut LevelSet) -> Result<(), VdbError> {
        let settings = &self.settings;
        let wrap = |error| VdbError::OpenVdb { frame, error };
        level_set.filter(filter_operation(settings.filter), settings.filter_width, settings.smoothing, self.erosion).map_err(wrap)?;
        self.colliders.clip(level_set, (HALF_WIDTH_VOXELS * settings.voxel_size) as f32).map_err(wrap)
    }

    /// Step 4, where `settings.temperature` asks for it: the temperature grid on the band's voxels.
    pub fn add_temperature(&self, frame: i64, level_set: &mut LevelSet, positions: &[Vec3], temperatures: &[f32]) -> Result<(), VdbError> {
        let settings = &self.settings;
        if !settings.temperature {
            return Ok(());
        }
        let wrap = |error| VdbError::OpenVdb { frame, error };
        let voxels = level_set.active_voxels().map_err(wrap)?;
        let support_radius = 2.0 * settings.particle_spacing as f32;
        let (values, background) = rasterise_temperature(positions, temperatures, &voxels, settings.voxel_size as f32, support_radius);
        level_set.set_temperature(&values, background).map_err(wrap)
    }
}

/// Shepard average of `temperatures` at each voxel centre (see the module docs); returns the
/// values in `voxels` order and the background (the particles' mean).
///
/// The voxels are taken cell by cell (cells one support radius wide): the particles within the
/// support radius of a cell's box are gathered once, in cell order, as columns, and every voxel of
/// the cell sums over them ([`NearParticles::shepard`]).
pub fn rasterise_temperature(
    positions: &[Vec3],
    temperatures: &[f32],
    voxels: &[[i32; 3]],
    voxel_size: f32,
    support_radius: f32,
) -> (Vec<f32>, f32) {
    let background = if temperatures.is_empty() {
        0.0
    } else {
        (temperatures.iter().map(|&t| f64::from(t)).sum::<f64>() / temperatures.len() as f64) as f32
    };
    let grid = CellGrid::new(positions, support_radius);
    let centre = |ijk: &[i32; 3]| Vec3::new(ijk[0] as f32, ijk[1] as f32, ijk[2] as f32) * voxel_size;
    let mut by_cell: Vec<(i64, u32)> =
        voxels.iter().enumerate().map(|(v, ijk)| (CellGrid::key(grid.coord(centre(ijk))), v as u32)).collect();
    by_cell.par_sort_unstable();
    let runs: Vec<&[(i64, u32)]> = by_cell.chunk_by(|a, b| a.0 == b.0).collect();
    let per_cell: Vec<Vec<f32>> = runs
        .par_iter()
        .map(|run| {
            let c = grid.coord(centre(&voxels[run[0].1 as usize]));
            let near = NearParticles::of_cell(&grid, c, positions, temperatures);
            run.iter()
                .map(|&(_, v)| {
                    let x = centre(&voxels[v as usize]);
                    near.shepard(x, support_radius).unwrap_or_else(|| {
                        let mut nearest = (f32::INFINITY, background);
                        grid.for_each_near(x, 2, |i| {
                            let d2 = positions[i].distance_squared(x);
                            if d2 < nearest.0 {
                                nearest = (d2, temperatures[i]);
                            }
                        });
                        nearest.1
                    })
                })
                .collect()
        })
        .collect();
    let mut values = vec![background; voxels.len()];
    for (run, cell_values) in runs.iter().zip(&per_cell) {
        for (&(_, v), &value) in run.iter().zip(cell_values) {
            values[v as usize] = value;
        }
    }
    (values, background)
}

/// The particles within the support radius of one cell's box, as columns of four (SSE lanes; the
/// padding of the last lies far away and weighs nothing).
struct NearParticles {
    x: Vec<Vec4>,
    y: Vec<Vec4>,
    z: Vec<Vec4>,
    temperature: Vec<Vec4>,
}

impl NearParticles {
    fn of_cell(grid: &CellGrid, c: [i32; 3], positions: &[Vec3], temperatures: &[f32]) -> Self {
        let lower = Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32) * grid.cell;
        let upper = lower + Vec3::splat(grid.cell);
        let reach2 = grid.cell * grid.cell;
        let mut near: Vec<(Vec3, f32)> = Vec::new();
        // Cells are one support radius wide: every particle within it of the box lies in the next cells.
        grid.for_each_near((lower + upper) * 0.5, 1, |i| {
            let p = positions[i];
            if (p.clamp(lower, upper) - p).length_squared() < reach2 {
                near.push((p, temperatures[i]));
            }
        });
        let far = (Vec3::splat(f32::MAX), 0.0);
        near.resize(near.len().div_ceil(4) * 4, far);
        let column = |f: fn(&(Vec3, f32)) -> f32| {
            near.chunks_exact(4).map(|q| Vec4::new(f(&q[0]), f(&q[1]), f(&q[2]), f(&q[3]))).collect()
        };
        Self { x: column(|q| q.0.x), y: column(|q| q.0.y), z: column(|q| q.0.z), temperature: column(|q| q.1) }
    }

    /// The Shepard average at `x`, weight (1 − d²/R²)³ within R = `support_radius`; `None` with no
    /// particle within R. Summed in four fixed lanes, so the same whatever the thread count.
    fn shepard(&self, x: Vec3, support_radius: f32) -> Option<f32> {
        let inverse_r2 = Vec4::splat(1.0 / (support_radius * support_radius));
        let (mut weighted, mut weight) = (Vec4::ZERO, Vec4::ZERO);
        let columns = self.x.iter().zip(&self.y).zip(&self.z).zip(&self.temperature);
        for (((&px, &py), &pz), &t) in columns {
            let (dx, dy, dz) = (px - x.x, py - x.y, pz - x.z);
            let u = (Vec4::ONE - (dx * dx + dy * dy + dz * dz) * inverse_r2).max(Vec4::ZERO);
            let w = u * u * u;
            weighted += w * t;
            weight += w;
        }
        let weight = weight.element_sum();
        (weight > 0.0).then(|| weighted.element_sum() / weight)
    }
}

/// Particles binned in cubic cells (a sorted cell list), for the temperature lookup.
struct CellGrid {
    cell: f32,
    keys: Vec<(i64, u32)>,
}

impl CellGrid {
    fn key(c: [i32; 3]) -> i64 {
        // 21 bits per axis: ±1M cells, far beyond any scene at a sane spacing.
        let m = |v: i32| i64::from(v) & 0x1f_ffff;
        (m(c[0]) << 42) | (m(c[1]) << 21) | m(c[2])
    }

    fn coord(&self, p: Vec3) -> [i32; 3] {
        let c = (p / self.cell).floor();
        [c.x as i32, c.y as i32, c.z as i32]
    }

    fn new(positions: &[Vec3], cell: f32) -> Self {
        let mut grid = Self { cell, keys: Vec::with_capacity(positions.len()) };
        let keys: Vec<(i64, u32)> = positions.iter().enumerate().map(|(i, &p)| (Self::key(grid.coord(p)), i as u32)).collect();
        grid.keys = keys;
        grid.keys.par_sort_unstable();
        grid
    }

    /// Calls `f` with every particle in the cells within `reach` cells of `x`'s cell.
    fn for_each_near(&self, x: Vec3, reach: i32, mut f: impl FnMut(usize)) {
        let c = self.coord(x);
        for dx in -reach..=reach {
            for dy in -reach..=reach {
                for dz in -reach..=reach {
                    let key = Self::key([c[0] + dx, c[1] + dy, c[2] + dz]);
                    let start = self.keys.partition_point(|&(k, _)| k < key);
                    for &(k, i) in &self.keys[start..] {
                        if k != key {
                            break;
                        }
                        f(i as usize);
                    }
                }
            }
        }
    }
}

/// `pattern` with its run of `#` replaced by `frame`, zero-padded to the run's length
/// (`surface.####.vdb`, 7 → `surface.0007.vdb`).
pub fn frame_file_name(pattern: &str, frame: i64) -> String {
    let start = pattern.find('#').unwrap_or(pattern.len());
    let len = pattern[start..].chars().take_while(|&c| c == '#').count();
    format!("{}{frame:0len$}{}", &pattern[..start], &pattern[start + len..])
}

/// Writes the per-frame `.vdb` files of a run into one directory.
#[derive(Debug)]
pub struct VdbSequenceWriter {
    dir: PathBuf,
    pattern: String,
}

impl VdbSequenceWriter {
    /// Files go to `dir/pattern`; creates the directories and removes what an earlier run left for
    /// this pattern (its frames, which a shorter run would otherwise leave beside its own, and the
    /// temporary files of a killed run).
    pub fn create(dir: &Path, pattern: &str) -> Result<Self, VdbError> {
        Self::open(dir, pattern, Some(None))
    }

    /// Files go to `dir/pattern`, beside the frames already there: with `keep_through = Some(last)`
    /// (a resumed run) the frames after `last` and temporary files are removed, with `None` nothing
    /// is (other processes may be writing frames of the sequence).
    pub fn reopen(dir: &Path, pattern: &str, keep_through: Option<i64>) -> Result<Self, VdbError> {
        Self::open(dir, pattern, keep_through.map(Some))
    }

    /// The frames of the sequence on disk, increasing.
    pub fn frames_on_disk(&self) -> Result<Vec<i64>, VdbError> {
        let (parent, prefix, suffix) = self.file_pattern();
        let io_error = |error| VdbError::Io { path: parent.clone(), error };
        let mut frames = Vec::new();
        for entry in fs::read_dir(&parent).map_err(io_error)? {
            let name = entry.map_err(io_error)?.file_name().to_string_lossy().into_owned();
            if let Some(frame) = name.strip_prefix(&prefix).and_then(|r| r.strip_suffix(&suffix)).filter(|f| super::usd::is_frame_number(f)).and_then(|f| f.parse().ok()) {
                frames.push(frame);
            }
        }
        frames.sort_unstable();
        Ok(frames)
    }

    /// The files' directory and the file name before and after the frame number.
    fn file_pattern(&self) -> (PathBuf, String, String) {
        let sample = self.path(0);
        let parent = sample.parent().unwrap_or(&self.dir).to_path_buf();
        let file_pattern = Path::new(&self.pattern).file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let start = file_pattern.find('#').unwrap_or(file_pattern.len());
        let run = file_pattern[start..].chars().take_while(|&c| c == '#').count();
        (parent, file_pattern[..start].to_owned(), file_pattern[start + run..].to_owned())
    }

    /// `remove`: `None` keeps every file, `Some(None)` removes every frame, `Some(Some(last))` the
    /// frames after `last` (temporary files go whenever something is removed).
    fn open(dir: &Path, pattern: &str, remove: Option<Option<i64>>) -> Result<Self, VdbError> {
        let writer = Self { dir: dir.to_path_buf(), pattern: pattern.to_owned() };
        let (parent, _, _) = writer.file_pattern();
        let io_error = |path: &Path| {
            let path = path.to_path_buf();
            move |error| VdbError::Io { path, error }
        };
        fs::create_dir_all(&parent).map_err(io_error(&parent))?;
        let Some(keep_through) = remove else { return Ok(writer) };
        let (_, prefix, suffix) = writer.file_pattern();
        let frame_of = |name: &str| name.strip_prefix(prefix.as_str()).and_then(|rest| rest.strip_suffix(suffix.as_str())).filter(|f| super::usd::is_frame_number(f)).map(str::to_owned);
        let is_frame = |name: &str| frame_of(name).is_some();
        let is_stale_frame = |name: &str| frame_of(name).is_some_and(|f| keep_through.is_none_or(|last| f.parse::<i64>().is_ok_and(|f| f > last)));
        for entry in fs::read_dir(&parent).map_err(io_error(&parent))? {
            let entry = entry.map_err(io_error(&parent))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let stale = is_stale_frame(&name) || name.strip_prefix('.').and_then(|n| n.strip_suffix(".tmp")).is_some_and(is_frame);
            if stale && entry.file_type().is_ok_and(|t| t.is_file()) {
                fs::remove_file(entry.path()).map_err(io_error(&entry.path()))?;
            }
        }
        Ok(writer)
    }

    /// The file of `frame`, relative to the output directory.
    pub fn relative_path(&self, frame: i64) -> String {
        frame_file_name(&self.pattern, frame)
    }

    /// The file of `frame`.
    pub fn path(&self, frame: i64) -> PathBuf {
        self.dir.join(self.relative_path(frame))
    }

    /// Writes `level_set` as frame `frame`, atomically; returns the final path.
    pub fn write(&self, frame: i64, level_set: &LevelSet) -> Result<PathBuf, VdbError> {
        let path = self.path(frame);
        let tmp = temp_path(&path);
        let io_error = |error| VdbError::Io { path: path.clone(), error };
        if let Err(error) = level_set.write(&tmp) {
            let _ = fs::remove_file(&tmp);
            return Err(VdbError::OpenVdb { frame, error });
        }
        let landed = stamp_content_uuid(&tmp).and_then(|()| File::open(&tmp)).and_then(|f| f.sync_all()).and_then(|()| fs::rename(&tmp, &path));
        if let Err(error) = landed {
            let _ = fs::remove_file(&tmp);
            return Err(io_error(error));
        }
        if let Some(parent) = path.parent()
            && let Ok(dir) = File::open(parent)
        {
            // Makes the rename durable; a file system that cannot sync directories loses nothing else.
            let _ = dir.sync_all();
        }
        Ok(path)
    }
}

/// Byte range of the file UUID in an OpenVDB file header: after the magic number (8 bytes), the file
/// format version (4), the library version (2 × 4) and the grid-offsets flag (1), 36 ASCII characters.
const UUID_BYTES: std::ops::Range<usize> = 21..57;

/// Replaces the random UUID OpenVDB writes into every file header with one derived from the file's
/// content, so that the same level set always gives the same bytes (a frame surfaced again, or by
/// another process, is byte-identical to the run's). OpenVDB uses the UUID to tell files apart, and
/// files of equal content may share it. The UUID is version 8 (RFC 9562, custom): four CRC-32s of the
/// content with different seeds, 122 bits of it kept.
fn stamp_content_uuid(path: &Path) -> std::io::Result<()> {
    use std::io::{Read, Seek, SeekFrom, Write};
    let mut file = fs::OpenOptions::new().read(true).write(true).open(path)?;
    let mut bytes = Vec::new();
    file.read_to_end(&mut bytes)?;
    let uuid = bytes.get(UUID_BYTES).filter(|u| u.len() == 36 && u[8] == b'-' && u[13] == b'-' && u[18] == b'-' && u[23] == b'-');
    if uuid.is_none() {
        return Err(std::io::Error::other("OpenVDB wrote a header without a UUID where one was expected"));
    }
    let content: Vec<u8> = bytes[..UUID_BYTES.start].iter().chain(&bytes[UUID_BYTES.end..]).copied().collect();
    let mut words = [0u32; 4];
    for (seed, word) in words.iter_mut().enumerate() {
        let mut hasher = crc32fast::Hasher::new_with_initial(0x9e37_79b9u32.wrapping_mul(seed as u32 + 1));
        hasher.update(&content);
        *word = hasher.finalize();
    }
    let mut raw = [0u8; 16];
    for (chunk, word) in raw.chunks_exact_mut(4).zip(words) {
        chunk.copy_from_slice(&word.to_be_bytes());
    }
    raw[6] = (raw[6] & 0x0f) | 0x80;
    raw[8] = (raw[8] & 0x3f) | 0x80;
    let hex: String = raw.iter().map(|b| format!("{b:02x}")).collect();
    let text = format!("{}-{}-{}-{}-{}", &hex[0..8], &hex[8..12], &hex[12..16], &hex[16..20], &hex[20..32]);
    file.seek(SeekFrom::Start(UUID_BYTES.start as u64))?;
    file.write_all(text.as_bytes())
}

/// `.<file name>.tmp` beside `target`.
fn temp_path(target: &Path) -> PathBuf {
    let name = target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    target.with_file_name(format!(".{name}.tmp"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_sequence_removes_the_frames_and_temporary_files_of_an_earlier_run() {
        let dir = std::env::temp_dir().join(format!("viscomelt-vdb-stale-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(dir.join("vdb")).unwrap();
        let names = ["surface.0001.vdb", "surface.0012.vdb", ".surface.0013.vdb.tmp", "surface.vdb", "surface.00x1.vdb", "other.0001.vdb"];
        for name in names {
            fs::write(dir.join("vdb").join(name), b"x").unwrap();
        }
        VdbSequenceWriter::create(&dir, "vdb/surface.####.vdb").unwrap();
        let mut left: Vec<String> = fs::read_dir(dir.join("vdb")).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        left.sort();
        assert_eq!(left, ["other.0001.vdb", "surface.00x1.vdb", "surface.vdb"]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn frame_names_are_zero_padded_to_the_run() {
        assert_eq!(frame_file_name("surface.####.vdb", 7), "surface.0007.vdb");
        assert_eq!(frame_file_name("vdb/s_##.vdb", 123), "vdb/s_123.vdb");
        assert_eq!(frame_file_name("a.#.vdb", 4), "a.4.vdb");
    }

    #[test]
    fn calibration_puts_a_flat_face_half_a_spacing_out() {
        // Spheres of one spacing stand out by about 0.91 spacing on average (the mean of
        // sqrt(s² − x² − y²) over a lattice cell); after one Gaussian pass the face must move in by
        // roughly that minus half a spacing, ±0.15 spacing for what the filter itself moves.
        let settings = LevelSetSettings::new(&VdbSpec::default(), 0.01);
        let erosion = calibrated_erosion(&settings).unwrap();
        assert!((erosion - 0.0041).abs() < 0.0015, "{erosion}");
    }

    #[test]
    fn temperature_of_a_linear_field_is_interpolated_within_the_spacing_gradient() {
        // Particles on a lattice with T = 100 x (°C per m): the Shepard mean of a linear field over a
        // symmetric neighbourhood is exact at interior voxel centres, and off by at most
        // gradient × spacing where the neighbourhood is cut off by the block's faces.
        let spacing = 0.01f32;
        let mut positions = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                for k in 0..10 {
                    positions.push(Vec3::new(i as f32, j as f32, k as f32) * spacing);
                }
            }
        }
        let temps: Vec<f32> = positions.iter().map(|p| 100.0 * p.x).collect();
        let voxels = [[9, 9, 9], [0, 0, 0], [19, 10, 4]];
        let (values, background) = rasterise_temperature(&positions, &temps, &voxels, 0.005, 2.0 * spacing);
        assert!((background - 4.5).abs() < 1e-4, "{background}");
        assert!((values[0] - 4.5).abs() < 1e-4, "{}", values[0]);
        assert!((values[1] - 0.0).abs() <= 100.0 * spacing, "{}", values[1]);
        assert!((values[2] - 9.5).abs() <= 100.0 * spacing, "{}", values[2]);
    }

    #[test]
    fn temperature_is_the_shepard_mean_over_every_particle_within_the_support() {
        // A jittered lattice (a fixed hash for the jitter) and voxels from 1.5 support radii beyond it
        // to deep inside: every voxel's value against the definition summed over all particles in
        // f64, or, with none within R, the nearest particle's temperature.
        let spacing = 0.01f32;
        let jitter = |n: u32| ((n.wrapping_mul(2_654_435_761) >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * 0.6 * spacing;
        let mut positions = Vec::new();
        for i in 0..12u32 {
            for j in 0..9u32 {
                for k in 0..7u32 {
                    let n = 3 * ((i * 9 + j) * 7 + k);
                    let lattice = Vec3::new(i as f32, j as f32, k as f32) * spacing;
                    positions.push(lattice + Vec3::new(jitter(n), jitter(n + 1), jitter(n + 2)));
                }
            }
        }
        let temps: Vec<f32> = positions.iter().map(|p| 20.0 + 3000.0 * p.x * p.y + 500.0 * p.z).collect();
        let (voxel, radius) = (0.004f32, 2.0 * spacing);
        let voxels: Vec<[i32; 3]> = (-8..36).flat_map(|i| (-8..30).flat_map(move |j| (-8..24).map(move |k| [i, j, k]))).collect();
        let (values, _) = rasterise_temperature(&positions, &temps, &voxels, voxel, radius);
        let mut fallbacks = 0;
        for (ijk, &value) in voxels.iter().zip(&values) {
            let x = Vec3::new(ijk[0] as f32, ijk[1] as f32, ijk[2] as f32) * voxel;
            let (mut weighted, mut weight) = (0.0f64, 0.0f64);
            for (p, &t) in positions.iter().zip(&temps) {
                let d2 = f64::from(p.distance_squared(x)) / f64::from(radius * radius);
                if d2 < 1.0 {
                    weighted += (1.0 - d2).powi(3) * f64::from(t);
                    weight += (1.0 - d2).powi(3);
                }
            }
            let expected = if weight > 1e-9 {
                weighted / weight
            } else {
                fallbacks += 1;
                let nearest = positions.iter().zip(&temps).min_by(|a, b| a.0.distance_squared(x).total_cmp(&b.0.distance_squared(x)));
                f64::from(*nearest.unwrap().1)
            };
            assert!((f64::from(value) - expected).abs() < 1e-4 * expected.abs(), "voxel {ijk:?}: {value} against {expected}");
        }
        assert!(fallbacks > 100, "the case must reach voxels with no particle within R: {fallbacks}");
    }
}

/// The level-set outputs of a run: the `.vdb` sequence (declared as a `UsdVol.Volume` in the point
/// cache's stage) and the surface mesh stage, from one level set per frame.
#[derive(Debug)]
pub struct SurfaceExport {
    builder: LevelSetBuilder,
    vdb: Option<VdbSequenceWriter>,
    mesh: Option<(super::surface::MeshCacheWriter, f64)>,
    /// Directory of the point cache's stage, to make `.vdb` paths relative to it.
    stage_dir: PathBuf,
    vdb_dir: PathBuf,
}

impl SurfaceExport {
    /// What `scene` asks for (`None` when it asks for neither `[output] vdb` nor `mesh`); declares
    /// the volume on `stage` when `.vdb` files are written.
    ///
    /// With `kept_frames = Some(last)` (a resumed run) the outputs of frames up to `last` stay: the
    /// `.vdb` files and mesh clips after it are removed and the stage's volume lists the ones kept.
    pub fn create(scene: &Scene, stage: &mut super::UsdCacheWriter, kept_frames: Option<i64>) -> Result<Option<Self>, super::ExportError> {
        let Some(settings) = LevelSetSettings::for_scene(scene) else {
            return Ok(None);
        };
        let dir = &scene.output.dir;
        let stage_dir = stage.path().parent().map(Path::to_path_buf).unwrap_or_default();
        let vdb = match &scene.output.vdb {
            Some(spec) => {
                let writer = match kept_frames {
                    Some(last) => VdbSequenceWriter::reopen(dir, &spec.pattern, Some(last))?,
                    None => VdbSequenceWriter::create(dir, &spec.pattern)?,
                };
                // After a reopen the stage keeps the samples of the frames kept.
                stage.declare_volume(&volume_fields(spec), volume_padding(&settings))?;
                Some(writer)
            }
            None => None,
        };
        let mesh = match &scene.output.mesh {
            Some(spec) => {
                let path = dir.join(&spec.file);
                let writer = match kept_frames {
                    Some(last) => super::surface::MeshCacheWriter::reopen(&path, scene.scene.fps, 1, Some(last))?,
                    None => super::surface::MeshCacheWriter::create(&path, scene.scene.fps, 1)?,
                };
                Some((writer, spec.adaptivity))
            }
            None => None,
        };
        let colliders = Colliders::for_scene(scene).map_err(|error| VdbError::Collider { error })?;
        let builder = LevelSetBuilder::new(settings)?.with_colliders(colliders);
        Ok(Some(Self { builder, vdb, mesh, stage_dir, vdb_dir: dir.clone() }))
    }

    /// Whether the level sets carry a temperature grid (then [`SurfaceExport::write_frame`] needs
    /// the temperatures).
    pub fn wants_temperature(&self) -> bool {
        self.builder.settings().temperature
    }

    /// Builds frame `frame`'s level set of `positions` (every particle, in id order, m) and writes its
    /// `.vdb` and mesh; `temperatures` (°C, the same order) feed the temperature grid. Returns the
    /// `.vdb` path relative to the point cache's stage, for
    /// [`super::UsdCacheWriter::write_frame_with_volume`]. The level set of the same arrays is the
    /// same file whoever builds it: the run, or `viscomelt surface` from the cache.
    pub fn write_frame(&mut self, frame: i64, positions: &[Vec3], temperatures: Option<&[f32]>) -> Result<Option<String>, super::ExportError> {
        let level_set = self.builder.build(frame, positions, temperatures)?;
        let mut relative = None;
        if let Some(vdb) = &self.vdb {
            vdb.write(frame, &level_set)?;
            relative = Some(stage_link(vdb, &self.stage_dir, &self.vdb_dir, frame));
        }
        if let Some((writer, adaptivity)) = &mut self.mesh {
            let mesh = level_set.to_mesh(*adaptivity).map_err(|error| VdbError::OpenVdb { frame, error })?;
            writer.write_frame(frame, &mesh)?;
        }
        Ok(relative)
    }
}

/// The fields of the `.vdb` files: `surface`, and `temperature` when asked for.
pub fn volume_fields(spec: &VdbSpec) -> Vec<super::VolumeField> {
    let mut fields = vec![super::VolumeField::Surface];
    if spec.temperature {
        fields.push(super::VolumeField::Temperature);
    }
    fields
}

/// How far the level set can reach past a particle centre, m: the particle radius plus the narrow
/// band's half width (the padding of the volume's extent, [`super::UsdCacheWriter::declare_volume`]).
pub fn volume_padding(settings: &LevelSetSettings) -> f32 {
    (settings.particle_radius + HALF_WIDTH_VOXELS * settings.voxel_size) as f32
}

/// How the point cache's stage (in `stage_dir`) names frame `frame`'s `.vdb` file written under
/// `vdb_dir`: relative to the stage when the stage sits in that directory, else by its absolute path.
pub fn stage_link(vdb: &VdbSequenceWriter, stage_dir: &Path, vdb_dir: &Path, frame: i64) -> String {
    if stage_dir == vdb_dir {
        vdb.relative_path(frame)
    } else {
        let path = vdb.path(frame);
        std::path::absolute(&path).unwrap_or(path).display().to_string()
    }
}
