//! Divergence-free SPH (Bender & Koschier, "Divergence-free smoothed particle hydrodynamics",
//! SCA 2015, and "Divergence-Free SPH for Incompressible and Viscous Fluids", IEEE TVCG 2017).
//!
//! Two velocity corrections replace the equation of state: the divergence solve (their
//! Algorithm 2) makes Dρ/Dt = 0 at the start of the step, and the constant-density solve
//! (Algorithm 3) makes the density predicted at the end of the step equal the rest density.
//! Both are Jacobi iterations on the same pair form as the WCSPH pressure force,
//! Δvᵢ = −dt Σⱼ mⱼ (rᵢⱼ κᵢ + κⱼ/rᵢⱼ) ∇Wᵢⱼ − dt κᵢ Σᵦ ρ0ᵢ Vᵦ ∇Wᵢᵦ (κ = p/ρ², rᵢⱼ = mᵢ/mⱼ, Akinci
//! boundary; the constant-density solve adds the walls' own pressure, [`WallPush`]), so every
//! correction conserves linear and angular momentum between fluid
//! particles: mᵢΔvᵢ from j is −dt (mᵢ²κᵢ + mⱼ²κⱼ) ∇Wᵢⱼ. The density is the number-density one
//! ([`super::density`]), Dρᵢ/Dt = mᵢ Σⱼ (vᵢ − vⱼ)·∇Wᵢⱼ, and the pair form is its consistent
//! pressure force (Solenthaler & Pajarola 2008), so materials of different density in contact
//! feel no spurious interface pressure; with equal masses every rᵢⱼ is 1 and this is Bender &
//! Koschier's form. The stiffness factor of particle i is
//! αᵢ = 1/(|Σⱼ rᵢⱼ mⱼ∇Wᵢⱼ + Σᵦ ρ0ᵢVᵦ∇Wᵢᵦ|² + Σⱼ rᵢⱼ³ |mⱼ∇Wᵢⱼ|²) (Bender & Koschier 2017, eq. 9,
//! with the Akinci boundary in the first sum and the mass ratios of the pair form), the
//! response of ρᵢ to its own κᵢ when the neighbours' κ are held.
//!
//! Because the step is limited by the flow speed rather than a sound speed, a slow melt takes
//! far fewer steps than with WCSPH.

use glam::Vec3;
use rayon::prelude::*;

use super::neighbours::NeighbourLists;
use super::pressure::{self, WallExtrapolation};
use super::rigid::{ColliderContact, RigidClusters};
use super::sum::ordered_sum_mut;
use super::view::{BoundaryView, FluidView};

/// A particle needs this many neighbours (fluid and boundary) before the divergence solve
/// corrects it: with fewer it sits at a free surface, where Dρ/Dt > 0 is a sparse
/// neighbourhood filling in, not compression (as SPlisHSPlasH does for 3D).
pub const MIN_NEIGHBOURS_FOR_DIVERGENCE: usize = 20;

/// The force limit dt ≤ c √(particle_spacing / max|a|) with DFSPH, where the pressure is not in
/// the acceleration: resting contact under gravity needs a smaller c than WCSPH's 0.25. Measured
/// on V10 (a 4 cm water column, 4 mm spacing, with Akinci's wall term alone, before the walls
/// carried their own pressure, [`WallPush`]): it settles to rest with dt = 0.175 √(Δx/g) (3.5 ms)
/// and jitters along the walls at max|v| ≈ 0.25 m/s with 0.25 (5 ms). Remeasured with the walls'
/// pressure (`validate --quick`, 4 mm): at 0.25 V10 with explicit viscosity still ends at
/// max|v|/√(gH) 0.25 and KE/(MgH) 2.9e-3, `two-layer-rest` at 0.27–0.32 (0.15: 0.010–0.014).
pub const FORCE_COEFFICIENT: f64 = 0.15;

