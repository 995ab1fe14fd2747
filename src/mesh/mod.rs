//! Triangle meshes: import, validation, measures, the inside test and particle sampling.
//!
//! This is the first stage of the data flow (DESIGN.md §1):
//!
//! ```text
//! mesh file / DCC arrays ──► TriMesh ──► WindingNumber (inside test) ──► sample_lattice ──► positions
//! primitive (box, sphere, cylinder) ───────────────────────────────────► sample_primitive ─┘
//! ```
//!
//! * [`load`] reads OBJ, PLY (ascii and binary), STL (ascii and binary) and OFF into a [`TriMesh`];
//!   [`TriMesh::from_arrays`] takes arrays from a DCC (Python, Blender, Houdini) with the same checks.
//! * [`WindingNumber`] is the generalized winding number of Jacobson, Kavan and Sorkine-Hornung 2013
//!   ("Robust inside-outside segmentation using generalized winding numbers"), evaluated with a BVH and
//!   the far-field expansion of Barill, Dickson, Schmidt, Levin and Jacobson 2018 ("Fast winding numbers
//!   for soups and clouds"). It decides inside/outside for closed meshes exactly and for meshes with
//!   holes, flipped patches or self-intersections gracefully, which parity (ray casting) does not.
//! * [`sample_lattice`] keeps the points of an axis-aligned cubic lattice at `particle_spacing` that an
//!   inside function accepts; [`sample_mesh`] and [`sample_primitive`] are the two callers the scene
//!   needs. [`TriMesh::sample_surface`] places boundary particles on collider meshes (Akinci et al. 2012).
//!
//! The module is self-contained (std, glam, rayon, thiserror and the two format crates) and reports
//! every failure as a [`MeshError`] that names the file it came from.

mod bvh;
mod load;
mod orient;
mod primitive;
mod sample;
mod winding;

use std::path::PathBuf;

use glam::{Affine3A, DVec3};

pub use glam::Vec3;
pub use load::{load, load_bytes};
pub use primitive::{Axis, Primitive};
pub use sample::{
    LatticeSample, SURFACE_MIN_DISTANCE, sample_lattice, sample_mesh, sample_primitive,
};
pub use winding::{ClosestPoint, WindingNumber};

/// Everything that can go wrong while reading, validating or sampling a mesh.
///
/// Every variant names the file the mesh came from; `path` is `None` (shown as "mesh from arrays")
/// when the mesh was handed over as arrays, e.g. from Python or a DCC.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MeshError {
    /// The file could not be opened or read.
    #[error("cannot read mesh file {}: {error}", .path.display())]
    Io {
        /// File that was being read.
        path: PathBuf,
        /// What the operating system reported (shown in the message, so not also a `source()`).
        error: std::io::Error,
    },
    /// The file is not valid for its format (also: binary garbage, a truncated file).
    #[error("cannot parse {}{}: {detail}", .path.display(), line_suffix(*.line))]
    Parse {
        /// File that was being parsed.
        path: PathBuf,
        /// 1-based line of the problem, for text formats when known.
        line: Option<usize>,
        /// What is wrong.
        detail: String,
    },
    /// The extension is none of `.obj`, `.ply`, `.stl`, `.off` (compared case-insensitively).
    #[error("{}: unsupported mesh format {extension:?} (expected .obj, .ply, .stl or .off)", .path.display())]
    UnsupportedFormat {
        /// File that was asked for.
        path: PathBuf,
        /// Its extension, lower-cased; empty when it has none.
        extension: String,
    },
    /// The file or arrays hold no vertices or no non-degenerate triangles.
    #[error("{}: mesh is empty (no vertices or no non-degenerate triangles)", shown(.path))]
    Empty {
        /// Source file, `None` for arrays.
        path: Option<PathBuf>,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("{}: vertex {index} has a non-finite coordinate", shown(.path))]
    NonFiniteVertex {
        /// Source file, `None` for arrays.
        path: Option<PathBuf>,
        /// 0-based vertex index.
        index: usize,
    },
    /// A face refers to a vertex that does not exist.
    #[error(
        "{}: face {face} refers to vertex {index}, but there are only {vertex_count} vertices",
        shown(.path)
    )]
    IndexOutOfRange {
        /// Source file, `None` for arrays.
        path: Option<PathBuf>,
        /// 0-based face index: the polygon in the file, or the triangle in the arrays.
        face: usize,
        /// The offending (0-based) vertex index; negative when the file held a negative one.
        index: i64,
        /// How many vertices there are.
        vertex_count: usize,
    },
    /// Sampling found no lattice point inside the mesh (flat, inside-out with zero volume, or smaller
    /// than one particle spacing).
    #[error("{}: no particle lies inside the mesh (zero volume, or smaller than the particle spacing)", shown(.path))]
    ZeroVolume {
        /// Source file, `None` for arrays.
        path: Option<PathBuf>,
    },
    /// Per-vertex values do not match the vertex count.
    #[error("{}: {found} per-vertex values given for {expected} vertices", shown(.path))]
    VertexValueCount {
        /// Source file, `None` for arrays.
        path: Option<PathBuf>,
        /// Number of vertices.
        expected: usize,
        /// Number of values given.
        found: usize,
    },
    /// A per-vertex value (e.g. a temperature) is NaN or infinite.
    #[error("{}: per-vertex value {index} is not finite", shown(.path))]
    NonFiniteVertexValue {
        /// Source file, `None` for arrays.
        path: Option<PathBuf>,
        /// 0-based vertex index.
        index: usize,
    },
    /// The particle spacing is not a positive finite number.
    #[error("{}: particle spacing {spacing} is not a positive finite number", shown(.path))]
    InvalidSpacing {
        /// Source file of the mesh being sampled, `None` for arrays.
        path: Option<PathBuf>,
        /// The spacing that was asked for.
        spacing: f32,
    },
    /// The sampling lattice would be too large to hold in memory.
    #[error(
        "{}: sampling at this spacing needs {points} lattice points (limit {}); use a larger particle spacing",
        shown(.path),
        MAX_LATTICE_POINTS
    )]
    LatticeTooLarge {
        /// Source file of the mesh being sampled, `None` for arrays.
        path: Option<PathBuf>,
        /// Lattice points the bounding box would need.
        points: u64,
    },
}

