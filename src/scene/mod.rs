//! The scene file (`scene.toml`): the contract shared by the CLI, Python, Blender and Houdini.
//!
//! [`Scene`] mirrors DESIGN.md §4 table by table. Every field has a default unless the docs say
//! *required*; unknown keys are rejected with a did-you-mean suggestion ([`parse`]), and physical
//! checks ([`Scene::validate`]) name the file, the table and the field of the first problem found.
//! Methods are plain enums ([`PressureSolver`], [`ViscositySolver`], ...), never strings.

mod domain;
mod parse;
pub mod presets;
mod validate;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use domain::DomainSpec;
pub use parse::{from_toml_file, from_toml_str};
pub use presets::Preset;

/// Problems with a scene: where (file, table, field) and what.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The scene file could not be read.
    #[error("{path}: cannot read scene file: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    /// TOML syntax, a wrong type, an unknown key or an unknown method name.
    #[error("{file}: {location}{message}")]
    Syntax { file: String, location: String, message: String },
    /// A value that parses but makes no physical sense, or a missing required field.
    #[error("{file}: {table} field `{field}`: {message}")]
    Invalid { file: String, table: String, field: String, message: String },
}

/// A whole scene: global settings, materials, objects, colliders, heat and output.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Frame rate, frame count, gravity and resolution.
    pub scene: SceneSettings,
    /// Solver methods and step control.
    #[serde(default)]
    pub solver: SolverSettings,
    /// Materials, referenced by name from objects.
    #[serde(default, rename = "material")]
    pub materials: Vec<MaterialSpec>,
    /// The objects that melt.
    #[serde(default, rename = "object")]
    pub objects: Vec<ObjectSpec>,
    /// Static boundaries.
    #[serde(default, rename = "collider")]
    pub colliders: Vec<ColliderSpec>,
    /// Heat exchange with the surroundings. Absent: no heat solve unless a collider is heated.
    #[serde(default)]
    pub thermal: Option<ThermalSettings>,
    /// What gets written, and where.
    #[serde(default)]
    pub output: OutputSettings,
    /// The region and its periodic axes. Absent: unbounded, nothing periodic.
    #[serde(default)]
    pub domain: Option<DomainSpec>,
    /// Where the scene came from: relative mesh paths resolve against its directory, and errors
    /// name it. Not part of the file.
    #[serde(skip)]
    pub source: SceneSource,
}

/// The origin of a scene, for resolving relative paths and naming it in errors.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneSource {
    /// The file the scene was read from; `None` for scenes built in memory.
    pub file: Option<PathBuf>,
}

impl SceneSource {
    /// The name used in error messages: the file path, or `<scene>` for in-memory scenes.
    pub fn display_name(&self) -> String {
        self.file.as_ref().map_or_else(|| "<scene>".to_owned(), |f| f.display().to_string())
    }

    /// Resolves a path written in the scene relative to the scene file's directory.
    pub fn resolve(&self, path: &Path) -> PathBuf {
        match self.file.as_ref().and_then(|f| f.parent()) {
            Some(dir) if path.is_relative() => dir.join(path),
            _ => path.to_path_buf(),
        }
    }
}

/// `[scene]`: timing, gravity and resolution.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneSettings {
    /// Frames per second of the output.
    #[serde(default = "default_fps")]
    pub fps: f64,
    /// Frames 1..=frames are written; frame f is the state at time (f − 1)/fps.
    #[serde(default = "default_frames")]
    pub frames: u32,
    /// Gravitational acceleration, m/s² (Z up).
    #[serde(default = "default_gravity")]
    pub gravity: [f64; 3],
    /// Distance between neighbouring particles on the sampling lattice, m. Required.
    pub particle_spacing: f64,
}

fn default_fps() -> f64 {
    24.0
}
fn default_frames() -> u32 {
    96
}
fn default_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}

