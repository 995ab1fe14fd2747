//! [`Simulation`]: state, settings and the step.

use std::time::Instant;

use glam::Vec3;
use rayon::prelude::*;

use crate::mesh::{Primitive, TriMesh};
use crate::scene::{HeatSolver, PressureSolver, RigidMode, Scene, ViscositySolver, ViscousOperator};

use super::SimError;
use super::heat::{self, HeatTerms};
use super::integrate;
use super::kernel::Kernel;
use super::material::Material;
use super::dfsph::{self, PressureControl};
use super::neighbours::{Neighbourhood, SpatialGrid, find_neighbours, morton_order};
use super::particles::{Boundary, Particles};
use super::pressure;
use super::rigid::{ColliderContact, RigidCriterion};
use super::scratch::Scratch;
use super::setup::{self, Containment};
use super::stats::{FrameStats, Stage, StageTimes};
use super::sum::ordered_sum;
use super::timestep::{self, StepLimits};
use super::view::{BoundaryView, FluidView};
use super::viscosity::{self, ViscousTerms};
use super::no_slip::NoSlipWall;
use super::domain::Periodicity;
use super::implicit_heat;
use super::implicit_viscosity::{self, SolveControl};
use super::density;
use super::coincident;
use super::checkpoint::{CheckpointError, StateVisitor};

/// Heat settings of a scene that solves the heat equation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeatSettings {
    /// Air temperature, °C.
    pub ambient: f64,
    /// Newton transfer coefficient, W/(m²·K).
    pub surface_transfer: f64,
    /// Thermal clock factor.
    pub time_scale: f64,
    /// Calibration of the exposed-area estimate (see [`heat::area_calibration`]).
    pub area_calibration: f32,
    /// Explicit, implicit ([`implicit_heat`]) or `auto`; never `off` here (no heat solve then).
    pub solver: HeatSolver,
}

/// Everything about the scene that a step needs, resolved once.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Lattice spacing, m (also the smoothing length).
    pub particle_spacing: f32,
    /// The kernel, support radius 2 × particle_spacing.
    pub kernel: Kernel,
    /// Gravity, m/s².
    pub gravity: Vec3,
    /// WCSPH sound speed, m/s.
    pub sound_speed: f32,
    /// Courant number.
    pub cfl: f64,
    /// Largest step, s.
    pub max_dt: f64,
    /// Frames per second.
    pub fps: f64,
    /// Frames 1..=frames.
    pub frames: u32,
    /// `false`: particles do not move (heat only).
    pub motion: bool,
    /// Whether any material's viscosity depends on the strain rate.
    pub non_newtonian: bool,
    /// Whether any material's viscosity depends on temperature (through J).
    pub temperature_dependent: bool,
    /// Heat solve, if any.
    pub heat: Option<HeatSettings>,
    /// Periodic axes of the scene's `[domain]` ([`Periodicity::NONE`] without one).
    pub periodicity: Periodicity,
    /// Temperature of every particle when the scene has no temperature field, °C.
    pub uniform_temperature: f64,
    /// Pressure solver.
    pub pressure: PressureSolver,
    /// DFSPH tolerances and iteration cap.
    pub pressure_control: PressureControl,
    /// Rigid limit for frozen clusters.
    pub rigid: RigidMode,
    /// Creep allowed over the rest of the animation before a frozen particle moves rigidly, as a
    /// fraction of the spacing.
    pub rigid_creep_fraction: f64,
    /// Viscosity solver as asked for.
    pub viscosity: ViscositySolver,
    /// Whether the viscous term and the collider friction are computed
    /// ([`crate::Scene::computes_viscosity`]).
    pub viscous: bool,
    /// Discretisation of the viscous term.
    pub viscous_operator: ViscousOperator,
    /// Response of the pair Laplacian on the rest lattice
    /// ([`Kernel::pair_laplacian_lattice_response`]).
    pub lattice_response: f32,
    /// Implicit viscosity: relative CG tolerance.
    pub viscosity_tolerance: f64,
    /// Implicit viscosity: CG iteration cap.
    pub viscosity_max_iterations: u32,
}

/// Simulated time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Clock {
    /// Time, s.
    pub time: f64,
    /// The frame whose time has last been reached (1 at t = 0).
    pub frame: u32,
    /// Steps taken since the start.
    pub steps: u64,
}

/// Solver work counted since the last frame boundary ([`Simulation::solver_work`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolverWork {
    /// Implicit viscosity CG iterations.
    pub cg_iterations: u32,
    /// Implicit heat CG iterations.
    pub heat_iterations: u32,
    /// DFSPH constant-density iterations.
    pub pressure_iterations: u32,
    /// DFSPH divergence iterations.
    pub divergence_iterations: u32,
    /// The worst final mean error of a constant-density solve.
    pub density_solve_error: f32,
}

impl SolverWork {
    /// Counts a constant-density solve: its iterations, and its final error if the worst yet.
    fn count_density_solve(&mut self, report: dfsph::PressureReport) {
        self.pressure_iterations += report.iterations;
        self.density_solve_error = self.density_solve_error.max(report.error);
    }
}

/// A collider as the solver sees it.
#[derive(Debug, Clone, Copy)]
struct ColliderState {
    friction: f32,
    temperature: Option<f64>,
    containment: Containment,
}

/// Setup facts worth reporting.
#[derive(Debug, Clone, Default)]
pub struct SetupReport {
    /// Particles per object.
    pub particles_per_object: Vec<usize>,
    /// Open (boundary) edges of each object's mesh.
    pub open_edges: Vec<usize>,
    /// Fraction of each object's lattice points whose inside test was undecidable.
    pub ambiguous_fraction: Vec<f64>,
    /// Triangles of each object's mesh flipped to agree with the rest of their shell.
    pub reoriented: Vec<usize>,
    /// Particles of each object left out because they started inside an earlier object or a collider.
    pub covered: Vec<setup::Covered>,
}

/// A running simulation of one scene.
pub struct Simulation {
    settings: Settings,
    materials: Vec<Material>,
    object_names: Vec<String>,
    particles: Particles,
    rest_density: Vec<f32>,
    source_power_density: Vec<f64>,
    /// Particles whose velocity the caller prescribes ([`Simulation::hold`]; empty: none).
    held: Vec<bool>,
    boundary: Boundary,
    boundary_grid: SpatialGrid,
    colliders: Vec<ColliderState>,
    collider_temperature: Vec<Option<f64>>,
    collider_friction: Vec<f32>,
    /// Each collider's no-slip mirror for the viscous drag of its boundary particles.
    no_slip: Vec<NoSlipWall>,
    neighbourhood: Neighbourhood,
    scratch: Scratch,
    clock: Clock,
    /// The last step's dt (the divergence solve of the next step uses it), s.
    last_dt: f64,
    setup_report: SetupReport,
    pool: Option<rayon::ThreadPool>,
    neighbours_current: bool,
    initial_thermal_energy: f64,
    heat_in: f64,
    counters: SolverWork,
    frame_stats: FrameStats,
    run_times: StageTimes,
}

/// Steps between reorderings of the particles along the Morton curve.
const REORDER_INTERVAL: u64 = 64;

/// Attempts at one step, each with a quarter of the previous dt, before giving up.
const MAX_RETRIES: u32 = 12;

impl Simulation {
    /// Sets up a scene: loads and samples every object, samples the colliders.
    pub fn new(scene: &Scene) -> Result<Self, SimError> {
        Self::with_meshes(scene, Vec::new())
    }

