//! The surface mesh stage (`[output] mesh`): `openvdb::tools::volumeToMesh` of each frame's level
//! set (the same one written to the `.vdb` files) as a time-sampled `UsdGeom.Mesh`.
//!
//! # Layout on disk
//!
//! A separate stage, written the way the point cache is (see [`super::usd`]) so that a run killed at
//! any moment leaves a stage that opens and holds every finished frame:
//!
//! ```text
//! out/surface.usda                          stage: metadata, /World, Mesh /World/surface with its
//!                                           declarations and the clip set (rewritten per frame)
//! out/surface.frames/surface.manifest.usda  clip manifest (written once)
//! out/surface.frames/surface.0001.usda      one value clip per finished frame: points,
//! ...                                       faceVertexCounts, faceVertexIndices, extent
//! ```
//!
//! A separate stage rather than a prim in the point cache, so that a renderer or DCC that only
//! wants the mesh (or only the points) loads one and not the other; sublayer or reference both to
//! combine them. Faces are quads and triangles with outward normals under USD's default
//! right-handed orientation; `subdivisionScheme = "none"` because the polygons are the surface.

use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use glam::Vec3;
use viscomelt_openvdb::SurfaceMesh;

use super::usd::{UsdError, create_dir, escape_asset, escape_string, is_frame_number, sample, write_atomic, write_list, write_vec3s};

const ATTRIBUTES: [(&str, &str); 4] = [
    ("float3[]", "extent"),
    ("int[]", "faceVertexCounts"),
    ("int[]", "faceVertexIndices"),
    ("point3f[]", "points"),
];

/// Writes the surface mesh stage frame by frame.
#[derive(Debug)]
pub struct MeshCacheWriter {
    path: PathBuf,
    frames_dir: PathBuf,
    stem: String,
    fps: f64,
    start_frame: i64,
    frames: Vec<i64>,
}

impl MeshCacheWriter {
    /// Starts the stage at `path` (a `.usda` file name), removing clips of a previous run of the same
    /// name.
    pub fn create(path: &Path, fps: f64, start_frame: i64) -> Result<Self, UsdError> {
        let writer = Self::create_layout(path, fps, start_frame)?;
        write_atomic(&writer.path, |w| w.write_all(writer.render_stage(&[]).as_bytes()))?;
        writer.remove_stale_clips(None)?;
        writer.write_manifest()?;
        Ok(writer)
    }

