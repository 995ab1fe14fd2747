//! `viscomelt preview`: a contact sheet of a point cache rendered on the CPU, one panel per frame.
//!
//! Each panel shows the level-set surface when the stage has a `UsdVol.Volume` naming a `.vdb` file
//! for that frame (read back and meshed with OpenVDB's `volumeToMesh`, then rasterised with a
//! z-buffer), otherwise the particles as shaded sphere splats of their `widths`. Surfaces are
//! coloured by temperature (the nearest particle's `primvars:temperature`, on the perceptual
//! `inferno` map over the sheet's temperature range; a uniform wax colour when the cache has no
//! temperature), Lambert-shaded by a key and a fill light, over a checkered ground plane at the
//! lowest particle with a soft contact shadow. One camera frames every panel (the union of the
//! frames' bounds) so the panels compare. Each panel is labelled with its frame and time; the sheet
//! carries the colour bar's range.

mod raster;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::Vec3;
use plotters::prelude::*;
use plotters::style::FontStyle;

pub use raster::{Camera, inferno, shade, temperature_colour};
use raster::Frame;

use crate::cache::{CacheError, CacheFrame, PointCache};

/// The font of the labels (DejaVu Sans, bundled with the validation plot).
const FONT: &[u8] = include_bytes!("../validate/font/DejaVuSans.ttf");

/// Why a preview could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PreviewError {
    /// The cache could not be read.
    #[error(transparent)]
    Cache(#[from] CacheError),
    /// A level-set file could not be read or meshed.
    #[error("preview: cannot read the level set {}: {reason}", .path.display())]
    LevelSet {
        /// The `.vdb` file.
        path: PathBuf,
        /// What OpenVDB said.
        reason: String,
    },
    /// The options cannot make a picture.
    #[error("preview: {0}")]
    Options(String),
    /// The picture could not be written.
    #[error("preview: cannot write {}: {reason}", .path.display())]
    Write {
        /// The image file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
}

/// What to render.
#[derive(Debug, Clone, PartialEq)]
pub struct PreviewOptions {
    /// Frames, one panel each, in order.
    pub frames: Vec<i64>,
    /// Panel size, pixels.
    pub panel_width: u32,
    /// Panel size, pixels.
    pub panel_height: u32,
    /// Panels per row (0: two for up to four panels, then three).
    pub columns: u32,
    /// Temperature range of the colour map, °C (`None`: the frames' own range).
    pub temperature_range: Option<(f32, f32)>,
    /// Render the particles even where the cache has level sets.
    pub points_only: bool,
}

impl Default for PreviewOptions {
    fn default() -> Self {
        Self { frames: Vec::new(), panel_width: 640, panel_height: 360, columns: 0, temperature_range: None, points_only: false }
    }
}

/// An 8-bit RGB picture.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Pixels across.
    pub width: u32,
    /// Pixels down.
    pub height: u32,
    /// Row-major RGB bytes.
    pub rgb: Vec<u8>,
}

impl Image {
    /// The pixel at (x, y).
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Writes the picture as a PNG, atomically (temporary file, then rename).
    pub fn write_png(&self, path: &Path) -> Result<(), PreviewError> {
        let fail = |reason: String| PreviewError::Write { path: path.to_path_buf(), reason };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| fail(e.to_string()))?;
        }
        let tmp = path.with_file_name(format!(".{}.tmp", path.file_name().unwrap_or_default().to_string_lossy()));
        image::save_buffer_with_format(&tmp, &self.rgb, self.width, self.height, image::ColorType::Rgb8, image::ImageFormat::Png).map_err(|e| fail(e.to_string()))?;
        std::fs::rename(&tmp, path).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            fail(e.to_string())
        })
    }
}

/// A rendered sheet, with what a caller (or a test) needs to interpret it.
#[derive(Debug, Clone)]
pub struct ContactSheet {
    /// The picture.
    pub image: Image,
    /// The camera every panel shares.
    pub camera: Camera,
    /// Pixels covered by the melt (not ground or sky), per panel.
    pub covered_pixels: Vec<usize>,
    /// Whether each panel shows the level-set surface (`true`) or the particles.
    pub surfaces: Vec<bool>,
    /// The colour map's temperature range, °C, when the cache has temperatures.
    pub temperature_range: Option<(f32, f32)>,
}