/// The constant-density solve removes at most this much compression (as a fraction of rest
/// density) in one step. Flow keeps compression near the tolerance (5e-4), far below it; a
/// heavily overlapped input (particles stacked on one point, overlapping objects) would
/// otherwise be pushed apart in one step with velocities that scale as 1/dt, which no smaller
/// step can keep under half a support radius of travel.
pub const MAX_COMPRESSION_REMOVED_PER_STEP: f32 = 0.05;

/// The share of the change of the walls' pressure toward its extrapolation that one
/// constant-density iteration applies ([`WallPush`]): a relaxed Jacobi update, as IISPH's ω = 0.5
/// (Ihmsen et al. 2014). The stiffness factor αᵢ counts the walls' response to κᵢ once (Akinci's
/// term), and the extrapolated p_b answers the same κ of its fluid neighbours again, so at 1 the
/// walls over-corrected: `two-layer-rest` at 2.857 mm (3000 under 1000 kg/m³) rang from its bottom
/// corners to max|v| 0.71 m/s and a 24 % density error at 0.15 s; at 0.5 it stays at rest.
pub const WALL_RELAXATION: f32 = 0.5;

/// The constant-density solve always takes at least this many iterations (Bender & Koschier
/// 2017, Algorithm 3: l < 2). Those it takes with the mean already within the tolerance
/// correct only the compression above the tolerance at each particle: they are there for a
/// local compression that the mean hides, and a particle within the tolerance is not one.
/// Pushing those too removed every sub-tolerance density ripple within one step, at velocities
/// that go as the ripple over dt, so a sheared lattice's ripple acted as a viscosity that grew
/// as the step shrank: V1 (Poiseuille start-up, DFSPH, explicit viscosity, dt ∝ Δx²) read E2
/// 0.116, 0.104 and 0.172 at its three spacings, and reads 0.116, 0.077 and 0.058 (first order)
/// with the band. The pressure a body resting on a collider needs (g dt² over the spacing, a
/// few per cent a step) is far above the band, so [`RigidClusters::hold_on_colliders`] still
/// finds its contacts, which it did not when the solve stopped at no iterations.
pub const MIN_DENSITY_ITERATIONS: u32 = 2;

/// Stopping rules of the two solves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureControl {
    /// Constant-density solve: stop when the mean predicted compression max(ρ*/ρ0 − 1, 0) is
    /// at most this.
    pub density_tolerance: f32,
    /// Divergence solve: stop when the mean of dt · max(Dρ/Dt, 0)/ρ0 is at most this.
    pub divergence_tolerance: f32,
    /// Iteration cap of each solve.
    pub max_iterations: u32,
}

/// What a solve did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PressureReport {
    /// Jacobi iterations.
    pub iterations: u32,
    /// The mean error when it stopped (the quantity the tolerance bounds).
    pub error: f32,
}

/// Working memory of the solves, reused between steps.
#[derive(Debug, Default)]
pub struct DfsphScratch {
    /// mⱼ ∇Wᵢⱼ of every fluid pair, aligned with the neighbour lists.
    fluid_gradient: Vec<Vec3>,
    /// ρ0ᵢ Vᵦ ∇Wᵢᵦ of every fluid–boundary pair, aligned with the boundary neighbour lists.
    wall_gradient: Vec<Vec3>,
    /// αᵢ, m⁸/kg² (0 for a particle without neighbours).
    factor: Vec<f32>,
    /// κᵢ = pᵢ/ρᵢ² of the current iteration, m⁵/(kg·s²).
    kappa: Vec<f32>,
    /// Σ κᵢ of the constant-density solve: pᵢ = ρᵢ² Σ κᵢ.
    kappa_sum: Vec<f32>,
    /// Gain on each particle's push against the colliders ([`RigidClusters::pressure_gain`]).
    gain: Vec<f32>,
    /// Dρᵢ/Dt of the velocity the constant-density solve measured last, kg/(m³·s): after the
    /// solve, that of the velocity it left, whose compression a divergence solve with
    /// `allowances` lets stand.
    rate: Vec<f32>,
    /// Rows a divergence solve with rigid clusters leaves as they are: held rows and the
    /// members of bodies resting on a collider ([`RigidStep`]).
    fixed: Vec<bool>,
    /// pᵢ = ρᵢ² Σ κᵢ of the constant-density solve so far, Pa: what the walls extrapolate.
    applied_pressure: Vec<f32>,
    /// The walls' pressure p_b the constant-density solve has applied so far, Pa ([`WallPush`]).
    wall_pressure: Vec<f32>,
    /// The change of p_b that the current iteration applies, Pa.
    wall_pressure_change: Vec<f32>,
}

