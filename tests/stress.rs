//! The stiff and extreme suite of issue 4 (`viscomelt validate --stress`) at its test size
//! (8 mm spacing, 125 particles, 0.5 s). Every case must finish without a solver failure or a
//! non-finite value, keep its kinetic energy under the energy released (KE0 + ΔPE + initial
//! elastic energy, +5 % for the time integration), keep temperatures inside their initial range
//! widened by the collider and air temperatures, and pass its own check (error ≤ 1: the ratio
//! to its bound).

use viscomelt::validate::{CaseResult, StressCase};

fn run(case: StressCase) -> Vec<CaseResult> {
    let results = case.run(true).unwrap_or_else(|e| panic!("{}: {e}", case.name()));
    for r in &results {
        eprintln!("{} {}: check {:.3e}, {} steps, {} CG iterations, {:.2} s", r.case, r.series, r.error.e2, r.substeps, r.cg_iterations, r.wall_seconds);
        for m in &r.metrics {
            eprintln!("  {}: {:e}", m.name, m.value);
        }
    }
    results
}

fn metric(result: &CaseResult, name: &str) -> f64 {
    result.metrics.iter().find(|m| m.name == name).unwrap_or_else(|| panic!("no metric {name:?}")).value
}

fn assert_sound(result: &CaseResult) {
    assert!(result.failure.is_none(), "{} {}: {:?}", result.case, result.series, result.failure);
    assert!(result.error.e2.is_finite() && result.error.e2 <= 1.0, "{} {}: check {}", result.case, result.series, result.error.e2);
    assert!(metric(result, "max KE / allowed") <= 1.0, "{} {}: energy", result.case, result.series);
    assert!(metric(result, "temperature excursion, K") <= 1e-9, "{} {}: temperature", result.case, result.series);
}

/// J = 0, 1, 1e2, 1e4, 1e6, 1e8 on one block: all sound.
#[test]
fn jump_numbers_from_zero_to_1e8() {
    let results = run(StressCase::JumpSweep);
    assert_eq!(results.len(), 6);
    results.iter().for_each(assert_sound);
}

/// Half frozen (J = 1.1e8), half molten (J = 10) in one block: an η0 ratio of 1e7.
#[test]
fn viscosity_ratio_of_1e7_in_one_object() {
    run(StressCase::ViscosityRatio).iter().for_each(assert_sound);
}

/// A 1000 K step between the halves of one block.
#[test]
fn temperature_step_of_1000_kelvin() {
    run(StressCase::TemperatureStep).iter().for_each(assert_sound);
}

/// All frozen: the fastest particle stays under the GNF creep speed ρ g H² / η0.
#[test]
fn all_frozen_block_only_creeps() {
    for r in run(StressCase::AllFrozen) {
        assert_sound(&r);
        let creep = metric(&r, "creep bound ρ g H² / η0, m/s");
        assert!(metric(&r, "max speed, m/s") < creep, "speed over the creep bound {creep}");
    }
}

/// All molten: no particle faster than 1.1 × free fall from the block's height, √(2 g H).
#[test]
fn all_molten_block_never_outruns_free_fall() {
    for r in run(StressCase::AllMolten) {
        assert_sound(&r);
        assert!(metric(&r, "max speed, m/s") < 1.1 * (2.0f64 * 9.81 * 0.04).sqrt());
    }
}

fn stacked(pressure: &str) -> CaseResult {
    run(StressCase::Stacked).into_iter().find(|r| r.series.ends_with(pressure)).expect("series of the pressure solver")
}

/// Eight particles on one point, WCSPH: the repulsion releases at most their elastic energy.
#[test]
fn particles_stacked_on_one_point_wcsph() {
    let r = stacked("wcsph");
    assert_sound(&r);
    assert!(metric(&r, "initial elastic energy, J") > 0.0, "the stack was not compressed");
}

/// The same with DFSPH, the default. Two things make it pass: coincident particles are moved
/// apart (no pair force can separate them, src/sim/coincident.rs), and the constant-density
/// solve removes at most 5 % of rest density of compression per step (else its 1/dt
/// corrections move the overlap further than half a support radius in one step at any dt);
/// without either one the run stops with `Unstable` (measured).
#[test]
fn particles_stacked_on_one_point_dfsph() {
    assert_sound(&stacked("dfsph"));
}

/// A block at its solidus on a plate held at its liquidus.
#[test]
fn heated_collider_at_the_melting_point() {
    run(StressCase::HeatedContact).iter().for_each(assert_sound);
}

/// max_dt = 1 s and time_scale = 1e4 on a block on a hot plate.
#[test]
fn extreme_max_dt_and_time_scale() {
    run(StressCase::ExtremeStep).iter().for_each(assert_sound);
}
