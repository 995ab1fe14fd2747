//! Per-step working memory, kept apart from the particle state and reused between steps.

use glam::Vec3;

use super::dfsph::DfsphScratch;
use super::implicit_heat::HeatSolverScratch;
use super::implicit_viscosity::ViscositySolverScratch;
use super::memory::Methods;
use super::rigid::RigidClusters;

/// Everything a step computes and throws away; resized, never reallocated, when the particle
/// count is unchanged.
#[derive(Debug, Default)]
pub struct Scratch {
    /// SPH density, kg/m³.
    pub density: Vec<f32>,
    /// Pressure, Pa.
    pub pressure: Vec<f32>,
    /// Pressure of each boundary particle (WCSPH, [`super::pressure::boundary_pressure`]), Pa.
    pub boundary_pressure: Vec<f32>,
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
    /// Bytes per particle of the arrays above that `methods` fill, the solvers' working vectors
    /// included ([`super::memory`]). `displacement` (only after coincident particles) and
    /// `fixed_rows` (only with held particles) are left out.
    pub fn bytes_per_particle(methods: &Methods) -> usize {
        let (scalar, vector, double) = (size_of::<f32>(), size_of::<Vec3>(), size_of::<f64>());
        // density, pressure, viscosity; acceleration, explicit_viscous; saved_position, saved_velocity.
        let mut bytes = 3 * scalar + 2 * vector + 2 * vector;
        if methods.strain_rate {
            bytes += scalar + vector;
        }
        if methods.temperature {
            bytes += double;
        }
        if methods.heat {
            bytes += 2 * double;
        }
        if methods.implicit_heat {
            bytes += HeatSolverScratch::BYTES_PER_PARTICLE;
        }
        if methods.implicit_viscosity {
            // viscous_acceleration, predicted_velocity.
            bytes += 2 * vector + ViscositySolverScratch::BYTES_PER_PARTICLE;
        }
        if methods.dfsph {
            bytes += DfsphScratch::BYTES_PER_PARTICLE;
        }
        if methods.rigid {
            bytes += RigidClusters::BYTES_PER_PARTICLE;
        }
        bytes
    }

    /// Bytes per fluid pair of the solvers' pair arrays that `methods` fill.
    pub fn bytes_per_pair(methods: &Methods) -> usize {
        let mut bytes = 0;
        if methods.dfsph {
            bytes += DfsphScratch::BYTES_PER_PAIR;
        }
        if methods.implicit_viscosity {
            bytes += ViscositySolverScratch::BYTES_PER_PAIR;
        }
        if methods.implicit_heat {
            bytes += HeatSolverScratch::BYTES_PER_PAIR;
        }
        bytes
    }

    /// Bytes per fluid–boundary pair of the solvers' pair arrays that `methods` fill.
    pub fn bytes_per_wall_pair(methods: &Methods) -> usize {
        let mut bytes = 0;
        if methods.dfsph {
            bytes += DfsphScratch::BYTES_PER_WALL_PAIR;
        }
        if methods.implicit_viscosity {
            bytes += ViscositySolverScratch::BYTES_PER_WALL_PAIR;
        }
        bytes
    }
}
