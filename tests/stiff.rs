//! Stiff materials (issue 3): the frozen limit, a spinning frozen body, a block that is molten
//! on top and frozen below, and the DFSPH density error on a dam break.

mod common;

use glam::Vec3;
use viscomelt::Simulation;

/// Largest displacement since `start` of the particles that `select` picks by their id.
fn largest_displacement(sim: &Simulation, start: &[(i64, Vec3)], select: impl Fn(i64) -> bool) -> f32 {
    let p = sim.particles();
    (0..p.len())
        .filter(|&i| select(p.id[i]))
        .map(|i| {
            let (_, x0) = start.iter().find(|(id, _)| *id == p.id[i]).expect("particle ids persist");
            (p.position[i] - *x0).length()
        })
        .fold(0.0, f32::max)
}

fn positions_by_id(sim: &Simulation) -> Vec<(i64, Vec3)> {
    let p = sim.particles();
    p.id.iter().copied().zip(p.position.iter().copied()).collect()
}

/// A frozen wax block (J = 1e8 at 20 °C) on the ground: its creep over the second is
/// ρ g H² T/(6 η0) ≈ 1e-9 m, so anything moving is spurious. Bound: a tenth of the spacing in
/// 1 s, with the rigid limit (the whole block one body) and without it (implicit viscosity).
#[test]
fn frozen_block_moves_less_than_a_tenth_of_the_spacing_in_a_second() {
    let spacing = 0.005f32;
    for rigid in ["auto", "off"] {
        let text = format!(
            r#"
[scene]
particle_spacing = {spacing}
fps = 4
frames = 5
[solver]
rigid = "{rigid}"
[[material]]
name = "wax"
preset = "paraffin_wax"
jump_solid = 1e8
[[object]]
name = "block"
material = "wax"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [0.04, 0.04, 0.04] }} }}
temperature = {{ uniform = 20.0 }}
[[collider]]
ground = {{ height = 0.0 }}
friction = 0.5
"#
        );
        let mut sim = common::simulation(&text);
        let start = positions_by_id(&sim);
        while !sim.finished() {
            sim.advance_frame().unwrap();
        }
        assert!((sim.clock().time - 1.0).abs() < 1e-9);
        let moved = largest_displacement(&sim, &start, |_| true);
        let stats = sim.frame_stats();
        eprintln!("frozen block, rigid {rigid}: moved {moved:e} m, {} rigid particles", stats.rigid_particles);
        assert!(moved < 0.1 * spacing, "rigid {rigid}: moved {moved} m");
        let expected_rigid = if rigid == "auto" { sim.particles().len() } else { 0 };
        assert_eq!(stats.rigid_particles, expected_rigid, "rigid {rigid}");
    }
}

/// A frozen sphere spinning in zero gravity (v = ω × x, ω = 5 rad/s about a tilted axis) moves
/// as one rigid body: over 1 s (five turns' worth of angle, 5 rad) its angular momentum and
/// kinetic energy stay within 1e-4 of their start (f32 positions), and no two particles change
/// their distance by more than 1e-3 of the spacing.
#[test]
fn spinning_frozen_sphere_keeps_its_angular_momentum_and_shape() {
    let spacing = 0.005f32;
    let text = format!(
        r#"
[scene]
gravity = [0.0, 0.0, 0.0]
particle_spacing = {spacing}
fps = 10
frames = 11
[[material]]
name = "wax"
preset = "paraffin_wax"
jump_solid = 1e8
[[object]]
name = "ball"
material = "wax"
primitive = {{ sphere = {{ center = [0.0, 0.0, 0.0], radius = 0.03 }} }}
temperature = {{ uniform = 20.0 }}
"#
    );
    let mut sim = common::simulation(&text);
    let omega = Vec3::new(1.0, 2.0, 4.0).normalize() * 5.0;
    let centre = common::centre_of_mass(&sim).as_vec3();
    {
        let particles = sim.particles_mut();
        for (v, x) in particles.velocity.iter_mut().zip(&particles.position) {
            *v = omega.cross(*x - centre);
        }
    }
    let kinetic = |sim: &Simulation| -> f64 {
        let p = sim.particles();
        (0..p.len()).map(|i| 0.5 * f64::from(p.mass[i]) * f64::from(p.velocity[i].length_squared())).sum()
    };
    let angular_before = common::angular_momentum(&sim);
    let kinetic_before = kinetic(&sim);
    let start = positions_by_id(&sim);
    while !sim.finished() {
        sim.advance_frame().unwrap();
    }
    assert_eq!(sim.frame_stats().rigid_particles, sim.particles().len());
    assert_eq!(sim.frame_stats().rigid_clusters, 1);
    let angular_drift = (common::angular_momentum(&sim) - angular_before).length() / angular_before.length();
    let kinetic_drift = (kinetic(&sim) - kinetic_before).abs() / kinetic_before;
    // Pair distances of a sample of particles against their start.
    let p = sim.particles();
    let now = |id: i64| p.position[p.id.iter().position(|&k| k == id).unwrap()];
    let mut distortion = 0.0f32;
    for a in start.iter().step_by(37) {
        for b in start.iter().step_by(41) {
            let before = (a.1 - b.1).length();
            let after = (now(a.0) - now(b.0)).length();
            distortion = distortion.max((after - before).abs());
        }
    }
    eprintln!("spinning sphere: L drift {angular_drift:e}, KE drift {kinetic_drift:e}, distortion {distortion:e} m");
    assert!(angular_drift < 1e-4, "angular momentum drift {angular_drift:e}");
    assert!(kinetic_drift < 1e-4, "kinetic energy drift {kinetic_drift:e}");
    assert!(distortion < 1e-3 * spacing, "distortion {distortion:e} m");
}

