//! Weakly compressible pressure (Tait equation), the boundary particles' pressure, and the
//! pressure acceleration.

use glam::Vec3;
use rayon::prelude::*;

use super::neighbours::NeighbourLists;
use super::rigid::NOT_RIGID;
use super::view::{BoundaryView, FluidView};

/// Exponent of the Tait equation (Monaghan 1994; Becker & Teschner 2007).
pub const TAIT_EXPONENT: i32 = 7;

/// Tait stiffness B = ρ0 c² / γ for sound speed `sound_speed` (m/s), Pa.
pub fn tait_stiffness(rest_density: f32, sound_speed: f32) -> f32 {
    rest_density * sound_speed * sound_speed / TAIT_EXPONENT as f32
}

/// pᵢ = B ((ρᵢ/ρ0)^γ − 1) with B = ρ0 c²/γ, clamped at 0 so that the under-dense free surface
/// does not pull particles together (Paiva et al. 2009 §3.1; Becker & Teschner 2007 eq. 6).
///
/// Reads `density` and the rest densities; writes `pressure` (Pa).
pub fn tait_pressure(density: &[f32], rest_density: &[f32], sound_speed: f32, pressure: &mut Vec<f32>) {
    pressure.resize(density.len(), 0.0);
    pressure.par_iter_mut().enumerate().for_each(|(i, p)| {
        let ratio = density[i] / rest_density[i];
        *p = (tait_stiffness(rest_density[i], sound_speed) * (ratio.powi(TAIT_EXPONENT) - 1.0)).max(0.0);
    });
}

/// The pressure of each boundary particle, extrapolated from its fluid neighbours so that the
/// wall holds the fluid up at its hydrostatic pressure (Adami, Hu & Adams 2012, eq. 27, walls at
/// rest): p_b = Σ_f (p_f + ρ_f g·(x_b − x_f)) W_bf / Σ_f W_bf, clamped at 0 as the fluid's is;
/// 0 for a boundary particle without fluid neighbours.
///
/// Akinci's boundary term alone (the fluid particle's own pᵢ/ρᵢ²) has to carry the column's
/// weight with half the symmetric pair's push, so the fluid layer on a wall sat at about twice
/// its hydrostatic pressure, and on a ground that excess pushed a spreading melt outward.
///
/// Reads the positions of `fluid` and `boundary`, `from` (the lists, the rows left out, gravity),
/// `density` and `pressure`; writes `boundary_pressure` (Pa).
pub fn boundary_pressure(
    fluid: FluidView<'_>,
    boundary: BoundaryView<'_>,
    from: WallExtrapolation<'_>,
    density: &[f32],
    pressure: &[f32],
    boundary_pressure: &mut Vec<f32>,
) {
    let WallExtrapolation { wall_fluid, excluded, gravity } = from;
    boundary_pressure.resize(boundary.position.len(), 0.0);
    let kernel = fluid.kernel;
    boundary_pressure.par_iter_mut().enumerate().for_each(|(b, pb)| {
        let xb = boundary.position[b];
        let (mut weighted, mut weights) = (0.0f32, 0.0f32);
        for &f in wall_fluid.of(b) {
            let f = f as usize;
            if excluded.get(f).copied().unwrap_or(false) {
                continue;
            }
            let offset = fluid.wall_offset(fluid.position[f], xb);
            let weight = kernel.value(offset.length());
            weighted += (pressure[f] - density[f] * gravity.dot(offset)) * weight;
            weights += weight;
        }
        *pb = if weights > 0.0 { (weighted / weights).max(0.0) } else { 0.0 };
    });
}

/// What [`boundary_pressure`] extrapolates from.
#[derive(Debug, Clone, Copy)]
pub struct WallExtrapolation<'a> {
    /// Each boundary particle's fluid neighbours ([`NeighbourLists::transpose_into`] of the
    /// fluid–boundary lists).
    pub wall_fluid: &'a NeighbourLists,
    /// Rows left out of the mean (empty: none): DFSPH's rigid members, whose push on a
    /// collider is the body's ([`super::rigid::RigidClusters::pressure_gain`]).
    pub excluded: &'a [bool],
    /// Gravity, m/s².
    pub gravity: Vec3,
}

/// Symmetric pressure acceleration of particle `i`:
/// −Σⱼ mⱼ (rᵢⱼ pᵢ/ρᵢ² + pⱼ/(rᵢⱼ ρⱼ²)) ∇W − Σᵦ ρ0ᵢ Vᵦ (pᵢ/ρᵢ² + p_b/ρ0ᵢ²) ∇W, m/s², rᵢⱼ = mᵢ/mⱼ:
/// the number-density form of Solenthaler & Pajarola 2008 (eq. 6, −(1/mᵢ) Σⱼ (pᵢ/δᵢ² + pⱼ/δⱼ²)
/// ∇W with ρ = m δ), the usual form where the masses are equal; the boundary particles are
/// Akinci et al. 2012's (eq. 10, mass ρ0ᵢ Vᵦ) at the extrapolated pressure p_b of
/// [`boundary_pressure`] (Adami et al. 2012), the symmetric pair as between fluid particles.
/// Pairwise antisymmetric between fluid particles, so it conserves linear and angular momentum.
///
/// `body` is each particle's rigid cluster ([`super::rigid::RigidClusters::body`]; empty without the rigid
/// limit): pairs inside one body are skipped. Their forces cancel in the body's momentum, but in
/// f32 only to the round-off of forces far larger than their sum: two frozen blocks at rest in
/// contact (WCSPH) lost 9e-5 of Σ m|v| in 2 s to that round-off, 1e-8 without those pairs.
#[inline]
pub fn pressure_acceleration(i: usize, fluid: FluidView<'_>, boundary: BoundaryView<'_>, pressures: PressureFields<'_>, body: &[u32]) -> Vec3 {
    let PressureFields { density, pressure, boundary_pressure } = pressures;
    let kernel = fluid.kernel;
    let xi = fluid.position[i];
    let pi = pressure[i] / (density[i] * density[i]);
    let own_body = body.get(i).copied().unwrap_or(NOT_RIGID);
    let mut acceleration = Vec3::ZERO;
    for &j in fluid.neighbours.of(i) {
        let j = j as usize;
        let pj = pressure[j] / (density[j] * density[j]);
        if (pi == 0.0 && pj == 0.0) || (own_body != NOT_RIGID && body[j] == own_body) {
            continue;
        }
        let offset = fluid.offset(xi, j);
        let ratio = fluid.mass_ratio(i, j);
        acceleration -= fluid.mass[j] * (ratio * pi + pj / ratio) * kernel.gradient(offset, offset.length());
    }
    let rest_density = fluid.rest_density[i];
    for &b in boundary.neighbours.of(i) {
        let b = b as usize;
        let pb = boundary_pressure[b] / (rest_density * rest_density);
        if pi == 0.0 && pb == 0.0 {
            continue;
        }
        let offset = fluid.wall_offset(xi, boundary.position[b]);
        acceleration -= rest_density * boundary.volume[b] * (pi + pb) * kernel.gradient(offset, offset.length());
    }
    acceleration
}

/// The fields [`pressure_acceleration`] reads.
#[derive(Debug, Clone, Copy)]
pub struct PressureFields<'a> {
    /// Density of each particle, kg/m³.
    pub density: &'a [f32],
    /// Pressure of each particle, Pa.
    pub pressure: &'a [f32],
    /// Pressure of each boundary particle ([`boundary_pressure`]), Pa.
    pub boundary_pressure: &'a [f32],
}
