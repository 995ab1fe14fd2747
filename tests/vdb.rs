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
    let options = RunOptions { out_dir: Some(dir.to_path_buf()), ..RunOptions::default() };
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

/// Signed distance to the box [min, max] (negative inside), m.
fn box_distance(p: glam::DVec3, min: glam::DVec3, max: glam::DVec3) -> f64 {
    let centre = 0.5 * (min + max);
    let q = (p - centre).abs() - 0.5 * (max - min);
    q.max(glam::DVec3::ZERO).length() + q.max_element().min(0.0)
}

/// Deviation of the stored φ from `exact` (m → voxels) over the band voxels `select` keeps whose
/// exact distance is within `within` voxels of the zero crossing: (largest |error|, mean error).
fn deviation(band: &Band, within: f64, exact: impl Fn(glam::DVec3) -> f64, select: impl Fn(glam::DVec3) -> bool) -> (f64, f64, usize) {
    let dx = band.voxel_size;
    let (mut worst, mut sum, mut count) = (0.0f64, 0.0f64, 0usize);
    for (&[i, j, k], &phi) in &band.voxels {
        let x = glam::DVec3::new(f64::from(i), f64::from(j), f64::from(k)) * dx;
        let d = exact(x);
        if d.abs() > within * dx || !select(x) {
            continue;
        }
        let error = (f64::from(phi) - d) / dx;
        worst = worst.max(error.abs());
        sum += error;
        count += 1;
    }
    (worst, sum / count.max(1) as f64, count)
}

#[test]
fn block_level_set_is_the_signed_distance_to_the_sampled_box() {
    // 12³ lattice particles at 1 cm fill the box [0, 12 cm]³ (each stands for a 1 cm cube), so the
    // solid is that box and φ must be its signed distance. Over the faces, 1.5 spacings from the
    // edges (which the union of spheres and the filter round), within 2 voxels of the surface: the
    // union's bumps over the face lattice (0.29 spacing = 0.59 voxel from a sphere top to the hollow
    // between four) are what the Gaussian pass leaves as the local error (measured 0.071 voxel),
    // and the calibrated erosion makes the mean vanish (measured +0.003 voxel).
    let tmp = TempDir::new("block-distance");
    let spacing = 0.01;
    run(
        &scene_text(spacing, "{ box = { min = [0.0, 0.0, 0.0], max = [0.12, 0.12, 0.12] } }", "pattern = \"surface.####.vdb\"", 1),
        &tmp.0,
    );
    let band = read_surface(&tmp.0.join("surface.0001.vdb"));
    let (min, max) = (glam::DVec3::ZERO, glam::DVec3::splat(0.12));
    let margin = 1.5 * spacing;
    // Keep voxels whose nearest box point lies on a face, at least `margin` from its edges.
    let on_face = |x: glam::DVec3| {
        let inner = |v: f64| (margin..=0.12 - margin).contains(&v);
        [x.x, x.y, x.z].iter().filter(|&&v| inner(v)).count() >= 2
    };
    let (worst, mean, count) = deviation(&band, 2.0, |x| box_distance(x, min, max), on_face);
    println!("block: |φ − d_box| ≤ {worst:.3} voxel, mean {mean:+.3} voxel over {count} voxels");
    assert!(count > 6 * 2 * 12 * 12, "{count}");
    assert!(worst < 0.2, "{worst}");
    assert!(mean.abs() < 0.03, "{mean}");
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

#[test]
fn sphere_level_set_is_the_signed_distance_to_the_sphere() {
    // The lattice ball of radius 8 spacings (particles at (i + ½) × spacing inside it) against the
    // sphere of the same volume, N × spacing³: the sampled solid is the sphere cut into lattice
    // cubes, whose staircase stands up to about half a spacing (one voxel) off the sphere locally;
    // the union of spheres and the Gaussian pass round it off: within 2 voxels of the surface every
    // voxel within half a voxel of the sphere's distance (measured 0.38), the mean within 0.1 voxel
    // (measured −0.089: the lattice ball's volume sits a little outside N × spacing³).
    let tmp = TempDir::new("sphere-distance");
    let spacing = 0.01;
    let n = run(
        &scene_text(spacing, "{ sphere = { center = [0.0, 0.0, 0.1], radius = 0.08 } }", "pattern = \"surface.####.vdb\"", 1),
        &tmp.0,
    );
    let band = read_surface(&tmp.0.join("surface.0001.vdb"));
    let radius = (3.0 * n as f64 * spacing.powi(3) / (4.0 * std::f64::consts::PI)).cbrt();
    let centre = glam::DVec3::new(0.0, 0.0, 0.1);
    let (worst, mean, count) = deviation(&band, 2.0, |x| x.distance(centre) - radius, |_| true);
    println!("sphere (r {radius:.5} m): |φ − d_sphere| ≤ {worst:.3} voxel, mean {mean:+.3} voxel over {count} voxels");
    assert!(count > 1000, "{count}");
    assert!(worst < 0.5, "{worst}");
    assert!(mean.abs() < 0.1, "{mean}");
}

#[test]
fn the_level_set_is_clipped_at_the_ground() {
    // A lattice block whose bottom layer sits a quarter spacing above the ground (where settled
    // particles rest): the union of spheres reaches a quarter spacing under the ground, and the
    // clip makes the melt's bottom face the ground's. Under the middle of the bottom face, the
    // exact distance of the clipped solid is −z (above the ground, up to the block's middle) and
    // |z| below it: within 0.1 voxel on the band, and the mesh has no vertex under the ground.
    use viscomelt::export::vdb::{LevelSetBuilder, LevelSetSettings, clip::Colliders};
    let spacing = 0.01f64;
    let text = scene_text(spacing, "{ box = { min = [0.0, 0.0, 0.0], max = [0.1, 0.1, 0.1] } }", "pattern = \"surface.####.vdb\"", 1)
        + "[[collider]]\nground = { height = 0.0 }\n";
    let scene = common::scene(&text);
    let settings = LevelSetSettings::for_scene(&scene).unwrap();
    let voxel = settings.voxel_size;
    let colliders = Colliders::for_scene(&scene).unwrap();
    let mut positions = Vec::new();
    for i in 0..10 {
        for j in 0..10 {
            for k in 0..10 {
                let p = glam::DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.25) * spacing;
                positions.push(p.as_vec3());
            }
        }
    }
    let unclipped = LevelSetBuilder::new(settings.clone()).unwrap();
    let clipped = LevelSetBuilder::new(settings).unwrap().with_colliders(colliders);
    // Voxel centres from 2 voxels under the ground to 2 above (the band is 3 voxels each side).
    let column: Vec<[f64; 3]> = (-2..=2).map(|k| [0.05, 0.05, f64::from(k) * voxel]).collect();
    let below = unclipped.build(1, &positions, None).unwrap().sample(&column).unwrap();
    // Without the clip the bottom face is a quarter spacing (half a voxel) under the ground.
    assert!((f64::from(below[2]) + 0.5 * voxel).abs() < 0.15 * voxel, "{below:?}");
    let level_set = clipped.build(1, &positions, None).unwrap();
    let phi = level_set.sample(&column).unwrap();
    for (p, &phi) in column.iter().zip(&phi) {
        let exact = -p[2];
        println!("z {:+.4} m: φ {phi:+.5} m, exact {exact:+.5} m", p[2]);
        assert!((f64::from(phi) - exact).abs() < 0.1 * voxel, "at z = {}: {phi} vs {exact}", p[2]);
    }
    // Everywhere under the ground within the band, over the whole bottom face and beyond it: outside.
    let mut under = Vec::new();
    for i in -4..=24 {
        for j in -4..=24 {
            for k in 1..=2 {
                under.push([f64::from(i) * voxel, f64::from(j) * voxel, -f64::from(k) * voxel]);
            }
        }
    }
    let phi_under = level_set.sample(&under).unwrap();
    let worst = under.iter().zip(&phi_under).map(|(p, &phi)| f64::from(phi) + p[2]).fold(f64::INFINITY, f64::min);
    assert!(worst > -0.1 * voxel, "φ + z under the ground down to {worst}");
    let mesh = level_set.to_mesh(0.0).unwrap();
    let lowest = mesh.points.iter().map(|p| f64::from(p[2])).fold(f64::INFINITY, f64::min);
    println!("lowest mesh vertex z {lowest:+.6} m");
    assert!(lowest > -0.01 * voxel, "{lowest}");
}

