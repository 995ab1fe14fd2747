//! Implicit viscosity: backward Euler on the viscous operator ([`super::viscosity`]), solved
//! matrix-free by preconditioned conjugate gradients.
//!
//! With the viscous acceleration a = A v + s (A from [`super::viscosity::viscous_acceleration`],
//! η lagged from the start of the step; s the `Strain` operator's rotation term, lagged with the
//! rotation rates, zero for `Weiler`), the step solves (M − dt M A) v′ = M (v* + dt s), where v*
//! is the velocity after the other forces and M the masses. M A is symmetric negative
//! semi-definite (the pair coefficients mᵢ kᵢⱼ are symmetric), so the system is symmetric
//! positive definite and CG applies (Weiler et al. 2018, §4). Lagging s keeps a rigid rotation
//! exact and the steady state of a driven flow exact; a shear mode decays by (1 + a)/(1 + 2a)
//! per step instead of e^(−a) (a = dt ν k²), so stiff shear still relaxes geometrically. The
//! preconditioner is the inverse of the 3 × 3 diagonal blocks (block Jacobi); the initial guess
//! is v* plus the previous step's viscous velocity change (warm start).

use glam::{Mat3, Vec3, Vec3A};
use rayon::prelude::*;

use super::cg::{self, SolveReport};
use super::sum::ordered_sum;
use super::view::{BoundaryView, FluidView};
use super::viscosity::ViscousTerms;
use crate::scene::ViscousOperator;

/// Working vectors of the solver, reused between steps.
#[derive(Debug, Default)]
pub struct ViscositySolverScratch {
    vectors: cg::Vectors<Vec3>,
    block_inverse: Vec<Mat3>,
    /// v* + dt s.
    shifted_rhs: Vec<Vec3>,
    /// wᵢⱼ of every fluid pair ([`ViscousTerms::pair_weight`]), aligned with the neighbour lists.
    pair_weight: Vec<f32>,
    /// wᵢᵦ of every fluid–boundary pair, aligned with the boundary neighbour lists.
    boundary_weight: Vec<f32>,
}

impl ViscositySolverScratch {
    /// Bytes per particle: the four CG vectors, the block-Jacobi inverse and the shifted right-hand side
    /// ([`super::memory`]).
    pub const BYTES_PER_PARTICLE: usize = cg::Vectors::<Vec3>::BYTES_PER_ROW + size_of::<Vec3>() + size_of::<Mat3>();
    /// Bytes per fluid pair: the pair weight.
    pub const BYTES_PER_PAIR: usize = size_of::<f32>();
    /// Bytes per fluid–boundary pair: the wall weight.
    pub const BYTES_PER_WALL_PAIR: usize = size_of::<f32>();

    /// Computes the step's pair weights ([`ViscousTerms::fluid_pair_weight`] of every fluid pair,
    /// [`ViscousTerms::collider_weight`] of every collider pair) for the explicit viscous force
    /// ([`super::viscosity::viscous_acceleration_weighted`]) and for [`solve`], which reads them.
    pub fn compute_weights(&mut self, fluid: FluidView<'_>, boundary: BoundaryView<'_>, terms: ViscousTerms<'_>) {
        pair_weights(fluid, boundary, terms, &mut self.pair_weight, &mut self.boundary_weight);
    }

    /// The weights of the last [`Self::compute_weights`]: the fluid pairs', the collider pairs'.
    pub fn weights(&self) -> (&[f32], &[f32]) {
        (&self.pair_weight, &self.boundary_weight)
    }
}

