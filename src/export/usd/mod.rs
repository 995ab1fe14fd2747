//! USD point cache: one `UsdGeom.Points` prim per object, written as value clips so that a run killed
//! at any moment leaves a cache that opens and holds every finished frame (DESIGN §5), in either
//! encoding: text (`.usda`) or the binary crate format (`.usdc`, and `.usd`, the default, as crate).
//!
//! # Layout on disk
//!
//! For a stage path `out/melt.usd` (crate; a `.usda` stage has `.usda` clips):
//!
//! ```text
//! out/melt.usd                          top-level stage: metadata, /World, one Points prim per object,
//!                                       attribute declarations and the clip metadata (rewritten per frame)
//! out/melt.frames/melt.manifest.usdc    clip manifest: which attributes the clips hold (written once)
//! out/melt.frames/melt.0001.usdc        one value clip per finished frame: that frame's time samples
//! out/melt.frames/melt.0002.usdc        of every object's prim (frame number zero-padded to 4 digits)
//! ...
//! ```
//!
//! Each layer is described once as a [`crate::usd::Layer`] and written by the stage's
//! [`crate::usd::Encoding`]; [`clips`] holds the layout both this writer and the surface mesh stage use.
//!
//! # Why value clips, and why it survives SIGKILL
//!
//! A single layer holding all time samples would have to be rewritten (or appended to and left without
//! its closing braces) on every frame; a kill mid-write would leave a file that does not parse. Instead every
//! frame goes to its own small layer, and the top-level stage only *lists* the finished ones. Every file is
//! written to a temporary file in the same directory (`.<file name>.tmp`, a name that matches no clip
//! pattern), flushed, `fsync`ed, and renamed over its target, which is atomic on POSIX file systems. The
//! order is: clip layer lands → top-level stage is rewritten to cover it. So at any instant the top-level
//! stage on disk is either the previous complete version or the new complete version, and every clip it
//! names is complete. A kill between the two renames leaves one finished clip that the stage does not list
//! yet (the stage then ends one frame early); a kill during a write leaves only a `.tmp` file, which the next
//! [`UsdCacheWriter::create`] of the same name removes.
//!
//! The clip metadata is *explicit* (`assetPaths`, `active`, `times`), authored once on `/World` with
//! `primPath = "/World"`, so one clip set serves every object prim below it. Template clips
//! (`templateAssetPath = "./melt.frames/melt.####.usda"`) resolve correctly too and are smaller, but
//! usd-core 26.11's dependency walker (`UsdUtils` asset localization, run by the
//! `usdUtilsValidators:MissingReferenceValidator` and `UsdzPackageValidator`) treats the template as a
//! literal asset path and warns that `melt.####.usda` does not resolve, and `UsdClipsAPI` reports the
//! derived paths as absolute. Explicit metadata costs about 60 bytes per frame (≈ 60 kB at 1000 frames),
//! which is negligible next to the clips themselves, passes the validators silently, keeps authored paths
//! relative (the cache can be moved), and copes with gaps and negative frame numbers.
//!
//! The manifest (`manifestAssetPath`) lists every attribute the clips author, so USD never has to open
//! clips to learn that; it is written once by [`UsdCacheWriter::create`]. Clip layers ignore metadata and
//! defaults, so everything that is not a time sample (attribute declarations, `interpolation`, stage
//! metadata) lives in the top-level stage.
//!
//! Reading costs: opening the stage opens no clip; `attr.Get(t)` opens only the clip active at `t`;
//! `attr.GetTimeSamples()` opens and parses every clip (USD has to ask each one).
//!
//! # Values
//!
//! `widths` (one per point, interpolation `vertex`) is the particle spacing; `primvars:temperature` and
//! `primvars:phase` have interpolation `vertex` (one value per point, as `UsdGeom.PrimvarsAPI` and
//! Hydra read per-point data). `extent` is the points' bounds expanded by half the width. The volume's
//! `extent` (time-sampled in the top-level stage, one sample per frame with a `.vdb` file) is the union
//! of every object's point bounds expanded by the padding given to [`UsdCacheWriter::declare_volume`]:
//! the particle radius plus the narrow band's half width, which bounds every active voxel the
//! rasteriser can set (a conservative bound, not the level set's own bounding box). Non-finite values
//! are never written: [`UsdCacheWriter::write_frame`] returns [`UsdError::NonFinite`] and writes nothing
//! for that frame. Float text is described in [`crate::usd::text`].

pub(crate) mod clips;

use std::borrow::Cow;
use std::collections::HashSet;
use std::io;
use std::path::{Path, PathBuf};

use glam::Vec3;

use crate::usd::{Attribute, Encoding, Layer, Prim, Property, Value};
use clips::ClipLayout;
#[cfg(feature = "openvdb")]
pub(crate) use clips::is_frame_number;

/// Errors of the USD point-cache writer. Every variant names the file it was writing (or would have
/// written), so a message alone tells the user where the problem is.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UsdError {
    /// A directory of the cache could not be created (or exists as a file).
    #[error("cannot create USD cache directory {}: {error}", .path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// What the operating system said.
        error: io::Error,
    },
    /// Writing, syncing, renaming or removing a cache file failed (unwritable directory, full disk, ...).
    #[error("cannot write USD cache file {}: {error}", .path.display())]
    Io {
        /// The file being written (the final name, not the temporary one).
        path: PathBuf,
        /// What the operating system said.
        error: io::Error,
    },
    /// [`StageSettings`] or the stage path cannot describe a valid cache.
    #[error("invalid USD cache {}: {reason}", .path.display())]
    InvalidSettings {
        /// The top-level stage path.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Frames must be at or after `start_frame` and strictly increasing.
    #[error("USD cache {}: cannot write frame {frame}: {reason}", .path.display())]
    FrameOrder {
        /// The top-level stage path.
        path: PathBuf,
        /// The frame that was passed.
        frame: i64,
        /// Why it is out of order.
        reason: String,
    },
    /// `write_frame` got a different number of objects than `StageSettings::object_names`.
    #[error(
        "USD cache {}: frame has {found} objects, the stage declares {expected}",
        .path.display()
    )]
    ObjectCount {
        /// The clip layer that would have been written.
        path: PathBuf,
        /// Number of object names in the settings.
        expected: usize,
        /// Number of [`PointsFrame`]s passed.
        found: usize,
    },
    /// A per-point array does not have one value per point.
    #[error(
        "USD cache {}: object `{object}`: {attribute} has {found} values, expected {expected} (one per point)",
        .path.display()
    )]
    LengthMismatch {
        /// The clip layer that would have been written.
        path: PathBuf,
        /// The object's name as given in the settings.
        object: String,
        /// The USD attribute name.
        attribute: &'static str,
        /// Number of points.
        expected: usize,
        /// Length of the offending array.
        found: usize,
    },
    /// An attribute requested in [`PointAttributes`] was not supplied.
    #[error(
        "USD cache {}: object `{object}`: {attribute} was requested in the output attributes but not supplied",
        .path.display()
    )]
    MissingAttribute {
        /// The clip layer that would have been written.
        path: PathBuf,
        /// The object's name as given in the settings.
        object: String,
        /// The USD attribute name.
        attribute: &'static str,
    },
    /// A value is NaN or infinite; the frame is not written, so the cache never holds one.
    #[error(
        "USD cache {}: object `{object}`: {attribute}[{index}] is {value}; refusing to write a non-finite value",
        .path.display()
    )]
    NonFinite {
        /// The clip layer that would have been written.
        path: PathBuf,
        /// The object's name as given in the settings.
        object: String,
        /// The USD attribute name.
        attribute: &'static str,
        /// Index of the first offending point.
        index: usize,
        /// The offending component.
        value: f32,
    },
    /// A value is outside its documented range (`primvars:phase` ∈ [0, 1], `widths` > 0).
    #[error(
        "USD cache {}: object `{object}`: {attribute}[{index}] = {value} is outside {range}",
        .path.display()
    )]
    OutOfRange {
        /// The clip layer that would have been written.
        path: PathBuf,
        /// The object's name as given in the settings.
        object: String,
        /// The USD attribute name.
        attribute: &'static str,
        /// Index of the first offending point (0 for the per-object width).
        index: usize,
        /// The offending value.
        value: f32,
        /// The allowed range, in words.
        range: &'static str,
    },
}

