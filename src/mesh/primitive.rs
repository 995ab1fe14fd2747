//! Analytic solids a scene can name instead of a mesh (DESIGN.md §4, `primitive = { … }`).

use std::f64::consts::PI;

use glam::Vec3;

/// A coordinate axis, e.g. a cylinder's direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    /// The x axis.
    X,
    /// The y axis.
    Y,
    /// The z axis (up in viscomelt scenes).
    Z,
}

impl Axis {
    /// Index of the axis in a vector: 0, 1 or 2.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

/// An analytic solid, sampled by [`super::sample_primitive`] with an exact inside test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Primitive {
    /// Axis-aligned box between two corners.
    Box {
        /// Lowest corner.
        min: Vec3,
        /// Highest corner.
        max: Vec3,
    },
    /// Ball.
    Sphere {
        /// Centre.
        center: Vec3,
        /// Radius.
        radius: f32,
    },
    /// Solid circular cylinder along a coordinate axis, from `base` (centre of its bottom disc) to
    /// `base + height · axis`.
    Cylinder {
        /// Centre of the bottom disc.
        base: Vec3,
        /// Direction of the cylinder's axis.
        axis: Axis,
        /// Radius of the discs.
        radius: f32,
        /// Length along `axis`; the solid is empty when it is not positive.
        height: f32,
    },
}

impl Primitive {
    /// True when `point` lies in the closed solid (boundary included).
    pub fn contains(&self, point: Vec3) -> bool {
        match *self {
            Primitive::Box { min, max } => point.cmpge(min).all() && point.cmple(max).all(),
            Primitive::Sphere { center, radius } => {
                (point - center).length_squared() <= radius * radius
            }
            Primitive::Cylinder {
                base,
                axis,
                radius,
                height,
            } => {
                let along = axis.index();
                let offset = point - base;
                let height_above = offset[along];
                let mut radial = offset;
                radial[along] = 0.0;
                (0.0..=height).contains(&height_above) && radial.length_squared() <= radius * radius
            }
        }
    }

    /// Axis-aligned bounds `(min, max)` of the solid.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        match *self {
            Primitive::Box { min, max } => (min, max),
            Primitive::Sphere { center, radius } => {
                (center - Vec3::splat(radius), center + Vec3::splat(radius))
            }
            Primitive::Cylinder {
                base,
                axis,
                radius,
                height,
            } => {
                let mut min = base - Vec3::splat(radius);
                let mut max = base + Vec3::splat(radius);
                let along = axis.index();
                min[along] = base[along];
                max[along] = base[along] + height;
                (min, max)
            }
        }
    }

    /// Exact volume in f64 (zero for an inverted box or a non-positive height).
    pub fn volume(&self) -> f64 {
        match *self {
            Primitive::Box { min, max } => {
                let extent = (max - min).max(Vec3::ZERO).as_dvec3();
                extent.x * extent.y * extent.z
            }
            Primitive::Sphere { center: _, radius } => {
                let radius = f64::from(radius);
                4.0 / 3.0 * PI * radius * radius * radius
            }
            Primitive::Cylinder { radius, height, .. } => {
                let radius = f64::from(radius);
                PI * radius * radius * f64::from(height).max(0.0)
            }
        }
    }
}
