//! From a scene to particles: objects sampled on a lattice at particle_spacing, colliders
//! sampled as boundary particles, initial temperatures and velocities.

use std::path::PathBuf;

use glam::{Affine3A, EulerRot, Quat, Vec3};
use rayon::prelude::*;

use crate::mesh::{self, LatticeSample, Primitive, TriMesh, WindingNumber};
use crate::scene::{AxisSpec, ColliderSpec, ObjectSpec, PrimitiveSpec, Scene, TemperatureSpec};

use super::SimError;
use super::kernel::Kernel;
use super::neighbours::{NeighbourLists, SpatialGrid, find_neighbours};
use super::no_slip::WallSurface;
use super::particles::Boundary;

/// The solid an object is sampled from, in its own coordinates.
enum Solid {
    /// `orientation` is −1 for a mesh whose triangles face inward overall (negative signed volume).
    Mesh { mesh: TriMesh, winding: Box<WindingNumber>, orientation: f64 },
    Primitive(Primitive),
}

impl Solid {
    /// A mesh solid, its shells oriented consistently first ([`TriMesh::orient_shells`]); also returns
    /// how many triangles that flipped.
    fn of_mesh(mut mesh: TriMesh) -> (Self, usize) {
        let reoriented = mesh.orient_shells();
        let orientation = if mesh.signed_volume() < 0.0 { -1.0 } else { 1.0 };
        let winding = Box::new(WindingNumber::new(&mesh));
        (Solid::Mesh { mesh, winding, orientation }, reoriented)
    }

