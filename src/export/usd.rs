//! USD point cache: one `UsdGeom.Points` prim per object, written as text (`.usda`) value clips so that a
//! run killed at any moment leaves a cache that opens and holds every finished frame (DESIGN §5).
//!
//! # Layout on disk
//!
//! For a stage path `out/melt.usda`:
//!
//! ```text
//! out/melt.usda                         top-level stage: metadata, /World, one Points prim per object,
//!                                       attribute declarations and the clip metadata (rewritten per frame)
//! out/melt.frames/melt.manifest.usda    clip manifest: which attributes the clips hold (written once)
//! out/melt.frames/melt.0001.usda        one value clip per finished frame: that frame's time samples
//! out/melt.frames/melt.0002.usda        of every object's prim (frame number zero-padded to 4 digits)
//! ...
//! ```
//!
//! # Why value clips, and why it survives SIGKILL
//!
//! A single `.usda` holding all time samples would have to be rewritten (or appended to and left without its
//! closing braces) on every frame; a kill mid-write would leave a file that does not parse. Instead every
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
//! `attr.GetTimeSamples()` opens and parses every clip (USD has to ask each one), about 1.2 s for ten
//! 100k-point frames in usd-core 26.11 on this machine.
//!
//! # Values
//!
//! Floats are written with Rust's shortest round-trip formatting (`{}`, or `{:e}` for magnitudes below
//! 1e-5 or from 1e15 up, which keeps strings short and keeps the usda parser from reading a huge integer
//! literal). usd-core parses a number to `double` (correctly rounded) and then casts it to `float`; that
//! double rounding gives back the wrong neighbour for exactly one f32 magnitude's shortest text
//! (±7.038531e-26), which `write_f32` detects and writes with more digits. The unit test
//! `f32_text_round_trips_through_f64` checks the round trip on sampled values; the `#[ignore]`d test next
//! to it sweeps all 2³² patterns (about 9 minutes on 2 cores in release).
//! Non-finite values are never written: [`UsdCacheWriter::write_frame`] returns [`UsdError::NonFinite`]
//! and writes nothing for that frame.
//!
//! This file is self-contained (std, glam, thiserror) so that it can be built and tested on its own.

use std::collections::HashSet;
use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use glam::Vec3;

/// The one clip set this writer authors on `/World`. `default` is the set `UsdClipsAPI` reads and writes
/// when no set name is given.
const CLIP_SET: &str = "default";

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

/// Writes a crash-safe USD point cache: a small top-level `.usda` plus one value-clip layer per frame
/// (see the module docs for the layout and the write order).
#[derive(Debug)]
pub struct UsdCacheWriter {
    /// The top-level stage, as given to `create`.
    path: PathBuf,
    /// `<dir>/<stem>.frames`.
    frames_dir: PathBuf,
    /// The stage's file name without extension (`melt`); clips are `<stem>.<####>.usda`.
    stem: String,
    settings: StageSettings,
    /// Sanitised, unique prim names, in `object_names` order.
    prim_names: Vec<String>,
    /// Finished frames, strictly increasing; each has a complete clip layer on disk.
    frames: Vec<i64>,
    /// The `UsdVol.Volume` of the level-set sequence, when one is declared.
    volume: Option<VolumeSequence>,
}

/// The level-set sequence referenced from the stage: a `UsdVol.Volume` at `/World/<prim_name>`
/// with one `OpenVDBAsset` child per grid, whose `filePath` has one time sample per finished frame.
#[derive(Debug, Clone)]
struct VolumeSequence {
    prim_name: String,
    /// Grid names in the files (`surface`, optionally `temperature`), each with its field class.
    fields: Vec<VolumeField>,
    /// `(frame, path relative to the stage)` of every finished frame that has a file.
    files: Vec<(i64, String)>,
}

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

/// A prim the top-level stage declares under `/World`. The stage is rendered from a list of these, so a
/// later exporter adds a variant here and an arm in `render_world_child` without touching the clip logic.
///
/// The `Volume`'s `filePath` samples live directly in the top-level stage (rewritten every frame
/// anyway, and local opinions there are stronger than clip values); since the manifest does not list
/// `filePath`, the clip set on `/World` does not affect it.
#[derive(Debug, Clone, Copy)]
enum WorldChild<'a> {
    /// A `UsdGeom.Points` prim whose time samples come from the clips.
    Points {
        /// Sanitised prim name.
        name: &'a str,
        /// The object's name as given in the settings (kept in `customData` when it differs).
        source_name: &'a str,
    },
    /// A `UsdVol.Volume` over the per-frame `.vdb` files.
    Volume(&'a VolumeSequence),
}

