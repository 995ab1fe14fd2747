//! Mesh import, winding number and particle sampling against known numbers.
//!
//! Lattice volume tolerance. A lattice point stands for the cube cell of side `s` around it, so
//! `N s³` differs from the true volume only through cells the surface cuts. If the surface is nearly
//! planar within a cell, the cell's error lies in [−s³/2, s³/2] (the side of a plane holding the cell
//! centre holds at least half the cell), and a surface of area A cuts at most √3·A/s² cells (a plane
//! with unit normal n cuts (|n_x| + |n_y| + |n_z|)/s² ≤ √3/s² cells per unit area). The worst case is
//! therefore (√3/2)·A·s, reached only when every cut cell errs the same way. On a curved surface the
//! cut cells sit at all offsets and their errors have both signs: modelled as uniform in
//! [−s³/2, s³/2] (standard deviation s³/√12) and independent, they sum to a standard deviation of
//! s³/√12 · √(√3·A/s²). Where the solid is symmetric about the lattice's own symmetry point, cells
//! come in groups of up to m mirror images with the same error, which multiplies the variance by at
//! most m: m = 1 for the bunny and the cow, 4 for the icosphere (its four lattice symmetries), 48
//! for a ball (the cube's symmetry group; a primitive's lattice starts at its bounds, so it is always
//! centred), 8 · height/s for an axis-aligned cylinder (8 in-plane images, every layer alike). The
//! tests assert six such standard deviations at two spacings each.

mod common;

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use glam::Affine3A;
use viscomelt::mesh::{
    self, Axis, LatticeSample, MeshError, Primitive, TriMesh, Vec3, WindingNumber,
};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn bunny_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/bunny.off")
}

fn load(path: &Path) -> TriMesh {
    mesh::load(path).unwrap_or_else(|error| panic!("{error}"))
}

