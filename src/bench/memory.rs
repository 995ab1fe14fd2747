//! `viscomelt bench --only memory`: the memory estimate of `viscomelt check` against the peak resident
//! memory of the run it estimates, for blocks of about 100k and 1M particles (`tests/memory.rs` does the
//! same at 10k). Both are child processes of the `viscomelt` binary, so each measures only itself.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde::Serialize;

/// Problems running or reading the measured child processes.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A child process could not be started or waited for.
    #[error("memory bench: {command}: {error}")]
    Child { command: String, error: std::io::Error },
    /// A child process failed, or said something this bench cannot read.
    #[error("memory bench: {command}: {message}")]
    Output { command: String, message: String },
}

/// One block: the estimate and the measured peak.
#[derive(Debug, Clone, Serialize)]
pub struct MemoryResult {
    /// Block name.
    pub name: String,
    /// Simulated particles.
    pub particles: usize,
    /// `viscomelt check`'s estimate of the peak resident memory, bytes.
    pub estimate_bytes: f64,
    /// The run's peak resident memory (`ru_maxrss`), bytes.
    pub peak_rss_bytes: f64,
    /// Wall time of the run, s.
    pub run_seconds: f64,
}

impl MemoryResult {
    /// estimate / measured.
    pub fn ratio(&self) -> f64 {
        self.estimate_bytes / self.peak_rss_bytes
    }
}

/// A block of `side`³ wax particles at 1 cm, at 50 °C (in the melting range) on the ground, with implicit
/// viscosity and heat so that every solver's arrays are in use, for `frames` frames.
pub fn block_scene(side: usize, frames: u32) -> String {
    let edge = side as f64 * 0.01;
    format!(
        "[scene]\nframes = {frames}\nparticle_spacing = 0.01\n[solver]\nviscosity = \"implicit\"\nheat = \"implicit\"\n\
         [[material]]\nname = \"wax\"\npreset = \"paraffin_wax\"\n[[object]]\nname = \"block\"\nmaterial = \"wax\"\n\
         primitive = {{ box = {{ min = [0.0, 0.0, 0.0], max = [{edge}, {edge}, {edge}] }} }}\ntemperature = {{ uniform = 50.0 }}\n\
         [[collider]]\nground = {{ height = 0.0 }}\n[thermal]\nambient = 20.0\n"
    )
}

/// Runs `command` to its end and returns its exit code and peak resident memory, bytes (`wait4`'s
/// `ru_maxrss`, Linux's kilobytes).
pub fn run_measured(command: &mut Command) -> Result<(i32, f64), BenchError> {
    run_measured_with_output(command, &mut |_, _| {})
}

/// [`run_measured`] with the child's stdout piped to `on_line(pid, line)`, line by line, while it runs (to
/// look at the child between lines, e.g. in `/proc/<pid>`).
#[cfg(unix)]
pub fn run_measured_with_output(command: &mut Command, on_line: &mut dyn FnMut(u32, &str)) -> Result<(i32, f64), BenchError> {
    use std::io::BufRead;
    let shown = format!("{command:?}");
    let mut child = command.stdout(std::process::Stdio::piped()).spawn().map_err(|error| BenchError::Child { command: shown.clone(), error })?;
    let pid = child.id();
    let mut read_error = None;
    if let Some(stdout) = child.stdout.take() {
        for line in std::io::BufReader::new(stdout).lines() {
            match line {
                Ok(line) => on_line(pid, &line),
                Err(error) => {
                    read_error = Some(error);
                    break;
                }
            }
        }
    }
    let pid = pid as libc::pid_t;
    let mut status = 0;
    // SAFETY: a zeroed rusage is a valid out-parameter; `pid` is the child just spawned and not yet reaped.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let reaped = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    if reaped != pid {
        return Err(BenchError::Child { command: shown, error: std::io::Error::last_os_error() });
    }
    if let Some(error) = read_error {
        return Err(BenchError::Child { command: shown, error });
    }
    let code = if libc::WIFEXITED(status) { libc::WEXITSTATUS(status) } else { 128 + libc::WTERMSIG(status) };
    Ok((code, usage.ru_maxrss as f64 * 1024.0))
}

/// Where the peak resident memory of a child cannot be read this way.
#[cfg(not(unix))]
pub fn run_measured_with_output(command: &mut Command, _on_line: &mut dyn FnMut(u32, &str)) -> Result<(i32, f64), BenchError> {
    Err(BenchError::Output { command: format!("{command:?}"), message: "peak resident memory of a child is read with wait4 (Unix only)".to_owned() })
}