/// `[solver]`: methods and step control.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSettings {
    /// Pressure solver.
    pub pressure: PressureSolver,
    /// Viscosity integration.
    pub viscosity: ViscositySolver,
    /// Discretisation of the viscous term.
    pub viscous_operator: ViscousOperator,
    /// Rigid limit for frozen clusters.
    pub rigid: RigidMode,
    /// Heat conduction integration.
    pub heat: HeatSolver,
    /// SPH kernel.
    pub kernel: KernelKind,
    /// Courant number for dt ≤ cfl · particle_spacing / (sound_speed + max |v|).
    pub cfl: f64,
    /// Largest step, s.
    pub max_dt: f64,
    /// Worker threads; 0 uses all cores.
    pub threads: usize,
    /// WCSPH sound speed, m/s. `None`: ten times the fastest expected flow (free fall from the
    /// top of the tallest object, or the fastest initial velocity), so density varies by ≈1 %.
    pub sound_speed: Option<f64>,
    /// `false` freezes particle motion: heat only (a thermal preview, and the reference heat cases).
    pub motion: bool,
    /// DFSPH: stop the constant-density solve at this mean compression (ρ/ρ0 − 1).
    pub density_tolerance: f64,
    /// DFSPH: stop the divergence solve at this mean dt·(Dρ/Dt)/ρ0.
    pub divergence_tolerance: f64,
    /// DFSPH: iteration cap of each solve per step.
    pub pressure_max_iterations: u32,
    /// Rigid limit: the creep allowed over the rest of the animation, as a fraction of the
    /// particle spacing, for a frozen particle to move rigidly.
    pub rigid_creep_fraction: f64,
    /// Implicit viscosity: stop CG at this relative residual.
    pub viscosity_tolerance: f64,
    /// Implicit viscosity: CG iteration cap per step.
    pub viscosity_max_iterations: u32,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            pressure: PressureSolver::default(),
            viscosity: ViscositySolver::default(),
            viscous_operator: ViscousOperator::default(),
            rigid: RigidMode::default(),
            heat: HeatSolver::default(),
            kernel: KernelKind::default(),
            cfl: 0.4,
            max_dt: 0.005,
            threads: 0,
            sound_speed: None,
            motion: true,
            density_tolerance: 5.0e-4,
            divergence_tolerance: 1.0e-3,
            pressure_max_iterations: 100,
            rigid_creep_fraction: 0.1,
            viscosity_tolerance: 1.0e-3,
            viscosity_max_iterations: 200,
        }
    }
}

/// Pressure solvers.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum PressureSolver {
    /// Weakly compressible SPH with the Tait equation (γ = 7), as Paiva et al. 2009.
    Wcsph,
    /// Divergence-free SPH (Bender & Koschier 2015/2017): steps limited by the flow speed.
    #[default]
    Dfsph,
}

/// ν T / Δx² under which `viscosity = "auto"` leaves a Newtonian scene's viscous term out
/// ([`Scene::computes_viscosity`]). Over the whole animation T, a flow feature L = 10 Δx
/// across would lose the fraction ν T (2π/L)² < 0.4 % of its velocity to viscosity; only
/// particle-scale noise would be damped more (the operator's weight sum is about 10 ν/Δx²).
pub const NEGLIGIBLE_VISCOUS_DIFFUSION: f64 = 0.01;

/// How the viscous term is integrated.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum ViscositySolver {
    /// Forward Euler inside the step; dt limited by the viscous step limit.
    Explicit,
    /// Backward Euler solved by conjugate gradient (Weiler et al. 2018).
    Implicit,
    /// Implicit where the explicit viscous limit would be the smallest step limit; left out
    /// where it is negligible ([`Scene::computes_viscosity`]).
    #[default]
    Auto,
    /// No viscous term: an inviscid fluid, without collider friction (a viscous drag here).
    Off,
}

/// How the viscous term ∇·(η (∇v + ∇vᵀ))/ρ is discretised.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum ViscousOperator {
    /// The pair Laplacian of Morris et al. 1997 on each particle's velocity relative to the
    /// local rotation (from the corrected velocity gradient), normalised on the rest lattice:
    /// isotropic on the lattice, zero under rigid rotation, linear momentum exact.
    #[default]
    Strain,
    /// Central pair forces along xᵢⱼ (Weiler et al. 2018, eq. 10): angular momentum exact, but
    /// with a support of 2 spacings it carries shear along the lattice axes at 0.57 ν and along
    /// its diagonals at 1.19 ν.
    Weiler,
}

/// Whether frozen clusters move as rigid bodies.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum RigidMode {
    /// Rigid where the possible creep is negligible.
    #[default]
    Auto,
    /// Always a fluid.
    Off,
}

/// How heat conduction is integrated.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum HeatSolver {
    /// Forward Euler, with dt inside the maximum-principle limit.
    Explicit,
    /// Backward Euler by conjugate gradient.
    Implicit,
    /// Implicit where the explicit limit would be the smallest step limit.
    #[default]
    Auto,
    /// No heat solve: temperatures stay as initialised.
    Off,
}

/// SPH kernels (support radius = 2 × particle_spacing).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum KernelKind {
    /// Wendland C2 (Wendland 1995; Dehnen & Aly 2012): no pairing instability.
    #[default]
    Wendland,
    /// Cubic B-spline (Monaghan 1992).
    Cubic,
}

