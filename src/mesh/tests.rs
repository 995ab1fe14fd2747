//! Unit tests of the mesh module's internals; the numbers against real meshes are in tests/mesh.rs.

use glam::{Affine3A, DVec3, Vec3};

use super::bvh::closest_on_triangle;
use super::load::parse_off_text;
use super::*;

/// Unit cube [0, 1]³ with outward (counter-clockwise from outside) triangles.
fn cube() -> TriMesh {
    let vertices = (0..8)
        .map(|i| Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32))
        .collect();
    let triangles = vec![
        [0, 2, 1],
        [1, 2, 3], // z = 0
        [4, 5, 6],
        [5, 7, 6], // z = 1
        [0, 1, 4],
        [1, 5, 4], // y = 0
        [2, 6, 3],
        [3, 6, 7], // y = 1
        [0, 4, 2],
        [2, 4, 6], // x = 0
        [1, 3, 5],
        [3, 7, 5], // x = 1
    ];
    TriMesh::from_arrays(vertices, triangles, None).expect("valid cube")
}

/// Deterministic pseudo-random numbers in [0, 1) (64-bit LCG, high bits).
fn random_sequence(seed: u64) -> impl FnMut() -> f32 {
    let mut state = seed;
    move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 40) as f32 / (1u64 << 24) as f32
    }
}

#[test]
fn cube_measures_and_topology() {
    let cube = cube();
    assert!((cube.signed_volume() - 1.0).abs() < 1e-12);
    assert!((cube.surface_area() - 6.0).abs() < 1e-12);
    let topology = cube.topology();
    assert_eq!(topology.vertices, 8);
    assert_eq!(topology.edges, 18);
    assert!(topology.is_closed() && topology.is_oriented());
    assert_eq!(topology.components, 1);
    assert_eq!(topology.genus(), Some(0));

    let mirrored = cube.transformed(Affine3A::from_scale(Vec3::new(-2.0, 1.0, 1.0)));
    assert!(
        (mirrored.signed_volume() - 2.0).abs() < 1e-12,
        "mirroring keeps outward orientation"
    );
    assert_eq!(
        mirrored.bounds(),
        (Vec3::new(-2.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 1.0))
    );
}

#[test]
fn flipped_and_open_topology() {
    let mut mesh = cube();
    mesh.triangles[0] = [0, 1, 2];
    let topology = mesh.topology();
    assert_eq!(topology.inconsistent_edges, 3);
    assert_eq!(topology.genus(), None);
    mesh.triangles.truncate(10);
    let topology = mesh.topology();
    assert_eq!(
        topology.boundary_edges, 4,
        "removing one face of the cube opens a square hole"
    );
    assert!(!topology.is_closed());
}

#[test]
fn from_arrays_validates_and_drops_degenerates() {
    let vertices = vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::new(2.0, 0.0, 0.0)];
    let mesh = TriMesh::from_arrays(
        vertices.clone(),
        vec![[0, 1, 2], [0, 1, 3], [1, 1, 2]],
        None,
    )
    .expect("one good triangle");
    assert_eq!(mesh.triangles, vec![[0, 1, 2]]);
    assert_eq!(mesh.dropped_degenerate, 2);
    assert_eq!(mesh.topology().degenerate_triangles, 2);

    let error = TriMesh::from_arrays(vertices.clone(), vec![[0, 1, 4]], None).unwrap_err();
    assert!(matches!(
        error,
        MeshError::IndexOutOfRange {
            face: 0,
            index: 4,
            vertex_count: 4,
            ..
        }
    ));
    assert!(error.to_string().contains("mesh from arrays"), "{error}");
    let mut bad = vertices.clone();
    bad[2].y = f32::NAN;
    let error = TriMesh::from_arrays(bad, vec![[0, 1, 2]], Some("a.obj".into())).unwrap_err();
    assert!(matches!(error, MeshError::NonFiniteVertex { index: 2, .. }));
    assert!(error.to_string().contains("a.obj"));
    assert!(matches!(
        TriMesh::from_arrays(vertices, vec![[0, 1, 3]], None),
        Err(MeshError::Empty { .. })
    ));
    let mut mesh = cube();
    assert!(matches!(
        mesh.set_vertex_values(vec![0.0; 3]),
        Err(MeshError::VertexValueCount { .. })
    ));
    assert!(mesh.set_vertex_values(vec![1.0; 8]).is_ok());
}

