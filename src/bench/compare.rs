//! The comparison scenes of `viscomelt bench` (issue 12): SPlisHSPlasH's `DamBreakModel` in
//! Z-up terms with DFSPH and WCSPH, with its own viscosity (ν = 0.01 m²/s), its viscous variants
//! (ν = 1, 10, 100 m²/s with our implicit viscosity, where SPlisHSPlasH runs Weiler et al. 2018),
//! and the demo bunny with its exports.
//! Each is simulated over a fixed interval of simulated time, so that wall times compare with
//! an anchor's run of the same scene.
//!
//! The dam break (REFERENCES.md, "Speed to beat"): a water block from (−1.95, −0.5, 0.05) to
//! (−0.95, 0.5, 1.05) m in a box from (−2, −0.75, 0) to (2, 0.75, 3) m, particle spacing 0.025 m
//! (40³ = 64,000 particles on our lattice, whose points sit half a spacing inside the block;
//! SPlisHSPlasH fills the closed block with 39³ = 59,319), density 1000 kg/m³, dt up to 5 ms.
//! SPlisHSPlasH gives each of its particles the volume 0.8 (2r)³, so its block starts at 800 kg/m³
//! and packs itself down where it lands, where ours starts at its rest density
//! ([`super::splishsplash`] reads its density back).
//! The walls are free-slip here (`friction = 0`); SPlisHSPlasH's scene has no boundary viscosity.
//! Its fluid is not inviscid: the scene file sets `viscosityMethod` 1 ("Standard viscosity",
//! the pair Laplacian 10 ν Σⱼ Vⱼ (vᵢⱼ·xᵢⱼ)/(|xᵢⱼ|² + 0.01 h²) ∇Wᵢⱼ) with ν = 0.01 m²/s, which
//! `dam_break_nu0_01` runs as η = 10 Pa·s through our default viscosity. `dam_break_dfsph` and
//! `dam_break_wcsph` are water (η = 1e-3 Pa·s, inviscid at this spacing by `viscosity =
//! "auto"`), to be compared with its scene run with `viscosityMethod` 0.

use std::ops::ControlFlow;
use std::time::Instant;

use serde::Serialize;

use super::process::{self, PeakMemory};
use super::splishsplash::AnchorRun;
use crate::Error;
use crate::run::{RunOptions, run_scene_with_meshes};
use crate::scene::{self, Scene, SceneSource};
use crate::sim::{Simulation, Stage, StageTimes};

/// Which pressure solver a dam break runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DamBreakPressure {
    /// `pressure = "dfsph"`.
    Dfsph,
    /// `pressure = "wcsph"`.
    Wcsph,
}

/// The fluid of a dam break and how its viscosity is integrated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DamBreakFluid {
    /// Water, η = 1e-3 Pa·s, `viscosity = "auto"` (which leaves its viscous term out here).
    Water,
    /// Kinematic viscosity ν (m²/s) with the default `viscosity = "auto"`.
    Viscous(f64),
    /// Kinematic viscosity ν (m²/s) with `viscosity = "implicit"`.
    Implicit(f64),
}

/// The dam-break scene at `particle_spacing` (0.025 m for the comparison) of `fluid` (density
/// 1000 kg/m³), for `simulated_seconds`.
pub fn dam_break_scene(
    pressure: DamBreakPressure,
    fluid: DamBreakFluid,
    particle_spacing: f64,
    simulated_seconds: f64,
) -> Result<Scene, Error> {
    const FPS: f64 = 25.0;
    let frames = frames_for(simulated_seconds, FPS);
    let pressure = match pressure {
        DamBreakPressure::Dfsph => "dfsph",
        DamBreakPressure::Wcsph => "wcsph",
    };
    let (consistency, viscosity) = match fluid {
        DamBreakFluid::Water => (1.0e-3, "auto"),
        DamBreakFluid::Viscous(nu) => (1000.0 * nu, "auto"),
        DamBreakFluid::Implicit(nu) => (1000.0 * nu, "implicit"),
    };
    let text = format!(
        r#"
[scene]
particle_spacing = {particle_spacing}
fps = {FPS}
frames = {frames}
[solver]
pressure = "{pressure}"
viscosity = "{viscosity}"
max_dt = 0.005
[[material]]
name = "water"
density = 1000.0
yield_stress = 0.0
consistency = {consistency}
[[object]]
name = "water"
material = "water"
primitive = {{ box = {{ min = [-1.95, -0.5, 0.05], max = [-0.95, 0.5, 1.05] }} }}
[[collider]]
box = {{ min = [-2.0, -0.75, 0.0], max = [2.0, 0.75, 3.0] }}
friction = 0.0
"#
    );
    Ok(scene::from_toml_str(&text, SceneSource { file: Some("<bench dam break>".into()) })?)
}