/// The pair weights of the operator, fixed for the solve (η lagged, positions at the start of
/// the step; [`ViscousTerms::fluid_pair_weight`], [`ViscousTerms::collider_weight`]). Computing them once
/// makes each CG iteration a sum of multiply-adds.
fn pair_weights(fluid: FluidView<'_>, boundary: BoundaryView<'_>, terms: ViscousTerms<'_>, pair: &mut Vec<f32>, wall: &mut Vec<f32>) {
    pair.resize(fluid.neighbours.indices.len(), 0.0);
    wall.resize(boundary.neighbours.indices.len(), 0.0);
    fluid.neighbours.rows_mut(pair).into_par_iter().for_each(|(i, row)| {
        let neighbours = fluid.neighbours.of(i);
        if terms.is_rigid(i) {
            // Most pairs of a rigid row are inside its body, with no weight: one pair at a time.
            let xi = fluid.position[i];
            for (w, &j) in row.iter_mut().zip(neighbours) {
                let j = j as usize;
                *w = if terms.both_rigid(i, j) { 0.0 } else { terms.fluid_pair_weight(fluid, i, j, fluid.offset(xi, j)) };
            }
        } else {
            fluid.for_each_four(i, |k, count, offset, distance| {
                let weights = terms.fluid_pair_weights(fluid, i, &neighbours[k..k + count], offset, distance);
                row[k..k + count].copy_from_slice(&weights.to_array()[..count]);
            });
        }
    });
    boundary.neighbours.rows_mut(wall).into_par_iter().for_each(|(i, row)| {
        let xi = fluid.position[i];
        for (w, &b) in row.iter_mut().zip(boundary.neighbours.of(i)) {
            let b = b as usize;
            *w = terms.collider_weight(fluid, boundary, i, b, fluid.wall_offset(xi, boundary.position[b]));
        }
    });
}

/// v* + dt sᵢ: the lagged rotation term of the `Strain` operator,
/// sᵢ = Σⱼ kᵢⱼ ω̄ᵢⱼ × (xᵢ − xⱼ) (v* itself for `Weiler`).
fn shift_rhs(fluid: FluidView<'_>, terms: ViscousTerms<'_>, pair: &[f32], dt: f32, rhs: &[Vec3], out: &mut Vec<Vec3>) {
    out.resize(rhs.len(), Vec3::ZERO);
    out.par_iter_mut().enumerate().for_each(|(i, o)| {
        *o = rhs[i];
        if terms.operator != ViscousOperator::Strain || terms.rotation.is_empty() {
            return;
        }
        let xi = fluid.position[i];
        let spin_i = terms.rotation[i];
        let start = fluid.neighbours.offsets[i] as usize;
        // Sixteen-byte vectors: the same sum component by component.
        let (spin_i, mut rotation_term) = (Vec3A::from(spin_i), Vec3A::ZERO);
        for (k, &j) in fluid.neighbours.of(i).iter().enumerate() {
            let j = j as usize;
            let spin = 0.5 * (spin_i + Vec3A::from(terms.rotation[j]));
            rotation_term += pair[start + k] * spin.cross(fluid.offset(xi, j).into());
        }
        *o += dt * Vec3::from(rotation_term);
    });
}

/// The 3 × 3 diagonal block of (I − dt A) for particle `i`: I + dt Σⱼ kᵢⱼ I (`Strain`) or
/// I − dt Σⱼ wᵢⱼ xᵢⱼ xᵢⱼᵀ (`Weiler`), with the colliders' drag.
fn diagonal_block(i: usize, fluid: FluidView<'_>, boundary: BoundaryView<'_>, terms: ViscousTerms<'_>, weights: (&[f32], &[f32]), dt: f32) -> Mat3 {
    let xi = fluid.position[i];
    let mut block = Mat3::IDENTITY;
    let start = fluid.neighbours.offsets[i] as usize;
    for (k, &j) in fluid.neighbours.of(i).iter().enumerate() {
        let offset = fluid.offset(xi, j as usize);
        // The fluid pair's diagonal part equals the collider drag of the same weight.
        block -= dt * terms.wall_drag(weights.0[start + k], offset);
    }
    let start = boundary.neighbours.offsets[i] as usize;
    for (k, &b) in boundary.neighbours.of(i).iter().enumerate() {
        let offset = fluid.wall_offset(xi, boundary.position[b as usize]);
        block -= dt * terms.wall_drag(weights.1[start + k], offset);
    }
    block
}

