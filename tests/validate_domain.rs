//! `[domain]`: its checks, the periodic neighbour search, and the reference cases that need
//! periodic boundaries (H1, V1, V2 Couette, V4, the incline) plus the diffusion-rate check, at
//! the coarsest resolution (V4 at all three).

mod common;

use viscomelt::scene::{SceneError, SceneSource, from_toml_str};
use viscomelt::validate::{Case, CaseResult, Variant};

const PERIODIC_BOX: &str = r#"
[scene]
particle_spacing = 0.001
gravity = [0.0, 0.0, 0.0]
[solver]
pressure = "wcsph"
[domain]
min = [0.0, 0.0, 0.0]
max = [0.008, 0.008, 0.008]
periodic = ["X", "Y", "Z"]
[[material]]
name = "m"
density = 1000.0
[[object]]
name = "box"
material = "m"
primitive = { box = { min = [0.0, 0.0, 0.0], max = [0.008, 0.008, 0.008] } }
"#;

fn domain_error(domain: &str) -> String {
    let text = PERIODIC_BOX.replace("[domain]\nmin = [0.0, 0.0, 0.0]\nmax = [0.008, 0.008, 0.008]\nperiodic = [\"X\", \"Y\", \"Z\"]", domain);
    match from_toml_str(&text, SceneSource::default()) {
        Err(SceneError::Invalid { table, field, message, .. }) => format!("{table} {field}: {message}"),
        other => panic!("expected an invalid-field error, got {other:?}"),
    }
}

/// Bad bounds are refused with the table and field named.
#[test]
fn domain_checks_name_the_field() {
    let e = domain_error("[domain]\nmin = [0.0, 0.0, 0.0]\nmax = [0.008, 0.0, 0.008]");
    assert!(e.starts_with("[domain] max:"), "{e}");
    let e = domain_error("[domain]\nmin = [0.0, 0.0, 0.0]\nmax = [0.0085, 0.008, 0.008]\nperiodic = [\"X\"]");
    assert!(e.starts_with("[domain] periodic:") && e.contains("whole number of spacings"), "{e}");
    let e = domain_error("[domain]\nmin = [0.0, 0.0, 0.0]\nmax = [0.004, 0.008, 0.008]\nperiodic = [\"X\"]");
    assert!(e.starts_with("[domain] periodic:") && e.contains("under 5 particle spacings"), "{e}");
    let e = domain_error("[domain]\nmin = [0.0, 0.0, 0.0]\nmax = [0.008, 0.008, 0.008]\nperiodic = [\"X\", \"X\"]");
    assert!(e.contains("twice"), "{e}");
}

/// A lattice filling a fully periodic box has no surface: every particle sees a full lattice
/// through the images, so every density equals the lattice's rest density to f32 round-off
/// (1e-5), and a step at rest moves nothing.
#[test]
fn fully_periodic_lattice_is_uniform() {
    let mut sim = common::simulation(PERIODIC_BOX);
    sim.step(1e-4).unwrap();
    let density = sim.density();
    let (lo, hi) = density.iter().fold((f32::MAX, f32::MIN), |(lo, hi), &d| (lo.min(d), hi.max(d)));
    assert!((hi - lo) / 1000.0 < 1e-5 && (hi - 1000.0).abs() / 1000.0 < 1e-5, "density {lo} … {hi}");
    let speed = sim.particles().velocity.iter().map(|v| v.length()).fold(0.0f32, f32::max);
    assert!(speed < 1e-6, "speed {speed}");
}

fn coarsest(case: Case, variant: Variant) -> Vec<CaseResult> {
    let results = case.run(variant, 0).unwrap_or_else(|e| panic!("{}: {e}", case.name()));
    for r in &results {
        eprintln!("{} {}: E2 {:.3e}", r.case, r.series, r.error.e2);
        for m in &r.metrics {
            eprintln!("  {}: {:e} (reference {:?})", m.name, m.value, m.reference);
        }
    }
    results
}

/// H1 slab, 10 particles across: E2 < 0.12 (first order from the held walls) and the steady
/// profile within 0.03.
#[test]
fn h1_slab_between_fixed_temperature_walls() {
    let r = coarsest(Case::H1Slab, Variant::HEAT_EXPLICIT).remove(0);
    assert!(r.error.e2 < 0.12, "E2 {}", r.error.e2);
    let steady = r.metrics.iter().find(|m| m.name.starts_with("steady-state E2")).expect("steady metric");
    assert!(steady.value < 0.03, "steady E2 {}", steady.value);
}

