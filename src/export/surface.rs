//! The surface mesh stage (`[output] mesh`): `openvdb::tools::volumeToMesh` of each frame's level
//! set (the same one written to the `.vdb` files) as a time-sampled `UsdGeom.Mesh`.
//!
//! # Layout on disk
//!
//! A separate stage, laid out like the point cache (the same [`super::usd::clips`] layout, encoding
//! and write order) so that a run killed at any moment leaves a stage that opens and holds every
//! finished frame:
//!
//! ```text
//! out/surface.usd                           stage: metadata, /World, Mesh /World/surface with its
//!                                           declarations and the clip set (rewritten per frame)
//! out/surface.frames/surface.manifest.usdc  clip manifest (written once)
//! out/surface.frames/surface.0001.usdc      one value clip per finished frame: points,
//! ...                                       faceVertexCounts, faceVertexIndices, extent
//! ```
//!
//! A separate stage rather than a prim in the point cache, so that a renderer or DCC that only
//! wants the mesh (or only the points) loads one and not the other; sublayer or reference both to
//! combine them. Faces are quads and triangles with outward normals under USD's default
//! right-handed orientation; `subdivisionScheme = "none"` because the polygons are the surface.

use std::path::Path;

use glam::Vec3;
use viscomelt_openvdb::SurfaceMesh;

use super::usd::UsdError;
use super::usd::clips::ClipLayout;
use crate::usd::{Attribute, Layer, Prim, Property, Value};

const ATTRIBUTES: [(&str, &str); 4] = [("float3[]", "extent"), ("int[]", "faceVertexCounts"), ("int[]", "faceVertexIndices"), ("point3f[]", "points")];

/// Writes the surface mesh stage frame by frame.
#[derive(Debug)]
pub struct MeshCacheWriter {
    layout: ClipLayout,
    fps: f64,
    start_frame: i64,
    frames: Vec<i64>,
}

impl MeshCacheWriter {
    /// Starts the stage at `path` (`.usda` text, `.usdc` or `.usd` crate), removing clips of a previous
    /// run of the same name.
    pub fn create(path: &Path, fps: f64, start_frame: i64) -> Result<Self, UsdError> {
        let writer = Self::with_layout(path, fps, start_frame)?;
        writer.layout.write(&writer.layout.stage, &writer.stage(&[]))?;
        writer.layout.remove_stale_files()?;
        writer.write_manifest()?;
        Ok(writer)
    }

    /// Opens the stage at `path` as it is on disk (see [`super::UsdCacheWriter::reopen`]) and rewrites
    /// it and its manifest to list the clips present: with `keep_through = Some(last)` (a resumed run)
    /// those up to `last`, after which later clips and temporary files are removed; with `None` all
    /// of them, removing nothing (other processes may be writing clips of other frames).
    pub fn reopen(path: &Path, fps: f64, start_frame: i64, keep_through: Option<i64>) -> Result<Self, UsdError> {
        let mut writer = Self::with_layout(path, fps, start_frame)?;
        let mut frames = writer.layout.frames_on_disk()?;
        if let Some(last) = keep_through {
            frames.retain(|&f| f <= last);
        }
        writer.frames = frames;
        writer.write_manifest()?;
        writer.layout.write(&writer.layout.stage, &writer.stage(&writer.frames))?;
        if let Some(last) = keep_through {
            writer.layout.remove_stale_files_after(last)?;
        }
        Ok(writer)
    }