impl DfsphScratch {
    /// The gain on each particle's push against the colliders in the last iteration of the last
    /// constant-density solve with rigid clusters ([`RigidClusters::pressure_gain`]).
    pub fn collider_gain(&self) -> &[f32] {
        &self.gain
    }

    /// Bytes per particle: α, κ, Σκ, the gain, the rate, the applied pressure and the fixed rows
    /// ([`super::memory`]).
    pub const BYTES_PER_PARTICLE: usize = 6 * size_of::<f32>() + size_of::<bool>();
    /// Bytes per boundary particle: the walls' pressure and its change ([`WallPush`]).
    pub const BYTES_PER_BOUNDARY_PARTICLE: usize = 2 * size_of::<f32>();
    /// Bytes per fluid pair: the pair gradient.
    pub const BYTES_PER_PAIR: usize = size_of::<Vec3>();
    /// Bytes per fluid–boundary pair: the wall gradient.
    pub const BYTES_PER_WALL_PAIR: usize = size_of::<Vec3>();
}

/// Computes the pair gradients and the stiffness factors αᵢ at the start-of-step positions
/// (Bender & Koschier 2017, eq. 9).
///
/// Reads positions, masses, rest densities and neighbours of `fluid`, positions and volumes of
/// `boundary`; writes the gradients and factors in `scratch`.
pub fn prepare(fluid: FluidView<'_>, boundary: BoundaryView<'_>, scratch: &mut DfsphScratch) {
    let kernel = fluid.kernel;
    let n = fluid.len();
    scratch.fluid_gradient.resize(fluid.neighbours.pair_count(), Vec3::ZERO);
    scratch.wall_gradient.resize(boundary.neighbours.pair_count(), Vec3::ZERO);
    fluid.neighbours.rows_mut(&mut scratch.fluid_gradient).into_par_iter().for_each(|(i, row)| {
        let neighbours = fluid.neighbours.of(i);
        fluid.for_each_four(i, |k, count, offset, distance| {
            let [x, y, z] = kernel.gradients(offset, distance);
            for lane in 0..count {
                row[k + lane] = fluid.mass[neighbours[k + lane] as usize] * Vec3::new(x[lane], y[lane], z[lane]);
            }
        });
    });
    boundary.neighbours.rows_mut(&mut scratch.wall_gradient).into_par_iter().for_each(|(i, row)| {
        let xi = fluid.position[i];
        for (g, &b) in row.iter_mut().zip(boundary.neighbours.of(i)) {
            let offset = fluid.wall_offset(xi, boundary.position[b as usize]);
            *g = fluid.rest_density[i] * boundary.volume[b as usize] * kernel.gradient(offset, offset.length());
        }
    });
    scratch.factor.resize(n, 0.0);
    let (fluid_gradient, wall_gradient) = (&scratch.fluid_gradient, &scratch.wall_gradient);
    scratch.factor.par_iter_mut().enumerate().for_each(|(i, alpha)| {
        let row = fluid.neighbours.row(fluid_gradient, i);
        let walls = boundary.neighbours.row(wall_gradient, i);
        let (mut sum, mut squares) = (Vec3::ZERO, 0.0f32);
        for (g, &j) in row.iter().zip(fluid.neighbours.of(i)) {
            let ratio = fluid.mass_ratio(i, j as usize);
            sum += ratio * *g;
            squares += ratio * ratio * ratio * g.length_squared();
        }
        for wall in walls {
            sum += *wall;
        }
        let denominator = sum.length_squared() + squares;
        *alpha = if denominator > 0.0 { 1.0 / denominator } else { 0.0 };
    });
    scratch.kappa.resize(n, 0.0);
    scratch.kappa_sum.resize(n, 0.0);
    scratch.rate.resize(n, 0.0);
}

