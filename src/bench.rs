//! The bundled demo scene and the fixed benchmark scenes of `viscomelt bench`: throughput rows
//! (a number of steps of fixed scenes), the stiff cases, the comparison scenes against
//! SPlisHSPlasH and the demo ([`compare`]), the level sets at 100k and 1M particles
//! ([`levelset`]) and, on request, the scale sweep ([`scale`]).

use std::time::Instant;

use serde::Serialize;

use crate::Error;
use crate::mesh::TriMesh;
use crate::scene::{self, Scene, SceneSource};
use crate::sim::{Simulation, Stage};

pub mod compare;
pub mod levelset;
pub mod memory;
pub mod process;
pub mod scale;
pub mod splishsplash;
pub mod stiff;
pub mod usd;

#[cfg(feature = "openvdb")]
pub use levelset::measure_level_set;
pub use levelset::{LevelSetBenchResult, lattice_ball};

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
    /// DFSPH constant-density iterations per measured step.
    pub pressure_iterations_per_step: f64,
    /// DFSPH divergence iterations per measured step.
    pub divergence_iterations_per_step: f64,
    /// Implicit viscosity CG iterations per measured step.
    pub cg_iterations_per_step: f64,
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
    /// `check`'s memory estimate against measured peaks ([`memory`]; only with `--only memory`).
    pub memory: Vec<memory::MemoryResult>,
    /// The comparison scenes ([`compare`]).
    pub comparison: Vec<compare::ComparisonResult>,
    /// The scale sweep (with `--scale` only).
    pub scale: Vec<scale::ScaleResult>,
    /// `uptime`'s load averages (1, 5, 15 min) at the start and the end, where readable.
    pub load_average: Vec<[f64; 3]>,
}

impl BenchReport {
    /// A plain-text table.
    pub fn table(&self) -> String {
        let mut out = format!("viscomelt bench: {} cores, {} threads\n", self.cores, self.threads);
        if !self.results.is_empty() {
            out.push_str(&format!(
                "{:<18} {:>9} {:>9} {:>6} {:>10} {:>14} {:>10}\n",
                "scene", "particles", "boundary", "steps", "ms/step", "particle-st/s", "mean dt"
            ));
        }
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
            out.push_str(&format!("    {}\n", r.iterations_line()));
        }
        if !self.stiff.is_empty() {
            out.push_str(&stiff::table(&self.stiff));
        }
        if !self.memory.is_empty() {
            out.push_str(&memory::table(&self.memory));
        }
        if !self.comparison.is_empty() {
            out.push_str(&compare::table(&self.comparison));
        }
        if !self.level_sets.is_empty() {
            out.push_str(&levelset::table(&self.level_sets));
        }
        if !self.scale.is_empty() {
            out.push_str(&scale::table(&self.scale));
        }
        for load in &self.load_average {
            out.push_str(&format!("load average: {:.2} {:.2} {:.2}\n", load[0], load[1], load[2]));
        }
        if !self.usd.is_empty() {
            out.push_str(&usd::table(&self.usd));
        }
        out
    }
}

impl BenchResult {
    /// The solvers' iterations per step, as the tables print them.
    pub fn iterations_line(&self) -> String {
        format!(
            "iterations/step: pressure {:.1}, divergence {:.1}, viscosity CG {:.1}",
            self.pressure_iterations_per_step, self.divergence_iterations_per_step, self.cg_iterations_per_step
        )
    }
}

/// Times `steps` steps (after two warm-up steps) of a simulation.
pub fn measure(name: &str, simulation: &mut Simulation, steps: u32) -> Result<BenchResult, Error> {
    for _ in 0..2 {
        simulation.step(f64::INFINITY)?;
    }
    let before = *simulation.run_times();
    let work_before = simulation.solver_work();
    let started = Instant::now();
    let mut simulated = 0.0;
    for _ in 0..steps {
        simulated += simulation.step(f64::INFINITY)?.0;
    }
    let wall_seconds = started.elapsed().as_secs_f64();
    let after = *simulation.run_times();
    let work_after = simulation.solver_work();
    let per_step = |after: u32, before: u32| f64::from(after - before) / f64::from(steps);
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
        pressure_iterations_per_step: per_step(work_after.pressure_iterations, work_before.pressure_iterations),
        divergence_iterations_per_step: per_step(work_after.divergence_iterations, work_before.divergence_iterations),
        cg_iterations_per_step: per_step(work_after.cg_iterations, work_before.cg_iterations),
    })
}