/// Diffusion rates of periodic sine waves against −D k² u, to 3 % at 16 spacings per wavelength
/// (measured: shear wave 2.5 % on the strain operator, heat 1.3 %). The Weiler operator's
/// shear wave is reported, not asserted (0.56 ν along the lattice axis).
#[test]
fn diffusion_rates_of_sine_waves() {
    for r in coarsest(Case::DiffusionRate, Variant::NONE) {
        if r.series.ends_with("weiler") {
            continue;
        }
        assert!(r.error.e2 < 0.03, "{}: |ratio − 1| = {}", r.series, r.error.e2);
    }
}

/// V1 start-up Poiseuille against Morris et al. 1997 at 10 particles across, E2 < 0.15 with
/// explicit and implicit viscosity (measured 0.095 and 0.114).
#[test]
fn v1_poiseuille_start_up() {
    for variant in [Variant::DFSPH_EXPLICIT, Variant::DFSPH_IMPLICIT] {
        for r in coarsest(Case::V1Poiseuille, variant) {
            assert!(r.error.e2 < 0.15, "{}: E2 {}", r.series, r.error.e2);
        }
    }
}

/// V2 start-up Couette at 10 particles across, E2 < 0.15 (measured 0.053 explicit, 0.143
/// implicit).
#[test]
fn v2_couette_start_up() {
    for variant in [Variant::DFSPH_EXPLICIT, Variant::DFSPH_IMPLICIT] {
        for r in coarsest(Case::V2Couette, variant) {
            assert!(r.error.e2 < 0.15, "{}: E2 {}", r.series, r.error.e2);
        }
    }
}

/// V4 Bingham plug flow at J = 10, 100, 1000, converging at first order: E2 under the case's
/// bound (0.35) at 1 mm, 10 particles across the channel (measured 0.13, 0.29, 0.30: the yielded
/// layers are 2.5 spacings thick there; WCSPH measures the same), under 0.2 at 0.67 mm (0.09,
/// 0.15, 0.15), and at 0.5 mm under 0.12 with the centre line of J = 100 and 1000 within 10 % of
/// the Bingham plug speed (measured E2 0.08, 0.10, 0.10; speed 0.95, 0.94). J = 10 runs ahead of
/// Bingham's plug (1.09 at 0.5 mm): its regularised plug yields, as the GNF model says.
#[test]
fn v4_bingham_plug_flow() {
    let levels: Vec<Vec<CaseResult>> = (0..3).map(|level| Case::V4Bingham.run(Variant::DFSPH_IMPLICIT, level).unwrap_or_else(|e| panic!("v4-bingham: {e}"))).collect();
    for (level, bound) in [(0, Case::V4Bingham.bound().0), (1, 0.2), (2, 0.12)] {
        for r in &levels[level] {
            eprintln!("{} at {:.2} mm: E2 {:.3e}", r.series, r.particle_spacing * 1e3, r.error.e2);
            assert!(r.error.e2 < bound, "{} at {} m: E2 {} (bound {bound})", r.series, r.particle_spacing, r.error.e2);
        }
    }
    for r in levels[2].iter().filter(|r| !r.series.ends_with("J=1e1")) {
        let plug = r.metrics.iter().find(|m| m.name.starts_with("centre-line speed")).expect("plug metric");
        assert!((plug.value - 1.0).abs() < 0.1, "{} at 0.5 mm: plug speed ratio {}", r.series, plug.value);
    }
}

/// The incline at 10 particles across the 5 mm layer, DFSPH and WCSPH: flowing (G h = 2 τ0, J =
/// 1e3 and 1e6) E2 under the case's bound (0.2; measured DFSPH 0.13, 0.13, WCSPH 0.14, 0.14) with
/// the plug within 15 % of the Bingham plug speed (measured 0.91 and 0.89); still (G h = 0.8 τ0)
/// no particle moves 0.1 spacing after 0.2 s (measured 0.009 with both).
#[test]
fn incline_flows_above_its_yield_stress_and_stays_below_it() {
    for variant in [Variant::DFSPH_IMPLICIT, Variant::WCSPH_IMPLICIT] {
        for r in coarsest(Case::Incline, variant) {
            eprintln!("{}: E2 {:.3e} {:?}", r.series, r.error.e2, r.metrics);
            assert!(r.passes(), "{}: E2 {} over its bound {}", r.series, r.error.e2, r.bound);
            if let Some(plug) = r.metrics.iter().find(|m| m.name.starts_with("plug speed")) {
                assert!((plug.value - 1.0).abs() < 0.15, "{}: plug speed ratio {}", r.series, plug.value);
            } else {
                let moved = r.metrics.iter().find(|m| m.name.starts_with("largest displacement")).expect("the still series' displacement");
                assert!(moved.value < 0.1, "{}: moved {} spacings", r.series, moved.value);
            }
        }
    }
}

