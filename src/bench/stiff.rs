//! The stiff cases of `viscomelt bench`: the demo's melting bunny with its solid made ever
//! stiffer (J_solid = 10 … 1e8), simulated for the same time with each viscosity method, with
//! and without the rigid limit, and with either pressure solver.

use std::time::Instant;

use serde::Serialize;

use crate::Error;
use crate::scene::{PressureSolver, RigidMode, ViscositySolver};
use crate::sim::Simulation;

/// Particle spacing of the cases, m: coarser than the demo so the 20 cases take minutes.
const PARTICLE_SPACING: f64 = 0.006;

/// Frames simulated per case (at the demo's 24 fps: 0.25 s, the ears' first slump).
const FRAMES: u32 = 7;

/// Explicit viscosity is run only where it would take at most this many steps for the
/// simulated time; beyond, the case reports its step limit and the steps it would need.
const MAX_EXPLICIT_STEPS: f64 = 20_000.0;

/// One solver variant.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Variant {
    /// Pressure solver.
    pub pressure: PressureSolver,
    /// Viscosity method.
    pub viscosity: ViscositySolver,
    /// Rigid limit.
    pub rigid: RigidMode,
}

impl Variant {
    fn label(&self) -> String {
        let pressure = match self.pressure {
            PressureSolver::Dfsph => "dfsph",
            PressureSolver::Wcsph => "wcsph",
        };
        let viscosity = match self.viscosity {
            ViscositySolver::Explicit => "explicit",
            ViscositySolver::Implicit => "implicit",
            ViscositySolver::Auto => "auto",
            ViscositySolver::Off => "off",
        };
        let rigid = match self.rigid {
            RigidMode::Auto => "+rigid",
            RigidMode::Off => "",
        };
        format!("{pressure} {viscosity}{rigid}")
    }
}

/// One stiff case's result.
#[derive(Debug, Clone, Serialize)]
pub struct StiffResult {
    /// J of the solid wax.
    pub jump_solid: f64,
    /// The solver variant.
    pub variant: Variant,
    /// Its label in the table.
    pub label: String,
    /// Simulated particles.
    pub particles: usize,
    /// Simulated time, s.
    pub simulated_seconds: f64,
    /// Whether the case ran (explicit viscosity is skipped where unaffordable).
    pub ran: bool,
    /// Substeps taken (or, where it did not run, the steps its first step limit would need).
    pub substeps: f64,
    /// Smallest dt, s.
    pub dt_min: f64,
    /// CG iterations of the implicit viscosity, all steps.
    pub cg_iterations: u64,
    /// Jacobi iterations of the DFSPH solves (constant density + divergence), all steps.
    pub pressure_iterations: u64,
    /// Rigid particles at the end.
    pub rigid_particles: usize,
    /// Wall time, s (0 where it did not run).
    pub wall_seconds: f64,
}

/// The J_solid values of the table.
pub const JUMPS: [f64; 4] = [10.0, 1.0e3, 1.0e6, 1.0e8];

/// The variants: explicit, implicit and implicit + rigid with DFSPH, the default (auto
/// viscosity, rigid auto, DFSPH), and the default with WCSPH.
pub fn variants() -> Vec<Variant> {
    let dfsph = PressureSolver::Dfsph;
    vec![
        Variant { pressure: dfsph, viscosity: ViscositySolver::Explicit, rigid: RigidMode::Off },
        Variant { pressure: dfsph, viscosity: ViscositySolver::Implicit, rigid: RigidMode::Off },
        Variant { pressure: dfsph, viscosity: ViscositySolver::Implicit, rigid: RigidMode::Auto },
        Variant { pressure: dfsph, viscosity: ViscositySolver::Auto, rigid: RigidMode::Auto },
        Variant { pressure: PressureSolver::Wcsph, viscosity: ViscositySolver::Auto, rigid: RigidMode::Auto },
    ]
}