/// A scratch directory unique to this test process and test name.
fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("viscomelt-mesh-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// Scales about the bounds' centre so the largest extent is `size` (the scene's `fit_size`).
fn fit_size(mesh: &TriMesh, size: f32) -> TriMesh {
    let (min, max) = mesh.bounds();
    let scale = size / (max - min).max_element();
    mesh.transformed(
        Affine3A::from_scale(Vec3::splat(scale)) * Affine3A::from_translation(-(min + max) * 0.5),
    )
}

fn lattice_volume(sample: &LatticeSample, spacing: f32) -> f64 {
    sample.positions.len() as f64 * f64::from(spacing).powi(3)
}

fn assert_lattice_volume(
    name: &str,
    sample: &LatticeSample,
    spacing: f32,
    (volume, area): (f64, f64),
    symmetry: f64,
) {
    let measured = lattice_volume(sample, spacing);
    let tolerance = common::lattice_tolerance(area, f64::from(spacing), symmetry);
    let worst_case = 3f64.sqrt() / 2.0 * area * f64::from(spacing);
    let error = (measured - volume).abs();
    println!(
        "{name} at {spacing}: {} particles, volume {measured:.6e} vs {volume:.6e}, error {:.3}% \
         (tolerance {:.3}%, worst case {:.2}%)",
        sample.positions.len(),
        100.0 * error / volume,
        100.0 * tolerance / volume,
        100.0 * worst_case / volume
    );
    assert!(
        error <= tolerance,
        "{name} at spacing {spacing}: error {error:e} > tolerance {tolerance:e}"
    );
}

/// Deterministic pseudo-random numbers in [0, 1).
fn random_sequence(seed: u64) -> impl FnMut() -> f32 {
    let mut state = seed;
    move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn random_points(bounds: (Vec3, Vec3), count: usize, seed: u64) -> Vec<Vec3> {
    let (min, max) = bounds;
    let margin = 0.1 * (max - min);
    let mut random = random_sequence(seed);
    (0..count)
        .map(|_| {
            min - margin + (max - min + 2.0 * margin) * Vec3::new(random(), random(), random())
        })
        .collect()
}

#[test]
fn sphere_primitive_volume() {
    let radius = 0.5;
    let sphere = Primitive::Sphere {
        center: Vec3::new(0.1, -0.2, 0.3),
        radius,
    };
    let exact = 4.0 / 3.0 * PI * f64::from(radius).powi(3);
    assert!((sphere.volume() - exact).abs() < 1e-12);
    let area = 4.0 * PI * f64::from(radius).powi(2);
    for spacing in [0.02, 0.01] {
        let sample = mesh::sample_primitive(&sphere, spacing);
        assert_eq!(sample.ambiguous, 0);
        assert!(sample.positions.iter().all(|&p| sphere.contains(p)));
        assert_lattice_volume("sphere primitive", &sample, spacing, (exact, area), 48.0);
    }
}

#[test]
fn box_and_cylinder_primitives() {
    let cuboid = Primitive::Box {
        min: Vec3::new(-0.1, 0.0, 0.2),
        max: Vec3::new(0.3, 0.1, 0.25),
    };
    // Sides that are multiples of the spacing sample exactly.
    let sample = mesh::sample_primitive(&cuboid, 0.05);
    assert_eq!(sample.positions.len(), 8 * 2);
    assert!((lattice_volume(&sample, 0.05) - cuboid.volume()).abs() < 1e-9);
    let cylinder = Primitive::Cylinder {
        base: Vec3::ZERO,
        axis: Axis::Z,
        radius: 0.1,
        height: 0.3,
    };
    let area = 2.0 * PI * 0.1 * 0.3 + 2.0 * PI * 0.01;
    for spacing in [0.01f32, 0.005] {
        let sample = mesh::sample_primitive(&cylinder, spacing);
        let layers = 0.3 / f64::from(spacing);
        assert_eq!(
            sample.positions.len() % layers.round() as usize,
            0,
            "every layer alike"
        );
        assert_lattice_volume(
            "cylinder primitive",
            &sample,
            spacing,
            (cylinder.volume(), area),
            8.0 * layers,
        );
    }
}

#[test]
fn sphere_meshes_volume() {
    for name in ["sphere.stl", "sphere.ply"] {
        let sphere = load(&data(name));
        let volume = sphere.signed_volume();
        // An icosphere of radius 0.5 (two subdivisions) is about 3.4% smaller than the ball.
        assert!(
            (volume / (PI / 6.0) - 0.966).abs() < 0.002,
            "{name}: {volume}"
        );
        for spacing in [0.05, 0.02] {
            let sample = mesh::sample_mesh(&sphere, spacing).expect("samples");
            assert_eq!(
                sample.ambiguous, 0,
                "{name}: a closed mesh has no undecidable points"
            );
            assert_lattice_volume(name, &sample, spacing, (volume, sphere.surface_area()), 4.0);
        }
    }
}

#[test]
fn bunny_and_cow_volume() {
    for (path, spacings) in [
        (bunny_path(), [0.006, 0.004]),
        (data("cow.off"), [0.004, 0.003]),
    ] {
        let mesh = fit_size(&load(&path), 0.2);
        let (min, max) = mesh.bounds();
        assert!(((max - min).max_element() - 0.2).abs() < 1e-6);
        let volume = mesh.signed_volume();
        for spacing in spacings {
            let sample = mesh::sample_mesh(&mesh, spacing).expect("samples");
            assert_eq!(sample.ambiguous, 0);
            let name = path.display().to_string();
            assert_lattice_volume(&name, &sample, spacing, (volume, mesh.surface_area()), 1.0);
        }
    }
}

#[test]
fn data_meshes_are_closed_manifolds() {
    // (file, vertices, triangles, genus)
    for (path, vertices, triangles, genus) in [
        (bunny_path(), 37706, 75408, 0),
        (data("cow.off"), 2904, 5804, 0),
        (data("eight.off"), 315, 634, 2),
        (data("sphere.stl"), 162, 320, 0),
        (data("sphere.ply"), 162, 320, 0),
    ] {
        let mesh = load(&path);
        let topology = mesh.topology();
        assert_eq!(
            (topology.vertices, topology.triangles),
            (vertices, triangles),
            "{}",
            path.display()
        );
        assert!(
            topology.is_closed() && topology.is_oriented(),
            "{}: {topology:?}",
            path.display()
        );
        assert_eq!(topology.degenerate_triangles, 0);
        assert_eq!(topology.components, 1);
        assert_eq!(topology.genus(), Some(genus), "{}", path.display());
        assert!(
            mesh.signed_volume() > 0.0,
            "{} is outward oriented",
            path.display()
        );
    }
}

#[test]
fn winding_number_is_integer_away_from_the_surface() {
    for (path, spacing) in [
        (data("cow.off"), 0.005),
        (data("eight.off"), 0.005),
        (bunny_path(), 0.008),
    ] {
        let mesh = fit_size(&load(&path), 0.2);
        let winding = WindingNumber::new(&mesh);
        assert!(winding.is_closed());
        let sample = mesh::sample_mesh(&mesh, spacing).expect("samples");
        let interior: Vec<Vec3> = sample
            .positions
            .iter()
            .copied()
            .filter(|&p| winding.closest_point(p).distance > 0.005)
            .step_by(7)
            .take(40)
            .collect();
        assert!(
            interior.len() >= 10,
            "{}: {} deep interior points",
            path.display(),
            interior.len()
        );
        let exterior: Vec<Vec3> = random_points(mesh.bounds(), 400, 3)
            .into_iter()
            .filter(|&p| winding.closest_point(p).distance > 0.005 && winding.at(p) < 0.5)
            .take(40)
            .collect();
        for (points, expected) in [(&interior, 1.0), (&exterior, 0.0)] {
            for (index, &point) in points.iter().enumerate() {
                assert!(
                    (winding.at(point) - expected).abs() < 1e-6,
                    "{}: {point}",
                    path.display()
                );
                if index < 5 {
                    let exact = winding.exact_at(point);
                    assert!(
                        (exact - expected).abs() < 1e-6,
                        "{}: exact {exact} at {point}",
                        path.display()
                    );
                }
            }
        }
    }
}

/// The raw accelerated winding number (Barill et al. 2018 far field at β = 2) against the exact
/// per-triangle sum. Stated tolerance: 1e-2 on any point, 2e-3 on average (measured on the bunny:
/// about 5e-3 and 1e-3).
#[test]
fn fast_winding_number_matches_exact_sum() {
    let mut open_sphere = load(&data("sphere.stl"));
    open_sphere
        .triangles
        .retain(|triangle| !triangle.contains(&0));
    for (name, mesh, count) in [
        ("cow", fit_size(&load(&data("cow.off")), 0.2), 400),
        ("bunny", fit_size(&load(&bunny_path()), 0.2), 60),
        ("open sphere", open_sphere, 400),
    ] {
        let winding = WindingNumber::new(&mesh);
        let mut worst = 0.0f64;
        let mut total = 0.0;
        let points = random_points(mesh.bounds(), count, 11);
        for &point in &points {
            let error = (winding.approximate_at(point) - winding.exact_at(point)).abs();
            worst = worst.max(error);
            total += error;
        }
        let mean = total / points.len() as f64;
        println!("{name}: far-field error max {worst:.2e}, mean {mean:.2e}");
        assert!(
            worst < 1e-2 && mean < 2e-3,
            "{name}: max {worst:e}, mean {mean:e}"
        );
    }
}

fn write_ascii_stl(mesh: &TriMesh, path: &Path) {
    let mut text = String::from("solid sphere\n");
    for triangle in &mesh.triangles {
        let [a, b, c] = triangle.map(|index| mesh.vertices[index as usize]);
        let normal = (b - a).cross(c - a).normalize_or_zero();
        text += &format!(
            "  facet normal {} {} {}\n    outer loop\n",
            normal.x, normal.y, normal.z
        );
        for corner in [a, b, c] {
            // Display prints the shortest text that reads back to the same f32.
            text += &format!("      vertex {} {} {}\n", corner.x, corner.y, corner.z);
        }
        text += "    endloop\n  endfacet\n";
    }
    text += "endsolid sphere\n";
    std::fs::write(path, text).expect("write ascii STL");
}

#[test]
fn stl_ascii_and_binary_load_identical_geometry() {
    let binary = load(&data("sphere.stl"));
    let dir = scratch("stl");
    let ascii_path = dir.join("sphere_ascii.STL");
    write_ascii_stl(&binary, &ascii_path);
    let ascii = load(&ascii_path);
    assert_eq!(ascii.vertices, binary.vertices);
    assert_eq!(ascii.triangles, binary.triangles);
    assert_eq!(ascii.signed_volume(), binary.signed_volume());
}

fn write_off(mesh: &TriMesh, path: &Path) {
    let mut text = format!(
        "OFF\n# written by the mesh test\n{} {} 0\n",
        mesh.vertices.len(),
        mesh.triangles.len()
    );
    for vertex in &mesh.vertices {
        text += &format!("{} {} {}\n", vertex.x, vertex.y, vertex.z);
    }
    for [a, b, c] in &mesh.triangles {
        text += &format!("3 {a} {b} {c}\n");
    }
    std::fs::write(path, text).expect("write OFF");
}

/// Binary little-endian PLY with a per-vertex `temperature` equal to the vertex's x coordinate.
fn write_binary_ply(mesh: &TriMesh, path: &Path) {
    let header = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\nproperty float y\n\
         property float z\nproperty float temperature\nelement face {}\n\
         property list uchar int vertex_indices\nend_header\n",
        mesh.vertices.len(),
        mesh.triangles.len()
    );
    let mut bytes = header.into_bytes();
    for vertex in &mesh.vertices {
        for value in [vertex.x, vertex.y, vertex.z, vertex.x] {
            bytes.extend(value.to_le_bytes());
        }
    }
    for triangle in &mesh.triangles {
        bytes.push(3);
        for index in triangle {
            bytes.extend((*index as i32).to_le_bytes());
        }
    }
    std::fs::write(path, bytes).expect("write binary PLY");
}

#[test]
fn off_ply_and_stl_spheres_agree() {
    let ply = load(&data("sphere.ply"));
    let stl = load(&data("sphere.stl"));
    let dir = scratch("formats");
    let off_path = dir.join("sphere.off");
    write_off(&ply, &off_path);
    let off = load(&off_path);
    assert_eq!(off.vertices, ply.vertices);
    assert_eq!(off.signed_volume(), ply.signed_volume());
    assert!((ply.signed_volume() - stl.signed_volume()).abs() < 1e-6 * ply.signed_volume());
    assert!((ply.surface_area() - stl.surface_area()).abs() < 1e-6 * ply.surface_area());

    let binary_path = dir.join("sphere_binary.Ply");
    write_binary_ply(&ply, &binary_path);
    let binary = load(&binary_path);
    assert_eq!(binary.vertices, ply.vertices);
    assert_eq!(binary.triangles, ply.triangles);
    let values = binary
        .vertex_values
        .as_ref()
        .expect("temperature read into vertex_values");
    assert!(
        binary
            .vertices
            .iter()
            .zip(values)
            .all(|(vertex, &value)| value == vertex.x)
    );
    assert!(ply.vertex_values.is_none());
}

#[test]
fn obj_loads_polygons_and_groups() {
    let dir = scratch("obj");
    let path = dir.join("cube.obj");
    // A unit cube as six quads in two groups: fan-triangulated and welded into a closed mesh.
    let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nv 0 0 1\nv 1 0 1\nv 0 1 1\nv 1 1 1\n\
                o bottom\nf 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\no top\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n";
    std::fs::write(&path, text).expect("write OBJ");
    let cube = load(&path);
    assert_eq!(cube.triangles.len(), 12);
    assert!((cube.signed_volume() - 1.0).abs() < 1e-12);
    assert!(cube.topology().is_closed(), "{:?}", cube.topology());
}

#[test]
fn obj_corner_forms_relative_indices_and_continuations() {
    let name = Path::new("forms.obj");
    // The unit cube again: texture and normal indices skipped, relative indices, a continued line,
    // comments, and statements the loader ignores.
    let text = "mtllib cube.mtl # no file needed\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nv 0 0 1\nv 1 0 1\nv 0 1 1\nv 1 1 1 1.0\n\
                vt 0 0\nvn 0 0 1\ng sides\nusemtl wax\ns 1\nf 1/1 3/1 4/1 2/1\nf 5//1 6//1 8//1 7//1\nf 1/1/1 2/1/1 \\\n 6/1/1 5/1/1\n\
                f -6 -2 -1 -5\nf -8 -4 -2 -6\nf -7 -5 -1 -3\nl 1 2\np 3\n";
    let cube = mesh::load_bytes(name, text.as_bytes()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((cube.vertices.len(), cube.triangles.len()), (8, 12));
    assert!((cube.signed_volume() - 1.0).abs() < 1e-12);
    assert!(cube.topology().is_closed() && cube.topology().is_oriented());
    for (text, expected) in [
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n", "(line 4): OBJ: face corner `0`: vertex indices start at 1"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x/1\n", "(line 4): OBJ: face corner `x/1`: the vertex index is not an integer"),
        ("v 0 0 0\nv 1 0 zero\n", "(line 2): OBJ: vertex 2: expected x y z, found `v 1 0 zero`"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 -4/-13\n", "face 1 refers to vertex -1, but there are only 3 vertices"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "face 0 refers to vertex 3, but there are only 3 vertices"),
    ] {
        let error = mesh::load_bytes(name, text.as_bytes()).expect_err(text).to_string();
        assert!(error.starts_with("cannot parse forms.obj") || error.starts_with("forms.obj"), "{error}");
        assert!(error.contains(expected), "{text:?}: {error}");
    }
}

#[test]
fn bad_files_give_the_right_error() {
    let dir = scratch("errors");
    let write = |name: &str, bytes: &[u8]| {
        let path = dir.join(name);
        std::fs::write(&path, bytes).expect("write test file");
        path
    };
    let mut random = random_sequence(5);
    let garbage: Vec<u8> = (0..3000).map(|_| (random() * 256.0) as u8).collect();
    type Expectation = fn(&MeshError) -> bool;
    let cases: Vec<(PathBuf, Expectation)> = vec![
        (write("empty.off", b""), |e| {
            matches!(e, MeshError::Empty { .. })
        }),
        (write("empty.stl", b""), |e| {
            matches!(e, MeshError::Empty { .. })
        }),
        (write("blank.ply", b"  \n"), |e| {
            matches!(e, MeshError::Empty { .. })
        }),
        (write("empty.obj", b""), |e| {
            matches!(e, MeshError::Empty { .. })
        }),
        (write("garbage.stl", &garbage), |e| {
            matches!(e, MeshError::Parse { .. })
        }),
        (write("garbage.off", &garbage), |e| {
            matches!(e, MeshError::Parse { .. })
        }),
        (write("garbage.ply", &garbage), |e| {
            matches!(e, MeshError::Parse { .. })
        }),
        (write("garbage.obj", &garbage), |e| {
            matches!(e, MeshError::Parse { .. })
        }),
        (
            write("nan.off", b"OFF\n3 1 0\n0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n"),
            |e| matches!(e, MeshError::NonFiniteVertex { index: 1, .. }),
        ),
        (
            write(
                "range.off",
                b"OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 3\n",
            ),
            |e| {
                matches!(
                    e,
                    MeshError::IndexOutOfRange {
                        face: 1,
                        index: 3,
                        vertex_count: 3,
                        ..
                    }
                )
            },
        ),
        (
            write(
                "negative.off",
                b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n",
            ),
            |e| {
                matches!(
                    e,
                    MeshError::IndexOutOfRange {
                        face: 0,
                        index: -1,
                        ..
                    }
                )
            },
        ),
        (write("truncated.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n"), |e| {
            matches!(e, MeshError::Parse { line: Some(4), .. })
        }),
        (
            write("flat.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n"),
            |e| matches!(e, MeshError::Empty { .. }),
        ),
        (write("mesh.3ds", b"3ds"), |e| {
            matches!(e, MeshError::UnsupportedFormat { .. })
        }),
        (dir.join("missing.obj"), |e| {
            matches!(e, MeshError::Io { .. })
        }),
    ];
    for (path, is_expected) in cases {
        let error = mesh::load(&path).expect_err(&path.display().to_string());
        let message = error.to_string();
        let file_name = path
            .file_name()
            .and_then(|name| name.to_str())
            .unwrap_or_default();
        println!("{message}");
        assert!(
            is_expected(&error),
            "{}: unexpected {error:?}",
            path.display()
        );
        assert!(
            message.contains(file_name),
            "message {message:?} does not name {file_name}"
        );
    }
}

#[test]
fn open_sphere_still_samples() {
    let closed = load(&data("sphere.stl"));
    let mut open = closed.clone();
    // Remove the five triangles around the pole vertex 0 at (0, 0.5, 0): a pentagonal hole.
    open.triangles.retain(|triangle| !triangle.contains(&0));
    assert_eq!(open.triangles.len(), closed.triangles.len() - 5);
    let topology = open.topology();
    assert_eq!(topology.boundary_edges, 5);
    assert!(!topology.is_closed());
    assert!(!WindingNumber::new(&open).is_closed());

    // The winding number closes the hole with its w = ½ surface, which ends on the hole's rim, so
    // what is undecidable is at most the pentagonal pyramid cut off with the five triangles; the
    // tolerance adds that pyramid and every ambiguous lattice cell to the closed-mesh tolerance.
    let removed = TriMesh::from_arrays(
        closed.vertices.clone(),
        closed
            .triangles
            .iter()
            .copied()
            .filter(|t| t.contains(&0))
            .collect(),
        None,
    )
    .expect("cap");
    let pyramid = {
        // Cone from the pole to the rim plane: one third of base area × height.
        let rim: Vec<Vec3> = removed
            .triangles
            .iter()
            .flat_map(|t| t.iter().copied())
            .filter(|&index| index != 0)
            .map(|index| closed.vertices[index as usize])
            .collect();
        let rim_y = rim.iter().map(|v| v.y).sum::<f32>() / rim.len() as f32;
        let base_area: f64 = removed
            .triangles
            .iter()
            .map(|&[a, b, c]| {
                let flat = |index: u32| {
                    let v = closed.vertices[index as usize];
                    Vec3::new(v.x, rim_y, v.z)
                };
                0.5 * f64::from((flat(b) - flat(a)).cross(flat(c) - flat(a)).length())
            })
            .sum();
        base_area * f64::from(closed.vertices[0].y - rim_y) / 3.0
    };
    for spacing in [0.05f32, 0.02] {
        let sample = mesh::sample_mesh(&open, spacing).expect("an open mesh still samples");
        let measured = lattice_volume(&sample, spacing);
        let volume = closed.signed_volume();
        let tolerance = common::lattice_tolerance(closed.surface_area(), f64::from(spacing), 4.0)
            + pyramid
            + sample.ambiguous as f64 * f64::from(spacing).powi(3);
        println!(
            "open sphere at {spacing}: {} particles, {} ambiguous, error {:.3}% (tolerance {:.3}%)",
            sample.positions.len(),
            sample.ambiguous,
            100.0 * (measured - volume).abs() / volume,
            100.0 * tolerance / volume
        );
        assert!((measured - volume).abs() <= tolerance);
    }
}

#[test]
fn vertex_values_interpolate_from_the_nearest_face() {
    // Unit cube with the vertex value equal to the x coordinate.
    let vertices: Vec<Vec3> = (0..8)
        .map(|i| Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32))
        .collect();
    let triangles = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    let mut cube = TriMesh::from_arrays(vertices, triangles, None).expect("cube");
    let values: Vec<f32> = cube.vertices.iter().map(|v| v.x).collect();
    cube.set_vertex_values(values.clone())
        .expect("one value per vertex");
    let winding = WindingNumber::new(&cube);
    let mut random = random_sequence(9);
    for _ in 0..200 {
        let (u, v) = (0.1 + 0.8 * random(), 0.1 + 0.8 * random());
        let depth = 0.05 * random();
        // (interior point near the face, value of the face's linear function at its projection)
        for (point, expected) in [
            (Vec3::new(u, depth, v), u),
            (Vec3::new(u, 1.0 - depth, v), u),
            (Vec3::new(u, v, depth), u),
            (Vec3::new(u, v, 1.0 - depth), u),
            (Vec3::new(depth, u, v), 0.0),
            (Vec3::new(1.0 - depth, u, v), 1.0),
        ] {
            let value = winding.interpolate_vertex_values(point, &values);
            assert!(
                (value - expected).abs() < 1e-5,
                "{point}: {value} vs {expected}"
            );
            let closest = winding.closest_point(point);
            assert!((closest.distance - depth).abs() < 1e-5);
            assert!((closest.barycentric.element_sum() - 1.0).abs() < 1e-5);
        }
    }
}

#[test]
fn surface_samples_for_colliders() {
    let sphere = load(&data("sphere.ply"));
    let spacing = 0.05;
    let points = sphere.sample_surface(spacing);
    let per_area = points.len() as f64 * f64::from(spacing).powi(2) / sphere.surface_area();
    assert!(
        (0.8..1.25).contains(&per_area),
        "{} points: {per_area} per spacing²",
        points.len()
    );
    let winding = WindingNumber::new(&sphere);
    assert!(
        points
            .iter()
            .all(|&p| winding.closest_point(p).distance < 1e-5)
    );
}