    /// Like [`Simulation::new`], with meshes given as arrays for some objects (by object index)
    /// instead of read from their files: what a DCC hands over.
    pub fn with_meshes(scene: &Scene, mut meshes: Vec<(usize, TriMesh)>) -> Result<Self, SimError> {
        let pool = match scene.solver.threads {
            0 => None,
            threads => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .map_err(|e| SimError::Threads { threads, message: e.to_string() })?,
            ),
        };
        let mut build = || Self::build(scene, &mut meshes);
        let mut simulation = match &pool {
            Some(pool) => pool.install(build)?,
            None => build()?,
        };
        simulation.pool = pool;
        Ok(simulation)
    }

    fn build(scene: &Scene, meshes: &mut Vec<(usize, TriMesh)>) -> Result<Self, SimError> {
        let particle_spacing = scene.scene.particle_spacing as f32;
        let kernel = Kernel::new(scene.solver.kernel, 2.0 * particle_spacing);
        let lattice_volume = 1.0 / kernel.lattice_sum(particle_spacing);
        let materials: Vec<Material> = scene
            .materials
            .iter()
            .map(|spec| {
                let properties = spec.resolve();
                Material {
                    name: spec.name.clone(),
                    properties,
                    jump_interpolation: spec.jump_interpolation.unwrap_or_default(),
                    gnf: super::rheology::Gnf::of(&properties),
                    rest_density: properties.density as f32,
                    particle_mass: properties.density as f32 * lattice_volume,
                }
            })
            .collect();
        let with_temperature = scene.has_temperature();
        let thermal = scene.thermal_or_default();

        let mut particles = Particles::default();
        let mut report = SetupReport::default();
        let mut initial_speed = 0.0f64;
        let collider_regions = setup::collider_regions(scene)?;
        let mut regions: Vec<setup::ObjectRegion> = Vec::with_capacity(scene.objects.len());
        let mut lattice_corner = None;
        for (index, object) in scene.objects.iter().enumerate() {
            let preloaded = meshes.iter().position(|(i, _)| *i == index).map(|k| meshes.swap_remove(k).1);
            let mut sampled = setup::sample_object(scene, object, thermal.ambient, with_temperature, preloaded, lattice_corner)?;
            lattice_corner.get_or_insert(sampled.lattice_corner);
            let earlier: Vec<_> = scene.objects.iter().zip(&regions).collect();
            let covered = setup::remove_covered(&mut sampled, object, &earlier, &collider_regions)?;
            let material = scene.material_index(&object.material).expect("validated: material exists");
            let count = sampled.positions.len();
            let velocity = Vec3::new(object.velocity[0] as f32, object.velocity[1] as f32, object.velocity[2] as f32);
            initial_speed = initial_speed.max(f64::from(velocity.length()));
            let first_id = particles.len() as i64;
            particles.position.extend_from_slice(&sampled.positions);
            particles.velocity.extend(std::iter::repeat_n(velocity, count));
            particles.mass.extend(std::iter::repeat_n(materials[material].particle_mass, count));
            particles.temperature.extend_from_slice(&sampled.temperatures);
            particles.material.extend(std::iter::repeat_n(material as u16, count));
            particles.object.extend(std::iter::repeat_n(index as u16, count));
            particles.id.extend(first_id..first_id + count as i64);
            report.particles_per_object.push(count);
            report.open_edges.push(sampled.open_edges);
            report.ambiguous_fraction.push(sampled.ambiguous as f64 / sampled.tested.max(1) as f64);
            report.reoriented.push(sampled.reoriented);
            report.covered.push(covered);
            regions.push(sampled.region);
        }

        let bounds = particles
            .position
            .iter()
            .fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
        let reach = setup::reach_of(bounds, kernel.support_radius());
        let (boundary, containment) = setup::sample_colliders(scene, &scene.colliders, &collider_regions, reach, &kernel)?;
        let colliders: Vec<ColliderState> = scene
            .colliders
            .iter()
            .zip(containment)
            .map(|(c, containment)| ColliderState { friction: c.friction as f32, temperature: c.temperature, containment })
            .collect();
        let mut boundary_grid = SpatialGrid::default();
        boundary_grid.build(&boundary.position, kernel.support_radius());

        let gravity = Vec3::new(scene.scene.gravity[0] as f32, scene.scene.gravity[1] as f32, scene.scene.gravity[2] as f32);
        let sound_speed = scene.solver.sound_speed.unwrap_or_else(|| {
            // Fastest expected flow: free fall from the top of the objects to the lowest collider
            // (or the objects' own bottom), or the fastest initial velocity.
            let floor = colliders
                .iter()
                .filter_map(|c| match c.containment {
                    Containment::Ground { height } => Some(height),
                    Containment::Inside { min, .. } => Some(min.z),
                    Containment::None => None,
                })
                .fold(bounds.0.z, f32::min);
            let drop = f64::from((bounds.1.z - floor).max(0.0));
            let free_fall = (2.0 * f64::from(gravity.length()) * drop).sqrt();
            (10.0 * free_fall.max(initial_speed)).max(1.0)
        }) as f32;

        let non_newtonian = materials.iter().any(|m| !m.properties.is_newtonian());
        let periodicity = scene.domain.as_ref().map_or(Periodicity::NONE, |domain| {
            let min = Vec3::new(domain.min[0] as f32, domain.min[1] as f32, domain.min[2] as f32);
            let max = Vec3::new(domain.max[0] as f32, domain.max[1] as f32, domain.max[2] as f32);
            Periodicity { min, length: max - min, periodic: [0, 1, 2].map(|k| domain.is_periodic(k)) }
        });
        particles.position.iter_mut().for_each(|x| *x = periodicity.wrap(*x));
        let heat = scene.needs_heat_solve().then_some(HeatSettings {
            ambient: thermal.ambient,
            surface_transfer: scene.thermal.as_ref().map_or(0.0, |t| t.surface_transfer),
            time_scale: thermal.time_scale,
            area_calibration: heat::area_calibration(&kernel, particle_spacing),
            solver: scene.solver.heat,
        });
        let settings = Settings {
            particle_spacing,
            kernel,
            gravity,
            sound_speed,
            cfl: scene.solver.cfl,
            max_dt: scene.solver.max_dt,
            fps: scene.scene.fps,
            frames: scene.scene.frames,
            motion: scene.solver.motion,
            non_newtonian,
            temperature_dependent: non_newtonian && with_temperature,
            heat,
            periodicity,
            uniform_temperature: thermal.ambient,
            pressure: scene.solver.pressure,
            pressure_control: PressureControl {
                density_tolerance: scene.solver.density_tolerance as f32,
                divergence_tolerance: scene.solver.divergence_tolerance as f32,
                max_iterations: scene.solver.pressure_max_iterations,
            },
            rigid: scene.solver.rigid,
            rigid_creep_fraction: scene.solver.rigid_creep_fraction,
            viscosity: scene.solver.viscosity,
            viscous: scene.computes_viscosity(),
            viscous_operator: scene.solver.viscous_operator,
            lattice_response: kernel.pair_laplacian_lattice_response(particle_spacing, viscosity::PAIR_REGULARISATION * particle_spacing * particle_spacing),
            viscosity_tolerance: scene.solver.viscosity_tolerance,
            viscosity_max_iterations: scene.solver.viscosity_max_iterations,
        };

        let rest_density: Vec<f32> = particles.material.iter().map(|&m| materials[m as usize].rest_density).collect();
        let source_power_density = match (&settings.heat, &scene.thermal) {
            (Some(_), Some(thermal)) if !thermal.sources.is_empty() => {
                let regions: Vec<(Primitive, f64)> =
                    thermal.sources.iter().map(|s| (setup::primitive_of(&s.region), s.power_density)).collect();
                particles
                    .position
                    .iter()
                    .map(|p| regions.iter().filter(|(r, _)| r.contains(*p)).map(|(_, q)| q).sum())
                    .collect()
            }
            _ => Vec::new(),
        };
        let collider_temperature = colliders.iter().map(|c| c.temperature).collect();
        let collider_friction = colliders.iter().map(|c| c.friction).collect();
        let gap = CONTAINMENT_GAP * settings.particle_spacing;
        let no_slip = scene.colliders.iter().map(|spec| NoSlipWall { surface: setup::wall_surface(spec), nearest: gap }).collect();
        let mut simulation = Self {
            settings,
            materials,
            object_names: scene.objects.iter().map(|o| o.name.clone()).collect(),
            particles,
            rest_density,
            source_power_density,
            held: Vec::new(),
            boundary,
            boundary_grid,
            colliders,
            collider_temperature,
            collider_friction,
            no_slip,
            neighbourhood: Neighbourhood::default(),
            scratch: Scratch::default(),
            clock: Clock { time: 0.0, frame: 1, steps: 0 },
            last_dt: 0.0,
            setup_report: report,
            pool: None,
            neighbours_current: false,
            initial_thermal_energy: 0.0,
            heat_in: 0.0,
            counters: SolverWork::default(),
            frame_stats: FrameStats::default(),
            run_times: StageTimes::default(),
        };
        simulation.initial_thermal_energy = simulation.thermal_energy();
        // The first divergence solve has no previous step: it uses the step that gravity alone
        // would allow.
        let gravity_step = dfsph::FORCE_COEFFICIENT * f64::from(particle_spacing / simulation.settings.gravity.length().max(f32::MIN_POSITIVE)).sqrt();
        simulation.last_dt = simulation.settings.max_dt.min(gravity_step);
        if !simulation.settings.non_newtonian {
            let Self { particles, materials, settings, scratch, .. } = &mut simulation;
            viscosity::update_viscosity(&[], &particles.temperature, settings.uniform_temperature, &particles.material, materials, &mut scratch.viscosity);
        }
        simulation.frame_stats = simulation.measure_frame(FrameStats { frame: 1, ..FrameStats::default() });
        Ok(simulation)
    }

    /// The memory a run of this simulation needs at its peak ([`super::memory`]): the arrays of
    /// `methods` for these particle counts, with the fluid–boundary pairs of the current positions.
    pub fn memory_estimate(&self, methods: &super::memory::Methods) -> super::memory::MemoryEstimate {
        let support_radius = self.settings.kernel.support_radius();
        let mut lists = super::neighbours::NeighbourLists::default();
        find_neighbours(&self.particles.position, None, &self.boundary_grid, support_radius, false, &self.settings.periodicity, &mut lists);
        let wall_pairs = lists.pair_count() as f64;
        super::memory::MemoryEstimate::new(methods, self.particles.len(), self.boundary.len(), wall_pairs, support_radius, self.settings.particle_spacing)
    }

    /// Resolved settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The particle state.
    pub fn particles(&self) -> &Particles {
        &self.particles
    }

    /// Mutable particle state (hooks may set temperatures and velocities between steps).
    pub fn particles_mut(&mut self) -> &mut Particles {
        self.neighbours_current = false;
        &mut self.particles
    }

    /// The boundary particles.
    pub fn boundary(&self) -> &Boundary {
        &self.boundary
    }

    /// Materials, indexed by `Particles::material`.
    pub fn materials(&self) -> &[Material] {
        &self.materials
    }

    /// Object names, indexed by `Particles::object`.
    pub fn object_names(&self) -> &[String] {
        &self.object_names
    }

    /// The clock.
    pub fn clock(&self) -> Clock {
        self.clock
    }

    /// Facts from setup (particle counts, mesh openness).
    pub fn setup_report(&self) -> &SetupReport {
        &self.setup_report
    }

    /// Per-particle SPH density of the last step, kg/m³ (empty before the first step).
    pub fn density(&self) -> &[f32] {
        &self.scratch.density
    }

    /// The solvers' iterations since the last frame boundary: [`Simulation::advance_frame`] moves
    /// them into the frame's statistics; steps taken with [`Simulation::step`] alone add up.
    pub fn solver_work(&self) -> SolverWork {
        self.counters
    }

    /// Per-particle pressure of the last step, Pa (empty without motion).
    pub fn pressure(&self) -> &[f32] {
        &self.scratch.pressure
    }

    /// Per-particle dynamic viscosity of the last step, Pa·s.
    pub fn viscosity(&self) -> &[f32] {
        &self.scratch.viscosity
    }

    /// Per-particle viscous acceleration A v + s of the last step's start state, m/s², explicit
    /// whatever the solver. Σ mᵢ aᵢ over a set of particles is the viscous force the rest exert
    /// on it (the pairs inside the set cancel): a plate of held particles reads its drag.
    pub fn explicit_viscous_acceleration(&self) -> &[Vec3] {
        &self.scratch.explicit_viscous
    }

    /// Statistics of the last finished frame (frame 1: the initial state).
    pub fn frame_stats(&self) -> &FrameStats {
        &self.frame_stats
    }

    /// Wall time per stage since the start.
    pub fn run_times(&self) -> &StageTimes {
        &self.run_times
    }

    /// Time of frame `frame`, s.
    pub fn frame_time(&self, frame: u32) -> f64 {
        f64::from(frame.saturating_sub(1)) / self.settings.fps
    }

    /// Whether every frame of the scene has been simulated.
    pub fn finished(&self) -> bool {
        self.clock.frame >= self.settings.frames
    }

    /// Melt fraction of every particle (1 where there is no temperature field: the material is
    /// taken as it is).
    pub fn melt_fraction(&self) -> Vec<f32> {
        let p = &self.particles;
        (0..p.len())
            .map(|i| {
                let t = p.temperature.get(i).copied().unwrap_or(self.settings.uniform_temperature);
                self.materials[p.material[i] as usize].melt_fraction(t) as f32
            })
            .collect()
    }

    /// Σ m (c T + L u), J (0 without a temperature field).
    pub fn thermal_energy(&self) -> f64 {
        let p = &self.particles;
        (0..p.temperature.len())
            .map(|i| f64::from(p.mass[i]) * self.materials[p.material[i] as usize].specific_enthalpy(p.temperature[i]))
            .sum()
    }

    /// Runs `work` on the simulation's thread pool (all cores when `threads = 0`).
    fn on_pool<T: Send>(&mut self, work: impl FnOnce(&mut Self) -> T + Send) -> T {
        match self.pool.take() {
            Some(pool) => {
                let result = pool.install(|| work(self));
                self.pool = Some(pool);
                result
            }
            None => work(self),
        }
    }

    /// Holds the particles with `held[i]` (in the current particle order; empty releases all):
    /// their velocity is the caller's. Forces do not change it, and the implicit viscosity solve
    /// and DFSPH's pressure solves take it as given, like a moving wall, so walls made of
    /// particles (REFERENCES.md V1, V2, V4) stay no-slip however long the step; their positions
    /// drift with it. A hook may set both after each step ([`Simulation::advance_frame_with`]).
    pub fn hold(&mut self, held: Vec<bool>) -> Result<(), SimError> {
        if !held.is_empty() && held.len() != self.particles.len() {
            return Err(SimError::HoldLength { flags: held.len(), particles: self.particles.len() });
        }
        self.held = held;
        Ok(())
    }

    /// Simulates up to the next frame time, landing on it exactly; returns that frame's stats.
    pub fn advance_frame(&mut self) -> Result<&FrameStats, SimError> {
        self.advance_frame_with(&mut |_| Ok(()))
    }

    /// [`Simulation::advance_frame`], calling `after_step` after every step (a substep hook
    /// may read and change the particles).
    pub fn advance_frame_with(
        &mut self,
        after_step: &mut (dyn FnMut(&mut Self) -> Result<(), SimError> + Send),
    ) -> Result<&FrameStats, SimError> {
        let started = Instant::now();
        let target = self.frame_time(self.clock.frame + 1);
        let mut stats = FrameStats { frame: self.clock.frame + 1, dt_min: f64::INFINITY, ..FrameStats::default() };
        let before = self.run_times;
        loop {
            let remaining = target - self.clock.time;
            let (dt, retries, landed) = self.on_pool(|sim| sim.step(remaining))?;
            stats.substeps += 1;
            stats.retries += retries;
            stats.dt_min = stats.dt_min.min(dt);
            stats.dt_max = stats.dt_max.max(dt);
            let counters = std::mem::take(&mut self.counters);
            stats.cg_iterations += counters.cg_iterations;
            stats.heat_iterations += counters.heat_iterations;
            stats.pressure_iterations += counters.pressure_iterations;
            stats.divergence_iterations += counters.divergence_iterations;
            stats.density_solve_error = stats.density_solve_error.max(f64::from(counters.density_solve_error));
            after_step(self)?;
            if landed {
                self.clock.time = target;
                break;
            }
        }
        self.clock.frame += 1;
        let mut stages = self.run_times;
        for stage in Stage::ALL {
            if let (Some(now), Some(then)) = (stages.get(stage), before.get(stage)) {
                stages.seconds[stage as usize] = Some(now - then);
            }
        }
        stats.stages = stages;
        stats.wall_seconds = started.elapsed().as_secs_f64();
        self.frame_stats = self.on_pool(|sim| sim.measure_frame(stats));
        Ok(&self.frame_stats)
    }

    /// Adds the end-of-frame measurements to `stats`.
    fn measure_frame(&self, mut stats: FrameStats) -> FrameStats {
        let p = &self.particles;
        let gravity = self.settings.gravity;
        stats.time = self.clock.time;
        stats.rigid_particles = self.scratch.rigid.rigid_count();
        stats.rigid_clusters = self.scratch.rigid.cluster_count();
        stats.max_speed = p.velocity.par_iter().map(|v| f64::from(v.length())).reduce(|| 0.0, f64::max);
        stats.kinetic_energy = ordered_sum(p.len(), |i| 0.5 * f64::from(p.mass[i]) * f64::from(p.velocity[i].length_squared()));
        stats.potential_energy = ordered_sum(p.len(), |i| -f64::from(p.mass[i]) * f64::from(gravity.dot(p.position[i])));
        let total_mass: f64 = p.mass.iter().map(|&m| f64::from(m)).sum();
        let melt = self.melt_fraction();
        stats.melted_fraction = (0..p.len()).map(|i| f64::from(p.mass[i]) * f64::from(melt[i])).sum::<f64>() / total_mass.max(f64::MIN_POSITIVE);
        if !p.temperature.is_empty() {
            stats.thermal_energy = self.thermal_energy();
            stats.heat_in = self.heat_in;
            stats.energy_balance_residual = (stats.thermal_energy - self.initial_thermal_energy) - self.heat_in;
        }
        if !self.scratch.density.is_empty() {
            let errors: Vec<f64> = (0..p.len()).map(|i| f64::from(self.scratch.density[i] / self.rest_density[i] - 1.0)).collect();
            stats.density_error_mean = errors.iter().map(|e| e.max(0.0)).sum::<f64>() / errors.len() as f64;
            stats.density_error_max = errors.iter().copied().fold(0.0, f64::max);
        }
        stats
    }

    /// Times `work` as `stage`.
    fn timed<T>(times: &mut StageTimes, stage: Stage, work: impl FnOnce() -> T) -> T {
        let started = Instant::now();
        let result = work();
        times.add(stage, started.elapsed().as_secs_f64());
        result
    }

    /// One step of at most `remaining` seconds: returns (dt taken, retries, whether it landed on
    /// `remaining`). It reads as the algorithm (DESIGN.md §1, §3): one call per stage, each
    /// stage's doc naming what it reads and writes and the paper it follows. Stages a scene does
    /// not need do not run (no divergence solve with WCSPH, no rheology for Newtonian scenes, no
    /// rigid clusters with `rigid = "off"`, no heat for isothermal scenes).
    pub fn step(&mut self, remaining: f64) -> Result<(f64, u32, bool), SimError> {
        let motion = self.settings.motion;
        let dfsph = motion && self.settings.pressure == PressureSolver::Dfsph;
        if motion || !self.neighbours_current {
            self.update_neighbours();
        }
        let closest = self.compute_density();
        if motion && closest < coincident::COINCIDENT_FRACTION * self.settings.particle_spacing && self.separate_coincident() > 0 {
            self.update_neighbours();
            self.compute_density();
        }
        if dfsph {
            self.correct_divergence();
        }
        if self.settings.viscous && (self.settings.non_newtonian || (motion && self.settings.viscous_operator == ViscousOperator::Strain)) {
            self.update_viscosity();
        }
        if motion && self.settings.rigid == RigidMode::Auto {
            self.find_rigid_clusters();
        }
        let mut limits = StepLimits::only(self.settings.max_dt);
        let implicit_viscosity = motion && self.compute_forces(&mut limits);
        let implicit_heat = self.settings.heat.is_some() && self.compute_heating(&mut limits);
        let (dt, landed) = timestep::land_on_frame(limits.smallest().0, remaining);
        let (dt, retries, landed) = self.advance(dt, landed, implicit_viscosity, implicit_heat)?;
        self.last_dt = dt;
        self.clock.time += dt;
        self.clock.steps += 1;
        Ok((dt, retries, landed))
    }

    /// Stage 1: the grid and the fluid and boundary neighbour lists (with motion also each
    /// boundary particle's fluid neighbours, for the walls' pressure), reordering the particles along the Morton curve
    /// every [`REORDER_INTERVAL`] steps (with every per-particle array that outlives a step).
    /// Without motion the lists never change and are built once.
    fn update_neighbours(&mut self) {
        let Self { settings, particles, rest_density, source_power_density, held, boundary, boundary_grid, scratch, neighbourhood, clock, .. } = self;
        let support_radius = settings.kernel.support_radius();
        Self::timed(&mut self.run_times, Stage::Neighbours, || {
            if settings.motion && clock.steps % REORDER_INTERVAL == 0 {
                let order = morton_order(&particles.position, support_radius);
                particles.permute(&order);
                let permute_f32 = |values: &mut Vec<f32>| *values = order.iter().map(|&old| values[old as usize]).collect();
                permute_f32(rest_density);
                if !held.is_empty() {
                    *held = order.iter().map(|&old| held[old as usize]).collect();
                }
                if !settings.non_newtonian {
                    permute_f32(&mut scratch.viscosity);
                }
                if scratch.pressure.len() == order.len() {
                    permute_f32(&mut scratch.pressure);
                }
                if !source_power_density.is_empty() {
                    *source_power_density = order.iter().map(|&old| source_power_density[old as usize]).collect();
                }
                let permute_vec3 = |values: &mut Vec<Vec3>| *values = order.iter().map(|&old| values[old as usize]).collect();
                if !scratch.viscous_acceleration.is_empty() {
                    permute_vec3(&mut scratch.viscous_acceleration);
                }
            }
            neighbourhood.grid.build(&particles.position, support_radius);
            let periodicity = &settings.periodicity;
            find_neighbours(&particles.position, Some(&neighbourhood.grid), &neighbourhood.grid, support_radius, true, periodicity, &mut neighbourhood.fluid);
            find_neighbours(&particles.position, Some(&neighbourhood.grid), boundary_grid, support_radius, false, periodicity, &mut neighbourhood.boundary);
            if settings.motion {
                neighbourhood.boundary.transpose_into(boundary.len(), &mut neighbourhood.wall_fluid);
            }
        });
        self.neighbours_current = !self.settings.motion;
    }

    /// Stage 2b (only when the density pass found two particles closer than
    /// [`coincident::COINCIDENT_FRACTION`] of the spacing): moves coincident particles apart
    /// ([`coincident`]), which no pair force can do. Returns how many moved (then the neighbour
    /// lists and densities are redone).
    fn separate_coincident(&mut self) -> usize {
        let (fluid, _) = views(&self.particles.position, &self.particles.mass, &self.rest_density, &self.neighbourhood, &self.boundary, &self.settings.kernel, &self.settings.periodicity);
        let (id, spacing, displacement) = (&self.particles.id, self.settings.particle_spacing, &mut self.scratch.displacement);
        let moved = Self::timed(&mut self.run_times, Stage::Neighbours, || coincident::displacements(fluid, id, spacing, displacement));
        if moved > 0 {
            let periodicity = self.settings.periodicity;
            self.particles.position.par_iter_mut().zip(self.scratch.displacement.par_iter()).for_each(|(x, d)| *x = periodicity.wrap(*x + *d));
        }
        moved
    }

    /// Stage 2: SPH density by summation with the Akinci boundary term ([`density`]). Returns
    /// the smallest fluid pair distance, m.
    fn compute_density(&mut self) -> f32 {
        let (fluid, walls) = views(&self.particles.position, &self.particles.mass, &self.rest_density, &self.neighbourhood, &self.boundary, &self.settings.kernel, &self.settings.periodicity);
        let density = &mut self.scratch.density;
        Self::timed(&mut self.run_times, Stage::Density, || density::compute_density(fluid, walls, density))
    }

    /// Stage 3 (DFSPH): the stiffness factors, then the divergence solve on the velocities
    /// (Bender & Koschier 2017, Algorithm 1 line 11), with the previous step's dt.
    fn correct_divergence(&mut self) {
        let (fluid, walls) = views(&self.particles.position, &self.particles.mass, &self.rest_density, &self.neighbourhood, &self.boundary, &self.settings.kernel, &self.settings.periodicity);
        let (scratch, velocity, counters, held) = (&mut self.scratch, &mut self.particles.velocity, &mut self.counters, &self.held);
        let (dt, control) = (self.last_dt as f32, self.settings.pressure_control);
        Self::timed(&mut self.run_times, Stage::Pressure, || {
            dfsph::prepare(fluid, walls, &mut scratch.dfsph);
            let step = dfsph::DivergenceStep { density: &[], held, rigid: None, min_iterations: 0, allowances: false, dt, control };
            let report = dfsph::solve_divergence(fluid, walls, step, velocity, &mut scratch.dfsph);
            counters.divergence_iterations += report.iterations;
        });
    }

    /// Stages 4–5 (non-Newtonian scenes, and the `Strain` operator's rotation rates): the
    /// corrected strain rate and rotation rate, then the GNF viscosity η(γ̇, J(T)) of every
    /// particle ([`viscosity`]).
    fn update_viscosity(&mut self) {
        let (fluid, walls) = views(&self.particles.position, &self.particles.mass, &self.rest_density, &self.neighbourhood, &self.boundary, &self.settings.kernel, &self.settings.periodicity);
        let (particles, scratch, settings, materials) = (&self.particles, &mut self.scratch, &self.settings, &self.materials);
        Self::timed(&mut self.run_times, Stage::StrainRate, || {
            viscosity::compute_strain_rate(fluid, walls, &particles.velocity, &scratch.density, &mut scratch.strain_rate, &mut scratch.rotation)
        });
        if !settings.non_newtonian {
            return;
        }
        Self::timed(&mut self.run_times, Stage::Rheology, || {
            viscosity::update_viscosity(
                &scratch.strain_rate,
                &particles.temperature,
                settings.uniform_temperature,
                &particles.material,
                materials,
                &mut scratch.viscosity,
            )
        });
    }

    /// Stage 6 (`rigid = "auto"`): the frozen particles and their connected clusters
    /// ([`rigid`]), judged on the creep possible over the animation time left.
    fn find_rigid_clusters(&mut self) {
        let remaining_time = (self.frame_time(self.settings.frames) - self.clock.time).max(1.0 / self.settings.fps);
        let (particles, settings, scratch, neighbourhood) = (&self.particles, &self.settings, &mut self.scratch, &self.neighbourhood);
        Self::timed(&mut self.run_times, Stage::Rigid, || {
            let mut extent = vec![(f32::INFINITY, f32::NEG_INFINITY); self.object_names.len()];
            for (x, &object) in particles.position.iter().zip(&particles.object) {
                let (lo, hi) = &mut extent[object as usize];
                *lo = lo.min(x.z);
                *hi = hi.max(x.z);
            }
            let object_height: Vec<f32> = extent.iter().map(|(lo, hi)| (hi - lo).max(0.0)).collect();
            let criterion = RigidCriterion {
                materials: &self.materials,
                material: &particles.material,
                object: &particles.object,
                temperature: &particles.temperature,
                uniform_temperature: settings.uniform_temperature,
                object_height: &object_height,
                gravity: f64::from(settings.gravity.length()),
                remaining_time,
                creep_fraction: settings.rigid_creep_fraction,
                particle_spacing: f64::from(settings.particle_spacing),
            };
            scratch.rigid.find(criterion, &neighbourhood.fluid);
        });
    }

    /// Stage 7: the explicit accelerations — gravity, the WCSPH pressure force (Tait equation of
    /// state, the walls at the pressure extrapolated from the fluid, [`pressure`]) and the viscous force at the current velocities
    /// ([`viscosity::viscous_acceleration`]) — and the step limits they set. Where the viscosity
    /// may be integrated implicitly, the viscous pair weights are computed first into the
    /// solver's scratch, and the explicit force and the implicit solve both read them. Returns
    /// whether the viscosity is integrated implicitly this step; if not, the viscous force is
    /// added to the acceleration.
    fn compute_forces(&mut self, limits: &mut StepLimits) -> bool {
        let (fluid, walls) = views(&self.particles.position, &self.particles.mass, &self.rest_density, &self.neighbourhood, &self.boundary, &self.settings.kernel, &self.settings.periodicity);
        let (settings, scratch, velocity) = (&self.settings, &mut self.scratch, &self.particles.velocity);
        let times = &mut self.run_times;
        let wcsph = settings.pressure == PressureSolver::Wcsph;
        if wcsph {
            Self::timed(times, Stage::Pressure, || {
                pressure::tait_pressure(&scratch.density, &self.rest_density, settings.sound_speed, &mut scratch.pressure);
                let from = pressure::WallExtrapolation { wall_fluid: &self.neighbourhood.wall_fluid, excluded: &[], gravity: settings.gravity };
                pressure::boundary_pressure(fluid, walls, from, &scratch.density, &scratch.pressure, &mut scratch.boundary_pressure);
            });
        }
        let terms = ViscousTerms {
            operator: settings.viscous_operator,
            density: &scratch.density,
            viscosity: &scratch.viscosity,
            rotation: &scratch.rotation,
            friction: &self.collider_friction,
            no_slip: &self.no_slip,
            smoothing_length_squared: settings.particle_spacing * settings.particle_spacing,
            lattice_response: settings.lattice_response,
            rigid: &scratch.rigid.rigid,
        };
        // Where the implicit solve may run, its pair weights are computed here, once, and the
        // explicit force (which decides between the two) reads them.
        let stored_weights = settings.viscous && settings.viscosity != ViscositySolver::Explicit;
        let (max_acceleration, max_total_acceleration, max_weight) = Self::timed(times, Stage::Forces, || {
            if stored_weights {
                scratch.viscosity_solver.compute_weights(fluid, walls, terms);
            }
            scratch.acceleration.resize(fluid.len(), Vec3::ZERO);
            scratch.explicit_viscous.resize(fluid.len(), Vec3::ZERO);
            let gravity = settings.gravity;
            let pressures = pressure::PressureFields { density: &scratch.density, pressure: &scratch.pressure, boundary_pressure: &scratch.boundary_pressure };
            let weights = scratch.viscosity_solver.weights();
            scratch
                .acceleration
                .par_iter_mut()
                .zip(scratch.explicit_viscous.par_iter_mut())
                .enumerate()
                .map(|(i, (a, viscous))| {
                    let weight;
                    (*viscous, weight) = if stored_weights {
                        viscosity::viscous_acceleration_weighted(i, fluid, walls, terms, velocity, weights)
                    } else if settings.viscous {
                        viscosity::viscous_acceleration(i, fluid, walls, terms, velocity)
                    } else {
                        (Vec3::ZERO, 0.0)
                    };
                    *a = gravity;
                    if wcsph {
                        *a += pressure::pressure_acceleration(i, fluid, walls, pressures, scratch.rigid.body());
                    }
                    (a.length(), (*a + *viscous).length(), weight)
                })
                .reduce(|| (0.0, 0.0, 0.0), |x, y| (x.0.max(y.0), x.1.max(y.1), x.2.max(y.2)))
        });
        let max_speed = velocity.par_iter().map(|v| v.length()).reduce(|| 0.0, f32::max);
        let signal_speed = if wcsph { settings.sound_speed + max_speed } else { max_speed };
        if signal_speed > 0.0 {
            limits.courant = settings.cfl * f64::from(settings.particle_spacing) / f64::from(signal_speed);
        }
        // The force limit counts the viscous force only where it is integrated explicitly.
        let force_coefficient = if wcsph { WCSPH_FORCE_COEFFICIENT } else { dfsph::FORCE_COEFFICIENT };
        let force_limit = |acceleration: f32| {
            if acceleration > 0.0 { force_coefficient * f64::from(settings.particle_spacing / acceleration).sqrt() } else { f64::INFINITY }
        };
        if max_weight > 0.0 {
            limits.viscous = 1.0 / f64::from(max_weight);
        }
        let explicit_limits = StepLimits { force: force_limit(max_total_acceleration), ..*limits };
        let implicit_limits = StepLimits { force: force_limit(max_acceleration), viscous: f64::INFINITY, ..*limits };
        let implicit = settings.viscous
            && match settings.viscosity {
                ViscositySolver::Explicit | ViscositySolver::Off => false,
                ViscositySolver::Implicit => true,
                ViscositySolver::Auto => implicit_limits.smallest().0 > explicit_limits.smallest().0,
            };
        *limits = if implicit { implicit_limits } else { explicit_limits };
        if settings.viscous && !implicit {
            scratch.acceleration.par_iter_mut().zip(scratch.explicit_viscous.par_iter()).for_each(|(a, v)| *a += *v);
        }
        for (a, _) in scratch.acceleration.iter_mut().zip(&self.held).filter(|(_, h)| **h) {
            *a = Vec3::ZERO;
        }
        implicit
    }

    /// Stage 8: dT/dt from conduction (Cleary & Monaghan 1999), heated colliders, Newton
    /// exchange with the air and sources ([`heat`]), and the explicit heat step limit. Returns
    /// whether the heat is integrated implicitly this step ([`implicit_heat`]): always with
    /// `heat = "implicit"`, and with `"auto"` when the explicit limit would be the smallest
    /// step limit; the heat limit then does not apply.
    fn compute_heating(&mut self, limits: &mut StepLimits) -> bool {
        let Some(heat_settings) = self.settings.heat else { return false };
        let (fluid, walls) = views(&self.particles.position, &self.particles.mass, &self.rest_density, &self.neighbourhood, &self.boundary, &self.settings.kernel, &self.settings.periodicity);
        let scratch = &mut self.scratch;
        let terms = HeatTerms {
            density: &scratch.density,
            material: &self.particles.material,
            materials: &self.materials,
            collider_temperature: &self.collider_temperature,
            ambient: heat_settings.ambient,
            surface_transfer: heat_settings.surface_transfer,
            source_power_density: &self.source_power_density,
            smoothing_length_squared: self.settings.particle_spacing * self.settings.particle_spacing,
            lattice_response: self.settings.lattice_response,
            area_calibration: heat_settings.area_calibration,
        };
        let (temperature, particle_spacing) = (&self.particles.temperature, self.settings.particle_spacing);
        let max_weight = Self::timed(&mut self.run_times, Stage::Heat, || {
            heat::heating_rate(fluid, walls, terms, temperature, particle_spacing, &mut scratch.heat_rate, &mut scratch.external_power)
        });
        if max_weight > 0.0 {
            limits.heat = 1.0 / (heat_settings.time_scale * max_weight);
        }
        let implicit = match heat_settings.solver {
            HeatSolver::Explicit | HeatSolver::Off => false,
            HeatSolver::Implicit => true,
            HeatSolver::Auto => limits.heat < StepLimits { heat: f64::INFINITY, ..*limits }.smallest().0,
        };
        if implicit {
            limits.heat = f64::INFINITY;
        }
        implicit
    }

    /// DFSPH's constant-density solve of one step ([`dfsph::solve_density`]), timed as the
    /// pressure stage.
    fn constant_density_pass(
        fluid: FluidView<'_>,
        walls: BoundaryView<'_>,
        step: dfsph::DensityStep<'_>,
        velocity: &mut [Vec3],
        pressure: &mut Vec<f32>,
        scratch: &mut dfsph::DfsphScratch,
        times: &mut StageTimes,
    ) -> dfsph::PressureReport {
        Self::timed(times, Stage::Pressure, || dfsph::solve_density(fluid, walls, step, velocity, pressure, scratch))
    }

    /// Stage 9: advances the state by `dt`, redoing the step at a quarter of the dt (up to
    /// [`MAX_RETRIES`] times) if it produced non-finite values or moved a particle more than
    /// half a support radius. Motion, in order:
    ///
    /// 1. v* = v + dt a (the explicit accelerations of stage 7);
    /// 2. rigid clusters take the rigid motion of their momentum (Carlson et al. 2004); with
    ///    WCSPH and implicit viscosity that of their start-of-step momentum, their kick deferred
    ///    ([`super::rigid::RigidClusters::restart`]);
    /// 3. DFSPH: the constant-density solve (Bender & Koschier 2017, Algorithm 3), which projects
    ///    the rigid clusters after every iteration; with implicit viscosity here, on v*, before
    ///    that solve (below), else on the velocity step 4 would have left, after it;
    /// 4. implicit viscosity: v′ = (I − dt A)⁻¹ (v + dt s) on the fluid rows (Weiler et al. 2018).
    ///    The rigid rows are its moving walls; each body then takes the solve's reaction, the
    ///    momentum its fluid neighbours took from it ([`implicit_viscosity::react_on_rigid_rows`]),
    ///    and with WCSPH its kick ([`super::rigid::RigidClusters::kick`]);
    /// 5. rigid clusters pressed against a collider: non-penetration and Coulomb friction by
    ///    sequential impulses ([`super::rigid::RigidClusters::hold_on_colliders`]);
    /// 6. DFSPH with implicit viscosity: a divergence solve ([`dfsph::solve_divergence`], at least
    ///    two iterations, projecting the rigid clusters after each, those resting on a collider
    ///    held as walls) on the compression rate that steps 4 and 5 added to the one step 3 left,
    ///    and on melt pressed into a rigid body or piled up past what one density solve removes
    ///    ([`dfsph::DivergenceStep::allowances`]);
    /// 7. x += dt v, and the containment safety net.
    ///
    /// Why the pressure comes first with implicit viscosity: in Bender & Koschier's order
    /// (viscosity, then pressure) no viscous stress of the step meets the pressure push, so under
    /// a yield stress a heap whose load the yield stress should carry drifts by that push
    /// (≈ g dt) every step and creeps forever (issue 11). Solved first, the pressure's push is in
    /// the velocity the viscous solve relaxes, as WCSPH's pressure force is, and the yield stress
    /// holds against it; this is the order of projection methods that put the pressure gradient
    /// in the momentum step (Guermond, Minev & Shen, CMAME 2006, §3). The compression rate that
    /// the viscous change and the collider contacts then add is removed by step 6, which acts on
    /// the added rate only: a standing compression is the next step's density solve's, so a plug
    /// at rest feels no push there, and a particle the density solve let return to its rest
    /// density keeps that rate. (Without step 6, melt resting on a frozen body that the ground
    /// stops in step 5 was pressed into it: the bunny at 1 cm with its top at 80 °C, 12 frames,
    /// compressed its worst particle by up to 14.5 %, 10.4 % with step 6. Counting the whole rate
    /// there instead pushed under-dense particles apart: V10's column read its pressure gradient
    /// 119 % steep.) Carrying the last step's pressure into the viscous solve
    /// instead (pushed before it, withdrawn after, then solved again) is unstable: the solve
    /// damps the push's short waves and the withdrawal hands them back reversed, and past
    /// ν dt/Δx² ≈ 4 the loop grows (a GNF Couette flow at 20 particles across lost its profile);
    /// a second density solve after the viscous one re-adds the push on the standing compression,
    /// which no viscous stress then meets, and the heap creeps (s' 0.558 against Pashias's 0.472
    /// at 10 across; 0.467 with step 6 instead).
    ///
    /// Then the temperatures: T += dt · time_scale · dT/dt, or with implicit heat the
    /// backward-Euler solve on the start-of-step positions ([`implicit_heat::solve`]).
    fn advance(&mut self, mut dt: f64, mut landed: bool, implicit_viscosity: bool, implicit_heat: bool) -> Result<(f64, u32, bool), SimError> {
        let Self {
            settings,
            materials,
            particles,
            rest_density,
            source_power_density,
            held,
            boundary,
            colliders,
            collider_friction,
            no_slip,
            collider_temperature,
            scratch,
            neighbourhood,
            counters,
            clock,
            run_times: times,
            heat_in,
            ..
        } = self;
        let motion = settings.motion;
        let dfsph = motion && settings.pressure == PressureSolver::Dfsph;
        let started = Instant::now();
        let solver_seconds = |times: &StageTimes| [Stage::ViscositySolve, Stage::Pressure, Stage::Rigid, Stage::Heat].iter().filter_map(|&s| times.get(s)).sum::<f64>();
        let solvers_before = solver_seconds(times);
        scratch.saved_position.clone_from(&particles.position);
        scratch.saved_velocity.clone_from(&particles.velocity);
        scratch.saved_temperature.clone_from(&particles.temperature);
        let Scratch {
            saved_position,
            saved_velocity,
            saved_temperature,
            density,
            viscosity,
            rotation,
            pressure,
            boundary_pressure,
            acceleration,
            viscous_acceleration,
            predicted_velocity,
            viscosity_solver,
            dfsph: dfsph_scratch,
            rigid,
            fixed_rows,
            heat_rate,
            external_power,
            heat_solver,
            ..
        } = scratch;
        // Rows the viscosity solve takes as given: rigid particles and held ones.
        let fixed: &[bool] = if held.is_empty() {
            &rigid.rigid
        } else {
            fixed_rows.clear();
            fixed_rows.extend((0..held.len()).map(|i| held[i] || rigid.rigid.get(i).copied().unwrap_or(false)));
            fixed_rows
        };
        // The solves see the start-of-step positions.
        let (fluid, walls) = views(saved_position, &particles.mass, rest_density, neighbourhood, boundary, &settings.kernel, &settings.periodicity);
        let rigid_motion = motion && rigid.cluster_count() > 0;
        let pressure_first = dfsph && implicit_viscosity;
        let terms = ViscousTerms {
            operator: settings.viscous_operator,
            density,
            viscosity,
            rotation,
            friction: collider_friction,
            no_slip,
            smoothing_length_squared: settings.particle_spacing * settings.particle_spacing,
            lattice_response: settings.lattice_response,
            rigid: fixed,
        };
        let viscosity_control = |step: f32| SolveControl { dt: step, tolerance: settings.viscosity_tolerance, max_iterations: settings.viscosity_max_iterations };
        let mut retries = 0;
        loop {
            let step = dt as f32;
            if motion {
                integrate::kick(step, acceleration, &mut particles.velocity);
                if rigid_motion {
                    Self::timed(times, Stage::Rigid, || {
                        if implicit_viscosity && !pressure_first {
                            rigid.restart(saved_position, &particles.mass, saved_velocity, &mut particles.velocity);
                        } else {
                            rigid.project(saved_position, &particles.mass, &mut particles.velocity);
                        }
                    });
                }
                let wall_fluid = &neighbourhood.wall_fluid;
                let density_step = dfsph::DensityStep { density, rigid, held, wall_fluid, gravity: settings.gravity, dt: step, control: settings.pressure_control };
                if pressure_first {
                    let report = Self::constant_density_pass(fluid, walls, density_step, &mut particles.velocity, pressure, dfsph_scratch, times);
                    counters.count_density_solve(report);
                }
                if implicit_viscosity {
                    let report = Self::timed(times, Stage::ViscositySolve, || {
                        predicted_velocity.clone_from(&particles.velocity);
                        viscous_acceleration.resize(particles.velocity.len(), Vec3::ZERO);
                        // Warm start: v* plus the previous step's viscous change, on the fluid rows.
                        particles.velocity.par_iter_mut().zip(viscous_acceleration.par_iter()).enumerate().for_each(|(i, (v, previous))| {
                            if !terms.is_rigid(i) {
                                *v += step * *previous;
                            }
                        });
                        implicit_viscosity::solve(fluid, walls, terms, viscosity_control(step), predicted_velocity, &mut particles.velocity, viscosity_solver)
                    });
                    counters.cg_iterations += report.iterations;
                    if rigid_motion {
                        Self::timed(times, Stage::Rigid, || {
                            implicit_viscosity::react_on_rigid_rows(fluid, terms, &rigid.rigid, step, &mut particles.velocity, viscosity_solver);
                            rigid.project(saved_position, &particles.mass, &mut particles.velocity);
                        });
                    }
                    viscous_acceleration
                        .par_iter_mut()
                        .enumerate()
                        .for_each(|(i, a)| *a = (particles.velocity[i] - predicted_velocity[i]) / step);
                    if rigid_motion && !pressure_first {
                        Self::timed(times, Stage::Rigid, || rigid.kick(step, acceleration, saved_position, &particles.mass, &mut particles.velocity));
                    }
                }
                if dfsph && !pressure_first {
                    let report = Self::constant_density_pass(fluid, walls, density_step, &mut particles.velocity, pressure, dfsph_scratch, times);
                    counters.count_density_solve(report);
                }
                if rigid_motion {
                    Self::timed(times, Stage::Rigid, || {
                        let gain = if dfsph { dfsph_scratch.collider_gain() } else { &[] };
                        let boundary_pressure = if dfsph { &[] } else { &boundary_pressure[..] };
                        let contact = ColliderContact { friction: collider_friction, pressure, boundary_pressure, density, gain, dt: step };
                        rigid.hold_on_colliders(fluid, walls, contact, &mut particles.velocity);
                    });
                }
                if pressure_first {
                    let report = Self::timed(times, Stage::Pressure, || {
                        let min_iterations = dfsph::MIN_DENSITY_ITERATIONS;
                        let bodies = dfsph::RigidStep { clusters: rigid, friction: collider_friction, pressure };
                        let divergence_step = dfsph::DivergenceStep { density, held, rigid: Some(bodies), min_iterations, allowances: true, dt: step, control: settings.pressure_control };
                        dfsph::solve_divergence(fluid, walls, divergence_step, &mut particles.velocity, dfsph_scratch)
                    });
                    counters.divergence_iterations += report.iterations;
                }
                integrate::drift(step, &particles.velocity, &rigid.rigid, &mut particles.position);
                rigid.drift(step, &particles.mass, &mut particles.position, &mut particles.velocity);
                contain(colliders, settings.particle_spacing, &mut particles.position, &mut particles.velocity);
            }
            if let Some(heat_settings) = settings.heat {
                if implicit_heat {
                    let heat_terms = HeatTerms {
                        density,
                        material: &particles.material,
                        materials,
                        collider_temperature,
                        ambient: heat_settings.ambient,
                        surface_transfer: heat_settings.surface_transfer,
                        source_power_density,
                        smoothing_length_squared: settings.particle_spacing * settings.particle_spacing,
                        lattice_response: settings.lattice_response,
                        area_calibration: heat_settings.area_calibration,
                    };
                    let thermal_dt = dt * heat_settings.time_scale;
                    let report = Self::timed(times, Stage::Heat, || {
                        implicit_heat::solve(fluid, walls, heat_terms, implicit_heat::HeatStep { particle_spacing: settings.particle_spacing, thermal_dt }, &mut particles.temperature, external_power, heat_solver)
                    });
                    counters.heat_iterations += report.iterations;
                } else {
                    integrate::advance_temperature(dt * heat_settings.time_scale, heat_rate, materials, &particles.material, &mut particles.temperature);
                }
            }
            let support_radius = settings.kernel.support_radius();
            if integrate::state_is_sound(&particles.position, &particles.velocity, &particles.temperature, saved_position, 0.5 * support_radius) {
                break;
            }
            retries += 1;
            if retries > MAX_RETRIES {
                return Err(SimError::Unstable {
                    time: clock.time,
                    step: clock.steps,
                    dt,
                    reason: "non-finite values or a particle moving more than half the support radius in one step".to_owned(),
                });
            }
            particles.position.clone_from(saved_position);
            particles.velocity.clone_from(saved_velocity);
            particles.temperature.clone_from(saved_temperature);
            dt *= 0.25;
            landed = false;
        }
        if let Some(heat_settings) = settings.heat {
            // A sequential sum: rayon's float reduction is grouped by work stealing, which differs from run to run.
            *heat_in += dt * heat_settings.time_scale * external_power.iter().sum::<f64>();
        }
        if motion && settings.periodicity.any() {
            // Back into the domain through the periodic faces, once the step is accepted (the
            // guard compares unwrapped displacements).
            let periodicity = settings.periodicity;
            particles.position.par_iter_mut().for_each(|x| *x = periodicity.wrap(*x));
        }
        times.add(Stage::Integrate, started.elapsed().as_secs_f64() - (solver_seconds(times) - solvers_before));
        Ok((dt, retries, landed))
    }
}

