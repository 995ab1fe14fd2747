//! Meshes from the wild and objects placed where something already is: each gets a clear error or a
//! correct sample, the sample checked against the divergence-theorem volume ([`TriMesh::signed_volume`])
//! where the mesh is closed (the lattice tolerance is the model of `tests/mesh.rs`, in `common`).
//!
//! Boxes are aligned with the lattice (faces between lattice planes), so their counts are exact. Where
//! the divergence theorem and the solid differ (overlapping or duplicated shells count twice in it), the
//! test says which volume the sample must have.

mod common;

use std::path::PathBuf;

use glam::Affine3A;
use viscomelt::Simulation;
use viscomelt::mesh::{self, TriMesh, Vec3, WindingNumber};
use viscomelt::scene::{Scene, SceneSource, from_toml_str};
use viscomelt::sim::SimError;

/// Appends the 12 triangles of the box `[min, max]` (counter-clockwise seen from outside when
/// `outward`), sharing vertices already in `vertices` at the same position.
fn add_box(min: Vec3, max: Vec3, outward: bool, vertices: &mut Vec<Vec3>, triangles: &mut Vec<[u32; 3]>) {
    let corner = |i: u32| Vec3::new(if i & 1 == 0 { min.x } else { max.x }, if i & 2 == 0 { min.y } else { max.y }, if i & 4 == 0 { min.z } else { max.z });
    let mut index = |i: u32| {
        let p = corner(i);
        match vertices.iter().position(|&v| v == p) {
            Some(k) => k as u32,
            None => {
                vertices.push(p);
                vertices.len() as u32 - 1
            }
        }
    };
    let faces = [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4], [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]];
    for [a, b, c] in faces {
        let (a, b, c) = (index(a), index(b), index(c));
        triangles.push(if outward { [a, b, c] } else { [a, c, b] });
    }
}

fn boxes(list: &[(Vec3, Vec3, bool)]) -> TriMesh {
    let (mut vertices, mut triangles) = (Vec::new(), Vec::new());
    for &(min, max, outward) in list {
        add_box(min, max, outward, &mut vertices, &mut triangles);
    }
    TriMesh::from_arrays(vertices, triangles, Some(PathBuf::from("wild.obj"))).expect("valid boxes")
}

fn unit_cube() -> TriMesh {
    boxes(&[(Vec3::ZERO, Vec3::ONE, true)])
}

fn count(mesh: &TriMesh, spacing: f32) -> usize {
    mesh::sample_mesh(mesh, spacing).unwrap_or_else(|e| panic!("{e}")).positions.len()
}

/// tests/data/sphere.ply (an icosphere of radius 0.5) mapped by `transform`, reversed when not `outward`.
fn sphere(transform: Affine3A, outward: bool) -> TriMesh {
    let mesh = mesh::load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/sphere.ply")).expect("sphere.ply");
    let mut mesh = mesh.transformed(transform);
    if !outward {
        mesh.triangles.iter_mut().for_each(|t| t.swap(1, 2));
    }
    mesh
}

fn merged(meshes: &[TriMesh]) -> TriMesh {
    let (mut vertices, mut triangles) = (Vec::new(), Vec::new());
    for mesh in meshes {
        let offset = vertices.len() as u32;
        vertices.extend_from_slice(&mesh.vertices);
        triangles.extend(mesh.triangles.iter().map(|t| t.map(|i| i + offset)));
    }
    TriMesh::from_arrays(vertices, triangles, Some(PathBuf::from("shells.obj"))).expect("valid shells")
}

/// The sample's volume against `volume` within six standard deviations of the lattice error model.
fn assert_volume(name: &str, mesh: &TriMesh, spacing: f32, volume: f64, symmetry: f64) {
    let sample = mesh::sample_mesh(mesh, spacing).unwrap_or_else(|e| panic!("{name}: {e}"));
    let measured = sample.positions.len() as f64 * f64::from(spacing).powi(3);
    let tolerance = common::lattice_tolerance(mesh.surface_area(), f64::from(spacing), symmetry);
    println!("{name}: {} particles, {measured:.5e} m³ vs {volume:.5e} m³ (tolerance {tolerance:.2e})", sample.positions.len());
    assert!((measured - volume).abs() <= tolerance, "{name}: {measured:e} vs {volume:e} (tolerance {tolerance:e})");
}

#[test]
fn self_intersecting_shells_sample_their_union() {
    // Two unit cubes overlapping by half: the winding number is 2 in the overlap, still inside.
    let mesh = boxes(&[(Vec3::ZERO, Vec3::ONE, true), (Vec3::new(0.5, 0.0, 0.0), Vec3::new(1.5, 1.0, 1.0), true)]);
    assert!((mesh.signed_volume() - 2.0).abs() < 1e-12, "the divergence theorem counts the overlap twice");
    assert_eq!(count(&mesh, 0.05), 30 * 20 * 20, "the union, 1.5 m³");
}