/// Largest lattice [`sample_mesh`] accepts: 2³² points are 48 GiB of positions at worst.
pub const MAX_LATTICE_POINTS: u64 = 1 << 32;

fn shown(path: &Option<PathBuf>) -> String {
    match path {
        Some(path) => path.display().to_string(),
        None => "mesh from arrays".to_owned(),
    }
}

fn line_suffix(line: Option<usize>) -> String {
    line.map(|line| format!(" (line {line})"))
        .unwrap_or_default()
}

/// An indexed triangle mesh in the scene's units (metres), with optional per-vertex values.
///
/// Built by [`load`] or [`TriMesh::from_arrays`], which guarantee: at least one triangle, finite
/// vertices, indices in range and no zero-area triangles. Outward-facing triangles are counter-clockwise
/// seen from outside (the usual convention, positive [`TriMesh::signed_volume`]); the inside test does
/// not rely on it beyond the sign. Vertices that no triangle uses are kept (so per-vertex arrays keep
/// their indices) but ignored by every measure.
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    /// Vertex positions.
    pub vertices: Vec<Vec3>,
    /// Triangles as indices into `vertices`.
    pub triangles: Vec<[u32; 3]>,
    /// One value per vertex (a PLY `temperature` property, or values set with
    /// [`TriMesh::set_vertex_values`]), for "per-vertex values interpolated inward" (DESIGN.md §3, Heat).
    pub vertex_values: Option<Vec<f32>>,
    /// File the mesh was read from; `None` for arrays.
    pub source: Option<PathBuf>,
    /// Zero-area triangles (repeated index or collinear corners) dropped when the mesh was built.
    pub dropped_degenerate: usize,
}

/// Connectivity report of a [`TriMesh`], from [`TriMesh::topology`].
///
/// Edges are identified by their two vertex indices, so a mesh whose coincident vertices are not welded
/// shows every edge as a boundary edge (STL files are welded on load).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Topology {
    /// Vertices used by at least one triangle.
    pub vertices: usize,
    /// Distinct undirected edges.
    pub edges: usize,
    /// Triangles in the mesh.
    pub triangles: usize,
    /// Edges with exactly one triangle: holes in the surface.
    pub boundary_edges: usize,
    /// Edges shared by more than two triangles.
    pub non_manifold_edges: usize,
    /// Edges shared by two triangles that traverse it in the same direction (a flipped neighbour).
    pub inconsistent_edges: usize,
    /// Zero-area triangles: those dropped when the mesh was built plus any present now.
    pub degenerate_triangles: usize,
    /// Connected components (triangles connected through shared vertices).
    pub components: usize,
}