/// A 6 cm wax block, 90 °C on top and 20 °C at the bottom (linear in z; the liquidus 60 °C
/// at 4 cm): in 1 s the molten top slumps and flows over the edges while the frozen bottom
/// stays. Bounds: every particle that started below 35 °C (the bottom 1.3 cm) moves less than a
/// tenth of the spacing; the particles that started above 75 °C (the top 1.3 cm) move by
/// 1.5 cm in the median (a molten cap of 5.5 Pa·s falls that far in a second; measured 4.8 cm).
#[test]
fn block_with_hot_top_flows_above_and_stands_below() {
    let spacing = 0.005f32;
    let text = format!(
        r#"
[scene]
particle_spacing = {spacing}
fps = 10
frames = 11
[[material]]
name = "wax"
preset = "paraffin_wax"
[[object]]
name = "block"
material = "wax"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [0.06, 0.06, 0.06] }} }}
temperature = {{ gradient = {{ axis = "Z", from = 20.0, to = 90.0 }} }}
[[collider]]
ground = {{ height = 0.0 }}
friction = 0.5
"#
    );
    let mut sim = common::simulation(&text);
    let start = positions_by_id(&sim);
    let initial_temperature: Vec<(i64, f64)> = sim.particles().id.iter().copied().zip(sim.particles().temperature.iter().copied()).collect();
    let temperature_of = |id: i64| initial_temperature.iter().find(|(k, _)| *k == id).unwrap().1;
    while !sim.finished() {
        sim.advance_frame().unwrap();
    }
    let cold_moved = largest_displacement(&sim, &start, |id| temperature_of(id) < 35.0);
    let p = sim.particles();
    let mut hot: Vec<f32> = (0..p.len())
        .filter(|&i| temperature_of(p.id[i]) > 75.0)
        .map(|i| (p.position[i] - start.iter().find(|(k, _)| *k == p.id[i]).unwrap().1).length())
        .collect();
    hot.sort_by(f32::total_cmp);
    let hot_median = hot[hot.len() / 2];
    eprintln!("hot top / cold bottom: cold moved at most {cold_moved:e} m, hot median {hot_median:e} m over {} hot particles", hot.len());
    assert!(cold_moved < 0.1 * spacing, "cold bottom moved {cold_moved} m");
    assert!(hot_median > 0.015, "hot top median displacement {hot_median} m");
}

