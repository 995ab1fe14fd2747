//! Time integration and the state guard.

use glam::Vec3;
use rayon::prelude::*;

use super::material::Material;

/// v ← v + dt a (the explicit forces, before the implicit solves correct v).
///
/// Reads `acceleration`; writes `velocity`.
pub fn kick(dt: f32, acceleration: &[Vec3], velocity: &mut [Vec3]) {
    velocity.par_iter_mut().zip(acceleration.par_iter()).for_each(|(v, a)| *v += dt * *a);
}

/// x ← x + dt v (after the velocity updates) for every particle not in a rigid cluster
/// (`rigid` empty: none is), which [`super::rigid::RigidClusters::drift`] moves.
///
/// Reads `velocity`, `rigid`; writes `position`.
pub fn drift(dt: f32, velocity: &[Vec3], rigid: &[bool], position: &mut [Vec3]) {
    position.par_iter_mut().zip(velocity.par_iter()).enumerate().for_each(|(i, (x, v))| {
        if !rigid.get(i).copied().unwrap_or(false) {
            *x += dt * *v;
        }
    });
}

/// T ← T + dt_thermal · dT/dt, in enthalpy: the heat dt_thermal · dT/dt · c(T) per kilogram enters
/// each particle through [`Material::temperature_after`], so a step across the solidus or liquidus
/// pays the latent heat exactly.
///
/// Reads `rate`, the particles' `material` indices into `materials`; writes `temperature`.
pub fn advance_temperature(dt_thermal: f64, rate: &[f64], materials: &[Material], material: &[u16], temperature: &mut [f64]) {
    temperature.par_iter_mut().zip(rate.par_iter()).zip(material.par_iter()).for_each(|((t, r), &m)| {
        let material = &materials[m as usize];
        *t = material.temperature_after(*t, dt_thermal * r * material.apparent_specific_heat(*t));
    });
}

/// Whether a step's result is acceptable: every value finite, and no particle moved further than
/// `max_displacement` (m) — a step that breaks the CFL condition is redone with a smaller dt.
pub fn state_is_sound(
    position: &[Vec3],
    velocity: &[Vec3],
    temperature: &[f64],
    saved_position: &[Vec3],
    max_displacement: f32,
) -> bool {
    let limit = max_displacement * max_displacement;
    let motion_ok = position
        .par_iter()
        .zip(velocity.par_iter())
        .zip(saved_position.par_iter())
        .all(|((x, v), x0)| x.is_finite() && v.is_finite() && (*x - *x0).length_squared() <= limit);
    motion_ok && temperature.par_iter().all(|t| t.is_finite())
}