/// World-space vertices and triangles.
type TriangleMesh = (Vec<Vec3>, Vec<[u32; 3]>);

/// One panel's geometry and what the sheet needs to know about it.
struct Panel {
    frame: CacheFrame,
    mesh: Option<TriangleMesh>,
}

/// The view every panel shares: the union of the frames' particle bounds, seen from the front-right.
pub fn sheet_camera(lo: Vec3, hi: Vec3, width: u32, height: u32) -> Camera {
    let centre = 0.5 * (lo + hi);
    // The half-diagonal frames the box in every direction; 16:9 panels leave the sides for the ground.
    let radius = 0.5 * (hi - lo).length();
    Camera::framing(centre, radius, Vec3::new(-0.55, 1.0, -0.5), width, height)
}

/// Renders the contact sheet of `options.frames` of `cache`.
pub fn render_contact_sheet(cache: &PointCache, options: &PreviewOptions) -> Result<ContactSheet, PreviewError> {
    if options.frames.is_empty() {
        return Err(PreviewError::Options("no frames to render".into()));
    }
    if !(16..=8192).contains(&options.panel_width) || !(16..=8192).contains(&options.panel_height) || options.frames.len() > 256 {
        return Err(PreviewError::Options(format!("panels of {}×{} pixels, {} of them, is not a sheet this renders", options.panel_width, options.panel_height, options.frames.len())));
    }
    if u64::from(options.panel_width) * u64::from(options.panel_height) * options.frames.len() as u64 > 1 << 26 {
        return Err(PreviewError::Options(format!("{} panels of {}×{} pixels is over the 64 Mpixel a sheet may have", options.frames.len(), options.panel_width, options.panel_height)));
    }
    let mut panels = Vec::with_capacity(options.frames.len());
    for &frame in &options.frames {
        let frame = cache.read_frame(frame)?;
        let mesh = match cache.volume_file(frame.frame) {
            Some(path) if !options.points_only => level_set_mesh(path)?,
            _ => None,
        };
        panels.push(Panel { frame, mesh });
    }
    let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
    let (mut t_lo, mut t_hi) = (f32::INFINITY, f32::NEG_INFINITY);
    let mut width = 0.0f32;
    for panel in &panels {
        for object in &panel.frame.objects {
            width = width.max(object.width);
            for &p in &object.positions {
                lo = lo.min(p);
                hi = hi.max(p);
            }
            for &t in object.temperature.iter().flatten() {
                t_lo = t_lo.min(t);
                t_hi = t_hi.max(t);
            }
        }
        for &p in panel.mesh.iter().flat_map(|(points, _)| points) {
            lo = lo.min(p);
            hi = hi.max(p);
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return Err(PreviewError::Options("the frames have no points".into()));
    }
    let range = options.temperature_range.or((t_lo <= t_hi).then_some((t_lo, t_hi)));
    let camera = sheet_camera(lo - 0.5 * width, hi + 0.5 * width, options.panel_width, options.panel_height);
    let ground = panels.iter().flat_map(|p| &p.frame.objects).flat_map(|o| &o.positions).map(|p| p.z).fold(f32::INFINITY, f32::min) - 0.5 * width;
    let columns = match options.columns {
        0 if panels.len() <= 4 => 2.min(panels.len() as u32),
        0 => 3,
        c => c.min(panels.len() as u32),
    };
    let rows = (panels.len() as u32).div_ceil(columns);
    let (sheet_w, sheet_h) = (columns * options.panel_width, rows * options.panel_height);
    let mut sheet = vec![40u8; 3 * sheet_w as usize * sheet_h as usize];
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).map_err(|_| PreviewError::Options("the bundled font does not load".into()))?;
    let mut covered_pixels = Vec::with_capacity(panels.len());
    for (k, panel) in panels.iter().enumerate() {
        let frame = render_panel(panel, &camera, ground, width, range);
        covered_pixels.push(frame.covered.iter().filter(|&&c| c).count());
        let mut rgb = frame.to_rgb8();
        label(&mut rgb, options.panel_width, options.panel_height, &panel.frame, range)?;
        let (col, row) = (k as u32 % columns, k as u32 / columns);
        for y in 0..options.panel_height as usize {
            let src = &rgb[3 * y * options.panel_width as usize..3 * (y + 1) * options.panel_width as usize];
            let at = 3 * ((row as usize * options.panel_height as usize + y) * sheet_w as usize + col as usize * options.panel_width as usize);
            sheet[at..at + src.len()].copy_from_slice(src);
        }
    }
    let surfaces = panels.iter().map(|p| p.mesh.is_some()).collect();
    Ok(ContactSheet { image: Image { width: sheet_w, height: sheet_h, rgb: sheet }, camera, covered_pixels, surfaces, temperature_range: range })
}

