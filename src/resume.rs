//! Checkpoints on disk (`[output] checkpoint_every`) and `run --resume`: where they live, how they
//! land, and which one a resumed run continues from. The bytes are [`crate::sim::checkpoint`]'s.
//!
//! ```text
//! out/melt.usda                               the point cache's stage
//! out/melt.checkpoints/melt.0010.ckpt         the solver state at the end of frame 10
//! out/melt.checkpoints/melt.0020.ckpt         ... the newest KEPT of them stay
//! ```
//!
//! A checkpoint is written after every output of its frame has landed (clips, stages, level sets,
//! statistics), to a hidden temporary name, fsynced and renamed; so a checkpoint on disk is complete
//! and every frame up to it is complete too. A run that does not resume removes the checkpoints of
//! an earlier run of the same cache name first: they describe outputs that it overwrites.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::scene::Scene;
use crate::sim::Simulation;
use crate::sim::checkpoint::{CheckpointError, SceneIdentity};

/// How many of the newest checkpoints stay on disk: the newest, and the one before it should the
/// newest ever be unreadable (a damaged disk; a killed write leaves only a temporary file).
pub const KEPT: usize = 2;

/// The checkpoints of one run's cache.
#[derive(Debug)]
pub struct CheckpointStore {
    dir: PathBuf,
    stem: String,
    identity: SceneIdentity,
    setup: u32,
}

/// The checkpoint a resumed run continues from.
#[derive(Debug, Clone)]
pub struct Restored {
    /// Its frame: frames 1 to this one are on disk already.
    pub frame: u32,
    /// Its file.
    pub path: PathBuf,
    /// Newer checkpoints that could not be read, each with the reason.
    pub skipped: Vec<String>,
}

impl CheckpointStore {
    /// The store beside `scene`'s cache (`scene` with the run options applied), for `simulation`
    /// as it was set up (before any step: its state is fingerprinted here).
    pub fn new(scene: &Scene, simulation: &mut Simulation) -> Self {
        let usd = Path::new(&scene.output.usd);
        let stem = usd.file_stem().map_or_else(|| "melt".to_owned(), |s| s.to_string_lossy().into_owned());
        let stage_dir = scene.output.dir.join(usd).parent().map(Path::to_path_buf).unwrap_or_default();
        Self { dir: stage_dir.join(format!("{stem}.checkpoints")), stem, identity: SceneIdentity::of(scene), setup: simulation.setup_fingerprint() }
    }

    /// The directory the checkpoints go to.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The file of `frame`'s checkpoint.
    pub fn path(&self, frame: u32) -> PathBuf {
        self.dir.join(format!("{}.{frame:04}.ckpt", self.stem))
    }

    fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
        move |source| CheckpointError::Io { path: path.to_path_buf(), source }
    }

    /// The checkpoints on disk, newest first.
    pub fn list(&self) -> Result<Vec<(u32, PathBuf)>, CheckpointError> {
        let entries = match fs::read_dir(&self.dir) {
            Ok(entries) => entries,
            // No directory (or a file where one would be): no checkpoints, and the output writers name the
            // unusable output directory themselves.
            Err(e) if matches!(e.kind(), std::io::ErrorKind::NotFound | std::io::ErrorKind::NotADirectory) => return Ok(Vec::new()),
            Err(e) => return Err(Self::io(&self.dir)(e)),
        };
        let prefix = format!("{}.", self.stem);
        let mut found = Vec::new();
        for entry in entries {
            let entry = entry.map_err(Self::io(&self.dir))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if let Some(frame) = name.strip_prefix(&prefix).and_then(|r| r.strip_suffix(".ckpt")).and_then(|f| f.parse::<u32>().ok()) {
                found.push((frame, entry.path()));
            }
        }
        found.sort_by_key(|(frame, _)| std::cmp::Reverse(*frame));
        Ok(found)
    }

    /// Removes every checkpoint of this cache name and any temporary file a killed write left.
    pub fn clear(&self) -> Result<(), CheckpointError> {
        for (_, path) in self.list()? {
            fs::remove_file(&path).map_err(Self::io(&path))?;
        }
        self.remove_temporary_files()
    }

    fn remove_temporary_files(&self) -> Result<(), CheckpointError> {
        let Ok(entries) = fs::read_dir(&self.dir) else { return Ok(()) };
        let prefix = format!(".{}.", self.stem);
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with(&prefix) && name.ends_with(".ckpt.tmp") {
                fs::remove_file(entry.path()).map_err(Self::io(&entry.path()))?;
            }
        }
        Ok(())
    }

    /// Writes the checkpoint of `simulation`'s current frame atomically and removes all but the
    /// [`KEPT`] newest; returns its file.
    pub fn write(&self, simulation: &mut Simulation) -> Result<PathBuf, CheckpointError> {
        let bytes = simulation.encode_checkpoint(&self.identity, self.setup);
        fs::create_dir_all(&self.dir).map_err(Self::io(&self.dir))?;
        let path = self.path(simulation.clock().frame);
        crate::export::usd::clips::write_atomic(&path, |w| w.write_all(&bytes)).map_err(|error| match error {
            crate::export::UsdError::Io { path, error } => CheckpointError::Io { path, source: error },
            other => CheckpointError::Io { path: path.clone(), source: std::io::Error::other(other.to_string()) },
        })?;
        for (_, old) in self.list()?.into_iter().skip(KEPT) {
            fs::remove_file(&old).map_err(Self::io(&old))?;
        }
        Ok(path)
    }

    /// Loads the newest checkpoint into `simulation` (freshly set up from the same scene); `None`
    /// when there is none. A checkpoint that cannot be read (damaged, truncated) is skipped for the
    /// one before it; one written for a different scene or setup is an error naming the file and
    /// the differences, since continuing would mix two scenes in one cache.
    pub fn restore_newest(&self, simulation: &mut Simulation) -> Result<Option<Restored>, CheckpointError> {
        let mut skipped = Vec::new();
        for (_, path) in self.list()? {
            let bytes = fs::read(&path).map_err(Self::io(&path))?;
            match simulation.restore_checkpoint(&bytes, &path, &self.identity) {
                Ok(frame) => return Ok(Some(Restored { frame, path, skipped })),
                Err(error @ CheckpointError::Corrupt { .. }) => skipped.push(error.to_string()),
                Err(error) => return Err(error),
            }
        }
        if skipped.is_empty() {
            Ok(None)
        } else {
            Err(CheckpointError::Corrupt { path: self.dir.clone(), reason: format!("no readable checkpoint: {}", skipped.join("; ")) })
        }
    }
}