/// The acceleration of `i` from its fluid pair with `j` of weight `w` (offset = xᵢ − xⱼ):
/// wᵢⱼ (vⱼ − vᵢ) (`Strain`) or wᵢⱼ ((vᵢ − vⱼ)·xᵢⱼ) xᵢⱼ (`Weiler`).
#[inline]
fn pair_acceleration(strain: bool, w: f32, vi: Vec3, vj: Vec3, offset: Vec3) -> Vec3 {
    if strain { w * (vj - vi) } else { (w * (vi - vj).dot(offset)) * offset }
}

/// (v − dt A v)ᵢ for every particle, into `out`.
fn apply(fluid: FluidView<'_>, boundary: BoundaryView<'_>, terms: ViscousTerms<'_>, weights: (&[f32], &[f32]), dt: f32, v: &[Vec3], out: &mut [Vec3]) {
    let strain = terms.operator == ViscousOperator::Strain;
    out.par_iter_mut().enumerate().for_each(|(i, o)| {
        let xi = fluid.position[i];
        let vi = v[i];
        let pairs = fluid.neighbours.of(i).iter().zip(fluid.neighbours.row(weights.0, i));
        let mut acceleration = if strain {
            // The strain operator's pair term has no offset: the positions are not read. In
            // sixteen-byte vectors, the same sum component by component.
            let vi = Vec3A::from(vi);
            Vec3::from(pairs.fold(Vec3A::ZERO, |sum, (&j, &w)| sum + w * (Vec3A::from(v[j as usize]) - vi)))
        } else {
            pairs.fold(Vec3::ZERO, |sum, (&j, &w)| sum + pair_acceleration(false, w, vi, v[j as usize], fluid.offset(xi, j as usize)))
        };
        let start = boundary.neighbours.offsets[i] as usize;
        for (k, &b) in boundary.neighbours.of(i).iter().enumerate() {
            let offset = fluid.wall_offset(xi, boundary.position[b as usize]);
            acceleration += terms.wall_drag(weights.1[start + k], offset) * vi;
        }
        *o = vi - dt * acceleration;
    });
}

/// The reaction of the last [`solve`] on the rigid rows (`rigid[j]`): each gets dt times the
/// viscous acceleration of its pairs with the solved rows, at the solved velocities, added to
/// `velocity`. The solve held the rigid rows as moving walls, so the momentum their fluid
/// neighbours took from them has to be handed back: the pair coefficients mᵢwᵢⱼ are symmetric,
/// so this is exactly minus what the fluid rows gained from those pairs, and projecting the
/// clusters afterwards ([`super::rigid::RigidClusters::project`]) gives each body its share.
/// Held rows (fixed, not rigid) take none: they are driven.
///
/// Reads `fluid`, `terms`, `rigid`, the weights left in `scratch`; writes `velocity` of the
/// rigid rows (through the scratch's product vector, free after the solve).
pub fn react_on_rigid_rows(fluid: FluidView<'_>, terms: ViscousTerms<'_>, rigid: &[bool], dt: f32, velocity: &mut [Vec3], scratch: &mut ViscositySolverScratch) {
    let ViscositySolverScratch { pair_weight: pair, vectors, .. } = scratch;
    let reaction = &mut vectors.product;
    if rigid.is_empty() || pair.len() != fluid.neighbours.indices.len() {
        return;
    }
    let strain = terms.operator == ViscousOperator::Strain;
    let solved = &*velocity;
    reaction.resize(solved.len(), Vec3::ZERO);
    reaction.par_iter_mut().enumerate().for_each(|(j, change)| {
        *change = Vec3::ZERO;
        if !rigid[j] {
            return;
        }
        let (xj, vj) = (fluid.position[j], solved[j]);
        let start = fluid.neighbours.offsets[j] as usize;
        for (k, &i) in fluid.neighbours.of(j).iter().enumerate() {
            let i = i as usize;
            if terms.is_rigid(i) {
                continue;
            }
            let (w, offset) = (pair[start + k], fluid.offset(xj, i));
            *change += dt * pair_acceleration(strain, w, vj, solved[i], offset);
            if strain && !terms.rotation.is_empty() {
                *change += dt * w * (0.5 * (terms.rotation[j] + terms.rotation[i])).cross(offset);
            }
        }
    });
    velocity.par_iter_mut().zip(reaction.par_iter()).for_each(|(v, change)| *v += *change);
}

