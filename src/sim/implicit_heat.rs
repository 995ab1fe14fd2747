//! Implicit heat conduction: backward Euler on the Cleary–Monaghan operator of [`super::heat`],
//! solved matrix-free by Jacobi-preconditioned conjugate gradients, for scenes whose explicit
//! conduction limit would set the step (fine spacings, good conductors, a large
//! `thermal.time_scale`).
//!
//! With the heat capacities Cᵢ = mᵢ cᵢ(Tᵢ) lagged from the start of the step and the
//! conductances of [`super::heat`] (Gᵢⱼ = Gⱼᵢ between particles; gᵢ = Σᵦ Gᵢᵦ + h Aᵢ towards the
//! fixed-temperature colliders and the air, whose temperatures enter through
//! eᵢ = Σᵦ Gᵢᵦ T_wall + h Aᵢ T_air + Sᵢ Vᵢ), the heat flow into particle i at temperatures T is
//! qᵢ(T) = Σⱼ Gᵢⱼ (Tⱼ − Tᵢ) + eᵢ − gᵢ Tᵢ. A step of thermal length τ = dt · time_scale solves
//!
//!   C (T′ − T) = τ q(T′)   ⇔   (C + τ L) ΔT = τ q(T),   (L x)ᵢ = Σⱼ Gᵢⱼ (xᵢ − xⱼ) + gᵢ xᵢ.
//!
//! C + τ L is symmetric positive definite (CG applies) and an M-matrix (positive diagonal,
//! non-positive off-diagonal entries, diagonally dominant): T′ is a weighted mean of T and the
//! wall and air temperatures, so the maximum principle holds at any τ, to the CG tolerance.
//!
//! Heat is conserved to round-off, not just to the tolerance: the converged T* is turned into
//! the heat τ qᵢ(T*) that enters each particle, the flux form, whose pair terms cancel exactly, so
//! the heats sum to τ Σ (eᵢ − gᵢ T*ᵢ), the heat that crossed the boundary. Each is added to the
//! particle's enthalpy ([`super::material::Material::temperature_after`]): within one phase that
//! is ΔTᵢ = τ qᵢ(T*) / Cᵢ, which differs from the CG solution by the residual over Cᵢ; a particle
//! that crosses the solidus or liquidus pays the latent heat of what it crosses, which the lagged
//! Cᵢ alone would not (a large τ could carry a particle over the whole melting range for the heat
//! of a few kelvin).

use rayon::prelude::*;

use super::cg::{self, SolveReport};
use super::heat::{self, HeatTerms};
use super::view::{BoundaryView, FluidView};
use super::viscosity::PAIR_REGULARISATION;

/// CG stops at ‖r‖ ≤ TOLERANCE ‖τ q(T)‖: the temperature change is then right to about this
/// fraction of itself.
pub const TOLERANCE: f64 = 1e-10;

/// CG iteration cap per step (the Jacobi-preconditioned system needs about √(τ / τ_explicit)
/// iterations per decade of residual).
pub const MAX_ITERATIONS: u32 = 2000;

/// Working vectors of the solver, reused between steps.
#[derive(Debug, Default)]
pub struct HeatSolverScratch {
    /// Gᵢⱼ aligned with the fluid neighbour lists, W/K.
    pair_conductance: Vec<f64>,
    /// gᵢ, W/K.
    external_conductance: Vec<f64>,
    /// eᵢ, W.
    external_source: Vec<f64>,
    /// Cᵢ, J/K.
    capacity: Vec<f64>,
    /// Diagonal of C + τ L, J/K.
    diagonal: Vec<f64>,
    /// ΔT, K.
    change: Vec<f64>,
    vectors: cg::Vectors<f64>,
}

impl HeatSolverScratch {
    /// Bytes per particle: gᵢ, eᵢ, Cᵢ, the diagonal, ΔT and the four CG vectors ([`super::memory`]).
    pub const BYTES_PER_PARTICLE: usize = 5 * size_of::<f64>() + cg::Vectors::<f64>::BYTES_PER_ROW;
    /// Bytes per fluid pair: the conductance.
    pub const BYTES_PER_PAIR: usize = size_of::<f64>();
}

