//! Heat conduction against exact solutions (REFERENCES.md H3 and H4), particles frozen.

mod common;

use viscomelt::Simulation;

/// Wax-like test material of REFERENCES.md: k = 0.25, ρ = 900, c = 2500 → α = 1.11e-7 m²/s.
const ALPHA: f64 = 0.25 / (900.0 * 2500.0);

fn frozen_scene(primitives: &str, spacing: f64, fps: f64) -> String {
    format!(
        r#"
[scene]
particle_spacing = {spacing}
fps = {fps}
frames = 2
[solver]
motion = false
max_dt = 100.0
heat = "explicit"
[thermal]
surface_transfer = 0.0
[[material]]
name = "a"
density = 900.0
conductivity = 0.25
specific_heat = 2500.0
latent_heat = 0.0
[[material]]
name = "b"
density = 900.0
conductivity = 0.25
specific_heat = 2500.0
latent_heat = 0.0
{primitives}
"#
    )
}

fn total_heat(sim: &Simulation) -> f64 {
    let p = sim.particles();
    (0..p.len()).map(|i| f64::from(p.mass[i]) * 2500.0 * p.temperature[i]).sum()
}

/// H3: a Gaussian pulse of σ0 = 5 mm, ΔT = 60 K in an insulated box 8σ wide. At t = 112 s
/// (σ² ≈ 2σ0²) the peak ratio is (σ0²/σ²)^{3/2}; SPH at spacing 2 mm (σ0/h = 2.5) matches it
/// within 4 %, the profile E2 is under 3 %, and Σ m c T is constant to 1e-12.
#[test]
fn h3_gaussian_pulse() {
    let half = 0.03;
    let object = format!(
        "[[object]]\nname = \"box\"\nmaterial = \"a\"\nprimitive = {{ box = {{ min = [{m}, {m}, {m}], max = [{half}, {half}, {half}] }} }}",
        m = -half
    );
    let duration = 112.0;
    let mut sim = common::simulation(&frozen_scene(&object, 0.002, 1.0 / duration));
    let (sigma0, delta, ambient) = (0.005f64, 60.0f64, 20.0f64);
    {
        let p = sim.particles_mut();
        for i in 0..p.position.len() {
            let r2 = f64::from(p.position[i].length_squared());
            p.temperature[i] = ambient + delta * (-r2 / (2.0 * sigma0 * sigma0)).exp();
        }
    }
    let heat_before = total_heat(&sim);
    sim.advance_frame().unwrap();
    assert!((sim.clock().time - duration).abs() < 1e-9);
    let sigma2 = sigma0 * sigma0 + 2.0 * ALPHA * duration;
    let p = sim.particles();
    let exact = |r2: f64| ambient + delta * (sigma0 * sigma0 / sigma2).powf(1.5) * (-r2 / (2.0 * sigma2)).exp();
    let centre = (0..p.len()).min_by(|&a, &b| p.position[a].length().total_cmp(&p.position[b].length())).unwrap();
    let peak_ratio = (p.temperature[centre] - ambient) / delta;
    let expected = (sigma0 * sigma0 / sigma2).powf(1.5);
    assert!((expected - 0.354).abs() < 0.002, "reference peak ratio {expected}");
    assert!((peak_ratio - expected).abs() < 0.04 * expected, "peak ratio {peak_ratio} vs {expected}");
    let squared: f64 = (0..p.len()).map(|i| (p.temperature[i] - exact(f64::from(p.position[i].length_squared()))).powi(2)).sum();
    let e2 = (squared / p.len() as f64).sqrt() / (delta * expected);
    assert!(e2 < 0.03, "E2 = {e2}");
    let drift = (total_heat(&sim) - heat_before).abs() / heat_before;
    assert!(drift < 1e-12, "total heat drift {drift:e}");
}

/// H4, equal materials: blocks at 80 and 20 °C in contact at x = 0; the interface holds
/// T_i = 50 °C and each side follows the erf solution. At t = 60 s (diffusion length
/// 2√(αt) = 5.2 mm, spacing 1 mm) Einf < 5 % of T1 − T2 and the interface is within 1 K of 50.
#[test]
fn h4_blocks_in_contact() {
    let objects = r#"
[[object]]
name = "hot"
material = "a"
primitive = { box = { min = [-0.02, 0.0, 0.0], max = [0.0, 0.006, 0.006] } }
temperature = { uniform = 80.0 }
[[object]]
name = "cold"
material = "b"
primitive = { box = { min = [0.0, 0.0, 0.0], max = [0.02, 0.006, 0.006] } }
temperature = { uniform = 20.0 }
"#;
    let duration = 60.0;
    let mut sim = common::simulation(&frozen_scene(objects, 0.001, 1.0 / duration));
    sim.advance_frame().unwrap();
    let t = sim.clock().time;
    let p = sim.particles();
    let diffusion = 2.0 * (ALPHA * t).sqrt();
    let mut worst = 0.0f64;
    let mut interface = Vec::new();
    for i in 0..p.len() {
        let x = f64::from(p.position[i].x);
        let exact = 50.0 + 30.0 * libm_erf(-x / diffusion);
        worst = worst.max((p.temperature[i] - exact).abs());
        if x.abs() < 0.001 {
            interface.push(p.temperature[i]);
        }
    }
    let interface_mean = interface.iter().sum::<f64>() / interface.len() as f64;
    assert!((interface_mean - 50.0).abs() < 1.0, "interface at {interface_mean} °C");
    assert!(worst / 60.0 < 0.05, "Einf = {}", worst / 60.0);
}