/// Renders one panel (no labels).
fn render_panel(panel: &Panel, camera: &Camera, ground: f32, width: f32, range: Option<(f32, f32)>) -> Frame {
    let mut frame = Frame::new(camera.width, camera.height);
    let colour_of = |t: Option<f32>| match (t, range) {
        (Some(t), Some((a, b))) => temperature_colour(if b > a { (t - a) / (b - a) } else { 0.5 }),
        _ => [0.93, 0.86, 0.70],
    };
    let nearest = NearestParticle::new(&panel.frame, width);
    match &panel.mesh {
        Some((points, triangles)) => {
            let mut normals = vec![Vec3::ZERO; points.len()];
            for t in triangles {
                let [a, b, c] = t.map(|i| points[i as usize]);
                let n = (b - a).cross(c - a);
                for &i in t {
                    normals[i as usize] += n;
                }
            }
            let colours: Vec<[f32; 3]> = points.iter().map(|&p| colour_of(nearest.temperature(p))).collect();
            for t in triangles {
                let i = t.map(|i| i as usize);
                frame.triangle(camera, i.map(|i| points[i]), i.map(|i| normals[i]), i.map(|i| colours[i]));
            }
        }
        None => {
            for object in &panel.frame.objects {
                for (k, &p) in object.positions.iter().enumerate() {
                    frame.sphere(camera, p, 0.5 * object.width, colour_of(object.temperature.as_ref().map(|t| t[k])));
                }
            }
        }
    }
    // Contact shadow: the ground darkens within a few spacings under the particles.
    let shadow = |hit: Vec3| 1.0 - 0.45 * nearest.occlusion(hit);
    frame.background(camera, ground, 5.0 * width.max(1e-4), &shadow);
    frame
}

/// Draws "frame N   t = x.xxx s" and the temperature range onto one panel.
fn label(rgb: &mut [u8], width: u32, height: u32, frame: &CacheFrame, range: Option<(f32, f32)>) -> Result<(), PreviewError> {
    let font_error = |e: String| PreviewError::Options(format!("cannot draw the labels: {e}"));
    let root = BitMapBackend::with_buffer(rgb, (width, height)).into_drawing_area();
    let size = (height as f64 / 18.0).max(10.0);
    let style = ("sans-serif", size).into_font().color(&RGBColor(20, 20, 24));
    let text = format!("frame {}   t = {:.3} s", frame.frame, frame.time);
    root.draw_text(&text, &style, (12, 10)).map_err(|e| font_error(e.to_string()))?;
    if let Some((a, b)) = range {
        let (bar_w, bar_h) = ((width / 5).max(40) as i32, (height / 40).max(4) as i32);
        let (x0, y0) = (width as i32 - bar_w - 14, height as i32 - bar_h - 12);
        for i in 0..bar_w {
            let c = temperature_colour(i as f32 / (bar_w - 1).max(1) as f32).map(|v| (v * 255.0) as u8);
            root.draw(&Rectangle::new([(x0 + i, y0), (x0 + i + 1, y0 + bar_h)], RGBColor(c[0], c[1], c[2]).filled())).map_err(|e| font_error(e.to_string()))?;
        }
        let small = ("sans-serif", size * 0.8).into_font().color(&RGBColor(20, 20, 24));
        let legend = format!("{a:.0} – {b:.0} °C");
        let (tw, _) = root.estimate_text_size(&legend, &small).map_err(|e| font_error(e.to_string()))?;
        root.draw_text(&legend, &small, (x0 + bar_w - tw as i32, y0 - (size * 0.95) as i32)).map_err(|e| font_error(e.to_string()))?;
    }
    root.present().map_err(|e| font_error(e.to_string()))
}

