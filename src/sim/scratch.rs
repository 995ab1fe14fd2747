//! Per-step working memory, kept apart from the particle state and reused between steps.

use glam::Vec3;

use super::dfsph::DfsphScratch;
use super::rigid::RigidClusters;

/// Everything a step computes and throws away; resized, never reallocated, when the particle
/// count is unchanged.
#[derive(Debug, Default)]
pub struct Scratch {
    /// SPH density, kg/m³.
    pub density: Vec<f32>,
    /// Pressure, Pa.
    pub pressure: Vec<f32>,
    /// Strain rate γ̇ = sqrt(½ D:D), 1/s (non-Newtonian scenes only).
    pub strain_rate: Vec<f32>,
    /// Local rotation rate ½ ∇×v of each particle, rad/s (the `Strain` viscous operator).
    pub rotation: Vec<glam::Vec3>,
    /// Rigid or held particles: the rows the viscosity solve takes as given.
    pub fixed_rows: Vec<bool>,
    /// Displacements of coincident particles ([`super::coincident::displacements`]), m.
    pub displacement: Vec<glam::Vec3>,
    /// Dynamic viscosity, Pa·s.
    pub viscosity: Vec<f32>,
    /// Acceleration from every explicit force, m/s².
    pub acceleration: Vec<Vec3>,
    /// Viscous acceleration at the step's start velocities, m/s²: added to `acceleration` when
    /// viscosity is explicit; its diagonal weights decide `auto` either way.
    pub explicit_viscous: Vec<Vec3>,
    /// dT/dt on the thermal clock, K/s (heat scenes only).
    pub heat_rate: Vec<f64>,
    /// Power exchanged with the surroundings per particle, W (heat scenes only).
    pub external_power: Vec<f64>,
    /// CG vectors and conductances of the implicit heat solve.
    pub heat_solver: super::implicit_heat::HeatSolverScratch,
    /// Velocity change per second from the implicit viscosity solve of the last step (its
    /// warm start).
    pub viscous_acceleration: Vec<Vec3>,
    /// Velocity after the explicit forces, the implicit solve's right-hand side.
    pub predicted_velocity: Vec<Vec3>,
    /// CG vectors.
    pub viscosity_solver: super::implicit_viscosity::ViscositySolverScratch,
    /// DFSPH pair gradients, factors and κ.
    pub dfsph: DfsphScratch,
    /// This step's rigid clusters.
    pub rigid: RigidClusters,
    /// State at the start of the step, to redo it with a smaller dt.
    pub saved_position: Vec<Vec3>,
    /// Velocities at the start of the step.
    pub saved_velocity: Vec<Vec3>,
    /// Temperatures at the start of the step.
    pub saved_temperature: Vec<f64>,
}

impl Scratch {
    /// Bytes per particle of the scratch arrays (for memory estimates), not counting the
    /// neighbour lists (≈ 4 bytes per pair, about 40 pairs per particle).
    pub const fn bytes_per_particle() -> usize {
        3 * 4 + 12 + 8 + 8 + 2 * 12 + 8 + 16 + 45 * 4
    }
}
