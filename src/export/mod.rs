//! Outputs: the USD point cache ([`usd`]), the OpenVDB level sets ([`vdb`]) and the surface mesh
//! stage ([`surface`]) (both with the `openvdb` feature), and the per-frame statistics as JSON lines.
//!
//! [`FrameExport`] gathers one frame of a [`Simulation`] in id order, object by object, computing
//! only the attributes the scene asked for.

pub mod usd;
#[cfg(feature = "openvdb")]
pub mod vdb;
#[cfg(feature = "openvdb")]
pub mod surface;

use std::io::{Seek, Write};
use std::path::{Path, PathBuf};

use glam::Vec3;

use crate::scene::{PointAttribute, Scene};
use crate::sim::{FrameStats, Simulation};

pub use usd::{PointAttributes, PointsFrame, StageSettings, UsdCacheWriter, UsdError, VolumeField};

/// Problems writing outputs.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The USD cache.
    #[error(transparent)]
    Usd(#[from] UsdError),
    /// The level sets.
    #[cfg(feature = "openvdb")]
    #[error(transparent)]
    Vdb(#[from] vdb::VdbError),
    /// The statistics file.
    #[error("[output] field `stats`: cannot write {}: {error}", path.display())]
    Stats { path: PathBuf, error: std::io::Error },
}

/// One frame's per-point arrays in id order.
#[derive(Debug, Default)]
pub struct FrameExport {
    positions: Vec<Vec3>,
    velocities: Vec<Vec3>,
    ids: Vec<i64>,
    temperature: Vec<f32>,
    phase: Vec<f32>,
    /// Start of each object's run in the arrays, plus the end.
    object_starts: Vec<usize>,
}

impl FrameExport {
    /// Gathers the current state of `simulation`, sorted by id, with the attributes in `wanted`.
    pub fn gather(&mut self, simulation: &Simulation, wanted: PointAttributes) {
        let particles = simulation.particles();
        let n = particles.len();
        // Ids are 0..n, assigned object after object, so id order is object order.
        let mut order = vec![0u32; n];
        for (i, &id) in particles.id.iter().enumerate() {
            order[id as usize] = i as u32;
        }
        self.positions.clear();
        self.positions.extend(order.iter().map(|&i| particles.position[i as usize]));
        self.ids.clear();
        self.ids.extend(order.iter().map(|&i| particles.id[i as usize]));
        self.velocities.clear();
        if wanted.velocity {
            self.velocities.extend(order.iter().map(|&i| particles.velocity[i as usize]));
        }
        self.temperature.clear();
        if wanted.temperature {
            let uniform = simulation.settings().uniform_temperature;
            self.temperature
                .extend(order.iter().map(|&i| particles.temperature.get(i as usize).copied().unwrap_or(uniform) as f32));
        }
        self.phase.clear();
        if wanted.phase {
            let melt = simulation.melt_fraction();
            self.phase.extend(order.iter().map(|&i| melt[i as usize]));
        }
        self.object_starts.clear();
        let mut start = 0;
        self.object_starts.push(0);
        for &count in &simulation.setup_report().particles_per_object {
            start += count;
            self.object_starts.push(start);
        }
    }

    /// Every object's positions, one after the other, in id order, m.
    pub fn positions(&self) -> &[Vec3] {
        &self.positions
    }

    /// The temperatures in the order of [`FrameExport::positions`], °C, when gathered.
    pub fn temperatures(&self) -> Option<&[f32]> {
        (!self.temperature.is_empty() || self.positions.is_empty()).then_some(&self.temperature)
    }

    /// The gathered frame, one [`PointsFrame`] per object.
    pub fn objects(&self, width: f32) -> Vec<PointsFrame<'_>> {
        fn slice(v: &[f32], r: std::ops::Range<usize>) -> Option<&[f32]> {
            if v.is_empty() { None } else { Some(&v[r]) }
        }
        self.object_starts
            .windows(2)
            .map(|w| {
                let range = w[0]..w[1];
                PointsFrame {
                    positions: &self.positions[range.clone()],
                    velocities: if self.velocities.is_empty() { None } else { Some(&self.velocities[range.clone()]) },
                    ids: &self.ids[range.clone()],
                    width,
                    temperature: slice(&self.temperature, range.clone()),
                    phase: slice(&self.phase, range),
                }
            })
            .collect()
    }
}

/// The attributes a scene asked for.
pub fn requested_attributes(scene: &Scene) -> PointAttributes {
    PointAttributes {
        velocity: scene.wants(PointAttribute::Velocity),
        temperature: scene.wants(PointAttribute::Temperature),
        phase: scene.wants(PointAttribute::Phase),
    }
}

/// Appends frame statistics as JSON lines, written per frame so a cut-off run keeps them.
pub struct StatsWriter {
    path: PathBuf,
    file: std::fs::File,
    /// Bytes of whole lines written.
    length: u64,
}

impl StatsWriter {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> Result<Self, ExportError> {
        Self::open(path, None)
    }

    /// Creates (truncates) `path`, or with `kept_frames = Some(n)` (a resumed run) keeps its first
    /// `n` lines, frames 1 to n, and drops what follows (frames after the checkpoint, or a line
    /// cut off mid-write), then appends.
    pub fn open(path: &Path, kept_frames: Option<u32>) -> Result<Self, ExportError> {
        let error = |error| ExportError::Stats { path: path.to_path_buf(), error };
        let Some(kept) = kept_frames else {
            let file = std::fs::File::create(path).map_err(error)?;
            return Ok(Self { path: path.to_path_buf(), file, length: 0 });
        };
        let text = match std::fs::read_to_string(path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(error(e)),
        };
        let lines: Vec<&str> = text.split_inclusive('\n').filter(|l| l.ends_with('\n')).take(kept as usize).collect();
        if lines.len() < kept as usize {
            return Err(error(std::io::Error::other(format!("holds {} complete lines, the checkpoint follows frame {kept}", lines.len()))));
        }
        usd::clips::write_atomic(path, |w| w.write_all(lines.concat().as_bytes())).map_err(|e| error(std::io::Error::other(e.to_string())))?;
        let file = std::fs::OpenOptions::new().append(true).open(path).map_err(error)?;
        let length = lines.iter().map(|l| l.len() as u64).sum();
        Ok(Self { path: path.to_path_buf(), file, length })
    }

    /// Writes one frame's line. A write that fails part-way (a full disk) is cut back to the last whole
    /// line, so that readers of the file never meet half a line.
    pub fn write(&mut self, stats: &FrameStats) -> Result<(), ExportError> {
        let mut line = serde_json::to_string(stats).expect("frame stats serialise");
        line.push('\n');
        if let Err(error) = self.file.write_all(line.as_bytes()) {
            let _ = self.file.set_len(self.length).and_then(|()| self.file.seek(std::io::SeekFrom::Start(self.length)));
            return Err(ExportError::Stats { path: self.path.clone(), error });
        }
        self.length += line.len() as u64;
        Ok(())
    }
}