    fn inside(&self, local: Vec3) -> f64 {
        match self {
            Solid::Mesh { winding, orientation, .. } => orientation * winding.at(local),
            Solid::Primitive(p) => {
                if p.contains(local) {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

/// Where an object is: its solid's inside test in world coordinates, for the objects after it.
pub struct ObjectRegion {
    solid: Solid,
    inverse: Affine3A,
    bounds: (Vec3, Vec3),
}

impl ObjectRegion {
    /// Whether the world point `p` is inside the object (winding number or primitive test).
    pub fn contains(&self, p: Vec3) -> bool {
        p.cmpge(self.bounds.0).all() && p.cmple(self.bounds.1).all() && self.solid.inside(self.inverse.transform_point3(p)) > 0.5
    }
}

/// One object after sampling.
pub struct SampledObject {
    /// Particle positions, m.
    pub positions: Vec<Vec3>,
    /// Initial temperatures (empty when the scene has no temperature field).
    pub temperatures: Vec<f64>,
    /// Lattice points whose inside test was undecidable (an open mesh), and points tested.
    pub ambiguous: usize,
    /// Lattice points tested.
    pub tested: usize,
    /// Boundary edges of the mesh (0 for closed meshes and primitives).
    pub open_edges: usize,
    /// Triangles flipped to agree with the rest of their shell ([`TriMesh::orient_shells`]).
    pub reoriented: usize,
    /// The object's solid, for the objects after it.
    pub region: ObjectRegion,
    /// The lower corner of the lattice it was sampled on (later objects share it).
    pub lattice_corner: Vec3,
}

pub(crate) fn primitive_of(spec: &PrimitiveSpec) -> Primitive {
    let v = |a: [f64; 3]| Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32);
    match spec {
        PrimitiveSpec::Box { min, max } => Primitive::Box { min: v(*min), max: v(*max) },
        PrimitiveSpec::Sphere { center, radius } => Primitive::Sphere { center: v(*center), radius: *radius as f32 },
        PrimitiveSpec::Cylinder { base, axis, radius, height } => Primitive::Cylinder {
            base: v(*base),
            axis: match axis {
                AxisSpec::X => mesh::Axis::X,
                AxisSpec::Y => mesh::Axis::Y,
                AxisSpec::Z => mesh::Axis::Z,
            },
            radius: *radius as f32,
            height: *height as f32,
        },
    }
}

fn vec3(a: [f64; 3]) -> Vec3 {
    Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32)
}

/// Bounds of `points` mapped by `transform`.
fn transformed_bounds(points: impl Iterator<Item = Vec3>, transform: &Affine3A) -> (Vec3, Vec3) {
    points.fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(lo, hi), p| {
        let q = transform.transform_point3(p);
        (lo.min(q), hi.max(q))
    })
}

fn box_corners((lo, hi): (Vec3, Vec3)) -> impl Iterator<Item = Vec3> {
    (0..8).map(move |k| Vec3::new(if k & 1 == 0 { lo.x } else { hi.x }, if k & 2 == 0 { lo.y } else { hi.y }, if k & 4 == 0 { lo.z } else { hi.z }))
}

/// The object's local-to-world transform: rotate (X, then Y, then Z) about the origin; with
/// `fit_size`, scale uniformly so the largest extent is fit_size and move the bottom centre of
/// the bounds to the origin; then translate.
fn object_transform(object: &ObjectSpec, local_bounds_points: &dyn Fn(&Affine3A) -> (Vec3, Vec3)) -> Affine3A {
    let r = object.rotate_deg.map(|d| (d as f32).to_radians());
    let rotation = Affine3A::from_quat(Quat::from_euler(EulerRot::ZYX, r[2], r[1], r[0]));
    let fitted = match object.fit_size {
        Some(size) => {
            let (lo, hi) = local_bounds_points(&rotation);
            let extent = (hi - lo).max_element().max(f32::MIN_POSITIVE);
            let scale = size as f32 / extent;
            let bottom_centre = Vec3::new(0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), lo.z);
            Affine3A::from_scale(Vec3::splat(scale)) * Affine3A::from_translation(-bottom_centre) * rotation
        }
        None => rotation,
    };
    Affine3A::from_translation(vec3(object.translate)) * fitted
}

/// Loads the mesh of an object, or builds its primitive, and samples it.
///
/// The first object's lattice starts at its own lower corner (its points at corner + (i + ½) ·
/// spacing); later objects pass that corner as `shared_corner` and are sampled on the same
/// lattice, so two objects that touch meet at one spacing as the particles inside one object do,
/// whatever their sizes (with a lattice per object they met at anything from none to a spacing,
/// and the start was a collision).
pub fn sample_object(
    scene: &Scene,
    object: &ObjectSpec,
    ambient: f64,
    with_temperature: bool,
    preloaded: Option<TriMesh>,
    shared_corner: Option<Vec3>,
) -> Result<SampledObject, SimError> {
    let spacing = scene.scene.particle_spacing as f32;
    let (solid, reoriented) = match (&object.primitive, &object.mesh, preloaded) {
        (_, _, Some(mesh)) => Solid::of_mesh(mesh),
        (Some(p), _, None) => (Solid::Primitive(primitive_of(p)), 0),
        (None, Some(path), None) => Solid::of_mesh(mesh::load(&scene.source.resolve(path))?),
        (None, None, None) => unreachable!("validated: an object has a mesh or a primitive"),
    };
    let bounds_under = |transform: &Affine3A| match &solid {
        Solid::Mesh { mesh, .. } => transformed_bounds(mesh.vertices.iter().copied(), transform),
        Solid::Primitive(p) => transformed_bounds(box_corners(p.bounds()), transform),
    };
    let transform = object_transform(object, &bounds_under);
    let world_bounds = bounds_under(&transform);
    let estimate = f64::from((world_bounds.1 - world_bounds.0).x) * f64::from((world_bounds.1 - world_bounds.0).y)
        * f64::from((world_bounds.1 - world_bounds.0).z)
        / f64::from(spacing).powi(3);
    let methods = super::memory::Methods::of_scene(scene);
    let per_particle = super::memory::MemoryEstimate::new(&methods, 1, 0, 0.0, 2.0 * spacing, spacing).heap_bytes();
    let bytes = estimate * per_particle;
    if bytes > super::memory::MAX_ESTIMATED_BYTES {
        return Err(SimError::TooManyParticles { object: object.name.clone(), estimate, bytes, limit_bytes: super::memory::MAX_ESTIMATED_BYTES });
    }
    check_precision(scene, object, world_bounds)?;
    let inverse = transform.inverse();
    let lattice_bounds = match shared_corner {
        Some(corner) => (corner_on_lattice(corner, world_bounds.0, spacing), world_bounds.1),
        None => world_bounds,
    };
    let LatticeSample { positions, ambiguous, tested } =
        mesh::sample_lattice(lattice_bounds, spacing, |p| solid.inside(inverse.transform_point3(p)));
    if positions.is_empty() {
        return Err(SimError::NothingInside { object: object.name.clone(), particle_spacing: scene.scene.particle_spacing });
    }
    let open_edges = match &solid {
        Solid::Mesh { mesh, .. } => mesh.topology().boundary_edges,
        Solid::Primitive(_) => 0,
    };
    let temperatures = if with_temperature {
        initial_temperatures(object, &solid, &positions, &inverse, ambient)?
    } else {
        Vec::new()
    };
    let region = ObjectRegion { solid, inverse, bounds: world_bounds };
    Ok(SampledObject { positions, temperatures, ambiguous, tested, open_edges, reoriented, region, lattice_corner: lattice_bounds.0 })
}

/// The corner at or below `lower` on the lattice whose corner is `corner`:
/// corner + ⌊(lower − corner)/spacing⌋ · spacing on each axis.
fn corner_on_lattice(corner: Vec3, lower: Vec3, spacing: f32) -> Vec3 {
    let spacing = f64::from(spacing);
    let snap = |c: f32, x: f32| (f64::from(c) + ((f64::from(x) - f64::from(c)) / spacing).floor() * spacing) as f32;
    Vec3::new(snap(corner.x, lower.x), snap(corner.y, lower.y), snap(corner.z, lower.z))
}

/// Particles of an object left out because they started where something else already is.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Covered {
    /// Inside an earlier object (earlier objects keep the space they share with later ones).
    pub by_objects: usize,
    /// Inside a collider's solid: below a ground plane, outside a container box, inside a solid box, or
    /// inside a closed collider mesh.
    pub by_colliders: usize,
}