#[test]
fn a_non_manifold_edge_keeps_both_solids() {
    let mesh = boxes(&[(Vec3::ZERO, Vec3::ONE, true), (Vec3::new(1.0, 1.0, 0.0), Vec3::new(2.0, 2.0, 1.0), true)]);
    let topology = mesh.topology();
    assert_eq!(topology.non_manifold_edges, 1, "{topology:?}");
    assert!((mesh.signed_volume() - 2.0).abs() < 1e-12);
    assert_eq!(count(&mesh, 0.1), 2 * 1000);
}

#[test]
fn duplicated_faces_do_not_change_the_solid() {
    let cube = unit_cube();
    let mut triangles = cube.triangles.clone();
    triangles.extend_from_slice(&cube.triangles);
    let doubled = TriMesh::from_arrays(cube.vertices.clone(), triangles, None).expect("valid");
    assert_eq!(doubled.topology().non_manifold_edges, 18);
    assert!((doubled.signed_volume() - 2.0).abs() < 1e-12, "every face counts twice in the divergence theorem");
    assert_eq!(count(&doubled, 0.1), 1000, "the cube, 1 m³");
}

#[test]
fn zero_area_faces_are_dropped() {
    let cube = unit_cube();
    let index_of = |p: Vec3| cube.vertices.iter().position(|&v| v == p).expect("a cube corner") as u32;
    let (origin, x) = (index_of(Vec3::ZERO), index_of(Vec3::X));
    let mut vertices = cube.vertices.clone();
    vertices.push(Vec3::new(0.5, 0.0, 0.0));
    let middle = vertices.len() as u32 - 1;
    let mut triangles = cube.triangles.clone();
    triangles.push([origin, origin, x]);
    triangles.push([origin, middle, x]);
    let mesh = TriMesh::from_arrays(vertices, triangles, None).expect("valid");
    assert_eq!((mesh.dropped_degenerate, mesh.triangles.len()), (2, 12));
    assert!((mesh.signed_volume() - 1.0).abs() < 1e-12);
    assert_eq!(count(&mesh, 0.1), 1000);
}

#[test]
fn flipped_normals_are_repaired() {
    let inside_out = boxes(&[(Vec3::ZERO, Vec3::ONE, false)]);
    assert!((inside_out.signed_volume() + 1.0).abs() < 1e-12);
    assert_eq!(count(&inside_out, 0.1), 1000, "a mesh facing inward everywhere");

    // The top face (z = 1) wound the other way.
    let mut patched = unit_cube();
    for triangle in &mut patched.triangles[2..4] {
        triangle.swap(1, 2);
    }
    assert_eq!(patched.topology().inconsistent_edges, 4);
    // Before the repair: the flipped face counts −Ω, so points near it read as outside.
    let raw = WindingNumber::new(&patched);
    let raw_count = mesh::sample_lattice(patched.bounds(), 0.1, |p| raw.at(p)).positions.len();
    println!("one face flipped: {raw_count} of 1000 lattice points inside without the repair");
    assert!(raw_count < 1000 - 100, "{raw_count}");
    let mut repaired = patched.clone();
    assert_eq!(repaired.orient_shells(), 2);
    assert!(repaired.topology().is_oriented() && (repaired.signed_volume() - 1.0).abs() < 1e-12);
    assert_eq!(count(&patched, 0.1), 1000, "sample_mesh repairs the orientation itself");

    // Through a scene: the note says what was repaired.
    let scene = scene_with_mesh_object("patched", 0.1, "");
    let simulation = Simulation::with_meshes(&scene, vec![(0, patched)]).expect("set up");
    assert_eq!(simulation.particles().len(), 1000);
    let notes = viscomelt::run::setup_notes(&scene, &simulation);
    assert!(notes.iter().any(|n| n.contains("\"patched\": 2 triangles faced the other way")), "{notes:?}");
}

