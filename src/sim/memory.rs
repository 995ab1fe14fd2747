//! What a run holds in memory, from the layouts of its arrays: each structure states what it keeps per
//! particle and per neighbour pair next to its fields ([`Particles::state_bytes_per_particle`],
//! [`Scratch::bytes_per_particle`], the DFSPH and CG scratch, the neighbour lists and grid, the rigid
//! clusters, the export buffers), and this module adds them up for the methods a scene uses, with the
//! number of neighbour pairs from the kernel support. A change to any of those layouts changes the
//! estimate with it.
//!
//! The peak is the arrays that live through a run plus the largest temporary one stage holds on top
//! (building the neighbour lists keeps a second copy of every pair), plus the program itself (code,
//! shared libraries, thread stacks), which `viscomelt check` reads from its own process. The OpenVDB
//! level sets and surface meshes (`[output] vdb`, `mesh`) are not counted. `tests/memory.rs` compares the
//! estimate with the peak RSS of a real run at 10k particles, `viscomelt bench --only memory` at 100k and
//! 1M.

use std::f64::consts::PI;

use glam::Vec3;

use super::dfsph::DfsphScratch;
use super::neighbours::{NeighbourLists, SpatialGrid};
use super::particles::{Boundary, Particles};
use super::scratch::Scratch;
use crate::scene::{HeatSolver, PressureSolver, RigidMode, Scene, ViscositySolver, ViscousOperator};

/// Largest estimated heap a scene may need before anything is sampled (the particle-count guard): beyond
/// it the spacing is almost certainly a unit mistake. 64 GiB is about 45 million particles with every
/// solver on.
pub const MAX_ESTIMATED_BYTES: f64 = 64.0 * GIB;

/// Bytes in a GiB.
pub const GIB: f64 = 1024.0 * 1024.0 * 1024.0;

/// Which arrays a scene's methods fill. "Possible" methods count: `auto` may switch to the implicit
/// solvers in any step, and their vectors then stay allocated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Methods {
    /// Particles move (`[solver] motion`).
    pub motion: bool,
    /// A temperature field exists.
    pub temperature: bool,
    /// The heat equation is solved.
    pub heat: bool,
    /// Heat sources exist (a power density per particle).
    pub heat_sources: bool,
    /// Implicit heat is possible (`implicit` or `auto`).
    pub implicit_heat: bool,
    /// Implicit viscosity is possible (`implicit` or `auto`, with motion).
    pub implicit_viscosity: bool,
    /// DFSPH (with motion).
    pub dfsph: bool,
    /// Some material is non-Newtonian.
    pub non_newtonian: bool,
    /// Strain and rotation rates are computed (non-Newtonian materials or the strain operator).
    pub strain_rate: bool,
    /// The rigid limit is on (with motion).
    pub rigid: bool,
    /// The export gathers velocities.
    pub export_velocity: bool,
    /// The export gathers temperatures.
    pub export_temperature: bool,
    /// The export gathers melt fractions.
    pub export_phase: bool,
}

impl Methods {
    /// The methods `scene` uses.
    pub fn of_scene(scene: &Scene) -> Self {
        let solver = &scene.solver;
        let motion = solver.motion;
        let heat = scene.needs_heat_solve();
        let non_newtonian = scene.materials.iter().any(|m| !m.resolve().is_newtonian());
        let viscous = scene.computes_viscosity();
        Self {
            motion,
            temperature: scene.has_temperature(),
            heat,
            heat_sources: heat && scene.thermal.as_ref().is_some_and(|t| !t.sources.is_empty()),
            implicit_heat: heat && matches!(solver.heat, HeatSolver::Implicit | HeatSolver::Auto),
            implicit_viscosity: motion && viscous && solver.viscosity != ViscositySolver::Explicit,
            dfsph: motion && solver.pressure == PressureSolver::Dfsph,
            non_newtonian,
            strain_rate: viscous && (non_newtonian || (motion && solver.viscous_operator == ViscousOperator::Strain)),
            rigid: motion && solver.rigid == RigidMode::Auto,
            export_velocity: scene.wants(crate::scene::PointAttribute::Velocity),
            export_temperature: scene.wants(crate::scene::PointAttribute::Temperature),
            export_phase: scene.wants(crate::scene::PointAttribute::Phase),
        }
    }