/// A frozen block (J = 1e8, 6 × 4 × 2 cm at 5 mm) on the ground under gravity tilted by θ: a
/// rigid body on an incline with Coulomb friction μ = f/(1 − f). Below the friction angle
/// (tan θ < μ) it sticks; above it slides with a = g (sin θ − μ cos θ) from rest. Bounds: stuck,
/// the mean displacement stays under 1e-3 spacing in 0.1 s (measured 3e-7); sliding, the mean
/// velocity at 0.1 s is within 3 % of a t (measured −0.1 % frictionless at 30°, −0.3 % at 60°
/// with f = 0.5, −1.6 % at 40° with f = 0.4).
#[test]
fn a_frozen_block_on_an_incline_sticks_below_the_friction_angle_and_slides_above_it() {
    let (spacing, gravity) = (0.005f64, 9.81f64);
    for (angle_deg, friction) in [(30.0f64, 0.5f64), (60.0, 0.5), (30.0, 0.0), (40.0, 0.4)] {
        let (sin, cos) = angle_deg.to_radians().sin_cos();
        let text = format!(
            r#"
[scene]
particle_spacing = {spacing}
fps = 20
frames = 3
gravity = [{gx}, 0.0, {gz}]
[[material]]
name = "wax"
preset = "paraffin_wax"
jump_solid = 1e8
[[object]]
name = "block"
material = "wax"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [0.06, 0.04, 0.02] }} }}
temperature = {{ uniform = 20.0 }}
[[collider]]
ground = {{ height = 0.0 }}
friction = {friction}
"#,
            gx = gravity * sin,
            gz = -gravity * cos
        );
        let mut sim = common::simulation(&text);
        let start = positions_by_id(&sim);
        while !sim.finished() {
            sim.advance_frame().unwrap();
        }
        assert_eq!(sim.frame_stats().rigid_particles, sim.particles().len(), "θ = {angle_deg}°: the block is one rigid body");
        let p = sim.particles();
        let mean = |values: &mut dyn Iterator<Item = f64>| values.sum::<f64>() / p.len() as f64;
        let start_of = |id: i64| start.iter().find(|(k, _)| *k == id).expect("particle ids persist").1;
        let displacement = mean(&mut (0..p.len()).map(|i| f64::from((p.position[i] - start_of(p.id[i])).length())));
        let speed = mean(&mut p.velocity.iter().map(|v| f64::from(v.x)));
        let coulomb = friction / (1.0 - friction);
        let time = sim.clock().time;
        let expected = gravity * (sin - coulomb * cos).max(0.0) * time;
        eprintln!("θ = {angle_deg}°, f = {friction}: mean displacement {displacement:e} m, speed {speed:.4} m/s against {expected:.4}");
        if expected == 0.0 {
            assert!(displacement < 1e-3 * spacing, "θ = {angle_deg}°, f = {friction}: stuck block moved {displacement} m");
        } else {
            assert!((speed / expected - 1.0).abs() < 0.03, "θ = {angle_deg}°, f = {friction}: {speed} m/s against {expected}");
        }
    }
}

/// A 10 × 5 × 10 cm column of a Newtonian-or-Bingham "water" (`consistency`, Pa·s;
/// `yield_stress`, Pa) released in a 30 cm free-slip tank for 0.4 s at 25 fps, with
/// `solver_lines` in `[solver]`.
fn water_column(particle_spacing: f64, solver_lines: &str, consistency: f64, yield_stress: f64) -> String {
    format!(
        r#"
[scene]
particle_spacing = {particle_spacing}
fps = 25
frames = 11
[solver]
{solver_lines}
[[material]]
name = "water"
density = 1000
yield_stress = {yield_stress}
consistency = {consistency}
[[object]]
name = "column"
material = "water"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [0.1, 0.05, 0.1] }} }}
[[collider]]
box = {{ min = [0.0, 0.0, 0.0], max = [0.3, 0.05, 0.2] }}
friction = 0.0
"#
    )
}

/// A water dam break (10 × 5 × 10 cm column in a 30 cm tank, 5 mm spacing) with DFSPH: every
/// constant-density solve of the first 0.4 s ends within its tolerance (the solve's own
/// measure, the mean predicted compression), and the density measured at each frame, after the
/// positions moved, stays within 3× the tolerance in the mean and 10 % at the worst particle.
#[test]
fn dfsph_keeps_the_density_error_within_its_tolerance_on_a_dam_break() {
    let tolerance = 1e-3f64;
    let text = water_column(0.005, &format!("pressure = \"dfsph\"\ndensity_tolerance = {tolerance}"), 0.001, 0.0);
    let mut sim = common::simulation(&text);
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    let mut substeps = 0;
    while !sim.finished() {
        let stats = sim.advance_frame().unwrap().clone();
        substeps += stats.substeps;
        worst = (worst.0.max(stats.density_solve_error), worst.1.max(stats.density_error_mean), worst.2.max(stats.density_error_max));
        assert!(stats.density_solve_error <= tolerance, "frame {}: solve error {}", stats.frame, stats.density_solve_error);
        assert!(stats.density_error_mean <= 3.0 * tolerance, "frame {}: mean density error {}", stats.frame, stats.density_error_mean);
        assert!(stats.density_error_max <= 0.1, "frame {}: max density error {}", stats.frame, stats.density_error_max);
    }
    // The front has run along the floor: the water reached past twice its width.
    let front = sim.particles().position.iter().map(|x| x.x).fold(f32::MIN, f32::max);
    eprintln!("dam break: {substeps} substeps, worst solve error {:e}, mean {:e}, max {:e}, front at {front} m", worst.0, worst.1, worst.2);
    assert!(front > 0.2, "front at {front} m");
}