impl Simulation {
    /// The state a checkpoint carries ([`super::checkpoint`] lists what is left out and why): every
    /// field that a later step reads before writing it. New state is one line here; a field left
    /// out makes a resumed run differ from an uninterrupted one, which the resume test catches.
    pub(super) fn visit_state<V: StateVisitor>(&mut self, state: &mut V) -> Result<(), CheckpointError> {
        let (p, scratch, clock) = (&mut self.particles, &mut self.scratch, &mut self.clock);
        state.particles("position", &mut p.position)?;
        state.particles("velocity", &mut p.velocity)?;
        state.particles("mass", &mut p.mass)?;
        state.particles("temperature", &mut p.temperature)?;
        state.particles("material", &mut p.material)?;
        state.particles("object", &mut p.object)?;
        state.particles("id", &mut p.id)?;
        state.particles("rest_density", &mut self.rest_density)?;
        state.particles("source_power_density", &mut self.source_power_density)?;
        state.particles("held", &mut self.held)?;
        state.particles("viscosity", &mut scratch.viscosity)?;
        state.particles("viscous_acceleration", &mut scratch.viscous_acceleration)?;
        state.particles("pressure", &mut scratch.pressure)?;
        state.value("time", &mut clock.time)?;
        state.value("frame", &mut clock.frame)?;
        state.value("steps", &mut clock.steps)?;
        state.value("last_dt", &mut self.last_dt)?;
        state.value("initial_thermal_energy", &mut self.initial_thermal_energy)?;
        state.value("heat_in", &mut self.heat_in)?;
        if V::LOADS {
            self.neighbours_current = false;
            self.frame_stats = self.measure_frame(FrameStats { frame: self.clock.frame, ..FrameStats::default() });
        }
        Ok(())
    }
}