/// Removes the particles of `sampled` (the object `object`, after `earlier`) that start inside an earlier
/// object or inside a collider, so that no two particles start on top of each other and none starts
/// inside a wall (from where the boundary would fling it out). An object left with no particle is an
/// error naming it and what covers it.
pub fn remove_covered(
    sampled: &mut SampledObject,
    object: &ObjectSpec,
    earlier: &[(&ObjectSpec, &ObjectRegion)],
    colliders: &[ColliderRegion],
) -> Result<Covered, SimError> {
    let mut covered = Covered::default();
    let mut first_cover: Option<String> = None;
    let mut keep = Vec::with_capacity(sampled.positions.len());
    for &p in &sampled.positions {
        let by_object = earlier.iter().find(|(_, region)| region.contains(p));
        let by_collider = colliders.iter().position(|collider| collider.contains(p));
        match (by_object, by_collider) {
            (Some((spec, _)), _) => {
                covered.by_objects += 1;
                first_cover.get_or_insert_with(|| format!("[[object]] {:?}", spec.name));
            }
            (None, Some(index)) => {
                covered.by_colliders += 1;
                first_cover.get_or_insert_with(|| format!("[[collider]] #{}", index + 1));
            }
            (None, None) => {}
        }
        keep.push(by_object.is_none() && by_collider.is_none());
    }
    if let Some(by) = first_cover.filter(|_| keep.iter().all(|&k| !k)) {
        return Err(SimError::Covered { object: object.name.clone(), by });
    }
    let mut kept = keep.iter();
    sampled.positions.retain(|_| *kept.next().unwrap_or(&true));
    if !sampled.temperatures.is_empty() {
        let mut kept = keep.iter();
        sampled.temperatures.retain(|_| *kept.next().unwrap_or(&true));
    }
    Ok(covered)
}