    /// Bytes per particle that live through a run: state, per-particle setup arrays, scratch, the grid
    /// and the list offsets, and the export's gathered frame.
    pub fn bytes_per_particle(&self) -> usize {
        let mut bytes = Particles::state_bytes_per_particle(self.temperature) + Scratch::bytes_per_particle(self);
        // Rest density, and the sources' power density.
        bytes += size_of::<f32>() + if self.heat_sources { size_of::<f64>() } else { 0 };
        // Grid entry and up to 4 table slots per 8 particles (a cell of one support radius holds 8 on the
        // lattice); offsets of both neighbour lists.
        bytes += SpatialGrid::BYTES_PER_ENTRY + SpatialGrid::BYTES_PER_SLOT / 2 + 2 * NeighbourLists::BYTES_PER_ROW;
        bytes + self.export_bytes_per_particle()
    }

    /// The export's gathered frame (positions, ids, the requested attributes), kept between frames.
    fn export_bytes_per_particle(&self) -> usize {
        let attributes = [(self.export_velocity, size_of::<Vec3>()), (self.export_temperature, size_of::<f32>()), (self.export_phase, size_of::<f32>())];
        size_of::<Vec3>() + size_of::<i64>() + attributes.iter().filter(|(on, _)| *on).map(|(_, bytes)| bytes).sum::<usize>()
    }

    /// Bytes per fluid pair that live through a run.
    pub fn bytes_per_pair(&self) -> usize {
        NeighbourLists::BYTES_PER_PAIR + Scratch::bytes_per_pair(self)
    }

    /// Bytes per fluid–boundary pair that live through a run: with motion, the pair is also kept
    /// transposed, in each boundary particle's list of fluid neighbours.
    pub fn bytes_per_wall_pair(&self) -> usize {
        let transposed = if self.motion { NeighbourLists::BYTES_PER_PAIR } else { 0 };
        NeighbourLists::BYTES_PER_PAIR + Scratch::bytes_per_wall_pair(self) + transposed
    }

    /// Bytes per boundary particle: its arrays, its entry and table share in the boundary grid,
    /// and with motion the row offset of its fluid neighbours and its pressure
    /// ([`super::pressure::boundary_pressure`]; DFSPH also keeps the change of an iteration).
    pub fn bytes_per_boundary_particle(&self) -> usize {
        let pressure = match (self.motion, self.dfsph) {
            (false, _) => 0,
            (true, false) => size_of::<f32>() + NeighbourLists::BYTES_PER_ROW,
            (true, true) => DfsphScratch::BYTES_PER_BOUNDARY_PARTICLE + NeighbourLists::BYTES_PER_ROW,
        };
        Boundary::BYTES_PER_PARTICLE + SpatialGrid::BYTES_PER_ENTRY + SpatialGrid::BYTES_PER_SLOT / 2 + pressure
    }

    /// The largest temporary, per particle with `pairs_per_particle` fluid pairs: building the fluid
    /// lists (a second copy of every pair), a solver's row list ([`NeighbourLists::rows_mut`]), or the
    /// periodic reordering along the Morton curve (keys, the order, one field being permuted).
    pub fn transient_bytes_per_particle(&self, pairs_per_particle: f64) -> f64 {
        let build = NeighbourLists::BUILD_BYTES_PER_ROW as f64 + NeighbourLists::BUILD_BYTES_PER_PAIR as f64 * pairs_per_particle;
        let rows = NeighbourLists::ROWS_MUT_BYTES_PER_ROW as f64;
        let reorder = (size_of::<(u64, u32)>() + size_of::<u32>() + size_of::<Vec3>()) as f64;
        build.max(rows).max(reorder)
    }
}