#[test]
fn winding_number_of_cube() {
    let winding = WindingNumber::new(&cube());
    for point in [Vec3::splat(0.5), Vec3::new(0.1, 0.9, 0.2)] {
        assert!((winding.at(point) - 1.0).abs() < 1e-9, "inside {point}");
        assert!((winding.exact_at(point) - 1.0).abs() < 1e-12);
    }
    assert!(winding.is_closed());
    for point in [
        Vec3::splat(1.5),
        Vec3::new(-0.1, 0.5, 0.5),
        Vec3::splat(100.0),
    ] {
        assert_eq!(winding.at(point), 0.0, "outside {point}");
        assert!(
            winding.approximate_at(point).abs() < 1e-3,
            "outside {point}"
        );
        assert!(winding.exact_at(point).abs() < 1e-12, "outside {point}");
    }
    // On a face's plane, but off the cube, and at a face centre (the value is 1/2 there).
    assert!((winding.exact_at(Vec3::new(0.5, 0.5, 1.0)) - 0.5).abs() < 1e-9);
}

#[test]
fn far_field_expansion_converges_with_ratio() {
    // A curved open patch: the far-field error must shrink like ratio⁻³ (second-order expansion).
    let mut random = random_sequence(7);
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    let size = 12;
    for j in 0..=size {
        for i in 0..=size {
            let (x, y) = (i as f32 / size as f32, j as f32 / size as f32);
            vertices.push(Vec3::new(x, y, 0.3 * (x * x - y * y) + 0.01 * random()));
        }
    }
    for j in 0..size {
        for i in 0..size {
            let corner = (j * (size + 1) + i) as u32;
            let next_row = corner + size as u32 + 1;
            triangles.push([corner, corner + 1, next_row]);
            triangles.push([corner + 1, next_row + 1, next_row]);
        }
    }
    let mesh = TriMesh::from_arrays(vertices, triangles, None).expect("patch");
    let points: Vec<Vec3> = (0..200)
        .map(|_| Vec3::new(random() * 2.0 - 0.5, random() * 2.0 - 0.5, random() - 0.5))
        .collect();
    let max_error = |ratio: f64| {
        let winding = WindingNumber::with_accuracy(&mesh, ratio);
        points
            .iter()
            .map(|&p| (winding.at(p) - winding.exact_at(p)).abs())
            .fold(0.0, f64::max)
    };
    let (coarse, fine) = (max_error(2.0), max_error(4.0));
    assert!(
        fine < coarse / 4.0,
        "error {coarse:e} at ratio 2, {fine:e} at ratio 4"
    );
    assert!(fine < 1e-4, "{fine:e}");
    assert!(max_error(f64::INFINITY) < 1e-14);
}

#[test]
fn closest_point_regions() {
    let triangle = [DVec3::ZERO, DVec3::X, DVec3::Y];
    let (barycentric, point) = closest_on_triangle(DVec3::new(0.25, 0.25, 1.0), triangle);
    assert!((point - DVec3::new(0.25, 0.25, 0.0)).length() < 1e-12);
    assert!((barycentric - DVec3::new(0.5, 0.25, 0.25)).length() < 1e-12);
    let (barycentric, point) = closest_on_triangle(DVec3::new(-1.0, -1.0, 0.0), triangle);
    assert_eq!((barycentric, point), (DVec3::X, DVec3::ZERO));
    let (_, point) = closest_on_triangle(DVec3::new(1.0, 1.0, 0.0), triangle);
    assert!((point - DVec3::new(0.5, 0.5, 0.0)).length() < 1e-12);

    let winding = WindingNumber::new(&cube());
    let closest = winding.closest_point(Vec3::new(0.5, 0.5, 0.9));
    assert!((closest.point - Vec3::new(0.5, 0.5, 1.0)).length() < 1e-6);
    assert!((closest.distance - 0.1).abs() < 1e-6);
    assert!((closest.barycentric.element_sum() - 1.0).abs() < 1e-6);
}