#[test]
fn disjoint_and_nested_shells() {
    let spacing = 0.02;
    let at = |x: f32, scale: f32| Affine3A::from_translation(Vec3::new(x, 0.0, 0.0)) * Affine3A::from_scale(Vec3::splat(scale));
    let ball = sphere(at(0.0, 1.0), true);
    let ball_volume = ball.signed_volume();

    let disjoint = merged(&[sphere(at(0.0, 1.0), true), sphere(at(2.0, 1.0), true)]);
    assert_eq!(disjoint.topology().components, 2);
    assert!((disjoint.signed_volume() / (2.0 * ball_volume) - 1.0).abs() < 1e-6);
    assert_volume("two disjoint balls", &disjoint, spacing, disjoint.signed_volume(), 8.0);

    // A hollow ball: the inner shell faces into the cavity, so the winding number is 0 there.
    let mut hollow = merged(&[sphere(at(0.0, 1.0), true), sphere(at(0.0, 0.5), false)]);
    assert_eq!(hollow.orient_shells(), 0, "each shell is consistent on its own");
    let shell_volume = ball_volume * (1.0 - 0.125);
    assert!((hollow.signed_volume() / shell_volume - 1.0).abs() < 1e-6, "outer minus inner");
    assert_volume("hollow ball", &hollow, spacing, shell_volume, 8.0);

    // Both shells facing outward: the winding number is 2 in the inner one, which is solid then.
    let filled = merged(&[sphere(at(0.0, 1.0), true), sphere(at(0.0, 0.5), true)]);
    assert_volume("nested outward shells", &filled, spacing, ball_volume, 8.0);
}

#[test]
fn tiny_and_huge_coordinates() {
    let micro = unit_cube().transformed(Affine3A::from_scale(Vec3::splat(1e-6)));
    assert!((micro.signed_volume() / 1e-18 - 1.0).abs() < 1e-6);
    assert_eq!(count(&micro, 1e-7), 1000, "a 1 µm cube at 0.1 µm");
    let mega = unit_cube().transformed(Affine3A::from_scale(Vec3::splat(1e6)));
    assert!((mega.signed_volume() / 1e18 - 1.0).abs() < 1e-6);
    assert_eq!(count(&mega, 1e5), 1000, "a 1000 km cube at 100 km");

    // Through a scene: a 1 µm object and a 1000 km one set up; a 1 m cube at 10⁶ m from the origin, where
    // f32 steps by 0.0625 m, cannot be sampled at 5 cm and says so.
    let scene = scene_with_mesh_object("micro", 1e-7, "");
    assert_eq!(Simulation::with_meshes(&scene, vec![(0, micro)]).expect("set up").particles().len(), 1000);
    let scene = scene_with_mesh_object("mega", 1e5, "");
    assert_eq!(Simulation::with_meshes(&scene, vec![(0, mega)]).expect("set up").particles().len(), 1000);
    let scene = scene_with_mesh_object("far", 0.05, "translate = [1.0e6, 0.0, 0.0]");
    match Simulation::with_meshes(&scene, vec![(0, unit_cube())]) {
        Err(error @ SimError::Precision { .. }) => {
            let message = error.to_string();
            assert!(message.contains("\"far\"") && message.contains("6.25e-2 m") && message.contains("translate"), "{message}");
        }
        Err(other) => panic!("{other}"),
        Ok(_) => panic!("a 1 m cube at 10⁶ m was sampled at 5 cm"),
    }
}

#[test]
fn a_mesh_thinner_than_the_spacing_is_an_error_naming_it() {
    let plate = boxes(&[(Vec3::ZERO, Vec3::new(1.0, 1.0, 0.02), true)]);
    let scene = scene_with_mesh_object("plate", 0.1, "");
    match Simulation::with_meshes(&scene, vec![(0, plate)]) {
        Err(error @ SimError::NothingInside { .. }) => assert!(error.to_string().contains("\"plate\""), "{error}"),
        Err(other) => panic!("{other}"),
        Ok(simulation) => panic!("{} particles in a plate a fifth of a spacing thick", simulation.particles().len()),
    }
}

/// A scene with one mesh object named `name` (its mesh handed over as arrays) and `extra` in its table.
fn scene_with_mesh_object(name: &str, spacing: f64, extra: &str) -> Scene {
    let text = format!(
        "[scene]\nparticle_spacing = {spacing:e}\nframes = 2\n[[material]]\nname = \"wax\"\npreset = \"paraffin_wax\"\n\
         [[object]]\nname = \"{name}\"\nmesh = \"{name}.obj\"\nmaterial = \"wax\"\n{extra}\n"
    );
    from_toml_str(&text, SceneSource::default()).unwrap_or_else(|e| panic!("{e}"))
}

/// Two boxes of 10 cm on a 1 cm lattice (1000 particles each when free), the second at `second`, and
/// `colliders` (TOML tables): the scene and its set-up.
fn two_blocks(second: [f64; 3], colliders: &str) -> (Scene, Result<Simulation, SimError>) {
    let text = format!(
        "[scene]\nparticle_spacing = 0.01\nframes = 2\n[[material]]\nname = \"wax\"\npreset = \"paraffin_wax\"\n\
         [[object]]\nname = \"first\"\nmaterial = \"wax\"\nprimitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [0.1, 0.1, 0.1] }} }}\n\
         [[object]]\nname = \"second\"\nmaterial = \"wax\"\nprimitive = {{ box = {{ min = {second:?}, max = [{}, {}, {}] }} }}\n{colliders}\n",
        second[0] + 0.1,
        second[1] + 0.1,
        second[2] + 0.1
    );
    let scene = common::scene(&text);
    let simulation = Simulation::new(&scene);
    (scene, simulation)
}