/// V2 with the moving plate at 10 particles across: the stress on the plate (the fluid's viscous
/// drag on the top wall's particles) matches the flow curve at γ̇ = V0/L within 10 % for γ̇ = 1e-3
/// … 1e3 1/s at every J (measured worst 8.6 %, 8.6 %, 5.4 % at J = 10, 1e3, 1e6: the held walls
/// act from half a spacing outside the plates, so the shear reads low by up to dx/L = 10 %).
#[test]
fn v2_gnf_couette_plate_stress() {
    let results = coarsest(Case::V2GnfCouette, Variant::DFSPH_IMPLICIT);
    assert_eq!(results.len(), 3, "one series per J");
    for r in &results {
        assert!(r.error.e2 < 0.1, "{}: E2 {}", r.series, r.error.e2);
    }
}

/// V2's fast row at its finest spacing: the GNF material (τ0 = 100 Pa, K = 0.5 Pa·s, J = 1e6)
/// between held walls 1 mm apart at 20 particles across, the top plate at 1 m/s (γ̇ = 1e3 1/s),
/// started on the steady profile v_x = γ̇ y, DFSPH with implicit viscosity, 8 ms in frames of
/// five steps (ν dt/Δx² ≈ 5). The profile must keep within 5 % of V0 and the cross-flow under
/// 5 % of V0 at every frame. Measured 1.5 % and 0.15 %. With the last step's pressure pushed
/// before the viscous solve and withdrawn after it, the solve's damped short waves came back
/// reversed each step and the flow lost its profile from about 3.5 ms on (18.7 V0 by 8 ms).
#[test]
fn a_fast_gnf_couette_flow_at_twenty_across_keeps_its_profile() {
    let (spacing, gap, rate) = (5e-5f64, 1e-3f64, 1e3f64);
    let (wall, width) = (3.0 * spacing, 6.0 * spacing);
    let text = format!(
        r#"
[scene]
particle_spacing = {spacing}
gravity = [0.0, 0.0, 0.0]
fps = 10000
frames = 80
[solver]
rigid = "off"
pressure = "dfsph"
viscosity = "implicit"
viscosity_tolerance = 1e-6
[domain]
min = [0.0, {lo}, 0.0]
max = [{width}, {hi}, {width}]
periodic = ["X", "Z"]
[[material]]
name = "m"
density = 900.0
yield_stress = 100.0
consistency = 0.5
power_index = 1.0
jump_solid = 1e6
jump_liquid = 1e6
[[object]]
name = "channel"
material = "m"
primitive = {{ box = {{ min = [0.0, {lo}, 0.0], max = [{width}, {hi}, {width}] }} }}
"#,
        lo = -wall,
        hi = gap + wall
    );
    let mut sim = common::simulation(&text);
    let plate = (rate * gap) as f32;
    let p = sim.particles();
    // Wall speed by id: the bottom layers at rest, the top ones at the plate's speed.
    let wall_speed: Vec<Option<f32>> = p.position.iter().map(|x| if x.y < 0.0 { Some(0.0) } else if f64::from(x.y) > gap { Some(plate) } else { None }).collect();
    let start = p.position.clone();
    sim.hold(p.id.iter().map(|&id| wall_speed[id as usize].is_some()).collect()).unwrap();
    let mut hold = |sim: &mut viscomelt::Simulation| {
        let t = sim.clock().time as f32;
        let p = sim.particles_mut();
        for i in 0..p.len() {
            let id = p.id[i] as usize;
            if let Some(u) = wall_speed[id] {
                p.velocity[i] = glam::Vec3::new(u, 0.0, 0.0);
                p.position[i] = glam::Vec3::new((start[id].x + u * t).rem_euclid(width as f32), start[id].y, start[id].z);
            }
        }
        Ok(())
    };
    hold(&mut sim).unwrap();
    let p = sim.particles_mut();
    for i in 0..p.len() {
        if wall_speed[p.id[i] as usize].is_none() {
            p.velocity[i] = glam::Vec3::new(rate as f32 * p.position[i].y, 0.0, 0.0);
        }
    }
    let (mut worst_profile, mut worst_cross) = (0.0f32, 0.0f32);
    while !sim.finished() {
        sim.advance_frame_with(&mut hold).unwrap();
        let p = sim.particles();
        for i in (0..p.len()).filter(|&i| wall_speed[p.id[i] as usize].is_none()) {
            let v = p.velocity[i];
            worst_profile = worst_profile.max((v.x - rate as f32 * p.position[i].y).abs() / plate);
            worst_cross = worst_cross.max(v.y.abs().max(v.z.abs()) / plate);
        }
    }
    eprintln!("fast GNF Couette at 20 across: profile deviation {worst_profile:.4} V0, cross-flow {worst_cross:.4} V0");
    assert!(worst_profile < 0.05 && worst_cross < 0.05, "profile {worst_profile} V0, cross-flow {worst_cross} V0");
}
