//! [`Simulation`]: state, settings and the step.

use std::time::Instant;

use glam::Vec3;
use rayon::prelude::*;

use crate::mesh::{Primitive, TriMesh};
use crate::scene::{PressureSolver, Scene, ViscositySolver};

use super::SimError;
use super::heat::{self, HeatTerms};
use super::integrate;
use super::kernel::Kernel;
use super::material::Material;
use super::neighbours::{SpatialGrid, find_neighbours, morton_order};
use super::particles::{Boundary, Particles};
use super::pressure;
use super::scratch::Scratch;
use super::setup::{self, Containment};
use super::stats::{FrameStats, Stage, StageTimes};
use super::timestep::{self, StepLimits};
use super::view::{BoundaryView, FluidView};
use super::viscosity::{self, ViscousTerms};
use super::implicit_viscosity::{self, SolveControl};
use super::density;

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
    /// Temperature of every particle when the scene has no temperature field, °C.
    pub uniform_temperature: f64,
    /// Pressure solver.
    pub pressure: PressureSolver,
    /// Viscosity solver as asked for.
    pub viscosity: ViscositySolver,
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
}

/// A running simulation of one scene.
pub struct Simulation {
    settings: Settings,
    materials: Vec<Material>,
    object_names: Vec<String>,
    particles: Particles,
    rest_density: Vec<f32>,
    source_power_density: Vec<f64>,
    boundary: Boundary,
    boundary_grid: SpatialGrid,
    colliders: Vec<ColliderState>,
    collider_temperature: Vec<Option<f64>>,
    collider_friction: Vec<f32>,
    scratch: Scratch,
    clock: Clock,
    setup_report: SetupReport,
    pool: Option<rayon::ThreadPool>,
    neighbours_current: bool,
    initial_thermal_energy: f64,
    heat_in: f64,
    cg_iterations: u32,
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
        // Refused before any mesh is loaded or sampled.
        if scene.solver.pressure == PressureSolver::Dfsph {
            return Err(SimError::Unsupported {
                field: "pressure",
                message: "\"dfsph\" is not available yet in this build; use \"wcsph\"".to_owned(),
            });
        }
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
        for (index, object) in scene.objects.iter().enumerate() {
            let preloaded = meshes.iter().position(|(i, _)| *i == index).map(|k| meshes.swap_remove(k).1);
            let sampled = setup::sample_object(scene, object, thermal.ambient, with_temperature, preloaded)?;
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
        }

        let bounds = particles
            .position
            .iter()
            .fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
        let reach = setup::reach_of(bounds, kernel.support_radius());
        let (boundary, containment) = setup::sample_colliders(scene, &scene.colliders, reach, &kernel)?;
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