/// Which optional per-point attributes the cache holds (`[output] attributes` in scene.toml). Only these
/// are declared in the stage and written per frame: nothing is exported that nobody asked for.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PointAttributes {
    /// `velocities` (vector3f[], m/s), used by renderers for motion blur.
    pub velocity: bool,
    /// `primvars:temperature` (float[], °C, interpolation "vertex").
    pub temperature: bool,
    /// `primvars:phase` (float[] in [0, 1]: 0 solid, 1 liquid; interpolation "vertex").
    pub phase: bool,
}

/// What the top-level stage declares; fixed for the life of a [`UsdCacheWriter`].
#[derive(Debug, Clone, PartialEq)]
pub struct StageSettings {
    /// Frames per second: written as both `timeCodesPerSecond` and `framesPerSecond`, so one time code is
    /// one frame.
    pub fps: f64,
    /// First frame of the animation (`startTimeCode`); scene.toml frames start at 1.
    pub start_frame: i64,
    /// One `UsdGeom.Points` prim per name at `/World/<name>`, names sanitised to USD identifiers (see
    /// [`sanitize_identifier`]; duplicates after sanitising get `_2`, `_3`, ...). `write_frame` takes the
    /// objects in this order.
    pub object_names: Vec<String>,
    /// Optional attributes to declare and write.
    pub attributes: PointAttributes,
}

/// One object's points at one frame, borrowed from the simulation. Every per-point slice has one entry
/// per point; `velocities`, `temperature` and `phase` must be `Some` exactly when requested in
/// [`PointAttributes`] (a supplied but unrequested array is ignored, not written).
#[derive(Debug, Clone, Copy)]
pub struct PointsFrame<'a> {
    /// Particle positions (m) → `points` (point3f[]).
    pub positions: &'a [Vec3],
    /// Particle velocities (m/s) → `velocities` (vector3f[]).
    pub velocities: Option<&'a [Vec3]>,
    /// Stable particle ids → `ids` (int64[]); the same particle keeps its id on every frame.
    pub ids: &'a [i64],
    /// Particle diameter (m, the particle spacing) → `widths` (float[], one per point, interpolation
    /// "vertex"); also expands `extent` by half of it.
    pub width: f32,
    /// Particle temperatures (°C) → `primvars:temperature`.
    pub temperature: Option<&'a [f32]>,
    /// Melted fraction in [0, 1] → `primvars:phase`.
    pub phase: Option<&'a [f32]>,
}

/// Writes a crash-safe USD point cache: a small top-level stage plus one value-clip layer per frame
/// (see the module docs for the layout and the write order).
#[derive(Debug)]
pub struct UsdCacheWriter {
    layout: ClipLayout,
    settings: StageSettings,
    /// Sanitised, unique prim names, in `object_names` order.
    prim_names: Vec<String>,
    /// Finished frames, strictly increasing; each has a complete clip layer on disk.
    frames: Vec<i64>,
    /// The `UsdVol.Volume` of the level-set sequence, when one is declared.
    volume: Option<VolumeSequence>,
    /// The volume's fields and samples in the stage as it was on disk when
    /// [`UsdCacheWriter::reopen`]ed, for [`UsdCacheWriter::declare_volume`] or
    /// [`UsdCacheWriter::keep_volume`] to carry over.
    reopened_volume: (Vec<VolumeField>, Vec<VolumeSample>),
}

/// The level-set sequence referenced from the stage: a `UsdVol.Volume` at `/World/<prim_name>`
/// with one `OpenVDBAsset` child per grid, whose `filePath` has one time sample per finished frame.
#[derive(Debug, Clone)]
struct VolumeSequence {
    prim_name: String,
    /// Grid names in the files (`surface`, optionally `temperature`), each with its field class.
    fields: Vec<VolumeField>,
    /// How far the level set can reach past the particle centres, m.
    padding: f32,
    /// `(frame, path relative to the stage, extent)` of every finished frame that has a file.
    files: Vec<(i64, String, [Vec3; 2])>,
}

/// `(frame, .vdb path as authored, extent)` of one frame of a volume.
type VolumeSample = (i64, String, [Vec3; 2]);

/// A grid of the `.vdb` files and its `OpenVDBAsset.fieldClass`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VolumeField {
    /// The `surface` level set (`fieldClass = "levelSet"`).
    Surface,
    /// The `temperature` grid (`fieldClass = "fogVolume"`).
    Temperature,
}

impl VolumeField {
    /// The grid name in the file, also the field and child prim name.
    pub fn grid_name(self) -> &'static str {
        match self {
            VolumeField::Surface => "surface",
            VolumeField::Temperature => "temperature",
        }
    }

    fn field_class(self) -> &'static str {
        match self {
            VolumeField::Surface => "levelSet",
            VolumeField::Temperature => "fogVolume",
        }
    }
}

impl UsdCacheWriter {
    /// Starts a cache at `path` (e.g. `out/melt.usd`): `.usda` writes text, `.usdc` and `.usd` the crate
    /// format, for the stage and all its clips.
    ///
    /// Creates the stage's directory and `<stem>.frames/` next to it, atomically replaces the top-level
    /// stage with one that has no frames yet (so the stage opens at once, and any previous run's stage
    /// no longer points at old clips), then removes stale clip layers (of either encoding) and temporary
    /// files of a previous run of the same name, and writes the clip manifest. Errors name the directory
    /// or file that could not be created or written.
    pub fn create(path: &Path, settings: StageSettings) -> Result<Self, UsdError> {
        let writer = Self::with_layout(path, settings)?;
        writer.write_stage(&writer.frames, None)?;
        writer.layout.remove_stale_files()?;
        writer.layout.write(&writer.layout.manifest_path(), &writer.manifest())?;
        Ok(writer)
    }

    /// Checks `path` and `settings` and creates the directories; writes nothing.
    fn with_layout(path: &Path, settings: StageSettings) -> Result<Self, UsdError> {
        let invalid = |reason: String| UsdError::InvalidSettings { path: path.to_path_buf(), reason };
        if !(settings.fps.is_finite() && settings.fps > 0.0) {
            return Err(invalid(format!("fps must be a finite number above 0, got {}", settings.fps)));
        }
        if settings.object_names.iter().any(String::is_empty) {
            return Err(invalid("an object name is empty".into()));
        }
        let layout = ClipLayout::create(path)?;
        Ok(Self { layout, prim_names: unique_identifiers(&settings.object_names), settings, frames: Vec::new(), volume: None, reopened_volume: (Vec::new(), Vec::new()) })
    }

