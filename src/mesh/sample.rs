//! Particle sampling: a cubic lattice filtered by an inside test, and surface points for colliders.

use std::collections::HashMap;

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use super::{MAX_LATTICE_POINTS, MeshError, Primitive, TriMesh, WindingNumber};

/// Smallest distance between two [`TriMesh::sample_surface`] points, in particle spacings.
pub const SURFACE_MIN_DISTANCE: f64 = 0.85;

/// Winding numbers in this open interval are counted as undecidable in [`LatticeSample::ambiguous`].
const AMBIGUOUS: (f64, f64) = (0.3, 0.7);

/// Particles from [`sample_lattice`] and its callers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LatticeSample {
    /// Kept lattice points, ordered by z, then y, then x (deterministic for any thread count).
    pub positions: Vec<Vec3>,
    /// Lattice points whose inside value was in (0.3, 0.7): the winding number could not decide, a
    /// sign of holes or self-intersections near them. Zero for a watertight mesh, whose winding
    /// number is an integer off the surface.
    pub ambiguous: usize,
    /// Lattice points evaluated.
    pub tested: usize,
}

/// Points per axis of the lattice over `bounds`, or `None` for a non-positive or non-finite spacing
/// or bounds. The lattice covers the box: ⌈extent / spacing⌉ points per axis (at least one).
fn lattice_dimensions(bounds: (Vec3, Vec3), particle_spacing: f32) -> Option<[u64; 3]> {
    let (min, max) = bounds;
    let usable = particle_spacing.is_finite()
        && particle_spacing > 0.0
        && min.is_finite()
        && max.is_finite()
        && max.cmpge(min).all();
    usable.then(|| {
        let extent = (max - min).as_dvec3() / f64::from(particle_spacing);
        [extent.x, extent.y, extent.z].map(|cells| (cells.ceil() as u64).max(1))
    })
}

/// Samples the region where `inside(p) > 0.5` with a cubic lattice at `particle_spacing`.
///
/// The lattice is axis-aligned with points at `bounds.0 + (i + ½) · particle_spacing` for
/// i = 0 … ⌈extent / spacing⌉ − 1 on each axis, so each particle stands for one cube of volume
/// spacing³. `inside` is typically a winding
/// number; values in (0.3, 0.7) are counted in [`LatticeSample::ambiguous`]. Rows run in parallel
/// (rayon) and are joined in (z, y, x) order, so the output does not depend on the thread count.
/// A non-positive or non-finite spacing, or empty bounds, gives an empty sample. The caller keeps
/// the lattice to a size that fits in memory ([`sample_mesh`] refuses more than
/// [`MAX_LATTICE_POINTS`]).
pub fn sample_lattice(
    bounds: (Vec3, Vec3),
    particle_spacing: f32,
    inside: impl Fn(Vec3) -> f64 + Sync,
) -> LatticeSample {
    let Some([count_x, count_y, count_z]) = lattice_dimensions(bounds, particle_spacing) else {
        return LatticeSample::default();
    };
    let origin = bounds.0.as_dvec3();
    let spacing = f64::from(particle_spacing);
    let coordinate =
        |axis_origin: f64, index: u64| (axis_origin + (index as f64 + 0.5) * spacing) as f32;
    let rows: Vec<(Vec<Vec3>, usize)> = (0..count_y * count_z)
        .into_par_iter()
        .map(|row| {
            let y = coordinate(origin.y, row % count_y);
            let z = coordinate(origin.z, row / count_y);
            let mut kept = Vec::new();
            let mut ambiguous = 0;
            for index_x in 0..count_x {
                let point = Vec3::new(coordinate(origin.x, index_x), y, z);
                let value = inside(point);
                if value > AMBIGUOUS.0 && value < AMBIGUOUS.1 {
                    ambiguous += 1;
                }
                if value > 0.5 {
                    kept.push(point);
                }
            }
            (kept, ambiguous)
        })
        .collect();
    let total = rows.iter().map(|(kept, _)| kept.len()).sum();
    let mut sample = LatticeSample {
        positions: Vec::with_capacity(total),
        ambiguous: 0,
        tested: count_x.saturating_mul(count_y).saturating_mul(count_z) as usize,
    };
    for (kept, ambiguous) in rows {
        sample.positions.extend(kept);
        sample.ambiguous += ambiguous;
    }
    sample
}

