//! Weakly compressible pressure (Tait equation) and the pressure acceleration.

use glam::Vec3;
use rayon::prelude::*;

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

/// Symmetric pressure acceleration of particle `i`:
/// −Σⱼ mⱼ (rᵢⱼ pᵢ/ρᵢ² + pⱼ/(rᵢⱼ ρⱼ²)) ∇W − Σᵦ ρ0ᵢ Vᵦ (pᵢ/ρᵢ²) ∇W, m/s², rᵢⱼ = mᵢ/mⱼ: the
/// number-density form of Solenthaler & Pajarola 2008 (eq. 6, −(1/mᵢ) Σⱼ (pᵢ/δᵢ² + pⱼ/δⱼ²) ∇W
/// with ρ = m δ), the usual form where the masses are equal; the boundary term of Akinci
/// et al. 2012 (eq. 10), in which a boundary particle carries the fluid particle's own pressure
/// term only (the same form the DFSPH solves use), so the bottom fluid layer of a resting column
/// reports about twice the hydrostatic pressure (see the V10 test). Pairwise antisymmetric
/// between fluid particles, so it conserves linear and angular momentum.
///
/// `body` is each particle's rigid cluster ([`super::rigid::RigidClusters::body`]; empty without the rigid
/// limit): pairs inside one body are skipped. Their forces cancel in the body's momentum, but in
/// f32 only to the round-off of forces far larger than their sum: two frozen blocks at rest in
/// contact (WCSPH) lost 9e-5 of Σ m|v| in 2 s to that round-off, 1e-8 without those pairs.
#[inline]
pub fn pressure_acceleration(i: usize, fluid: FluidView<'_>, boundary: BoundaryView<'_>, density: &[f32], pressure: &[f32], body: &[u32]) -> Vec3 {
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
    if pi != 0.0 {
        for &b in boundary.neighbours.of(i) {
            let offset = fluid.wall_offset(xi, boundary.position[b as usize]);
            acceleration -= fluid.rest_density[i] * boundary.volume[b as usize] * pi * kernel.gradient(offset, offset.length());
        }
    }
    acceleration
}