/// Frames at `fps` that cover `simulated_seconds` from frame 1 at t = 0 (at least 2).
fn frames_for(simulated_seconds: f64, fps: f64) -> u32 {
    ((simulated_seconds * fps).round().max(1.0) as u32) + 1
}

/// One comparison scene's result.
#[derive(Debug, Clone, Serialize)]
pub struct ComparisonResult {
    /// Scene name.
    pub name: String,
    /// Simulated particles.
    pub particles: usize,
    /// Boundary particles.
    pub boundary_particles: usize,
    /// Simulated time, s.
    pub simulated_seconds: f64,
    /// Wall time of the simulated interval (setup excluded; the demo's exports included), s.
    pub wall_seconds: f64,
    /// Wall time of setting the scene up (sampling, boundary volumes), s.
    pub setup_seconds: f64,
    /// Steps taken.
    pub steps: u64,
    /// Wall time per step, ms (the demo: its stepping only, exports excluded).
    pub ms_per_step: f64,
    /// ms per step per stage (`None`: the stage is off); `export` is ms per frame.
    pub stage_ms_per_step: Vec<(String, Option<f64>)>,
    /// DFSPH constant-density + divergence iterations per step.
    pub pressure_iterations_per_step: f64,
    /// Implicit viscosity CG iterations per step.
    pub cg_iterations_per_step: f64,
    /// Mean over the frames of the frame-end mean compression, mean of max(0, ρ/ρ0 − 1).
    pub density_error_mean: f64,
    /// Largest frame-end ρ/ρ0 − 1 over the frames.
    pub density_error_max: f64,
    /// The demo only: wall time of the exports (USD cache, level sets, mesh), s.
    pub export_seconds: Option<f64>,
    /// The demo only: the exports' share of the wall time.
    pub export_share: Option<f64>,
    /// Peak resident memory over the scene (set-up included).
    pub memory: PeakMemory,
    /// Peak resident bytes per particle.
    pub bytes_per_particle: f64,
    /// SPlisHSPlasH's run of the same scene, after ours (`--splishsplash` only).
    pub splishsplash: Option<AnchorRun>,
}

/// Accumulates the frame statistics of a run.
#[derive(Debug, Default)]
struct FrameTotals {
    frames: u32,
    density_error_sum: f64,
    density_error_max: f64,
    pressure_iterations: u64,
    cg_iterations: u64,
}

impl FrameTotals {
    fn add(&mut self, stats: &crate::sim::FrameStats) {
        self.frames += 1;
        self.density_error_sum += stats.density_error_mean;
        self.density_error_max = self.density_error_max.max(stats.density_error_max);
        self.pressure_iterations += u64::from(stats.pressure_iterations) + u64::from(stats.divergence_iterations);
        self.cg_iterations += u64::from(stats.cg_iterations);
    }
}

/// ms per step per stage of `times` over `steps`, without the export stage.
fn stage_ms(times: &StageTimes, steps: u64) -> Vec<(String, Option<f64>)> {
    Stage::ALL
        .iter()
        .filter(|&&s| s != Stage::Export)
        .map(|&s| (s.name().to_owned(), times.get(s).map(|t| 1000.0 * t / steps.max(1) as f64)))
        .collect()
}