/// A collider's solid, for [`remove_covered`]; a mesh collider also carries its mesh for sampling.
pub enum ColliderRegion {
    /// Below `height`.
    Ground { height: f32 },
    /// A container: everything outside the box.
    Container { min: Vec3, max: Vec3 },
    /// A solid block.
    Block { min: Vec3, max: Vec3 },
    /// A mesh; `inside` is its winding number (with the orientation sign) when the mesh is closed.
    Mesh { mesh: TriMesh, inside: Option<(Box<WindingNumber>, f64)> },
}

impl ColliderRegion {
    /// Whether the world point `p` lies inside the collider's solid.
    pub fn contains(&self, p: Vec3) -> bool {
        match self {
            ColliderRegion::Ground { height } => p.z < *height,
            ColliderRegion::Container { min, max } => !(p.cmpge(*min).all() && p.cmple(*max).all()),
            ColliderRegion::Block { min, max } => p.cmpgt(*min).all() && p.cmplt(*max).all(),
            ColliderRegion::Mesh { inside, .. } => inside.as_ref().is_some_and(|(winding, orientation)| orientation * winding.at(p) > 0.5),
        }
    }
}

/// Loads every collider's geometry (mesh colliders once, for [`remove_covered`] and [`sample_colliders`]).
pub fn collider_regions(scene: &Scene) -> Result<Vec<ColliderRegion>, SimError> {
    scene
        .colliders
        .iter()
        .map(|collider| {
            Ok(if let Some(ground) = &collider.ground {
                ColliderRegion::Ground { height: ground.height as f32 }
            } else if let Some(walls) = &collider.box_walls {
                let (min, max) = (vec3(walls.min), vec3(walls.max));
                if walls.inside { ColliderRegion::Container { min, max } } else { ColliderRegion::Block { min, max } }
            } else {
                let path = collider.mesh.as_ref().expect("validated: a collider is a ground, a box or a mesh");
                let mut mesh = mesh::load(&scene.source.resolve(path))?;
                let inside = mesh.topology().is_closed().then(|| {
                    mesh.orient_shells();
                    let orientation = if mesh.signed_volume() < 0.0 { -1.0 } else { 1.0 };
                    (Box::new(WindingNumber::new(&mesh)), orientation)
                });
                ColliderRegion::Mesh { mesh, inside }
            })
        })
        .collect()
}

/// Positions are single precision: far from the origin the step between neighbouring f32 values grows
/// (0.0625 m at 10⁶ m), and rounding every position to it puts noise of about step / spacing into the SPH
/// density, which the density solve cannot remove below. An object whose farthest coordinate has a step
/// above `density_tolerance` × spacing is refused, naming it.
fn check_precision(scene: &Scene, object: &ObjectSpec, bounds: (Vec3, Vec3)) -> Result<(), SimError> {
    let farthest = bounds.0.abs().max(bounds.1.abs()).max_element();
    let step = f32::from_bits(farthest.to_bits() + 1) - farthest;
    let limit = scene.solver.density_tolerance * scene.scene.particle_spacing;
    if f64::from(step) > limit {
        return Err(SimError::Precision { object: object.name.clone(), coordinate: farthest, step, limit });
    }
    Ok(())
}

