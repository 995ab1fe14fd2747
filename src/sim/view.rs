//! Read-only views that the pair loops of the stages take, so each stage's inputs are explicit
//! without long argument lists.

use glam::{Vec3, Vec4};

use super::domain::Periodicity;
use super::kernel::Kernel;
use super::neighbours::NeighbourLists;

/// The fluid particles and their neighbourhoods.
#[derive(Clone, Copy)]
pub struct FluidView<'a> {
    /// Positions, m.
    pub position: &'a [Vec3],
    /// Masses, kg.
    pub mass: &'a [f32],
    /// Rest density of each particle's material, kg/m³.
    pub rest_density: &'a [f32],
    /// Particle–particle neighbours (self excluded).
    pub neighbours: &'a NeighbourLists,
    /// The kernel.
    pub kernel: &'a Kernel,
    /// The periodic axes of the domain ([`Periodicity::NONE`] without one).
    pub periodicity: &'a Periodicity,
    /// Whether every particle has the same mass (one rest density): then the mass ratios of the
    /// multi-density pair forms are 1 and are not computed.
    pub uniform_mass: bool,
}

/// The boundary particles near the fluid.
#[derive(Clone, Copy)]
pub struct BoundaryView<'a> {
    /// Positions, m.
    pub position: &'a [Vec3],
    /// Akinci volumes, m³.
    pub volume: &'a [f32],
    /// Collider index of each boundary particle.
    pub collider: &'a [u16],
    /// Boundary neighbours of each fluid particle.
    pub neighbours: &'a NeighbourLists,
}

impl FluidView<'_> {
    /// Whether every mass in `mass` is the same (stops at the first that differs).
    pub fn masses_are_uniform(mass: &[f32]) -> bool {
        mass.windows(2).all(|pair| pair[0] == pair[1])
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// mᵢ/mⱼ, the factor by which the pair forms of Solenthaler & Pajarola (2008) differ from
    /// the usual mass-weighted ones (exactly 1 with uniform masses).
    #[inline]
    pub fn mass_ratio(&self, i: usize, j: usize) -> f32 {
        if self.uniform_mass { 1.0 } else { self.mass[i] / self.mass[j] }
    }

    /// xᵢ − xⱼ for particle i at `xi` and neighbour `j`, through the nearest periodic image.
    #[inline]
    pub fn offset(&self, xi: Vec3, j: usize) -> Vec3 {
        self.periodicity.minimum_image(xi - self.position[j])
    }

    /// Calls `visit(k, count, offset, distance)` for the neighbours of particle `i` in list
    /// order, four at a time: places k..k + count of the row (`count` < 4 only in the last
    /// block), their offsets xᵢ − xⱼ (nearest image) as x, y and z lanes, and their distances.
    /// Lanes past `count` hold an offset of one support radius, where the kernel vanishes. Each
    /// lane holds the scalar path's value bit for bit, so a stage can take the kernel four pairs
    /// at a time ([`Kernel::values`], [`Kernel::gradients`]) and keep its sums.
    #[inline]
    pub fn for_each_four(&self, i: usize, mut visit: impl FnMut(usize, usize, [Vec4; 3], Vec4)) {
        let xi = self.position[i];
        let pad = Vec3::new(self.kernel.support_radius(), 0.0, 0.0);
        for (block, neighbours) in self.neighbours.of(i).chunks(4).enumerate() {
            let lane = |l: usize| neighbours.get(l).map_or(pad, |&j| self.offset(xi, j as usize));
            let (a, b, c, d) = (lane(0), lane(1), lane(2), lane(3));
            let offset = [Vec4::new(a.x, b.x, c.x, d.x), Vec4::new(a.y, b.y, c.y, d.y), Vec4::new(a.z, b.z, c.z, d.z)];
            let squared = offset[0] * offset[0] + offset[1] * offset[1] + offset[2] * offset[2];
            let distance = Vec4::from_array(squared.to_array().map(f32::sqrt));
            visit(4 * block, neighbours.len(), offset, distance);
        }
    }

    /// xᵢ − x_b for a boundary particle at `boundary_position`, through the nearest image.
    #[inline]
    pub fn wall_offset(&self, xi: Vec3, boundary_position: Vec3) -> Vec3 {
        self.periodicity.minimum_image(xi - boundary_position)
    }
}
