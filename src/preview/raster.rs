//! The CPU renderer behind [`super`]: a pinhole camera, a z-buffer rasteriser for triangles and
//! sphere splats, Lambert shading with a key and a fill light over a ground plane, and the
//! perceptual colour map for temperature.

use glam::Vec3;

/// Key light: from front-left-above, 0.75 of full. Fill: from the right, 0.3. Ambient 0.15.
const KEY: (Vec3, f32) = (Vec3::new(-0.45, -0.6, 0.66), 0.75);
const FILL: (Vec3, f32) = (Vec3::new(0.8, -0.3, 0.3), 0.3);
const AMBIENT: f32 = 0.15;

/// Lambert shading factor of a surface with unit normal `n` under the key and fill lights, at most 1.
pub fn shade(n: Vec3) -> f32 {
    let lit = |(direction, intensity): (Vec3, f32)| intensity * n.dot(direction.normalize()).max(0.0);
    (AMBIENT + lit(KEY) + lit(FILL)).min(1.0)
}

/// Matplotlib's perceptual `inferno` map, sampled at nine points (0, 1/8, ..., 1) and interpolated
/// linearly in sRGB; `t` is clamped to [0, 1].
pub fn inferno(t: f32) -> [f32; 3] {
    const STOPS: [[f32; 3]; 9] = [
        [0.001, 0.000, 0.014],
        [0.122, 0.047, 0.282],
        [0.336, 0.062, 0.429],
        [0.533, 0.134, 0.416],
        [0.729, 0.212, 0.333],
        [0.891, 0.349, 0.200],
        [0.976, 0.550, 0.039],
        [0.977, 0.790, 0.197],
        [0.988, 0.998, 0.645],
    ];
    let x = t.clamp(0.0, 1.0) * 8.0;
    let i = (x.floor() as usize).min(7);
    let f = x - i as f32;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]
}

/// The colour of a normalised temperature (0 coldest, 1 hottest of the sheet): the upper 85 % of
/// `inferno`, so that cold material stays visible when shaded.
pub fn temperature_colour(t: f32) -> [f32; 3] {
    inferno(0.15 + 0.85 * t.clamp(0.0, 1.0))
}

/// A pinhole camera looking at `target` from the front-right, above.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Eye position, m.
    pub eye: Vec3,
    /// Unit view direction.
    pub forward: Vec3,
    /// Unit screen right.
    pub right: Vec3,
    /// Unit screen up.
    pub up: Vec3,
    /// Focal length in pixels.
    pub focal: f32,
    /// Image size in pixels.
    pub width: u32,
    /// Image size in pixels.
    pub height: u32,
}

impl Camera {
    /// Frames a sphere of `radius` around `target` so it just fills the image height, seen
    /// along `direction` (from the eye towards the target), with a 30° vertical field of view.
    pub fn framing(target: Vec3, radius: f32, direction: Vec3, width: u32, height: u32) -> Self {
        let half_fov = 15f32.to_radians();
        let forward = direction.normalize();
        let distance = radius.max(1e-6) / half_fov.sin();
        let right = forward.cross(Vec3::Z).normalize();
        let up = right.cross(forward);
        let focal = 0.5 * height as f32 / half_fov.tan();
        Self { eye: target - forward * distance, forward, right, up, focal, width, height }
    }

    /// Screen position (pixels, y down) and depth along the view of `p`; `None` behind the eye.
    pub fn project(&self, p: Vec3) -> Option<(f32, f32, f32)> {
        let v = p - self.eye;
        let depth = v.dot(self.forward);
        if depth <= 1e-6 {
            return None;
        }
        let x = 0.5 * self.width as f32 + self.focal * v.dot(self.right) / depth;
        let y = 0.5 * self.height as f32 - self.focal * v.dot(self.up) / depth;
        Some((x, y, depth))
    }

    /// The unit ray direction through pixel centre (x, y).
    pub fn ray(&self, x: f32, y: f32) -> Vec3 {
        let dx = (x - 0.5 * self.width as f32) / self.focal;
        let dy = (0.5 * self.height as f32 - y) / self.focal;
        (self.forward + self.right * dx + self.up * dy).normalize()
    }
}

/// A framebuffer: linear-ish RGB in [0, 1] and a depth per pixel; `covered` marks geometry.
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub colour: Vec<[f32; 3]>,
    pub depth: Vec<f32>,
    pub covered: Vec<bool>,
}

impl Frame {
    pub fn new(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        Self { width: width as usize, height: height as usize, colour: vec![[0.0; 3]; n], depth: vec![f32::INFINITY; n], covered: vec![false; n] }
    }

    fn put(&mut self, x: usize, y: usize, depth: f32, colour: [f32; 3]) {
        let i = y * self.width + x;
        if depth < self.depth[i] {
            self.depth[i] = depth;
            self.colour[i] = colour;
            self.covered[i] = true;
        }
    }