/// Runs one case: the demo scene with `jump_solid` and `variant`, for [`FRAMES`] frames.
pub fn run_case(jump_solid: f64, variant: Variant) -> Result<StiffResult, Error> {
    let (mut scene, bunny) = super::demo_scene()?;
    scene.scene.frames = FRAMES;
    scene.scene.particle_spacing = PARTICLE_SPACING;
    for material in &mut scene.materials {
        material.jump_solid = Some(jump_solid);
    }
    scene.solver.pressure = variant.pressure;
    scene.solver.viscosity = variant.viscosity;
    scene.solver.rigid = variant.rigid;
    let mut simulation = Simulation::with_meshes(&scene, vec![(0, bunny)])?;
    let simulated_seconds = f64::from(FRAMES - 1) / scene.scene.fps;
    let mut result = StiffResult {
        jump_solid,
        variant,
        label: variant.label(),
        particles: simulation.particles().len(),
        simulated_seconds,
        ran: true,
        substeps: 0.0,
        dt_min: f64::INFINITY,
        cg_iterations: 0,
        pressure_iterations: 0,
        rigid_particles: 0,
        wall_seconds: 0.0,
    };
    let started = Instant::now();
    if matches!(variant.viscosity, ViscositySolver::Explicit) {
        let (dt, _, _) = simulation.step(f64::INFINITY)?;
        let needed = simulated_seconds / dt;
        if needed > MAX_EXPLICIT_STEPS {
            result.ran = false;
            result.substeps = needed;
            result.dt_min = dt;
            return Ok(result);
        }
    }
    while !simulation.finished() {
        let stats = simulation.advance_frame()?;
        result.substeps += f64::from(stats.substeps);
        result.dt_min = result.dt_min.min(stats.dt_min);
        result.cg_iterations += u64::from(stats.cg_iterations);
        result.pressure_iterations += u64::from(stats.pressure_iterations) + u64::from(stats.divergence_iterations);
        result.rigid_particles = stats.rigid_particles;
    }
    result.wall_seconds = started.elapsed().as_secs_f64();
    Ok(result)
}

/// All cases of the table.
pub fn run_all() -> Result<Vec<StiffResult>, Error> {
    let mut results = Vec::new();
    for &jump in &JUMPS {
        for variant in variants() {
            results.push(run_case(jump, variant)?);
        }
    }
    Ok(results)
}

/// The table, and the wall-time ratio J_solid = 1e6 / J_solid = 10 of the default solver.
pub fn table(results: &[StiffResult]) -> String {
    let mut out = String::from("stiff cases: the demo bunny melting, ");
    if let Some(first) = results.first() {
        out.push_str(&format!("{} particles, {:.3} s simulated\n", first.particles, first.simulated_seconds));
    }
    out.push_str(&format!(
        "{:>8} {:<22} {:>10} {:>10} {:>9} {:>10} {:>7} {:>9}\n",
        "J_solid", "variant", "substeps", "dt_min", "CG it", "press. it", "rigid", "wall s"
    ));
    for r in results {
        if r.ran {
            out.push_str(&format!(
                "{:>8.0e} {:<22} {:>10.0} {:>10.2e} {:>9} {:>10} {:>7} {:>9.2}\n",
                r.jump_solid, r.label, r.substeps, r.dt_min, r.cg_iterations, r.pressure_iterations, r.rigid_particles, r.wall_seconds
            ));
        } else {
            out.push_str(&format!(
                "{:>8.0e} {:<22} {:>10.2e} {:>10.2e}   not run: explicit dt would need that many steps\n",
                r.jump_solid, r.label, r.substeps, r.dt_min
            ));
        }
    }
    if let Some(ratio) = default_ratio(results) {
        out.push_str(&format!("wall time J_solid 1e6 / J_solid 10, default solver: {ratio:.2}\n"));
    }
    out
}

/// Wall time at J_solid = 1e6 over J_solid = 10 for the default solver (auto, rigid, DFSPH).
pub fn default_ratio(results: &[StiffResult]) -> Option<f64> {
    let default = |jump: f64| {
        results.iter().find(|r| {
            r.jump_solid == jump
                && matches!(r.variant.viscosity, ViscositySolver::Auto)
                && matches!(r.variant.rigid, RigidMode::Auto)
                && matches!(r.variant.pressure, PressureSolver::Dfsph)
        })
    };
    Some(default(1.0e6)?.wall_seconds / default(10.0)?.wall_seconds)
}