impl UsdCacheWriter {
    /// Starts a cache at `path` (e.g. `out/melt.usda`; the extension must be `.usda` or `.usd`, the
    /// content is text either way).
    ///
    /// Creates the stage's directory and `<stem>.frames/` next to it, atomically replaces the top-level
    /// stage with one that has no frames yet (so the stage opens at once, and any previous run's stage
    /// no longer points at old clips), then removes stale clip layers and temporary files of a previous run
    /// of the same name, and writes the clip manifest. Errors name the directory or file that could not be
    /// created or written.
    pub fn create(path: &Path, settings: StageSettings) -> Result<Self, UsdError> {
        let writer = Self::create_layout(path, settings)?;
        writer.write_stage(&writer.frames)?;
        writer.remove_stale_files(None)?;
        write_atomic(&writer.manifest_path(), |w| writer.render_manifest(w))?;
        Ok(writer)
    }

    /// Checks `path` and `settings` and creates the directories; writes nothing.
    fn create_layout(path: &Path, settings: StageSettings) -> Result<Self, UsdError> {
        let invalid = |reason: String| UsdError::InvalidSettings {
            path: path.to_path_buf(),
            reason,
        };
        if !(settings.fps.is_finite() && settings.fps > 0.0) {
            return Err(invalid(format!(
                "fps must be a finite number above 0, got {}",
                settings.fps
            )));
        }
        let file_name = path
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or_else(|| invalid("the stage path must end in a UTF-8 file name".into()))?;
        let stem = match file_name.rsplit_once('.') {
            Some((stem, "usda" | "usd")) if !stem.is_empty() => stem,
            _ => {
                return Err(invalid(format!(
                    "the stage file name `{file_name}` must end in .usda or .usd (this writer writes text)"
                )));
            }
        };
        if stem.chars().any(|c| c == '@' || c.is_control()) {
            return Err(invalid(format!(
                "the stage file name `{file_name}` must not contain `@` or control characters"
            )));
        }
        for name in &settings.object_names {
            if name.is_empty() {
                return Err(invalid("an object name is empty".into()));
            }
        }

        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        create_dir(&dir)?;
        let frames_dir = dir.join(format!("{stem}.frames"));
        create_dir(&frames_dir)?;

        let writer = Self {
            path: path.to_path_buf(),
            frames_dir,
            stem: stem.to_owned(),
            prim_names: unique_identifiers(&settings.object_names),
            settings,
            frames: Vec::new(),
            volume: None,
        };
        Ok(writer)
    }

    /// Opens the cache at `path` as it is on disk, to continue or relink it: the frames are the clip
    /// layers present. With `keep_through = Some(last)` (a resumed run) frames `start_frame..=last`
    /// must all be there, and later clips and temporary files are removed; with `None` every clip
    /// present is kept and nothing is removed (other processes may be writing clips). Then the
    /// manifest and the stage are rewritten, the stage listing exactly those frames. The settings
    /// must be the ones the cache was written with.
    pub fn reopen(path: &Path, settings: StageSettings, keep_through: Option<i64>) -> Result<Self, UsdError> {
        let mut writer = Self::create_layout(path, settings)?;
        let mut frames = writer.clips_on_disk()?;
        if let Some(last) = keep_through {
            frames.retain(|&f| f <= last);
            if let Some(missing) = (writer.settings.start_frame..=last).find(|f| frames.binary_search(f).is_err()) {
                return Err(UsdError::InvalidSettings {
                    path: writer.path.clone(),
                    reason: format!("cannot continue after frame {last}: the clip of frame {missing} ({}) is missing", writer.clip_path(missing).display()),
                });
            }
        }
        writer.frames = frames;
        write_atomic(&writer.manifest_path(), |w| writer.render_manifest(w))?;
        writer.write_stage(&writer.frames)?;
        if keep_through.is_some() {
            writer.remove_stale_files(keep_through)?;
        }
        Ok(writer)
    }

    /// The frames whose clip layers are in the frames directory, increasing.
    fn clips_on_disk(&self) -> Result<Vec<i64>, UsdError> {
        let read_error = |error| UsdError::Io { path: self.frames_dir.clone(), error };
        let prefix = format!("{}.", self.stem);
        let mut frames = Vec::new();
        for entry in fs::read_dir(&self.frames_dir).map_err(read_error)? {
            let name = entry.map_err(read_error)?.file_name();
            if let Some(frame) = name.to_str().and_then(|n| n.strip_prefix(&prefix)).and_then(|r| r.strip_suffix(".usda")).filter(|f| is_frame_number(f)).and_then(|f| f.parse().ok()) {
                frames.push(frame);
            }
        }
        frames.sort_unstable();
        Ok(frames)
    }

    /// The frames the stage lists.
    pub fn frames(&self) -> &[i64] {
        &self.frames
    }

