//! The viscous operators on the rest lattice: a transverse (shear) sine wave in a fully periodic
//! box decays at −ν k² u. The strain operator (the default) must do so in every direction of
//! the lattice; the Weiler operator's lattice anisotropy is measured alongside, so the test also
//! shows it can tell an anisotropic operator apart.

mod common;

use glam::Vec3;
use viscomelt::Simulation;

/// Lattice particles per side of the periodic box.
const SIDE: usize = 24;
const SPACING: f64 = 1e-4;
/// Kinematic viscosity, m²/s.
const VISCOSITY: f64 = 1e-6;

fn periodic_box(operator: &str) -> Simulation {
    let side = SIDE as f64 * SPACING;
    common::simulation(&format!(
        r#"
[scene]
particle_spacing = {SPACING}
gravity = [0.0, 0.0, 0.0]
[solver]
pressure = "wcsph"
sound_speed = 0.01
viscosity = "explicit"
viscous_operator = "{operator}"
rigid = "off"
[domain]
min = [0.0, 0.0, 0.0]
max = [{side}, {side}, {side}]
periodic = ["X", "Y", "Z"]
[[material]]
name = "m"
density = 1000.0
yield_stress = 0.0
consistency = {consistency}
power_index = 1.0
[[object]]
name = "box"
material = "m"
primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [{side}, {side}, {side}] }} }}
"#,
        consistency = VISCOSITY * 1000.0
    ))
}

/// The decay rate of the wave u = U polarisation sin(k·x) over one short explicit step, over
/// the exact −ν |k|² u (least squares over all particles).
fn rate_ratio(operator: &str, wave: Vec3, polarisation: Vec3) -> f64 {
    let mut sim = periodic_box(operator);
    let amplitude = 1e-6f32;
    let p = sim.particles_mut();
    for i in 0..p.len() {
        p.velocity[i] = amplitude * polarisation * wave.dot(p.position[i]).sin();
    }
    let before: Vec<(i64, Vec3)> = p.id.iter().copied().zip(p.velocity.iter().copied()).collect();
    let dt = 1e-3 * SPACING * SPACING / VISCOSITY;
    sim.step(dt).unwrap();
    let p = sim.particles();
    let mut start = vec![Vec3::ZERO; p.len()];
    for (id, v) in before {
        start[id as usize] = v;
    }
    let exact_rate = -VISCOSITY * f64::from(wave.length_squared());
    let (mut measured_times_exact, mut exact_squared) = (0.0f64, 0.0f64);
    for i in 0..p.len() {
        let original = start[p.id[i] as usize];
        let measured = (p.velocity[i] - original).as_dvec3() / dt;
        let exact = exact_rate * original.as_dvec3();
        measured_times_exact += measured.dot(exact);
        exact_squared += exact.length_squared();
    }
    measured_times_exact / exact_squared
}

/// One wavelength along z (24 spacings) polarised along x, and one wavelength of the box along
/// the body diagonal, k = 2π/L (1, 1, 1) (13.9 spacings), polarised along (1, −1, 0). The strain
/// operator decays both at ν k² to 4 % (measured 1.1 % and 2.8 %, second order in k·spacing);
/// the Weiler operator decays the axis wave at 0.57 and the diagonal one at 1.18 (measured), as
/// its nearest lattice neighbours carry no shear along their own axis.
#[test]
fn shear_waves_decay_at_the_viscous_rate_in_every_lattice_direction() {
    let k = 2.0 * std::f32::consts::PI / (SIDE as f64 * SPACING) as f32;
    let axis = (Vec3::new(0.0, 0.0, k), Vec3::X);
    let diagonal = (Vec3::splat(k), Vec3::new(1.0, -1.0, 0.0).normalize());
    let strain = [axis, diagonal].map(|(wave, polarisation)| rate_ratio("strain", wave, polarisation));
    let weiler = [axis, diagonal].map(|(wave, polarisation)| rate_ratio("weiler", wave, polarisation));
    eprintln!("strain: axis {:.4}, diagonal {:.4}; weiler: axis {:.4}, diagonal {:.4}", strain[0], strain[1], weiler[0], weiler[1]);
    for (name, ratio) in ["axis", "diagonal"].iter().zip(strain) {
        assert!((ratio - 1.0).abs() < 0.04, "strain operator, {name} wave: rate ratio {ratio}");
    }
    assert!(weiler[0] < 0.65 && weiler[1] > 1.05, "Weiler operator: axis {} diagonal {}", weiler[0], weiler[1]);
}
