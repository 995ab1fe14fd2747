//! Strain rate, the GNF viscosity of every particle, and the viscous acceleration.
//!
//! Two discretisations of the viscous term ∇·(η (∇v + ∇vᵀ))/ρ ([`ViscousOperator`]), both per
//! pair with a harmonic mean of η: the one that keeps the shear stress continuous across a
//! viscosity jump (layers in series, like the conductivity of Cleary & Monaghan 1999), so a
//! runny layer on a frozen core slides with its own viscosity.
//!
//! - `Strain` (default): the pair Laplacian of Morris et al. 1997 (eq. 30) applied to each
//!   neighbour's velocity relative to the pair's local rotation, vⱼ − vᵢ − ω̄ᵢⱼ × (xⱼ − xᵢ),
//!   with ωᵢ = ½ ∇×v from the corrected velocity gradient. By a Taylor expansion the rotation
//!   term adds ½ ∇×∇×v to the Laplacian's Δv, so at twice the Laplacian's weight the operator
//!   discretises Δv + ∇(∇·v) = ∇·(∇v + ∇vᵀ); it involves only second moments of the neighbourhood, which a cubic lattice
//!   has isotropic, and is normalised by the lattice response
//!   ([`Kernel::pair_laplacian_lattice_response`]). It vanishes under rigid rotation wherever
//!   the corrected gradient is exact and conserves linear momentum exactly (pair terms are
//!   antisymmetric); its pair forces are not central, so angular momentum is conserved to the
//!   order of the discretisation.
//! - `Weiler`: Weiler et al. 2018 (eq. 10), central pair forces along xᵢⱼ: angular momentum to
//!   round-off, but only the longitudinal part of vᵢⱼ couples, so with a support of 2 spacings
//!   the nearest lattice neighbours carry no shear along their axis: it transmits shear along
//!   the lattice axes at 0.57 ν and along the body diagonals at 1.19 ν.

use glam::{Mat3, Mat3A, Vec3, Vec3A, Vec4};
use rayon::prelude::*;

use super::kernel::{Kernel, Lanes};
use super::material::Material;
use crate::scene::ViscousOperator;
use super::no_slip::NoSlipWall;
use super::view::{BoundaryView, FluidView};

/// 2(d + 2) for d = 3 (Weiler et al. 2018, eq. 10).
pub const LAPLACIAN_FACTOR: f32 = 10.0;

/// Regularisation of 1/|x|² in the pair terms, as a fraction of smoothing_length².
pub const PAIR_REGULARISATION: f32 = 0.01;