    /// Checks the name and fps and creates the directories; writes nothing.
    fn create_layout(path: &Path, fps: f64, start_frame: i64) -> Result<Self, UsdError> {
        let invalid = |reason: String| UsdError::InvalidSettings { path: path.to_path_buf(), reason };
        let stem = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix(".usda"))
            .filter(|s| !s.is_empty() && !s.contains('@'))
            .ok_or_else(|| invalid("the mesh stage must be a .usda file name".into()))?
            .to_owned();
        if !(fps.is_finite() && fps > 0.0) {
            return Err(invalid(format!("fps must be a finite number above 0, got {fps}")));
        }
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        create_dir(&dir)?;
        let frames_dir = dir.join(format!("{stem}.frames"));
        create_dir(&frames_dir)?;
        Ok(Self { path: path.to_path_buf(), frames_dir, stem, fps, start_frame, frames: Vec::new() })
    }

    fn write_manifest(&self) -> Result<(), UsdError> {
        write_atomic(&self.frames_dir.join(format!("{}.manifest.usda", self.stem)), |w| {
            writeln!(w, "#usda 1.0\n(\n    doc = \"viscomelt clip manifest: the attributes the value clips hold\"\n)\n")?;
            writeln!(w, "over \"World\"\n{{\n    over \"surface\"\n    {{")?;
            for (type_name, name) in ATTRIBUTES {
                writeln!(w, "        {type_name} {name}")?;
            }
            writeln!(w, "    }}\n}}")
        })
    }

    /// Opens the stage at `path` as it is on disk (see [`super::UsdCacheWriter::reopen`]): the frames
    /// are the clips present; with `keep_through = Some(last)` clips after `last` and temporary files
    /// are removed (a resumed run), with `None` nothing is removed. Rewrites the manifest and the
    /// stage to list those frames.
    pub fn reopen(path: &Path, fps: f64, start_frame: i64, keep_through: Option<i64>) -> Result<Self, UsdError> {
        let mut writer = Self::create_layout(path, fps, start_frame)?;
        let prefix = format!("{}.", writer.stem);
        let read_error = |error| UsdError::Io { path: writer.frames_dir.clone(), error };
        let mut frames: Vec<i64> = Vec::new();
        for entry in std::fs::read_dir(&writer.frames_dir).map_err(read_error)? {
            let name = entry.map_err(read_error)?.file_name();
            if let Some(frame) = name.to_str().and_then(|n| n.strip_prefix(&prefix)).and_then(|r| r.strip_suffix(".usda")).filter(|f| is_frame_number(f)).and_then(|f| f.parse().ok()) {
                frames.push(frame);
            }
        }
        frames.sort_unstable();
        if let Some(last) = keep_through {
            frames.retain(|&f| f <= last);
        }
        writer.frames = frames;
        writer.write_manifest()?;
        write_atomic(&writer.path, |w| w.write_all(writer.render_stage(&writer.frames).as_bytes()))?;
        if let Some(last) = keep_through {
            writer.remove_stale_clips(Some(last))?;
        }
        Ok(writer)
    }

    /// The frames the stage lists.
    pub fn frames(&self) -> &[i64] {
        &self.frames
    }

    /// Writes frame `frame`'s clip only, leaving the stage as it is (for several processes writing
    /// disjoint frames, one of which then lists them all with [`MeshCacheWriter::reopen`]).
    pub fn write_clip(&self, frame: i64, mesh: &SurfaceMesh) -> Result<(), UsdError> {
        self.render_clip(frame, mesh)
    }

    /// The stage's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Number of frames the stage lists.
    pub fn frames_written(&self) -> usize {
        self.frames.len()
    }

    /// Writes frame `frame` (after the previous one): its clip lands, then the stage is rewritten to
    /// list it. Non-finite points are refused before anything is written.
    pub fn write_frame(&mut self, frame: i64, mesh: &SurfaceMesh) -> Result<(), UsdError> {
        if frame < self.start_frame || self.frames.last().is_some_and(|&last| frame <= last) {
            return Err(UsdError::FrameOrder {
                path: self.path.clone(),
                frame,
                reason: "frames must increase from the start frame".into(),
            });
        }
        self.render_clip(frame, mesh)?;
        let mut frames = self.frames.clone();
        frames.push(frame);
        write_atomic(&self.path, |w| w.write_all(self.render_stage(&frames).as_bytes()))?;
        self.frames = frames;
        Ok(())
    }

    /// Writes frame `frame`'s clip atomically, refusing non-finite points before writing anything.
    fn render_clip(&self, frame: i64, mesh: &SurfaceMesh) -> Result<(), UsdError> {
        let clip_path = self.frames_dir.join(self.clip_file_name(frame));
        let points: Vec<Vec3> = mesh.points.iter().map(|&p| Vec3::from_array(p)).collect();
        if let Some(index) = points.iter().position(|p| !p.is_finite()) {
            return Err(UsdError::NonFinite {
                path: clip_path,
                object: "surface".into(),
                attribute: "points",
                index,
                value: points[index].max_element(),
            });
        }
        let (lo, hi) = points
            .iter()
            .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        let mut counts: Vec<u32> = Vec::with_capacity(mesh.quads.len() + mesh.triangles.len());
        let mut indices: Vec<u32> = Vec::with_capacity(4 * mesh.quads.len() + 3 * mesh.triangles.len());
        // volumeToMesh winds faces clockwise seen from outside; USD's right-handed default wants
        // counter-clockwise, so each face is written reversed.
        for q in &mesh.quads {
            counts.push(4);
            indices.extend(q.iter().rev());
        }
        for t in &mesh.triangles {
            counts.push(3);
            indices.extend(t.iter().rev());
        }
        write_atomic(&clip_path, |w| {
            writeln!(w, "#usda 1.0\n(")?;
            writeln!(w, "    doc = \"viscomelt value clip: frame {frame} of the surface mesh\"")?;
            writeln!(w, "    endTimeCode = {frame}\n    startTimeCode = {frame}\n)\n")?;
            writeln!(w, "def Xform \"World\"\n{{\n    def Mesh \"surface\"\n    {{")?;
            sample(w, "float3[] extent", frame, |w| {
                if points.is_empty() { w.write_all(b"[]") } else { write_vec3s(w, &[lo, hi]) }
            })?;
            sample(w, "int[] faceVertexCounts", frame, |w| write_list(w, &counts, |w, c| write!(w, "{c}")))?;
            sample(w, "int[] faceVertexIndices", frame, |w| write_list(w, &indices, |w, i| write!(w, "{i}")))?;
            sample(w, "point3f[] points", frame, |w| write_vec3s(w, &points))?;
            writeln!(w, "    }}\n}}")
        })?;
        Ok(())
    }

    fn clip_file_name(&self, frame: i64) -> String {
        format!("{}.{frame:04}.usda", self.stem)
    }

    /// Removes clips (of frames after `keep_through`; all with `None`) and temporary files.
    fn remove_stale_clips(&self, keep_through: Option<i64>) -> Result<(), UsdError> {
        let io_error = |path: PathBuf| move |error: io::Error| UsdError::Io { path, error };
        let prefix = format!("{}.", self.stem);
        let tmp_prefix = format!(".{}.", self.stem);
        for entry in std::fs::read_dir(&self.frames_dir).map_err(io_error(self.frames_dir.clone()))? {
            let entry = entry.map_err(io_error(self.frames_dir.clone()))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let is_clip = name
                .strip_prefix(&prefix)
                .and_then(|r| r.strip_suffix(".usda"))
                .filter(|f| is_frame_number(f))
                .is_some_and(|f| keep_through.is_none_or(|last| f.parse::<i64>().is_ok_and(|f| f > last)));
            if is_clip || (name.starts_with(&tmp_prefix) && name.ends_with(".tmp")) {
                std::fs::remove_file(entry.path()).map_err(io_error(entry.path()))?;
            }
        }
        Ok(())
    }

    fn render_stage(&self, frames: &[i64]) -> String {
        let mut out = String::new();
        out.push_str("#usda 1.0\n(\n    defaultPrim = \"World\"\n");
        let _ = writeln!(
            out,
            "    doc = \"viscomelt surface mesh: {} finished frame(s), one value clip per frame in {}.frames/\"",
            frames.len(),
            escape_string(&self.stem)
        );
        if let Some(last) = frames.last() {
            let _ = writeln!(out, "    endTimeCode = {last}");
        }
        let _ = writeln!(out, "    framesPerSecond = {}\n    metersPerUnit = 1", self.fps);
        if !frames.is_empty() {
            let _ = writeln!(out, "    startTimeCode = {}", self.start_frame);
        }
        let _ = writeln!(out, "    timeCodesPerSecond = {}\n    upAxis = \"Z\"\n)\n", self.fps);
        out.push_str("def Xform \"World\"");
        if !frames.is_empty() {
            let dir = escape_asset(&format!("{}.frames", self.stem));
            let join = |f: &dyn Fn(usize, i64) -> String| frames.iter().enumerate().map(|(i, &fr)| f(i, fr)).collect::<Vec<_>>().join(", ");
            let _ = write!(
                out,
                " (\n    clips = {{\n        dictionary default = {{\n            double2[] active = [{}]\n            asset[] assetPaths = [{}]\n            asset manifestAssetPath = @./{dir}/{}@\n            string primPath = \"/World\"\n            double2[] times = [{}]\n        }}\n    }}\n)",
                join(&|i, f| format!("({f}, {i})")),
                join(&|_, f| format!("@./{dir}/{}@", escape_asset(&self.clip_file_name(f)))),
                escape_asset(&format!("{}.manifest.usda", self.stem)),
                join(&|_, f| format!("({f}, {f})")),
            );
        }
        out.push_str("\n{\n    def Mesh \"surface\"\n    {\n");
        for (type_name, name) in ATTRIBUTES {
            let _ = writeln!(out, "        {type_name} {name}");
        }
        out.push_str("        uniform token subdivisionScheme = \"none\"\n    }\n}\n");
        out
    }
}