#[test]
fn the_level_set_does_not_depend_on_the_thread_count() {
    // A lattice ball against the ground, clipped, filtered and eroded, built in rayon pools of 1 and 3
    // threads: every active voxel and its value bit for bit the same (the rasteriser's passes are
    // gathers over leaves; the .vdb files themselves carry a fresh UUID each, so values are compared).
    use viscomelt::export::vdb::{LevelSetBuilder, LevelSetSettings, clip::Colliders};
    let text = scene_text(0.01, "{ sphere = { center = [0.0, 0.0, 0.05], radius = 0.06 } }", "pattern = \"surface.####.vdb\"", 1)
        + "[[collider]]\nground = { height = 0.0 }\n";
    let scene = common::scene(&text);
    let settings = LevelSetSettings::for_scene(&scene).unwrap();
    let voxel = settings.voxel_size;
    let positions = viscomelt::bench::lattice_ball(0.01, 0.06);
    let positions: Vec<glam::Vec3> = positions.iter().map(|p| *p + glam::Vec3::new(0.0, 0.0, 0.05)).collect();
    let build = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let builder = LevelSetBuilder::new(settings.clone()).unwrap().with_colliders(Colliders::for_scene(&scene).unwrap());
            let level_set = builder.build(1, &positions, None).unwrap();
            let voxels = level_set.active_voxels().unwrap();
            let centres: Vec<[f64; 3]> = voxels.iter().map(|v| v.map(|c| f64::from(c) * voxel)).collect();
            let values: Vec<u32> = level_set.sample(&centres).unwrap().iter().map(|v| v.to_bits()).collect();
            (builder.erosion().to_bits(), voxels, values)
        })
    };
    let (one, three) = (build(1), build(3));
    assert!(one.1.len() > 1000, "{}", one.1.len());
    assert!(one == three, "1 and 3 threads differ");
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
    // 1 mm spheres on 5 mm voxels: the grid cannot resolve them.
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
    let options = RunOptions { out_dir: Some(tmp.0.clone()), ..RunOptions::default() };
    let error = run_scene(&scene, &options, &mut |_| ControlFlow::Continue(())).expect_err("the run must fail");
    let message = error.to_string();
    assert!(message.contains("[output] field `vdb`") && message.contains("vdb"), "{message}");
    assert!(!tmp.0.join("vdb").is_dir());
}