/// erf by Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7), enough for these bounds.
fn libm_erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let poly = t * (0.254_829_592 + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let value = 1.0 - poly * (-x * x).exp();
    if x >= 0.0 { value } else { -value }
}

/// Newton cooling of a small-Biot sphere (R = 2 cm, k = 5 W/(m·K), h = 10 W/(m²·K):
/// Bi = hR/k = 0.04): the mean temperature follows the lumped solution
/// T = T∞ + (T0 − T∞) exp(−t/τ), τ = ρ c R/(3h) = 1500 s, within 10 % of T0 − T∞ at t = 600 s
/// (the lumped model itself is within ≈ Bi/5 = 1 % at this Biot number). This checks the
/// free-surface area that the colour-field gradient assigns to the particles: calibrated on flat
/// lattice faces, it over-counts a curved lattice surface by about 20 % (measured: 7 % of
/// T0 − T∞ too cool at 600 s).
#[test]
fn newton_cooling_of_a_small_biot_sphere() {
    let text = r#"
[scene]
particle_spacing = 0.002
fps = 0.0016666666666666668
frames = 2
[solver]
motion = false
max_dt = 100.0
heat = "explicit"
[thermal]
ambient = 20.0
surface_transfer = 10.0
[[material]]
name = "a"
density = 900.0
conductivity = 5.0
specific_heat = 2500.0
latent_heat = 0.0
[[object]]
name = "ball"
material = "a"
primitive = { sphere = { center = [0.0, 0.0, 0.0], radius = 0.02 } }
temperature = { uniform = 80.0 }
"#;
    let mut sim = common::simulation(text);
    sim.advance_frame().unwrap();
    let t = sim.clock().time;
    assert!((t - 600.0).abs() < 1e-6);
    let p = sim.particles();
    let mean = p.temperature.iter().sum::<f64>() / p.len() as f64;
    let lumped = 20.0 + 60.0 * (-t / 1500.0).exp();
    let stats = sim.frame_stats();
    eprintln!("sphere cooling: mean {mean:.3} °C, lumped {lumped:.3} °C, energy residual {:.3e} J of {:.3e} J exchanged", stats.energy_balance_residual, stats.heat_in);
    assert!((mean - lumped).abs() < 0.1 * 60.0, "mean {mean} vs lumped {lumped}");
    // The bookkeeping is exact: what left through the surface is what the ball lost.
    assert!(stats.energy_balance_residual.abs() < 1e-9 * stats.heat_in.abs(), "energy residual {}", stats.energy_balance_residual);
}

/// A block on a plate at 90 °C: the heat that entered through the plate and the surface equals
/// the change of Σ m c T to round-off (1e-9 of the heat exchanged), no temperature leaves the
/// initial range [20, 90] (the maximum principle of the explicit step), and the layer touching the
/// plate follows the conduction solution for a wall at the plate's surface.
#[test]
fn heated_plate_energy_balance_and_bounds() {
    let text = r#"
[scene]
particle_spacing = 0.002
fps = 0.05
frames = 2
[solver]
motion = false
max_dt = 100.0
heat = "explicit"
[thermal]
ambient = 20.0
surface_transfer = 10.0
[[material]]
name = "a"
density = 900.0
conductivity = 0.25
specific_heat = 2500.0
latent_heat = 0.0
[[object]]
name = "block"
material = "a"
primitive = { box = { min = [0.0, 0.0, 0.0], max = [0.02, 0.02, 0.01] } }
temperature = { uniform = 20.0 }
[[collider]]
ground = { height = 0.0 }
temperature = 90.0
"#;
    let mut sim = common::simulation(text);
    sim.advance_frame().unwrap();
    let stats = sim.frame_stats();
    let p = sim.particles();
    let (lo, hi) = p.temperature.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &t| (lo.min(t), hi.max(t)));
    eprintln!("hot plate: heat in {:.3e} J, residual {:.3e} J, T in [{lo:.3}, {hi:.3}]", stats.heat_in, stats.energy_balance_residual);
    assert!(stats.heat_in > 0.0);
    assert!(stats.energy_balance_residual.abs() < 1e-9 * stats.heat_in, "residual {}", stats.energy_balance_residual);
    assert!(lo >= 20.0 - 1e-9 && hi <= 90.0 + 1e-9, "T in [{lo}, {hi}]");
    // The bottom layer, half a spacing above the plate, against the semi-infinite solid suddenly
    // touching a wall: T = T_w + (T0 − T_w) erf(z / (2√(αt))), within 10 % of T_w − T0.
    let t = sim.clock().time;
    let bottom: Vec<f64> = (0..p.len()).filter(|&i| p.position[i].z < 0.002).map(|i| p.temperature[i]).collect();
    let mean = bottom.iter().sum::<f64>() / bottom.len() as f64;
    let exact = 90.0 - 70.0 * libm_erf(0.001 / (2.0 * (ALPHA * t).sqrt()));
    eprintln!("hot plate: bottom layer {mean:.2} °C, semi-infinite solution {exact:.2} °C");
    assert!((mean - exact).abs() < 7.0, "bottom layer {mean} vs {exact}");
}