    /// Opens the cache at `path` as it is on disk, to continue it or to link level sets into it;
    /// `settings` must be the ones it was written with. Its frames are the clips present, and the
    /// volume samples (`.vdb` file and extent per frame) of its stage are kept for
    /// [`UsdCacheWriter::declare_volume`] to carry over.
    ///
    /// With `keep_through = Some(last)` (a resumed run), frames `start_frame..=last` must all be
    /// there; the stage is rewritten to list them (without a volume until one is declared), then the
    /// clips of later frames and temporary files are removed. With `None` (processes linking
    /// disjoint frames' level sets into a finished cache, one at a time under a lock) every clip
    /// present stays and the stage is rewritten only by the calls that follow; nothing is removed.
    pub fn reopen(path: &Path, settings: StageSettings, keep_through: Option<i64>) -> Result<Self, UsdError> {
        let mut writer = Self::with_layout(path, settings)?;
        let mut frames = writer.layout.frames_on_disk()?;
        if let Some(last) = keep_through {
            frames.retain(|&f| f <= last);
            if let Some(missing) = (writer.settings.start_frame..=last).find(|f| frames.binary_search(f).is_err()) {
                let reason = format!("cannot continue after frame {last}: the clip of frame {missing} ({}) is missing", writer.layout.clip_path(missing).display());
                return Err(UsdError::InvalidSettings { path: path.to_path_buf(), reason });
            }
        }
        writer.frames = frames;
        writer.reopened_volume = volume_samples_on_disk(path, &writer.volume_prim_name())?;
        writer.layout.write(&writer.layout.manifest_path(), &writer.manifest())?;
        if let Some(last) = keep_through {
            writer.write_stage(&writer.frames, None)?;
            writer.layout.remove_stale_files_after(last)?;
        }
        Ok(writer)
    }

    /// The frames the stage lists.
    pub fn frames(&self) -> &[i64] {
        &self.frames
    }

    /// After [`UsdCacheWriter::reopen`], for a writer that declares no volume of its own (a run that
    /// leaves its level sets to `viscomelt surface`): keeps the volume the stage had, with its samples of
    /// the frames still listed, and rewrites the stage. Nothing changes when it had none.
    pub fn keep_volume(&mut self) -> Result<(), UsdError> {
        let (fields, _) = &self.reopened_volume;
        if fields.is_empty() || self.volume.is_some() {
            return Ok(());
        }
        let fields = fields.clone();
        self.declare_volume(&fields, 0.0)
    }

    /// Adds (or replaces) the volume's sample of `frame`, a frame the stage lists whose `.vdb` file
    /// (`file`, relative to the stage's directory, or absolute) is complete on disk; `positions` are
    /// that frame's points (every object), for the extent. Rewrites the stage.
    pub fn link_volume_file(&mut self, frame: i64, file: &str, positions: &[Vec3]) -> Result<(), UsdError> {
        if self.frames.binary_search(&frame).is_err() {
            return Err(UsdError::FrameOrder { path: self.layout.stage.clone(), frame, reason: "the cache has no clip of this frame".into() });
        }
        let Some(volume) = &self.volume else {
            return Err(UsdError::InvalidSettings { path: self.layout.stage.clone(), reason: "a volume file was given but no volume was declared".into() });
        };
        let sample = (frame, file.to_owned(), volume_extent(volume, &self.layout.stage, positions.iter())?);
        let volume = self.volume.as_mut().expect("declared");
        volume.files.retain(|(f, _, _)| *f != frame);
        let at = volume.files.partition_point(|(f, _, _)| *f < frame);
        volume.files.insert(at, sample);
        self.write_stage(&self.frames, None)
    }

    /// The prim name a volume gets: `surface`, made unique among the objects' prims.
    fn volume_prim_name(&self) -> String {
        let mut names = self.settings.object_names.clone();
        names.push("surface".to_owned());
        unique_identifiers(&names).pop().unwrap_or_else(|| "surface".to_owned())
    }

    /// The encoding of the stage and its clips.
    pub fn encoding(&self) -> Encoding {
        self.layout.encoding
    }