fn counts(simulation: &Simulation) -> Vec<usize> {
    simulation.setup_report().particles_per_object.clone()
}

#[test]
fn overlapping_objects_leave_the_shared_space_to_the_earlier_one() {
    let (scene, simulation) = two_blocks([0.05, 0.0, 0.0], "");
    let simulation = simulation.expect("set up");
    assert_eq!(counts(&simulation), vec![1000, 500], "the second keeps the half outside the first");
    assert_eq!(simulation.setup_report().covered[1].by_objects, 500);
    let notes = viscomelt::run::setup_notes(&scene, &simulation);
    assert!(notes.iter().any(|n| n == "object \"second\": 500 particles started inside an earlier object and were left out"), "{notes:?}");
    // Inside the first entirely: nothing of it is left, which is an error naming both.
    let text = "[scene]\nparticle_spacing = 0.01\n[[material]]\nname = \"wax\"\n[[object]]\nname = \"first\"\nmaterial = \"wax\"\nprimitive = { box = { min = [0.0, 0.0, 0.0], max = [0.1, 0.1, 0.1] } }\n[[object]]\nname = \"inner\"\nmaterial = \"wax\"\nprimitive = { sphere = { center = [0.05, 0.05, 0.05], radius = 0.03 } }\n";
    match Simulation::new(&common::scene(text)) {
        Err(error @ SimError::Covered { .. }) => {
            let message = error.to_string();
            assert!(message.starts_with("[[object]] \"inner\": every particle starts inside [[object]] \"first\""), "{message}");
        }
        Err(other) => panic!("{other}"),
        Ok(simulation) => panic!("{:?}", counts(&simulation)),
    }
}

#[test]
fn objects_starting_inside_colliders_lose_those_particles() {
    // Half below the ground.
    let ground = "[[collider]]\nground = { height = 0.0 }\n";
    let simulation = two_blocks([0.3, 0.0, -0.05], ground).1.expect("set up");
    assert_eq!(counts(&simulation), vec![1000, 500]);
    assert_eq!(simulation.setup_report().covered[1].by_colliders, 500);
    assert!(simulation.particles().position.iter().all(|p| p.z > 0.0));
    // Entirely below it: an error naming the object and the collider.
    match two_blocks([0.3, 0.0, -0.2], ground).1 {
        Err(error) => assert!(error.to_string().starts_with("[[object]] \"second\": every particle starts inside [[collider]] #1"), "{error}"),
        Ok(simulation) => panic!("{:?}", counts(&simulation)),
    }
    // A solid box collider overlapping the second block by 3 cm in x; a container the second block
    // sticks out of by 4 cm in y.
    let block = "[[collider]]\nbox = { min = [0.37, -1.0, -1.0], max = [1.0, 1.0, 1.0], inside = false }\n";
    assert_eq!(counts(&two_blocks([0.3, 0.0, 0.0], block).1.expect("set up")), vec![1000, 700]);
    let container = "[[collider]]\nbox = { min = [-1.0, -1.0, -1.0], max = [1.0, 0.06, 1.0], inside = true }\n";
    assert_eq!(counts(&two_blocks([0.3, 0.0, 0.0], container).1.expect("set up")), vec![600, 600]);
    // A closed mesh collider (a 1 m cube file from x = 0.35) covering half of the second block.
    let dir = std::env::temp_dir().join(format!("viscomelt-wild-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let cube = dir.join("cube.off");
    std::fs::write(&cube, "OFF\n8 6 0\n0.35 0 0\n1.35 0 0\n0.35 1 0\n1.35 1 0\n0.35 0 1\n1.35 0 1\n0.35 1 1\n1.35 1 1\n4 0 2 3 1\n4 4 5 7 6\n4 0 1 5 4\n4 2 6 7 3\n4 0 4 6 2\n4 1 3 7 5\n")
        .expect("write cube.off");
    let mesh_collider = format!("[[collider]]\nmesh = {:?}\n", dir.join("cube.off"));
    let simulation = two_blocks([0.3, 0.0, 0.0], &mesh_collider).1.expect("set up");
    assert_eq!(counts(&simulation), vec![1000, 500], "x from 0.355 to 0.395 is inside the cube");
    std::fs::remove_dir_all(&dir).expect("clean up");
}