        let non_newtonian = materials.iter().any(|m| !m.gnf.is_newtonian());
        let heat = scene.needs_heat_solve().then_some(HeatSettings {
            ambient: thermal.ambient,
            surface_transfer: scene.thermal.as_ref().map_or(0.0, |t| t.surface_transfer),
            time_scale: thermal.time_scale,
            area_calibration: heat::area_calibration(&kernel, particle_spacing),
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
            uniform_temperature: thermal.ambient,
            pressure: scene.solver.pressure,
            viscosity: scene.solver.viscosity,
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
        let mut simulation = Self {
            settings,
            materials,
            object_names: scene.objects.iter().map(|o| o.name.clone()).collect(),
            particles,
            rest_density,
            source_power_density,
            boundary,
            boundary_grid,
            colliders,
            collider_temperature,
            collider_friction,
            scratch: Scratch::default(),
            clock: Clock { time: 0.0, frame: 1, steps: 0 },
            setup_report: report,
            pool: None,
            neighbours_current: false,
            initial_thermal_energy: 0.0,
            heat_in: 0.0,
            cg_iterations: 0,
            frame_stats: FrameStats::default(),
            run_times: StageTimes::default(),
        };
        simulation.initial_thermal_energy = simulation.thermal_energy();
        if !simulation.settings.non_newtonian {
            let Self { particles, materials, settings, scratch, .. } = &mut simulation;
            viscosity::update_viscosity(&[], &particles.temperature, settings.uniform_temperature, &particles.material, materials, &mut scratch.viscosity);
        }
        simulation.frame_stats = simulation.measure_frame(FrameStats { frame: 1, ..FrameStats::default() });
        Ok(simulation)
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

    /// Per-particle pressure of the last step, Pa (empty without motion).
    pub fn pressure(&self) -> &[f32] {
        &self.scratch.pressure
    }

    /// Per-particle dynamic viscosity of the last step, Pa·s.
    pub fn viscosity(&self) -> &[f32] {
        &self.scratch.viscosity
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
            stats.cg_iterations += std::mem::take(&mut self.cg_iterations);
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
        stats.max_speed = p.velocity.par_iter().map(|v| f64::from(v.length())).reduce(|| 0.0, f64::max);
        stats.kinetic_energy = (0..p.len()).into_par_iter().map(|i| 0.5 * f64::from(p.mass[i]) * f64::from(p.velocity[i].length_squared())).sum();
        stats.potential_energy = (0..p.len()).into_par_iter().map(|i| -f64::from(p.mass[i]) * f64::from(gravity.dot(p.position[i]))).sum();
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
    /// `remaining`). The algorithm, stage by stage:
    ///
    /// 1. neighbours (grid, fluid and boundary lists; periodic Morton reordering),
    /// 2. density (summation with Akinci boundary),
    /// 3. strain rate and 4. rheology (GNF η(γ̇, J(T))), for non-Newtonian scenes,
    /// 5. pressure (Tait), 6. forces (pressure, Weiler viscosity, gravity),
    /// 7. heat (Cleary–Monaghan conduction, colliders, air, sources),
    /// 8. dt from the step limits, landing on the frame; 9. integrate, redoing the step with a
    ///    smaller dt if it produced non-finite values or broke the CFL condition.
    pub fn step(&mut self, remaining: f64) -> Result<(f64, u32, bool), SimError> {
        let motion = self.settings.motion;
        let Self {
            settings,
            materials,
            particles,
            rest_density,
            source_power_density,
            boundary,
            boundary_grid,
            colliders,
            collider_temperature,
            collider_friction,
            scratch,
            clock,
            neighbours_current,
            heat_in,
            cg_iterations,
            run_times: times,
            ..
        } = self;
        let kernel = settings.kernel;
        let support_radius = kernel.support_radius();

        // 1. Neighbours. Without motion they never change.
        if motion || !*neighbours_current {
            Self::timed(times, Stage::Neighbours, || {
                if motion && clock.steps % REORDER_INTERVAL == 0 {
                    let order = morton_order(&particles.position, support_radius);
                    particles.permute(&order);
                    *rest_density = order.iter().map(|&old| rest_density[old as usize]).collect();
                    if !source_power_density.is_empty() {
                        *source_power_density = order.iter().map(|&old| source_power_density[old as usize]).collect();
                    }
                    if !settings.non_newtonian {
                        scratch.viscosity = order.iter().map(|&old| scratch.viscosity[old as usize]).collect();
                    }
                    if !scratch.viscous_acceleration.is_empty() {
                        scratch.viscous_acceleration = order.iter().map(|&old| scratch.viscous_acceleration[old as usize]).collect();
                    }
                }
                scratch.grid.build(&particles.position, support_radius);
                find_neighbours(&particles.position, &particles.position, &scratch.grid, support_radius, true, &mut scratch.neighbours);
                find_neighbours(&particles.position, &boundary.position, boundary_grid, support_radius, false, &mut scratch.boundary_neighbours);
            });
            *neighbours_current = !motion;
        }
        let fluid = FluidView {
            position: &particles.position,
            mass: &particles.mass,
            rest_density,
            neighbours: &scratch.neighbours,
            kernel: &kernel,
        };
        let walls = BoundaryView {
            position: &boundary.position,
            volume: &boundary.volume,
            collider: &boundary.collider,
            neighbours: &scratch.boundary_neighbours,
        };

        // 2. Density.
        Self::timed(times, Stage::Density, || density::compute_density(fluid, walls, &mut scratch.density));

        // 3–4. Strain rate and rheology.
        if settings.non_newtonian {
            Self::timed(times, Stage::StrainRate, || {
                viscosity::compute_strain_rate(fluid, walls, &particles.velocity, &scratch.density, &mut scratch.strain_rate)
            });
            Self::timed(times, Stage::Rheology, || {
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

        let smoothing_length_squared = settings.particle_spacing * settings.particle_spacing;
        let mut limits = StepLimits {
            courant: f64::INFINITY,
            force: f64::INFINITY,
            viscous: f64::INFINITY,
            heat: f64::INFINITY,
            max_dt: settings.max_dt,
        };

        // 5–6. Pressure and forces.
        let mut implicit_viscosity = false;
        if motion {
            Self::timed(times, Stage::Pressure, || {
                pressure::tait_pressure(&scratch.density, rest_density, settings.sound_speed, &mut scratch.pressure)
            });
            let terms = ViscousTerms {
                density: &scratch.density,
                viscosity: &scratch.viscosity,
                friction: collider_friction,
                smoothing_length_squared,
            };
            let (max_acceleration, max_weight) = Self::timed(times, Stage::Forces, || {
                scratch.acceleration.resize(particles.len(), Vec3::ZERO);
                scratch.explicit_viscous.resize(particles.len(), Vec3::ZERO);
                let gravity = settings.gravity;
                let (density, pressure_field, velocity) = (&scratch.density, &scratch.pressure, &particles.velocity);
                scratch
                    .acceleration
                    .par_iter_mut()
                    .zip(scratch.explicit_viscous.par_iter_mut())
                    .enumerate()
                    .map(|(i, (a, viscous))| {
                        let weight;
                        (*viscous, weight) = viscosity::viscous_acceleration(i, fluid, walls, terms, velocity);
                        *a = gravity + pressure::pressure_acceleration(i, fluid, walls, density, pressure_field);
                        ((*a + *viscous).length(), weight)
                    })
                    .reduce(|| (0.0, 0.0), |x, y| (x.0.max(y.0), x.1.max(y.1)))
            });
            let max_speed = particles.velocity.par_iter().map(|v| v.length()).reduce(|| 0.0, f32::max);
            limits.courant = settings.cfl * f64::from(settings.particle_spacing) / f64::from(settings.sound_speed + max_speed);
            if max_acceleration > 0.0 {
                limits.force = 0.25 * f64::from(settings.particle_spacing / max_acceleration).sqrt();
            }
            if max_weight > 0.0 {
                limits.viscous = 1.0 / f64::from(max_weight);
            }
            implicit_viscosity = match settings.viscosity {
                ViscositySolver::Explicit => false,
                ViscositySolver::Implicit => true,
                ViscositySolver::Auto => {
                    let others = StepLimits { viscous: f64::INFINITY, ..limits };
                    limits.viscous < others.smallest().0
                }
            };
            if implicit_viscosity {
                limits.viscous = f64::INFINITY;
            } else {
                scratch.acceleration.par_iter_mut().zip(scratch.explicit_viscous.par_iter()).for_each(|(a, v)| *a += *v);
            }
        }

        // 7. Heat.
        if let Some(heat_settings) = settings.heat {
            let terms = HeatTerms {
                density: &scratch.density,
                material: &particles.material,
                materials,
                collider_temperature,
                ambient: heat_settings.ambient,
                surface_transfer: heat_settings.surface_transfer,
                source_power_density,
                smoothing_length_squared,
                area_calibration: heat_settings.area_calibration,
            };
            let max_weight = Self::timed(times, Stage::Heat, || {
                heat::heating_rate(
                    fluid,
                    walls,
                    terms,
                    &particles.temperature,
                    settings.particle_spacing,
                    &mut scratch.heat_rate,
                    &mut scratch.external_power,
                )
            });
            if max_weight > 0.0 {
                limits.heat = 1.0 / (heat_settings.time_scale * max_weight);
            }
        }

        // 8. Step size.
        let (limit, _) = limits.smallest();
        let (mut dt, mut landed) = timestep::land_on_frame(limit, remaining);

        // 9. Integrate, with the guard.
        let started = Instant::now();
        let solve_before = times.get(Stage::ViscositySolve).unwrap_or(0.0);
        let mut retries = 0;
        scratch.saved_position.clone_from(&particles.position);
        scratch.saved_velocity.clone_from(&particles.velocity);
        scratch.saved_temperature.clone_from(&particles.temperature);
        loop {
            if motion && implicit_viscosity {
                // v* = v + dt a_other; v′ = (I − dt A)⁻¹ v*; x += dt v′.
                let step = dt as f32;
                // The solve sees the start-of-step positions (kept in saved_position).
                let start = FluidView {
                    position: &scratch.saved_position,
                    mass: &particles.mass,
                    rest_density,
                    neighbours: &scratch.neighbours,
                    kernel: &kernel,
                };
                let start_walls = BoundaryView {
                    position: &boundary.position,
                    volume: &boundary.volume,
                    collider: &boundary.collider,
                    neighbours: &scratch.boundary_neighbours,
                };
                let terms = ViscousTerms {
                    density: &scratch.density,
                    viscosity: &scratch.viscosity,
                    friction: collider_friction,
                    smoothing_length_squared,
                };
                let report = Self::timed(times, Stage::ViscositySolve, || {
                    scratch.predicted_velocity.clear();
                    scratch.predicted_velocity.par_extend(
                        particles.velocity.par_iter().zip(scratch.acceleration.par_iter()).map(|(v, a)| *v + step * *a),
                    );
                    particles
                        .velocity
                        .par_iter_mut()
                        .zip(scratch.predicted_velocity.par_iter())
                        .zip(scratch.viscous_acceleration.par_iter())
                        .for_each(|((v, predicted), previous)| *v = *predicted + step * *previous);
                    implicit_viscosity::solve(
                        start,
                        start_walls,
                        terms,
                        SolveControl { dt: step, tolerance: settings.viscosity_tolerance, max_iterations: settings.viscosity_max_iterations },
                        &scratch.predicted_velocity,
                        &mut particles.velocity,
                        &mut scratch.viscosity_solver,
                    )
                });
                *cg_iterations += report.iterations;
                scratch
                    .viscous_acceleration
                    .par_iter_mut()
                    .enumerate()
                    .for_each(|(i, a)| *a = (particles.velocity[i] - scratch.predicted_velocity[i]) / step);
                integrate::drift(step, &particles.velocity, &mut particles.position);
                contain(colliders, settings.particle_spacing, &mut particles.position, &mut particles.velocity);
            } else if motion {
                integrate::symplectic_euler(dt as f32, &scratch.acceleration, &mut particles.velocity, &mut particles.position);
                contain(colliders, settings.particle_spacing, &mut particles.position, &mut particles.velocity);
            }
            if let Some(heat_settings) = settings.heat {
                integrate::advance_temperature(dt * heat_settings.time_scale, &scratch.heat_rate, &mut particles.temperature);
            }
            if integrate::state_is_sound(
                &particles.position,
                &particles.velocity,
                &particles.temperature,
                &scratch.saved_position,
                0.5 * support_radius,
            ) {
                break;
            }
            retries += 1;
            if retries > MAX_RETRIES {
                return Err(SimError::Unstable {
                    time: clock.time,
                    step: clock.steps,
                    dt,
                    reason: "non-finite values or a particle moving more than a quarter of the support radius per step".to_owned(),
                });
            }
            particles.position.clone_from(&scratch.saved_position);
            particles.velocity.clone_from(&scratch.saved_velocity);
            particles.temperature.clone_from(&scratch.saved_temperature);
            dt *= 0.25;
            landed = false;
        }
        if let Some(heat_settings) = settings.heat {
            *heat_in += dt * heat_settings.time_scale * scratch.external_power.par_iter().sum::<f64>();
        }
        let solve_seconds = times.get(Stage::ViscositySolve).unwrap_or(0.0) - solve_before;
        times.add(Stage::Integrate, started.elapsed().as_secs_f64() - solve_seconds);
        clock.time += dt;
        clock.steps += 1;
        Ok((dt, retries, landed))
    }
}

/// Puts back particles that got through a ground plane or out of a box container, removing
/// the velocity that carried them out: a safety net behind the boundary particles, which
/// stop all but the fastest impacts.
fn contain(colliders: &[ColliderState], particle_spacing: f32, position: &mut [Vec3], velocity: &mut [Vec3]) {
    if colliders.iter().all(|c| matches!(c.containment, Containment::None)) {
        return;
    }
    let gap = 0.25 * particle_spacing;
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