    /// Writes frame `frame`: one entry of `objects` per object, in `object_names` order.
    ///
    /// Everything is checked before anything is written (object count, array lengths, requested
    /// attributes present, all values finite, phase in [0, 1], width > 0, frame after the previous one and
    /// not before `start_frame`); on such an error nothing on disk changes. Then the frame's clip layer
    /// `<stem>.frames/<stem>.<####>.<e>` lands atomically, holding time samples of `points`, `ids`,
    /// `widths`, `extent` (bounds of the points expanded by half the width) and the requested attributes,
    /// and the top-level stage is rewritten atomically with `endTimeCode = frame` and clip metadata that
    /// covers every finished frame. On an I/O error (disk full, ...) the stage on disk still describes the
    /// frames before this one, and the same frame may be written again.
    pub fn write_frame(&mut self, frame: i64, objects: &[PointsFrame<'_>]) -> Result<(), UsdError> {
        self.write_frame_with_volume(frame, objects, None)
    }

    /// Declares a `UsdVol.Volume` prim (named `surface`, or `surface_2`... if an object has that
    /// name) with one `OpenVDBAsset` per field, and rewrites the stage. Frames written afterwards
    /// with [`UsdCacheWriter::write_frame_with_volume`] add their `.vdb` file to every field's
    /// time-sampled `filePath`, and a sample of the volume's `extent`: the points' bounds expanded by
    /// `padding` (m; the particle radius plus the narrow band's half width bounds the level set).
    pub fn declare_volume(&mut self, fields: &[VolumeField], padding: f32) -> Result<(), UsdError> {
        if !(padding.is_finite() && padding >= 0.0) {
            return Err(UsdError::InvalidSettings { path: self.layout.stage.clone(), reason: format!("volume padding must be finite and at least 0, got {padding}") });
        }
        let prim_name = self.volume_prim_name();
        // After `reopen`: the samples of the frames still listed stay.
        let frames = &self.frames;
        let files = std::mem::take(&mut self.reopened_volume.1).into_iter().filter(|(f, _, _)| frames.binary_search(f).is_ok()).collect();
        self.volume = Some(VolumeSequence { prim_name, fields: fields.to_vec(), padding, files });
        self.write_stage(&self.frames, None)
    }

    /// [`UsdCacheWriter::write_frame`], and, with `volume_file` (the frame's `.vdb`, relative to the
    /// stage's directory, already complete on disk), a `filePath` time sample of the declared volume.
    /// The stage names the file only once it and the frame's clip have landed.
    pub fn write_frame_with_volume(&mut self, frame: i64, objects: &[PointsFrame<'_>], volume_file: Option<&str>) -> Result<(), UsdError> {
        let order_error = |reason: String| UsdError::FrameOrder { path: self.layout.stage.clone(), frame, reason };
        if frame < self.settings.start_frame {
            return Err(order_error(format!("it is before the start frame {}", self.settings.start_frame)));
        }
        if let Some(&last) = self.frames.last()
            && frame <= last
        {
            return Err(order_error(format!("frames must be strictly increasing and frame {last} was already written")));
        }
        let clip_path = self.layout.clip_path(frame);
        if objects.len() != self.prim_names.len() {
            return Err(UsdError::ObjectCount { path: clip_path, expected: self.prim_names.len(), found: objects.len() });
        }
        let mut extents = Vec::with_capacity(objects.len());
        for (object, name) in objects.iter().zip(&self.settings.object_names) {
            extents.push(self.check_object(&clip_path, name, object)?);
        }
        if volume_file.is_some() && self.volume.is_none() {
            return Err(UsdError::InvalidSettings { path: self.layout.stage.clone(), reason: "a volume file was given but no volume was declared".into() });
        }
        if let Some(file) = volume_file
            && (file.contains('@') || file.is_empty())
        {
            return Err(UsdError::InvalidSettings { path: self.layout.stage.clone(), reason: format!("volume file {file:?} cannot be an asset path") });
        }
        let volume_sample = match (&self.volume, volume_file) {
            (Some(volume), Some(file)) => Some((frame, file.to_owned(), volume_extent(volume, &self.layout.stage, objects.iter().flat_map(|o| o.positions))?)),
            _ => None,
        };

        self.layout.write(&clip_path, &self.clip(frame, objects, &extents))?;
        let mut frames = self.frames.clone();
        frames.push(frame);
        self.write_stage(&frames, volume_sample.as_ref())?;
        if let (Some(volume), Some(sample)) = (self.volume.as_mut(), volume_sample) {
            volume.files.push(sample);
        }
        self.frames = frames;
        Ok(())
    }

    /// Number of frames whose clip layers have landed and that the top-level stage lists.
    pub fn frames_written(&self) -> usize {
        self.frames.len()
    }

    /// The top-level stage's path, as given to [`UsdCacheWriter::create`].
    pub fn path(&self) -> &Path {
        &self.layout.stage
    }

    /// The prim names under `/World`, in `object_names` order (sanitised and made unique), so a caller
    /// can say where each object's points are.
    pub fn prim_names(&self) -> &[String] {
        &self.prim_names
    }

    /// Validates one object's frame data; returns its extent (min, max).
    fn check_object(&self, clip_path: &Path, name: &str, object: &PointsFrame<'_>) -> Result<(Vec3, Vec3), UsdError> {
        let attrs = self.settings.attributes;
        let n = object.positions.len();
        let length = |attribute: &'static str, found: usize| {
            if found == n { Ok(()) } else { Err(UsdError::LengthMismatch { path: clip_path.to_path_buf(), object: name.to_owned(), attribute, expected: n, found }) }
        };
        let missing = |attribute: &'static str| UsdError::MissingAttribute { path: clip_path.to_path_buf(), object: name.to_owned(), attribute };
        let non_finite = |attribute: &'static str, index: usize, value: f32| UsdError::NonFinite { path: clip_path.to_path_buf(), object: name.to_owned(), attribute, index, value };
        let out_of_range = |attribute: &'static str, index: usize, value: f32, range: &'static str| UsdError::OutOfRange {
            path: clip_path.to_path_buf(),
            object: name.to_owned(),
            attribute,
            index,
            value,
            range,
        };

        length("ids", object.ids.len())?;
        if !object.width.is_finite() {
            return Err(non_finite("widths", 0, object.width));
        }
        if object.width <= 0.0 {
            return Err(out_of_range("widths", 0, object.width, "(0, inf)"));
        }
        check_vec3s("points", object.positions, &non_finite)?;
        if attrs.velocity {
            let v = object.velocities.ok_or_else(|| missing("velocities"))?;
            length("velocities", v.len())?;
            check_vec3s("velocities", v, &non_finite)?;
        }
        if attrs.temperature {
            let t = object.temperature.ok_or_else(|| missing("primvars:temperature"))?;
            length("primvars:temperature", t.len())?;
            if let Some(i) = t.iter().position(|x| !x.is_finite()) {
                return Err(non_finite("primvars:temperature", i, t[i]));
            }
        }
        if attrs.phase {
            let p = object.phase.ok_or_else(|| missing("primvars:phase"))?;
            length("primvars:phase", p.len())?;
            if let Some(i) = p.iter().position(|x| !x.is_finite()) {
                return Err(non_finite("primvars:phase", i, p[i]));
            }
            if let Some(i) = p.iter().position(|x| !(0.0..=1.0).contains(x)) {
                return Err(out_of_range("primvars:phase", i, p[i], "[0, 1]"));
            }
        }

        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for &p in object.positions {
            lo = lo.min(p);
            hi = hi.max(p);
        }
        let half = Vec3::splat(0.5 * object.width);
        let (lo, hi) = (lo - half, hi + half);
        if n > 0 && !(lo.is_finite() && hi.is_finite()) {
            let value = if lo.is_finite() { hi.max_element() } else { lo.min_element() };
            return Err(non_finite("extent", 0, value));
        }
        Ok((lo, hi))
    }

    /// Atomically rewrites the top-level stage covering `frames` (which may be empty: no clips, no time
    /// range, the stage still opens), with `volume_sample` added to the volume's samples.
    fn write_stage(&self, frames: &[i64], volume_sample: Option<&(i64, String, [Vec3; 2])>) -> Result<(), UsdError> {
        self.layout.write(&self.layout.stage, &self.stage(frames, volume_sample))
    }

    /// The top-level stage. `startTimeCode`/`endTimeCode` and the clip set appear with the first
    /// finished frame; `endTimeCode` is the last finished frame.
    fn stage(&self, frames: &[i64], volume_sample: Option<&(i64, String, [Vec3; 2])>) -> Layer<'_> {
        let fps = self.settings.fps;
        let doc = format!("viscomelt point cache: {} finished frame(s), one value clip per frame in {}/", frames.len(), self.layout.frames_dir_name());
        let mut metadata = vec![("defaultPrim", Value::Token("World".into())), ("documentation", Value::String(doc.into()))];
        if let Some(&last) = frames.last() {
            metadata.push(("endTimeCode", Value::Double(last as f64)));
        }
        metadata.push(("framesPerSecond", Value::Double(fps)));
        metadata.push(("metersPerUnit", Value::Double(1.0)));
        if !frames.is_empty() {
            metadata.push(("startTimeCode", Value::Double(self.settings.start_frame as f64)));
        }
        metadata.push(("timeCodesPerSecond", Value::Double(fps)));
        metadata.push(("upAxis", Value::Token("Z".into())));

        let mut world = Prim::def("Xform", "World");
        if !frames.is_empty() {
            world.metadata.push(("clips", self.layout.clip_set(frames)));
        }
        for (name, source_name) in self.prim_names.iter().zip(&self.settings.object_names) {
            let mut points = Prim::def("Points", name.as_str());
            if name != source_name {
                points.metadata.push(("customData", Value::Dictionary(vec![("sourceName".into(), Value::String(source_name.as_str().into()))])));
            }
            points.properties = self.point_attributes().into_iter().map(|(type_name, attr, vertex)| {
                let a = Attribute::declare(attr, type_name);
                Property::Attribute(if vertex { a.with_metadata("interpolation", Value::Token("vertex".into())) } else { a })
            }).collect();
            world.children.push(points);
        }
        if let Some(volume) = &self.volume {
            world.children.push(volume_prim(volume, volume_sample));
        }
        Layer { metadata, prims: vec![world] }
    }

    /// `(type, name, per-vertex interpolation)` of every attribute the clips author, in the order they are
    /// declared and written.
    fn point_attributes(&self) -> Vec<(&'static str, &'static str, bool)> {
        let a = self.settings.attributes;
        let mut list = vec![("float3[]", "extent", false), ("int64[]", "ids", false), ("point3f[]", "points", false)];
        if a.velocity {
            list.push(("vector3f[]", "velocities", false));
        }
        list.push(("float[]", "widths", true));
        if a.temperature {
            list.push(("float[]", "primvars:temperature", true));
        }
        if a.phase {
            list.push(("float[]", "primvars:phase", true));
        }
        list
    }