#[test]
fn off_parser_handles_comments_colours_and_polygons() {
    let text = "# a comment\nCOFF 4 2 0 # counts on the header line\n\n0 0 0 255 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3 1.0 0.5 0.5\n3 0 2 1\n";
    let (vertices, triangles) = parse_off_text(text).expect("valid OFF");
    assert_eq!(vertices.len(), 4);
    assert_eq!(triangles, vec![[0, 1, 2], [0, 2, 3], [0, 2, 1]]);
    match parse_off_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 -2\n") {
        Err(MeshError::IndexOutOfRange { face: 0, index: -2, vertex_count: 3, .. }) => {}
        other => panic!("a negative index gave {other:?}"),
    }
    for (text, line) in [
        ("OFF\n3 1\n0 0 0\n1 0\n0 1 0\n3 0 1 2\n", 4),
        ("OFF\n3 1\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2\n", 6),
        ("OFF\n3 2\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", 6),
        ("OFF\nthree 1\n", 2),
    ] {
        match parse_off_text(text) {
            Err(MeshError::Parse {
                line: Some(found), ..
            }) => assert_eq!(found, line, "{text:?}"),
            other => panic!("{text:?} gave {other:?}"),
        }
    }
}

#[test]
fn lattice_is_ordered_and_counts() {
    let sample = sample_lattice((Vec3::ZERO, Vec3::new(1.0, 0.5, 0.25)), 0.25, |_| 1.0);
    assert_eq!(sample.tested, 4 * 2);
    assert_eq!(sample.positions[0], Vec3::splat(0.125));
    assert_eq!(sample.positions[4], Vec3::new(0.125, 0.375, 0.125));
    let ambiguous = sample_lattice((Vec3::ZERO, Vec3::ONE), 0.5, |p| {
        if p.x < 0.5 { 0.6 } else { 0.4 }
    });
    assert_eq!(
        (
            ambiguous.positions.len(),
            ambiguous.ambiguous,
            ambiguous.tested
        ),
        (4, 8, 8)
    );
    assert_eq!(
        sample_lattice((Vec3::ZERO, Vec3::ONE), -1.0, |_| 1.0),
        LatticeSample::default()
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let sphere = Primitive::Sphere {
        center: Vec3::new(0.1, 0.2, 0.3),
        radius: 0.3,
    };
    let serial = pool.install(|| sample_primitive(&sphere, 0.02));
    assert_eq!(serial, sample_primitive(&sphere, 0.02));
}

#[test]
fn box_and_cylinder_primitives_sample_exactly() {
    let cuboid = Primitive::Box {
        min: Vec3::ZERO,
        max: Vec3::new(0.4, 0.2, 0.1),
    };
    assert_eq!(sample_primitive(&cuboid, 0.05).positions.len(), 8 * 4 * 2);
    let cylinder = Primitive::Cylinder {
        base: Vec3::ZERO,
        axis: Axis::Y,
        radius: 0.5,
        height: 2.0,
    };
    assert_eq!(
        cylinder.bounds(),
        (Vec3::new(-0.5, 0.0, -0.5), Vec3::new(0.5, 2.0, 0.5))
    );
    assert!(
        cylinder.contains(Vec3::new(0.3, 1.9, 0.3)) && !cylinder.contains(Vec3::new(0.4, 1.0, 0.4))
    );
    let sample = sample_primitive(&cylinder, 0.02);
    let volume = sample.positions.len() as f64 * 0.02f64.powi(3);
    assert!((volume / cylinder.volume() - 1.0).abs() < 0.01, "{volume}");
}

#[test]
fn surface_samples_are_spaced_and_cover() {
    let spacing = 0.1;
    let points = cube().sample_surface(spacing);
    let mut min_distance = f32::INFINITY;
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            min_distance = min_distance.min(a.distance(*b));
        }
    }
    assert!(
        min_distance >= spacing * SURFACE_MIN_DISTANCE as f32 * 0.999,
        "{min_distance}"
    );
    // Coverage: no surface point is much farther than a spacing from a sample.
    let mut worst = 0.0f32;
    for i in 0..=20 {
        for j in 0..=20 {
            let probe = Vec3::new(i as f32 / 20.0, j as f32 / 20.0, 1.0);
            let nearest = points
                .iter()
                .map(|p| p.distance(probe))
                .fold(f32::INFINITY, f32::min);
            assert!(
                nearest <= spacing * 1.1,
                "{probe} is {nearest} from the nearest sample"
            );
            worst = worst.max(nearest / spacing);
        }
    }
    println!(
        "{} points, farthest probe {worst} spacings from a sample",
        points.len()
    );
    let per_area = points.len() as f32 * spacing * spacing / 6.0;
    assert!(
        (0.8..1.25).contains(&per_area),
        "{} points, {per_area} per spacing²",
        points.len()
    );
}