    /// Rasterises a triangle with per-vertex world positions, normals and base colours, flat in screen
    /// space (attributes interpolated linearly there), shading two-sided towards the eye.
    pub fn triangle(&mut self, camera: &Camera, p: [Vec3; 3], n: [Vec3; 3], c: [[f32; 3]; 3]) {
        let (Some(a), Some(b), Some(d)) = (camera.project(p[0]), camera.project(p[1]), camera.project(p[2])) else {
            return;
        };
        let s = [a, b, d];
        let area = (s[1].0 - s[0].0) * (s[2].1 - s[0].1) - (s[2].0 - s[0].0) * (s[1].1 - s[0].1);
        if area.abs() < 1e-12 {
            return;
        }
        let min_x = s.iter().map(|v| v.0).fold(f32::INFINITY, f32::min).floor().max(0.0) as usize;
        let max_x = s.iter().map(|v| v.0).fold(f32::NEG_INFINITY, f32::max).ceil().min(self.width as f32 - 1.0);
        let min_y = s.iter().map(|v| v.1).fold(f32::INFINITY, f32::min).floor().max(0.0) as usize;
        let max_y = s.iter().map(|v| v.1).fold(f32::NEG_INFINITY, f32::max).ceil().min(self.height as f32 - 1.0);
        if max_x < 0.0 || max_y < 0.0 {
            return;
        }
        for y in min_y..=max_y as usize {
            for x in min_x..=max_x as usize {
                let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                let edge = |i: usize, j: usize| (s[j].0 - s[i].0) * (py - s[i].1) - (px - s[i].0) * (s[j].1 - s[i].1);
                let w = [edge(1, 2) / area, edge(2, 0) / area, edge(0, 1) / area];
                if w.iter().any(|&k| k < 0.0) {
                    continue;
                }
                let depth = w[0] * s[0].2 + w[1] * s[1].2 + w[2] * s[2].2;
                let world = p[0] * w[0] + p[1] * w[1] + p[2] * w[2];
                let mut normal = (n[0] * w[0] + n[1] * w[1] + n[2] * w[2]).normalize_or_zero();
                if normal.dot(camera.eye - world) < 0.0 {
                    normal = -normal;
                }
                let k = shade(normal);
                let base = [0, 1, 2].map(|ch| w[0] * c[0][ch] + w[1] * c[1][ch] + w[2] * c[2][ch]);
                self.put(x, y, depth, base.map(|v| v * k));
            }
        }
    }

    /// Rasterises a sphere of `radius` at `centre` as a shaded splat of `base` colour.
    pub fn sphere(&mut self, camera: &Camera, centre: Vec3, radius: f32, base: [f32; 3]) {
        let Some((cx, cy, depth)) = camera.project(centre) else {
            return;
        };
        let r = camera.focal * radius / depth;
        let (x0, x1) = ((cx - r).floor().max(0.0) as usize, (cx + r).ceil().min(self.width as f32 - 1.0));
        let (y0, y1) = ((cy - r).floor().max(0.0) as usize, (cy + r).ceil().min(self.height as f32 - 1.0));
        if x1 < 0.0 || y1 < 0.0 || r <= 0.0 {
            return;
        }
        for y in y0..=y1 as usize {
            for x in x0..=x1 as usize {
                let (dx, dy) = ((x as f32 + 0.5 - cx) / r, (y as f32 + 0.5 - cy) / r);
                let q = dx * dx + dy * dy;
                if q > 1.0 {
                    continue;
                }
                let dz = (1.0 - q).sqrt();
                let normal = (camera.right * dx - camera.up * dy - camera.forward * dz).normalize();
                let k = shade(normal);
                self.put(x, y, depth - dz * radius, base.map(|v| v * k));
            }
        }
    }

    /// Fills every uncovered pixel with the ground plane at height `ground` (a light checker of
    /// `checker` metres, Lambert-shaded, darkened under the geometry by `shadow`) or the sky.
    pub fn background(&mut self, camera: &Camera, ground: f32, checker: f32, shadow: &dyn Fn(Vec3) -> f32) {
        for y in 0..self.height {
            for x in 0..self.width {
                let i = y * self.width + x;
                if self.covered[i] {
                    continue;
                }
                let ray = camera.ray(x as f32 + 0.5, y as f32 + 0.5);
                let sky = 0.78 + 0.15 * ray.z.max(0.0);
                let mut colour = [sky * 0.86, sky * 0.9, sky];
                if ray.z < -1e-6 {
                    let t = (ground - camera.eye.z) / ray.z;
                    if t > 0.0 {
                        let hit = camera.eye + ray * t;
                        let cell = ((hit.x / checker).floor() as i64 + (hit.y / checker).floor() as i64).rem_euclid(2);
                        let albedo = if cell == 0 { 0.62 } else { 0.55 };
                        let fade = (-(t / (40.0 * checker))).exp();
                        let k = shade(Vec3::Z) * shadow(hit);
                        let g = albedo * k * fade + (1.0 - fade) * sky * 0.8;
                        colour = [g, g, g * 0.97];
                    }
                }
                self.colour[i] = colour;
            }
        }
    }

    /// 8-bit RGB.
    pub fn to_rgb8(&self) -> Vec<u8> {
        self.colour.iter().flat_map(|c| c.map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)).collect()
    }
}
