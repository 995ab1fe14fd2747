//! Parallel sums whose result does not depend on the thread count or on scheduling.
//!
//! Rayon's `sum` adds along a tree whose shape follows work stealing, so a float sum can differ
//! in its last bits between two runs of the same step; a solver's stopping test or a checkpoint
//! comparison then sees the difference, and runs stop being byte-identical. These add fixed
//! chunks in order, in parallel, and then the chunks' sums in order.

use rayon::prelude::*;

/// Indices per chunk: large enough that a chunk outweighs its task, small enough to balance.
pub const CHUNK: usize = 4096;

/// Σ term(i) over `0..len`, in f64.
pub fn ordered_sum(len: usize, term: impl Fn(usize) -> f64 + Sync) -> f64 {
    let partial: Vec<f64> = (0..len.div_ceil(CHUNK))
        .into_par_iter()
        .map(|chunk| (chunk * CHUNK..len.min((chunk + 1) * CHUNK)).map(&term).sum())
        .collect();
    partial.iter().sum()
}

/// Σ term(i, &mut values[i]), in f64: a pass that writes each element and sums what it measured.
pub fn ordered_sum_mut<T: Send>(values: &mut [T], term: impl Fn(usize, &mut T) -> f64 + Sync) -> f64 {
    let partial: Vec<f64> = values
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(chunk, part)| part.iter_mut().enumerate().map(|(k, value)| term(chunk * CHUNK + k, value)).sum())
        .collect();
    partial.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Terms whose float sum depends on the order they are added in.
    fn term(i: usize) -> f64 {
        1.0 / (1.0 + i as f64) * if i % 3 == 0 { 1e8 } else { 1.0 }
    }

    #[test]
    fn the_sum_is_the_chunked_sequential_sum_whatever_the_thread_count() {
        let len = 3 * CHUNK + 17;
        let expected: f64 = (0..len.div_ceil(CHUNK)).map(|c| (c * CHUNK..len.min((c + 1) * CHUNK)).map(term).sum::<f64>()).sum();
        for threads in [1, 2, 3, 8] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            for _ in 0..20 {
                assert_eq!(pool.install(|| ordered_sum(len, term)).to_bits(), expected.to_bits(), "{threads} threads");
                let mut values = vec![0.0; len];
                let sum = pool.install(|| ordered_sum_mut(&mut values, |i, v| {
                    *v = term(i);
                    *v
                }));
                assert_eq!(sum.to_bits(), expected.to_bits(), "{threads} threads, writing");
                assert!(values.iter().enumerate().all(|(i, &v)| v == term(i)));
            }
        }
        let exact: f64 = (0..len).map(term).sum();
        assert!((ordered_sum(len, term) - exact).abs() <= 1e-12 * exact, "differs from the sequential sum beyond round-off");
    }
}
