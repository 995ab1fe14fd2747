//! Read-only views that the pair loops of the stages take, so each stage's inputs are explicit
//! without long argument lists.

use glam::Vec3;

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

    /// xᵢ − x_b for a boundary particle at `boundary_position`, through the nearest image.
    #[inline]
    pub fn wall_offset(&self, xi: Vec3, boundary_position: Vec3) -> Vec3 {
        self.periodicity.minimum_image(xi - boundary_position)
    }
}