impl Topology {
    /// True when every edge has exactly two triangles (a closed 2-manifold, watertight).
    pub fn is_closed(&self) -> bool {
        self.boundary_edges == 0 && self.non_manifold_edges == 0
    }

    /// True when no two neighbouring triangles disagree on orientation.
    pub fn is_oriented(&self) -> bool {
        self.inconsistent_edges == 0
    }

    /// Euler characteristic V − E + F of the used vertices, edges and triangles.
    pub fn euler_characteristic(&self) -> i64 {
        self.vertices as i64 - self.edges as i64 + self.triangles as i64
    }

    /// Total genus (number of handles) for a closed, oriented mesh: (2·components − χ) / 2.
    /// `None` when the mesh is open, non-manifold or inconsistently oriented.
    pub fn genus(&self) -> Option<i64> {
        (self.is_closed() && self.is_oriented())
            .then(|| (2 * self.components as i64 - self.euler_characteristic()) / 2)
    }
}

impl TriMesh {
    /// Builds a mesh from arrays (a DCC's or a loader's), validating them.
    ///
    /// Fails with [`MeshError::Empty`] without vertices or triangles, [`MeshError::NonFiniteVertex`] for a
    /// NaN/infinite coordinate and [`MeshError::IndexOutOfRange`] for a bad index. Zero-area triangles
    /// are dropped and counted in [`TriMesh::dropped_degenerate`]; they add nothing to the winding
    /// number, volume or area. `source` names the file in later errors.
    pub fn from_arrays(
        vertices: Vec<Vec3>,
        triangles: Vec<[u32; 3]>,
        source: Option<PathBuf>,
    ) -> Result<Self, MeshError> {
        if vertices.is_empty() || triangles.is_empty() {
            return Err(MeshError::Empty { path: source });
        }
        if let Some(index) = vertices.iter().position(|v| !v.is_finite()) {
            return Err(MeshError::NonFiniteVertex {
                path: source,
                index,
            });
        }
        let vertex_count = vertices.len();
        for (face, triangle) in triangles.iter().enumerate() {
            if let Some(&index) = triangle.iter().find(|&&i| i as usize >= vertex_count) {
                return Err(MeshError::IndexOutOfRange {
                    path: source,
                    face,
                    index: i64::from(index),
                    vertex_count,
                });
            }
        }
        let before = triangles.len();
        let mut triangles = triangles;
        triangles.retain(|&triangle| !is_degenerate(&vertices, triangle));
        let dropped_degenerate = before - triangles.len();
        if triangles.is_empty() {
            return Err(MeshError::Empty { path: source });
        }
        Ok(Self {
            vertices,
            triangles,
            vertex_values: None,
            source,
            dropped_degenerate,
        })
    }