/// `[[material]]`: every property is optional and falls back to the preset, then to the
/// defaults of [`presets::DEFAULT`] (paraffin wax).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Name objects refer to. Required.
    pub name: String,
    /// A preset whose values the fields below override.
    pub preset: Option<Preset>,
    /// Rest density, kg/m³.
    pub density: Option<f64>,
    /// Yield stress τ0, Pa.
    pub yield_stress: Option<f64>,
    /// Consistency K, Pa·sⁿ (the melt's viscosity for n = 1).
    pub consistency: Option<f64>,
    /// Power index n (1: Bingham-like, < 1 shear-thinning).
    pub power_index: Option<f64>,
    /// Jump number J at and below solid_temperature.
    pub jump_solid: Option<f64>,
    /// Jump number J at and above liquid_temperature.
    pub jump_liquid: Option<f64>,
    /// How J goes between the two temperatures.
    pub jump_interpolation: Option<JumpInterpolation>,
    /// Solidus, °C.
    pub solid_temperature: Option<f64>,
    /// Liquidus, °C.
    pub liquid_temperature: Option<f64>,
    /// Thermal conductivity, W/(m·K).
    pub conductivity: Option<f64>,
    /// Specific heat capacity, J/(kg·K).
    pub specific_heat: Option<f64>,
    /// Latent heat of fusion, J/kg, spread over the melting range as an apparent heat capacity.
    pub latent_heat: Option<f64>,
}

/// Interpolation of the jump number between solidus and liquidus.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum JumpInterpolation {
    /// J = (1 − u) J_solid + u J_liquid, as Paiva et al.
    #[default]
    Linear,
    /// log J linear in u: the viscosity falls evenly in orders of magnitude.
    Log,
}

/// `[[object]]`: a solid to melt.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Prim name in the outputs. Required.
    pub name: String,
    /// A mesh file (OBJ, PLY, STL, OFF), relative to the scene file. Exactly one of `mesh` and
    /// `primitive`.
    pub mesh: Option<PathBuf>,
    /// An analytic solid.
    pub primitive: Option<PrimitiveSpec>,
    /// Material name. Required.
    pub material: String,
    /// Uniform scale so that the largest extent of the mesh is this many metres.
    pub fit_size: Option<f64>,
    /// Translation, m, applied after rotation.
    #[serde(default)]
    pub translate: [f64; 3],
    /// Rotation about X, then Y, then Z, in degrees.
    #[serde(default)]
    pub rotate_deg: [f64; 3],
    /// Initial velocity, m/s.
    #[serde(default)]
    pub velocity: [f64; 3],
    /// Initial temperature. Absent: the thermal ambient temperature (20 °C without `[thermal]`).
    pub temperature: Option<TemperatureSpec>,
}

/// Analytic solids, in world coordinates (before `translate`/`rotate_deg`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum PrimitiveSpec {
    /// Axis-aligned box.
    Box { min: [f64; 3], max: [f64; 3] },
    /// Ball.
    Sphere { center: [f64; 3], radius: f64 },
    /// Circular cylinder standing on `base` along `axis`.
    Cylinder { base: [f64; 3], axis: AxisSpec, radius: f64, height: f64 },
}

/// A coordinate axis.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub enum AxisSpec {
    X,
    Y,
    Z,
}

impl AxisSpec {
    /// Component index: X = 0, Y = 1, Z = 2.
    pub fn index(self) -> usize {
        match self {
            AxisSpec::X => 0,
            AxisSpec::Y => 1,
            AxisSpec::Z => 2,
        }
    }
}

/// Initial temperature of an object.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum TemperatureSpec {
    /// The same everywhere, °C.
    Uniform(f64),
    /// Linear along `axis`: `from` at the object's lowest extent, `to` at its highest.
    Gradient { axis: AxisSpec, from: f64, to: f64 },
    /// Per-vertex values of the mesh (PLY property `temperature`, or arrays from a DCC),
    /// interpolated inward from the closest surface point.
    Vertex(bool),
}

/// `[[collider]]`: a static boundary, sampled as boundary particles (Akinci et al. 2012).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ColliderSpec {
    /// An infinite horizontal plane (sampled under the objects' reach).
    pub ground: Option<GroundSpec>,
    /// Box walls.
    #[serde(rename = "box")]
    pub box_walls: Option<BoxColliderSpec>,
    /// A static mesh, sampled on its surface.
    pub mesh: Option<PathBuf>,
    /// 0: free slip; 1: no slip with the touching material's own viscosity.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Fixed temperature, °C: the collider conducts heat into what touches it. Absent: insulating.
    pub temperature: Option<f64>,
}

