//! The heat cases of REFERENCES.md (H2–H5 and heat conservation) through `viscomelt validate`'s
//! own case code, at its coarsest resolution. Each asserts E2 against the bound stated with the
//! case (and printed in docs/validation.md) and the centre values REFERENCES.md tabulates.

use viscomelt::validate::{Case, CaseResult, Variant};

fn coarsest(case: Case, variant: Variant) -> CaseResult {
    let mut results = case.run(variant, 0).unwrap_or_else(|e| panic!("{}: {e}", case.name()));
    assert_eq!(results.len(), 1);
    let result = results.remove(0);
    eprintln!("{} {}: E2 {:.3e}, Einf {:.3e}, {} steps", result.case, result.series, result.error.e2, result.error.einf, result.substeps);
    for m in &result.metrics {
        eprintln!("  {}: {:e} (reference {:?})", m.name, m.value, m.reference);
    }
    result
}

fn metric(result: &CaseResult, name: &str) -> (f64, f64) {
    let m = result.metrics.iter().find(|m| m.name == name).unwrap_or_else(|| panic!("no metric {name:?}"));
    (m.value, m.reference.expect("metric has a reference"))
}

/// H2 cube, 9 particles per side: E2 < 0.012 over Fo 0.02, 0.05, 0.1 (measured 6.5e-3); the
/// centre within 0.01 of REFERENCES.md's 0.9273, 0.4607, 0.1068 (measured +0.0016, +0.0049,
/// +0.0011).
#[test]
fn h2_cube_cools_like_the_series_solution() {
    let r = coarsest(Case::H2Cube, Variant::HEAT_EXPLICIT);
    assert!(r.error.e2 < 0.012, "E2 {}", r.error.e2);
    for (fourier, published) in [("0.02", 0.9273), ("0.05", 0.4607), ("0.10", 0.1068)] {
        let (measured, exact) = metric(&r, &format!("centre θ at Fo {fourier}"));
        // The centre particle sits at the centre: the series there is the published value.
        assert!((exact - published).abs() < 1e-4, "series {exact} vs {published}");
        assert!((measured - published).abs() < 0.01, "Fo {fourier}: {measured} vs {published}");
    }
}

/// H2 sphere, R = 6 spacings: E2 < 0.05 (measured 0.018); centre within 0.03 of 0.9660,
/// 0.7071, 0.2771 (measured −0.0017, −0.0118, −0.0089).
#[test]
#[expect(clippy::approx_constant, reason = "0.7071 is REFERENCES.md's tabulated centre value at Fo 0.1, not 1/√2")]
fn h2_sphere_cools_like_the_series_solution() {
    let r = coarsest(Case::H2Sphere, Variant::HEAT_EXPLICIT);
    assert!(r.error.e2 < 0.05, "E2 {}", r.error.e2);
    for (fourier, published) in [("0.05", 0.9660), ("0.10", 0.7071), ("0.20", 0.2771)] {
        let (measured, _) = metric(&r, &format!("centre θ at Fo {fourier}"));
        assert!((measured - published).abs() < 0.03, "Fo {fourier}: {measured} vs {published}");
    }
}

/// H3 Gaussian pulse: E2 < 1e-3 (measured 6.4e-4); peak ratio 0.354 at σ² = 2σ0² within 0.01
/// (measured 0.350 at σ0 = 1.75 spacings); total heat constant to 1e-12.
#[test]
fn h3_pulse_spreads_and_keeps_its_heat() {
    let r = coarsest(Case::H3Pulse, Variant::HEAT_EXPLICIT);
    assert!(r.error.e2 < 1e-3, "E2 {}", r.error.e2);
    let (peak, exact_peak) = metric(&r, "peak ratio (T − T∞)/ΔT");
    assert!((exact_peak - 0.354).abs() < 2e-3);
    assert!((peak - 0.354).abs() < 0.01, "peak ratio {peak}");
    let (drift, _) = metric(&r, "relative drift of Σ m c T");
    assert!(drift < 1e-12, "heat drift {drift}");
}

/// H4, same material: E2 < 0.02 (measured 0.018), and the two layers at the interface average T_i = 50 °C to
/// 0.05 K (their exact mean is 50 by symmetry).
#[test]
fn h4_equal_blocks_meet_at_the_mean() {
    let r = coarsest(Case::H4Equal, Variant::HEAT_EXPLICIT);
    assert!(r.error.e2 < 0.02, "E2 {}", r.error.e2);
    let (interface, _) = metric(&r, "mean of the two interface layers, °C");
    assert!((interface - 50.0).abs() < 0.05, "interface {interface}");
}

/// H4 with k2 = 4 k1: E2 < 0.02 against the erf solution with T_i = 40 °C, and the interface
/// layers within 0.3 K of the exact mean of those two layers (43.23 °C).
#[test]
fn h4_unequal_blocks_follow_the_effusivity_mean() {
    let r = coarsest(Case::H4Unequal, Variant::HEAT_EXPLICIT);
    assert!(r.error.e2 < 0.02, "E2 {}", r.error.e2);
    let (measured, exact) = metric(&r, "mean of the two interface layers, °C");
    assert!((measured - exact).abs() < 0.3, "interface layers {measured} vs {exact}");
    let (interface, _) = metric(&r, "T_i, °C");
    assert!((interface - 40.0).abs() < 1e-12);
}

/// H5: explicit steps with dt Σ w ≤ 1 never leave [20, 80] °C (relative excursion 1e-12).
#[test]
fn h5_explicit_heat_keeps_the_maximum_principle() {
    let r = coarsest(Case::H5MaxPrinciple, Variant::HEAT_EXPLICIT);
    assert!(r.error.e2 <= 1e-12, "excursion {}", r.error.e2);
    assert!(r.substeps > 10, "only {} steps checked", r.substeps);
}

/// Insulated blocks in contact: Σ m c T constant to 1e-12 (relative) and the energy balance
/// closes to 1e-9 J.
#[test]
fn heat_is_conserved_with_insulated_surfaces() {
    let r = coarsest(Case::HeatConservation, Variant::HEAT_EXPLICIT);
    assert!(r.error.e2 < 1e-12, "drift {}", r.error.e2);
    let (residual, _) = metric(&r, "energy-balance residual, J");
    assert!(residual.abs() < 1e-9, "residual {residual}");
}

/// The heat cases with motion on and J = 1e8 (REFERENCES.md: frozen first, then moving): the
/// neighbour search and reordering, DFSPH and the rigid limit run around the heat solve, and
/// each case stays inside the bound of its frozen run (measured: the same E2 to 3 digits).
#[test]
fn heat_cases_with_motion_on_keep_their_bounds() {
    for case in [Case::H2Cube, Case::H2Sphere, Case::H3Pulse, Case::H4Equal, Case::H4Unequal] {
        let r = coarsest(case, Variant::HEAT_EXPLICIT_MOVING);
        assert!(r.error.e2 < case.bound().0, "{}: E2 {}", case.name(), r.error.e2);
    }
}
