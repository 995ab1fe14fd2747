//! The pressure and the implicit viscosity of one DFSPH step, solved as one system.
//!
//! The constant-density solve (Bender & Koschier 2017, Algorithm 3) and the implicit viscosity
//! solve (Weiler et al. 2018) each correct the velocity of the step: one so the density stays at
//! rest, the other so the viscous stress balances. Run one after the other, each leaves the other's
//! condition broken. With the pressure last, its push is never met by the viscous stress of that
//! step, and a yield-stress material creeps by one pressure impulse a step: a τ0 = 50 Pa slump
//! under gravity kept flowing past s' = 0.7, where WCSPH (whose pressure force comes before the
//! viscous solve) stops at s' ≈ 0.49 (issue 11). With the viscosity last, the viscous solve moves
//! particles into each other and into the walls: a density error of tens of percent.
//!
//! The step's velocity must satisfy both at once, v = v* + Δv_p(v) + dt a_v(v): the discrete
//! Stokes step that Larionov, Batty & Bridson 2017 ("Variational Stokes", SIGGRAPH) solve as one
//! system. [`solve`] reaches it by block Gauss–Seidel on the two blocks: each pass solves the
//! density with the viscous change of the pass before in place, then the viscosity from v* plus that
//! pressure change, so the pressure push meets the yield stress inside the step. The viscosity solve
//! is warm-started from the last viscous change, so the second pass costs a few CG iterations.

use glam::Vec3;
use rayon::prelude::*;

use super::dfsph::{self, DensityStep, DfsphScratch, PressureControl};
use super::implicit_viscosity::{self, SolveControl, ViscositySolverScratch};
use super::rigid::RigidClusters;
use super::stats::{Stage, StageTimes};
use super::view::{BoundaryView, FluidView};
use super::viscosity::ViscousTerms;

/// Block Gauss–Seidel passes per step. Measured on the issue 11 slump (J = 1e4, 18 particles
/// across): 1 pass (pressure, then viscosity) leaves a maximum density error of 27 %; 2 passes
/// 0.6 % (mean 0.01 %) with the slump at rest at s' = 0.508; 3 passes 0.19 % and s' = 0.508.
pub const PASSES: usize = 2;

/// The state and the controls of one coupled solve.
#[derive(Clone, Copy)]
pub struct CoupledStep<'a> {
    /// Densities at the start of the step, kg/m³.
    pub density: &'a [f32],
    /// The rigid clusters the density solve projects onto their rigid motion.
    pub rigid: &'a RigidClusters,
    /// Particles whose velocity the caller prescribes (empty: none).
    pub held: &'a [bool],
    /// The viscous operator's terms (η lagged, the rows held fixed).
    pub terms: ViscousTerms<'a>,
    /// The density solve's stopping rules.
    pub pressure_control: PressureControl,
    /// The viscosity solve's step and stopping rule.
    pub viscosity_control: SolveControl,
}

/// Working memory of the coupled solve and the viscous solve it shares with WCSPH.
#[derive(Debug, Default)]
pub struct CouplingScratch {
    /// v*: the velocity after the explicit forces, m/s.
    pub start_velocity: Vec<Vec3>,
    /// The velocity a density solve started from, m/s.
    pub before_pressure: Vec<Vec3>,
}

impl CouplingScratch {
    /// Bytes per particle ([`super::memory`]).
    pub const BYTES_PER_PARTICLE: usize = 2 * size_of::<Vec3>();
}

/// The mutable state a step's solves write.
pub struct SolveState<'a> {
    /// Pressure the density solve applied, Pa.
    pub pressure: &'a mut Vec<f32>,
    /// The last viscous velocity change per second (the viscous solve's warm start), m/s².
    pub viscous_acceleration: &'a mut Vec<Vec3>,
    /// The viscous solve's right-hand side, m/s.
    pub predicted_velocity: &'a mut Vec<Vec3>,
    /// The density solve's working memory.
    pub dfsph: &'a mut DfsphScratch,
    /// The CG's working memory.
    pub viscosity_solver: &'a mut ViscositySolverScratch,
    /// This module's working memory.
    pub coupling: &'a mut CouplingScratch,
    /// Wall time per stage.
    pub times: &'a mut StageTimes,
}

/// What a coupled solve did.
#[derive(Debug, Clone, Copy, Default)]
pub struct CoupledReport {
    /// Jacobi iterations of the density solves.
    pub pressure_iterations: u32,
    /// CG iterations of the viscosity solves.
    pub cg_iterations: u32,
    /// The last density solve's mean error.
    pub density_error: f32,
}