/// Samples the inside of `mesh` at `particle_spacing`: a [`WindingNumber`] (Jacobson et al. 2013,
/// accelerated as Barill et al. 2018) thresholded at ½ on the lattice of [`sample_lattice`] over the
/// mesh bounds.
///
/// The winding number, not ray parity, decides, so meshes with small holes still sample; triangles
/// that disagree with the rest of their shell are flipped first ([`TriMesh::orient_shells`]), and an
/// inside-out mesh (negative [`TriMesh::signed_volume`]) is sampled as if its triangles were flipped. Fails with
/// [`MeshError::InvalidSpacing`], [`MeshError::LatticeTooLarge`] (more than [`MAX_LATTICE_POINTS`]),
/// or [`MeshError::ZeroVolume`] when no lattice point is inside.
pub fn sample_mesh(mesh: &TriMesh, particle_spacing: f32) -> Result<LatticeSample, MeshError> {
    let repaired;
    let mesh = if mesh.topology().is_oriented() {
        mesh
    } else {
        let mut copy = mesh.clone();
        copy.orient_shells();
        repaired = copy;
        &repaired
    };
    let bounds = mesh.bounds();
    let Some(dimensions) = lattice_dimensions(bounds, particle_spacing) else {
        return Err(MeshError::InvalidSpacing {
            path: mesh.source.clone(),
            spacing: particle_spacing,
        });
    };
    let points = dimensions
        .iter()
        .try_fold(1u64, |product, &count| product.checked_mul(count));
    match points {
        Some(points) if points <= MAX_LATTICE_POINTS => {}
        _ => {
            return Err(MeshError::LatticeTooLarge {
                path: mesh.source.clone(),
                points: points.unwrap_or(u64::MAX),
            });
        }
    }
    let winding = WindingNumber::new(mesh);
    let orientation = if mesh.signed_volume() < 0.0 {
        -1.0
    } else {
        1.0
    };
    let sample = sample_lattice(bounds, particle_spacing, |point| {
        orientation * winding.at(point)
    });
    if sample.positions.is_empty() {
        return Err(MeshError::ZeroVolume {
            path: mesh.source.clone(),
        });
    }
    Ok(sample)
}

/// Samples a primitive at `particle_spacing` with its exact inside test on the lattice of
/// [`sample_lattice`] over its bounds (so a box whose sides are multiples of the spacing gets exactly
/// volume / spacing³ particles).
pub fn sample_primitive(primitive: &Primitive, particle_spacing: f32) -> LatticeSample {
    sample_lattice(primitive.bounds(), particle_spacing, |point| {
        if primitive.contains(point) { 1.0 } else { 0.0 }
    })
}

impl TriMesh {
    /// Points on the surface about `spacing` apart, for a collider's boundary particles (Akinci et al.
    /// 2012 give each one a volume from its neighbours, so they need coverage, not a perfect pattern).
    ///
    /// Greedy Poisson-disk thinning of dense candidates (vertices first so corners are kept, then
    /// points along the edges, then a grid of spacing/2 inside each triangle): a candidate is kept
    /// when no kept point is closer than [`SURFACE_MIN_DISTANCE`] · `spacing`. Random sequential
    /// packing of that kind jams at about 0.7 points per (minimum distance)², so with the factor 0.85
    /// there is about one point per spacing² of area, as on a face of the particle lattice, nearest
    /// neighbours are about `spacing` apart and every surface point is within about `spacing` of a
    /// point. Deterministic. A non-positive or non-finite spacing gives no points.
    pub fn sample_surface(&self, spacing: f32) -> Vec<Vec3> {
        if !(spacing.is_finite() && spacing > 0.0) {
            return Vec::new();
        }
        let spacing = f64::from(spacing);
        let candidate_spacing = 0.5 * spacing;
        let mut thinning = PoissonDisk::new(SURFACE_MIN_DISTANCE * spacing);
        let mut used = vec![false; self.vertices.len()];
        for triangle in &self.triangles {
            for &index in triangle {
                if !std::mem::replace(&mut used[index as usize], true) {
                    thinning.offer(self.vertices[index as usize].as_dvec3());
                }
            }
        }
        for &triangle in &self.triangles {
            let corners = self.corners_f64(triangle);
            for edge in 0..3 {
                let (from, to) = (corners[edge], corners[(edge + 1) % 3]);
                let steps = ((to - from).length() / candidate_spacing).ceil().max(1.0) as usize;
                for step in 1..steps {
                    thinning.offer(from + (to - from) * (step as f64 / steps as f64));
                }
            }
        }
        for &triangle in &self.triangles {
            for point in triangle_grid(self.corners_f64(triangle), candidate_spacing) {
                thinning.offer(point);
            }
        }
        thinning.accepted
    }
}