/// Melt on its own frozen base (the default DFSPH with implicit viscosity): an 8 × 8 × 8 cm wax
/// block, 20 °C at the ground to 80 °C at the top, 5 mm spacing, 0.5 s. The base is a rigid body the
/// ground stops, and the melt above it must not be pressed into it: the density measured at every
/// frame stays within 3 × the 5e-4 tolerance in the mean (measured at most 1.1e-3) and 10 % at the
/// worst particle, the dam break's bound (measured 2.7 %). Measured before the melt pressed into
/// the body counted as a contact in the divergence solve after the viscous solve
/// ([`viscomelt::sim::dfsph`]'s allowances): 1.3e-3 and 4.8 %. Run with `[thermal] ambient = 20.0`
/// (measured there 3.7 % and 1.4e-3 before that change), the solver without the divergence solve
/// after the viscous solve reached 65 % and 7 % (the melt sank into its base), and the order
/// before that (viscous solve first) 1.0 % and 8e-4.
#[test]
fn melt_on_its_frozen_base_stays_incompressible() {
    let text = r#"
[scene]
fps = 24
frames = 12
particle_spacing = 0.005
[[material]]
name = "wax"
preset = "paraffin_wax"
[[object]]
name = "block"
material = "wax"
primitive = { box = { min = [-0.04, -0.04, 0.0], max = [0.04, 0.04, 0.08] } }
temperature = { gradient = { axis = "Z", from = 20.0, to = 80.0 } }
[[collider]]
ground = { height = 0.0 }
friction = 0.5
"#;
    let mut sim = common::simulation(text);
    let mut worst = (0.0f64, 0.0f64);
    while !sim.finished() {
        let stats = sim.advance_frame().unwrap().clone();
        worst = (worst.0.max(stats.density_error_mean), worst.1.max(stats.density_error_max));
        assert!(stats.density_error_mean <= 1.5e-3, "frame {}: mean density error {}", stats.frame, stats.density_error_mean);
        assert!(stats.density_error_max <= 0.1, "frame {}: max density error {}", stats.frame, stats.density_error_max);
    }
    eprintln!("melt on its frozen base: worst mean density error {:e}, max {:e}", worst.0, worst.1);
}

/// A water column at 1 cm spacing released for 0.4 s: ν T / Δx² = 0.004, under the 0.01 at which
/// `viscosity = "auto"` leaves a Newtonian term out. Left out, the flow is that of the explicit
/// viscous run until the front meets the far wall (t ≤ 0.12 s; after the splash the two runs
/// part as any two perturbed runs of a splash do): kinetic energy within 0.1 % at every frame.
/// Over the whole run the viscous run's dissipation, ∫ Σ m v · a_visc dt (frame-end power times
/// the frame time), stays under what the threshold's reasoning allows a flow of features ten
/// spacings across: 2 ν T (2π / 10 Δx)² = 0.32 % of its peak kinetic energy. The same scene
/// 100 times as viscous (ν T / Δx² = 0.4) keeps its viscosity, and `"off"` is refused for a
/// yield-stress material, naming the field.
#[test]
fn a_negligible_newtonian_viscosity_is_left_out_without_changing_the_flow() {
    let scene = |viscosity: &str, consistency: f64, yield_stress: f64| water_column(0.01, &format!("viscosity = \"{viscosity}\""), consistency, yield_stress);
    assert!(!common::scene(&scene("auto", 1e-3, 0.0)).computes_viscosity());
    assert!(common::scene(&scene("explicit", 1e-3, 0.0)).computes_viscosity());
    assert!(common::scene(&scene("auto", 0.1, 0.0)).computes_viscosity());
    let mut inviscid = common::simulation(&scene("auto", 1e-3, 0.0));
    let mut viscous = common::simulation(&scene("explicit", 1e-3, 0.0));
    let (mut worst_energy, mut dissipated, mut peak) = (0.0f64, 0.0f64, 0.0f64);
    while !inviscid.finished() {
        let a = inviscid.advance_frame().unwrap().clone();
        let b = viscous.advance_frame().unwrap().kinetic_energy;
        let p = viscous.particles();
        let power: f64 = (0..p.len()).map(|i| f64::from(p.mass[i] * p.velocity[i].dot(viscous.explicit_viscous_acceleration()[i]))).sum();
        dissipated -= power / viscous.settings().fps;
        peak = peak.max(b);
        if a.time <= 0.12 + 1e-9 && b > 0.0 {
            worst_energy = worst_energy.max((a.kinetic_energy / b - 1.0).abs());
        }
    }
    eprintln!("negligible viscosity left out: kinetic energy within {worst_energy:e} before the splash; viscous dissipation {:e} of the peak kinetic energy", dissipated / peak);
    assert!(worst_energy < 1e-3, "kinetic energy {worst_energy}");
    let allowed = 2.0 * 0.004 * (std::f64::consts::TAU / 10.0).powi(2);
    assert!(dissipated.abs() < allowed * peak, "dissipated {dissipated} J against a peak of {peak} J");
    let refused = viscomelt::scene::from_toml_str(&scene("off", 1.0, 5.0), viscomelt::scene::SceneSource::default()).unwrap_err().to_string();
    assert!(refused.contains("[solver]") && refused.contains("viscosity") && refused.contains("Newtonian"), "{refused}");
}
