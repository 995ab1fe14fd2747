//! What the benchmark process used: its peak resident memory, for the bytes-per-particle figures,
//! and its CPU time, which on a shared machine says more than the wall time.
//!
//! The peak is `getrusage(RUSAGE_SELF).ru_maxrss`: the high-water mark of the whole process's
//! resident set (the binary and its shared libraries, the thread stacks, every allocation the
//! scene makes, and whatever earlier scenes left resident in the allocator). Before each scene the
//! mark is reset to the current resident set by writing `5` to `/proc/self/clear_refs` (Linux ≥ 4.0),
//! so that a scene's peak is not an earlier, larger scene's; where the reset is refused the peak is
//! the process's since it started, and [`PeakMemory::reset`] says so.

use serde::Serialize;

/// The resident set at the start of a measurement and its peak over it.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PeakMemory {
    /// Resident set when the measurement started (after the reset), bytes.
    pub baseline_bytes: u64,
    /// Largest resident set since then, bytes (`ru_maxrss`).
    pub peak_bytes: u64,
    /// Whether the high-water mark was reset at the start (otherwise `peak_bytes` is the
    /// process's peak since it started).
    pub reset: bool,
}

impl PeakMemory {
    /// Peak bytes per particle (the whole process's peak over `particles`).
    pub fn bytes_per_particle(&self, particles: usize) -> f64 {
        self.peak_bytes as f64 / particles.max(1) as f64
    }
}

/// Starts a measurement: resets the high-water mark where the kernel allows it.
pub fn start() -> Started {
    let reset = std::fs::write("/proc/self/clear_refs", "5").is_ok();
    Started { baseline_bytes: current_rss_bytes().unwrap_or(0), reset }
}

/// A running measurement ([`start`]).
#[derive(Debug, Clone, Copy)]
pub struct Started {
    baseline_bytes: u64,
    reset: bool,
}

impl Started {
    /// The peak since [`start`].
    pub fn finish(self) -> PeakMemory {
        PeakMemory { baseline_bytes: self.baseline_bytes, peak_bytes: peak_rss_bytes(), reset: self.reset }
    }
}

/// `getrusage(RUSAGE_SELF)`, `None` if the call fails.
fn usage() -> Option<libc::rusage> {
    let mut usage = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage writes a `rusage` into the pointer it is given and nothing else.
    let status = unsafe { libc::getrusage(libc::RUSAGE_SELF, usage.as_mut_ptr()) };
    // SAFETY: on success the struct is initialised (and it was zeroed before).
    (status == 0).then(|| unsafe { usage.assume_init() })
}

/// `ru_maxrss` of this process, bytes (Linux reports KiB).
pub fn peak_rss_bytes() -> u64 {
    usage().map_or(0, |u| u64::try_from(u.ru_maxrss).unwrap_or(0) * 1024)
}

/// User + system CPU time of every thread of this process so far, s.
pub fn cpu_seconds() -> f64 {
    let seconds = |t: libc::timeval| t.tv_sec as f64 + 1e-6 * t.tv_usec as f64;
    usage().map_or(0.0, |u| seconds(u.ru_utime) + seconds(u.ru_stime))
}

/// User + system CPU time of this process's waited-for children so far, s.
pub fn children_cpu_seconds() -> f64 {
    let mut usage = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage writes a `rusage` into the pointer it is given and nothing else.
    let status = unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, usage.as_mut_ptr()) };
    if status != 0 {
        return 0.0;
    }
    // SAFETY: on success the struct is initialised (and it was zeroed before).
    let u = unsafe { usage.assume_init() };
    let seconds = |t: libc::timeval| t.tv_sec as f64 + 1e-6 * t.tv_usec as f64;
    seconds(u.ru_utime) + seconds(u.ru_stime)
}

/// The current resident set, bytes (`/proc/self/statm`), `None` where it cannot be read.
pub fn current_rss_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    Some(pages * u64::try_from(page).ok()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_allocation_shows_in_the_peak_and_the_reset_forgets_it() {
        let before = start();
        let block = vec![1u8; 64 << 20];
        std::hint::black_box(&block);
        let with_block = before.finish();
        assert!(with_block.peak_bytes >= with_block.baseline_bytes + (60 << 20), "{with_block:?}");
        drop(block);
        let after = start();
        let without = after.finish();
        if without.reset {
            // The mark went back to the resident set after the 64 MiB were returned (they were one
            // mmap), so it is well under the earlier peak.
            assert!(without.peak_bytes + (32 << 20) < with_block.peak_bytes, "{without:?} vs {with_block:?}");
        }
    }
}