/// The divergence solve (Bender & Koschier 2017, Algorithm 2): corrects `velocity` until the
/// mean of dt · max(Dρᵢ/Dt, 0)/ρ0ᵢ is at most the tolerance, only compression counting and
/// only at particles with [`MIN_NEIGHBOURS_FOR_DIVERGENCE`] neighbours or over their rest
/// density.
///
/// Rows with `held[i]` (empty: none) keep their velocity: a wall of held particles is given.
/// With `rigid`, the clusters take the rigid motion of their members' momentum after every
/// iteration, as in [`solve_density`], and those resting on a collider are walls ([`RigidStep`]).
///
/// Reads `fluid` (positions, masses, rest densities, neighbours), `boundary` (neighbours),
/// `density`, `held`, `rigid`, the prepared `scratch`; writes `velocity`.
pub fn solve_divergence(
    fluid: FluidView<'_>,
    boundary: BoundaryView<'_>,
    step: DivergenceStep<'_>,
    velocity: &mut [Vec3],
    scratch: &mut DfsphScratch,
) -> PressureReport {
    let DivergenceStep { density, held, rigid, min_iterations, allowances, dt, control } = step;
    let rigid = rigid.filter(|bodies| bodies.clusters.cluster_count() > 0);
    if let Some(RigidStep { clusters, friction, pressure }) = rigid {
        let DfsphScratch { gain, fixed, .. } = &mut *scratch;
        let contact = ColliderContact { friction, pressure, boundary_pressure: &[], density, gain, dt };
        clusters.resting(fluid, boundary, contact, fixed);
        for (f, &h) in fixed.iter_mut().zip(held) {
            *f |= h;
        }
    }
    let mut report = PressureReport::default();
    loop {
        let DfsphScratch { fluid_gradient, wall_gradient, factor, kappa, rate: allowed_rate, fixed, .. } = &mut *scratch;
        let allowed_rate: &[f32] = if allowances { allowed_rate } else { &[] };
        let pairs = Pairs { fluid, boundary, fluid_gradient, wall_gradient };
        let velocity_now = &*velocity;
        let error_sum = ordered_sum_mut(kappa, |i, k| {
            let over_dense = density.get(i).map(|&d| d / fluid.rest_density[i] - 1.0);
            let crowded = fluid.neighbours.of(i).len() + boundary.neighbours.of(i).len() >= MIN_NEIGHBOURS_FOR_DIVERGENCE
                || over_dense.is_some_and(|e| e > 0.0);
            let allowed = if allowed_rate.is_empty() {
                0.0
            } else {
                let pressed_into_body = over_dense.is_some_and(|e| e > control.density_tolerance)
                    && rigid.is_some_and(|bodies| bodies.touches(fluid, i));
                let piled_up = over_dense.is_some_and(|e| e > MAX_COMPRESSION_REMOVED_PER_STEP);
                allowance(allowed_rate[i], pressed_into_body || piled_up)
            };
            let rate = if crowded { (density_rate(pairs, velocity_now, i) - allowed).max(0.0) } else { 0.0 };
            *k = rate / dt * factor[i];
            f64::from(dt * rate / fluid.rest_density[i])
        });
        report.error = (error_sum / fluid.len().max(1) as f64) as f32;
        let converged = report.error <= control.divergence_tolerance && report.iterations >= min_iterations;
        if converged || report.iterations >= control.max_iterations {
            return report;
        }
        correct(pairs, kappa, &[], if rigid.is_some() { fixed } else { held }, None, dt, velocity);
        if let Some(bodies) = rigid {
            bodies.clusters.project(fluid.position, fluid.mass, velocity);
        }
        report.iterations += 1;
    }
}