/// Mean number of neighbours within the support radius of a particle inside a fluid at rest density:
/// (4π/3)(support / spacing)³ − 1 (32.5 for a support of two spacings). The rest lattice has fewer (26);
/// a flowing melt has about this many.
pub fn pairs_per_particle(support_radius: f32, particle_spacing: f32) -> f64 {
    let ratio = f64::from(support_radius) / f64::from(particle_spacing);
    4.0 / 3.0 * PI * ratio.powi(3) - 1.0
}

/// The estimate for one run, with its parts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemoryEstimate {
    /// Simulated particles.
    pub particles: usize,
    /// Boundary particles.
    pub boundary_particles: usize,
    /// Fluid pairs per particle (from the kernel support).
    pub pairs_per_particle: f64,
    /// Fluid–boundary pairs in all.
    pub wall_pairs: f64,
    /// Bytes per particle, per fluid pair and per fluid–boundary pair that live through the run.
    pub bytes_per_particle: usize,
    /// See `bytes_per_particle`.
    pub bytes_per_pair: usize,
    /// See `bytes_per_particle`.
    pub bytes_per_wall_pair: usize,
    /// Bytes per boundary particle.
    pub bytes_per_boundary_particle: usize,
    /// The largest temporary, bytes per particle.
    pub transient_bytes_per_particle: f64,
}

impl MemoryEstimate {
    /// The estimate for `particles` particles and `boundary_particles` boundary particles with
    /// `wall_pairs` fluid–boundary pairs, for `methods` and a kernel of `support_radius`.
    pub fn new(methods: &Methods, particles: usize, boundary_particles: usize, wall_pairs: f64, support_radius: f32, particle_spacing: f32) -> Self {
        let pairs = pairs_per_particle(support_radius, particle_spacing);
        Self {
            particles,
            boundary_particles,
            pairs_per_particle: pairs,
            wall_pairs,
            bytes_per_particle: methods.bytes_per_particle(),
            bytes_per_pair: methods.bytes_per_pair(),
            bytes_per_wall_pair: methods.bytes_per_wall_pair(),
            bytes_per_boundary_particle: methods.bytes_per_boundary_particle(),
            transient_bytes_per_particle: methods.transient_bytes_per_particle(pairs),
        }
    }

    /// Heap bytes per particle at the peak, pairs included (boundary excluded).
    pub fn peak_bytes_per_particle(&self) -> f64 {
        self.bytes_per_particle as f64 + self.pairs_per_particle * self.bytes_per_pair as f64 + self.transient_bytes_per_particle
    }

    /// Heap bytes at the peak.
    pub fn heap_bytes(&self) -> f64 {
        self.particles as f64 * self.peak_bytes_per_particle()
            + self.wall_pairs * self.bytes_per_wall_pair as f64
            + self.boundary_particles as f64 * self.bytes_per_boundary_particle as f64
    }
}

/// The resident memory of this process now, bytes (Linux: `/proc/self/statm`); `None` elsewhere.
pub fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * page_size())
}

#[cfg(unix)]
fn page_size() -> u64 {
    // SAFETY: sysconf has no preconditions.
    u64::try_from(unsafe { libc::sysconf(libc::_SC_PAGESIZE) }).unwrap_or(4096)
}

#[cfg(not(unix))]
fn page_size() -> u64 {
    4096
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::dfsph::DfsphScratch;

    #[test]
    fn a_support_of_two_spacings_holds_thirty_two_and_a_half_neighbours() {
        assert!((pairs_per_particle(2.0, 1.0) - 32.510_321_638).abs() < 1e-6);
    }

    #[test]
    fn the_implicit_solvers_and_dfsph_add_their_pair_arrays() {
        let explicit = Methods { motion: true, ..Methods::default() };
        let everything = Methods { motion: true, temperature: true, heat: true, implicit_heat: true, implicit_viscosity: true, dfsph: true, ..Methods::default() };
        assert_eq!(explicit.bytes_per_pair(), 4);
        assert_eq!(everything.bytes_per_pair(), 4 + DfsphScratch::BYTES_PER_PAIR + 4 + 8);
        assert!(everything.bytes_per_particle() > explicit.bytes_per_particle() + 9 * 8 + 5 * 12 + 36);
    }
}