    /// [`UsdCacheWriter::declare_volume`] for a reopened cache whose frames already have `.vdb`
    /// files: `files` are `(frame, path relative to the stage's directory)` of frames the stage
    /// lists, each file complete on disk.
    pub fn declare_volume_with_files(&mut self, fields: &[VolumeField], mut files: Vec<(i64, String)>) -> Result<(), UsdError> {
        files.retain(|(frame, _)| self.frames.binary_search(frame).is_ok());
        files.sort();
        self.declare_volume(fields)?;
        if let Some(volume) = self.volume.as_mut() {
            volume.files = files;
        }
        self.write_stage(&self.frames)
    }

    /// Writes frame `frame`: one entry of `objects` per object, in `object_names` order.
    ///
    /// Everything is checked before anything is written (object count, array lengths, requested
    /// attributes present, all values finite, phase in [0, 1], width > 0, frame after the previous one and
    /// not before `start_frame`); on such an error nothing on disk changes. Then the frame's clip layer
    /// `<stem>.frames/<stem>.<####>.usda` lands atomically, holding time samples of `points`, `ids`,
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
    /// time-sampled `filePath`.
    pub fn declare_volume(&mut self, fields: &[VolumeField]) -> Result<(), UsdError> {
        let mut names = self.settings.object_names.clone();
        names.push("surface".to_owned());
        let prim_name = unique_identifiers(&names).pop().unwrap_or_else(|| "surface".to_owned());
        self.volume = Some(VolumeSequence { prim_name, fields: fields.to_vec(), files: Vec::new() });
        self.write_stage(&self.frames)
    }

