//! SPH density by summation with the boundary contribution of Akinci et al. 2012.

use rayon::prelude::*;

use super::view::{BoundaryView, FluidView};

/// ρᵢ = mᵢ (W(0) + Σⱼ W(xᵢ − xⱼ)) + Σᵦ ρ0ᵢ Vᵦ W(xᵢ − xᵦ): the particle's own mass times its
/// number density (Solenthaler & Pajarola 2008, eq. 5), so that a particle beside a denser or
/// lighter material keeps its own rest density where the usual Σⱼ mⱼ Wᵢⱼ would count the
/// neighbours' masses (too dense on the light side of an interface, too light on the heavy
/// side: the two push apart). With one material the two sums are the same. The boundary term is
/// Akinci et al. 2012, eq. 6, with ψᵦ = ρ0 Vᵦ.
///
/// Reads positions, masses, rest densities and neighbours of `fluid`, positions and volumes of
/// `boundary`; writes `density` (kg/m³). Returns the smallest distance between two fluid
/// particles (m; infinite without pairs), which flags coincident particles
/// ([`super::coincident`]) at no extra pass.
pub fn compute_density(fluid: FluidView<'_>, boundary: BoundaryView<'_>, density: &mut Vec<f32>) -> f32 {
    density.resize(fluid.len(), 0.0);
    let kernel = fluid.kernel;
    let self_weight = kernel.value(0.0);
    density
        .par_iter_mut()
        .enumerate()
        .map(|(i, rho)| {
            let xi = fluid.position[i];
            let mut sum = fluid.mass[i] * self_weight;
            let mut closest = f32::INFINITY;
            fluid.for_each_four(i, |_, count, _, distance| {
                let weight = kernel.values(distance);
                for lane in 0..count {
                    closest = closest.min(distance[lane]);
                    sum += fluid.mass[i] * weight[lane];
                }
            });
            let mut walls = 0.0;
            for &b in boundary.neighbours.of(i) {
                walls += boundary.volume[b as usize] * kernel.value((fluid.wall_offset(xi, boundary.position[b as usize])).length());
            }
            *rho = sum + fluid.rest_density[i] * walls;
            closest
        })
        .reduce(|| f32::INFINITY, f32::min)
}