/// The coupled pressure–viscosity solve (module docs): [`PASSES`] passes of the density solve
/// on v* + dt a_v, then the viscosity solve from v* + Δv_p.
///
/// Reads `fluid`, `boundary`, `step`; `velocity` is v* on entry and the step's velocity on
/// return; writes every field of `state`.
pub fn solve(fluid: FluidView<'_>, boundary: BoundaryView<'_>, step: CoupledStep<'_>, velocity: &mut [Vec3], state: SolveState<'_>) -> CoupledReport {
    let CoupledStep { density, rigid, held, terms, pressure_control, viscosity_control } = step;
    let SolveState { pressure, viscous_acceleration, predicted_velocity, dfsph, viscosity_solver, coupling, times } = state;
    let dt = viscosity_control.dt;
    let mut report = CoupledReport::default();
    copy_into(&mut coupling.start_velocity, velocity);
    viscous_acceleration.resize(velocity.len(), Vec3::ZERO);
    for _ in 0..PASSES {
        let start_velocity = &coupling.start_velocity;
        velocity.par_iter_mut().enumerate().for_each(|(i, v)| {
            *v = if terms.is_rigid(i) { start_velocity[i] } else { start_velocity[i] + dt * viscous_acceleration[i] };
        });
        copy_into(&mut coupling.before_pressure, velocity);
        let density_step = DensityStep { density, rigid, dt, control: pressure_control };
        let pressure_report = times.time(Stage::Pressure, || dfsph::solve_density(fluid, boundary, density_step, velocity, pressure, dfsph));
        report.pressure_iterations += pressure_report.iterations;
        report.density_error = pressure_report.error;
        let before = &coupling.before_pressure;
        // Held rows keep their prescribed velocity; rigid rows keep the pressure's push.
        velocity.par_iter_mut().enumerate().for_each(|(i, v)| {
            *v = if held.get(i).copied().unwrap_or(false) { start_velocity[i] } else { start_velocity[i] + (*v - before[i]) };
        });
        let viscous = times.time(Stage::ViscositySolve, || {
            let state = ViscousState { viscous_acceleration: &mut *viscous_acceleration, predicted_velocity: &mut *predicted_velocity, solver: &mut *viscosity_solver };
            solve_viscosity(fluid, boundary, terms, viscosity_control, velocity, state)
        });
        report.cg_iterations += viscous.iterations;
    }
    report
}

/// The working memory of [`solve_viscosity`].
pub struct ViscousState<'a> {
    /// The last viscous velocity change per second (the warm start), m/s²; this solve's on return.
    pub viscous_acceleration: &'a mut Vec<Vec3>,
    /// The right-hand side, m/s.
    pub predicted_velocity: &'a mut Vec<Vec3>,
    /// The CG's working memory.
    pub solver: &'a mut ViscositySolverScratch,
}

/// One implicit viscosity solve (Weiler et al. 2018): (I − dt A) v = `velocity` (on entry),
/// warm-started from v + dt times the last viscous change.
///
/// Reads `fluid`, `boundary`, `terms`, `control`; writes `velocity` and every field of `state`.
pub fn solve_viscosity(
    fluid: FluidView<'_>,
    boundary: BoundaryView<'_>,
    terms: ViscousTerms<'_>,
    control: SolveControl,
    velocity: &mut [Vec3],
    state: ViscousState<'_>,
) -> implicit_viscosity::SolveReport {
    let ViscousState { viscous_acceleration, predicted_velocity, solver } = state;
    let dt = control.dt;
    copy_into(predicted_velocity, velocity);
    viscous_acceleration.resize(velocity.len(), Vec3::ZERO);
    velocity.par_iter_mut().zip(viscous_acceleration.par_iter()).enumerate().for_each(|(i, (v, previous))| {
        if !terms.is_rigid(i) {
            *v += dt * *previous;
        }
    });
    let report = implicit_viscosity::solve(fluid, boundary, terms, control, predicted_velocity, velocity, solver);
    viscous_acceleration.par_iter_mut().enumerate().for_each(|(i, a)| *a = (velocity[i] - predicted_velocity[i]) / dt);
    report
}

/// `target` = `source`, keeping the vector's allocation.
fn copy_into(target: &mut Vec<Vec3>, source: &[Vec3]) {
    target.clear();
    target.extend_from_slice(source);
}
