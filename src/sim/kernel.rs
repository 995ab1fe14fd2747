//! SPH smoothing kernels in 3-D, parameterised by their support radius (the distance at which
//! they vanish), which is 2 × particle_spacing throughout the solver.

use std::ops::{Add, Div, Mul, Sub};

use glam::{Vec3, Vec4};

use crate::scene::KernelKind;

/// A kernel with its support radius and normalisation precomputed.
#[derive(Debug, Clone, Copy)]
pub struct Kernel {
    kind: KernelKind,
    support_radius: f32,
    normalisation: f32,
}

impl Kernel {
    /// A kernel of `kind` that vanishes at `support_radius` (m).
    pub fn new(kind: KernelKind, support_radius: f32) -> Self {
        let volume = support_radius.powi(3);
        let normalisation = match kind {
            // Wendland C2 in 3-D (Dehnen & Aly 2012, table 1): 21 / (2π H³).
            KernelKind::Wendland => 21.0 / (2.0 * std::f32::consts::PI * volume),
            // Cubic B-spline with support H = 2h (Monaghan 1992): 8 / (π H³).
            KernelKind::Cubic => 8.0 / (std::f32::consts::PI * volume),
        };
        Self { kind, support_radius, normalisation }
    }

    /// Distance at which the kernel and its gradient vanish, m.
    pub fn support_radius(&self) -> f32 {
        self.support_radius
    }

    /// W(r), 1/m³.
    #[inline]
    pub fn value(&self, distance: f32) -> f32 {
        let q = distance / self.support_radius;
        if q >= 1.0 {
            return 0.0;
        }
        let shape = match self.kind {
            KernelKind::Wendland => wendland_value(q),
            KernelKind::Cubic if q <= 0.5 => cubic_inner_value(q),
            KernelKind::Cubic => cubic_outer_value(q),
        };
        self.normalisation * shape
    }

    /// dW/dr, 1/m⁴ (≤ 0).
    #[inline]
    pub fn derivative(&self, distance: f32) -> f32 {
        let q = distance / self.support_radius;
        if q >= 1.0 {
            return 0.0;
        }
        let shape = match self.kind {
            KernelKind::Wendland => wendland_slope(q),
            KernelKind::Cubic if q <= 0.5 => cubic_inner_slope(q),
            KernelKind::Cubic => cubic_outer_slope(q),
        };
        self.normalisation * shape / self.support_radius
    }

    /// [`Kernel::value`] at four distances (lanes), each lane the same value as the scalar one.
    #[inline]
    pub fn values(&self, distance: Vec4) -> Vec4 {
        let q = distance / Vec4::splat(self.support_radius);
        let shape = match self.kind {
            KernelKind::Wendland => wendland_value(q),
            KernelKind::Cubic => Vec4::select(q.cmple(Vec4::splat(0.5)), cubic_inner_value(q), cubic_outer_value(q)),
        };
        Vec4::select(q.cmpge(Vec4::ONE), Vec4::ZERO, Vec4::splat(self.normalisation) * shape)
    }

    /// [`Kernel::derivative`] at four distances (lanes), each lane the same value as the scalar one.
    #[inline]
    pub fn derivatives(&self, distance: Vec4) -> Vec4 {
        let q = distance / Vec4::splat(self.support_radius);
        let shape = match self.kind {
            KernelKind::Wendland => wendland_slope(q),
            KernelKind::Cubic => Vec4::select(q.cmple(Vec4::splat(0.5)), cubic_inner_slope(q), cubic_outer_slope(q)),
        };
        let slope = Vec4::splat(self.normalisation) * shape / Vec4::splat(self.support_radius);
        Vec4::select(q.cmpge(Vec4::ONE), Vec4::ZERO, slope)
    }

    /// ∇ᵢW(xᵢ − xⱼ) for `offset` = xᵢ − xⱼ at `distance` = |offset|; zero at zero distance.
    #[inline]
    pub fn gradient(&self, offset: Vec3, distance: f32) -> Vec3 {
        if distance <= f32::EPSILON * self.support_radius {
            return Vec3::ZERO;
        }
        offset * (self.derivative(distance) / distance)
    }

    /// [`Kernel::gradient`] of four offsets, given as their x, y and z components in four lanes,
    /// at their distances: each lane the same vector as the scalar one.
    #[inline]
    pub fn gradients(&self, offset: [Vec4; 3], distance: Vec4) -> [Vec4; 3] {
        let factor = self.derivatives(distance) / distance;
        let at_zero = distance.cmple(Vec4::splat(f32::EPSILON * self.support_radius));
        offset.map(|component| Vec4::select(at_zero, Vec4::ZERO, component * factor))
    }