/// Simulates `scene` frame by frame to its end, without writing anything.
pub fn measure_simulation(name: &str, scene: &Scene) -> Result<ComparisonResult, Error> {
    let memory = process::start();
    let setup = Instant::now();
    let mut simulation = Simulation::new(scene)?;
    let setup_seconds = setup.elapsed().as_secs_f64();
    let started = Instant::now();
    let mut totals = FrameTotals::default();
    while !simulation.finished() {
        totals.add(simulation.advance_frame()?);
    }
    let wall_seconds = started.elapsed().as_secs_f64();
    let steps = simulation.clock().steps;
    let particles = simulation.particles().len();
    let memory = memory.finish();
    Ok(ComparisonResult {
        name: name.to_owned(),
        particles,
        boundary_particles: simulation.boundary().len(),
        simulated_seconds: simulation.clock().time,
        wall_seconds,
        setup_seconds,
        steps,
        ms_per_step: 1000.0 * wall_seconds / steps.max(1) as f64,
        stage_ms_per_step: stage_ms(simulation.run_times(), steps),
        pressure_iterations_per_step: totals.pressure_iterations as f64 / steps.max(1) as f64,
        cg_iterations_per_step: totals.cg_iterations as f64 / steps.max(1) as f64,
        density_error_mean: totals.density_error_sum / f64::from(totals.frames.max(1)),
        density_error_max: totals.density_error_max,
        export_seconds: None,
        export_share: None,
        memory,
        bytes_per_particle: memory.bytes_per_particle(particles),
        splishsplash: None,
    })
}

/// The demo (examples/demo.toml, the bunny at 4.1 mm with its hot ears) run as `viscomelt demo`
/// runs it, exports included (USD cache, level sets and, with the `openvdb` feature, the
/// `.vdb` files), into a temporary directory removed after; `simulated_seconds` shortens it.
pub fn measure_demo(simulated_seconds: Option<f64>) -> Result<ComparisonResult, Error> {
    let (scene, bunny) = super::demo_scene()?;
    let frames = simulated_seconds.map(|t| frames_for(t, scene.scene.fps));
    let dir = std::env::temp_dir().join(format!("viscomelt-bench-demo-{}", std::process::id()));
    let options = RunOptions { out_dir: Some(dir.clone()), frames, ..RunOptions::default() };
    let memory = process::start();
    let mut totals = FrameTotals::default();
    let summary = run_scene_with_meshes(&scene, &options, vec![(0, bunny)], &mut |progress| {
        if progress.frame > 1 {
            totals.add(progress.stats);
        }
        ControlFlow::Continue(())
    });
    let memory = memory.finish();
    let _ = std::fs::remove_dir_all(&dir);
    let summary = summary?;
    let export_seconds = summary.stages.get(Stage::Export).unwrap_or(0.0);
    let stepping: f64 = Stage::ALL.iter().filter(|&&s| s != Stage::Export).filter_map(|&s| summary.stages.get(s)).sum();
    let mut stage_ms_per_step = stage_ms(&summary.stages, summary.steps);
    stage_ms_per_step.push(("export (per frame)".to_owned(), Some(1000.0 * export_seconds / f64::from(summary.frames.max(1)))));
    Ok(ComparisonResult {
        name: "demo".to_owned(),
        particles: summary.particles,
        boundary_particles: summary.boundary_particles,
        simulated_seconds: f64::from(summary.frames - 1) / scene.scene.fps,
        wall_seconds: summary.wall_seconds,
        setup_seconds: summary.wall_seconds - stepping - export_seconds,
        steps: summary.steps,
        ms_per_step: 1000.0 * stepping / summary.steps.max(1) as f64,
        stage_ms_per_step,
        pressure_iterations_per_step: totals.pressure_iterations as f64 / summary.steps.max(1) as f64,
        cg_iterations_per_step: totals.cg_iterations as f64 / summary.steps.max(1) as f64,
        density_error_mean: totals.density_error_sum / f64::from(totals.frames.max(1)),
        density_error_max: totals.density_error_max,
        export_seconds: Some(export_seconds),
        export_share: Some(export_seconds / summary.wall_seconds),
        memory,
        bytes_per_particle: memory.bytes_per_particle(summary.particles),
        splishsplash: None,
    })
}

/// The dam breaks' particle spacing, m (REFERENCES.md: SPlisHSPlasH's `particleRadius` 0.0125).
pub const PARTICLE_SPACING: f64 = 0.025;

/// The comparison scenes by name, with their default simulated interval, s.
pub const SCENES: [(&str, f64); 7] = [
    ("dam_break_dfsph", 1.0),
    ("dam_break_nu0_01", 1.0),
    ("dam_break_wcsph", 1.0),
    ("dam_break_nu1", 0.5),
    ("dam_break_nu10", 0.5),
    ("dam_break_nu100", 0.5),
    ("demo", 2.0),
];

