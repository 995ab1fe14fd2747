//! The bundled demo scene and the fixed benchmark scenes of `viscomelt bench`.

use std::time::Instant;

use serde::Serialize;

use crate::Error;
use crate::mesh::TriMesh;
use crate::scene::{self, Scene, SceneSource};
use crate::sim::{Simulation, Stage};

pub mod stiff;
pub mod usd;

const DEMO_SCENE: &str = include_str!("../examples/demo.toml");
const DEMO_BUNNY: &[u8] = include_bytes!("../examples/bunny.off");

/// The demo scene (examples/demo.toml) and its bunny mesh, both embedded in the binary so that
/// `viscomelt demo` works from any directory.
///
/// A build without the `openvdb` feature drops the scene's `[output] vdb` (the level sets), so the
/// demo still writes its point cache.
pub fn demo_scene() -> Result<(Scene, TriMesh), Error> {
    let source = SceneSource { file: Some("examples/demo.toml".into()) };
    #[cfg(feature = "openvdb")]
    let scene = scene::from_toml_str(DEMO_SCENE, source)?;
    #[cfg(not(feature = "openvdb"))]
    let scene = {
        let mut table: toml::Table = DEMO_SCENE.parse().expect("the embedded demo scene is valid TOML");
        if let Some(output) = table.get_mut("output").and_then(toml::Value::as_table_mut) {
            output.remove("vdb");
        }
        scene::from_toml_str(&table.to_string(), source)?
    };
    let bunny = crate::mesh::load_bytes(std::path::Path::new("examples/bunny.off"), DEMO_BUNNY)?;
    Ok((scene, bunny))
}

/// A block of wax on a plate at 90 °C, about 100k particles at 5 mm.
const HOT_PLATE_SCENE: &str = r#"
[scene]
frames = 2
particle_spacing = 0.005
[[material]]
name = "wax"
preset = "paraffin_wax"
[[object]]
name = "block"
material = "wax"
primitive = { box = { min = [-0.15, -0.15, 0.0], max = [0.15, 0.15, 0.14] } }
temperature = { uniform = 40.0 }
[[collider]]
ground = { height = 0.0 }
temperature = 90.0
[thermal]
ambient = 20.0
"#;

/// One benchmark scene's result.
#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    /// Scene name.
    pub name: String,
    /// Simulated particles.
    pub particles: usize,
    /// Boundary particles.
    pub boundary_particles: usize,
    /// Steps measured.
    pub steps: u32,
    /// Wall time of the measured steps, s.
    pub wall_seconds: f64,
    /// Mean wall time per step, ms.
    pub ms_per_step: f64,
    /// Particles × steps / wall time.
    pub particle_steps_per_second: f64,
    /// Mean dt of the measured steps, s.
    pub mean_dt: f64,
    /// ms per step per stage (`None`: the stage is off).
    pub stage_ms_per_step: Vec<(String, Option<f64>)>,
}

/// One level-set benchmark: the per-frame `[output] vdb` and `[output] mesh` work on a fixed
/// particle set, at the default settings (voxel half the spacing, particle radius one spacing, one
/// Gaussian pass).
#[derive(Debug, Clone, Serialize)]
pub struct LevelSetBenchResult {
    /// Benchmark name.
    pub name: String,
    /// Particles rasterised.
    pub particles: usize,
    /// Particle spacing, m.
    pub particle_spacing: f64,
    /// Voxel edge, m.
    pub voxel_size: f64,
    /// Frames measured (each phase's time is the mean over them).
    pub frames: u32,
    /// Voxels in the narrow band.
    pub active_voxels: usize,
    /// The once-per-run erosion calibration, ms.
    pub calibration_ms: f64,
    /// `ParticlesToLevelSet`, `LevelSetFilter` and the erosion offset, ms per frame.
    pub level_set_ms: f64,
    /// Writing the blosc-compressed `.vdb` atomically (temporary file, fsync, rename), ms per frame.
    pub write_ms: f64,
    /// Size of one frame's `.vdb`, bytes.
    pub file_bytes: u64,
    /// `volumeToMesh` at adaptivity 0, ms per frame.
    pub mesh_ms: f64,
    /// Faces of the mesh (quads and triangles).
    pub mesh_faces: usize,
}

/// All results, with the machine's core count and the threads used.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Logical cores of the machine.
    pub cores: usize,
    /// Rayon threads used.
    pub threads: usize,
    /// Per scene.
    pub results: Vec<BenchResult>,
    /// The stiff cases ([`stiff`]).
    pub stiff: Vec<stiff::StiffResult>,
    /// Level sets per frame (empty in a build without the `openvdb` feature).
    pub level_sets: Vec<LevelSetBenchResult>,
    /// The point cache in both encodings ([`usd`]).
    pub usd: Vec<usd::UsdBenchResult>,
}

