//! Heat: conduction between particles (Cleary & Monaghan 1999, "Conduction modelling using
//! smoothed particle hydrodynamics", J. Comput. Phys. 148, eq. 26), conduction from
//! fixed-temperature colliders, Newton exchange with the air at the free surface, and volumetric
//! sources.
//!
//! The pair term uses 4 kᵢ kⱼ/(kᵢ + kⱼ) (twice the harmonic mean), which keeps the flux
//! continuous across a conductivity jump; it is antisymmetric, so Σ mᵢ cᵢ Tᵢ changes only by
//! what crosses the boundary. dTᵢ/dt = −Σⱼ wᵢⱼ (Tᵢ − Tⱼ) + external terms, and explicit Euler
//! keeps every temperature inside its neighbours' range (the maximum principle) while
//! dt Σⱼ wᵢⱼ ≤ 1: the step limit reported here.

use glam::{Vec3, Vec4};
use rayon::prelude::*;

use super::kernel::{Kernel, Lanes};
use super::material::Material;
use super::view::{BoundaryView, FluidView};
use super::viscosity::PAIR_REGULARISATION;

/// Heat-exchange settings in force for a step.
#[derive(Clone, Copy)]
pub struct HeatTerms<'a> {
    /// SPH density, kg/m³.
    pub density: &'a [f32],
    /// Material index of each particle.
    pub material: &'a [u16],
    /// Materials.
    pub materials: &'a [Material],
    /// Fixed temperature of each collider (`None`: insulating).
    pub collider_temperature: &'a [Option<f64>],
    /// Air temperature, °C.
    pub ambient: f64,
    /// Newton transfer coefficient at the free surface, W/(m²·K).
    pub surface_transfer: f64,
    /// Volumetric source power at each particle, W/m³ (empty: no sources).
    pub source_power_density: &'a [f64],
    /// smoothing_length², m².
    pub smoothing_length_squared: f32,
    /// Response of the pair Laplacian on the rest lattice
    /// ([`Kernel::pair_laplacian_lattice_response`]), which the conductances are divided by.
    pub lattice_response: f32,
    /// [`area_calibration`] for the kernel and spacing.
    pub area_calibration: f32,
}

/// A particle's exposed surface area, m², from the colour-field gradient: Aᵢ = C Vᵢ |Σⱼ Vⱼ ∇W|
/// over fluid and boundary neighbours. The gradient of the smoothed indicator integrates to the
/// surface area (|∇c| is a surface delta), so Σ Aᵢ approximates the free surface, and faces
/// resting on a collider are covered by its boundary particles. The discrete gradient
/// under-counts that integral, so C ([`area_calibration`]) makes a flat lattice face come out
/// at exactly its area. Values under a tenth of a lattice face (interior noise) count as interior.
///
/// The fluid sum is taken block by block in the conduction loops' own pass over the neighbours
/// ([`ColourGradient::add_four`]), which have the offsets and distances at hand.
#[derive(Debug, Clone, Copy, Default)]
pub struct ColourGradient(Vec3);

impl ColourGradient {
    /// Adds Vⱼ ∇Wᵢⱼ of one block of [`FluidView::for_each_four`]: `neighbours` its particles,
    /// `offset` and `distance` its lanes.
    #[inline]
    pub fn add_four(&mut self, fluid: FluidView<'_>, density: &[f32], neighbours: &[u32], offset: [Vec4; 3], distance: Vec4) {
        let [x, y, z] = fluid.kernel.gradients(offset, distance);
        for (lane, &j) in neighbours.iter().enumerate() {
            let j = j as usize;
            self.0 += fluid.mass[j] / density[j] * Vec3::new(x[lane], y[lane], z[lane]);
        }
    }

    /// Aᵢ, m²: the fluid sum gathered so far, the boundary's share added.
    pub fn exposed_area(self, i: usize, fluid: FluidView<'_>, boundary: BoundaryView<'_>, density: &[f32], particle_spacing: f32, calibration: f32) -> f32 {
        let xi = fluid.position[i];
        let mut colour_gradient = self.0;
        for &b in boundary.neighbours.of(i) {
            let offset = fluid.wall_offset(xi, boundary.position[b as usize]);
            colour_gradient += boundary.volume[b as usize] * fluid.kernel.gradient(offset, offset.length());
        }
        let area = calibration * fluid.mass[i] / density[i] * colour_gradient.length();
        if area < 0.1 * particle_spacing * particle_spacing { 0.0 } else { area }
    }
}