/// Fills Gᵢⱼ, gᵢ, eᵢ and Cᵢ from the positions, densities and start-of-step temperatures.
fn assemble(fluid: FluidView<'_>, boundary: BoundaryView<'_>, terms: HeatTerms<'_>, particle_spacing: f32, temperature: &[f64], scratch: &mut HeatSolverScratch) {
    let n = fluid.len();
    let kernel = fluid.kernel;
    let regularisation = PAIR_REGULARISATION * terms.smoothing_length_squared;
    scratch.pair_conductance.resize(fluid.neighbours.indices.len(), 0.0);
    for v in [&mut scratch.external_conductance, &mut scratch.external_source, &mut scratch.capacity] {
        v.resize(n, 0.0);
    }
    let harmonic = heat::harmonic_conductivities(terms.materials);
    let exchanges_with_air = terms.surface_transfer > 0.0;
    let mut rows = Vec::with_capacity(n);
    let mut rest = scratch.pair_conductance.as_mut_slice();
    for w in fluid.neighbours.offsets.windows(2) {
        let (row, tail) = rest.split_at_mut((w[1] - w[0]) as usize);
        rows.push(row);
        rest = tail;
    }
    rows.into_par_iter()
        .zip(scratch.external_conductance.par_iter_mut())
        .zip(scratch.external_source.par_iter_mut())
        .zip(scratch.capacity.par_iter_mut())
        .enumerate()
        .for_each(|(i, (((row, conductance_out), source_out), capacity))| {
            let xi = fluid.position[i];
            let material = &terms.materials[terms.material[i] as usize];
            let ki = material.properties.conductivity;
            let volume_i = f64::from(fluid.mass[i] / terms.density[i]);
            let harmonic = &harmonic[terms.material[i] as usize * terms.materials.len()..];
            let neighbours = fluid.neighbours.of(i);
            let mut colour = heat::ColourGradient::default();
            fluid.for_each_four(i, |k, count, offset, distance| {
                if exchanges_with_air {
                    colour.add_four(fluid, terms.density, &neighbours[k..k + count], offset, distance);
                }
                let shapes = heat::conduction_shapes(kernel, offset, distance, regularisation, terms.lattice_response);
                for (lane, &shape) in shapes.iter().enumerate().take(count) {
                    let j = neighbours[k + lane] as usize;
                    let volume_j = f64::from(fluid.mass[j] / terms.density[j]);
                    row[k + lane] = heat::pair_conductance(volume_i, volume_j, harmonic[terms.material[j] as usize], shape);
                }
            });
            let (mut conductance, mut source) = (0.0f64, 0.0f64);
            for &b in boundary.neighbours.of(i) {
                let b = b as usize;
                let Some(wall_temperature) = terms.collider_temperature[boundary.collider[b] as usize] else { continue };
                let shape = heat::conduction_shape(kernel, fluid.wall_offset(xi, boundary.position[b]), regularisation, terms.lattice_response);
                let g = heat::collider_conductance(volume_i, f64::from(boundary.volume[b]), ki, shape);
                conductance += g;
                source += g * wall_temperature;
            }
            if exchanges_with_air {
                let area = f64::from(colour.exposed_area(i, fluid, boundary, terms.density, particle_spacing, terms.area_calibration));
                conductance += terms.surface_transfer * area;
                source += terms.surface_transfer * area * terms.ambient;
            }
            if let Some(&power_density) = terms.source_power_density.get(i) {
                source += power_density * f64::from(fluid.mass[i]) / f64::from(fluid.rest_density[i]);
            }
            *conductance_out = conductance;
            *source_out = source;
            *capacity = f64::from(fluid.mass[i]) * material.apparent_specific_heat(temperature[i]);
        });
}

/// qᵢ(T) = Σⱼ Gᵢⱼ (Tⱼ − Tᵢ) + eᵢ − gᵢ Tᵢ for every particle, W, into `out`.
fn heat_flow(fluid: FluidView<'_>, scratch: &HeatSolverScratch, temperature: &[f64], out: &mut [f64]) {
    let HeatSolverScratch { pair_conductance, external_conductance, external_source, .. } = scratch;
    out.par_iter_mut().enumerate().for_each(|(i, q)| {
        let start = fluid.neighbours.offsets[i] as usize;
        let ti = temperature[i];
        let internal: f64 = fluid.neighbours.of(i).iter().enumerate().map(|(k, &j)| pair_conductance[start + k] * (temperature[j as usize] - ti)).sum();
        *q = internal + external_source[i] - external_conductance[i] * ti;
    });
}

/// C + τ L with its diagonal as the preconditioner (Jacobi): the system [`solve`] hands to
/// [`cg::solve`], in the unweighted product.
struct HeatSystem<'a> {
    fluid: FluidView<'a>,
    pair_conductance: &'a [f64],
    external_conductance: &'a [f64],
    capacity: &'a [f64],
    diagonal: &'a [f64],
    thermal_dt: f64,
}

