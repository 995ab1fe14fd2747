//! `viscomelt preview` on known scenes: a sphere of particles (splats) and, with OpenVDB, the level
//! set of a sphere (meshed and rasterised). The silhouette's pixel area is checked against the
//! projected area of the sphere under the sheet's camera, and the colour at a known temperature
//! against the colour map.

use std::path::PathBuf;

use glam::Vec3;
use viscomelt::cache::PointCache;
use viscomelt::export::{PointAttributes, PointsFrame, StageSettings, UsdCacheWriter};
use viscomelt::preview::{PreviewOptions, render_contact_sheet, temperature_colour};

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("viscomelt-preview-test-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `n` points spread evenly over a sphere (a Fibonacci lattice).
fn sphere_shell(centre: Vec3, radius: f32, n: usize) -> Vec<Vec3> {
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f32;
            centre + radius * Vec3::new(r * a.cos(), r * a.sin(), z)
        })
        .collect()
}

/// Projected area (pixels) of a sphere of `radius` centred on the camera's axis at `distance`.
fn projected_disc_area(focal: f32, radius: f32, distance: f32) -> f32 {
    let r = focal * (radius / distance).asin().tan();
    std::f32::consts::PI * r * r
}

fn write_cache(dir: &std::path::Path, positions: &[Vec3], width: f32, temperature: f32, volume: Option<&str>) -> PathBuf {
    let stage = dir.join("melt.usd");
    let attributes = PointAttributes { velocity: false, temperature: true, phase: false };
    let mut writer = UsdCacheWriter::create(&stage, StageSettings { fps: 24.0, start_frame: 1, object_names: vec!["ball".into()], attributes }).unwrap();
    if volume.is_some() {
        writer.declare_volume(&[viscomelt::export::VolumeField::Surface], 0.1).unwrap();
    }
    let ids: Vec<i64> = (0..positions.len() as i64).collect();
    let temperatures = vec![temperature; positions.len()];
    let frame = PointsFrame { positions, velocities: None, ids: &ids, width, temperature: Some(&temperatures), phase: None };
    writer.write_frame_with_volume(1, &[frame], volume).unwrap();
    stage
}

#[test]
fn splat_sphere_silhouette_and_colour() {
    let dir = temp_dir("splats");
    let (centre, radius, width) = (Vec3::new(0.0, 0.0, 0.2), 0.1f32, 0.006f32);
    // 30,000 points: about 2 mm apart, so 3 mm splats overlap into a closed shell.
    let stage = write_cache(&dir, &sphere_shell(centre, radius, 30_000), width, 50.0, None);
    let cache = PointCache::open(&stage).unwrap();
    let options = PreviewOptions { frames: vec![1], temperature_range: Some((20.0, 80.0)), ..Default::default() };
    let sheet = render_contact_sheet(&cache, &options).unwrap();
    assert_eq!((sheet.image.width, sheet.image.height), (640, 360));
    assert_eq!(sheet.surfaces, [false]);
    // The union of the splats is a sphere of radius + width/2, centred on the camera's axis.
    let camera = sheet.camera;
    let expected = projected_disc_area(camera.focal, radius + 0.5 * width, camera.eye.distance(centre));
    let measured = sheet.covered_pixels[0] as f32;
    println!("splats: silhouette {measured} px, projected sphere {expected:.0} px");
    assert!((measured / expected - 1.0).abs() < 0.03, "silhouette {measured} px, projected sphere {expected:.0} px");

    // At the image centre the surface shows the colour map's colour at (50 - 20) / 60 = 0.5, scaled
    // by the shading alone: the same ratio in every channel (to 8-bit rounding).
    let base = temperature_colour(0.5);
    let pixel = sheet.image.pixel(320, 180).map(|c| c as f32 / 255.0);
    let ratios: Vec<f32> = (0..3).map(|c| pixel[c] / base[c]).collect();
    for c in 0..3 {
        assert!((ratios[c] - ratios[0]).abs() < 0.03 * ratios[0] + 1.5 / 255.0 / base[c], "pixel {pixel:?} is not a shade of {base:?}");
    }
    println!("centre pixel {pixel:?}, colour map {base:?}, channel ratios {ratios:?}");
    assert!(ratios[0] > 0.3 && ratios[0] <= 1.0, "shading factor {}", ratios[0]);
    // A hotter sphere maps to a brighter, yellower colour.
    let hot = temperature_colour(1.0);
    assert!(hot[1] > base[1] && hot[0] >= base[0]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(feature = "openvdb")]
#[test]
fn level_set_sphere_silhouette() {
    use viscomelt_openvdb::{LeafBuffer, LevelSet};
    let dir = temp_dir("levelset");
    let (centre, radius) = (Vec3::new(0.0, 0.0, 0.2), 0.08f32);
    // The sphere's exact signed distance on the leaves its band (3 voxels) touches.
    let (voxel, band) = (0.004f32, 3.0 * 0.004f32);
    let reach = ((radius + band) / voxel / 8.0).ceil() as i32 + 1;
    let centre_leaf = (centre / voxel / 8.0).floor().as_ivec3();
    type OwnedLeaf = ([i32; 3], Box<[f32; 512]>, [u64; 8]);
    let mut leaves: Vec<OwnedLeaf> = Vec::new();
    for lx in -reach..=reach {
        for ly in -reach..=reach {
            for lz in -reach..=reach {
                let origin = [8 * (centre_leaf.x + lx), 8 * (centre_leaf.y + ly), 8 * (centre_leaf.z + lz)];
                let (mut values, mut active) = (Box::new([0.0f32; 512]), [0u64; 8]);
                for (n, value) in values.iter_mut().enumerate() {
                    let index = [origin[0] + (n >> 6) as i32, origin[1] + ((n >> 3) & 7) as i32, origin[2] + (n & 7) as i32];
                    let phi = (Vec3::new(index[0] as f32, index[1] as f32, index[2] as f32) * voxel).distance(centre) - radius;
                    *value = phi.clamp(-band, band);
                    if phi.abs() < band {
                        active[n / 64] |= 1 << (n % 64);
                    }
                }
                if active.iter().any(|&word| word != 0) {
                    leaves.push((origin, values, active));
                }
            }
        }
    }
    let buffers: Vec<LeafBuffer<'_>> = leaves.iter().map(|(origin, values, active)| LeafBuffer { origin: *origin, values, active: *active }).collect();
    let level_set = LevelSet::from_leaves(&buffers, f64::from(voxel), 3.0).unwrap();
    level_set.write(&dir.join("surface.0001.vdb")).unwrap();
    let stage = write_cache(&dir, &[centre], 0.01, 50.0, Some("surface.0001.vdb"));
    let cache = PointCache::open(&stage).unwrap();
    let sheet = render_contact_sheet(&cache, &PreviewOptions { frames: vec![1], ..Default::default() }).unwrap();
    assert_eq!(sheet.surfaces, [true]);
    let camera = sheet.camera;
    let expected = projected_disc_area(camera.focal, radius, camera.eye.distance(centre));
    let measured = sheet.covered_pixels[0] as f32;
    println!("level set: silhouette {measured} px, projected sphere {expected:.0} px");
    assert!((measured / expected - 1.0).abs() < 0.03, "silhouette {measured} px, projected sphere {expected:.0} px");
    let _ = std::fs::remove_dir_all(&dir);
}
