//! Conservation checks of REFERENCES.md ("Conservation (exact, cheap, every build)").

mod common;

use glam::Vec3;
use viscomelt::scene::{KernelKind, ViscousOperator};
use viscomelt::sim::density::compute_density;
use viscomelt::sim::domain::Periodicity;
use viscomelt::sim::neighbours::{NeighbourLists, SpatialGrid, find_neighbours};
use viscomelt::sim::view::{BoundaryView, FluidView};
use viscomelt::sim::viscosity::{ViscousTerms, compute_strain_rate, viscous_acceleration};
use viscomelt::sim::Kernel;

fn blob(extra_solver: &str, jump: f64) -> String {
    format!(
        r#"
[scene]
gravity = [0.0, 0.0, 0.0]
particle_spacing = 0.005
frames = 2
[solver]
{extra_solver}
[[material]]
name = "m"
jump_solid = {jump}
jump_liquid = {jump}
[[object]]
name = "ball"
material = "m"
primitive = {{ sphere = {{ center = [0.0, 0.0, 0.0], radius = 0.03 }} }}
"#
    )
}

/// Random velocities, no gravity, no colliders: Σ m v stays what it was to f32 round-off
/// (1e-5 of Σ m |v|) through pressure and viscosity.
#[test]
fn linear_momentum_is_conserved() {
    let mut sim = common::simulation(&blob("viscosity = \"explicit\"", 10.0));
    let mut seed = 7u64;
    for v in sim.particles_mut().velocity.iter_mut() {
        let mut r = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        *v = Vec3::new(r(), r(), r()) * 0.2;
    }
    let scale: f64 = (0..sim.particles().len()).map(|i| f64::from(sim.particles().mass[i] * sim.particles().velocity[i].length())).sum();
    let before = common::momentum(&sim);
    for _ in 0..40 {
        sim.step(1.0).unwrap();
    }
    let drift = (common::momentum(&sim) - before).length() / scale;
    assert!(drift < 1e-5, "momentum drift {drift:e} of Σ m|v|");
}

/// A spinning ball (v = ω × x) keeps its angular momentum under the central pair forces,
/// explicit or implicit viscosity alike (1e-4: f32 positions, CG tolerance 1e-6).
#[test]
fn angular_momentum_is_conserved() {
    for solver in ["viscosity = \"explicit\"", "viscosity = \"implicit\"\nviscosity_tolerance = 1e-6"] {
        let jump = if solver.contains("explicit") { 10.0 } else { 1e6 };
        let mut sim = common::simulation(&blob(solver, jump));
        let omega = Vec3::new(0.0, 0.0, 5.0);
        let particles = sim.particles_mut();
        for (v, x) in particles.velocity.iter_mut().zip(&particles.position) {
            *v = omega.cross(*x);
        }
        let before = common::angular_momentum(&sim);
        for _ in 0..30 {
            sim.step(1.0).unwrap();
        }
        let after = common::angular_momentum(&sim);
        let drift = (after - before).length() / before.length();
        assert!(drift < 1e-4, "{solver}: angular momentum drift {drift:e}");
    }
}

/// Rigid rotation feels no viscous force with either operator, even at J = 1e8: Weiler's
/// central pair term (vᵢ − vⱼ)·(xᵢ − xⱼ) vanishes for every pair, and the strain operator
/// subtracts the local rotation ω̄ × (xⱼ − xᵢ), which the corrected gradient gets exact wherever
/// its correction matrix is regular (all of this sphere at 5 mm). With f32 arithmetic |a| must
/// stay below 1e-6 of the centripetal acceleration ω²R scaled by ν/spacing², and the same
/// operator must act on a shear flow.
#[test]
fn rigid_rotation_feels_no_viscous_force() {
    let sim = common::simulation(&blob("", 1e8));
    let p = sim.particles();
    let spacing = 0.005f32;
    let kernel = Kernel::new(KernelKind::Wendland, 2.0 * spacing);
    let mut grid = SpatialGrid::default();
    grid.build(&p.position, kernel.support_radius());
    let mut lists = NeighbourLists::default();
    find_neighbours(&p.position, Some(&grid), &grid, kernel.support_radius(), true, &Periodicity::NONE, &mut lists);
    let no_boundary = NeighbourLists { offsets: vec![0; p.len() + 1], indices: Vec::new() };
    let rest_density = vec![900.0f32; p.len()];
    let fluid = FluidView { position: &p.position, mass: &p.mass, rest_density: &rest_density, neighbours: &lists, kernel: &kernel, periodicity: &Periodicity::NONE, uniform_mass: FluidView::masses_are_uniform(&p.mass) };
    let walls = BoundaryView { position: &[], volume: &[], collider: &[], neighbours: &no_boundary };
    let mut density = Vec::new();
    compute_density(fluid, walls, &mut density);
    let omega = Vec3::new(0.3, -1.0, 2.0);
    let velocity: Vec<Vec3> = p.position.iter().map(|x| omega.cross(*x)).collect();
    let eta = sim.materials()[0].gnf.rest_viscosity(1e8) as f32;
    let viscosity = vec![eta; p.len()];
    let shear: Vec<Vec3> = p.position.iter().map(|x| Vec3::new(x.z * x.z, 0.0, 0.0)).collect();
    let centripetal = omega.length_squared() * 0.03;
    for operator in [ViscousOperator::Strain, ViscousOperator::Weiler] {
        let response = |field: &[Vec3]| {
            let (mut strain_rate, mut rotation) = (Vec::new(), Vec::new());
            compute_strain_rate(fluid, walls, field, &density, &mut strain_rate, &mut rotation);
            let terms = ViscousTerms {
                operator,
                density: &density,
                viscosity: &viscosity,
                rotation: &rotation,
                friction: &[],
            no_slip: &[],
                rigid: &[],
                smoothing_length_squared: spacing * spacing,
                lattice_response: sim.settings().lattice_response,
            };
            (0..p.len()).map(|i| viscous_acceleration(i, fluid, walls, terms, field).0.length()).fold(0.0, f32::max)
        };
        let largest = response(&velocity);
        let shear_response = response(&shear);
        assert!(largest < 1e-6 * eta / 900.0 * centripetal / (spacing * spacing), "{operator:?}, rigid rotation: |a| = {largest:e}");
        assert!(shear_response > 1e3 * largest, "{operator:?} must act on shear: {shear_response:e} vs {largest:e}");
    }
}