impl BenchReport {
    /// A plain-text table.
    pub fn table(&self) -> String {
        let mut out = format!("viscomelt bench: {} cores, {} threads\n", self.cores, self.threads);
        out.push_str(&format!(
            "{:<18} {:>9} {:>9} {:>6} {:>10} {:>14} {:>10}\n",
            "scene", "particles", "boundary", "steps", "ms/step", "particle-st/s", "mean dt"
        ));
        for r in &self.results {
            out.push_str(&format!(
                "{:<18} {:>9} {:>9} {:>6} {:>10.2} {:>14.3e} {:>10.2e}\n",
                r.name, r.particles, r.boundary_particles, r.steps, r.ms_per_step, r.particle_steps_per_second, r.mean_dt
            ));
            let stages: Vec<String> = r
                .stage_ms_per_step
                .iter()
                .map(|(name, ms)| match ms {
                    Some(ms) => format!("{name} {ms:.2}"),
                    None => format!("{name} off"),
                })
                .collect();
            out.push_str(&format!("    ms/step by stage: {}\n", stages.join(", ")));
        }
        if !self.stiff.is_empty() {
            out.push_str(&stiff::table(&self.stiff));
        }
        if !self.level_sets.is_empty() {
            out.push_str(&format!(
                "{:<18} {:>9} {:>10} {:>6} {:>12} {:>9} {:>10} {:>8} {:>10}\n",
                "level set", "particles", "voxels", "frames", "level set ms", "write ms", "file MiB", "mesh ms", "faces"
            ));
            for r in &self.level_sets {
                out.push_str(&format!(
                    "{:<18} {:>9} {:>10} {:>6} {:>12.1} {:>9.1} {:>10.2} {:>8.1} {:>10}\n",
                    r.name,
                    r.particles,
                    r.active_voxels,
                    r.frames,
                    r.level_set_ms,
                    r.write_ms,
                    r.file_bytes as f64 / (1024.0 * 1024.0),
                    r.mesh_ms,
                    r.mesh_faces
                ));
            }
        }
        if !self.usd.is_empty() {
            out.push_str(&usd::table(&self.usd));
        }
        out
    }
}

/// Lattice points `(i + ½, j + ½, k + ½) × particle_spacing` inside the ball of `radius` around
/// the origin: a solid sampled the way the mesh sampler does it, about 4/3 π (radius / spacing)³
/// particles. The splashsurf comparison in the README rebuilds the same set from this formula.
pub fn lattice_ball(particle_spacing: f64, radius: f64) -> Vec<glam::Vec3> {
    let n = (radius / particle_spacing).ceil() as i64;
    let mut points = Vec::new();
    for i in -n..n {
        for j in -n..n {
            for k in -n..n {
                let p = [i, j, k].map(|c| (c as f64 + 0.5) * particle_spacing);
                if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] < radius * radius {
                    points.push(glam::Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32));
                }
            }
        }
    }
    points
}