/// What `viscomelt bench` runs.
#[derive(Debug, Clone, Default)]
pub struct BenchOptions {
    /// Steps measured per throughput scene and per size of the scale sweep (after two warm-up steps).
    pub steps: u32,
    /// Only the scene of this name, or else the scenes whose name contains this.
    pub only: Option<String>,
    /// Simulated time of every comparison scene instead of its own interval, s.
    pub time: Option<f64>,
    /// Run the scale sweep ([`scale`]) instead of the scenes.
    pub scale: bool,
    /// A splashsurf binary to run beside each level-set row ([`levelset::SPLASHSURF_ARGUMENTS`]).
    pub splashsurf: Option<std::path::PathBuf>,
    /// A SPlisHSPlasH `SPHSimulator` to run after each DFSPH dam-break row ([`splishsplash`]).
    pub splishsplash: Option<std::path::PathBuf>,
}

/// `uptime`'s three load averages, where /proc/loadavg can be read.
fn load_average() -> Option<[f64; 3]> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut values = text.split_whitespace().map(|v| v.parse::<f64>().ok());
    Some([values.next()??, values.next()??, values.next()??])
}

/// Runs the fixed benchmark scenes (the one named `options.only`, or else those whose name
/// contains it, if given), or the scale sweep.
pub fn run_benchmarks(options: &BenchOptions) -> Result<BenchReport, Error> {
    let steps = options.steps.max(1);
    let mut report = BenchReport {
        cores: std::thread::available_parallelism().map_or(1, usize::from),
        threads: rayon::current_num_threads(),
        results: Vec::new(),
        stiff: Vec::new(),
        level_sets: Vec::new(),
        comparison: Vec::new(),
        scale: Vec::new(),
        load_average: load_average().into_iter().collect(),
        usd: Vec::new(),
        memory: Vec::new(),
    };
    if options.scale {
        report.scale = scale::run(steps)?;
        report.load_average.extend(load_average());
        return Ok(report);
    }
    // A filter that is a scene's whole name selects that scene alone (`dam_break_nu1` is part
    // of `dam_break_nu10`'s name).
    let mut names = vec!["bunny", "hot_plate_block", "stiff", "usd"];
    names.extend(compare::SCENES.iter().map(|(name, _)| *name));
    #[cfg(feature = "openvdb")]
    names.extend(levelset::CASES.iter().map(|(name, _, _)| *name));
    let exact = options.only.as_deref().is_some_and(|o| names.contains(&o));
    let wanted = |name: &str| options.only.as_deref().is_none_or(|o| if exact { name == o } else { name.contains(o) });
    if wanted("bunny") {
        // The demo bunny at the papers' resolution (about 9,700 particles).
        let (mut scene, bunny) = demo_scene()?;
        scene.scene.particle_spacing = 0.0041;
        let mut simulation = Simulation::with_meshes(&scene, vec![(0, bunny)])?;
        report.results.push(measure("bunny", &mut simulation, steps)?);
    }
    if wanted("hot_plate_block") {
        let scene = scene::from_toml_str(HOT_PLATE_SCENE, SceneSource { file: Some("<bench hot_plate_block>".into()) })?;
        let mut simulation = Simulation::new(&scene)?;
        report.results.push(measure("hot_plate_block", &mut simulation, steps)?);
    }
    if wanted("stiff") {
        report.stiff = stiff::run_all()?;
    }
    for (name, _) in compare::SCENES {
        if wanted(name) {
            let mut result = compare::run(name, options.time)?;
            if let Some(binary) = options.splishsplash.as_deref() {
                result.splishsplash = splishsplash::run(&splishsplash::AnchorRequest {
                    binary,
                    name,
                    particle_spacing: compare::PARTICLE_SPACING,
                    simulated_seconds: result.simulated_seconds,
                    threads: rayon::current_num_threads(),
                    ours_per_second: result.wall_seconds / result.simulated_seconds.max(f64::MIN_POSITIVE),
                })?;
            }
            report.comparison.push(result);
        }
    }
    #[cfg(feature = "openvdb")]
    for (name, particles, frames) in levelset::CASES {
        if wanted(name) {
            report.level_sets.push(measure_level_set(name, particles, frames, options.splashsurf.as_ref())?);
        }
    }
    if wanted("usd") {
        report.usd = usd::run()?;
    }
    // Minutes of child runs: only when asked for by name.
    if let Some(filter) = options.only.as_deref().filter(|filter| filter.contains("memory")) {
        report.memory = memory::run_all(filter)?;
    }
    report.load_average.extend(load_average());
    Ok(report)
}