/// The compression rate that a divergence solve with allowances lets a particle keep, given
/// the rate `left` that the constant-density solve left it.
///
/// A fluid row keeps max(`left`, 0): its standing compression is the next step's density
/// solve's, whose push the viscous solve then meets, so a yield-stress plug at rest is not
/// pushed here past its viscous stress (where a push after the viscous solve crept: a heap
/// slump read s' = 0.571 for 0.472 and was still moving). A rigid member, or a particle with
/// a rigid neighbour, over its rest density beyond the tolerance (`overlap`) keeps only
/// `left`, the density solve's decompression too: its compression is melt pressed into a body,
/// which the viscous solve, where rigid rows are given walls, cannot relieve (the no-slip wall
/// damps the melt's motion away from it), so it is a contact, resolved after the viscous solve
/// as the collider contacts are. Held to max(`left`, 0) there, it was never removed and grew:
/// the demo's mean density error rose to 9e-4 and its worst particle to 29 % (2.2e-4 and 7 %
/// with the rigid members only, 1.5e-4 and 7 % with the melt touching them too; the wax block
/// of `tests/stiff.rs`: 1.7e-3 and 3 % with the members only, 1.1e-3 and 3 % with the melt).
///
/// Any particle compressed past [`MAX_COMPRESSION_REMOVED_PER_STEP`] is an overlap too: that
/// is a pile-up, not the lattice ripple a plug holds at the tolerance's scale, and where the
/// viscous solve damps every relative motion (ν dt/Δx² ≫ 1) it undid the density solve's
/// decompression step after step: a ν = 1 m²/s dam break (0.025 m spacing) stacked particles on
/// the floor's containment net at its front's edges, its worst 63 % compressed at 0.52 s (ν = 10:
/// 16 %), and reads 7 % (ν = 10: 6 %) with this rule. Every particle over the tolerance as the
/// overlap instead moved a plug at rest (`heap-slump`'s rest 0.008 → 0.247 spacing) and those
/// over 2 % sped `huppert-current` to 1.105 of Huppert's rate (1.038 with this rule).
fn allowance(left: f32, overlap: bool) -> f32 {
    if overlap {
        left
    } else {
        left.max(0.0)
    }
}

/// The inputs of [`solve_divergence`] besides the views and the velocities.
#[derive(Debug, Clone, Copy)]
pub struct DivergenceStep<'a> {
    /// Densities at the start of the step (empty: not known), kg/m³. A particle over its rest
    /// density is corrected however few neighbours it has: it is pressed, not filling in.
    pub density: &'a [f32],
    /// Rows whose velocity is given (held particles; empty: none).
    pub held: &'a [bool],
    /// Rigid clusters to project after every iteration, those resting on a collider held as
    /// walls ([`RigidStep`]; `None`: their members are corrected as fluid, and projected later
    /// in the step).
    pub rigid: Option<RigidStep<'a>>,
    /// Iterations to run even when the mean is already within the tolerance: the mean hides a
    /// local compression that the last velocity change made.
    pub min_iterations: u32,
    /// Only the compression rate added since the last constant-density solve counts, above the
    /// rate its velocity had ([`allowance`]; else all of it): neither a standing compression in
    /// the fluid, the density solve's, nor an under-dense particle's return to its rest density
    /// is pushed.
    pub allowances: bool,
    /// The step, s.
    pub dt: f32,
    /// Stopping rules.
    pub control: PressureControl,
}