impl cg::Operator for HeatSystem<'_> {
    type Element = f64;

    /// ((C + τ L) x)ᵢ for every particle, into `out`.
    fn apply(&self, x: &[f64], out: &mut [f64]) {
        let HeatSystem { fluid, pair_conductance, external_conductance, capacity, thermal_dt, .. } = *self;
        out.par_iter_mut().enumerate().for_each(|(i, o)| {
            let start = fluid.neighbours.offsets[i] as usize;
            let xi = x[i];
            let laplacian: f64 = fluid.neighbours.of(i).iter().enumerate().map(|(k, &j)| pair_conductance[start + k] * (xi - x[j as usize])).sum();
            *o = capacity[i] * xi + thermal_dt * (laplacian + external_conductance[i] * xi);
        });
    }

    fn precondition(&self, i: usize, residual: f64) -> f64 {
        residual / self.diagonal[i]
    }

    fn weight(&self, _: usize) -> f64 {
        1.0
    }
}

/// The size of one implicit heat step.
#[derive(Debug, Clone, Copy)]
pub struct HeatStep {
    /// Particle spacing, m.
    pub particle_spacing: f32,
    /// Thermal length of the step, dt · time_scale, s.
    pub thermal_dt: f64,
}

/// Advances `temperature` by one backward-Euler step of thermal length `step.thermal_dt`
/// (= dt · time_scale, s).
///
/// Reads the fluid and boundary views (start-of-step positions and neighbour lists), `terms`
/// and `temperature`; writes `temperature` and `external_power` (W gained from colliders, air
/// and sources at the new temperatures, for the energy balance).
pub fn solve(
    fluid: FluidView<'_>,
    boundary: BoundaryView<'_>,
    terms: HeatTerms<'_>,
    step: HeatStep,
    temperature: &mut [f64],
    external_power: &mut Vec<f64>,
    scratch: &mut HeatSolverScratch,
) -> SolveReport {
    let HeatStep { particle_spacing, thermal_dt } = step;
    let n = fluid.len();
    assemble(fluid, boundary, terms, particle_spacing, temperature, scratch);
    scratch.diagonal.resize(n, 0.0);
    scratch.change.resize(n, 0.0);
    scratch.vectors.resize(n);
    external_power.resize(n, 0.0);
    {
        let HeatSolverScratch { pair_conductance, external_conductance, capacity, diagonal, .. } = &mut *scratch;
        diagonal.par_iter_mut().enumerate().for_each(|(i, d)| {
            let start = fluid.neighbours.offsets[i] as usize;
            let end = fluid.neighbours.offsets[i + 1] as usize;
            *d = capacity[i] + thermal_dt * (pair_conductance[start..end].iter().sum::<f64>() + external_conductance[i]);
        });
    }
    // Right-hand side τ q(T), in the residual (that of the initial guess ΔT = 0).
    let mut flow = std::mem::take(&mut scratch.vectors.residual);
    heat_flow(fluid, scratch, temperature, &mut flow);
    flow.par_iter_mut().for_each(|q| *q *= thermal_dt);
    scratch.vectors.residual = flow;
    let HeatSolverScratch { pair_conductance, external_conductance, capacity, diagonal, change, vectors, .. } = &mut *scratch;
    change.fill(0.0);
    let system = HeatSystem { fluid, pair_conductance, external_conductance, capacity, diagonal, thermal_dt };
    let report = cg::solve(&system, cg::Stop { tolerance: TOLERANCE, max_iterations: MAX_ITERATIONS, rhs_norm: None }, change, vectors);
    // The flux form at T* = T + ΔT (see the module doc): the product vector holds T*, the
    // residual q(T*).
    let mut t_star = std::mem::take(&mut vectors.product);
    t_star.par_iter_mut().zip(temperature.par_iter()).zip(change.par_iter()).for_each(|((t_star, t), dt)| *t_star = t + dt);
    let mut flow = std::mem::take(&mut vectors.residual);
    heat_flow(fluid, scratch, &t_star, &mut flow);
    let (external_conductance, external_source) = (&scratch.external_conductance, &scratch.external_source);
    temperature.par_iter_mut().zip(external_power.par_iter_mut()).enumerate().for_each(|(i, (t, power))| {
        // In enthalpy: τ qᵢ(T*) J enter particle i (its latent heat included when it crosses the
        // solidus or liquidus); within one phase this is T + τ qᵢ(T*) / Cᵢ.
        let material = &terms.materials[terms.material[i] as usize];
        *t = material.temperature_after(*t, thermal_dt * flow[i] / f64::from(fluid.mass[i]));
        *power = external_source[i] - external_conductance[i] * t_star[i];
    });
    scratch.vectors.product = t_star;
    scratch.vectors.residual = flow;
    report
}