    /// Σ over the offsets of a full cubic lattice of `particle_spacing` within the support (the
    /// origin included) of `term(offset)`, in f64.
    fn sum_over_lattice(&self, particle_spacing: f32, term: impl Fn(Vec3) -> f64) -> f64 {
        let reach = (self.support_radius / particle_spacing).ceil() as i32;
        let mut sum = 0.0f64;
        for i in -reach..=reach {
            for j in -reach..=reach {
                for k in -reach..=reach {
                    sum += term(Vec3::new(i as f32, j as f32, k as f32) * particle_spacing);
                }
            }
        }
        sum
    }

    /// The kernel sum Σⱼ W(xᵢ − xⱼ) over a full cubic lattice of `particle_spacing`, self
    /// included: 1 / (the volume a lattice particle represents). Masses use it so that the
    /// interior of a freshly sampled object is exactly at rest density.
    pub fn lattice_sum(&self, particle_spacing: f32) -> f32 {
        self.sum_over_lattice(particle_spacing, |offset| f64::from(self.value(offset.length()))) as f32
    }

    /// The response c of the pair Laplacian 2 Σⱼ Vⱼ F(rᵢⱼ) (fⱼ − fᵢ), F = −r W′(r)/(r² + ε)
    /// (Brookshaw 1985; Cleary & Monaghan 1999; Morris et al. 1997), to f = z² on the full rest
    /// lattice of `particle_spacing` with the lattice volume 1/[`Self::lattice_sum`]: the
    /// operator gives c ∇²f instead of ∇²f (c = 0.943 Wendland, 1.013 cubic at a support of 2
    /// spacings, ε = 0.01 spacing²). Second moments of a cubic lattice are isotropic, so the same
    /// c holds for every direction and every quadratic field, and dividing by it makes the pair
    /// Laplacian exact there. `regularisation` is ε, m².
    pub fn pair_laplacian_lattice_response(&self, particle_spacing: f32, regularisation: f32) -> f32 {
        let volume = 1.0 / f64::from(self.lattice_sum(particle_spacing));
        let sum = self.sum_over_lattice(particle_spacing, |offset| {
            let distance_squared = offset.length_squared();
            if distance_squared == 0.0 {
                return 0.0;
            }
            let distance = distance_squared.sqrt();
            let shape = -f64::from(self.derivative(distance)) * f64::from(distance) / f64::from(distance_squared + regularisation);
            shape * f64::from(offset.z * offset.z)
        });
        (volume * sum) as f32
    }
}

/// A distance or four (SIMD lanes): the kernels' polynomials, and the pair formulas built on them
/// (the conduction shape, the viscous pair weight), are written once for both, so the lanes give
/// the scalar values bit for bit (the same operations in the same order).
pub(crate) trait Lanes: Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self> {
    fn splat(value: f32) -> Self;
}

impl Lanes for f32 {
    #[inline]
    fn splat(value: f32) -> Self {
        value
    }
}

impl Lanes for Vec4 {
    #[inline]
    fn splat(value: f32) -> Self {
        Vec4::splat(value)
    }
}

/// Wendland C2 shape (1 − q)⁴ (1 + 4q), q = r/H < 1.
#[inline]
fn wendland_value<T: Lanes>(q: T) -> T {
    let t = T::splat(1.0) - q;
    t * t * t * t * (T::splat(1.0) + T::splat(4.0) * q)
}

/// d/dq of [`wendland_value`]: −20 q (1 − q)³.
#[inline]
fn wendland_slope<T: Lanes>(q: T) -> T {
    let t = T::splat(1.0) - q;
    T::splat(-20.0) * q * t * t * t
}

/// Cubic B-spline shape for q ≤ 1/2: 6 (q³ − q²) + 1.
#[inline]
fn cubic_inner_value<T: Lanes>(q: T) -> T {
    T::splat(6.0) * (q * q * q - q * q) + T::splat(1.0)
}

/// Cubic B-spline shape for 1/2 < q < 1: 2 (1 − q)³.
#[inline]
fn cubic_outer_value<T: Lanes>(q: T) -> T {
    let t = T::splat(1.0) - q;
    T::splat(2.0) * t * t * t
}

/// d/dq of [`cubic_inner_value`]: 18 q² − 12 q.
#[inline]
fn cubic_inner_slope<T: Lanes>(q: T) -> T {
    T::splat(18.0) * q * q - T::splat(12.0) * q
}

/// d/dq of [`cubic_outer_value`]: −6 (1 − q)².
#[inline]
fn cubic_outer_slope<T: Lanes>(q: T) -> T {
    let t = T::splat(1.0) - q;
    T::splat(-6.0) * t * t
}