fn default_friction() -> f64 {
    0.5
}

/// A ground plane.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GroundSpec {
    /// Height of the plane, m.
    #[serde(default)]
    pub height: f64,
}

/// Box walls.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BoxColliderSpec {
    /// Lower corner, m.
    pub min: [f64; 3],
    /// Upper corner, m.
    pub max: [f64; 3],
    /// `true`: particles are kept inside (a container); `false`: a solid block.
    #[serde(default = "default_true")]
    pub inside: bool,
}

fn default_true() -> bool {
    true
}

/// `[thermal]`: exchange with the surroundings.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ThermalSettings {
    /// Air temperature, °C.
    pub ambient: f64,
    /// Newton surface transfer coefficient at free-surface particles, W/(m²·K); 0 = insulated.
    pub surface_transfer: f64,
    /// Factor on the thermal clock (> 1 melts faster than physical, for animation).
    pub time_scale: f64,
    /// Volumetric heat sources.
    #[serde(rename = "source")]
    pub sources: Vec<HeatSourceSpec>,
}

impl Default for ThermalSettings {
    fn default() -> Self {
        Self { ambient: 20.0, surface_transfer: 10.0, time_scale: 1.0, sources: Vec::new() }
    }
}

/// `[[thermal.source]]`: heat deposited in every particle inside a region (a heat lamp).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HeatSourceSpec {
    /// The heated region.
    pub region: PrimitiveSpec,
    /// Power per volume of material inside the region, W/m³.
    pub power_density: f64,
}

/// `[output]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct OutputSettings {
    /// Output directory, relative to the working directory.
    pub dir: PathBuf,
    /// USD point cache file name inside `dir`: `.usd` (default `melt.usd`) or `.usdc` write the crate
    /// format, `.usda` text.
    pub usd: String,
    /// Extra per-point data; computed only if listed.
    pub attributes: Vec<PointAttribute>,
    /// OpenVDB level sets (needs the `openvdb` build feature).
    pub vdb: Option<VdbSpec>,
    /// Surface mesh stage (needs the `openvdb` build feature): `mesh = "surface.usd"` or
    /// `mesh = { file = "surface.usd", adaptivity = 0.0 }` (`.usda` for text).
    pub mesh: Option<MeshSpec>,
    /// JSON-lines file of per-frame statistics inside `dir`.
    pub stats: Option<String>,
    /// Write the solver state every this many frames (and at the last frame) beside the cache,
    /// for `run --resume`.
    pub checkpoint_every: Option<u32>,
}

impl Default for OutputSettings {
    fn default() -> Self {
        Self {
            dir: PathBuf::from("out"),
            usd: "melt.usd".to_owned(),
            attributes: vec![PointAttribute::Velocity, PointAttribute::Temperature, PointAttribute::Phase],
            vdb: None,
            mesh: None,
            stats: None,
            checkpoint_every: None,
        }
    }
}

/// Optional per-point outputs.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PointAttribute {
    /// `velocities`, m/s.
    Velocity,
    /// `primvars:temperature`, °C.
    Temperature,
    /// `primvars:phase`: melt fraction, 0 solid … 1 liquid.
    Phase,
}

/// `[output] vdb = {..}`: one narrow-band level set per frame (needs the `openvdb` build feature).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct VdbSpec {
    /// File name pattern inside `[output] dir`, with one run of `#` for the zero-padded frame number.
    pub pattern: String,
    /// Voxel size, m (default half the particle spacing).
    pub voxel_size: Option<f64>,
    /// Radius of the sphere rasterised around each particle, m (default the particle spacing).
    pub particle_radius: Option<f64>,
    /// Smoothing filter passes (0: none).
    pub smoothing: u32,
    /// The smoothing filter.
    pub filter: SmoothingFilter,
    /// Kernel width of the mean, gaussian and median filters, voxels.
    pub filter_width: u32,
    /// Also write a `temperature` grid on the narrow band.
    pub temperature: bool,
}

impl Default for VdbSpec {
    fn default() -> Self {
        Self {
            pattern: "surface.####.vdb".to_owned(),
            voxel_size: None,
            particle_radius: None,
            smoothing: 1,
            filter: SmoothingFilter::default(),
            filter_width: 1,
            temperature: false,
        }
    }
}

