//! Generalized winding number with a BVH and a far-field Taylor expansion.
//!
//! The winding number of a point q with respect to a triangle mesh is w(q) = Σ Ω_t(q) / 4π, the sum of
//! the signed solid angles of its triangles (Jacobson, Kavan and Sorkine-Hornung 2013, "Robust
//! inside-outside segmentation using generalized winding numbers"). It is 1 inside and 0 outside
//! a closed outward-oriented mesh, and degrades smoothly (0.5 across a hole) for open or messy meshes,
//! so thresholding at 1/2 is a robust inside test.
//!
//! Near triangles are summed exactly with the solid-angle formula of Van Oosterom and Strackee 1983
//! ("The solid angle of a plane triangle"). A BVH node whose triangles are all far from q (distance
//! from their area-weighted centre larger than [`WindingNumber::DEFAULT_ACCURACY`] times their
//! radius) is replaced by the Taylor expansion of the solid-angle kernel about that centre, as in
//! Barill, Dickson, Schmidt, Levin and Jacobson 2018 ("Fast winding numbers for soups and clouds",
//! their far-field expansion): terms of order zero (the dipole Σ a_t n_t), one and two in the triangle
//! positions, with the triangles' exact moments. All sums are in f64.
//!
//! A watertight, consistently oriented mesh is a closed surface whose winding number off the surface
//! is an integer, so [`WindingNumber::at`] rounds the accelerated value to it and is exact there; for
//! open meshes it returns the accelerated value itself (within about 5e-3 of the exact sum).

use std::f64::consts::PI;

use glam::{DMat3, DVec3, Vec3};
use rayon::prelude::*;

use super::TriMesh;
use super::bvh::{Bvh, LEAF, STACK_DEPTH};

/// Result of [`WindingNumber::closest_point`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestPoint {
    /// Index into [`TriMesh::triangles`] of the triangle holding the closest point.
    pub triangle: u32,
    /// Barycentric coordinates of the point with respect to that triangle's three vertices (sum 1).
    pub barycentric: Vec3,
    /// The closest point on the surface.
    pub point: Vec3,
    /// Distance from the query to `point`.
    pub distance: f32,
}

/// Inside test and closest-point queries for one mesh: the generalized winding number (Jacobson et
/// al. 2013) accelerated as in Barill et al. 2018. Built once per mesh (it copies the triangles into
/// tree order) and shared between threads (`Sync`).
#[derive(Debug, Clone)]
pub struct WindingNumber {
    bvh: Bvh,
    far_field: Vec<FarField>,
    /// Vertex indices of each reordered triangle, for interpolating per-vertex values.
    triangle_vertices: Vec<[u32; 3]>,
    vertex_count: usize,
    /// Squared far-field ratio β²: a node is expanded when |q − centre| > β · radius.
    accuracy_squared: f64,
    /// Watertight and consistently oriented: the winding number is an integer off the surface.
    closed: bool,
}

/// Moments of one node's triangles about their area-weighted centre (Barill et al. 2018).
#[derive(Debug, Clone, Copy)]
struct FarField {
    center: DVec3,
    radius_squared: f64,
    /// Σ a_t n_t: the order-zero (dipole) moment.
    normal: DVec3,
    /// Σ_t a_t n_t ⊗ (c_t − centre): the order-one moment (row i = normal component i).
    first: DMat3,
    /// For each normal component i, the symmetric Σ_t n_{t,i} ∫_t (x − centre)(x − centre)ᵀ dA,
    /// stored as (xx, yy, zz, xy, xz, yz).
    second: [[f64; 6]; 3],
}

impl WindingNumber {
    /// Far-field ratio β used by [`WindingNumber::new`]. With the second-order expansion a node's
    /// relative error is about β⁻³; at β = 2 the raw far-field value
    /// ([`WindingNumber::approximate_at`]) is within about 5e-3 of the exact sum on the Stanford bunny
    /// (mean 1e-3), far below what the ½ threshold needs.
    pub const DEFAULT_ACCURACY: f64 = 2.0;

    /// Builds the tree and the far-field moments for `mesh` (parallel over nodes).
    pub fn new(mesh: &TriMesh) -> Self {
        Self::with_accuracy(mesh, Self::DEFAULT_ACCURACY)
    }

    /// Like [`WindingNumber::new`] with a chosen far-field ratio β (clamped to at least 1): larger is
    /// more accurate and slower; `f64::INFINITY` sums every triangle exactly.
    pub fn with_accuracy(mesh: &TriMesh, far_field_ratio: f64) -> Self {
        let corners = mesh
            .triangles
            .iter()
            .map(|triangle| triangle.map(|index| mesh.vertices[index as usize]))
            .collect();
        let bvh = Bvh::build(corners);
        let far_field = bvh
            .nodes
            .par_iter()
            .map(|node| FarField::of(&bvh.corners[node.start as usize..node.end as usize]))
            .collect();
        let triangle_vertices = bvh
            .original
            .iter()
            .map(|&index| mesh.triangles[index as usize])
            .collect();
        let ratio = if far_field_ratio.is_nan() {
            Self::DEFAULT_ACCURACY
        } else {
            far_field_ratio.max(1.0)
        };
        let topology = mesh.topology();
        Self {
            bvh,
            far_field,
            triangle_vertices,
            vertex_count: mesh.vertices.len(),
            accuracy_squared: ratio * ratio,
            closed: topology.is_closed() && topology.is_oriented(),
        }
    }

