//! V10 of REFERENCES.md (a column at rest), a frozen block on the ground, and a molten block
//! that collapses and spreads.

mod common;

/// V10: a Newtonian column of height H = 4 cm in an open box settles to hydrostatic rest.
/// After t = 10 √(H/g) ≈ 0.64 s: max|v|/√(gH) < 0.05 (surface particles still jitter), KE/(M g H) < 1e-4.
///
/// The walls carry the pressure extrapolated from the fluid (Adami et al. 2012,
/// `sim::pressure::boundary_pressure`; DFSPH's constant-density solve pushes with its change in
/// each iteration), so the column stands at its hydrostatic pressure. Measured over the interior
/// layers (third to eighth): WCSPH's dp/dz 3.4 % steep and its bottom layer at 383.9 Pa against
/// ρ g (H − z) = 369.4 Pa (3.9 %); DFSPH's 2.7 % steep and 380.0 Pa against 369.2 Pa (2.9 %); both
/// asserted within 10 %. With Akinci's term alone (before) the slope read 23 % (WCSPH) and 17 %
/// (DFSPH) steep and the bottom layer about twice its load (DFSPH 682.6 Pa against 373.2 Pa).
/// Measured max|v|/√(gH) and KE/(MgH): WCSPH 0.011 and 1.8e-6, DFSPH 0.010 and 6.3e-6 (0.067
/// and 4.5e-5 with Akinci's term: its corners and free surface jittered).
#[test]
fn v10_column_settles_to_hydrostatic_rest_with_wcsph() {
    column_settles("wcsph", Bounds { speed: 0.05, energy: 1e-4, slope: 0.1, bottom: 0.1 });
}

#[test]
fn v10_column_settles_to_hydrostatic_rest_with_dfsph() {
    column_settles("dfsph", Bounds { speed: 0.05, energy: 1e-4, slope: 0.1, bottom: 0.1 });
}

/// The bounds of [`column_settles`]: max|v|/√(gH), KE/(MgH), the interior slope's relative error
/// and the bottom layer's.
struct Bounds {
    speed: f64,
    energy: f64,
    slope: f64,
    bottom: f64,
}

fn column_settles(pressure: &str, bounds: Bounds) {
    let (height, g, rho) = (0.04f64, 9.81f64, 1000.0f64);
    let text = format!(
        r#"
[solver]
pressure = "{pressure}"
[scene]
particle_spacing = 0.004
fps = 10
frames = 8
[[material]]
name = "water"
density = {rho}
yield_stress = 0.0
consistency = 0.05
[[object]]
name = "column"
material = "water"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [0.04, 0.04, {height}] }} }}
[[collider]]
box = {{ min = [0.0, 0.0, 0.0], max = [0.04, 0.04, 0.2] }}
friction = 1.0
"#
    );
    let mut sim = common::simulation(&text);
    let total_mass: f64 = sim.particles().mass.iter().map(|&m| f64::from(m)).sum();
    while !sim.finished() {
        sim.advance_frame().unwrap();
    }
    assert!(sim.clock().time > 10.0 * (height / g).sqrt());
    let stats = sim.frame_stats().clone();
    let speed_ratio = stats.max_speed / (g * height).sqrt();
    let energy_ratio = stats.kinetic_energy / (total_mass * g * height);
    assert!(speed_ratio < bounds.speed, "{pressure}: max|v|/√(gH) = {speed_ratio:e}");
    assert!(energy_ratio < bounds.energy, "{pressure}: KE/(MgH) = {energy_ratio:e}");
    let p = sim.particles();
    let top = p.position.iter().map(|x| x.z).fold(f32::MIN, f32::max) as f64 + 0.002;
    // Hydrostatic profile below the surface layers and beyond the wall's kernel reach (2 layers):
    // mean pressure of each lattice layer against ρ g (H − z).
    let layer_pressure = |lo: f32, hi: f32| {
        let layer: Vec<usize> = (0..p.len()).filter(|&i| p.position[i].z >= lo && p.position[i].z < hi).collect();
        let pressure = layer.iter().map(|&i| f64::from(sim.pressure()[i])).sum::<f64>() / layer.len() as f64;
        let z = layer.iter().map(|&i| f64::from(p.position[i].z)).sum::<f64>() / layer.len() as f64;
        (pressure, rho * g * (top - z))
    };
    let (bottom, bottom_hydrostatic) = layer_pressure(0.0, 0.004);
    eprintln!("V10 {pressure}: max|v|/√(gH) {speed_ratio:.2e}, KE/(MgH) {energy_ratio:.2e}, bottom layer p {bottom:.1} Pa vs ρg(H−z) {bottom_hydrostatic:.1} Pa");
    assert!((bottom / bottom_hydrostatic - 1.0).abs() < bounds.bottom, "{pressure}: bottom layer p {bottom} Pa against {bottom_hydrostatic} Pa");
    // Least-squares slope of p(z) over the interior layers: hydrostatics says −ρ g.
    let layers: Vec<(f64, f64)> = (2..8)
        .map(|k| {
            let (pressure, hydrostatic) = layer_pressure(0.004 * k as f32, 0.004 * (k + 1) as f32);
            eprintln!("  layer {k}: p {pressure:.1} Pa vs ρg(H−z) {hydrostatic:.1} Pa");
            (top - hydrostatic / (rho * g), pressure)
        })
        .collect();
    let n = layers.len() as f64;
    let (mean_z, mean_p) = (layers.iter().map(|l| l.0).sum::<f64>() / n, layers.iter().map(|l| l.1).sum::<f64>() / n);
    let slope = layers.iter().map(|l| (l.0 - mean_z) * (l.1 - mean_p)).sum::<f64>() / layers.iter().map(|l| (l.0 - mean_z).powi(2)).sum::<f64>();
    eprintln!("  dp/dz = {slope:.1} Pa/m vs −ρg = {:.1}", -rho * g);
    assert!((slope + rho * g).abs() < bounds.slope * rho * g, "{pressure}: dp/dz = {slope}");
}