/// Times the level-set outputs of one frame of a lattice ball of about `particles` particles at
/// 5 mm spacing, over `frames` frames, writing into a temporary directory that is removed after.
#[cfg(feature = "openvdb")]
pub fn measure_level_set(name: &str, particles: usize, frames: u32) -> Result<LevelSetBenchResult, Error> {
    use crate::export::vdb::{LevelSetBuilder, LevelSetSettings, VdbError, VdbSequenceWriter};
    use crate::export::ExportError;

    let particle_spacing = 0.005;
    let radius = (3.0 * particles as f64 / (4.0 * std::f64::consts::PI)).cbrt() * particle_spacing;
    let positions = lattice_ball(particle_spacing, radius);
    let settings = LevelSetSettings::new(&crate::scene::VdbSpec::default(), particle_spacing);
    let voxel_size = settings.voxel_size;
    let started = Instant::now();
    let builder = LevelSetBuilder::new(settings).map_err(ExportError::from)?;
    let calibration_ms = 1000.0 * started.elapsed().as_secs_f64();

    let dir = std::env::temp_dir().join(format!("viscomelt-bench-{}", std::process::id()));
    let result = (|| -> Result<LevelSetBenchResult, VdbError> {
        let writer = VdbSequenceWriter::create(&dir, "surface.####.vdb")?;
        let frames = frames.max(1);
        let (mut level_set_s, mut write_s, mut mesh_s) = (0.0, 0.0, 0.0);
        let (mut active_voxels, mut file_bytes, mut mesh_faces) = (0, 0, 0);
        for frame in 1..=i64::from(frames) {
            let t = Instant::now();
            let level_set = builder.build(frame, &positions, None)?;
            level_set_s += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let path = writer.write(frame, &level_set)?;
            write_s += t.elapsed().as_secs_f64();
            file_bytes = std::fs::metadata(&path).map_err(|source| VdbError::Io { path: path.clone(), source })?.len();
            let t = Instant::now();
            let mesh = level_set.to_mesh(0.0).map_err(|source| VdbError::OpenVdb { frame, source })?;
            mesh_s += t.elapsed().as_secs_f64();
            active_voxels = level_set.active_voxel_count();
            mesh_faces = mesh.quads.len() + mesh.triangles.len();
        }
        let per_frame = |s: f64| 1000.0 * s / f64::from(frames);
        Ok(LevelSetBenchResult {
            name: name.to_owned(),
            particles: positions.len(),
            particle_spacing,
            voxel_size,
            frames,
            active_voxels,
            calibration_ms,
            level_set_ms: per_frame(level_set_s),
            write_ms: per_frame(write_s),
            file_bytes,
            mesh_ms: per_frame(mesh_s),
            mesh_faces,
        })
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result.map_err(|e| Error::Export(e.into()))
}

/// Times `steps` steps (after two warm-up steps) of a simulation.
pub fn measure(name: &str, simulation: &mut Simulation, steps: u32) -> Result<BenchResult, Error> {
    for _ in 0..2 {
        simulation.step(f64::INFINITY)?;
    }
    let before = *simulation.run_times();
    let started = Instant::now();
    let mut simulated = 0.0;
    for _ in 0..steps {
        simulated += simulation.step(f64::INFINITY)?.0;
    }
    let wall_seconds = started.elapsed().as_secs_f64();
    let after = *simulation.run_times();
    let stage_ms_per_step = Stage::ALL
        .iter()
        .filter(|&&s| s != Stage::Export)
        .map(|&s| {
            let ms = match (after.get(s), before.get(s)) {
                (Some(a), Some(b)) => Some(1000.0 * (a - b) / f64::from(steps)),
                (Some(a), None) => Some(1000.0 * a / f64::from(steps)),
                _ => None,
            };
            (s.name().to_owned(), ms)
        })
        .collect();
    let particles = simulation.particles().len();
    Ok(BenchResult {
        name: name.to_owned(),
        particles,
        boundary_particles: simulation.boundary().len(),
        steps,
        wall_seconds,
        ms_per_step: 1000.0 * wall_seconds / f64::from(steps),
        particle_steps_per_second: particles as f64 * f64::from(steps) / wall_seconds,
        mean_dt: simulated / f64::from(steps),
        stage_ms_per_step,
    })
}

/// Runs the fixed benchmark scenes (those whose name contains `only`, if given).
pub fn run_benchmarks(steps: u32, only: Option<&str>) -> Result<BenchReport, Error> {
    let steps = steps.max(1);
    let mut results = Vec::new();
    let wanted = |name: &str| only.is_none_or(|o| name.contains(o));
    if wanted("bunny") {
        // The demo bunny at the papers' resolution (about 9,700 particles).
        let (mut scene, bunny) = demo_scene()?;
        scene.scene.particle_spacing = 0.0041;
        let mut simulation = Simulation::with_meshes(&scene, vec![(0, bunny)])?;
        results.push(measure("bunny", &mut simulation, steps)?);
    }
    if wanted("hot_plate_block") {
        let scene = scene::from_toml_str(HOT_PLATE_SCENE, SceneSource { file: Some("<bench hot_plate_block>".into()) })?;
        let mut simulation = Simulation::new(&scene)?;
        results.push(measure("hot_plate_block", &mut simulation, steps)?);
    }
    let stiff = if wanted("stiff") { stiff::run_all()? } else { Vec::new() };
    #[cfg(feature = "openvdb")]
    let level_sets = [("levelset_100k", 100_000, 3), ("levelset_1m", 1_000_000, 1)]
        .into_iter()
        .filter(|(name, _, _)| wanted(name))
        .map(|(name, particles, frames)| measure_level_set(name, particles, frames))
        .collect::<Result<Vec<_>, _>>()?;
    #[cfg(not(feature = "openvdb"))]
    let level_sets = Vec::new();
    let usd = if wanted("usd") { usd::run()? } else { Vec::new() };
    Ok(BenchReport {
        usd,
        stiff,
        cores: std::thread::available_parallelism().map_or(1, usize::from),
        threads: rayon::current_num_threads(),
        results,
        level_sets,
    })
}
