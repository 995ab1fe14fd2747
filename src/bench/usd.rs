//! `viscomelt bench --only usd`: the point cache's size and load time in both encodings.
//!
//! A lattice ball of about 110k particles with every optional attribute (velocities from a slow
//! swirl, temperatures from a vertical gradient with a per-particle scatter, phase from the
//! temperature, as a melt has them) is
//! written for three frames as text (`.usda`) and as crate (`.usd`). Reported per encoding: the
//! clips' bytes per particle per frame, the writer's wall time per frame, and — when a Python with
//! usd-core is named by the `VISCOMELT_PYTHON` environment variable — usd-core's time to open the
//! stage and to read one frame (every attribute of the object at frame 2), each the median of three
//! fresh processes. Without one the row says so instead of a number.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use glam::Vec3;
use serde::Serialize;

use crate::Error;
use crate::export::{ExportError, PointAttributes, PointsFrame, StageSettings, UsdCacheWriter};

/// One encoding's figures.
#[derive(Debug, Clone, Serialize)]
pub struct UsdBenchResult {
    /// `usda` or `usd (crate)`.
    pub encoding: String,
    /// Particles per frame.
    pub particles: usize,
    /// Frames written.
    pub frames: u32,
    /// Mean clip size over particles, bytes per particle per frame.
    pub bytes_per_particle_frame: f64,
    /// Writer wall time per frame (clip + stage, fsync included), ms.
    pub write_ms_per_frame: f64,
    /// usd-core: `Usd.Stage.Open` of the top-level stage, ms (median of 3 processes).
    pub open_ms: Option<f64>,
    /// usd-core: reading every attribute of the object at one frame after the open, ms.
    pub read_frame_ms: Option<f64>,
    /// Why the usd-core figures are missing, when they are.
    pub note: Option<String>,
}

const READ_SCRIPT: &str = r#"
import sys, time
from pxr import Usd
t0 = time.perf_counter()
stage = Usd.Stage.Open(sys.argv[1])
t1 = time.perf_counter()
prim = stage.GetPrimAtPath("/World/ball")
n = 0
for attr in prim.GetAuthoredAttributes():
    value = attr.Get(2)
    n += len(value) if value is not None else 0
t2 = time.perf_counter()
assert n > 0
print((t1 - t0) * 1e3, (t2 - t1) * 1e3)
"#;

/// Writes the ball in both encodings under the system's temporary directory and measures them.
pub fn run() -> Result<Vec<UsdBenchResult>, Error> {
    let positions = super::lattice_ball(0.0021, 0.0625);
    let n = positions.len();
    let dir = std::env::temp_dir().join(format!("viscomelt-bench-usd-{}", std::process::id()));
    let mut results = Vec::new();
    for (label, file) in [("usda (text)", "melt.usda"), ("usd (crate)", "melt.usd")] {
        let path = dir.join(file);
        let attributes = PointAttributes { velocity: true, temperature: true, phase: true };
        let settings = StageSettings { fps: 24.0, start_frame: 1, object_names: vec!["ball".into()], attributes };
        let mut writer = UsdCacheWriter::create(&path, settings).map_err(ExportError::from)?;
        let frames = 3u32;
        let started = Instant::now();
        for frame in 1..=i64::from(frames) {
            let t = frame as f32 / 24.0;
            let moved: Vec<Vec3> = positions.iter().map(|&p| p + Vec3::new(-p.y, p.x, -0.2) * 0.05 * t).collect();
            let velocities: Vec<Vec3> = positions.iter().map(|&p| Vec3::new(-p.y, p.x, -0.2) * 0.05).collect();
            // A gradient plus a per-particle scatter of a few tenths of a degree, as a conducting melt
            // has: every particle's temperature differs, as in a real cache.
            let temperature: Vec<f32> = moved.iter().enumerate().map(|(i, p)| 20.0 + 400.0 * (p.z + 0.0625) + 2.0 * t + 0.3 * ((i as f32) * 12.9898).sin()).collect();
            let phase: Vec<f32> = temperature.iter().map(|&c| ((c - 45.0) / 15.0).clamp(0.0, 1.0)).collect();
            let ids: Vec<i64> = (0..n as i64).collect();
            let object = PointsFrame { positions: &moved, velocities: Some(&velocities), ids: &ids, width: 0.0021, temperature: Some(&temperature), phase: Some(&phase) };
            writer.write_frame(frame, &[object]).map_err(ExportError::from)?;
        }
        let write_ms_per_frame = started.elapsed().as_secs_f64() * 1e3 / f64::from(frames);
        let clip_bytes: u64 = (1..=i64::from(frames)).map(|f| file_size(&dir.join("melt.frames").join(clip_name(file, f)))).sum();
        let (open_ms, read_frame_ms, note) = match usd_core_times(&path) {
            Ok((open, read)) => (Some(open), Some(read), None),
            Err(note) => (None, None, Some(note)),
        };
        results.push(UsdBenchResult {
            encoding: label.to_owned(),
            particles: n,
            frames,
            bytes_per_particle_frame: clip_bytes as f64 / (n as f64 * f64::from(frames)),
            write_ms_per_frame,
            open_ms,
            read_frame_ms,
            note,
        });
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(results)
}

fn clip_name(stage: &str, frame: i64) -> String {
    let extension = if stage.ends_with(".usda") { "usda" } else { "usdc" };
    format!("melt.{frame:04}.{extension}")
}

fn file_size(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

/// Median (open, read) ms of three fresh usd-core processes, or why there are none.
fn usd_core_times(stage: &Path) -> Result<(f64, f64), String> {
    let python = std::env::var_os("VISCOMELT_PYTHON").map(PathBuf::from).ok_or("not measured: set VISCOMELT_PYTHON to a Python with usd-core")?;
    let mut runs = Vec::new();
    for _ in 0..3 {
        let out = Command::new(&python).arg("-c").arg(READ_SCRIPT).arg(stage).output().map_err(|e| format!("not measured: {} does not run: {e}", python.display()))?;
        if !out.status.success() {
            return Err(format!("not measured: usd-core failed: {}", String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or_default()));
        }
        let text = String::from_utf8_lossy(&out.stdout);
        let mut numbers = text.split_whitespace().filter_map(|w| w.parse::<f64>().ok());
        match (numbers.next(), numbers.next()) {
            (Some(open), Some(read)) => runs.push((open, read)),
            _ => return Err(format!("not measured: unexpected usd-core output {text:?}")),
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Ok((median(runs.iter().map(|r| r.0).collect()), median(runs.iter().map(|r| r.1).collect())))
}

/// The rows of the bench table.
pub fn table(results: &[UsdBenchResult]) -> String {
    let mut out = format!("{:<18} {:>9} {:>6} {:>12} {:>10} {:>10} {:>12}\n", "usd cache", "particles", "frames", "B/particle/f", "write ms", "open ms", "read 1 fr ms");
    for r in results {
        let ms = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
        out.push_str(&format!("{:<18} {:>9} {:>6} {:>12.1} {:>10.1} {:>10} {:>12}\n", r.encoding, r.particles, r.frames, r.bytes_per_particle_frame, r.write_ms_per_frame, ms(r.open_ms), ms(r.read_frame_ms)));
        if let Some(note) = &r.note {
            out.push_str(&format!("    usd-core {note}\n"));
        }
    }
    out
}