    /// [`UsdCacheWriter::write_frame`], and, with `volume_file` (the frame's `.vdb`, relative to the
    /// stage's directory, already complete on disk), a `filePath` time sample of the declared volume.
    /// The stage names the file only once it and the frame's clip have landed.
    pub fn write_frame_with_volume(
        &mut self,
        frame: i64,
        objects: &[PointsFrame<'_>],
        volume_file: Option<&str>,
    ) -> Result<(), UsdError> {
        let order_error = |reason: String| UsdError::FrameOrder {
            path: self.path.clone(),
            frame,
            reason,
        };
        if frame < self.settings.start_frame {
            return Err(order_error(format!(
                "it is before the start frame {}",
                self.settings.start_frame
            )));
        }
        if let Some(&last) = self.frames.last()
            && frame <= last
        {
            return Err(order_error(format!(
                "frames must be strictly increasing and frame {last} was already written"
            )));
        }
        let clip_path = self.clip_path(frame);
        if objects.len() != self.prim_names.len() {
            return Err(UsdError::ObjectCount {
                path: clip_path,
                expected: self.prim_names.len(),
                found: objects.len(),
            });
        }
        let mut extents = Vec::with_capacity(objects.len());
        for (object, name) in objects.iter().zip(&self.settings.object_names) {
            extents.push(self.check_object(&clip_path, name, object)?);
        }

        if volume_file.is_some() && self.volume.is_none() {
            return Err(UsdError::InvalidSettings {
                path: self.path.clone(),
                reason: "a volume file was given but no volume was declared".into(),
            });
        }
        if let Some(file) = volume_file
            && (file.contains('@') || file.is_empty())
        {
            return Err(UsdError::InvalidSettings {
                path: self.path.clone(),
                reason: format!("volume file {file:?} cannot be an asset path"),
            });
        }

        write_atomic(&clip_path, |w| {
            self.render_clip(w, frame, objects, &extents)
        })?;
        let mut frames = self.frames.clone();
        frames.push(frame);
        if let (Some(volume), Some(file)) = (self.volume.as_mut(), volume_file) {
            volume.files.push((frame, file.to_owned()));
        }
        if let Err(e) = self.write_stage(&frames) {
            if let (Some(volume), Some(_)) = (self.volume.as_mut(), volume_file) {
                volume.files.pop();
            }
            return Err(e);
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
        &self.path
    }

    /// The prim names under `/World`, in `object_names` order (sanitised and made unique), so a caller
    /// can say where each object's points are.
    pub fn prim_names(&self) -> &[String] {
        &self.prim_names
    }

    /// `<dir>/<stem>.frames/<stem>.<frame:04>.usda`.
    fn clip_path(&self, frame: i64) -> PathBuf {
        self.frames_dir.join(self.clip_file_name(frame))
    }

    fn clip_file_name(&self, frame: i64) -> String {
        format!("{}.{frame:04}.usda", self.stem)
    }

    fn manifest_path(&self) -> PathBuf {
        self.frames_dir.join(format!("{}.manifest.usda", self.stem))
    }

    /// The frames directory's name relative to the top-level stage, for asset paths.
    fn frames_dir_name(&self) -> String {
        format!("{}.frames", self.stem)
    }

    /// Validates one object's frame data; returns its extent (min, max).
    fn check_object(
        &self,
        clip_path: &Path,
        name: &str,
        object: &PointsFrame<'_>,
    ) -> Result<(Vec3, Vec3), UsdError> {
        let attrs = self.settings.attributes;
        let n = object.positions.len();
        let length = |attribute: &'static str, found: usize| {
            if found == n {
                Ok(())
            } else {
                Err(UsdError::LengthMismatch {
                    path: clip_path.to_path_buf(),
                    object: name.to_owned(),
                    attribute,
                    expected: n,
                    found,
                })
            }
        };
        let missing = |attribute: &'static str| UsdError::MissingAttribute {
            path: clip_path.to_path_buf(),
            object: name.to_owned(),
            attribute,
        };
        let non_finite = |attribute: &'static str, index: usize, value: f32| UsdError::NonFinite {
            path: clip_path.to_path_buf(),
            object: name.to_owned(),
            attribute,
            index,
            value,
        };
        let out_of_range =
            |attribute: &'static str, index: usize, value: f32, range: &'static str| {
                UsdError::OutOfRange {
                    path: clip_path.to_path_buf(),
                    object: name.to_owned(),
                    attribute,
                    index,
                    value,
                    range,
                }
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
            let t = object
                .temperature
                .ok_or_else(|| missing("primvars:temperature"))?;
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
            let value = if lo.is_finite() {
                hi.max_element()
            } else {
                lo.min_element()
            };
            return Err(non_finite("extent", 0, value));
        }
        Ok((lo, hi))
    }

    /// Removes `<stem>.<frame>.usda` clips (of frames after `keep_through`; all with `None`) and
    /// `.<name>.tmp` files left by a previous run of the same name (in the frames directory, and the
    /// stage's own temp file next to it).
    fn remove_stale_files(&self, keep_through: Option<i64>) -> Result<(), UsdError> {
        let read_error = |error| UsdError::Io {
            path: self.frames_dir.clone(),
            error,
        };
        let stage_tmp = temp_path(&self.path);
        if stage_tmp.exists() {
            fs::remove_file(&stage_tmp).map_err(|error| UsdError::Io {
                path: stage_tmp.clone(),
                error,
            })?;
        }
        let clip_prefix = format!("{}.", self.stem);
        let tmp_prefix = format!(".{}.", self.stem);
        for entry in fs::read_dir(&self.frames_dir).map_err(read_error)? {
            let entry = entry.map_err(read_error)?;
            let file_name = entry.file_name();
            let Some(file_name) = file_name.to_str() else {
                continue;
            };
            let is_clip = file_name
                .strip_prefix(&clip_prefix)
                .and_then(|rest| rest.strip_suffix(".usda"))
                .filter(|f| is_frame_number(f))
                .is_some_and(|f| keep_through.is_none_or(|last| f.parse::<i64>().is_ok_and(|f| f > last)));
            let is_tmp = file_name.starts_with(&tmp_prefix) && file_name.ends_with(".tmp");
            if is_clip || is_tmp {
                let path = entry.path();
                fs::remove_file(&path).map_err(|error| UsdError::Io { path, error })?;
            }
        }
        Ok(())
    }

    /// The prims under `/World`, in order. Extend this list (and `WorldChild`) for new exporters.
    fn world_children(&self) -> Vec<WorldChild<'_>> {
        let mut children: Vec<WorldChild<'_>> = self
            .prim_names
            .iter()
            .zip(&self.settings.object_names)
            .map(|(name, source_name)| WorldChild::Points { name, source_name })
            .collect();
        if let Some(volume) = &self.volume {
            children.push(WorldChild::Volume(volume));
        }
        children
    }

    /// Atomically rewrites the top-level stage covering `frames` (which may be empty: no clips, no time
    /// range, the stage still opens).
    fn write_stage(&self, frames: &[i64]) -> Result<(), UsdError> {
        let text = self.render_stage(frames);
        write_atomic(&self.path, |w| w.write_all(text.as_bytes()))
    }

    /// The top-level stage's text. `startTimeCode`/`endTimeCode` and the clip set appear with the first
    /// finished frame; `endTimeCode` is the last finished frame.
    fn render_stage(&self, frames: &[i64]) -> String {
        let s = &self.settings;
        let mut out = String::with_capacity(4096 + 64 * frames.len());
        // `write!` into a String cannot fail.
        let _ = writeln!(out, "#usda 1.0\n(");
        out.push_str("    defaultPrim = \"World\"\n");
        let _ = writeln!(
            out,
            "    doc = \"viscomelt point cache: {} finished frame(s), one value clip per frame in {}/\"",
            frames.len(),
            escape_string(&self.frames_dir_name())
        );
        if let Some(&last) = frames.last() {
            let _ = writeln!(out, "    endTimeCode = {last}");
        }
        let _ = writeln!(out, "    framesPerSecond = {}", s.fps);
        out.push_str("    metersPerUnit = 1\n");
        if !frames.is_empty() {
            let _ = writeln!(out, "    startTimeCode = {}", s.start_frame);
        }
        let _ = writeln!(out, "    timeCodesPerSecond = {}", s.fps);
        out.push_str("    upAxis = \"Z\"\n)\n\n");

        out.push_str("def Xform \"World\"");
        if !frames.is_empty() {
            self.render_clip_set(&mut out, frames);
        }
        out.push_str("\n{\n");
        for (i, child) in self.world_children().into_iter().enumerate() {
            if i > 0 {
                out.push('\n');
            }
            self.render_world_child(&mut out, child);
        }
        out.push_str("}\n");
        out
    }

    /// The `clips` prim metadata on `/World` (explicit form; see the module docs for why not templates).
    fn render_clip_set(&self, out: &mut String, frames: &[i64]) {
        let dir = escape_asset(&self.frames_dir_name());
        let manifest = escape_asset(&format!("{}.manifest.usda", self.stem));
        out.push_str(" (\n    clips = {\n");
        let _ = writeln!(out, "        dictionary {CLIP_SET} = {{");
        out.push_str("            double2[] active = [");
        for (i, f) in frames.iter().enumerate() {
            let sep = if i > 0 { ", " } else { "" };
            let _ = write!(out, "{sep}({f}, {i})");
        }
        out.push_str("]\n            asset[] assetPaths = [");
        for (i, &f) in frames.iter().enumerate() {
            let sep = if i > 0 { ", " } else { "" };
            let clip = escape_asset(&self.clip_file_name(f));
            let _ = write!(out, "{sep}@./{dir}/{clip}@");
        }
        let _ = writeln!(
            out,
            "]\n            asset manifestAssetPath = @./{dir}/{manifest}@"
        );
        out.push_str("            string primPath = \"/World\"\n");
        out.push_str("            double2[] times = [");
        for (i, f) in frames.iter().enumerate() {
            let sep = if i > 0 { ", " } else { "" };
            let _ = write!(out, "{sep}({f}, {f})");
        }
        out.push_str("]\n        }\n    }\n)");
    }

    fn render_world_child(&self, out: &mut String, child: WorldChild<'_>) {
        match child {
            WorldChild::Volume(volume) => render_volume(out, volume),
            WorldChild::Points { name, source_name } => {
                let _ = write!(out, "    def Points \"{name}\"");
                if name != source_name {
                    let _ = write!(
                        out,
                        " (\n        customData = {{\n            string sourceName = \"{}\"\n        }}\n    )",
                        escape_string(source_name)
                    );
                }
                out.push_str("\n    {\n");
                for (type_name, attr, vertex) in self.point_attributes() {
                    let _ = write!(out, "        {type_name} {attr}");
                    if vertex {
                        out.push_str(" (\n            interpolation = \"vertex\"\n        )");
                    }
                    out.push('\n');
                }
                out.push_str("    }\n");
            }
        }
    }

    /// `(type, name, per-vertex interpolation)` of every attribute the clips author, in the order they are
    /// declared and written.
    fn point_attributes(&self) -> Vec<(&'static str, &'static str, bool)> {
        let a = self.settings.attributes;
        let mut list = vec![
            ("float3[]", "extent", false),
            ("int64[]", "ids", false),
            ("point3f[]", "points", false),
        ];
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

    /// The manifest: `over`s of `/World/<prim>` declaring every attribute the clips hold (the same text
    /// `UsdClipsAPI::GenerateClipManifest` produces for these clips).
    fn render_manifest(&self, w: &mut impl Write) -> io::Result<()> {
        writeln!(w, "#usda 1.0")?;
        writeln!(
            w,
            "(\n    doc = \"viscomelt clip manifest: the attributes the value clips hold\"\n)\n"
        )?;
        writeln!(w, "over \"World\"\n{{")?;
        for (i, name) in self.prim_names.iter().enumerate() {
            if i > 0 {
                writeln!(w)?;
            }
            writeln!(w, "    over \"{name}\"\n    {{")?;
            for (type_name, attr, _) in self.point_attributes() {
                writeln!(w, "        {type_name} {attr}")?;
            }
            writeln!(w, "    }}")?;
        }
        writeln!(w, "}}")
    }

    /// One frame's clip layer: `def`s of `/World/<prim>` with one time sample per attribute, so the clip
    /// also opens on its own as a one-frame stage.
    fn render_clip(
        &self,
        w: &mut impl Write,
        frame: i64,
        objects: &[PointsFrame<'_>],
        extents: &[(Vec3, Vec3)],
    ) -> io::Result<()> {
        let a = self.settings.attributes;
        writeln!(w, "#usda 1.0\n(")?;
        writeln!(
            w,
            "    doc = \"viscomelt value clip: frame {frame} of the point cache {}\"",
            escape_string(&self.path.file_name().unwrap_or_default().to_string_lossy())
        )?;
        writeln!(w, "    endTimeCode = {frame}")?;
        writeln!(w, "    startTimeCode = {frame}")?;
        writeln!(w, ")\n\ndef Xform \"World\"\n{{")?;
        for (i, ((name, object), &(lo, hi))) in
            self.prim_names.iter().zip(objects).zip(extents).enumerate()
        {
            if i > 0 {
                writeln!(w)?;
            }
            writeln!(w, "    def Points \"{name}\"\n    {{")?;
            // Same order as `point_attributes`.
            sample(w, "float3[] extent", frame, |w| {
                if object.positions.is_empty() {
                    // No points, no bounds: an empty extent rather than a made-up box.
                    w.write_all(b"[]")
                } else {
                    write_vec3s(w, &[lo, hi])
                }
            })?;
            sample(w, "int64[] ids", frame, |w| {
                write_list(w, object.ids, |w, id| write!(w, "{id}"))
            })?;
            sample(w, "point3f[] points", frame, |w| {
                write_vec3s(w, object.positions)
            })?;
            if a.velocity
                && let Some(v) = object.velocities
            {
                sample(w, "vector3f[] velocities", frame, |w| write_vec3s(w, v))?;
            }
            sample(w, "float[] widths", frame, |w| {
                write_repeated_f32(w, object.width, object.positions.len())
            })?;
            if a.temperature
                && let Some(t) = object.temperature
            {
                sample(w, "float[] primvars:temperature", frame, |w| {
                    write_f32s(w, t)
                })?;
            }
            if a.phase
                && let Some(p) = object.phase
            {
                sample(w, "float[] primvars:phase", frame, |w| write_f32s(w, p))?;
            }
            writeln!(w, "    }}")?;
        }
        writeln!(w, "}}")
    }
}

/// A `UsdVol.Volume` with a `field:<grid>` relationship to one `OpenVDBAsset` child per grid; each
/// child's `filePath` is sampled at every frame that has a file, and `fieldName` picks the grid.
fn render_volume(out: &mut String, volume: &VolumeSequence) {
    let name = &volume.prim_name;
    let _ = writeln!(out, "    def Volume \"{name}\"\n    {{");
    for field in &volume.fields {
        let grid = field.grid_name();
        let _ = writeln!(out, "        rel field:{grid} = </World/{name}/{grid}>");
    }
    for field in &volume.fields {
        let grid = field.grid_name();
        let _ = writeln!(out, "\n        def OpenVDBAsset \"{grid}\"\n        {{");
        if volume.files.is_empty() {
            out.push_str("            asset filePath\n");
        } else {
            out.push_str("            asset filePath.timeSamples = {\n");
            for (frame, file) in &volume.files {
                let _ = writeln!(out, "                {frame}: @./{}@,", escape_asset(file));
            }
            out.push_str("            }\n");
        }
        let _ = writeln!(out, "            token fieldClass = \"{}\"", field.field_class());
        out.push_str("            token fieldDataType = \"float\"\n");
        let _ = writeln!(out, "            token fieldName = \"{grid}\"");
        out.push_str("        }\n");
    }
    out.push_str("    }\n");
}

/// Turns any name into a valid USD prim identifier (`[A-Za-z_][A-Za-z0-9_]*`): every other character
/// becomes `_`, a leading digit gets a `_` prefix, an empty name becomes `_`. ASCII only, so older USD
/// versions and every DCC read it.
pub fn sanitize_identifier(name: &str) -> String {
    let mut out: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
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

/// `-?[0-9]+`: what `{frame:04}` produces.
pub(crate) fn is_frame_number(s: &str) -> bool {
    let digits = s.strip_prefix('-').unwrap_or(s);
    !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit())
}

pub(crate) fn create_dir(dir: &Path) -> Result<(), UsdError> {
    fs::create_dir_all(dir).map_err(|error| UsdError::CreateDir {
        path: dir.to_path_buf(),
        error,
    })?;
    if !dir.is_dir() {
        return Err(UsdError::CreateDir {
            path: dir.to_path_buf(),
            error: io::Error::other("exists and is not a directory"),
        });
    }
    Ok(())
}

/// `.<file name>.tmp` next to `target`: same directory (so the rename is atomic), hidden, and matching no
/// clip or stage pattern.
pub(crate) fn temp_path(target: &Path) -> PathBuf {
    let name = target.file_name().unwrap_or_default().to_string_lossy();
    target.with_file_name(format!(".{name}.tmp"))
}

/// Writes `target` through a 1 MiB `BufWriter` into its temp file, `fsync`s it, renames it over `target`
/// and syncs the directory. On any failure the temp file is removed and `target` is untouched.
pub(crate) fn write_atomic(
    target: &Path,
    render: impl FnOnce(&mut BufWriter<File>) -> io::Result<()>,
) -> Result<(), UsdError> {
    let tmp = temp_path(target);
    let result = (|| {
        let mut w = BufWriter::with_capacity(1 << 20, File::create(&tmp)?);
        render(&mut w)?;
        let file = w.into_inner().map_err(io::IntoInnerError::into_error)?;
        file.sync_all()?;
        drop(file);
        fs::rename(&tmp, target)
    })();
    if let Err(error) = result {
        let _ = fs::remove_file(&tmp);
        return Err(UsdError::Io {
            path: target.to_path_buf(),
            error,
        });
    }
    sync_parent_dir(target);
    Ok(())
}

/// Makes the rename durable across a power loss (a killed process needs no sync: the kernel has the
/// data). Best effort: some file systems refuse to sync a directory, which does not make the cache wrong.
fn sync_parent_dir(target: &Path) {
    #[cfg(unix)]
    if let Some(dir) = target.parent() {
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    #[cfg(not(unix))]
    let _ = target;
}

/// Writes `        <decl>.timeSamples = {\n            <frame>: <value>,\n        }\n`.
pub(crate) fn sample<W: Write>(
    w: &mut W,
    decl: &str,
    frame: i64,
    value: impl FnOnce(&mut W) -> io::Result<()>,
) -> io::Result<()> {
    write!(w, "        {decl}.timeSamples = {{\n            {frame}: ")?;
    value(w)?;
    w.write_all(b",\n        }\n")
}

pub(crate) fn write_list<W: Write, T: Copy>(
    w: &mut W,
    items: &[T],
    mut item: impl FnMut(&mut W, T) -> io::Result<()>,
) -> io::Result<()> {
    w.write_all(b"[")?;
    for (i, &x) in items.iter().enumerate() {
        if i > 0 {
            w.write_all(b", ")?;
        }
        item(w, x)?;
    }
    w.write_all(b"]")
}

pub(crate) fn write_vec3s(w: &mut impl Write, v: &[Vec3]) -> io::Result<()> {
    write_list(w, v, |w, p| {
        w.write_all(b"(")?;
        write_f32(w, p.x)?;
        w.write_all(b", ")?;
        write_f32(w, p.y)?;
        w.write_all(b", ")?;
        write_f32(w, p.z)?;
        w.write_all(b")")
    })
}

fn write_f32s(w: &mut impl Write, v: &[f32]) -> io::Result<()> {
    write_list(w, v, write_f32)
}

/// `[x, x, ..., x]` with `n` entries, formatting `x` once.
fn write_repeated_f32(w: &mut impl Write, x: f32, n: usize) -> io::Result<()> {
    let text = format_f32(x);
    w.write_all(b"[")?;
    for i in 0..n {
        if i > 0 {
            w.write_all(b", ")?;
        }
        w.write_all(text.as_bytes())?;
    }
    w.write_all(b"]")
}

/// Shortest text that reads back as the same f32 in usd-core, which parses to f64 and then casts to f32
/// (see the module docs). Callers have checked finiteness.
///
/// That double rounding breaks Rust's shortest f32 text for exactly one magnitude among all 2³² patterns
/// (±7.038531e-26, bits `0x15ae43fd`: the text lies so close to the midpoint between two f32s that its
/// nearest f64 rounds the other way); it lies in the `{:e}` branch, so only that branch is checked, and a
/// failure is written as the shortest f64 text of the exact value, which always reads back exactly.
fn write_f32(w: &mut impl Write, x: f32) -> io::Result<()> {
    debug_assert!(x.is_finite());
    let a = x.abs();
    if a != 0.0 && !(1e-5..1e15).contains(&a) {
        let mut buf = StackText::new();
        let _ = write!(buf, "{x:e}");
        let text = buf.as_str();
        if text.parse::<f64>().is_ok_and(|d| d as f32 == x) {
            w.write_all(text.as_bytes())
        } else {
            write!(w, "{:e}", f64::from(x))
        }
    } else {
        write!(w, "{x}")
    }
}

/// A fixed buffer for one number's text (the longest `{:e}` of an f32 is 15 bytes).
struct StackText {
    buf: [u8; 32],
    len: usize,
}

impl StackText {
    fn new() -> Self {
        Self {
            buf: [0; 32],
            len: 0,
        }
    }

    fn as_str(&self) -> &str {
        std::str::from_utf8(&self.buf[..self.len]).unwrap_or("")
    }
}

impl std::fmt::Write for StackText {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        let end = self.len + s.len();
        let slot = self.buf.get_mut(self.len..end).ok_or(std::fmt::Error)?;
        slot.copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

fn format_f32(x: f32) -> String {
    let mut buf = Vec::with_capacity(16);
    // Writing into a Vec cannot fail.
    let _ = write_f32(&mut buf, x);
    String::from_utf8(buf).unwrap_or_default()
}

/// Checks a Vec3 slice for non-finite components; reports the first offending point.
fn check_vec3s(
    attribute: &'static str,
    v: &[Vec3],
    non_finite: &impl Fn(&'static str, usize, f32) -> UsdError,
) -> Result<(), UsdError> {
    match v.iter().position(|p| !p.is_finite()) {
        None => Ok(()),
        Some(i) => {
            let p = v[i];
            let bad = [p.x, p.y, p.z]
                .into_iter()
                .find(|c| !c.is_finite())
                .unwrap_or(p.x);
            Err(non_finite(attribute, i, bad))
        }
    }
}

/// Escapes a string for a double-quoted usda string literal.
pub(crate) fn escape_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if c.is_control() => {
                let mut buf = [0u8; 4];
                for b in c.encode_utf8(&mut buf).bytes() {
                    let _ = write!(out, "\\x{b:02x}");
                }
            }
            c => out.push(c),
        }
    }
    out
}

/// Asset paths are `@...@`; the names used here come from a stem without `@` (checked in `create`), so
/// this only guards against a future caller.
pub(crate) fn escape_asset(s: &str) -> String {
    s.replace('@', "_")
}

#[cfg(test)]
mod tests {
    use super::*;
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
        for name in ["melt.usdc", "melt", ".usda", "me@lt.usda"] {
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
    fn float_text_forms() {
        assert_eq!(format_f32(0.01), "0.01");
        assert_eq!(format_f32(1.0), "1");
        assert_eq!(format_f32(-0.0), "-0");
        assert_eq!(format_f32(0.1 + 0.2), "0.3");
        assert_eq!(format_f32(1.0e-7), "1e-7");
        assert_eq!(format_f32(f32::MAX), "3.4028235e38");
        assert_eq!(format_f32(f32::from_bits(1)), "1e-45");
        assert_eq!(format_f32(123456.79), "123456.79");
        assert_eq!(escape_string("a\"b\\c\nd\u{1}é"), "a\\\"b\\\\c\\nd\\x01é");
    }

    fn round_trips(bits: u32) -> bool {
        let x = f32::from_bits(bits);
        if !x.is_finite() {
            return true;
        }
        // usd-core: text -> double (correctly rounded) -> static_cast<float>.
        let back = format_f32(x).parse::<f64>().unwrap() as f32;
        back.to_bits() == bits
    }

    #[test]
    fn f32_text_round_trips_through_f64() {
        // Every 65537th bit pattern (all exponents, both signs) plus the neighbourhoods of 0, 1 and the
        // extremes.
        let mut bits = 0u32;
        loop {
            assert!(round_trips(bits), "{:e} ({bits:#x})", f32::from_bits(bits));
            match bits.checked_add(65_537) {
                Some(b) => bits = b,
                None => break,
            }
        }
        // The one value whose shortest f32 text double-rounds to its neighbour through f64.
        assert_eq!(
            f32::from_bits(0x15ae43fd).to_string(),
            "0.00000000000000000000000007038531"
        );
        assert_eq!(
            format_f32(f32::from_bits(0x15ae43fd)),
            "7.038530691851209e-26"
        );
        assert!(round_trips(0x15ae43fd) && round_trips(0x95ae43fd));
        for centre in [
            0.0f32,
            1.0,
            0.01,
            f32::MAX,
            f32::MIN_POSITIVE,
            f32::from_bits(0x15ae43fd),
        ] {
            let c = centre.to_bits();
            for b in c.saturating_sub(5000)..=c.saturating_add(5000) {
                assert!(round_trips(b) && round_trips(b | 0x8000_0000), "{b:#x}");
            }
        }
    }

    /// All 2³² bit patterns; takes minutes in release (`cargo test --release -- --ignored`).
    #[test]
    #[ignore]
    fn f32_text_round_trips_through_f64_exhaustive() {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()) as u64;
        let chunk = (1u64 << 32).div_ceil(threads);
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                std::thread::spawn(move || {
                    let end = ((t + 1) * chunk).min(1 << 32);
                    (t * chunk..end).filter(|&b| !round_trips(b as u32)).count()
                })
            })
            .collect();
        let failures: usize = handles.into_iter().map(|h| h.join().unwrap()).sum();
        assert_eq!(failures, 0);
    }
}