fn initial_temperatures(
    object: &ObjectSpec,
    solid: &Solid,
    positions: &[Vec3],
    inverse: &Affine3A,
    ambient: f64,
) -> Result<Vec<f64>, SimError> {
    Ok(match &object.temperature {
        None => vec![ambient; positions.len()],
        Some(TemperatureSpec::Uniform(t)) => vec![*t; positions.len()],
        Some(TemperatureSpec::Gradient { axis, from, to }) => {
            let k = axis.index();
            let (lo, hi) = positions.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| (lo.min(p[k]), hi.max(p[k])));
            let span = f64::from((hi - lo).max(f32::MIN_POSITIVE));
            positions.iter().map(|p| from + (to - from) * f64::from(p[k] - lo) / span).collect()
        }
        Some(TemperatureSpec::Vertex(_)) => {
            let Solid::Mesh { mesh, winding, .. } = solid else {
                unreachable!("validated: vertex temperatures need a mesh")
            };
            let Some(values) = mesh.vertex_values.as_ref() else {
                return Err(SimError::NoVertexTemperatures {
                    object: object.name.clone(),
                    mesh: mesh.source.clone().unwrap_or_else(|| PathBuf::from("<arrays>")),
                });
            };
            positions
                .par_iter()
                .map(|p| f64::from(winding.interpolate_vertex_values(inverse.transform_point3(*p), values)))
                .collect()
        }
    })
}

/// Where the fluid can reach: the objects' bounds grown by their largest extent on every side
/// (a melt spreads to a few times its height) plus two support radii.
pub fn reach_of(bounds: (Vec3, Vec3), support_radius: f32) -> (Vec3, Vec3) {
    let margin = (bounds.1 - bounds.0).max_element() + 2.0 * support_radius;
    (bounds.0 - Vec3::splat(margin), bounds.1 + Vec3::splat(margin))
}

/// Points of a rectangle grid at `spacing` spanning `[a, b]` on the two axes other than `normal`,
/// at coordinate `level` along `normal`.
fn plane_grid(lo: Vec3, hi: Vec3, normal: usize, level: f32, spacing: f32, out: &mut Vec<Vec3>) {
    let (u, v) = ((normal + 1) % 3, (normal + 2) % 3);
    let count = |a: f32, b: f32| ((b - a) / spacing).floor().max(0.0) as usize + 1;
    let (nu, nv) = (count(lo[u], hi[u]), count(lo[v], hi[v]));
    for iu in 0..nu {
        for iv in 0..nv {
            let mut p = Vec3::ZERO;
            p[normal] = level;
            p[u] = lo[u] + iu as f32 * spacing;
            p[v] = lo[v] + iv as f32 * spacing;
            out.push(p);
        }
    }
}

/// A collider's geometry for containing particles that got through its boundary layer.
#[derive(Debug, Clone, Copy)]
pub enum Containment {
    /// Keep z ≥ height.
    Ground { height: f32 },
    /// Keep particles inside the box.
    Inside { min: Vec3, max: Vec3 },
    /// Nothing to enforce beyond the boundary particles.
    None,
}

/// How far a collider's boundary layer sits behind its surface, in spacings: half a spacing for
/// ground planes and box walls, so that a lattice resting on them is at its natural distance (the
/// layer takes the place of the first missing lattice layer); none for meshes, sampled on their
/// surface.
pub fn wall_layer_depth(collider: &ColliderSpec) -> f32 {
    if collider.ground.is_some() || collider.box_walls.is_some() { 0.5 } else { 0.0 }
}

/// A collider's surface for the no-slip mirror of its boundary layer (which
/// [`wall_layer_depth`] puts behind it).
pub fn wall_surface(collider: &ColliderSpec) -> WallSurface {
    if let Some(ground) = &collider.ground {
        WallSurface::Ground { height: ground.height as f32 }
    } else if let Some(walls) = &collider.box_walls {
        WallSurface::Box { min: vec3(walls.min), max: vec3(walls.max), inside: walls.inside }
    } else {
        WallSurface::AtParticles
    }
}