    /// The manifest: `over`s of `/World/<prim>` declaring every attribute the clips hold (what
    /// `UsdClipsAPI::GenerateClipManifest` produces for these clips).
    fn manifest(&self) -> Layer<'_> {
        let mut world = Prim::over("World");
        for name in &self.prim_names {
            let mut over = Prim::over(name.as_str());
            over.properties = self.point_attributes().into_iter().map(|(type_name, attr, _)| Property::Attribute(Attribute::declare(attr, type_name))).collect();
            world.children.push(over);
        }
        Layer { metadata: vec![("documentation", Value::String("viscomelt clip manifest: the attributes the value clips hold".into()))], prims: vec![world] }
    }

    /// One frame's clip layer: `def`s of `/World/<prim>` with one time sample per attribute, so the clip
    /// also opens on its own as a one-frame stage.
    fn clip<'a>(&'a self, frame: i64, objects: &[PointsFrame<'a>], extents: &[(Vec3, Vec3)]) -> Layer<'a> {
        let a = self.settings.attributes;
        let t = frame as f64;
        let stage_name = self.layout.stage.file_name().unwrap_or_default().to_string_lossy();
        let doc = format!("viscomelt value clip: frame {frame} of the point cache {stage_name}");
        // Clips ignore layer metadata; the stage's own lets a clip open as a valid one-frame stage.
        let metadata = vec![
            ("defaultPrim", Value::Token("World".into())),
            ("documentation", Value::String(doc.into())),
            ("endTimeCode", Value::Double(t)),
            ("metersPerUnit", Value::Double(1.0)),
            ("startTimeCode", Value::Double(t)),
            ("upAxis", Value::Token("Z".into())),
        ];
        let mut world = Prim::def("Xform", "World");
        for ((name, object), &(lo, hi)) in self.prim_names.iter().zip(objects).zip(extents) {
            let mut points = Prim::def("Points", name.as_str());
            // No points, no bounds: an empty extent rather than a made-up box.
            let extent: Cow<'_, [Vec3]> = if object.positions.is_empty() { Cow::Borrowed(&[]) } else { Cow::Owned(vec![lo, hi]) };
            let mut attrs = vec![
                Attribute::declare("extent", "float3[]").with_sample(t, Value::Vec3fs(extent)),
                Attribute::declare("ids", "int64[]").with_sample(t, Value::Int64s(object.ids.into())),
                Attribute::declare("points", "point3f[]").with_sample(t, Value::Vec3fs(object.positions.into())),
            ];
            if a.velocity
                && let Some(v) = object.velocities
            {
                attrs.push(Attribute::declare("velocities", "vector3f[]").with_sample(t, Value::Vec3fs(v.into())));
            }
            attrs.push(Attribute::declare("widths", "float[]").with_sample(t, Value::Floats(vec![object.width; object.positions.len()].into())));
            if a.temperature
                && let Some(v) = object.temperature
            {
                attrs.push(Attribute::declare("primvars:temperature", "float[]").with_sample(t, Value::Floats(v.into())));
            }
            if a.phase
                && let Some(v) = object.phase
            {
                attrs.push(Attribute::declare("primvars:phase", "float[]").with_sample(t, Value::Floats(v.into())));
            }
            points.properties = attrs.into_iter().map(Property::Attribute).collect();
            world.children.push(points);
        }
        Layer { metadata, prims: vec![world] }
    }
}

/// The volume's extent at a frame: the bounds of every object's `positions` expanded by the padding.
fn volume_extent<'a>(volume: &VolumeSequence, stage: &Path, positions: impl Iterator<Item = &'a Vec3>) -> Result<[Vec3; 2], UsdError> {
    let pad = Vec3::splat(volume.padding);
    let (lo, hi) = positions.fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &p| (lo.min(p), hi.max(p)));
    let bounds = if lo.cmple(hi).all() { [lo - pad, hi + pad] } else { [Vec3::ZERO; 2] };
    if !(bounds[0].is_finite() && bounds[1].is_finite()) {
        return Err(UsdError::NonFinite { path: stage.to_path_buf(), object: volume.prim_name.clone(), attribute: "extent", index: 0, value: f32::INFINITY });
    }
    Ok(bounds)
}

/// The fields and the `(frame, .vdb file, extent)` samples of the volume `/World/<prim_name>` in the
/// stage at `path` as [`volume_prim`] wrote them (file paths without the `./` it adds); none when
/// there is no stage or no volume yet.
fn volume_samples_on_disk(path: &Path, prim_name: &str) -> Result<(Vec<VolumeField>, Vec<VolumeSample>), UsdError> {
    use crate::usd::FieldValue;
    if !path.exists() {
        return Ok((Vec::new(), Vec::new()));
    }
    let stage = crate::usd::read_layer(path).map_err(|e| UsdError::InvalidSettings { path: path.to_path_buf(), reason: format!("cannot read the stage back: {e}") })?;
    let samples = |property: &str| match stage.field(property, "timeSamples") {
        Some(FieldValue::TimeSamples(samples)) => samples.clone(),
        _ => Vec::new(),
    };
    let extents = samples(&format!("/World/{prim_name}.extent"));
    let mut out = Vec::new();
    for (time, value) in samples(&format!("/World/{prim_name}/surface.filePath")) {
        let Some(file) = value.as_str() else { continue };
        let extent = extents.iter().find(|(t, _)| *t == time).and_then(|(_, e)| match e {
            FieldValue::Vec3fs(v) if v.len() == 2 => Some([Vec3::from_array(v[0]), Vec3::from_array(v[1])]),
            _ => None,
        });
        if let Some(extent) = extent {
            out.push((time as i64, file.strip_prefix("./").unwrap_or(file).to_owned(), extent));
        }
    }
    let volume = format!("/World/{prim_name}");
    let is_volume = stage.field(&volume, "typeName").and_then(FieldValue::as_str) == Some("Volume");
    let children = if is_volume { stage.prim_children(&volume) } else { Vec::new() };
    let fields = [VolumeField::Surface, VolumeField::Temperature].into_iter().filter(|f| children.iter().any(|c| c == f.grid_name())).collect();
    Ok((fields, out))
}

/// A `UsdVol.Volume` with a time-sampled `extent` and a `field:<grid>` relationship to one
/// `OpenVDBAsset` child per grid; each child's `filePath` is sampled at every frame that has a file,
/// and `fieldName` picks the grid.
fn volume_prim<'a>(volume: &'a VolumeSequence, pending: Option<&(i64, String, [Vec3; 2])>) -> Prim<'a> {
    let name = &volume.prim_name;
    let files: Vec<(i64, &str, [Vec3; 2])> = volume.files.iter().map(|(f, p, e)| (*f, p.as_str(), *e)).chain(pending.map(|(f, p, e)| (*f, p.as_str(), *e))).collect();
    let mut prim = Prim::def("Volume", name.as_str());
    let mut extent = Attribute::declare("extent", "float3[]");
    extent.samples = files.iter().map(|(f, _, e)| (*f as f64, Value::Vec3fs(e.to_vec().into()))).collect();
    prim.properties.push(Property::Attribute(extent));
    for field in &volume.fields {
        let grid = field.grid_name();
        prim.properties.push(Property::Relationship { name: format!("field:{grid}").into(), targets: vec![format!("/World/{name}/{grid}")] });
    }
    for field in &volume.fields {
        let grid = field.grid_name();
        let mut asset = Prim::def("OpenVDBAsset", grid);
        let mut file_path = Attribute::declare("filePath", "asset");
        file_path.samples = files.iter().map(|(f, p, _)| (*f as f64, Value::Asset(Cow::Owned(if p.starts_with('/') { (*p).to_owned() } else { format!("./{p}") })))).collect();
        asset.properties = vec![
            Property::Attribute(file_path),
            Property::Attribute(Attribute::declare("fieldClass", "token").with_default(Value::Token(field.field_class().into()))),
            Property::Attribute(Attribute::declare("fieldDataType", "token").with_default(Value::Token("float".into()))),
            Property::Attribute(Attribute::declare("fieldName", "token").with_default(Value::Token(grid.into()))),
        ];
        prim.children.push(asset);
    }
    prim
}

