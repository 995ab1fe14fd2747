//! `[domain]`: its checks, the periodic neighbour search, and the reference cases that need
//! periodic boundaries (H1, V1, V2 Couette, V4) plus the diffusion-rate check, at the coarsest
//! resolution.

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

/// V4 Bingham plug flow at J = 10, 100, 1000: E2 < 0.25 at 1 mm (10 particles across the
/// channel; measured 0.11, 0.16, 0.24), and at 0.67 mm E2 < 0.15 with the centre line within
/// 10 % of the Bingham plug speed (measured E2 0.089, 0.118, 0.113; speed 1.08, 0.94, 0.96). At 1 mm
/// the centre line of J = 1000 runs at 0.79 of it: the yielded layer is 2.5 spacings thick there.
#[test]
fn v4_bingham_plug_flow() {
    for r in coarsest(Case::V4Bingham, Variant::DFSPH_IMPLICIT) {
        assert!(r.error.e2 < 0.25, "{}: E2 {}", r.series, r.error.e2);
    }
    let finer = Case::V4Bingham.run(Variant::DFSPH_IMPLICIT, 1).unwrap_or_else(|e| panic!("v4-bingham: {e}"));
    for r in finer {
        let plug = r.metrics.iter().find(|m| m.name.starts_with("centre-line speed")).expect("plug metric");
        eprintln!("{} at 0.67 mm: E2 {:.3e}, plug speed ratio {:.3}", r.series, r.error.e2, plug.value);
        assert!(r.error.e2 < 0.15, "{} at 0.67 mm: E2 {}", r.series, r.error.e2);
        assert!((plug.value - 1.0).abs() < 0.1, "{} at 0.67 mm: plug speed ratio {}", r.series, plug.value);
    }
}

/// V2 with the moving plate at 10 particles across: at J = 10 the steady momentum flux matches
/// the flow curve at γ̇ = V0/L within 10 % for γ̇ = 1e-3 … 1e3 1/s (measured 2.7–5.6 %, the
/// held walls' first-order offset). The yield-plateau series (J = 1e3, 1e6) are in the report,
/// with the open defect stated there.
#[test]
fn v2_gnf_couette_at_j_10() {
    let results = coarsest(Case::V2GnfCouette, Variant::DFSPH_IMPLICIT);
    let r = results.iter().find(|r| r.series.ends_with("J=1e1")).expect("the J = 10 series");
    assert!(r.error.e2 < 0.1, "{}: E2 {}", r.series, r.error.e2);
}
