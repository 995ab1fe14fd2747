//! OpenVDB level sets written by a run, read back with the independent `vdb-rs` reader (not
//! OpenVDB): grid name, class, blosc compression and voxel size; the volume inside the zero crossing against the
//! particles' volume N × spacing³; and |∇φ| ≈ 1 near the zero crossing.
#![cfg(feature = "openvdb")]

mod common;

use std::collections::HashMap;
use std::fs::File;
use std::io::BufReader;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use viscomelt::RunOptions;
use viscomelt::run::run_scene;
use vdb_rs::{Compression, Map, MetadataValue, VdbReader};

struct TempDir(PathBuf);
impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("viscomelt-vdb-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A one-frame scene holding `primitive`, with `[output] vdb = { vdb }`.
fn scene_text(spacing: f64, primitive: &str, vdb: &str, frames: u32) -> String {
    format!(
        "[scene]\nparticle_spacing = {spacing}\nframes = {frames}\n[[material]]\nname = \"wax\"\npreset = \"paraffin_wax\"\n\
         [[object]]\nname = \"thing\"\nmaterial = \"wax\"\nprimitive = {primitive}\ntemperature = {{ uniform = 20.0 }}\n\
         [output]\nattributes = []\nvdb = {{ {vdb} }}\n"
    )
}

/// Runs `text` into `dir`; returns the particle count.
fn run(text: &str, dir: &Path) -> usize {
    let scene = common::scene(text);
    let options = RunOptions { out_dir: Some(dir.to_path_buf()), frames: None, ..RunOptions::default() };
    run_scene(&scene, &options, &mut |_| ControlFlow::Continue(())).unwrap().particles
}

/// The `surface` grid's active voxels (index space) with their values, and the voxel size.
struct Band {
    voxels: HashMap<[i32; 3], f32>,
    voxel_size: f64,
}

fn read_surface(path: &Path) -> Band {
    let mut reader = VdbReader::new(BufReader::new(File::open(path).unwrap())).unwrap();
    let mut names = reader.available_grids();
    names.sort();
    assert!(names.contains(&"surface".to_owned()), "{names:?}");
    let grid = reader.read_grid::<f32>("surface").unwrap();
    assert_eq!(grid.descriptor.name, "surface");
    assert_eq!(grid.descriptor.grid_type, "Tree_float_5_4_3");
    assert!(grid.descriptor.compression.contains(Compression::BLOSC), "{:?}", grid.descriptor.compression);
    assert_eq!(grid.descriptor.meta_data.0.get("class"), Some(&MetadataValue::String("level set".into())));
    let voxel_size = match grid.transform {
        Map::UniformScaleMap { voxel_size, .. } => {
            assert_eq!(voxel_size.x, voxel_size.y);
            assert_eq!(voxel_size.x, voxel_size.z);
            voxel_size.x
        }
        other => panic!("expected a uniform scale map, got {other:?}"),
    };
    let mut voxels = HashMap::new();
    for (coord, value, level) in grid.iter() {
        assert!(level == vdb_rs::VdbLevel::Voxel, "a level set has no active tiles");
        voxels.insert([coord.x as i32, coord.y as i32, coord.z as i32], value);
    }
    Band { voxels, voxel_size }
}

impl Band {
    /// Volume inside the zero crossing, m³, from the band alone: along every z column, voxels
    /// between two negative band voxels with no band voxel between them are inside (the band is 3
    /// voxels wide on each side, so any inside/outside change passes through it); a band voxel
    /// counts its inside fraction clamp(½ − φ/Δx, 0, 1), exact for a plane crossing the voxel
    /// parallel to a face.
    fn inside_volume(&self) -> f64 {
        let dx = self.voxel_size as f32;
        let mut columns: HashMap<[i32; 2], Vec<(i32, f32)>> = HashMap::new();
        for (&[i, j, k], &phi) in &self.voxels {
            columns.entry([i, j]).or_default().push((k, phi));
        }
        let mut count = 0.0f64;
        for column in columns.values_mut() {
            column.sort_by_key(|&(k, _)| k);
            for w in column.windows(2) {
                let ((k0, phi0), (k1, phi1)) = (w[0], w[1]);
                if k1 > k0 + 1 && phi0 < 0.0 && phi1 < 0.0 {
                    count += f64::from(k1 - k0 - 1);
                }
            }
            for &(_, phi) in column.iter() {
                count += f64::from((0.5 - phi / dx).clamp(0.0, 1.0));
            }
        }
        count * self.voxel_size.powi(3)
    }

    /// |∇φ| by central differences at the band voxels within `inner` voxels of the zero crossing
    /// whose six neighbours are in the band; returns (mean |∇φ|, fraction within `tolerance` of 1).
    fn gradient_norms(&self, inner: f32, tolerance: f32) -> (f32, f32, usize) {
        let dx = self.voxel_size as f32;
        let mut norms = Vec::new();
        for (&[i, j, k], &phi) in &self.voxels {
            if phi.abs() > inner * dx {
                continue;
            }
            let at = |c: [i32; 3]| self.voxels.get(&c).copied();
            let (Some(xp), Some(xm), Some(yp), Some(ym), Some(zp), Some(zm)) = (
                at([i + 1, j, k]),
                at([i - 1, j, k]),
                at([i, j + 1, k]),
                at([i, j - 1, k]),
                at([i, j, k + 1]),
                at([i, j, k - 1]),
            ) else {
                continue;
            };
            let g = glam::Vec3::new(xp - xm, yp - ym, zp - zm) / (2.0 * dx);
            norms.push(g.length());
        }
        let mean = norms.iter().sum::<f32>() / norms.len() as f32;
        let within = norms.iter().filter(|&&n| (n - 1.0).abs() <= tolerance).count() as f32 / norms.len() as f32;
        (mean, within, norms.len())
    }
}

#[test]
fn block_level_set_encloses_the_particles_volume() {
    let tmp = TempDir::new("block");
    let spacing = 0.01;
    // 12 × 12 × 12 cm box: 12³ = 1728 lattice particles.
    let n = run(
        &scene_text(spacing, "{ box = { min = [0.0, 0.0, 0.0], max = [0.12, 0.12, 0.12] } }", "pattern = \"surface.####.vdb\"", 1),
        &tmp.0,
    );
    assert_eq!(n, 1728);
    let band = read_surface(&tmp.0.join("surface.0001.vdb"));
    assert!((band.voxel_size - 0.005).abs() < 1e-12, "default voxel = half the spacing");
    let volume = band.inside_volume();
    let reference = n as f64 * spacing.powi(3);
    println!("block volume {volume:.6e} vs {reference:.6e} ({:+.2} %)", 100.0 * (volume / reference - 1.0));
    assert!((volume / reference - 1.0).abs() < 0.05, "{volume} vs {reference}");
    let (mean, within, count) = band.gradient_norms(1.5, 0.1);
    println!("block |grad phi| mean {mean:.4}, {:.1} % within 0.1, {count} voxels", 100.0 * within);
    assert!((mean - 1.0).abs() < 0.05 && within > 0.95, "mean {mean}, within {within}");
}

#[test]
fn sphere_level_set_encloses_the_particles_volume() {
    let tmp = TempDir::new("sphere");
    let spacing = 0.01;
    let n = run(
        &scene_text(spacing, "{ sphere = { center = [0.0, 0.0, 0.1], radius = 0.08 } }", "pattern = \"surface.####.vdb\"", 1),
        &tmp.0,
    );
    let band = read_surface(&tmp.0.join("surface.0001.vdb"));
    let volume = band.inside_volume();
    let reference = n as f64 * spacing.powi(3);
    println!("sphere n {n} volume {volume:.6e} vs {reference:.6e} ({:+.2} %)", 100.0 * (volume / reference - 1.0));
    assert!((volume / reference - 1.0).abs() < 0.05, "{volume} vs {reference}");
    let (mean, within, count) = band.gradient_norms(1.5, 0.1);
    println!("sphere |grad phi| mean {mean:.4}, {:.1} % within 0.1, {count} voxels", 100.0 * within);
    assert!((mean - 1.0).abs() < 0.05 && within > 0.95, "mean {mean}, within {within}");
}

/// The `(table, field)` a scene's validation error names.
fn rejected_field(text: &str) -> (String, String) {
    match viscomelt::scene::from_toml_str(text, viscomelt::scene::SceneSource { file: Some("bad.toml".into()) }) {
        Err(viscomelt::scene::SceneError::Invalid { file, table, field, .. }) => {
            assert_eq!(file, "bad.toml");
            (table, field)
        }
        Err(other) => panic!("expected a field error, got {other}"),
        Ok(_) => panic!("accepted:\n{text}"),
    }
}

#[test]
fn bad_level_set_settings_name_the_field() {
    let block = "{ box = { min = [0.0, 0.0, 0.0], max = [0.04, 0.04, 0.04] } }";
    let vdb = |fields: &str| scene_text(0.01, block, fields, 1);
    let table = "[output] vdb";
    assert_eq!(rejected_field(&vdb("pattern = \"surface.vdb\"")), (table.into(), "pattern".into()));
    assert_eq!(rejected_field(&vdb("pattern = \"s.##.#.vdb\"")), (table.into(), "pattern".into()));
    assert_eq!(rejected_field(&vdb("pattern = \"../s.####.vdb\"")), (table.into(), "pattern".into()));
    assert_eq!(rejected_field(&vdb("pattern = \"s.####.exr\"")), (table.into(), "pattern".into()));
    assert_eq!(rejected_field(&vdb("voxel_size = -0.001")), (table.into(), "voxel_size".into()));
    // 1 mm spheres on 5 mm voxels: OpenVDB would skip every particle.
    assert_eq!(rejected_field(&vdb("particle_radius = 0.001")), (table.into(), "particle_radius".into()));
    assert_eq!(rejected_field(&vdb("filter_width = 0")), (table.into(), "filter_width".into()));
    let mesh = |value: &str| vdb("").replace("vdb = {  }", &format!("mesh = {value}"));
    assert_eq!(rejected_field(&mesh("\"surface.obj\"")), ("[output]".into(), "mesh".into()));
    assert_eq!(rejected_field(&mesh("\"melt.usda\"")), ("[output]".into(), "mesh".into()));
    assert_eq!(rejected_field(&mesh("{ adaptivity = 1.5 }")), ("[output] mesh".into(), "adaptivity".into()));
}

#[test]
fn temperature_grid_shares_the_band_and_keeps_a_uniform_field() {
    // A block at a uniform 20 °C whose surface exchange is off, so every particle stays at 20 °C:
    // the normalised-weight average returns exactly 20 at every voxel.
    let tmp = TempDir::new("temperature");
    let text = scene_text(
        0.01,
        "{ box = { min = [0.0, 0.0, 0.0], max = [0.06, 0.06, 0.06] } }",
        "pattern = \"surface.####.vdb\", temperature = true",
        1,
    ) + "[thermal]\nambient = 20.0\nsurface_transfer = 0.0\n";
    run(&text, &tmp.0);
    let path = tmp.0.join("surface.0001.vdb");
    let surface = read_surface(&path);
    let mut reader = VdbReader::new(BufReader::new(File::open(&path).unwrap())).unwrap();
    let grid = reader.read_grid::<f32>("temperature").unwrap();
    assert_eq!(grid.descriptor.meta_data.0.get("class"), Some(&MetadataValue::String("fog volume".into())));
    let mut count = 0;
    for (coord, value, _) in grid.iter() {
        let ijk = [coord.x as i32, coord.y as i32, coord.z as i32];
        assert!(surface.voxels.contains_key(&ijk), "temperature voxel {ijk:?} outside the surface band");
        assert!((value - 20.0).abs() < 1e-4, "{value} at {ijk:?}");
        count += 1;
    }
    assert_eq!(count, surface.voxels.len());
}

#[test]
fn an_unwritable_vdb_directory_is_an_error_naming_the_field() {
    let tmp = TempDir::new("unwritable");
    // A regular file where the pattern needs a directory.
    std::fs::write(tmp.0.join("vdb"), b"not a directory").unwrap();
    let scene = common::scene(&scene_text(
        0.01,
        "{ box = { min = [0.0, 0.0, 0.0], max = [0.04, 0.04, 0.04] } }",
        "pattern = \"vdb/surface.####.vdb\"",
        1,
    ));
    let options = RunOptions { out_dir: Some(tmp.0.clone()), frames: None, ..RunOptions::default() };
    let error = run_scene(&scene, &options, &mut |_| ControlFlow::Continue(())).expect_err("the run must fail");
    let message = error.to_string();
    assert!(message.contains("[output] field `vdb`") && message.contains("vdb"), "{message}");
    assert!(!tmp.0.join("vdb").is_dir());
}
