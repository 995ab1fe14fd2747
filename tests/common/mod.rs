//! Shared helpers of the integration tests.
#![allow(dead_code)]

use viscomelt::Simulation;
use viscomelt::scene::{Scene, SceneSource, from_toml_str};

/// Parses a scene written in a test.
pub fn scene(text: &str) -> Scene {
    from_toml_str(text, SceneSource::default()).unwrap_or_else(|e| panic!("test scene: {e}"))
}

/// Sets up a simulation of a scene written in a test.
pub fn simulation(text: &str) -> Simulation {
    Simulation::new(&scene(text)).unwrap_or_else(|e| panic!("test simulation: {e}"))
}

/// Σ m v.
pub fn momentum(sim: &Simulation) -> glam::DVec3 {
    let p = sim.particles();
    (0..p.len()).map(|i| f64::from(p.mass[i]) * p.velocity[i].as_dvec3()).sum()
}

/// Σ m x × v about the origin.
pub fn angular_momentum(sim: &Simulation) -> glam::DVec3 {
    let p = sim.particles();
    (0..p.len()).map(|i| f64::from(p.mass[i]) * p.position[i].as_dvec3().cross(p.velocity[i].as_dvec3())).sum()
}

/// Mass-weighted centre.
pub fn centre_of_mass(sim: &Simulation) -> glam::DVec3 {
    let p = sim.particles();
    let mass: f64 = p.mass.iter().map(|&m| f64::from(m)).sum();
    (0..p.len()).map(|i| f64::from(p.mass[i]) * p.position[i].as_dvec3()).sum::<glam::DVec3>() / mass
}

/// Six standard deviations of the lattice volume error of a surface of `area` sampled at `spacing`, with
/// `symmetry` mirror images per cut cell: the model in the docs of `tests/mesh.rs`.
pub fn lattice_tolerance(area: f64, spacing: f64, symmetry: f64) -> f64 {
    let cut_cells = 3f64.sqrt() * area / (spacing * spacing);
    6.0 * spacing.powi(3) / 12f64.sqrt() * (symmetry * cut_cells).sqrt()
}