/// Strain rate γ̇ᵢ = sqrt(½ D:D) with D = ∇v + ∇vᵀ, and the local rotation rate ωᵢ = ½ ∇×v,
/// from the kernel-gradient-corrected estimate ∇vᵢ = [Σⱼ Vⱼ (vⱼ − vᵢ) ⊗ ∇W] Lᵢ,
/// Lᵢ = [Σⱼ Vⱼ (xⱼ − xᵢ) ⊗ ∇W]⁻¹ (Bonet & Lok 1999), which is exact for linear velocity fields
/// (so ωᵢ is exact under rigid rotation). Boundary particles count as fluid at rest. Where the
/// correction matrix is near-singular (a particle with few neighbours) the uncorrected estimate
/// is used.
///
/// Reads fluid positions, masses, neighbours, `velocity`, `density`, boundary positions and
/// volumes; writes `strain_rate` (1/s) and `rotation` (rad/s).
pub fn compute_strain_rate(
    fluid: FluidView<'_>,
    boundary: BoundaryView<'_>,
    velocity: &[Vec3],
    density: &[f32],
    strain_rate: &mut Vec<f32>,
    rotation: &mut Vec<Vec3>,
) {
    strain_rate.resize(fluid.len(), 0.0);
    rotation.resize(fluid.len(), Vec3::ZERO);
    let kernel = fluid.kernel;
    strain_rate.par_iter_mut().zip(rotation.par_iter_mut()).enumerate().for_each(|(i, (rate, spin))| {
        let xi = fluid.position[i];
        let vi = velocity[i];
        // Sixteen-byte columns: the sums are the scalar ones entry by entry, in fewer registers.
        let vi_wide = Vec3A::from(vi);
        let mut gradient = Mat3A::ZERO;
        let mut correction = Mat3A::ZERO;
        let neighbours = fluid.neighbours.of(i);
        fluid.for_each_four(i, |k, count, offset, distance| {
            let [x, y, z] = kernel.gradients(offset, distance);
            for lane in 0..count {
                let j = neighbours[k + lane] as usize;
                let grad_w = Vec3A::new(x[lane], y[lane], z[lane]);
                let offset = Vec3A::new(offset[0][lane], offset[1][lane], offset[2][lane]);
                let volume = fluid.mass[j] / density[j];
                gradient += outer_wide(volume * (Vec3A::from(velocity[j]) - vi_wide), grad_w);
                correction += outer_wide(-volume * offset, grad_w);
            }
        });
        for &b in boundary.neighbours.of(i) {
            let offset = fluid.wall_offset(xi, boundary.position[b as usize]);
            let grad_w = kernel.gradient(offset, offset.length());
            let volume = boundary.volume[b as usize];
            gradient += outer_wide(-volume * vi_wide, grad_w.into());
            correction += outer_wide(-volume * Vec3A::from(offset), grad_w.into());
        }
        let (mut gradient, correction) = (Mat3::from(gradient), Mat3::from(correction));
        let determinant = correction.determinant();
        if determinant.abs() > 0.1 {
            gradient *= correction.inverse();
        }
        let deformation = gradient + gradient.transpose();
        let dd = deformation.x_axis.length_squared() + deformation.y_axis.length_squared() + deformation.z_axis.length_squared();
        *rate = (0.5 * dd).sqrt();
        // gradient.col(c)[r] = ∂v_r/∂x_c; ∇×v = (∂v_z/∂y − ∂v_y/∂z, ∂v_x/∂z − ∂v_z/∂x, ∂v_y/∂x − ∂v_x/∂y).
        let g = |r: usize, c: usize| gradient.col(c)[r];
        *spin = 0.5 * Vec3::new(g(2, 1) - g(1, 2), g(0, 2) - g(2, 0), g(1, 0) - g(0, 1));
    });
}

/// `value(j)` of up to four neighbours `neighbours` as lanes, 0 past them.
#[inline]
fn lanes(neighbours: &[u32], value: impl Fn(usize) -> f32) -> Vec4 {
    let mut out = [0.0; 4];
    for (lane, &j) in out.iter_mut().zip(neighbours) {
        *lane = value(j as usize);
    }
    Vec4::from_array(out)
}

/// [`outer`] in sixteen-byte columns.
#[inline]
fn outer_wide(a: Vec3A, b: Vec3A) -> Mat3A {
    Mat3A::from_cols(a * b.x, a * b.y, a * b.z)
}

