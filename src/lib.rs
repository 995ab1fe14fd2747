//! viscomelt melts solid objects: a closed mesh, a material and a temperature field go in; an
//! SPH simulation of the object as a viscoplastic fluid (the General Newtonian Fluid model of
//! de Souza Mendes, after Paiva et al., "Particle-based viscoplastic fluid/solid simulation",
//! CAD 2009) runs; a USD point cache comes out.
//!
//! ```text
//! mesh file / DCC arrays ──► mesh::TriMesh ──► lattice sampling ──► sim::Particles
//! scene.toml / Python ─────► scene::Scene (materials, objects, colliders, thermal, output)
//! Scene + Particles ───────► sim::Simulation::advance_frame() ── substeps of step():
//!     neighbours → density → strain rate → viscosity η(γ̇, J(T)) → pressure → forces
//!     → heat (conduction, exchange, sources) → integrate → adapt dt (frames land exactly)
//! frames ──────────────────► export: USD points (value clips, crash-safe, text or crate), stats
//! point cache ─────────────► cache: frames read back ──► preview: a contact sheet
//! ```
//!
//! The modules follow that flow: [`scene`], [`mesh`], [`sim`], [`usd`] (the layer encodings),
//! [`export`], [`cache`], [`preview`], and [`run`], which drives a whole scene from setup to the last
//! frame for the CLI and the Python package.

pub mod error;
pub mod scene;
pub mod mesh;
pub mod sim;
pub mod usd;
pub mod export;
pub mod cache;
pub mod preview;
pub mod run;
pub mod interrupt;
pub mod resume;
#[cfg(feature = "openvdb")]
pub mod surfacing;
pub mod validate;
pub mod bench;
pub mod cli;

pub use error::Error;
pub use run::{RunOptions, RunSummary, run_scene};
pub use scene::Scene;
pub use sim::Simulation;
