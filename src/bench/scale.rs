//! `viscomelt bench --scale`: the cost per particle-step from about 10k to 1M particles (issue 12
//! part 4). The scene is issue 12's wax block: a 10 cm cube of paraffin wax on the ground, 20 °C at
//! the bottom to 95 °C at the top (its top third above the liquidus), sampled ever finer (n³
//! particles, spacing 10 cm / n), so the physics stays the same and only the resolution changes.
//! Each size runs two warm-up steps and then the measured ones.

use serde::Serialize;

use super::process::{self, PeakMemory};
use crate::Error;
use crate::scene::{self, SceneSource};
use crate::sim::Simulation;

/// Particles per cube edge of the sweep: 10,648 … 1,000,000 particles.
pub const EDGES: [u32; 5] = [22, 32, 46, 68, 100];

/// One size of the sweep.
#[derive(Debug, Clone, Serialize)]
pub struct ScaleResult {
    /// Particles per cube edge.
    pub edge: u32,
    /// Particle spacing, m.
    pub particle_spacing: f64,
    /// The measured steps, with the stage breakdown.
    pub steps: super::BenchResult,
    /// Wall time per particle per step, ns.
    pub ns_per_particle_step: f64,
    /// Peak resident memory over set-up and the steps.
    pub memory: PeakMemory,
    /// Peak resident bytes per particle.
    pub bytes_per_particle: f64,
}

/// The wax block at `edge`³ particles.
pub fn wax_block(edge: u32) -> Result<scene::Scene, Error> {
    let spacing = 0.1 / f64::from(edge);
    let text = format!(
        r#"
[scene]
particle_spacing = {spacing}
frames = 2
[[material]]
name = "wax"
preset = "paraffin_wax"
[[object]]
name = "block"
material = "wax"
primitive = {{ box = {{ min = [-0.05, -0.05, 0.0], max = [0.05, 0.05, 0.1] }} }}
temperature = {{ gradient = {{ axis = "Z", from = 20.0, to = 95.0 }} }}
[[collider]]
ground = {{ height = 0.0 }}
[thermal]
ambient = 20.0
"#
    );
    Ok(scene::from_toml_str(&text, SceneSource { file: Some(format!("<bench wax block {edge}^3>").into()) })?)
}

/// Runs the sweep, `steps` measured steps per size.
pub fn run(steps: u32) -> Result<Vec<ScaleResult>, Error> {
    EDGES
        .iter()
        .map(|&edge| {
            let scene = wax_block(edge)?;
            let memory = process::start();
            let mut simulation = Simulation::new(&scene)?;
            let measured = super::measure(&format!("wax_block_{edge}^3"), &mut simulation, steps)?;
            let memory = memory.finish();
            let particles = measured.particles;
            Ok(ScaleResult {
                edge,
                particle_spacing: scene.scene.particle_spacing,
                ns_per_particle_step: 1.0e9 / measured.particle_steps_per_second,
                steps: measured,
                bytes_per_particle: memory.bytes_per_particle(particles),
                memory,
            })
        })
        .collect()
}

/// The sweep as a table, with each size's cost relative to the smallest.
pub fn table(results: &[ScaleResult]) -> String {
    let mut out = String::from("scale: wax block on the ground (20-95 C), cost per particle-step\n");
    out.push_str(&format!(
        "{:>6} {:>9} {:>10} {:>6} {:>10} {:>12} {:>8} {:>9}\n",
        "edge", "particles", "spacing mm", "steps", "ms/step", "ns/part-step", "ratio", "B/part"
    ));
    let first = results.first().map_or(1.0, |r| r.ns_per_particle_step);
    for r in results {
        out.push_str(&format!(
            "{:>6} {:>9} {:>10.3} {:>6} {:>10.1} {:>12.1} {:>8.2} {:>9.0}\n",
            r.edge,
            r.steps.particles,
            1000.0 * r.particle_spacing,
            r.steps.steps,
            r.steps.ms_per_step,
            r.ns_per_particle_step,
            r.ns_per_particle_step / first,
            r.bytes_per_particle
        ));
        let stages: Vec<String> = r
            .steps
            .stage_ms_per_step
            .iter()
            .map(|(name, ms)| match ms {
                Some(ms) => format!("{name} {ms:.1}"),
                None => format!("{name} off"),
            })
            .collect();
        out.push_str(&format!("    ms/step by stage: {}\n", stages.join(", ")));
        out.push_str(&format!("    {}\n", r.steps.iterations_line()));
    }
    out
}