    /// True when the mesh was watertight and consistently oriented, so that [`WindingNumber::at`]
    /// returns exact integers off the surface.
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// Winding number at `point`: 1 inside and 0 outside a closed outward-oriented mesh (−1 inside an
    /// inside-out one, 2 where it overlaps itself); fractional near holes. Undefined (finite, but
    /// arbitrary) exactly on the surface.
    ///
    /// For a watertight, consistently oriented mesh the surface is a closed 2-cycle, so the winding
    /// number off it is an integer (Jacobson et al. 2013): the far-field value is rounded to that
    /// integer when it lies within ¼ of it (the far-field error is far smaller), which makes the
    /// answer exact; otherwise it is re-evaluated with a four times larger far-field ratio. For other
    /// meshes this is [`WindingNumber::approximate_at`].
    pub fn at(&self, point: Vec3) -> f64 {
        let value = self.approximate_at(point);
        if !self.closed {
            return value;
        }
        let nearest = value.round();
        if (value - nearest).abs() <= 0.25 {
            return nearest + 0.0;
        }
        // Only points on or extremely near the surface get here.
        let refined = self.evaluate(point.as_dvec3(), 16.0 * self.accuracy_squared);
        let nearest = refined.round();
        if (refined - nearest).abs() <= 0.25 {
            nearest + 0.0
        } else {
            refined
        }
    }

    /// The raw accelerated winding number (Barill et al. 2018): exact near-field sums plus the
    /// second-order far-field expansion, without the integer rounding [`WindingNumber::at`] applies
    /// to closed meshes.
    pub fn approximate_at(&self, point: Vec3) -> f64 {
        self.evaluate(point.as_dvec3(), self.accuracy_squared)
    }

    /// Winding number by the exact sum over every triangle, O(triangles): the reference the fast
    /// evaluation is tested against.
    pub fn exact_at(&self, point: Vec3) -> f64 {
        let query = point.as_dvec3();
        self.bvh
            .corners
            .iter()
            .map(|&corners| triangle_solid_angle(query, corners))
            .sum::<f64>()
            / (4.0 * PI)
    }

    /// Tree traversal: a node is expanded when |q − centre|² > `accuracy_squared` · radius², its
    /// triangles are summed exactly when it is a leaf, its children visited otherwise.
    fn evaluate(&self, query: DVec3, accuracy_squared: f64) -> f64 {
        let mut solid_angle = 0.0;
        let mut stack = [0u32; STACK_DEPTH];
        let mut depth = 1;
        while depth > 0 {
            depth -= 1;
            let index = stack[depth] as usize;
            let far_field = &self.far_field[index];
            let offset = far_field.center - query;
            if offset.length_squared() > accuracy_squared * far_field.radius_squared {
                solid_angle += far_field.solid_angle(offset);
                continue;
            }
            let node = &self.bvh.nodes[index];
            if node.left == LEAF {
                solid_angle += self.bvh.corners[node.start as usize..node.end as usize]
                    .iter()
                    .map(|&corners| triangle_solid_angle(query, corners))
                    .sum::<f64>();
            } else {
                stack[depth] = node.left;
                stack[depth + 1] = node.left + 1;
                depth += 2;
            }
        }
        solid_angle / (4.0 * PI)
    }

    /// Nearest point on the surface to `point`, with its triangle and barycentric coordinates.
    pub fn closest_point(&self, point: Vec3) -> ClosestPoint {
        let (slot, barycentric, closest, distance_squared) = self.bvh.closest(point);
        ClosestPoint {
            triangle: self.bvh.original[slot],
            barycentric: barycentric.as_vec3(),
            point: closest.as_vec3(),
            distance: distance_squared.sqrt() as f32,
        }
    }

    /// Per-vertex `values` (one per mesh vertex, e.g. DCC temperatures) interpolated barycentrically at
    /// the surface point closest to `point`: "per-vertex values interpolated inward" (DESIGN.md §3), so
    /// an interior particle takes the value of the nearest surface.
    ///
    /// # Panics
    /// If `values.len()` differs from the mesh's vertex count; [`TriMesh::set_vertex_values`] checks
    /// user data before it gets here.
    pub fn interpolate_vertex_values(&self, point: Vec3, values: &[f32]) -> f32 {
        assert_eq!(
            values.len(),
            self.vertex_count,
            "interpolate_vertex_values: one value per mesh vertex expected"
        );
        let (slot, barycentric, _, _) = self.bvh.closest(point);
        let [a, b, c] = self.triangle_vertices[slot];
        (barycentric.x * f64::from(values[a as usize])
            + barycentric.y * f64::from(values[b as usize])
            + barycentric.z * f64::from(values[c as usize])) as f32
    }
}