/// The fluid and boundary views of a step over `position` (the current or the saved
/// start-of-step positions).
fn views<'a>(
    position: &'a [Vec3],
    mass: &'a [f32],
    rest_density: &'a [f32],
    neighbourhood: &'a Neighbourhood,
    boundary: &'a Boundary,
    kernel: &'a Kernel,
    periodicity: &'a Periodicity,
) -> (FluidView<'a>, BoundaryView<'a>) {
    (
        FluidView { position, mass, rest_density, neighbours: &neighbourhood.fluid, kernel, periodicity, uniform_mass: FluidView::masses_are_uniform(mass) },
        BoundaryView { position: &boundary.position, volume: &boundary.volume, collider: &boundary.collider, neighbours: &neighbourhood.boundary },
    )
}

/// The force limit's coefficient with WCSPH, whose pressure force is in the acceleration
/// (Monaghan 1992).
const WCSPH_FORCE_COEFFICIENT: f64 = 0.25;

/// How far from a ground plane or a box container's wall [`contain`] holds particles, in
/// spacings.
const CONTAINMENT_GAP: f32 = 0.25;

/// Puts back particles that got through a ground plane or out of a box container, removing
/// the velocity that carried them out: a safety net behind the boundary particles, which
/// stop all but the fastest impacts.
fn contain(colliders: &[ColliderState], particle_spacing: f32, position: &mut [Vec3], velocity: &mut [Vec3]) {
    if colliders.iter().all(|c| matches!(c.containment, Containment::None)) {
        return;
    }
    let gap = CONTAINMENT_GAP * particle_spacing;
    position.par_iter_mut().zip(velocity.par_iter_mut()).for_each(|(x, v)| {
        for collider in colliders {
            match collider.containment {
                Containment::Ground { height } => {
                    if x.z < height + gap {
                        x.z = height + gap;
                        v.z = v.z.max(0.0);
                    }
                }
                Containment::Inside { min, max } => {
                    for k in 0..3 {
                        if x[k] < min[k] + gap {
                            x[k] = min[k] + gap;
                            v[k] = v[k].max(0.0);
                        } else if x[k] > max[k] - gap {
                            x[k] = max[k] - gap;
                            v[k] = v[k].min(0.0);
                        }
                    }
                }
                Containment::None => {}
            }
        }
    });
}