/// Galilean invariance: a block translating uniformly (no gravity, no colliders) neither
/// deforms nor slows down over a frame: every particle stays within 1e-3 spacings of x0 + v t
/// and keeps its velocity to 1e-3. (Positions are f32: relative positions carry round-off of
/// ~1e-6 spacings, which the stiff equation of state turns into pressure noise.)
#[test]
fn uniform_translation_is_preserved() {
    let text = r#"
[scene]
gravity = [0.0, 0.0, 0.0]
particle_spacing = 0.005
frames = 3
[[material]]
name = "m"
jump_solid = 10.0
jump_liquid = 10.0
[[object]]
name = "block"
material = "m"
velocity = [0.3, -0.1, 0.05]
primitive = { box = { min = [0.0, 0.0, 0.0], max = [0.04, 0.04, 0.04] } }
"#;
    let mut sim = common::simulation(text);
    let start: Vec<Vec3> = sim.particles().position.clone();
    let ids: Vec<i64> = sim.particles().id.clone();
    sim.advance_frame().unwrap();
    let t = sim.clock().time as f32;
    let velocity = Vec3::new(0.3, -0.1, 0.05);
    let p = sim.particles();
    let mut worst = 0.0f32;
    for (i, &id) in p.id.iter().enumerate() {
        let original = ids.iter().position(|&k| k == id).unwrap();
        worst = worst.max((p.position[i] - (start[original] + velocity * t)).length());
        assert!((p.velocity[i] - velocity).length() < 1e-3 * velocity.length(), "particle {id} changed speed");
    }
    eprintln!("largest deviation from uniform translation after {t} s: {worst:e} m");
    assert!(worst < 1e-3 * 0.005, "largest deviation {worst:e} m");
}

/// Bodies of different density in contact (`viscomelt validate --case contact-momentum` at its
/// coarsest): a rigid aluminium cube pressed into a wax cube, frozen (rigid–rigid) or liquid
/// (rigid–fluid), keeps Σ m v to 1e-5 of Σ m |v0| with every solver pairing (measured 4e-8 to
/// 6e-6; the rigid–fluid pair was 0.33 while the implicit viscosity solve gave the body no
/// reaction). The aluminium must also have met the wax: it slows to the shared speed of a
/// perfectly inelastic hit, 2700/3600 = 0.75 of its start, within 0.05, except WCSPH's
/// rigid–rigid pair, whose stiff equation of state bounces them elastically (0.50 measured).
#[test]
fn momentum_is_conserved_through_contact_of_unequal_densities() {
    use viscomelt::validate::{Case, Variant};
    for variant in [Variant::DFSPH_IMPLICIT, Variant::WCSPH_IMPLICIT, Variant::DFSPH_EXPLICIT, Variant::WCSPH_EXPLICIT] {
        let results = Case::ContactMomentum.run(variant, 0).expect("contact-momentum");
        assert_eq!(results.len(), 2, "the rigid-rigid and rigid-fluid series");
        for r in results {
            let slowest = r.metrics[0].value;
            eprintln!("{}: momentum drift {:.3e}, slowest aluminium speed ratio {slowest:.4}", r.series, r.error.e2);
            assert!(r.error.e2 < 1e-5, "{}: |ΔΣ m v| / Σ m |v0| = {}", r.series, r.error.e2);
            let elastic = r.series.starts_with("wcsph") && r.series.ends_with("rigid-rigid");
            let expected = if elastic { 0.5 } else { 0.75 };
            assert!((slowest - expected).abs() < 0.05, "{}: the aluminium slowed to {slowest} of its speed", r.series);
        }
    }
}
