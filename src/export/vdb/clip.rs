//! The scene's colliders as signed distances, to clip the level set where the melt meets them.
//!
//! The union of spheres reaches about a particle radius beyond the outer particles, so against a
//! collider the surface would sit inside it (a quarter spacing under the ground after the
//! erosion). The melt's surface there is the collider's: the level set becomes the difference
//! φ ← max(φ, −ψ) with ψ the collider's signed distance (negative inside the collider's solid), so
//! where the melt touches a collider its surface lies on the collider's surface.
//!
//! The difference is taken twice: while the band is rasterised (so the filter smooths the clipped
//! shape), and once more on the finished level set ([`Colliders::clip`]), because the filter's and the
//! erosion's renormalisation passes move values near the kink where the melt meets the collider
//! (measured down to 1.3 % of a voxel under the ground on a slumping block without the second pass).
//!
//! Covered: ground planes (ψ = z − height), box containers (`inside = true`: the solid is
//! everything outside the box, ψ = −(signed distance to the box)), solid boxes (`inside = false`,
//! ψ = signed distance to the box), and mesh colliders (ψ = ± the distance to the nearest triangle,
//! negative where the generalized winding number exceeds ½; evaluated only for voxels within the
//! band of the mesh's bounding box).

use glam::Vec3;

use crate::mesh::{TriMesh, WindingNumber};
use crate::scene::{ColliderSpec, Scene};

/// One collider's solid.
#[derive(Debug)]
pub enum ColliderSolid {
    /// Everything below z = height.
    Ground {
        /// m.
        height: f32,
    },
    /// Everything outside the box (a container).
    Outside {
        /// Lower corner, m.
        min: Vec3,
        /// Upper corner, m.
        max: Vec3,
    },
    /// The box itself.
    Inside {
        /// Lower corner, m.
        min: Vec3,
        /// Upper corner, m.
        max: Vec3,
    },
    /// A closed mesh.
    Mesh {
        /// The inside test and the closest-point queries.
        winding: Box<WindingNumber>,
        /// Bounds of the mesh, m.
        min: Vec3,
        /// Bounds of the mesh, m.
        max: Vec3,
    },
}

/// Signed distance to the box [min, max] (negative inside).
fn box_distance(p: Vec3, min: Vec3, max: Vec3) -> f32 {
    let centre = 0.5 * (min + max);
    let half = 0.5 * (max - min);
    let q = (p - centre).abs() - half;
    q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
}

impl ColliderSolid {
    /// ψ at `p`, m; `None` where the solid is farther than `reach` (it cannot clip there).
    pub fn signed_distance(&self, p: Vec3, reach: f32) -> Option<f32> {
        let psi = match self {
            ColliderSolid::Ground { height } => p.z - height,
            ColliderSolid::Outside { min, max } => -box_distance(p, *min, *max),
            ColliderSolid::Inside { min, max } => box_distance(p, *min, *max),
            ColliderSolid::Mesh { winding, min, max } => {
                if box_distance(p, *min, *max) > reach {
                    return None;
                }
                let distance = winding.closest_point(p).distance;
                if distance > reach {
                    return None;
                }
                if winding.at(p) > 0.5 { -distance } else { distance }
            }
        };
        (psi < reach).then_some(psi)
    }
}

/// Every collider of a scene.
#[derive(Debug, Default)]
pub struct Colliders {
    solids: Vec<ColliderSolid>,
}

impl Colliders {
    /// The solids of `colliders`; a mesh collider's file is read with `load`, which resolves it
    /// against the scene's directory.
    pub fn new(colliders: &[ColliderSpec], load: impl Fn(&std::path::Path) -> Result<TriMesh, crate::mesh::MeshError>) -> Result<Self, crate::mesh::MeshError> {
        let mut solids = Vec::new();
        for collider in colliders {
            if let Some(ground) = &collider.ground {
                solids.push(ColliderSolid::Ground { height: ground.height as f32 });
            } else if let Some(walls) = &collider.box_walls {
                let (min, max) = (Vec3::from_array(walls.min.map(|v| v as f32)), Vec3::from_array(walls.max.map(|v| v as f32)));
                solids.push(if walls.inside { ColliderSolid::Outside { min, max } } else { ColliderSolid::Inside { min, max } });
            } else if let Some(path) = &collider.mesh {
                let mesh = load(path)?;
                let (min, max) = mesh.bounds();
                solids.push(ColliderSolid::Mesh { winding: Box::new(WindingNumber::new(&mesh)), min, max });
            }
        }
        Ok(Self { solids })
    }