/// Turns any name into a valid USD prim identifier (`[A-Za-z_][A-Za-z0-9_]*`): every other character
/// becomes `_`, a leading digit gets a `_` prefix, an empty name becomes `_`. ASCII only, so older USD
/// versions and every DCC read it.
pub fn sanitize_identifier(name: &str) -> String {
    let mut out: String = name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' { c } else { '_' }).collect();
    if out.is_empty() || out.starts_with(|c: char| c.is_ascii_digit()) {
        out.insert(0, '_');
    }
    out
}

/// Sanitises every name and makes them unique by appending `_2`, `_3`, ... to later duplicates.
pub(crate) fn unique_identifiers(names: &[String]) -> Vec<String> {
    let mut taken = HashSet::new();
    let mut out = Vec::with_capacity(names.len());
    for name in names {
        let base = sanitize_identifier(name);
        let mut candidate = base.clone();
        let mut k = 2;
        while !taken.insert(candidate.clone()) {
            candidate = format!("{base}_{k}");
            k += 1;
        }
        out.push(candidate);
    }
    out
}

/// Checks a Vec3 slice for non-finite components; reports the first offending point.
fn check_vec3s(attribute: &'static str, v: &[Vec3], non_finite: &impl Fn(&'static str, usize, f32) -> UsdError) -> Result<(), UsdError> {
    match v.iter().position(|p| !p.is_finite()) {
        None => Ok(()),
        Some(i) => {
            let p = v[i];
            let bad = [p.x, p.y, p.z].into_iter().find(|c| !c.is_finite()).unwrap_or(p.x);
            Err(non_finite(attribute, i, bad))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A fresh directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            static COUNTER: AtomicUsize = AtomicUsize::new(0);
            let n = COUNTER.fetch_add(1, Ordering::Relaxed);
            let dir = std::env::temp_dir().join(format!(
                "viscomelt-usd-test-{}-{tag}-{n}",
                std::process::id()
            ));
            let _ = fs::remove_dir_all(&dir);
            fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    fn settings(names: &[&str], attributes: PointAttributes) -> StageSettings {
        StageSettings {
            fps: 24.0,
            start_frame: 1,
            object_names: names.iter().map(|s| s.to_string()).collect(),
            attributes,
        }
    }

    const ALL: PointAttributes = PointAttributes {
        velocity: true,
        temperature: true,
        phase: true,
    };

    struct Data {
        pos: Vec<Vec3>,
        vel: Vec<Vec3>,
        ids: Vec<i64>,
        temp: Vec<f32>,
        phase: Vec<f32>,
    }

    fn data(n: usize, frame: i64) -> Data {
        let t = frame as f32;
        Data {
            pos: (0..n)
                .map(|i| Vec3::new(i as f32 * 0.01, 0.1, 0.005 + 0.001 * t))
                .collect(),
            vel: (0..n).map(|_| Vec3::new(0.0, 0.0, -0.1 * t)).collect(),
            ids: (0..n as i64).map(|i| 1000 + i).collect(),
            temp: (0..n).map(|i| 20.0 + i as f32).collect(),
            phase: (0..n).map(|i| (i as f32 / n as f32).min(1.0)).collect(),
        }
    }

    fn frame_of(d: &Data) -> PointsFrame<'_> {
        PointsFrame {
            positions: &d.pos,
            velocities: Some(&d.vel),
            ids: &d.ids,
            width: 0.01,
            temperature: Some(&d.temp),
            phase: Some(&d.phase),
        }
    }

    fn file_names(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn empty_stage_has_metadata_and_no_clips() {
        let tmp = TempDir::new("empty");
        let path = tmp.0.join("out/melt.usda");
        let w = UsdCacheWriter::create(&path, settings(&["wax block"], ALL)).unwrap();
        assert_eq!(w.frames_written(), 0);
        assert_eq!(w.path(), path);
        assert_eq!(w.prim_names(), ["wax_block"]);
        let text = fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("#usda 1.0\n"));
        for line in [
            "    defaultPrim = \"World\"\n",
            "    upAxis = \"Z\"\n",
            "    metersPerUnit = 1\n",
            "    timeCodesPerSecond = 24\n",
            "    framesPerSecond = 24\n",
            "def Xform \"World\"\n{\n",
            "    def Points \"wax_block\" (\n",
            "            string sourceName = \"wax block\"\n",
            "        point3f[] points\n",
            "        vector3f[] velocities\n",
            "        int64[] ids\n",
            "        float3[] extent\n",
            "        float[] widths (\n            interpolation = \"vertex\"\n        )\n",
            "        float[] primvars:temperature (\n            interpolation = \"vertex\"\n        )\n",
            "        float[] primvars:phase (\n            interpolation = \"vertex\"\n        )\n",
        ] {
            assert!(text.contains(line), "missing {line:?} in\n{text}");
        }
        assert!(!text.contains("clips"));
        assert!(!text.contains("TimeCode"));
        assert_eq!(
            file_names(&tmp.0.join("out/melt.frames")),
            ["melt.manifest.usda"]
        );
        let manifest =
            fs::read_to_string(tmp.0.join("out/melt.frames/melt.manifest.usda")).unwrap();
        assert!(manifest.contains("over \"World\"\n{\n    over \"wax_block\"\n    {\n"));
        assert_eq!(manifest.matches("\n        ").count(), 7);
    }

    #[test]
    fn frames_produce_clips_and_stage_metadata() {
        let tmp = TempDir::new("frames");
        let path = tmp.0.join("melt.usda");
        let mut w = UsdCacheWriter::create(&path, settings(&["a", "b"], ALL)).unwrap();
        for frame in 1..=3 {
            let (da, db) = (data(5, frame), data(3, frame));
            w.write_frame(frame, &[frame_of(&da), frame_of(&db)])
                .unwrap();
            assert_eq!(w.frames_written(), frame as usize);
            let text = fs::read_to_string(&path).unwrap();
            assert!(text.contains(&format!("    endTimeCode = {frame}\n")));
            assert!(text.contains("    startTimeCode = 1\n"));
        }
        // The atomic file set: manifest + one clip per frame, no temp files anywhere.
        assert_eq!(
            file_names(&tmp.0.join("melt.frames")),
            [
                "melt.0001.usda",
                "melt.0002.usda",
                "melt.0003.usda",
                "melt.manifest.usda"
            ]
        );
        assert_eq!(file_names(&tmp.0), ["melt.frames", "melt.usda"]);

        let text = fs::read_to_string(&path).unwrap();
        assert!(text.contains("        dictionary default = {\n"));
        assert!(text.contains("            double2[] active = [(1, 0), (2, 1), (3, 2)]\n"));
        assert!(text.contains("            double2[] times = [(1, 1), (2, 2), (3, 3)]\n"));
        assert!(text.contains(
            "            asset[] assetPaths = [@./melt.frames/melt.0001.usda@, \
             @./melt.frames/melt.0002.usda@, @./melt.frames/melt.0003.usda@]\n"
        ));
        assert!(text.contains(
            "            asset manifestAssetPath = @./melt.frames/melt.manifest.usda@\n"
        ));
        assert!(text.contains("            string primPath = \"/World\"\n"));

        let clip = fs::read_to_string(tmp.0.join("melt.frames/melt.0002.usda")).unwrap();
        // Two prims, seven attributes each, one sample per attribute, at frame 2 only.
        assert_eq!(clip.matches(".timeSamples = {").count(), 14);
        assert_eq!(clip.matches("\n            2: [").count(), 14);
        assert!(!clip.contains("\n            1: "));
        assert!(
            clip.contains("def Points \"a\"\n    {\n        float3[] extent.timeSamples = {\n")
        );
        assert!(clip.contains("int64[] ids.timeSamples = {\n            2: [1000, 1001, 1002],\n"));
        assert!(clip.contains(
            "float[] widths.timeSamples = {\n            2: [0.01, 0.01, 0.01, 0.01, 0.01],\n"
        ));
        // Extent of `a` at frame 2: x in [0, 0.04], y = 0.1, z = 0.007, expanded by 0.005.
        let d = data(5, 2);
        let lo = Vec3::new(0.0, 0.1, d.pos[0].z) - 0.005;
        let hi = Vec3::new(0.04, 0.1, d.pos[0].z) + 0.005;
        assert!(clip.contains(&format!(
            "            2: [({}, {}, {}), ({}, {}, {})],\n",
            lo.x, lo.y, lo.z, hi.x, hi.y, hi.z
        )));
        let points_line = clip
            .lines()
            .skip_while(|l| !l.contains("point3f[] points"))
            .nth(1)
            .unwrap();
        assert_eq!(points_line.matches('(').count(), 5);
    }

    #[test]
    fn unrequested_attributes_are_not_declared_or_written() {
        let tmp = TempDir::new("minimal");
        let path = tmp.0.join("melt.usda");
        let mut w =
            UsdCacheWriter::create(&path, settings(&["a"], PointAttributes::default())).unwrap();
        let d = data(4, 1);
        w.write_frame(1, &[frame_of(&d)]).unwrap(); // extras supplied but ignored
        let stage = fs::read_to_string(&path).unwrap();
        let clip = fs::read_to_string(tmp.0.join("melt.frames/melt.0001.usda")).unwrap();
        for text in [&stage, &clip] {
            assert!(!text.contains("velocities"));
            assert!(!text.contains("primvars"));
        }
        assert_eq!(clip.matches(".timeSamples").count(), 4);
    }

    #[test]
    fn nan_is_an_error_and_writes_nothing() {
        let tmp = TempDir::new("nan");
        let path = tmp.0.join("melt.usda");
        let mut w = UsdCacheWriter::create(&path, settings(&["a"], ALL)).unwrap();
        let d = data(4, 1);
        w.write_frame(1, &[frame_of(&d)]).unwrap();
        let before = fs::read_to_string(&path).unwrap();

        let mut bad = data(4, 2);
        bad.pos[2].y = f32::NAN;
        let err = w.write_frame(2, &[frame_of(&bad)]).unwrap_err();
        match &err {
            UsdError::NonFinite {
                attribute,
                index,
                path,
                object,
                ..
            } => {
                assert_eq!(*attribute, "points");
                assert_eq!(*index, 2);
                assert_eq!(object, "a");
                assert!(path.ends_with("melt.frames/melt.0002.usda"));
            }
            other => panic!("unexpected {other:?}"),
        }
        assert!(err.to_string().contains("melt.0002.usda"), "{err}");
        let mut bad = data(4, 2);
        bad.temp[3] = f32::INFINITY;
        assert!(matches!(
            w.write_frame(2, &[frame_of(&bad)]),
            Err(UsdError::NonFinite {
                attribute: "primvars:temperature",
                index: 3,
                ..
            })
        ));
        let mut bad = data(4, 2);
        bad.vel[0].x = f32::NEG_INFINITY;
        assert!(matches!(
            w.write_frame(2, &[frame_of(&bad)]),
            Err(UsdError::NonFinite {
                attribute: "velocities",
                index: 0,
                ..
            })
        ));
        let mut bad = data(4, 2);
        bad.pos[1].x = f32::MAX; // finite point and width, but the extent overflows
        assert!(matches!(
            w.write_frame(
                2,
                &[PointsFrame {
                    width: f32::MAX,
                    ..frame_of(&bad)
                }]
            ),
            Err(UsdError::NonFinite {
                attribute: "extent",
                ..
            })
        ));

        assert_eq!(w.frames_written(), 1);
        assert_eq!(fs::read_to_string(&path).unwrap(), before);
        assert_eq!(
            file_names(&tmp.0.join("melt.frames")),
            ["melt.0001.usda", "melt.manifest.usda"]
        );
        // The same frame still goes through once the data is good.
        let good = data(4, 2);
        w.write_frame(2, &[frame_of(&good)]).unwrap();
        assert_eq!(w.frames_written(), 2);
    }

    #[test]
    fn mismatched_and_missing_arrays_are_errors() {
        let tmp = TempDir::new("mismatch");
        let path = tmp.0.join("melt.usda");
        let mut w = UsdCacheWriter::create(&path, settings(&["a"], ALL)).unwrap();
        let d = data(4, 1);
        let short_ids = &d.ids[..3];
        let err = w
            .write_frame(
                1,
                &[PointsFrame {
                    ids: short_ids,
                    ..frame_of(&d)
                }],
            )
            .unwrap_err();
        assert!(matches!(
            err,
            UsdError::LengthMismatch {
                attribute: "ids",
                expected: 4,
                found: 3,
                ..
            }
        ));
        assert!(err.to_string().contains("melt.0001.usda"));
        let err = w
            .write_frame(
                1,
                &[PointsFrame {
                    temperature: Some(&d.temp[..1]),
                    ..frame_of(&d)
                }],
            )
            .unwrap_err();
        assert!(matches!(
            err,
            UsdError::LengthMismatch {
                attribute: "primvars:temperature",
                found: 1,
                ..
            }
        ));
        let err = w
            .write_frame(
                1,
                &[PointsFrame {
                    velocities: None,
                    ..frame_of(&d)
                }],
            )
            .unwrap_err();
        assert!(matches!(
            err,
            UsdError::MissingAttribute {
                attribute: "velocities",
                ..
            }
        ));
        let err = w.write_frame(1, &[]).unwrap_err();
        assert!(matches!(
            err,
            UsdError::ObjectCount {
                expected: 1,
                found: 0,
                ..
            }
        ));
        let mut p = d.phase.clone();
        p[1] = 1.5;
        let err = w
            .write_frame(
                1,
                &[PointsFrame {
                    phase: Some(&p),
                    ..frame_of(&d)
                }],
            )
            .unwrap_err();
        assert!(matches!(
            err,
            UsdError::OutOfRange {
                attribute: "primvars:phase",
                index: 1,
                ..
            }
        ));
        let err = w
            .write_frame(
                1,
                &[PointsFrame {
                    width: 0.0,
                    ..frame_of(&d)
                }],
            )
            .unwrap_err();
        assert!(matches!(
            err,
            UsdError::OutOfRange {
                attribute: "widths",
                ..
            }
        ));
        assert_eq!(w.frames_written(), 0);
        assert_eq!(
            file_names(&tmp.0.join("melt.frames")),
            ["melt.manifest.usda"]
        );
    }

    #[test]
    fn frames_must_increase_from_start() {
        let tmp = TempDir::new("order");
        let mut w =
            UsdCacheWriter::create(&tmp.0.join("melt.usda"), settings(&["a"], ALL)).unwrap();
        let d = data(2, 1);
        assert!(matches!(
            w.write_frame(0, &[frame_of(&d)]),
            Err(UsdError::FrameOrder { frame: 0, .. })
        ));
        w.write_frame(1, &[frame_of(&d)]).unwrap();
        assert!(matches!(
            w.write_frame(1, &[frame_of(&d)]),
            Err(UsdError::FrameOrder { frame: 1, .. })
        ));
        // Gaps are allowed; the clip set lists what exists.
        w.write_frame(3, &[frame_of(&d)]).unwrap();
        let text = fs::read_to_string(w.path()).unwrap();
        assert!(text.contains("double2[] active = [(1, 0), (3, 1)]"));
        assert!(text.contains("endTimeCode = 3\n"));
    }

    #[test]
    fn create_removes_stale_clips_of_the_same_name_only() {
        let tmp = TempDir::new("stale");
        let path = tmp.0.join("melt.usda");
        let mut w = UsdCacheWriter::create(&path, settings(&["a"], ALL)).unwrap();
        let d = data(2, 1);
        for f in 1..=3 {
            w.write_frame(f, &[frame_of(&d)]).unwrap();
        }
        let frames = tmp.0.join("melt.frames");
        fs::write(frames.join(".melt.0004.usda.tmp"), "half a frame").unwrap();
        fs::write(tmp.0.join(".melt.usda.tmp"), "half a stage").unwrap();
        fs::write(frames.join("notes.txt"), "keep me").unwrap();
        fs::write(frames.join("melt.final.usda"), "keep me").unwrap();
        let w = UsdCacheWriter::create(&path, settings(&["a"], ALL)).unwrap();
        assert_eq!(w.frames_written(), 0);
        assert_eq!(
            file_names(&frames),
            ["melt.final.usda", "melt.manifest.usda", "notes.txt"]
        );
        assert_eq!(file_names(&tmp.0), ["melt.frames", "melt.usda"]);
        assert!(!fs::read_to_string(&path).unwrap().contains("clips"));
    }

    #[test]
    fn unwritable_directory_is_named() {
        let tmp = TempDir::new("unwritable");
        let blocker = tmp.0.join("not_a_dir");
        fs::write(&blocker, "a file").unwrap();
        let err =
            UsdCacheWriter::create(&blocker.join("melt.usda"), settings(&["a"], ALL)).unwrap_err();
        assert!(
            matches!(&err, UsdError::CreateDir { path, .. } if *path == blocker),
            "{err:?}"
        );
        assert!(err.to_string().contains("not_a_dir"), "{err}");
        // The frames directory name taken by a file.
        fs::write(tmp.0.join("melt.frames"), "a file").unwrap();
        let err =
            UsdCacheWriter::create(&tmp.0.join("melt.usda"), settings(&["a"], ALL)).unwrap_err();
        assert!(err.to_string().contains("melt.frames"), "{err}");
    }

    #[test]
    fn bad_settings_are_rejected() {
        let tmp = TempDir::new("settings");
        let mut s = settings(&["a"], ALL);
        s.fps = 0.0;
        assert!(matches!(
            UsdCacheWriter::create(&tmp.0.join("melt.usda"), s),
            Err(UsdError::InvalidSettings { .. })
        ));
        for name in ["melt.txt", "melt", ".usda", "me@lt.usda"] {
            assert!(
                matches!(
                    UsdCacheWriter::create(&tmp.0.join(name), settings(&["a"], ALL)),
                    Err(UsdError::InvalidSettings { .. })
                ),
                "{name}"
            );
        }
        assert!(matches!(
            UsdCacheWriter::create(&tmp.0.join("melt.usda"), settings(&[""], ALL)),
            Err(UsdError::InvalidSettings { .. })
        ));
    }

    #[test]
    fn identifiers_are_sanitised_and_unique() {
        assert_eq!(sanitize_identifier("wax block"), "wax_block");
        assert_eq!(sanitize_identifier("3d-bunny.v2"), "_3d_bunny_v2");
        assert_eq!(sanitize_identifier("héllo"), "h_llo");
        assert_eq!(sanitize_identifier(""), "_");
        let names: Vec<String> = ["a b", "a_b", "a-b", "x"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(unique_identifiers(&names), ["a_b", "a_b_2", "a_b_3", "x"]);
    }

    #[test]
    fn crate_cache_reads_back_value_for_value() {
        reads_back_value_for_value("melt.usd", Encoding::Crate, "usdc");
    }

    #[test]
    fn text_cache_reads_back_value_for_value() {
        reads_back_value_for_value("melt.usda", Encoding::Text, "usda");
    }

    /// Writes three frames (with a volume) and reads them back through [`crate::cache`].
    fn reads_back_value_for_value(stage: &str, encoding: Encoding, clip_extension: &str) {
        let tmp = TempDir::new("read-back");
        let path = tmp.0.join(stage);
        let mut w = UsdCacheWriter::create(&path, settings(&["wax block", "b"], ALL)).unwrap();
        assert_eq!(w.encoding(), encoding);
        w.declare_volume(&[VolumeField::Surface], 0.02).unwrap();
        let mut written = Vec::new();
        for frame in 1..=3 {
            let (da, db) = (data(40, frame), data(3, frame));
            w.write_frame_with_volume(frame, &[frame_of(&da), frame_of(&db)], Some(&format!("surface.{frame:04}.vdb"))).unwrap();
            written.push((da, db));
        }
        let e = clip_extension;
        assert_eq!(file_names(&tmp.0.join("melt.frames")), [format!("melt.0001.{e}"), format!("melt.0002.{e}"), format!("melt.0003.{e}"), format!("melt.manifest.{e}")]);
        let cache = crate::cache::PointCache::open(&path).unwrap();
        assert_eq!(cache.frames(), [1, 2, 3]);
        assert_eq!((cache.fps(), cache.start_frame(), cache.end_frame()), (24.0, 1, Some(3)));
        assert_eq!(cache.objects(), ["wax_block", "b"]);
        assert_eq!(cache.volume_file(2), Some(tmp.0.join("./surface.0002.vdb").as_path()));
        for (frame, (da, db)) in (1..=3).zip(&written) {
            let read = cache.read_frame(frame).unwrap();
            for (object, d) in read.objects.iter().zip([da, db]) {
                assert_eq!(object.positions, d.pos);
                assert_eq!(object.velocities.as_deref(), Some(&d.vel[..]));
                assert_eq!(object.ids, d.ids);
                assert_eq!(object.temperature.as_deref(), Some(&d.temp[..]));
                assert_eq!(object.phase.as_deref(), Some(&d.phase[..]));
                assert_eq!(object.width, 0.01);
            }
            assert_eq!(read.particle_spacing(), Some(0.01));
        }
        let stage = crate::usd::read_layer(&path).unwrap();
        let Some(crate::usd::FieldValue::TimeSamples(extent)) = stage.field("/World/surface.extent", "timeSamples") else { panic!("no volume extent") };
        let lo = written[1].0.pos.iter().fold(Vec3::INFINITY, |a, &p| a.min(p)) - 0.02;
        assert_eq!(extent[1], (2.0, crate::usd::FieldValue::Vec3fs(vec![lo.to_array(), (written[1].0.pos.iter().fold(Vec3::NEG_INFINITY, |a, &p| a.max(p)) + 0.02).to_array()])));
    }
}