/// a ⊗ b: the matrix with entries aᵣ b_c.
#[inline]
fn outer(a: Vec3, b: Vec3) -> Mat3 {
    Mat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// ηᵢ = η(γ̇ᵢ, J(Tᵢ)) of each particle's material (de Souza Mendes & Dutra 2004; Paiva et al.
/// 2009 eq. 5–7).
///
/// Reads `strain_rate` (empty: γ̇ = 0), `temperature` (empty: every particle at
/// `uniform_temperature`), `material`; writes `viscosity` (Pa·s).
pub fn update_viscosity(
    strain_rate: &[f32],
    temperature: &[f64],
    uniform_temperature: f64,
    material: &[u16],
    materials: &[Material],
    viscosity: &mut Vec<f32>,
) {
    viscosity.resize(material.len(), 0.0);
    viscosity.par_iter_mut().enumerate().for_each(|(i, eta)| {
        let rate = strain_rate.get(i).map_or(0.0, |&r| f64::from(r));
        let t = temperature.get(i).copied().unwrap_or(uniform_temperature);
        *eta = materials[material[i] as usize].viscosity(rate, t) as f32;
    });
}

/// Harmonic mean 2ab/(a + b) of two viscosities (0 if both are 0).
#[inline]
pub fn pair_mean(a: f32, b: f32) -> f32 {
    let sum = a + b;
    if sum > 0.0 { 2.0 * a * b / sum } else { 0.0 }
}

/// Inputs of the viscous operator that stay fixed during a step.
#[derive(Clone, Copy)]
pub struct ViscousTerms<'a> {
    /// The discretisation.
    pub operator: ViscousOperator,
    /// SPH density, kg/m³.
    pub density: &'a [f32],
    /// Dynamic viscosity, Pa·s, lagged from the start of the step.
    pub viscosity: &'a [f32],
    /// Local rotation rate ½ ∇×v of each particle, rad/s, lagged from the start of the step
    /// ([`compute_strain_rate`]; `Strain` only, empty: none).
    pub rotation: &'a [Vec3],
    /// Friction of each collider: the fraction of a particle's own viscosity felt against it.
    pub friction: &'a [f32],
    /// Each collider's no-slip mirror (empty: no colliders).
    pub no_slip: &'a [NoSlipWall],
    /// smoothing_length² (= particle_spacing²), m².
    pub smoothing_length_squared: f32,
    /// `Strain`: the lattice response c of the pair Laplacian
    /// ([`Kernel::pair_laplacian_lattice_response`]).
    pub lattice_response: f32,
    /// Whether each particle moves rigidly this step (empty: none). Pairs of two rigid
    /// particles carry no viscous force: their relative motion is removed by the projection.
    pub rigid: &'a [bool],
}