/// C such that a flat face of a lattice at `particle_spacing` gets an exposed area of exactly
/// one lattice face per surface column: spacing² / Σₖ V |∇c| over the layers of a half-space
/// lattice (with lattice volumes V = 1/Σ W).
pub fn area_calibration(kernel: &super::kernel::Kernel, particle_spacing: f32) -> f32 {
    let reach = (kernel.support_radius() / particle_spacing).ceil() as i32;
    let volume = 1.0 / kernel.lattice_sum(particle_spacing);
    let mut column = 0.0f32;
    for layer in 0..=reach {
        // Particle at depth (layer + ½) spacings under the face; the half-space fills z < 0.
        let z = -(layer as f32 + 0.5) * particle_spacing;
        let mut gradient = 0.0f32;
        for i in -reach..=reach {
            for j in -reach..=reach {
                for k in 0..=(2 * reach + 1) {
                    let other = glam::Vec3::new(i as f32 * particle_spacing, j as f32 * particle_spacing, -(k as f32 + 0.5) * particle_spacing);
                    let offset = glam::Vec3::new(0.0, 0.0, z) - other;
                    gradient += volume * kernel.gradient(offset, offset.length()).z;
                }
            }
        }
        column += volume * gradient.abs();
    }
    particle_spacing * particle_spacing / column
}

/// The pair shape factor −x·∇W(r)/(r² + ε) ≥ 0 at `offset` (Cleary & Monaghan 1999, eq. 26),
/// divided by the pair Laplacian's response on the rest lattice `lattice_response`
/// ([`Kernel::pair_laplacian_lattice_response`]) so that the conduction is exact there, 1/m⁴;
/// ε = `regularisation` keeps coincident particles finite.
#[inline]
pub fn conduction_shape(kernel: &Kernel, offset: Vec3, regularisation: f32, lattice_response: f32) -> f64 {
    let distance_squared = offset.length_squared();
    let distance = distance_squared.sqrt();
    -f64::from(shape_over_response(kernel.derivative(distance), distance, distance_squared, regularisation)) / f64::from(lattice_response)
}

/// W′(r) r/(r² + ε), the f32 part of [`conduction_shape`], for one pair or four lanes.
#[inline]
fn shape_over_response<T: Lanes>(slope: T, distance: T, distance_squared: T, regularisation: f32) -> T {
    slope * distance / (distance_squared + T::splat(regularisation))
}

/// [`conduction_shape`] of four offsets, given as x, y and z lanes, at their distances: each
/// lane the scalar value bit for bit.
#[inline]
pub fn conduction_shapes(kernel: &Kernel, offset: [Vec4; 3], distance: Vec4, regularisation: f32, lattice_response: f32) -> [f64; 4] {
    let distance_squared = offset[0] * offset[0] + offset[1] * offset[1] + offset[2] * offset[2];
    let shape = shape_over_response(kernel.derivatives(distance), distance, distance_squared, regularisation);
    shape.to_array().map(|s| -f64::from(s) / f64::from(lattice_response))
}

/// 4kᵢkⱼ/(kᵢ + kⱼ), W/(m·K): twice the harmonic mean of two conductivities (0 if both are 0).
#[inline]
pub fn harmonic_conductivity(conductivity_i: f64, conductivity_j: f64) -> f64 {
    if conductivity_i + conductivity_j > 0.0 { 4.0 * conductivity_i * conductivity_j / (conductivity_i + conductivity_j) } else { 0.0 }
}

/// [`harmonic_conductivity`] of every pair of `materials`, row-major: the pair loops look a
/// pair's value up instead of dividing per pair (a scene has a few materials).
pub fn harmonic_conductivities(materials: &[Material]) -> Vec<f64> {
    let conductivity = |m: &Material| m.properties.conductivity;
    materials.iter().flat_map(|a| materials.iter().map(move |b| harmonic_conductivity(conductivity(a), conductivity(b)))).collect()
}

/// Conductance Gᵢⱼ = Vᵢ Vⱼ · 4kᵢkⱼ/(kᵢ + kⱼ) · shape between two particles, W/K, given the pair's
/// [`harmonic_conductivity`]: symmetric in i and j, so the pair flux Gᵢⱼ (Tⱼ − Tᵢ) is
/// antisymmetric and conserves heat.
#[inline]
pub fn pair_conductance(volume_i: f64, volume_j: f64, harmonic_conductivity: f64, shape: f64) -> f64 {
    volume_i * volume_j * harmonic_conductivity * shape
}