    fn with_layout(path: &Path, fps: f64, start_frame: i64) -> Result<Self, UsdError> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(UsdError::InvalidSettings { path: path.to_path_buf(), reason: format!("fps must be a finite number above 0, got {fps}") });
        }
        Ok(Self { layout: ClipLayout::create(path)?, fps, start_frame, frames: Vec::new() })
    }

    fn write_manifest(&self) -> Result<(), UsdError> {
        let mut surface = Prim::over("surface");
        surface.properties = ATTRIBUTES.iter().map(|&(type_name, name)| Property::Attribute(Attribute::declare(name, type_name))).collect();
        let mut world = Prim::over("World");
        world.children.push(surface);
        let manifest = Layer { metadata: vec![("documentation", Value::String("viscomelt clip manifest: the attributes the value clips hold".into()))], prims: vec![world] };
        self.layout.write(&self.layout.manifest_path(), &manifest)
    }

    /// The frames the stage lists.
    pub fn frames(&self) -> &[i64] {
        &self.frames
    }

    /// Writes frame `frame`'s clip only, leaving the stage as it is (for processes that write
    /// disjoint frames; one of them then lists them all with [`MeshCacheWriter::reopen`]).
    pub fn write_clip(&self, frame: i64, mesh: &SurfaceMesh) -> Result<(), UsdError> {
        self.render_clip(frame, mesh)
    }

    /// The stage's path.
    pub fn path(&self) -> &Path {
        &self.layout.stage
    }

    /// Number of frames the stage lists.
    pub fn frames_written(&self) -> usize {
        self.frames.len()
    }

    /// Writes frame `frame` (after the previous one): its clip lands, then the stage is rewritten to
    /// list it. Non-finite points are refused before anything is written.
    pub fn write_frame(&mut self, frame: i64, mesh: &SurfaceMesh) -> Result<(), UsdError> {
        if frame < self.start_frame || self.frames.last().is_some_and(|&last| frame <= last) {
            return Err(UsdError::FrameOrder { path: self.layout.stage.clone(), frame, reason: "frames must increase from the start frame".into() });
        }
        self.render_clip(frame, mesh)?;
        let mut frames = self.frames.clone();
        frames.push(frame);
        self.layout.write(&self.layout.stage, &self.stage(&frames))?;
        self.frames = frames;
        Ok(())
    }

    /// Writes frame `frame`'s clip atomically; non-finite points are refused before anything is written.
    fn render_clip(&self, frame: i64, mesh: &SurfaceMesh) -> Result<(), UsdError> {
        let clip_path = self.layout.clip_path(frame);
        let points: Vec<Vec3> = mesh.points.iter().map(|&p| Vec3::from_array(p)).collect();
        if let Some(index) = points.iter().position(|p| !p.is_finite()) {
            return Err(UsdError::NonFinite { path: clip_path, object: "surface".into(), attribute: "points", index, value: points[index].max_element() });
        }
        let (lo, hi) = points.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        let mut counts: Vec<i32> = Vec::with_capacity(mesh.quads.len() + mesh.triangles.len());
        let mut indices: Vec<i32> = Vec::with_capacity(4 * mesh.quads.len() + 3 * mesh.triangles.len());
        // volumeToMesh winds faces clockwise seen from outside; USD's right-handed default wants
        // counter-clockwise, so each face is written reversed.
        for q in &mesh.quads {
            counts.push(4);
            indices.extend(q.iter().rev().map(|&i| i as i32));
        }
        for t in &mesh.triangles {
            counts.push(3);
            indices.extend(t.iter().rev().map(|&i| i as i32));
        }
        let t = frame as f64;
        let extent = if points.is_empty() { Vec::new() } else { vec![lo, hi] };
        let mut surface = Prim::def("Mesh", "surface");
        surface.properties = vec![
            Attribute::declare("extent", "float3[]").with_sample(t, Value::Vec3fs(extent.into())),
            Attribute::declare("faceVertexCounts", "int[]").with_sample(t, Value::Ints(counts.into())),
            Attribute::declare("faceVertexIndices", "int[]").with_sample(t, Value::Ints(indices.into())),
            Attribute::declare("points", "point3f[]").with_sample(t, Value::Vec3fs(points.into())),
        ]
        .into_iter()
        .map(Property::Attribute)
        .collect();
        let mut world = Prim::def("Xform", "World");
        world.children.push(surface);
        let doc = format!("viscomelt value clip: frame {frame} of the surface mesh");
        let metadata = vec![
            ("defaultPrim", Value::Token("World".into())),
            ("documentation", Value::String(doc.into())),
            ("endTimeCode", Value::Double(t)),
            ("metersPerUnit", Value::Double(1.0)),
            ("startTimeCode", Value::Double(t)),
            ("upAxis", Value::Token("Z".into())),
        ];
        let clip = Layer { metadata, prims: vec![world] };
        self.layout.write(&clip_path, &clip)
    }

    fn stage(&self, frames: &[i64]) -> Layer<'static> {
        let doc = format!("viscomelt surface mesh: {} finished frame(s), one value clip per frame in {}/", frames.len(), self.layout.frames_dir_name());
        let mut metadata = vec![("defaultPrim", Value::Token("World".into())), ("documentation", Value::String(doc.into()))];
        if let Some(&last) = frames.last() {
            metadata.push(("endTimeCode", Value::Double(last as f64)));
        }
        metadata.push(("framesPerSecond", Value::Double(self.fps)));
        metadata.push(("metersPerUnit", Value::Double(1.0)));
        if !frames.is_empty() {
            metadata.push(("startTimeCode", Value::Double(self.start_frame as f64)));
        }
        metadata.push(("timeCodesPerSecond", Value::Double(self.fps)));
        metadata.push(("upAxis", Value::Token("Z".into())));
        let mut world = Prim::def("Xform", "World");
        if !frames.is_empty() {
            world.metadata.push(("clips", self.layout.clip_set(frames)));
        }
        let mut surface = Prim::def("Mesh", "surface");
        surface.properties = ATTRIBUTES.iter().map(|&(type_name, name)| Property::Attribute(Attribute::declare(name, type_name))).collect();
        let mut scheme = Attribute::declare("subdivisionScheme", "token").with_default(Value::Token("none".into()));
        scheme.uniform = true;
        surface.properties.push(Property::Attribute(scheme));
        world.children.push(surface);
        Layer { metadata, prims: vec![world] }
    }
}