/// Signed solid angle of triangle `corners` seen from `query` (Van Oosterom and Strackee 1983):
/// Ω = 2 atan2(a·(b×c), |a||b||c| + (a·b)|c| + (b·c)|a| + (c·a)|b|), positive from the back side.
fn triangle_solid_angle(query: DVec3, corners: [Vec3; 3]) -> f64 {
    let [a, b, c] = corners.map(|corner| corner.as_dvec3() - query);
    let (length_a, length_b, length_c) = (a.length(), b.length(), c.length());
    let determinant = a.dot(b.cross(c));
    let denominator = length_a * length_b * length_c
        + a.dot(b) * length_c
        + b.dot(c) * length_a
        + c.dot(a) * length_b;
    2.0 * determinant.atan2(denominator)
}

impl FarField {
    fn of(triangles: &[[Vec3; 3]]) -> Self {
        let mut area_total = 0.0;
        let mut weighted_centroid = DVec3::ZERO;
        for triangle in triangles {
            let [a, b, c] = triangle.map(|corner| corner.as_dvec3());
            let area = 0.5 * (b - a).cross(c - a).length();
            area_total += area;
            weighted_centroid += area * (a + b + c) / 3.0;
        }
        let center = if area_total > 0.0 {
            weighted_centroid / area_total
        } else {
            triangles
                .iter()
                .map(|t| t.map(|corner| corner.as_dvec3()))
                .map(|[a, b, c]| a + b + c)
                .sum::<DVec3>()
                / (3.0 * triangles.len().max(1) as f64)
        };
        let mut far_field = FarField {
            center,
            radius_squared: 0.0,
            normal: DVec3::ZERO,
            first: DMat3::ZERO,
            second: [[0.0; 6]; 3],
        };
        for triangle in triangles {
            let [a, b, c] = triangle.map(|corner| corner.as_dvec3() - center);
            far_field.radius_squared = far_field
                .radius_squared
                .max(a.length_squared())
                .max(b.length_squared())
                .max(c.length_squared());
            let area_normal = 0.5 * (b - a).cross(c - a);
            let centroid = (a + b + c) / 3.0;
            far_field.normal += area_normal;
            // Row i of Σ a n ⊗ (c − centre) is n_i (c − centre); DMat3 is column-major.
            far_field.first += DMat3::from_cols(
                area_normal * centroid.x,
                area_normal * centroid.y,
                area_normal * centroid.z,
            );
            // ∫_t y yᵀ dA = (area / 12)(Σ_k y_k y_kᵀ + s sᵀ), s = Σ_k y_k, for y linear over the triangle.
            let sum = a + b + c;
            let moment = |p: usize, q: usize| {
                (a[p] * a[q] + b[p] * b[q] + c[p] * c[q] + sum[p] * sum[q]) / 12.0
            };
            let second = [
                moment(0, 0),
                moment(1, 1),
                moment(2, 2),
                moment(0, 1),
                moment(0, 2),
                moment(1, 2),
            ];
            for (component, slot) in far_field.second.iter_mut().enumerate() {
                for (entry, value) in slot.iter_mut().zip(second) {
                    *entry += area_normal[component] * value;
                }
            }
        }
        far_field
    }

    /// Σ_t Ω_t for the node's triangles seen from q, with `offset` = centre − q: the Taylor expansion
    /// of ∫ (x − q)·n / |x − q|³ dA about the centre to second order (Barill et al. 2018).
    fn solid_angle(&self, offset: DVec3) -> f64 {
        let distance_squared = offset.length_squared();
        let inverse_cube = 1.0 / (distance_squared * distance_squared.sqrt());
        let inverse_fifth = inverse_cube / distance_squared;
        let inverse_seventh = inverse_fifth / distance_squared;

        let order_zero = offset.dot(self.normal) * inverse_cube;

        // ∂F_i/∂r_j = δ_ij/|r|³ − 3 r_i r_j/|r|⁵ contracted with the first moment.
        let trace = self.first.x_axis.x + self.first.y_axis.y + self.first.z_axis.z;
        let order_one =
            trace * inverse_cube - 3.0 * offset.dot(self.first * offset) * inverse_fifth;

        // ∂²F_i/∂r_j∂r_k = −3(δ_ij r_k + δ_ik r_j + δ_jk r_i)/|r|⁵ + 15 r_i r_j r_k/|r|⁷ contracted with
        // the symmetric second moments D_i.
        let mut mixed = 0.0;
        let mut traced = 0.0;
        let mut cubic = 0.0;
        for (component, d) in self.second.iter().enumerate() {
            let [xx, yy, zz, xy, xz, yz] = *d;
            let d_times_offset = DVec3::new(
                xx * offset.x + xy * offset.y + xz * offset.z,
                xy * offset.x + yy * offset.y + yz * offset.z,
                xz * offset.x + yz * offset.y + zz * offset.z,
            );
            mixed += d_times_offset[component];
            traced += offset[component] * (xx + yy + zz);
            cubic += offset[component] * offset.dot(d_times_offset);
        }
        let order_two =
            0.5 * (-3.0 * (2.0 * mixed + traced) * inverse_fifth + 15.0 * cubic * inverse_seventh);

        order_zero + order_one + order_two
    }
}