/// The rigid clusters in a divergence solve after the constant-density solve. A body pressed
/// against a collider ([`RigidClusters::resting`], with the gains the density solve left) is
/// a wall there, its velocity left as the collider contacts set it: the collider carries the
/// push of the melt on it. Moved by that push, the body sank into the ground, where the
/// containment net stopped it one member at a time and squashed its base (the demo's rigid
/// base reached 0.39 spacing from the ground from 0.5; held on the colliders after every
/// iteration instead, it read the same densities as with this rule). Every other body takes
/// the rigid motion of its momentum after every iteration.
#[derive(Debug, Clone, Copy)]
pub struct RigidStep<'a> {
    /// The clusters.
    pub clusters: &'a RigidClusters,
    /// Friction f of each collider, 0–1.
    pub friction: &'a [f32],
    /// The constant-density solve's pressure of each particle, Pa.
    pub pressure: &'a [f32],
}

impl RigidStep<'_> {
    /// Whether particle `i` is a rigid member or has one among its neighbours ([`allowance`]).
    fn touches(&self, fluid: FluidView<'_>, i: usize) -> bool {
        let rigid = &self.clusters.rigid;
        rigid[i] || fluid.neighbours.of(i).iter().any(|&j| rigid[j as usize])
    }
}

/// The start-of-step state and the controls of one constant-density solve.
#[derive(Debug, Clone, Copy)]
pub struct DensityStep<'a> {
    /// Densities at the start of the step, kg/m³.
    pub density: &'a [f32],
    /// The rigid clusters whose velocities are projected after every iteration.
    pub rigid: &'a RigidClusters,
    /// Rows whose velocity is given (held particles; empty: none).
    pub held: &'a [bool],
    /// Each boundary particle's fluid neighbours, for the walls' pressure ([`WallPush`]).
    pub wall_fluid: &'a NeighbourLists,
    /// Gravity, m/s² (the walls' hydrostatic extrapolation).
    pub gravity: Vec3,
    /// The step, s.
    pub dt: f32,
    /// Stopping rules.
    pub control: PressureControl,
}

/// The walls' own pressure in the constant-density solve. With Akinci's boundary term alone a
/// wall pushes a particle with that particle's κᵢ, half the symmetric pair's push, so a column
/// stood on its bottom layer at 1.83–1.87 ρ g H and read its interior pressure gradient 21–29 %
/// steep (V10). Each boundary particle also carries the pressure extrapolated from its fluid
/// neighbours, p_b = Σ_f (p_f + ρ_f g·(x_b − x_f)) W_bf / Σ_f W_bf (Adami, Hu & Adams 2012,
/// eq. 27; [`pressure::boundary_pressure`], as WCSPH's walls), the pair term κᵢ + p_b/ρ0ᵢ² as
/// between fluid particles. The solve's pressure grows over its iterations, pᵢ = ρᵢ² Σ κᵢ, and p_b
/// is extrapolated from that sum after each iteration; each iteration moves the walls' applied
/// pressure the share [`WALL_RELAXATION`] of the way to it and pushes with that change, so the
/// pushes add up to the applied p_b.
/// Rigid members take no part: a body's push on a collider is its own
/// ([`RigidClusters::pressure_gain`]), and they are left out of the mean.
#[derive(Clone, Copy)]
struct WallPush<'a> {
    /// The change of each boundary particle's p_b this iteration, Pa.
    change: &'a [f32],
    /// Rows that get no wall pressure (the rigid members).
    excluded: &'a [bool],
}

/// The pair gradients of one solve and the views they belong to.
#[derive(Clone, Copy)]
struct Pairs<'a> {
    fluid: FluidView<'a>,
    boundary: BoundaryView<'a>,
    fluid_gradient: &'a [Vec3],
    wall_gradient: &'a [Vec3],
}