/// Samples every collider as boundary particles at `spacing` and computes their Akinci volumes.
///
/// Ground planes span `reach` (see [`reach_of`]); box walls and ground planes sit
/// [`wall_layer_depth`] beyond the surface.
pub fn sample_colliders(
    scene: &Scene,
    colliders: &[ColliderSpec],
    regions: &[ColliderRegion],
    reach: (Vec3, Vec3),
    kernel: &Kernel,
) -> Result<(Boundary, Vec<Containment>), SimError> {
    let spacing = scene.scene.particle_spacing as f32;
    let mut boundary = Boundary::default();
    let mut containment = Vec::new();
    for (index, collider) in colliders.iter().enumerate() {
        let mut points = Vec::new();
        if let Some(ground) = &collider.ground {
            let level = ground.height as f32 - wall_layer_depth(collider) * spacing;
            plane_grid(reach.0, reach.1, 2, level, spacing, &mut points);
            containment.push(Containment::Ground { height: ground.height as f32 });
        } else if let Some(walls) = &collider.box_walls {
            let (lo, hi) = (vec3(walls.min), vec3(walls.max));
            let depth = wall_layer_depth(collider) * spacing;
            let offset = if walls.inside { depth } else { -depth };
            let (outer_lo, outer_hi) = (lo - Vec3::splat(offset), hi + Vec3::splat(offset));
            for axis in 0..3 {
                plane_grid(outer_lo, outer_hi, axis, outer_lo[axis], spacing, &mut points);
                plane_grid(outer_lo, outer_hi, axis, outer_hi[axis], spacing, &mut points);
            }
            dedup_points(&mut points, 0.25 * spacing);
            containment.push(if walls.inside { Containment::Inside { min: lo, max: hi } } else { Containment::None });
        } else if let Some(ColliderRegion::Mesh { mesh, .. }) = regions.get(index) {
            points = mesh.sample_surface(spacing);
            containment.push(Containment::None);
        }
        boundary.collider.extend(std::iter::repeat_n(index as u16, points.len()));
        boundary.position.extend(points);
    }
    boundary.volume = boundary_volumes(&boundary.position, kernel, spacing);
    Ok((boundary, containment))
}

fn dedup_points(points: &mut Vec<Vec3>, tolerance: f32) {
    let key = |p: &Vec3| {
        let q = (*p / tolerance).round();
        (q.x as i64, q.y as i64, q.z as i64)
    };
    let mut seen = std::collections::HashSet::new();
    points.retain(|p| seen.insert(key(p)));
}

/// Vᵦ = c / Σᵦ′ W(xᵦ − xᵦ′), self included (Akinci et al. 2012, eq. 4), with c chosen so that a
/// flat layer sampled at `particle_spacing` gets exactly the volume of a lattice particle: one
/// such layer then stands in for exactly the fluid layer missing below a resting lattice, whose
/// bottom particles sit at rest density (Akinci's c = 1 over-counts a single layer by ≈ 30 %
/// with the Wendland kernel at 2 spacings).
pub fn boundary_volumes(position: &[Vec3], kernel: &Kernel, particle_spacing: f32) -> Vec<f32> {
    let reach = (kernel.support_radius() / particle_spacing).ceil() as i32;
    let mut planar_sum = 0.0f32;
    for i in -reach..=reach {
        for j in -reach..=reach {
            planar_sum += kernel.value(particle_spacing * ((i * i + j * j) as f32).sqrt());
        }
    }
    let calibration = planar_sum / kernel.lattice_sum(particle_spacing);
    let mut grid = SpatialGrid::default();
    grid.build(position, kernel.support_radius());
    let mut lists = NeighbourLists::default();
    find_neighbours(position, Some(&grid), &grid, kernel.support_radius(), true, &super::domain::Periodicity::NONE, &mut lists);
    let self_weight = kernel.value(0.0);
    (0..position.len())
        .into_par_iter()
        .map(|b| {
            let sum: f32 = lists.of(b).iter().map(|&c| kernel.value((position[b] - position[c as usize]).length())).sum();
            calibration / (self_weight + sum)
        })
        .collect()
}
