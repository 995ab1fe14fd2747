//! Coincident particles: pairs closer than [`COINCIDENT_FRACTION`] of the spacing.
//!
//! No pair force can separate two particles on one point: the kernel gradient vanishes at zero
//! distance, so they feel identical forces and stay together, and the density there can never
//! fall to rest density. DFSPH then pushes the neighbours away with corrections that scale as
//! 1/dt, and the run fails. Such points come from input, not from the flow (overlapping point
//! caches, positions set through the API): each coincident pair is moved apart by
//! [`SEPARATION_FRACTION`] of the spacing along a direction drawn from a hash of the two ids, so
//! the result does not depend on the particle order or the thread count. Velocities are
//! untouched: momentum is unchanged, and the pressure solve releases the compression as it would
//! any other.

use glam::Vec3;
use rayon::prelude::*;

use super::view::FluidView;

/// Pairs closer than this fraction of the spacing count as coincident.
pub const COINCIDENT_FRACTION: f32 = 1e-3;

/// Each coincident pair ends this fraction of the spacing apart (before the other pairs'
/// moves); a particle moves at most half of it in all.
pub const SEPARATION_FRACTION: f32 = 0.5;

/// A unit vector from the ids of a pair, the same for (a, b) and (b, a) up to the sign that
/// points from the smaller id to the larger.
fn pair_direction(a: i64, b: i64) -> Vec3 {
    let (low, high) = if a < b { (a, b) } else { (b, a) };
    let mut state = (low as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (high as u64).rotate_left(29);
    let mut next = || {
        // SplitMix64 (Steele, Lea & Flood 2014).
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    // Uniform on the sphere: z uniform in [−1, 1], azimuth uniform.
    let z = 2.0 * next() - 1.0;
    let azimuth = 2.0 * std::f64::consts::PI * next();
    let radial = (1.0 - z * z).max(0.0).sqrt();
    let direction = Vec3::new((radial * azimuth.cos()) as f32, (radial * azimuth.sin()) as f32, z as f32);
    if a < b { direction } else { -direction }
}

/// The displacement of every particle that moves coincident particles apart. Returns how many
/// particles have one.
///
/// Reads fluid positions and neighbours, `id`; writes `displacement` (m; zero for the rest).
pub fn displacements(fluid: FluidView<'_>, id: &[i64], particle_spacing: f32, displacement: &mut Vec<Vec3>) -> usize {
    let threshold_squared = (COINCIDENT_FRACTION * particle_spacing).powi(2);
    let step = 0.5 * SEPARATION_FRACTION * particle_spacing;
    displacement.resize(fluid.len(), Vec3::ZERO);
    displacement
        .par_iter_mut()
        .enumerate()
        .map(|(i, d)| {
            let xi = fluid.position[i];
            let mut sum = Vec3::ZERO;
            for &j in fluid.neighbours.of(i) {
                let j = j as usize;
                if fluid.offset(xi, j).length_squared() < threshold_squared {
                    sum += pair_direction(id[i], id[j]);
                }
            }
            *d = if sum == Vec3::ZERO { Vec3::ZERO } else { step * sum.clamp_length_max(1.0) };
            usize::from(sum != Vec3::ZERO)
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::pair_direction;

    #[test]
    fn pair_directions_are_unit_and_antisymmetric() {
        for (a, b) in [(0, 1), (5, 3), (1_000_000, 7), (42, 43)] {
            let forward = pair_direction(a, b);
            assert!((forward.length() - 1.0).abs() < 1e-6, "{forward}");
            assert_eq!(forward, -pair_direction(b, a));
        }
        assert!(pair_direction(0, 1).dot(pair_direction(0, 2)) < 0.999, "different pairs, different directions");
    }
}