/// `LevelSetFilter` operations for `[output] vdb.filter`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum SmoothingFilter {
    /// Box mean over `filter_width` voxels.
    Mean,
    /// Approximate Gaussian over `filter_width` voxels: one pass flattens the bumps the lattice
    /// leaves on a face to a few hundredths of a spacing.
    #[default]
    Gaussian,
    /// Median over `filter_width` voxels (slow; keeps sharp edges).
    Median,
    /// Mean-curvature flow (shrinks thin parts and spheres).
    MeanCurvature,
    /// Laplacian flow.
    Laplacian,
}

/// `[output] mesh`: the surface mesh stage.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MeshSpec {
    /// Stage file name inside `[output] dir` (`.usd`/`.usdc` crate, `.usda` text).
    pub file: String,
    /// `volumeToMesh` adaptivity in [0, 1]: 0 gives uniform quads, larger merges flat regions.
    pub adaptivity: f64,
}

impl Default for MeshSpec {
    fn default() -> Self {
        Self { file: "surface.usd".to_owned(), adaptivity: 0.0 }
    }
}

/// The table form of [`MeshSpec`].
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MeshTable {
    #[serde(default = "default_mesh_file")]
    file: String,
    #[serde(default)]
    adaptivity: f64,
}

fn default_mesh_file() -> String {
    MeshSpec::default().file
}

impl<'de> Deserialize<'de> for MeshSpec {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = MeshSpec;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a file name such as \"surface.usd\" or a table { file, adaptivity }")
            }
            fn visit_str<E: serde::de::Error>(self, file: &str) -> Result<MeshSpec, E> {
                Ok(MeshSpec { file: file.to_owned(), ..MeshSpec::default() })
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<MeshSpec, A::Error> {
                let table = MeshTable::deserialize(serde::de::value::MapAccessDeserializer::new(map))?;
                Ok(MeshSpec { file: table.file, adaptivity: table.adaptivity })
            }
        }
        deserializer.deserialize_any(Visitor)
    }
}

impl Scene {
    /// A material by name.
    pub fn material_index(&self, name: &str) -> Option<usize> {
        self.materials.iter().position(|m| m.name == name)
    }

    /// Whether any part of the scene needs a temperature field.
    pub fn has_temperature(&self) -> bool {
        self.thermal.is_some()
            || self.objects.iter().any(|o| o.temperature.is_some())
            || self.colliders.iter().any(|c| c.temperature.is_some())
    }

    /// Whether the heat equation is solved: there is a temperature field and it can change
    /// (exchange with the surroundings, a heated collider, or objects not all at one temperature).
    pub fn needs_heat_solve(&self) -> bool {
        if self.solver.heat == HeatSolver::Off || !self.has_temperature() {
            return false;
        }
        let exchange = self.thermal.is_some() || self.colliders.iter().any(|c| c.temperature.is_some());
        let mut uniform = self.objects.iter().map(|o| match o.temperature {
            Some(TemperatureSpec::Uniform(t)) => Some(t),
            None => Some(ThermalSettings::default().ambient),
            _ => None,
        });
        let first = uniform.next().flatten();
        let isothermal = first.is_some() && uniform.all(|t| t == first);
        exchange || !isothermal
    }

    /// Whether the viscous term (and the collider friction, a viscous drag) is computed: not
    /// with `viscosity = "off"`, nor with `"auto"` when every material is Newtonian and the
    /// most viscous one would diffuse momentum over the whole animation by less than
    /// [`NEGLIGIBLE_VISCOUS_DIFFUSION`] of a particle spacing squared (ν T / Δx²): a term that
    /// cannot move the flow at the resolution the scene resolves. Water at centimetre spacings
    /// (ν = 1e-6 m²/s) is inviscid by this measure; every melt is not.
    pub fn computes_viscosity(&self) -> bool {
        match self.solver.viscosity {
            ViscositySolver::Off => false,
            ViscositySolver::Explicit | ViscositySolver::Implicit => true,
            ViscositySolver::Auto => {
                let mut kinematic = 0.0f64;
                for material in &self.materials {
                    let p = material.resolve();
                    if !p.is_newtonian() {
                        return true;
                    }
                    kinematic = kinematic.max(p.consistency / p.density);
                }
                let duration = f64::from(self.scene.frames.saturating_sub(1)) / self.scene.fps;
                let spacing = self.scene.particle_spacing;
                kinematic * duration >= NEGLIGIBLE_VISCOUS_DIFFUSION * spacing * spacing
            }
        }
    }

    /// Thermal settings in force (defaults where `[thermal]` is absent).
    pub fn thermal_or_default(&self) -> ThermalSettings {
        self.thermal.clone().unwrap_or_default()
    }

    /// Whether an output attribute was requested.
    pub fn wants(&self, attribute: PointAttribute) -> bool {
        self.output.attributes.contains(&attribute)
    }
}