/// The constant-density solve (Bender & Koschier 2017, Algorithm 3): corrects `velocity` (the
/// velocity after the explicit forces, and with implicit viscosity before that solve:
/// [`super::Simulation`]'s stage 9 says why) until the mean predicted compression
/// max(ρᵢ + dt Dρᵢ/Dt − ρ0ᵢ, 0)/ρ0ᵢ is at most the tolerance, with at least two iterations; the
/// pressure it applied, pᵢ = ρᵢ² Σ κᵢ, goes to `pressure`.
///
/// Rigid clusters take part as fluid whose velocities are projected onto their rigid motion
/// after every iteration, with their push against the colliders raised by
/// [`RigidClusters::pressure_gain`], so a frozen body landing on the ground is stopped as a
/// whole, not one particle layer per iteration. Held rows keep their velocity, as the
/// viscous solve and WCSPH's forces leave it: a particle wall under a load stays a wall.
///
/// Reads `fluid`, `boundary`, `density` (start of step), `rigid`, `held`, the prepared `scratch`;
/// writes `velocity` and `pressure` (Pa).
pub fn solve_density(
    fluid: FluidView<'_>,
    boundary: BoundaryView<'_>,
    step: DensityStep<'_>,
    velocity: &mut [Vec3],
    pressure: &mut Vec<f32>,
    scratch: &mut DfsphScratch,
) -> PressureReport {
    let DensityStep { density, rigid, held, wall_fluid, gravity, dt, control } = step;
    let rigid_motion = rigid.cluster_count() > 0;
    let mut report = PressureReport::default();
    scratch.kappa_sum.fill(0.0);
    scratch.applied_pressure.resize(density.len(), 0.0);
    scratch.wall_pressure.clear();
    scratch.wall_pressure.resize(boundary.position.len(), 0.0);
    let from = WallExtrapolation { wall_fluid, excluded: &rigid.rigid, gravity };
    let inverse_dt_squared = 1.0 / (dt * dt);
    loop {
        let DfsphScratch {
            fluid_gradient, wall_gradient, factor, kappa, kappa_sum, gain, rate, applied_pressure, wall_pressure, wall_pressure_change, ..
        } = &mut *scratch;
        let pairs = Pairs { fluid, boundary, fluid_gradient, wall_gradient };
        let velocity_now = &*velocity;
        let compression = |i: usize, rate: f32| {
            let rest = fluid.rest_density[i];
            let target = rest.max(density[i] - MAX_COMPRESSION_REMOVED_PER_STEP * rest);
            (density[i] + dt * rate - target).max(0.0)
        };
        let error_sum = ordered_sum_mut(rate, |i, r| {
            *r = density_rate(pairs, velocity_now, i);
            f64::from(compression(i, *r) / fluid.rest_density[i])
        });
        report.error = (error_sum / fluid.len().max(1) as f64) as f32;
        let deadband = if report.error <= control.density_tolerance { control.density_tolerance } else { 0.0 };
        kappa.par_iter_mut().enumerate().for_each(|(i, k)| *k = (compression(i, rate[i]) - deadband * fluid.rest_density[i]).max(0.0) * inverse_dt_squared * factor[i]);
        kappa_sum.par_iter_mut().zip(kappa.par_iter()).for_each(|(total, k)| *total += *k);
        let converged = report.error <= control.density_tolerance && report.iterations >= MIN_DENSITY_ITERATIONS;
        if converged || report.iterations >= control.max_iterations {
            // The last κ was measured, not applied.
            let DfsphScratch { kappa, kappa_sum, .. } = &mut *scratch;
            pressure.resize(density.len(), 0.0);
            pressure.par_iter_mut().enumerate().for_each(|(i, p)| *p = density[i] * density[i] * (kappa_sum[i] - kappa[i]));
            return report;
        }
        if rigid_motion {
            rigid.pressure_gain(kappa, fluid.mass, gain);
        }
        applied_pressure.par_iter_mut().enumerate().for_each(|(i, p)| *p = density[i] * density[i] * kappa_sum[i]);
        pressure::boundary_pressure(fluid, boundary, from, density, applied_pressure, wall_pressure_change);
        wall_pressure_change.par_iter_mut().zip(wall_pressure.par_iter_mut()).for_each(|(change, applied)| {
            let target = *change;
            *change = WALL_RELAXATION * (target - *applied);
            *applied += *change;
        });
        let walls = WallPush { change: wall_pressure_change, excluded: &rigid.rigid };
        correct(pairs, kappa, if rigid_motion { gain } else { &[] }, held, Some(walls), dt, velocity);
        if rigid_motion {
            rigid.project(fluid.position, fluid.mass, velocity);
        }
        report.iterations += 1;
    }
}