impl ViscousTerms<'_> {
    /// Whether particle `i` moves rigidly this step.
    #[inline]
    pub fn is_rigid(&self, i: usize) -> bool {
        !self.rigid.is_empty() && self.rigid[i]
    }

    /// Whether the pair (i, j) is inside one rigid region (or two touching ones).
    #[inline]
    pub fn both_rigid(&self, i: usize, j: usize) -> bool {
        !self.rigid.is_empty() && self.rigid[i] && self.rigid[j]
    }

    /// Local rotation rate of particle `i`, rad/s.
    #[inline]
    pub fn rotation_of(&self, i: usize) -> Vec3 {
        self.rotation.get(i).copied().unwrap_or(Vec3::ZERO)
    }

    /// The pair weight of the operator for a neighbour at `offset` = xᵢ − xⱼ of volume Vⱼ with
    /// the pair viscosity `eta` (Pa·s), seen from particle `i`:
    /// - `Strain`: kᵢⱼ = 4/(c ρᵢ) · Vⱼ η · F(r) ≥ 0, F = −r W′(r)/(r² + ε), with
    ///   aᵢ ∋ kᵢⱼ (vⱼ − vᵢ − ω̄ᵢⱼ × (xⱼ − xᵢ)) (the 4/c makes the sum ∇·(η(∇v + ∇vᵀ))/ρ);
    /// - `Weiler`: wᵢⱼ = 10/ρᵢ · Vⱼ η · W′(r)/(r (r² + ε)) ≤ 0, with aᵢ ∋ wᵢⱼ ((vᵢ − vⱼ)·xᵢⱼ) xᵢⱼ.
    #[inline]
    pub fn pair_weight(&self, kernel: &Kernel, i: usize, offset: Vec3, volume: f32, eta: f32) -> f32 {
        let distance_squared = offset.length_squared();
        let distance = distance_squared.sqrt();
        if distance <= 0.0 || eta == 0.0 {
            return 0.0;
        }
        self.weight_of(i, volume, eta, kernel.derivative(distance), distance, distance_squared)
    }

    /// The operator's pair weight from its parts ([`Self::pair_weight`]'s formulas), for one pair
    /// or four lanes: written once, so the lanes are the scalar weights bit for bit.
    #[inline]
    fn weight_of<T: Lanes>(&self, i: usize, volume: T, eta: T, slope: T, distance: T, distance_squared: T) -> T {
        let regularisation = T::splat(PAIR_REGULARISATION * self.smoothing_length_squared);
        match self.operator {
            ViscousOperator::Strain => {
                T::splat(-4.0 / (self.lattice_response * self.density[i])) * volume * eta * slope * distance / (distance_squared + regularisation)
            }
            ViscousOperator::Weiler => T::splat(LAPLACIAN_FACTOR / self.density[i]) * volume * eta * slope / distance / (distance_squared + regularisation),
        }
    }

    /// [`Self::fluid_pair_weight`] of `i`'s fluid neighbours `neighbours` (up to four, as lanes; 0
    /// in the lanes past them) at the offsets and distances [`FluidView::for_each_four`] gives:
    /// each lane the scalar weight bit for bit (the same operations in the same order).
    #[inline]
    pub fn fluid_pair_weights(&self, fluid: FluidView<'_>, i: usize, neighbours: &[u32], offset: [Vec4; 3], distance: Vec4) -> Vec4 {
        let eta = lanes(neighbours, |j| pair_mean(self.viscosity[i], self.viscosity[j]));
        let volume = lanes(neighbours, |j| fluid.mass[j] / self.density[j]);
        let distance_squared = offset[0] * offset[0] + offset[1] * offset[1] + offset[2] * offset[2];
        let weight = self.weight_of(i, volume, eta, fluid.kernel.derivatives(distance), distance, distance_squared);
        Vec4::select(distance.cmple(Vec4::ZERO) | eta.cmpeq(Vec4::ZERO), Vec4::ZERO, weight)
    }

    /// [`Self::pair_weight`] of `i`'s fluid neighbour `j` at `offset`: Vⱼ = mⱼ/ρⱼ and the pair's
    /// mean viscosity ([`pair_mean`]).
    #[inline]
    pub fn fluid_pair_weight(&self, fluid: FluidView<'_>, i: usize, j: usize, offset: Vec3) -> f32 {
        let eta = pair_mean(self.viscosity[i], self.viscosity[j]);
        self.pair_weight(fluid.kernel, i, offset, fluid.mass[j] / self.density[j], eta)
    }

    /// The weight of `i`'s collider particle `b` at `offset` = xᵢ − xᵦ: [`Self::pair_weight`]
    /// with b's volume and the viscosity friction × ηᵢ × the pair's no-slip mirror factor
    /// ([`NoSlipWall`]), the collider at rest.
    #[inline]
    pub fn collider_weight(&self, fluid: FluidView<'_>, boundary: BoundaryView<'_>, i: usize, b: usize, offset: Vec3) -> f32 {
        let collider = boundary.collider[b] as usize;
        let friction = self.friction[collider];
        if friction == 0.0 {
            return 0.0;
        }
        let position = fluid.position[i];
        let mirror = self.no_slip[collider].mirror_factor(position, position - offset);
        self.pair_weight(fluid.kernel, i, offset, boundary.volume[b], friction * mirror * self.viscosity[i])
    }

    /// The drag matrix Aᵢᵦ of a collider particle (aᵢ ∋ Aᵢᵦ vᵢ, negative semi-definite) for
    /// the weight `weight` = [`Self::collider_weight`] at `offset`: −k I for `Strain`, w xᵢᵦ xᵢᵦᵀ
    /// for `Weiler`.
    #[inline]
    pub fn wall_drag(&self, weight: f32, offset: Vec3) -> Mat3 {
        match self.operator {
            ViscousOperator::Strain => Mat3::from_diagonal(Vec3::splat(-weight)),
            ViscousOperator::Weiler => outer(weight * offset, offset),
        }
    }

    /// The diagonal weight of a pair weight (1/s): explicit Euler is free of overshoot for
    /// dt Σ ≤ 1.
    #[inline]
    pub fn diagonal_of(&self, weight: f32, offset: Vec3) -> f32 {
        match self.operator {
            ViscousOperator::Strain => weight,
            ViscousOperator::Weiler => -weight * offset.length_squared(),
        }
    }
}