/// The level set of a frame as triangles (quads split), or `None` in a build without OpenVDB.
fn level_set_mesh(path: &Path) -> Result<Option<TriangleMesh>, PreviewError> {
    #[cfg(feature = "openvdb")]
    {
        let mesh = viscomelt_openvdb::read_level_set_mesh(path, "surface", 0.0).map_err(|e| PreviewError::LevelSet { path: path.to_path_buf(), reason: e.to_string() })?;
        let n = mesh.points.len() as u32;
        let mut triangles: Vec<[u32; 3]> = mesh.triangles.clone();
        for q in &mesh.quads {
            triangles.push([q[0], q[1], q[2]]);
            triangles.push([q[0], q[2], q[3]]);
        }
        if triangles.iter().flatten().any(|&i| i >= n) {
            return Err(PreviewError::LevelSet { path: path.to_path_buf(), reason: "volumeToMesh returned an index past its points".into() });
        }
        Ok(Some((mesh.points.iter().map(|&p| Vec3::from_array(p)).collect(), triangles)))
    }
    #[cfg(not(feature = "openvdb"))]
    {
        let _ = path;
        Ok(None)
    }
}

/// A uniform grid over one frame's particles (cells of two spacings) for the nearest particle's
/// temperature and the ground's contact shadow.
/// Particles (position, temperature) by grid cell.
type Cells = HashMap<(i32, i32, i32), Vec<(Vec3, Option<f32>)>>;

struct NearestParticle {
    cell: f32,
    cells: Cells,
    /// The lowest particle of each (x, y) column of cells.
    columns: HashMap<(i32, i32), f32>,
}

impl NearestParticle {
    fn new(frame: &CacheFrame, width: f32) -> Self {
        let cell = 2.0 * width.max(1e-5);
        let mut cells: Cells = HashMap::new();
        let mut columns: HashMap<(i32, i32), f32> = HashMap::new();
        for object in &frame.objects {
            for (k, &p) in object.positions.iter().enumerate() {
                let key = ((p.x / cell).floor() as i32, (p.y / cell).floor() as i32, (p.z / cell).floor() as i32);
                cells.entry(key).or_default().push((p, object.temperature.as_ref().map(|t| t[k])));
                let low = columns.entry((key.0, key.1)).or_insert(f32::INFINITY);
                *low = low.min(p.z);
            }
        }
        Self { cell, cells, columns }
    }

    fn key(&self, p: Vec3) -> (i32, i32, i32) {
        ((p.x / self.cell).floor() as i32, (p.y / self.cell).floor() as i32, (p.z / self.cell).floor() as i32)
    }

    /// The temperature of the particle nearest to `p` within two cells, if any has one.
    fn temperature(&self, p: Vec3) -> Option<f32> {
        let (kx, ky, kz) = self.key(p);
        let mut best: Option<(f32, Option<f32>)> = None;
        for reach in 1..=2 {
            for dx in -reach..=reach {
                for dy in -reach..=reach {
                    for dz in -reach..=reach {
                        for &(q, t) in self.cells.get(&(kx + dx, ky + dy, kz + dz)).into_iter().flatten() {
                            let d = q.distance_squared(p);
                            if best.is_none_or(|(bd, _)| d < bd) {
                                best = Some((d, t));
                            }
                        }
                    }
                }
            }
            if best.is_some() {
                break;
            }
        }
        best.and_then(|b| b.1)
    }

    /// How much of the sky above the ground point `hit` the particles cover, in [0, 1]: 1 directly
    /// under material that reaches the ground, fading over two cells around it.
    fn occlusion(&self, hit: Vec3) -> f32 {
        let (kx, ky) = ((hit.x / self.cell).floor() as i32, (hit.y / self.cell).floor() as i32);
        let mut cover = 0.0f32;
        for dx in -2..=2 {
            for dy in -2..=2 {
                if let Some(&low) = self.columns.get(&(kx + dx, ky + dy)) {
                    let lift = ((low - hit.z) / (4.0 * self.cell)).clamp(0.0, 1.0);
                    let reach = 1.0 - ((dx * dx + dy * dy) as f32).sqrt() / 3.0;
                    cover = cover.max(reach.max(0.0) * (1.0 - lift));
                }
            }
        }
        cover
    }
}