/// Dρᵢ/Dt = Σⱼ rᵢⱼ mⱼ (vᵢ − vⱼ)·∇Wᵢⱼ + Σᵦ ρ0ᵢ Vᵦ vᵢ·∇Wᵢᵦ (rᵢⱼ = mᵢ/mⱼ: the rate of the
/// number-density sum; colliders at rest).
#[inline]
fn density_rate(pairs: Pairs<'_>, velocity: &[Vec3], i: usize) -> f32 {
    let Pairs { fluid, boundary, fluid_gradient, wall_gradient } = pairs;
    let vi = velocity[i];
    let mut rate = 0.0;
    for (g, &j) in fluid.neighbours.row(fluid_gradient, i).iter().zip(fluid.neighbours.of(i)) {
        rate += fluid.mass_ratio(i, j as usize) * (vi - velocity[j as usize]).dot(*g);
    }
    let wall: Vec3 = boundary.neighbours.row(wall_gradient, i).iter().copied().sum();
    rate + vi.dot(wall)
}

/// vᵢ −= dt (Σⱼ (rᵢⱼκᵢ + κⱼ/rᵢⱼ) mⱼ∇Wᵢⱼ + gᵢκᵢ Σᵦ ρ0ᵢVᵦ∇Wᵢᵦ), rᵢⱼ = mᵢ/mⱼ: gather-style, each
/// particle reads the neighbours' κ and writes only its own velocity. The gains gᵢ (empty: all
/// one) scale the push of the colliders only: a fluid pair keeps the same κ on both sides, so the
/// push between particles (and between bodies) stays antisymmetric and conserves momentum.
/// With `walls`, the boundary particles push with their own change of pressure too,
/// −dt Σᵦ (Δp_b/ρ0ᵢ²) ρ0ᵢVᵦ∇Wᵢᵦ. Rows with `fixed[i]` (empty: none) are left as they are.
fn correct(pairs: Pairs<'_>, kappa: &[f32], wall_gain: &[f32], fixed: &[bool], walls: Option<WallPush<'_>>, dt: f32, velocity: &mut [Vec3]) {
    let Pairs { fluid, boundary, fluid_gradient, wall_gradient } = pairs;
    velocity.par_iter_mut().enumerate().for_each(|(i, v)| {
        if fixed.get(i).copied().unwrap_or(false) {
            return;
        }
        let ki = kappa[i];
        let wall_ki = if wall_gain.is_empty() { ki } else { wall_gain[i] * ki };
        let mut push = Vec3::ZERO;
        for (g, &j) in fluid.neighbours.row(fluid_gradient, i).iter().zip(fluid.neighbours.of(i)) {
            // Unconditional: a pair with both κ zero adds a signed zero to a sum that starts at
            // +0, which leaves it as it was, bit for bit, without a branch to mispredict.
            let ratio = fluid.mass_ratio(i, j as usize);
            push += (ratio * ki + kappa[j as usize] / ratio) * *g;
        }
        let wall_row = boundary.neighbours.row(wall_gradient, i);
        if ki != 0.0 {
            push += wall_ki * wall_row.iter().copied().sum::<Vec3>();
        }
        if let Some(WallPush { change, .. }) = walls.filter(|w| !w.excluded.get(i).copied().unwrap_or(false)) {
            let inverse_rest_squared = 1.0 / (fluid.rest_density[i] * fluid.rest_density[i]);
            for (g, &b) in wall_row.iter().zip(boundary.neighbours.of(i)) {
                push += change[b as usize] * inverse_rest_squared * *g;
            }
        }
        *v -= dt * push;
    });
}