/// Conductance between a particle and a fixed-temperature collider particle, W/K. The collider
/// conducts like the material touching it (4k²/(2k) = 2k), with its temperature mirrored,
/// T_b = 2 T_wall − Tᵢ, so that the wall temperature holds at the collider's surface, half a
/// spacing in front of its particle layer: twice the plain pair flux.
#[inline]
pub fn collider_conductance(volume_i: f64, collider_volume: f64, conductivity_i: f64, shape: f64) -> f64 {
    volume_i * collider_volume * 4.0 * conductivity_i * shape
}

/// Heating rate of every particle.
///
/// Reads fluid positions, masses, neighbours, `temperature`, boundary particles and `terms`;
/// writes `rate` (dT/dt on the thermal clock, K/s) and `external_power` (W gained from
/// colliders, air and sources, for the energy balance). Returns max Σⱼ wᵢⱼ (1/s) for the
/// explicit step limit.
pub fn heating_rate(
    fluid: FluidView<'_>,
    boundary: BoundaryView<'_>,
    terms: HeatTerms<'_>,
    temperature: &[f64],
    particle_spacing: f32,
    rate: &mut Vec<f64>,
    external_power: &mut Vec<f64>,
) -> f64 {
    let n = fluid.len();
    rate.resize(n, 0.0);
    external_power.resize(n, 0.0);
    let kernel = fluid.kernel;
    let regularisation = PAIR_REGULARISATION * terms.smoothing_length_squared;
    let exchanges_with_air = terms.surface_transfer > 0.0;
    let harmonic = harmonic_conductivities(terms.materials);
    rate.par_iter_mut()
        .zip(external_power.par_iter_mut())
        .enumerate()
        .map(|(i, (rate_i, power_i))| {
            let xi = fluid.position[i];
            let ti = temperature[i];
            let material = &terms.materials[terms.material[i] as usize];
            let ki = material.properties.conductivity;
            let heat_capacity = f64::from(fluid.mass[i]) * material.apparent_specific_heat(ti);
            let volume_i = f64::from(fluid.mass[i] / terms.density[i]);
            // Power into particle i (W) and its diagonal weight Σ wᵢⱼ · (mᵢ cᵢ).
            let mut internal = 0.0f64;
            let mut diagonal = 0.0f64;
            let harmonic = &harmonic[terms.material[i] as usize * terms.materials.len()..];
            let neighbours = fluid.neighbours.of(i);
            let mut colour = ColourGradient::default();
            fluid.for_each_four(i, |k, count, offset, distance| {
                if exchanges_with_air {
                    colour.add_four(fluid, terms.density, &neighbours[k..k + count], offset, distance);
                }
                let shapes = conduction_shapes(kernel, offset, distance, regularisation, terms.lattice_response);
                for (lane, &shape) in shapes.iter().enumerate().take(count) {
                    let j = neighbours[k + lane] as usize;
                    let volume_j = f64::from(fluid.mass[j] / terms.density[j]);
                    let conductance = pair_conductance(volume_i, volume_j, harmonic[terms.material[j] as usize], shape);
                    internal += conductance * (temperature[j] - ti);
                    diagonal += conductance;
                }
            });
            let mut external = 0.0f64;
            for &b in boundary.neighbours.of(i) {
                let b = b as usize;
                let Some(wall_temperature) = terms.collider_temperature[boundary.collider[b] as usize] else { continue };
                let shape = conduction_shape(kernel, fluid.wall_offset(xi, boundary.position[b]), regularisation, terms.lattice_response);
                let conductance = collider_conductance(volume_i, f64::from(boundary.volume[b]), ki, shape);
                external += conductance * (wall_temperature - ti);
                diagonal += conductance;
            }
            if exchanges_with_air {
                let area = f64::from(colour.exposed_area(i, fluid, boundary, terms.density, particle_spacing, terms.area_calibration));
                external += terms.surface_transfer * area * (terms.ambient - ti);
                diagonal += terms.surface_transfer * area;
            }
            if let Some(&source) = terms.source_power_density.get(i) {
                external += source * f64::from(fluid.mass[i]) / f64::from(fluid.rest_density[i]);
            }
            *rate_i = (internal + external) / heat_capacity;
            *power_i = external;
            diagonal / heat_capacity
        })
        .reduce(|| 0.0, f64::max)
}