/// Points of a square grid laid in the plane of a triangle (aligned with its longest edge) that fall
/// inside it: about area / step² points, whatever the triangle's shape.
fn triangle_grid(corners: [DVec3; 3], step: f64) -> Vec<DVec3> {
    let longest = (0..3)
        .max_by(|&i, &j| {
            let length = |k: usize| (corners[(k + 1) % 3] - corners[k]).length_squared();
            length(i).total_cmp(&length(j))
        })
        .unwrap_or(0);
    let origin = corners[longest];
    let base = corners[(longest + 1) % 3] - origin;
    let apex = corners[(longest + 2) % 3] - origin;
    let base_length = base.length();
    let along = base / base_length;
    let across_vector = apex - along * apex.dot(along);
    let height = across_vector.length();
    if !(height > 0.0 && base_length > 0.0) {
        return Vec::new();
    }
    let across = across_vector / height;
    // In the plane: base from (0, 0) to (L, 0), apex at (apex_x, height) with 0 ≤ apex_x ≤ L because
    // the base is the longest edge.
    let apex_x = apex.dot(along);
    let mut points = Vec::new();
    let rows = (height / step).floor() as usize;
    for row in 0..rows {
        let y = (row as f64 + 0.5) * step;
        let fraction = y / height;
        let left = apex_x * fraction;
        let right = base_length + (apex_x - base_length) * fraction;
        let columns = ((right - left) / step).floor() as usize;
        let margin = 0.5 * ((right - left) - columns as f64 * step);
        for column in 0..columns {
            let x = left + margin + (column as f64 + 0.5) * step;
            points.push(origin + along * x + across * y);
        }
    }
    points
}

/// Greedy minimum-distance thinning with a hash grid of cell size = the minimum distance.
struct PoissonDisk {
    min_distance: f64,
    cells: HashMap<[i64; 3], Vec<u32>>,
    accepted: Vec<Vec3>,
}

impl PoissonDisk {
    fn new(min_distance: f64) -> Self {
        Self {
            min_distance,
            cells: HashMap::new(),
            accepted: Vec::new(),
        }
    }

    fn cell(&self, point: DVec3) -> [i64; 3] {
        let scaled = (point / self.min_distance).floor();
        [scaled.x as i64, scaled.y as i64, scaled.z as i64]
    }

    fn offer(&mut self, point: DVec3) {
        let cell = self.cell(point);
        let limit = self.min_distance * self.min_distance * (1.0 - 1e-9);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let neighbour = [cell[0] + dx, cell[1] + dy, cell[2] + dz];
                    if let Some(members) = self.cells.get(&neighbour) {
                        let too_close = members.iter().any(|&index| {
                            (self.accepted[index as usize].as_dvec3() - point).length_squared()
                                < limit
                        });
                        if too_close {
                            return;
                        }
                    }
                }
            }
        }
        self.cells
            .entry(cell)
            .or_default()
            .push(self.accepted.len() as u32);
        self.accepted.push(point.as_vec3());
    }
}
