//! The no-slip mirror of a collider's boundary particles (Morris, Fox & Zhu, J. Comput. Phys.
//! 136, 1997, §3): a boundary particle b at distance d_b behind the collider's surface carries
//! the velocity of fluid particle i (at d_i in front of it) mirrored through the surface,
//! v_b = −(d_b/d_i) vᵢ, so the viscous pair sees the relative velocity vᵢ (1 + d_b/d_i) and
//! the velocity extrapolates to zero on the surface itself, not on the boundary particles.
//!
//! d_i is the particle's own distance, pair by pair. A fixed factor for a first fluid layer
//! at its lattice height (half a spacing) misplaces the no-slip plane wherever that layer sits
//! lower: a Huppert current's bottom layer averages 0.36–0.45 spacing above its ground, and
//! with the fixed factor the current at 8 particles across spread 17 % too fast in r⁸.

use glam::Vec3;

/// A collider's surface, as far as its boundary layer's no-slip mirror needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WallSurface {
    /// Boundary particles sampled on the surface (meshes): d_b = 0, no mirror.
    AtParticles,
    /// The ground plane z = `height`, fluid above it.
    Ground {
        /// Height of the surface, m.
        height: f32,
    },
    /// The faces of the box [`min`, `max`], fluid inside it (`inside`) or outside it.
    Box {
        /// Lower corner, m.
        min: Vec3,
        /// Upper corner, m.
        max: Vec3,
        /// Whether the fluid is inside the box.
        inside: bool,
    },
}

/// A collider's no-slip mirror: its surface and the least fluid distance the mirror divides by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoSlipWall {
    /// The surface.
    pub surface: WallSurface,
    /// The least d_i, m: the distance at which containment holds particles off the surface.
    /// Nearer particles (only through a mesh or onto a box's outside, where nothing contains
    /// them) use it, which bounds the factor as Morris et al. bound theirs (β_max).
    pub nearest: f32,
}

impl NoSlipWall {
    /// The factor 1 + d_b/d_i on the viscous drag of the boundary particle at `boundary` on the
    /// fluid particle at `fluid` (both m; the boundary position as the pair sees it, periodic
    /// image included). For a box's edge or corner particle, d_b and d_i are distances to the
    /// edge line or the corner point: the mirror is the point reflection through it.
    #[inline]
    pub fn mirror_factor(&self, fluid: Vec3, boundary: Vec3) -> f32 {
        let (behind, in_front) = match self.surface {
            WallSurface::AtParticles => return 1.0,
            WallSurface::Ground { height } => ((height - boundary.z).max(0.0), fluid.z - height),
            WallSurface::Box { min, max, inside: true } => {
                let (mut behind, mut in_front) = (0.0f32, 0.0f32);
                for k in 0..3 {
                    let (below, above) = (min[k] - boundary[k], boundary[k] - max[k]);
                    if below > 0.0 {
                        behind += below * below;
                        in_front += (fluid[k] - min[k]).max(0.0).powi(2);
                    } else if above > 0.0 {
                        behind += above * above;
                        in_front += (max[k] - fluid[k]).max(0.0).powi(2);
                    }
                }
                (behind.sqrt(), in_front.sqrt())
            }
            WallSurface::Box { min, max, inside: false } => {
                let depth = (0..3).map(|k| (boundary[k] - min[k]).min(max[k] - boundary[k])).fold(f32::INFINITY, f32::min);
                let outside = (min - fluid).max(fluid - max).max(Vec3::ZERO);
                (depth.max(0.0), outside.length())
            }
        };
        1.0 + behind / in_front.max(self.nearest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPACING: f32 = 0.01;

    fn wall(surface: WallSurface) -> NoSlipWall {
        NoSlipWall { surface, nearest: 0.25 * SPACING }
    }

    /// The mirrored velocity −(d_b/d_i) vᵢ of a linear shear profile v = z vanishes on the
    /// plane: vᵢ (1 + d_b/d_i) = (d_i + d_b)/d_i · d_i is the profile's difference across
    /// d_i + d_b. The layer half a spacing under the ground and a particle 0.4 spacing above it
    /// give 1 + 0.5/0.4 = 2.25 to round-off.
    #[test]
    fn ground_mirror_extrapolates_to_the_surface() {
        let ground = wall(WallSurface::Ground { height: 0.1 });
        let factor = ground.mirror_factor(Vec3::new(0.3, 0.2, 0.1 + 0.4 * SPACING), Vec3::new(0.31, 0.2, 0.1 - 0.5 * SPACING));
        assert!((factor - 2.25).abs() < 1e-4, "factor {factor}");
        let close = ground.mirror_factor(Vec3::new(0.0, 0.0, 0.1 + 0.01 * SPACING), Vec3::new(0.0, 0.0, 0.1 - 0.5 * SPACING));
        assert!((close - 3.0).abs() < 1e-4, "closer than the containment gap: 1 + 0.5/0.25, got {close}");
    }

    /// A box's face particle mirrors through its face; an edge particle through the edge line:
    /// d_b = 0.5√2 spacing, d_i = |(0.3, 0.4)| spacing = 0.5 spacing, factor 1 + √2.
    #[test]
    fn box_mirrors_through_faces_and_edges() {
        let inside = wall(WallSurface::Box { min: Vec3::ZERO, max: Vec3::splat(0.1), inside: true });
        let face = inside.mirror_factor(Vec3::new(0.05, 0.3 * SPACING, 0.05), Vec3::new(0.05, -0.5 * SPACING, 0.05));
        assert!((face - (1.0 + 0.5 / 0.3)).abs() < 1e-4, "face {face}");
        let edge = inside.mirror_factor(Vec3::new(0.3 * SPACING, 0.4 * SPACING, 0.05), Vec3::new(-0.5 * SPACING, -0.5 * SPACING, 0.05));
        assert!((edge - (1.0 + 2f32.sqrt())).abs() < 1e-4, "edge {edge}");
        let outside = wall(WallSurface::Box { min: Vec3::ZERO, max: Vec3::splat(0.1), inside: false });
        let out = outside.mirror_factor(Vec3::new(0.05, 0.1 + 0.5 * SPACING, 0.05), Vec3::new(0.05, 0.1 - 0.5 * SPACING, 0.05));
        assert!((out - 2.0).abs() < 1e-4, "outside face {out}");
        let mesh = wall(WallSurface::AtParticles);
        assert_eq!(mesh.mirror_factor(Vec3::ZERO, Vec3::X), 1.0);
    }
}
