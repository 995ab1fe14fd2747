//! Implicit viscosity: backward Euler on the Weiler et al. 2018 operator, solved matrix-free by
//! preconditioned conjugate gradients.
//!
//! With the viscous acceleration a = A v (A from [`super::viscosity::viscous_acceleration`],
//! η lagged from the start of the step), the step solves (M − dt M A) v′ = M v*, where v* is the
//! velocity after the other forces and M the masses. M A is symmetric negative semi-definite
//! (the pair coefficients mᵢ kᵢⱼ are symmetric), so the system is symmetric positive definite
//! and CG applies (Weiler et al. 2018, §4). The preconditioner is the inverse of the 3 × 3
//! diagonal blocks (block Jacobi); the initial guess is v* plus the previous step's viscous
//! velocity change (warm start).

use glam::{Mat3, Vec3};
use rayon::prelude::*;

use super::view::{BoundaryView, FluidView};
use super::viscosity::{self, LAPLACIAN_FACTOR, PAIR_REGULARISATION, ViscousTerms};

/// Working vectors of the solver, reused between steps.
#[derive(Debug, Default)]
pub struct ViscositySolverScratch {
    residual: Vec<Vec3>,
    direction: Vec<Vec3>,
    preconditioned: Vec<Vec3>,
    product: Vec<Vec3>,
    block_inverse: Vec<Mat3>,
}

/// The outcome of one solve.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolveReport {
    /// CG iterations taken.
    pub iterations: u32,
    /// Final ‖r‖/‖b‖ (mass-weighted).
    pub relative_residual: f64,
}

/// The 3 × 3 diagonal block of (I − dt A) for particle `i`: I + dt Σⱼ |kᵢⱼ gᵢⱼ| xᵢⱼ xᵢⱼᵀ.
fn diagonal_block(i: usize, fluid: FluidView<'_>, boundary: BoundaryView<'_>, terms: ViscousTerms<'_>, dt: f32) -> Mat3 {
    let kernel = fluid.kernel;
    let regularisation = PAIR_REGULARISATION * terms.smoothing_length_squared;
    let xi = fluid.position[i];
    let eta_i = terms.viscosity[i];
    let scale = LAPLACIAN_FACTOR / terms.density[i];
    let mut block = Mat3::IDENTITY;
    let mut add = |offset: Vec3, coefficient: f32| {
        let distance_squared = offset.length_squared();
        let distance = distance_squared.sqrt();
        if distance <= 0.0 {
            return;
        }
        let slope = -kernel.derivative(distance) / distance;
        let w = dt * coefficient * slope / (distance_squared + regularisation);
        block += Mat3::from_cols(offset * (w * offset.x), offset * (w * offset.y), offset * (w * offset.z));
    };
    for &j in fluid.neighbours.of(i) {
        let j = j as usize;
        let eta = viscosity::pair_mean(eta_i, terms.viscosity[j]);
        add(xi - fluid.position[j], scale * fluid.mass[j] / terms.density[j] * eta);
    }
    for &b in boundary.neighbours.of(i) {
        let b = b as usize;
        let friction = terms.friction[boundary.collider[b] as usize];
        if friction > 0.0 {
            add(xi - boundary.position[b], scale * boundary.volume[b] * friction * eta_i);
        }
    }
    block
}

/// (v − dt A v)ᵢ for every particle, into `out`.
fn apply(fluid: FluidView<'_>, boundary: BoundaryView<'_>, terms: ViscousTerms<'_>, dt: f32, v: &[Vec3], out: &mut [Vec3]) {
    out.par_iter_mut().enumerate().for_each(|(i, o)| {
        let (a, _) = viscosity::viscous_acceleration(i, fluid, boundary, terms, v);
        *o = v[i] - dt * a;
    });
}

/// Mass-weighted dot product Σ mᵢ aᵢ·bᵢ in f64.
fn dot(mass: &[f32], a: &[Vec3], b: &[Vec3]) -> f64 {
    (0..a.len()).into_par_iter().map(|i| f64::from(mass[i]) * f64::from(a[i].dot(b[i]))).sum()
}

/// Step size and stopping rule of a solve.
#[derive(Debug, Clone, Copy)]
pub struct SolveControl {
    /// Step, s.
    pub dt: f32,
    /// Stop at ‖r‖ ≤ tolerance ‖b‖ (mass-weighted norms).
    pub tolerance: f64,
    /// Iteration cap.
    pub max_iterations: u32,
}

/// Solves (I − dt A) v = `rhs` for v, starting from `velocity` (the warm start) and writing
/// the solution into it.
///
/// Reads the fluid and boundary views, `terms` (η lagged), `rhs` (v* = v + dt · other
/// accelerations); writes `velocity`.
pub fn solve(
    fluid: FluidView<'_>,
    boundary: BoundaryView<'_>,
    terms: ViscousTerms<'_>,
    control: SolveControl,
    rhs: &[Vec3],
    velocity: &mut [Vec3],
    scratch: &mut ViscositySolverScratch,
) -> SolveReport {
    let SolveControl { dt, tolerance, max_iterations } = control;
    let n = rhs.len();
    let ViscositySolverScratch { residual, direction, preconditioned, product, block_inverse } = scratch;
    for v in [&mut *residual, &mut *direction, &mut *preconditioned, &mut *product] {
        v.resize(n, Vec3::ZERO);
    }
    block_inverse.resize(n, Mat3::IDENTITY);
    block_inverse.par_iter_mut().enumerate().for_each(|(i, m)| *m = diagonal_block(i, fluid, boundary, terms, dt).inverse());
    let mass = fluid.mass;
    let rhs_norm = dot(mass, rhs, rhs).sqrt();
    if rhs_norm == 0.0 {
        velocity.fill(Vec3::ZERO);
        return SolveReport::default();
    }
    apply(fluid, boundary, terms, dt, velocity, product);
    residual.par_iter_mut().enumerate().for_each(|(i, r)| *r = rhs[i] - product[i]);
    preconditioned.par_iter_mut().enumerate().for_each(|(i, z)| *z = block_inverse[i] * residual[i]);
    direction.copy_from_slice(preconditioned);
    let mut rz = dot(mass, residual, preconditioned);
    let mut residual_norm = dot(mass, residual, residual).sqrt();
    let mut iterations = 0;
    while residual_norm > tolerance * rhs_norm && iterations < max_iterations {
        apply(fluid, boundary, terms, dt, direction, product);
        let curvature = dot(mass, direction, product);
        if curvature <= 0.0 {
            break;
        }
        let alpha = (rz / curvature) as f32;
        velocity.par_iter_mut().zip(direction.par_iter()).for_each(|(v, d)| *v += alpha * *d);
        residual.par_iter_mut().zip(product.par_iter()).for_each(|(r, p)| *r -= alpha * *p);
        preconditioned.par_iter_mut().enumerate().for_each(|(i, z)| *z = block_inverse[i] * residual[i]);
        let rz_next = dot(mass, residual, preconditioned);
        let beta = (rz_next / rz) as f32;
        rz = rz_next;
        direction.par_iter_mut().zip(preconditioned.par_iter()).for_each(|(d, z)| *d = *z + beta * *d);
        residual_norm = dot(mass, residual, residual).sqrt();
        iterations += 1;
    }
    SolveReport { iterations, relative_residual: residual_norm / rhs_norm }
}
