//! The solver: particles, kernels, neighbours and the stages of one step, in the order the data
//! flows (DESIGN.md §3). [`Simulation::step`] reads as the algorithm; each stage is a function of
//! its own module whose doc says what it reads, what it writes and which paper it follows.

pub mod cg;
pub mod checkpoint;
pub mod coincident;
pub mod density;
pub mod domain;
pub mod dfsph;
pub mod heat;
pub mod implicit_heat;
pub mod implicit_viscosity;
pub mod integrate;
pub mod kernel;
pub mod material;
pub mod memory;
pub mod neighbours;
pub mod no_slip;
pub mod particles;
pub mod pressure;
pub mod rigid;
pub mod rheology;
pub mod scratch;
pub mod setup;
pub mod stats;
pub mod sum;
pub mod timestep;
pub mod view;
pub mod viscosity;

mod simulation;

pub use kernel::Kernel;
pub use material::Material;
pub use particles::{Boundary, Particles};
pub use simulation::{Clock, HeatSettings, Settings, Simulation, SolverWork};
pub use stats::{FrameStats, Stage, StageTimes};

use std::path::PathBuf;

/// Problems while setting up or running a simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A mesh could not be used.
    #[error(transparent)]
    Mesh(#[from] crate::mesh::MeshError),
    /// The spacing would need absurdly much memory ([`memory::MAX_ESTIMATED_BYTES`]).
    #[error(
        "[[object]] {object:?}: [scene] field `particle_spacing` would need about {estimate:.3e} particles \
         (≈ {gib:.1} GiB estimated), more than the limit of {limit_gib:.0} GiB: is the spacing in metres?",
        gib = bytes / memory::GIB,
        limit_gib = limit_bytes / memory::GIB
    )]
    TooManyParticles { object: String, estimate: f64, bytes: f64, limit_bytes: f64 },
    /// No lattice point fell inside an object.
    #[error("[[object]] {object:?}: no particle fits inside it at [scene] particle_spacing = {particle_spacing} m (too small an object, or a mesh with no inside)")]
    NothingInside { object: String, particle_spacing: f64 },
    /// An object so far from the origin that single precision cannot place its particles finely enough.
    #[error(
        "[[object]] {object:?}: its coordinates reach {coordinate:e} m, where single precision steps by {step:e} m, \
         more than [solver] density_tolerance × [scene] particle_spacing = {limit:e} m: move it near the origin \
         (`translate`) and place the result with a transform in the DCC"
    )]
    Precision { object: String, coordinate: f32, step: f32, limit: f64 },
    /// Every particle of an object started inside an earlier object or a collider.
    #[error("[[object]] {object:?}: every particle starts inside {by} (earlier objects keep the space they share with later ones; nothing starts inside a collider)")]
    Covered { object: String, by: String },
    /// `temperature = { vertex = true }` on a mesh without per-vertex temperatures.
    #[error("[[object]] {object:?} field `temperature.vertex`: {} has no per-vertex `temperature` values", mesh.display())]
    NoVertexTemperatures { object: String, mesh: PathBuf },
    /// A step kept producing non-finite values or breaking the CFL condition at ever smaller dt.
    #[error("the simulation became unstable at t = {time:.6} s (step {step}) even with dt = {dt:.3e} s: {reason}")]
    Unstable { time: f64, step: u64, dt: f64, reason: String },
    /// The thread pool could not be built.
    #[error("[solver] field `threads`: cannot start {threads} threads: {message}")]
    Threads { threads: usize, message: String },
    /// [`Simulation::hold`] got flags for a different number of particles.
    #[error("hold: {flags} flags for {particles} particles")]
    HoldLength { flags: usize, particles: usize },
    /// A substep callback asked to stop (an [`crate::interrupt::Interrupt`], a Python exception): the
    /// frame in progress is unfinished, and the next `advance_frame` finishes it.
    #[error("stopped during frame {frame} by a substep callback")]
    Interrupted { frame: u32 },
    /// A method the scene asks for that this build does not provide.
    #[error("[solver] field `{field}`: {message}")]
    Unsupported { field: &'static str, message: String },
}
