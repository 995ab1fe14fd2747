//! The flow cases of REFERENCES.md through `viscomelt validate`'s case code at its coarsest
//! resolution: the GNF rheometer (V2), the conservation checks and Huppert's viscous current.
//! V10 (rest) runs in tests/rest.rs.

use viscomelt::validate::{Case, CaseResult, Variant};

fn coarsest(case: Case, variant: Variant) -> Vec<CaseResult> {
    let results = case.run(variant, 0).unwrap_or_else(|e| panic!("{}: {e}", case.name()));
    for r in &results {
        eprintln!("{} {}: E2 {:.3e}, {} steps, {} CG iterations", r.case, r.series, r.error.e2, r.substeps, r.cg_iterations);
    }
    results
}

/// V2 rheometer: under an imposed uniform shear γ̇ = 1e-3 … 1e3 1/s the interior stress η γ̇
/// matches the GNF flow curve τ = (1 − exp(−η0 γ̇/τ0))(τ0 + K γ̇ⁿ) to a relative 1e-5 for
/// J = 0, 10, 1e3 and 1e6 (the corrected gradient is exact for a linear field; f32 round-off).
#[test]
fn v2_rheometer_follows_the_gnf_flow_curve() {
    let results = coarsest(Case::V2Rheometer, Variant::NONE);
    assert_eq!(results.len(), 4, "one series per J");
    for r in &results {
        assert!(r.error.e2 < 1e-5 && r.error.einf < 1e-5, "{}: E2 {}, Einf {}", r.series, r.error.e2, r.error.einf);
        // Spot values against the flow curve evaluated here independently (τ0 = 100 Pa,
        // K = 0.5 Pa·s, n = 1: γ̇1 = 200 1/s).
        for m in &r.metrics {
            let rate: f64 = m.name.split("= ").nth(1).and_then(|s| s.split(' ').next()).and_then(|s| s.parse().ok()).expect("rate in the metric name");
            let jump: f64 = r.series.split("J=").nth(1).and_then(|s| s.parse().ok()).expect("J in the series");
            let eta0 = (jump + 1.0) * 100.0 / 200.0;
            let curve = (1.0 - (-eta0 * rate / 100.0).exp()) * (100.0 + 0.5 * rate);
            assert!((m.value - curve).abs() < 1e-5 * curve, "{} {}: {} vs {curve}", r.series, m.name, m.value);
        }
    }
}

/// Linear momentum of a ball of random velocities without gravity or colliders: constant to
/// 1e-5 of Σ m|v| (explicit and implicit viscosity).
#[test]
fn linear_momentum_is_conserved() {
    for variant in [Variant::WCSPH_EXPLICIT, Variant::WCSPH_IMPLICIT] {
        for r in coarsest(Case::Momentum, variant) {
            assert!(r.error.e2 < 1e-5, "{}: drift {}", r.series, r.error.e2);
        }
    }
}

/// Angular momentum of a spinning ball: constant to 1e-4.
#[test]
fn angular_momentum_is_conserved() {
    for variant in [Variant::WCSPH_EXPLICIT, Variant::WCSPH_IMPLICIT] {
        for r in coarsest(Case::AngularMomentum, variant) {
            assert!(r.error.e2 < 1e-4, "{}: drift {}", r.series, r.error.e2);
        }
    }
}

/// A J = 1e6 ball in rigid rotation keeps its kinetic energy to 1e-3 (the viscous force
/// vanishes for v = ω × x) and its angular momentum to 1e-4.
#[test]
fn rigid_rotation_is_not_damped() {
    for r in coarsest(Case::RigidRotation, Variant::WCSPH_IMPLICIT) {
        assert!(r.error.e2 < 1e-3, "KE drift {}", r.error.e2);
        let l = r.metrics.iter().find(|m| m.name == "|L − L0| / |L0|").expect("metric");
        assert!(l.value < 1e-4, "L drift {}", l.value);
    }
}

/// A block translating uniformly moves by v t to 1e-3 spacings and keeps its velocity to 1e-4.
#[test]
fn uniform_translation_is_galilean() {
    for variant in [Variant::WCSPH_EXPLICIT, Variant::WCSPH_IMPLICIT] {
        for r in coarsest(Case::Galilean, variant) {
            assert!(r.error.e2 < 1e-3, "{}: displacement error {} spacings", r.series, r.error.e2);
            let dv = r.metrics.iter().find(|m| m.name == "max |v − v0| / |v0|").expect("metric");
            assert!(dv.value < 1e-4, "{}: velocity error {}", r.series, dv.value);
        }
    }
}

/// Huppert's (1982) axisymmetric viscous gravity current (`huppert-current`, DFSPH, 14 particles
/// across R0 = H = 6.8 cm, ν = 0.1 m²/s, no-slip ground, 6 s): r_N⁸ from the particles' second
/// moment grows at 0.13591 g V³/ν over 2–6 s within the case's bound at 14 across, 0.171 (issue
/// 11's 10 % at 24 across, first order below it; measured 0.874 of the rate, E2 0.126), V the
/// volume the particles fill.
#[test]
fn a_viscous_current_spreads_at_hupperts_rate() {
    for r in coarsest(Case::HuppertCurrent, Variant::DFSPH_IMPLICIT) {
        assert!((r.bound - 0.1 * 24.0 / 14.0).abs() < 1e-9, "{}: bound {}", r.series, r.bound);
        assert!(r.error.e2 < r.bound, "{}: |slope / exact − 1| = {}", r.series, r.error.e2);
    }
}

/// Slow tier (`cargo test --release --test validate_flow -- --ignored`, about 80 minutes on 2
/// cores): `huppert-current` with WCSPH at 14 across (441 s alone), and both solvers at 24
/// across (DFSPH 654 s, WCSPH 3,554–3,957 s), where the bound is issue 11's 10 %.
#[test]
#[ignore = "slow tier: WCSPH's Huppert current and both solvers at 24 across (about 80 minutes); run with --ignored"]
fn both_solvers_spread_at_hupperts_rate_at_the_issues_resolution() {
    for r in coarsest(Case::HuppertCurrent, Variant::WCSPH_IMPLICIT) {
        assert!(r.error.e2 < r.bound, "{}: |slope / exact − 1| = {}", r.series, r.error.e2);
    }
    for variant in [Variant::DFSPH_IMPLICIT, Variant::WCSPH_IMPLICIT] {
        for r in Case::HuppertCurrent.run(variant, 2).unwrap_or_else(|e| panic!("huppert-current: {e}")) {
            eprintln!("{} at 24 across: E2 {:.4}", r.series, r.error.e2);
            assert!((r.bound - 0.1).abs() < 1e-9 && r.error.e2 < r.bound, "{}: |slope / exact − 1| = {}", r.series, r.error.e2);
        }
    }
}
