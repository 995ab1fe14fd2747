//! Materials of different density in contact (issue 11): the `two-density-contact` and
//! `two-layer-rest` cases of `viscomelt validate` at their coarsest resolution, with DFSPH (the
//! default) and WCSPH. Before the number-density form (Solenthaler & Pajarola 2008) the
//! mass-weighted density over-counted the light side of the face and under-counted the heavy side,
//! and the two pushed apart: measured at 1 mm, DFSPH moved the wax 6.8 mm and the aluminium 0.8 mm
//! apart in 1 s (the gap grew by 7.5 spacings); WCSPH separated them too (the issue: 72 and 24 mm in 2 s).

mod common;

use viscomelt::validate::{Case, CaseResult, Variant};

fn metric(result: &CaseResult, name: &str) -> f64 {
    result.metrics.iter().find(|m| m.name == name).unwrap_or_else(|| panic!("no metric {name:?} in {:?}", result.metrics)).value
}

/// Wax (900 kg/m³) beside aluminium (2700 kg/m³), frozen, no gravity, 2 s: the gap between their
/// faces changes by under 0.1 spacing (measured 0 DFSPH, 2.8e-4 WCSPH), and heat crosses the face:
/// the aluminium face layer ends within 2 % of the temperature difference of the contact temperature
/// (measured 21.62 °C against 21.96 °C; the aluminium warms as a whole, its diffusion length at 2 s is
/// 14 mm). The wax face layer, half a spacing from the face with a diffusion length of 0.44 mm, is
/// printed against semi-infinite conduction (measured 61.9 °C against 55.7 °C), not asserted.
/// Linear momentum holds to 1e-6 of the largest Σ m|v| (the issue's bound; measured 0 DFSPH,
/// 1.2e-8 WCSPH, which lost 9e-5 to the round-off of the pressure pairs inside each body and to
/// rounding every member's velocity the same way before both were removed).
#[test]
fn wax_and_aluminium_stay_in_contact_and_conduct() {
    for variant in [Variant::DFSPH_IMPLICIT, Variant::WCSPH_IMPLICIT] {
        for r in Case::TwoDensityContact.run(variant, 0).unwrap() {
            eprintln!("{} {}: gap change {:.3e} spacing; {:?}", r.case, r.series, r.error.e2, r.metrics);
            assert!(r.error.e2 <= r.bound, "{}: gap changed by {:.3e} spacing > {:e}", r.series, r.error.e2, r.bound);
            let face = metric(&r, "aluminium face layer T at 2 s, °C");
            let contact = r.metrics.iter().find(|m| m.name.starts_with("aluminium")).and_then(|m| m.reference).unwrap();
            assert!((face - contact).abs() <= 0.02 * (80.0 - 20.0), "{}: aluminium face {face:.3} °C, contact {contact:.3} °C", r.series);
            let momentum = metric(&r, "max |Σ m v| / max Σ m |v|");
            assert!(momentum <= 1e-6, "{}: momentum {momentum:.3e} of max Σ m|v| > 1e-6", r.series);
        }
    }
}

/// 4 cm of a 3000 kg/m³ liquid under 4 cm of a 1000 kg/m³ one in an open box, 0.8 s: each layer's
/// pressure gradient is its own ρ g within the case's bound, at most one particle has crossed the
/// interface by more than half a spacing (measured 0 with both), and it is at rest as V10 is
/// (max|v|/√(gH) under 0.05 and KE/(MgH) under 1e-4, tests/rest.rs; measured 0.013 and 1.3e-6
/// DFSPH, 0.0093 and 5.7e-6 WCSPH).
#[test]
fn a_dense_layer_under_a_light_one_rests_with_each_its_own_hydrostatic_gradient() {
    for variant in [Variant::DFSPH_IMPLICIT, Variant::WCSPH_IMPLICIT] {
        for r in Case::TwoLayerRest.run(variant, 0).unwrap() {
            eprintln!("{} {}: error {:.3e} (bound {:e}); {:?}", r.case, r.series, r.error.e2, r.bound, r.metrics);
            assert!(r.error.e2 <= r.bound, "{}: {:.3e} > {:e}", r.series, r.error.e2, r.bound);
            let crossed = metric(&r, "particles on the wrong side of the interface");
            assert!(crossed <= 1.0, "{}: {crossed} particles crossed the interface", r.series);
            assert!(metric(&r, "max|v| / √(gH)") < 0.05, "{}: {:?}", r.series, r.metrics);
            assert!(metric(&r, "KE / (M g H)") < 1e-4, "{}: {:?}", r.series, r.metrics);
        }
    }
}

