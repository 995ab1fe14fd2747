//! Issue 3: implicit and explicit viscosity agree where both are affordable, on V1 of
//! REFERENCES.md (start-up plane Poiseuille, periodic in x and y; `viscomelt validate` runs it at
//! three resolutions).

use viscomelt::validate::{Case, CaseResult, Variant};

fn coarsest(variant: Variant) -> CaseResult {
    let results = Case::V1Poiseuille.run(variant, 0).unwrap_or_else(|e| panic!("V1: {e}"));
    let r = results.into_iter().next().expect("one series");
    assert!(r.failure.is_none(), "{}: {:?}", r.series, r.failure);
    for m in &r.metrics {
        eprintln!("{}: {}: {:e} (reference {:?})", r.series, m.name, m.value, m.reference);
    }
    eprintln!("{}: {} substeps, {} CG iterations", r.series, r.substeps, r.cg_iterations);
    r
}

/// Backward Euler (implicit, 4.4× the step) and forward Euler (explicit) on the same strain
/// operator: the centre-line velocity at t = 0.0225, 0.045 and 0.1125 s agrees within 6 %
/// (measured 3.5 %, 4.5 %, 3.5 %: backward Euler's first-order time error at dt = 4.5 ms against
/// the slowest mode's 0.1 s), and at t = 0.0225 s both are within 3 % of Morris et al.'s series
/// (measured 1.1 % explicit, 2.5 % implicit).
#[test]
fn v1_implicit_and_explicit_viscosity_agree() {
    let explicit = coarsest(Variant::DFSPH_EXPLICIT);
    let implicit = coarsest(Variant::DFSPH_IMPLICIT);
    assert!(implicit.substeps * 4 < explicit.substeps, "implicit {} vs explicit {} substeps", implicit.substeps, explicit.substeps);
    for (e, i) in explicit.metrics.iter().zip(&implicit.metrics).take(3) {
        let difference = (e.value - i.value).abs() / e.value.abs();
        assert!(difference < 0.06, "{}: explicit {} implicit {}", e.name, e.value, i.value);
    }
    for r in [&explicit, &implicit] {
        let first = &r.metrics[0];
        let reference = first.reference.expect("the series value");
        assert!((first.value - reference).abs() < 0.03 * reference, "{} {}: {} vs {}", r.series, first.name, first.value, reference);
    }
}