/// Runs the comparison scene `name` of [`SCENES`] over `simulated_seconds` (its default when
/// `None`).
pub fn run(name: &str, simulated_seconds: Option<f64>) -> Result<ComparisonResult, Error> {
    let default = SCENES.iter().find(|(n, _)| *n == name).map_or(1.0, |&(_, t)| t);
    let time = simulated_seconds.unwrap_or(default);
    let spacing = PARTICLE_SPACING;
    let dam_break = |pressure, nu| -> Result<ComparisonResult, Error> { measure_simulation(name, &dam_break_scene(pressure, nu, spacing, time)?) };
    match name {
        "dam_break_dfsph" => dam_break(DamBreakPressure::Dfsph, DamBreakFluid::Water),
        "dam_break_nu0_01" => dam_break(DamBreakPressure::Dfsph, DamBreakFluid::Viscous(0.01)),
        "dam_break_wcsph" => dam_break(DamBreakPressure::Wcsph, DamBreakFluid::Water),
        "dam_break_nu1" => dam_break(DamBreakPressure::Dfsph, DamBreakFluid::Implicit(1.0)),
        "dam_break_nu10" => dam_break(DamBreakPressure::Dfsph, DamBreakFluid::Implicit(10.0)),
        "dam_break_nu100" => dam_break(DamBreakPressure::Dfsph, DamBreakFluid::Implicit(100.0)),
        _ => measure_demo(simulated_seconds),
    }
}

/// The table of comparison results.
pub fn table(results: &[ComparisonResult]) -> String {
    let mut out = String::from("comparison scenes (wall time of the simulated interval; density error = frame-end rho/rho0 - 1)\n");
    if let Some(a) = results.iter().find_map(|r| r.splishsplash.as_ref()) {
        out.push_str(&format!("SPlisHSPlasH runs after ours: {}\n", a.command));
    }
    out.push_str(&format!(
        "{:<18} {:>9} {:>6} {:>9} {:>7} {:>9} {:>8} {:>7} {:>10} {:>10} {:>8}\n",
        "scene", "particles", "sim s", "wall s", "steps", "ms/step", "press it", "CG it", "err mean %", "err max %", "B/part"
    ));
    for r in results {
        out.push_str(&format!(
            "{:<18} {:>9} {:>6.2} {:>9.1} {:>7} {:>9.1} {:>8.1} {:>7.1} {:>10.3} {:>10.2} {:>8.0}\n",
            r.name,
            r.particles,
            r.simulated_seconds,
            r.wall_seconds,
            r.steps,
            r.ms_per_step,
            r.pressure_iterations_per_step,
            r.cg_iterations_per_step,
            100.0 * r.density_error_mean,
            100.0 * r.density_error_max,
            r.bytes_per_particle
        ));
        let stages: Vec<String> = r
            .stage_ms_per_step
            .iter()
            .map(|(name, ms)| match ms {
                Some(ms) => format!("{name} {ms:.1}"),
                None => format!("{name} off"),
            })
            .collect();
        out.push_str(&format!("    ms/step by stage: {}\n", stages.join(", ")));
        if let Some(a) = &r.splishsplash {
            out.push_str(&format!(
                "    SPlisHSPlasH: {:.1} s for {:.3} s ({:.0} steps, {:.1} ms/step, {:.1} + {:.1} it), \
                 err mean {:.3} %, max {:.2} %, median rho/rho0 - 1 {:.1} % -> {:.1} %; \
                 ours / its per simulated second {:.2} (goal <= 0.5)\n",
                a.step_seconds,
                a.simulated_seconds,
                a.steps,
                1000.0 * a.step_seconds / a.steps.max(1.0),
                a.pressure_iterations_per_step,
                a.divergence_iterations_per_step,
                100.0 * a.density_error_mean,
                100.0 * a.density_error_max,
                100.0 * a.median_density_first,
                100.0 * a.median_density_last,
                a.ratio
            ));
        }
        if let (Some(export), Some(share)) = (r.export_seconds, r.export_share) {
            out.push_str(&format!("    export {export:.1} s of {:.1} s wall ({:.1} %), setup {:.1} s\n", r.wall_seconds, 100.0 * share, r.setup_seconds));
        }
    }
    out
}