    /// The colliders of `scene`.
    pub fn for_scene(scene: &Scene) -> Result<Self, crate::mesh::MeshError> {
        Self::new(&scene.colliders, |path| crate::mesh::load(&scene.source.resolve(path)))
    }

    /// Whether there is nothing to clip against.
    pub fn is_empty(&self) -> bool {
        self.solids.is_empty()
    }

    /// The largest −ψ over the colliders at `p` (m), the least value the level set may take
    /// there; `None` where every collider is farther than `reach`.
    pub fn lower_bound(&self, p: Vec3, reach: f32) -> Option<f32> {
        self.solids.iter().filter_map(|solid| solid.signed_distance(p, reach)).map(|psi| -psi).reduce(f32::max)
    }
}

impl Colliders {
    /// φ ← max(φ, −ψ) on every leaf of `level_set` within the band of a collider, `half_width`
    /// (m) the band's half width; leaves farther from every collider are not touched.
    pub fn clip(&self, level_set: &mut viscomelt_openvdb::LevelSet, half_width: f32) -> Result<(), viscomelt_openvdb::OpenVdbError> {
        use rayon::prelude::*;
        if self.is_empty() {
            return Ok(());
        }
        let voxel = level_set.voxel_size() as f32;
        // A leaf's voxel centres lie within √3 × 3.5 voxels of its middle; ψ is 1-Lipschitz.
        let leaf_reach = 3f32.sqrt() * 3.5 * voxel + half_width;
        let origins = level_set.leaf_origins()?;
        let near: Vec<([i32; 3], [f32; 512])> = origins
            .par_iter()
            .filter_map(|&origin| {
                let corner = Vec3::new(origin[0] as f32, origin[1] as f32, origin[2] as f32);
                self.lower_bound((corner + Vec3::splat(3.5)) * voxel, leaf_reach)?;
                let mut bounds = [f32::NEG_INFINITY; 512];
                for (n, bound) in bounds.iter_mut().enumerate() {
                    let offset = Vec3::new((n >> 6) as f32, ((n >> 3) & 7) as f32, (n & 7) as f32);
                    if let Some(b) = self.lower_bound((corner + offset) * voxel, half_width) {
                        *bound = b;
                    }
                }
                Some((origin, bounds))
            })
            .collect();
        let (origins, bounds): (Vec<[i32; 3]>, Vec<[f32; 512]>) = near.into_iter().unzip();
        level_set.raise(&origins, &bounds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_and_ground_distances_are_signed_distances() {
        let (min, max) = (Vec3::ZERO, Vec3::new(1.0, 2.0, 3.0));
        assert!((box_distance(Vec3::new(0.5, 1.0, 1.0), min, max) + 0.5).abs() < 1e-6);
        assert!((box_distance(Vec3::new(2.0, 1.0, 1.5), min, max) - 1.0).abs() < 1e-6);
        assert!((box_distance(Vec3::new(2.0, 3.0, 1.5), min, max) - 2f32.sqrt()).abs() < 1e-6);
        let ground = ColliderSolid::Ground { height: 0.25 };
        assert!((ground.signed_distance(Vec3::new(9.0, -3.0, 0.2), 1.0).unwrap() + 0.05).abs() < 1e-6);
        assert_eq!(ground.signed_distance(Vec3::new(0.0, 0.0, 2.0), 1.0), None);
        let container = ColliderSolid::Outside { min, max };
        // Inside the container, 0.25 from the nearest wall: 0.25 outside the walls' solid.
        assert!((container.signed_distance(Vec3::new(0.25, 1.0, 1.5), 1.0).unwrap() - 0.25).abs() < 1e-6);
        assert!((container.signed_distance(Vec3::new(-0.1, 1.0, 1.5), 1.0).unwrap() + 0.1).abs() < 1e-6);
    }
}