/// Viscous acceleration of particle `i` for velocity field `velocity` ([`ViscousTerms`]'s
/// operator; colliders at rest with viscosity friction × ηᵢ), m/s², and the particle's
/// diagonal weight Σ wᵢⱼ (1/s): explicit Euler is free of overshoot for dt Σ wᵢⱼ ≤ 1.
#[inline]
pub fn viscous_acceleration(
    i: usize,
    fluid: FluidView<'_>,
    boundary: BoundaryView<'_>,
    terms: ViscousTerms<'_>,
    velocity: &[Vec3],
) -> (Vec3, f32) {
    let pair = |_: usize, j: usize, offset: Vec3| terms.fluid_pair_weight(fluid, i, j, offset);
    let wall = |_: usize, b: usize, offset: Vec3| terms.collider_weight(fluid, boundary, i, b, offset);
    viscous_sum(i, fluid, boundary, terms, velocity, pair, wall)
}

/// [`viscous_acceleration`] with the pair weights already computed for this step
/// ([`super::implicit_viscosity::ViscositySolverScratch::compute_weights`], aligned with the fluid and
/// boundary neighbour lists): the same values, each pair's kernel derivative and square root
/// taken once per step for both the explicit force and the implicit solve.
#[inline]
pub fn viscous_acceleration_weighted(
    i: usize,
    fluid: FluidView<'_>,
    boundary: BoundaryView<'_>,
    terms: ViscousTerms<'_>,
    velocity: &[Vec3],
    weights: (&[f32], &[f32]),
) -> (Vec3, f32) {
    let (fluid_start, wall_start) = (fluid.neighbours.offsets[i] as usize, boundary.neighbours.offsets[i] as usize);
    let pair = |k: usize, _: usize, _: Vec3| weights.0[fluid_start + k];
    let wall = |k: usize, _: usize, _: Vec3| weights.1[wall_start + k];
    viscous_sum(i, fluid, boundary, terms, velocity, pair, wall)
}

/// The sum of [`viscous_acceleration`] with the weight of the k-th fluid neighbour j at `offset`
/// given by `pair(k, j, offset)` and of the k-th collider particle b by `wall(k, b, offset)`.
#[inline]
fn viscous_sum(
    i: usize,
    fluid: FluidView<'_>,
    boundary: BoundaryView<'_>,
    terms: ViscousTerms<'_>,
    velocity: &[Vec3],
    pair: impl Fn(usize, usize, Vec3) -> f32,
    wall: impl Fn(usize, usize, Vec3) -> f32,
) -> (Vec3, f32) {
    let xi = fluid.position[i];
    let vi = velocity[i];
    // Sixteen-byte vectors: the same sums component by component, in fewer instructions.
    let (vi_wide, spin_i) = (Vec3A::from(vi), Vec3A::from(terms.rotation_of(i)));
    let mut acceleration = Vec3A::ZERO;
    let mut weight = 0.0f32;
    for (k, &j) in fluid.neighbours.of(i).iter().enumerate() {
        let j = j as usize;
        if terms.both_rigid(i, j) {
            continue;
        }
        let offset = fluid.offset(xi, j);
        let w = pair(k, j, offset);
        acceleration += match terms.operator {
            ViscousOperator::Strain => {
                let spin = 0.5 * (spin_i + Vec3A::from(terms.rotation_of(j)));
                w * (Vec3A::from(velocity[j]) - vi_wide + spin.cross(offset.into()))
            }
            ViscousOperator::Weiler => Vec3A::from(w * (vi - velocity[j]).dot(offset) * offset),
        };
        weight += terms.diagonal_of(w, offset);
    }
    // A rigid body meets the colliders as a body ([`super::rigid::RigidClusters::hold_on_colliders`]).
    let walls = if terms.is_rigid(i) { &[][..] } else { boundary.neighbours.of(i) };
    for (k, &b) in walls.iter().enumerate() {
        let b = b as usize;
        let offset = fluid.wall_offset(xi, boundary.position[b]);
        let w = wall(k, b, offset);
        if w == 0.0 {
            continue;
        }
        acceleration += Vec3A::from(terms.wall_drag(w, offset) * vi);
        weight += terms.diagonal_of(w, offset);
    }
    (acceleration.into(), weight)
}
