//! Particle state, struct-of-arrays. Derived per-step quantities (density, pressure, viscosity)
//! live in [`super::scratch::Scratch`], not here.

use glam::Vec3;

/// The simulated particles of every object, one entry per particle in each array.
#[derive(Debug, Clone, Default)]
pub struct Particles {
    /// Positions, m.
    pub position: Vec<Vec3>,
    /// Velocities, m/s.
    pub velocity: Vec<Vec3>,
    /// Masses, kg.
    pub mass: Vec<f32>,
    /// Temperatures, °C; empty when the scene has no temperature field. Kept in f64 because a
    /// slow melt adds increments per step far below one f32 ulp of the temperature.
    pub temperature: Vec<f64>,
    /// Index into the simulation's materials.
    pub material: Vec<u16>,
    /// Index of the scene object the particle came from.
    pub object: Vec<u16>,
    /// Stable identifier, unique over the run (exported as USD `ids`).
    pub id: Vec<i64>,
}

impl Particles {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Reorders every array by `order` (new index → old index).
    pub fn permute(&mut self, order: &[u32]) {
        fn apply<T: Copy>(values: &mut Vec<T>, order: &[u32]) {
            if values.is_empty() {
                return;
            }
            let permuted: Vec<T> = order.iter().map(|&old| values[old as usize]).collect();
            *values = permuted;
        }
        apply(&mut self.position, order);
        apply(&mut self.velocity, order);
        apply(&mut self.mass, order);
        apply(&mut self.temperature, order);
        apply(&mut self.material, order);
        apply(&mut self.object, order);
        apply(&mut self.id, order);
    }

    /// Bytes of state per particle (for memory estimates).
    pub const fn state_bytes_per_particle(with_temperature: bool) -> usize {
        2 * std::mem::size_of::<Vec3>()
            + std::mem::size_of::<f32>()
            + if with_temperature { std::mem::size_of::<f64>() } else { 0 }
            + 2 * std::mem::size_of::<u16>()
            + std::mem::size_of::<i64>()
    }
}

/// Boundary particles of the static colliders (Akinci et al. 2012, "Versatile rigid-fluid
/// coupling for incompressible SPH").
#[derive(Debug, Clone, Default)]
pub struct Boundary {
    /// Positions, m.
    pub position: Vec<Vec3>,
    /// Effective volume Vᵦ = 1 / Σ W(xᵦ − xᵦ′) over boundary neighbours (Akinci eq. 4), m³.
    pub volume: Vec<f32>,
    /// Index of the collider each particle belongs to.
    pub collider: Vec<u16>,
}

impl Boundary {
    /// Bytes per boundary particle: position, volume, collider (for memory estimates).
    pub const BYTES_PER_PARTICLE: usize = size_of::<Vec3>() + size_of::<f32>() + size_of::<u16>();

    /// Number of boundary particles.
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// Whether there are no boundary particles.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }
}