    /// Attaches one value per vertex (e.g. temperatures from a DCC), checking count and finiteness.
    pub fn set_vertex_values(&mut self, values: Vec<f32>) -> Result<(), MeshError> {
        if values.len() != self.vertices.len() {
            return Err(MeshError::VertexValueCount {
                path: self.source.clone(),
                expected: self.vertices.len(),
                found: values.len(),
            });
        }
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(MeshError::NonFiniteVertexValue {
                path: self.source.clone(),
                index,
            });
        }
        self.vertex_values = Some(values);
        Ok(())
    }

    /// Axis-aligned bounds `(min, max)` of the vertices that triangles use.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let mut min = Vec3::splat(f32::INFINITY);
        let mut max = Vec3::splat(f32::NEG_INFINITY);
        for triangle in &self.triangles {
            for &index in triangle {
                let vertex = self.vertices[index as usize];
                min = min.min(vertex);
                max = max.max(vertex);
            }
        }
        (min, max)
    }

    /// A copy with every vertex mapped by `transform` (e.g. the scene's fit_size, rotate, translate).
    ///
    /// A mirroring transform (negative determinant) also reverses each triangle's winding so outward
    /// stays outward and the signed volume stays positive. Values and source are kept.
    pub fn transformed(&self, transform: Affine3A) -> TriMesh {
        let vertices = self
            .vertices
            .iter()
            .map(|&v| transform.transform_point3(v))
            .collect();
        let triangles = if transform.matrix3.determinant() < 0.0 {
            self.triangles.iter().map(|&[a, b, c]| [a, c, b]).collect()
        } else {
            self.triangles.clone()
        };
        TriMesh {
            vertices,
            triangles,
            vertex_values: self.vertex_values.clone(),
            source: self.source.clone(),
            dropped_degenerate: self.dropped_degenerate,
        }
    }

    /// Enclosed volume by the divergence theorem, Σ (a·(b×c))/6 over triangles, accumulated in f64
    /// about the bounds' centre (to limit cancellation). Positive for outward-oriented closed meshes;
    /// for open meshes it is the volume of the cone from that centre and only an estimate.
    pub fn signed_volume(&self) -> f64 {
        let (min, max) = self.bounds();
        let origin = (min.as_dvec3() + max.as_dvec3()) * 0.5;
        self.triangles
            .iter()
            .map(|&triangle| {
                let [a, b, c] = self.corners_f64(triangle).map(|corner| corner - origin);
                a.dot(b.cross(c))
            })
            .sum::<f64>()
            / 6.0
    }

    /// Total triangle area, accumulated in f64.
    pub fn surface_area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|&triangle| {
                let [a, b, c] = self.corners_f64(triangle);
                0.5 * (b - a).cross(c - a).length()
            })
            .sum()
    }

    /// Edge connectivity: boundary, non-manifold and inconsistently oriented edges, degenerate
    /// triangles and connected components.
    pub fn topology(&self) -> Topology {
        // Each directed edge as (low, high, forward?): sorting groups the uses of an undirected edge.
        let mut edges: Vec<(u32, u32, bool)> = Vec::with_capacity(3 * self.triangles.len());
        for &[a, b, c] in &self.triangles {
            for (from, to) in [(a, b), (b, c), (c, a)] {
                edges.push((from.min(to), from.max(to), from < to));
            }
        }
        edges.sort_unstable();
        let mut topology = Topology {
            triangles: self.triangles.len(),
            ..Topology::default()
        };
        for group in edges.chunk_by(|x, y| x.0 == y.0 && x.1 == y.1) {
            topology.edges += 1;
            match group {
                [_] => topology.boundary_edges += 1,
                [first, second] => {
                    if first.2 == second.2 {
                        topology.inconsistent_edges += 1;
                    }
                }
                _ => topology.non_manifold_edges += 1,
            }
        }
        topology.degenerate_triangles = self.dropped_degenerate
            + self
                .triangles
                .iter()
                .filter(|&&t| is_degenerate(&self.vertices, t))
                .count();

        let mut parent: Vec<u32> = (0..self.vertices.len() as u32).collect();
        let mut used = vec![false; self.vertices.len()];
        for &[a, b, c] in &self.triangles {
            for index in [a, b, c] {
                used[index as usize] = true;
            }
            union(&mut parent, a, b);
            union(&mut parent, a, c);
        }
        for index in 0..self.vertices.len() as u32 {
            if used[index as usize] {
                topology.vertices += 1;
                if find(&mut parent, index) == index {
                    topology.components += 1;
                }
            }
        }
        topology
    }

    fn corners_f64(&self, [a, b, c]: [u32; 3]) -> [DVec3; 3] {
        [a, b, c].map(|index| self.vertices[index as usize].as_dvec3())
    }
}

/// Zero area: a repeated index or an exactly zero cross product (computed in f64, where the products
/// of f32 differences are nearly exact, so only truly collinear corners count).
fn is_degenerate(vertices: &[Vec3], [a, b, c]: [u32; 3]) -> bool {
    if a == b || b == c || c == a {
        return true;
    }
    let [a, b, c] = [a, b, c].map(|index| vertices[index as usize].as_dvec3());
    (b - a).cross(c - a) == DVec3::ZERO
}

fn find(parent: &mut [u32], mut index: u32) -> u32 {
    while parent[index as usize] != index {
        // Path halving keeps the trees shallow without recursion.
        let grandparent = parent[parent[index as usize] as usize];
        parent[index as usize] = grandparent;
        index = grandparent;
    }
    index
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (root_a, root_b) = (find(parent, a), find(parent, b));
    if root_a != root_b {
        parent[root_a.max(root_b) as usize] = root_a.min(root_b);
    }
}

#[cfg(test)]
mod tests;
