//! `viscomelt check`'s memory estimate against the peak resident memory of the run it estimates, at the
//! small end (a 22³ = 10,648-particle block with every solver's arrays in use): within 25 %. The large end
//! (100k and 1M particles) is `viscomelt bench --only memory`.

use std::path::Path;

use viscomelt::bench::memory;

#[cfg(unix)]
#[test]
fn check_estimates_the_peak_resident_memory_of_a_10k_run_within_a_quarter() {
    let dir = std::env::temp_dir().join(format!("viscomelt-memory-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let binary = Path::new(env!("CARGO_BIN_EXE_viscomelt"));
    let result = memory::measure(binary, "block_10k", 22, 3, &dir).unwrap_or_else(|e| panic!("{e}"));
    std::fs::remove_dir_all(&dir).expect("clean up");
    println!("{}", memory::table(std::slice::from_ref(&result)));
    assert_eq!(result.particles, 22 * 22 * 22);
    let ratio = result.ratio();
    assert!((0.75..=1.25).contains(&ratio), "estimate / peak RSS = {ratio:.3}\n{}", memory::table(&[result]));
}