/// `viscomelt check SCENE`'s particle count and peak estimate, bytes.
pub fn check_estimate(binary: &Path, scene: &Path) -> Result<(usize, f64), BenchError> {
    let mut command = Command::new(binary);
    command.arg("check").arg(scene);
    let shown = format!("{command:?}");
    let output = command.output().map_err(|error| BenchError::Child { command: shown.clone(), error })?;
    let text = String::from_utf8_lossy(&output.stdout);
    let unreadable = |message: &str| BenchError::Output { command: shown.clone(), message: format!("{message}: {text}{}", String::from_utf8_lossy(&output.stderr)) };
    if !output.status.success() {
        return Err(unreadable("failed"));
    }
    let particles = text
        .lines()
        .find_map(|line| line.trim().split_once(" particles, ").and_then(|(count, _)| count.parse().ok()))
        .ok_or_else(|| unreadable("no particle count"))?;
    let mib: f64 = text
        .split_once("memory estimate: ")
        .and_then(|(_, rest)| rest.split_whitespace().next())
        .and_then(|number| number.parse().ok())
        .ok_or_else(|| unreadable("no memory estimate"))?;
    Ok((particles, mib * 1024.0 * 1024.0))
}

/// Estimates and runs the block of `side`³ particles for `frames` frames with `binary`, in `dir`.
pub fn measure(binary: &Path, name: &str, side: usize, frames: u32, dir: &Path) -> Result<MemoryResult, BenchError> {
    let scene = dir.join(format!("{name}.toml"));
    std::fs::write(&scene, block_scene(side, frames)).map_err(|error| BenchError::Child { command: format!("write {}", scene.display()), error })?;
    let (particles, estimate_bytes) = check_estimate(binary, &scene)?;
    let out = dir.join(format!("{name}.out"));
    let mut command = Command::new(binary);
    command.arg("run").arg(&scene).arg("--quiet").arg("--out").arg(&out);
    let started = std::time::Instant::now();
    let (code, peak_rss_bytes) = run_measured(&mut command)?;
    if code != 0 {
        return Err(BenchError::Output { command: format!("{command:?}"), message: format!("exited {code}") });
    }
    let _ = std::fs::remove_dir_all(&out);
    Ok(MemoryResult { name: name.to_owned(), particles, estimate_bytes, peak_rss_bytes, run_seconds: started.elapsed().as_secs_f64() })
}

/// The blocks of `viscomelt bench --only memory` (those whose name contains `only`), run by this
/// executable, which must be the `viscomelt` binary.
pub fn run_all(only: &str) -> Result<Vec<MemoryResult>, BenchError> {
    let binary = std::env::current_exe().map_err(|error| BenchError::Child { command: "current_exe".to_owned(), error })?;
    if !binary.file_stem().is_some_and(|stem| stem.to_string_lossy().starts_with("viscomelt")) {
        return Err(BenchError::Output {
            command: binary.display().to_string(),
            message: "the memory bench runs the viscomelt binary as a child process: run it as `viscomelt bench --only memory`".to_owned(),
        });
    }
    let dir: PathBuf = std::env::temp_dir().join(format!("viscomelt-memory-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|error| BenchError::Child { command: format!("create {}", dir.display()), error })?;
    let results = [("memory_100k", 47, 3), ("memory_1m", 100, 2)]
        .into_iter()
        .filter(|(name, _, _)| name.contains(only))
        .map(|(name, side, frames)| measure(&binary, name, side, frames, &dir))
        .collect();
    let _ = std::fs::remove_dir_all(&dir);
    results
}

/// A plain-text table.
pub fn table(results: &[MemoryResult]) -> String {
    let mut out = format!("{:<18} {:>9} {:>14} {:>14} {:>8} {:>8}\n", "memory", "particles", "estimate MiB", "peak RSS MiB", "ratio", "run s");
    for r in results {
        out.push_str(&format!(
            "{:<18} {:>9} {:>14.1} {:>14.1} {:>8.3} {:>8.1}\n",
            r.name,
            r.particles,
            r.estimate_bytes / 1048576.0,
            r.peak_rss_bytes / 1048576.0,
            r.ratio(),
            r.run_seconds
        ));
    }
    out
}