/// A frozen block (J = 1e8, cold) on the ground: its viscous time scale is years, so in 0.5 s it
/// may move less than a tenth of the spacing (the implicit solve makes the step affordable).
#[test]
fn frozen_block_stays_put() {
    let text = r#"
[scene]
particle_spacing = 0.005
fps = 4
frames = 3
[[material]]
name = "wax"
preset = "paraffin_wax"
jump_solid = 1e8
[[object]]
name = "block"
material = "wax"
primitive = { box = { min = [0.0, 0.0, 0.0], max = [0.04, 0.04, 0.04] } }
temperature = { uniform = 20.0 }
[[collider]]
ground = { height = 0.0 }
"#;
    let mut sim = common::simulation(text);
    let start = sim.particles().position.clone();
    let ids = sim.particles().id.clone();
    while !sim.finished() {
        sim.advance_frame().unwrap();
    }
    let p = sim.particles();
    let moved = (0..p.len())
        .map(|i| {
            let original = ids.iter().position(|&k| k == p.id[i]).unwrap();
            (p.position[i] - start[original]).length()
        })
        .fold(0.0f32, f32::max);
    eprintln!("frozen block: largest displacement {moved:e} m in {} s", sim.clock().time);
    assert!(moved < 0.1 * 0.005, "moved {moved} m");
}

/// A fully molten block (wax at 90 °C: J = 10, Newtonian with η = (J + 1) K = 5.5 Pa·s)
/// collapses and spreads as a viscous gravity current. Huppert 1982 (J. Fluid Mech. 121,
/// "The propagation of two-dimensional and axisymmetric viscous gravity currents", eq. 3.9):
/// for a fixed volume V on a no-slip floor the front reaches
/// R(t) = 0.894 (g V³/(3ν))^{1/8} t^{1/8}. With a 6 cm cube that is 9.1 cm at t = 2 s; at
/// 5 mm spacing the film is two particles thick by then, so the bound is 20 %.
#[test]
fn molten_block_spreads_as_a_viscous_gravity_current() {
    let text = r#"
[scene]
particle_spacing = 0.005
fps = 2
frames = 5
[[material]]
name = "melt"
preset = "paraffin_wax"
[[object]]
name = "block"
material = "melt"
primitive = { box = { min = [-0.03, -0.03, 0.0], max = [0.03, 0.03, 0.06] } }
temperature = { uniform = 90.0 }
[[collider]]
ground = { height = 0.0 }
friction = 1.0
"#;
    let mut sim = common::simulation(text);
    let volume = 0.06f64.powi(3);
    let nu = 5.5 / 900.0;
    let huppert = |t: f64| 0.894 * (9.81 * volume.powi(3) / (3.0 * nu)).powf(0.125) * t.powf(0.125);
    while !sim.finished() {
        sim.advance_frame().unwrap();
        let p = sim.particles();
        // The front: the radius that 99 % of the particles lie within (a stray particle is no front).
        let mut radii: Vec<f32> = p.position.iter().map(|x| x.truncate().length()).collect();
        radii.sort_by(f32::total_cmp);
        let front = f64::from(radii[(0.99 * radii.len() as f64) as usize]) + 0.0025;
        let t = sim.clock().time;
        eprintln!("t = {t:.2} s: front {front:.4} m, Huppert {:.4} m, height {:.4} m", huppert(t), p.position.iter().map(|x| x.z).fold(f32::MIN, f32::max));
        if sim.finished() {
            assert!((front - huppert(t)).abs() < 0.2 * huppert(t), "front {front} vs {}", huppert(t));
        }
    }
}

/// The heap cases of `viscomelt validate` at their coarsest resolution (10 particles across H).
/// A yield-stress cylinder under its yield stress moves less than 0.1 spacing after 0.5 s (DFSPH and
/// WCSPH; measured 0 with both: it is one rigid body, which the ground contact holds exactly; 2.6e-5
/// and 1.3e-3 spacing before that contact). One above it slumps to within 5 % of H of Pashias et
/// al.'s s' = 0.472 and then changes height by under 0.1 spacing over the last second, with both
/// solvers (measured s' = 0.458 and 0.003 spacing with WCSPH, 0.467 and 0.007 with the default
/// DFSPH, whose slump crept past 0.649 while its density solve came after the viscous solve).
#[test]
fn a_heap_under_its_yield_stress_stays_and_one_above_it_slumps_to_the_bingham_height() {
    use viscomelt::validate::{Case, Variant};
    for variant in [Variant::WCSPH_IMPLICIT, Variant::DFSPH_IMPLICIT] {
        for case in [Case::HeapAtRest, Case::HeapSlump] {
            let results = case.run(variant, 0).unwrap_or_else(|e| panic!("{}: {e}", case.name()));
            for r in &results {
                eprintln!("{} {}: error {:.3e} (bound {:e}); {:?}", r.case, r.series, r.error.e2, r.bound, r.metrics);
                assert!(r.error.e2 <= r.bound, "{} {}: {:.3e} > {:e}", r.case, r.series, r.error.e2, r.bound);
            }
        }
    }
}
