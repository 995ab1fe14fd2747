//! Per-frame statistics and per-stage wall time: every run reports its own error indicators
//! beside its run time (DESIGN.md §5).

use serde::Serialize;

/// The stages of a step, in the order they run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Grid and neighbour lists.
    Neighbours,
    /// SPH density.
    Density,
    /// Velocity gradient and strain rate.
    StrainRate,
    /// GNF viscosity of every particle.
    Rheology,
    /// WCSPH equation of state, or the DFSPH divergence and density solves.
    Pressure,
    /// Pressure, viscous and body forces.
    Forces,
    /// Implicit viscosity (conjugate gradient).
    ViscositySolve,
    /// Frozen clusters and their rigid projection.
    Rigid,
    /// Conduction, exchange and sources.
    Heat,
    /// Time integration and the state guard.
    Integrate,
    /// Writing outputs.
    Export,
}

impl Stage {
    /// Every stage, in order.
    pub const ALL: [Stage; 11] = [
        Stage::Neighbours,
        Stage::Density,
        Stage::StrainRate,
        Stage::Rheology,
        Stage::Pressure,
        Stage::Forces,
        Stage::ViscositySolve,
        Stage::Rigid,
        Stage::Heat,
        Stage::Integrate,
        Stage::Export,
    ];

    /// Human-readable name.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Neighbours => "neighbours",
            Stage::Density => "density",
            Stage::StrainRate => "strain rate",
            Stage::Rheology => "rheology",
            Stage::Pressure => "pressure",
            Stage::Forces => "forces",
            Stage::ViscositySolve => "viscosity CG",
            Stage::Rigid => "rigid",
            Stage::Heat => "heat",
            Stage::Integrate => "integrate",
            Stage::Export => "export",
        }
    }
}

/// Seconds spent in each stage; `None` for a stage the scene does not run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StageTimes {
    /// Indexed like [`Stage::ALL`].
    pub seconds: [Option<f64>; 11],
}

impl StageTimes {
    /// Adds `seconds` to `stage`.
    pub fn add(&mut self, stage: Stage, seconds: f64) {
        let slot = &mut self.seconds[stage as usize];
        *slot = Some(slot.unwrap_or(0.0) + seconds);
    }

    /// Marks a stage as running (so it is listed with 0 s rather than `off`).
    pub fn enable(&mut self, stage: Stage) {
        self.seconds[stage as usize].get_or_insert(0.0);
    }

    /// Seconds in `stage`, `None` if it is off.
    pub fn get(&self, stage: Stage) -> Option<f64> {
        self.seconds[stage as usize]
    }

    /// Sum of all stages.
    pub fn total(&self) -> f64 {
        self.seconds.iter().flatten().sum()
    }

    /// Adds another set of times.
    pub fn accumulate(&mut self, other: &StageTimes) {
        for stage in Stage::ALL {
            if let Some(s) = other.get(stage) {
                self.add(stage, s);
            }
        }
    }

    /// One line per stage: seconds and share of the total, or `off`.
    pub fn summary(&self) -> String {
        let total = self.total().max(f64::MIN_POSITIVE);
        Stage::ALL
            .iter()
            .map(|&stage| match self.get(stage) {
                Some(s) => format!("  {:<12} {:>9.3} s {:>5.1} %", stage.name(), s, 100.0 * s / total),
                None => format!("  {:<12}       off", stage.name()),
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// What happened during one frame.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FrameStats {
    /// Frame number (1-based; frame f is at t = (f − 1)/fps).
    pub frame: u32,
    /// Simulated time at the end of the frame, s.
    pub time: f64,
    /// Steps taken.
    pub substeps: u32,
    /// Conjugate-gradient iterations of the implicit viscosity solves.
    pub cg_iterations: u32,
    /// Conjugate-gradient iterations of the implicit heat solves.
    pub heat_iterations: u32,
    /// DFSPH constant-density iterations.
    pub pressure_iterations: u32,
    /// DFSPH divergence iterations.
    pub divergence_iterations: u32,
    /// Largest mean compression a DFSPH density solve ended with during the frame (its
    /// tolerance bounds it unless the iteration cap was hit).
    pub density_solve_error: f64,
    /// Particles moving rigidly at the frame's last step.
    pub rigid_particles: usize,
    /// Rigid clusters at the frame's last step.
    pub rigid_clusters: usize,
    /// Steps redone with a smaller dt.
    pub retries: u32,
    /// Smallest and largest dt, s.
    pub dt_min: f64,
    /// Largest dt, s.
    pub dt_max: f64,
    /// Largest particle speed at the end of the frame, m/s.
    pub max_speed: f64,
    /// ½ Σ m |v|², J.
    pub kinetic_energy: f64,
    /// −Σ m g·x, J.
    pub potential_energy: f64,
    /// Σ m (c T + L u(T)), J (0 without a temperature field).
    pub thermal_energy: f64,
    /// Mass-weighted mean melt fraction.
    pub melted_fraction: f64,
    /// Mean of max(0, ρ/ρ0 − 1) over the particles (compression), at the frame's last step.
    pub density_error_mean: f64,
    /// Largest ρ/ρ0 − 1.
    pub density_error_max: f64,
    /// Heat that entered from colliders, air and sources since the start, J.
    pub heat_in: f64,
    /// (thermal energy − initial thermal energy) − heat_in, J: zero for exact conservation.
    pub energy_balance_residual: f64,
    /// Wall time of the frame, s.
    pub wall_seconds: f64,
    /// Wall time per stage during the frame.
    pub stages: StageTimes,
}