/// The same column at the case's finest spacing (2.857 mm, 28 layers) with DFSPH: at rest as V10
/// is (tests/rest.rs: max|v|/√(gH) under 0.05, KE/(MgH) under 1e-4). When the walls' pressure
/// first entered the constant-density solve unrelaxed (dfsph::WALL_RELAXATION at 1), its bottom
/// corners over-corrected and rang from 0.1 s: max|v| 0.71 m/s at 0.15 s and, at the end,
/// max|v|/√(gH) 0.112 and KE/(MgH) 1.7e-4; measured now
/// 0.0069 and 3.7e-6.
#[test]
fn the_dense_layer_rests_at_the_finest_spacing_with_dfsph() {
    for r in Case::TwoLayerRest.run(Variant::DFSPH_IMPLICIT, 2).unwrap() {
        eprintln!("{} {}: error {:.3e} (bound {:e}); {:?}", r.case, r.series, r.error.e2, r.bound, r.metrics);
        assert!(r.error.e2 <= r.bound, "{}: {:.3e} > {:e}", r.series, r.error.e2, r.bound);
        assert!(metric(&r, "max|v| / √(gH)") < 0.05, "{}: {:?}", r.series, r.metrics);
        assert!(metric(&r, "KE / (M g H)") < 1e-4, "{}: {:?}", r.series, r.metrics);
    }
}

/// Under gravity, a frozen aluminium block (2 × 0.6 × 0.6 cm, 2700 kg/m³) resting on a frozen wax
/// block of the same size (900 kg/m³) on the ground stays put, with the rigid limit (default) and
/// without: each block's centre moves under 0.1 spacing in 2 s (measured 0.012 and 0.016 spacing
/// with the rigid limit, 0 without).
#[test]
fn a_dense_block_resting_on_a_light_one_stays_put() {
    for rigid in ["auto", "off"] {
        let text = format!(
            r#"
[scene]
particle_spacing = 0.001
fps = 24
frames = 48
[solver]
rigid = "{rigid}"
[[material]]
name = "wax"
preset = "paraffin_wax"
jump_solid = 1e8
jump_liquid = 1e8
[[material]]
name = "aluminium"
density = 2700.0
conductivity = 237.0
specific_heat = 897.0
solid_temperature = 640.0
liquid_temperature = 660.0
jump_solid = 1e8
jump_liquid = 1e8
[[object]]
name = "wax"
material = "wax"
primitive = {{ box = {{ min = [-0.01, -0.003, 0.0], max = [0.01, 0.003, 0.006] }} }}
[[object]]
name = "aluminium"
material = "aluminium"
primitive = {{ box = {{ min = [-0.01, -0.003, 0.006], max = [0.01, 0.003, 0.012] }} }}
[[collider]]
ground = {{ height = 0.0 }}
friction = 0.5
"#
        );
        let mut sim = common::simulation(&text);
        let centres = |sim: &viscomelt::Simulation| {
            let p = sim.particles();
            [0u16, 1].map(|object| {
                let members: Vec<usize> = (0..p.len()).filter(|&i| p.object[i] == object).collect();
                members.iter().map(|&i| p.position[i].as_dvec3()).sum::<glam::DVec3>() / members.len() as f64
            })
        };
        let start = centres(&sim);
        while !sim.finished() {
            sim.advance_frame().unwrap();
        }
        for (name, (before, after)) in ["wax", "aluminium"].iter().zip(start.iter().zip(centres(&sim))) {
            let moved = before.distance(after) / 0.001;
            eprintln!("rigid {rigid}: {name} moved {moved:.4} spacing");
            assert!(moved < 0.1, "rigid {rigid}: the {name} block moved {moved:.3} spacing");
        }
    }
}

/// Objects share the first object's lattice: two touching boxes whose lengths are not multiples of
/// the spacing (2 cm at 0.75 mm) start exactly one spacing apart across their face, as particles
/// inside one object are. With a lattice per object they started 0.67 spacing apart, and the frozen
/// wax and aluminium blocks flew apart (the gap grew 23 spacings in 2 s).
#[test]
fn touching_objects_start_one_spacing_apart_on_a_shared_lattice() {
    let spacing = 0.00075f32;
    let text = r#"
[scene]
particle_spacing = 0.00075
[[material]]
name = "wax"
preset = "paraffin_wax"
[[material]]
name = "metal"
density = 2700.0
[[object]]
name = "left"
material = "wax"
primitive = { box = { min = [-0.02, -0.003, -0.003], max = [0.0, 0.003, 0.003] } }
[[object]]
name = "right"
material = "metal"
primitive = { box = { min = [0.0, -0.003, -0.003], max = [0.02, 0.003, 0.003] } }
"#;
    let sim = common::simulation(text);
    let p = sim.particles();
    let (left, right): (Vec<usize>, Vec<usize>) = (0..p.len()).partition(|&i| p.object[i] == 0);
    let closest = left.iter().flat_map(|&i| right.iter().map(move |&j| (i, j))).map(|(i, j)| p.position[i].distance(p.position[j])).fold(f32::MAX, f32::min);
    assert!((closest / spacing - 1.0).abs() < 1e-4, "closest particles of the two objects {:.4} spacing apart", closest / spacing);
    let face_gap = right.iter().map(|&j| p.position[j].x).fold(f32::MAX, f32::min) - left.iter().map(|&i| p.position[i].x).fold(f32::MIN, f32::max);
    assert!((face_gap / spacing - 1.0).abs() < 1e-4, "the faces' layers {:.4} spacing apart", face_gap / spacing);
}
