//! The crate's error: one enum per module, gathered here.

/// Any viscomelt error. Each variant wraps one module's error enum.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A scene file or value is wrong.
    #[error(transparent)]
    Scene(#[from] crate::scene::SceneError),
    /// A mesh could not be read or used.
    #[error(transparent)]
    Mesh(#[from] crate::mesh::MeshError),
    /// The simulation could not be set up or became unstable.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// An output could not be written.
    #[error(transparent)]
    Export(#[from] crate::export::ExportError),
    /// A checkpoint could not be written, read or matched to the scene.
    #[error(transparent)]
    Checkpoint(#[from] crate::sim::checkpoint::CheckpointError),
    /// A `viscomelt surface` job could not run.
    #[cfg(feature = "openvdb")]
    #[error(transparent)]
    Surfacing(#[from] crate::surfacing::SurfacingError),
    /// A point cache could not be read back.
    #[error(transparent)]
    Cache(#[from] crate::cache::CacheError),
    /// A preview could not be rendered or written.
    #[error(transparent)]
    Preview(#[from] crate::preview::PreviewError),
    /// The reference or stress suite could not run or write its report.
    #[error(transparent)]
    Validate(#[from] crate::validate::ValidateError),
    /// A benchmark's child process could not be run or read.
    #[error(transparent)]
    Bench(#[from] crate::bench::memory::BenchError),
    /// SPlisHSPlasH could not be run beside a benchmark, or its output read.
    #[error(transparent)]
    Anchor(#[from] crate::bench::splishsplash::AnchorError),
}

impl Error {
    /// Whether the error is the user's input (exit code 2) rather than an internal failure.
    pub fn is_bad_input(&self) -> bool {
        match self {
            Error::Scene(_) | Error::Mesh(_) => true,
            Error::Sim(e) => !matches!(
                e,
                crate::sim::SimError::Unstable { .. } | crate::sim::SimError::Threads { .. } | crate::sim::SimError::Interrupted { .. }
            ),
            Error::Export(_) | Error::Checkpoint(_) | Error::Cache(_) | Error::Preview(_) => true,
            #[cfg(feature = "openvdb")]
            Error::Surfacing(_) => true,
            Error::Validate(e) => matches!(e, crate::validate::ValidateError::Write { .. }),
            Error::Bench(_) => false,
            Error::Anchor(e) => matches!(e, crate::bench::splishsplash::AnchorError::Start { .. }),
        }
    }
}