/// (I − dt A) on the fluid rows, in the mass-weighted product, with the block-Jacobi
/// preconditioner: the system [`solve`] hands to [`cg::solve`].
struct ViscousSystem<'a> {
    fluid: FluidView<'a>,
    boundary: BoundaryView<'a>,
    terms: ViscousTerms<'a>,
    weights: (&'a [f32], &'a [f32]),
    dt: f32,
    block_inverse: &'a [Mat3],
}

impl cg::Operator for ViscousSystem<'_> {
    type Element = Vec3;

    fn apply(&self, x: &[Vec3], out: &mut [Vec3]) {
        apply(self.fluid, self.boundary, self.terms, self.weights, self.dt, x, out);
        let fixed = self.terms.rigid;
        if !fixed.is_empty() {
            out.par_iter_mut().zip(fixed.par_iter()).for_each(|(p, &f)| {
                if f {
                    *p = Vec3::ZERO;
                }
            });
        }
    }

    fn precondition(&self, i: usize, residual: Vec3) -> Vec3 {
        self.block_inverse[i] * residual
    }

    fn weight(&self, i: usize) -> f64 {
        f64::from(self.fluid.mass[i])
    }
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
/// the solution into it. Rigid particles (`terms.rigid`) are not unknowns: their velocity stays
/// as given in `velocity` and enters the other rows as a moving wall, so CG works on the fluid
/// rows only (their residual, search direction and product are held at zero).
///
/// Reads the fluid and boundary views, `terms` (η lagged), `rhs` (v* = v + dt · other
/// accelerations) and the pair weights in `scratch`, which
/// [`ViscositySolverScratch::compute_weights`] computed for these views and terms; writes
/// `velocity`.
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
    let ViscositySolverScratch { vectors, block_inverse, shifted_rhs, pair_weight, boundary_weight } = scratch;
    vectors.resize(n);
    debug_assert!(pair_weight.len() == fluid.neighbours.indices.len() && boundary_weight.len() == boundary.neighbours.indices.len());
    shift_rhs(fluid, terms, pair_weight, dt, rhs, shifted_rhs);
    let rhs = shifted_rhs.as_slice();
    let weights = (pair_weight.as_slice(), boundary_weight.as_slice());
    block_inverse.resize(n, Mat3::IDENTITY);
    block_inverse.par_iter_mut().enumerate().for_each(|(i, m)| *m = diagonal_block(i, fluid, boundary, terms, weights, dt).inverse());
    let system = ViscousSystem { fluid, boundary, terms, weights, dt, block_inverse };
    let fixed = terms.rigid;
    let is_fixed = |i: usize| !fixed.is_empty() && fixed[i];
    cg::Operator::apply(&system, velocity, &mut vectors.product);
    let product = &vectors.product;
    vectors.residual.par_iter_mut().enumerate().for_each(|(i, r)| *r = if is_fixed(i) { Vec3::ZERO } else { rhs[i] - product[i] });
    // The scale of the fluid rows' right-hand side; where it vanishes (fluid at rest beside a
    // moving rigid body) the first residual sets it.
    let mass = fluid.mass;
    let free_rhs_norm = ordered_sum(n, |i| if is_fixed(i) { 0.0 } else { f64::from(mass[i]) * f64::from(rhs[i].length_squared()) }).sqrt();
    cg::solve(&system, cg::Stop { tolerance, max_iterations, rhs_norm: Some(free_rhs_norm) }, velocity, vectors)
}
