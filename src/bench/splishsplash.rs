//! SPlisHSPlasH beside the dam breaks of `viscomelt bench` (`--splishsplash BINARY`): after each
//! DFSPH dam-break row, its `SPHSimulator` runs the same scene (its `DamBreakModel` with the
//! row's fluid), and the row gives our wall time per simulated second over its own.
//!
//! The scene is the one of REFERENCES.md ("Speed to beat"), written as SPlisHSPlasH reads it:
//! Y up, its volume-map walls (`boundaryHandlingMethod` 2) on a unit box scaled to the container,
//! the block translated as in its scene file, DFSPH with its tolerances, the CFL step capped at
//! 5 ms, its particle density exported at 25 fps as legacy VTK. Its viscosity is that of the row:
//! none for water, its "Standard viscosity" at ν = 0.01 m²/s, Weiler et al. 2018 for the viscous
//! variants. Its time is the sum of its `SimStep` timer (the stepping, without its setup and
//! export); its steps are its DFSPH iterations over their mean per step.
//!
//! Its density is read back as ours is measured: the mean over frames of the mean compression
//! max(ρ/ρ0 − 1, 0) and its largest value. The signed median ρ/ρ0 − 1 of its first and last
//! frames is given too: SPlisHSPlasH gives a fluid particle the volume 0.8 (2r)³, so a block
//! sampled on its lattice of spacing 2r starts at 0.8 of its rest density, which the median shows.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde::Serialize;

/// Problems running SPlisHSPlasH or reading what it wrote.
#[derive(Debug, thiserror::Error)]
pub enum AnchorError {
    /// Its scene, model or output directory could not be written.
    #[error("SPlisHSPlasH anchor: {path}: {error}")]
    Write { path: PathBuf, error: std::io::Error },
    /// The binary could not be started.
    #[error("SPlisHSPlasH anchor: {command}: {error}")]
    Start { command: String, error: std::io::Error },
    /// It failed, or printed or wrote something this bench cannot read.
    #[error("SPlisHSPlasH anchor: {command}: {message}")]
    Output { command: String, message: String },
}

/// Its run of one dam break.
#[derive(Debug, Clone, Serialize)]
pub struct AnchorRun {
    /// The command line.
    pub command: String,
    /// Simulated time, s (the sum of its steps).
    pub simulated_seconds: f64,
    /// The sum of its `SimStep` timer, s.
    pub step_seconds: f64,
    /// Steps taken.
    pub steps: f64,
    /// Constant-density iterations per step.
    pub pressure_iterations_per_step: f64,
    /// Divergence iterations per step.
    pub divergence_iterations_per_step: f64,
    /// Mean over its exported frames (the first left out) of the mean max(ρ/ρ0 − 1, 0).
    pub density_error_mean: f64,
    /// The largest ρ/ρ0 − 1 of those frames.
    pub density_error_max: f64,
    /// The median ρ/ρ0 − 1 of its first exported frame (signed).
    pub median_density_first: f64,
    /// The same of its last.
    pub median_density_last: f64,
    /// Our wall time per simulated second over its (the goal: at most 0.5).
    pub ratio: f64,
}

/// Its rest density, kg/m³ (the dam breaks' water).
const REST_DENSITY: f64 = 1000.0;

/// The `Materials` entry of SPlisHSPlasH's scene for our dam-break row `name`, or `None` for a
/// row it has no counterpart for here (WCSPH, whose sound speed and fixed step must be set to
/// ours by hand, and the demo).
fn material(name: &str) -> Option<serde_json::Value> {
    let weiler = |nu: f64| serde_json::json!({ "viscosityMethod": 6, "Weiler et al. 2018": { "viscosity": nu } });
    let viscosity = match name {
        "dam_break_dfsph" => serde_json::json!({ "viscosityMethod": 0 }),
        "dam_break_nu0_01" => serde_json::json!({ "viscosityMethod": 1, "Standard viscosity": { "viscosity": 0.01 } }),
        "dam_break_nu1" => weiler(1.0),
        "dam_break_nu10" => weiler(10.0),
        "dam_break_nu100" => weiler(100.0),
        _ => return None,
    };
    let mut entry = serde_json::json!({ "id": "Fluid", "density0": REST_DENSITY });
    entry.as_object_mut()?.extend(viscosity.as_object()?.clone());
    Some(entry)
}

/// SPlisHSPlasH's scene file for the dam-break row `name` at `particle_spacing` (m), the walls
/// read from `box_model` (a unit cube).
pub fn scene_json(name: &str, particle_spacing: f64, box_model: &Path) -> Option<serde_json::Value> {
    Some(serde_json::json!({
        "Configuration": {
            "particleRadius": 0.5 * particle_spacing,
            "simulationMethod": 4,
            "gravitation": [0.0, -9.81, 0.0],
            "timeStepSize": 0.005,
            "cflMethod": 1,
            "cflFactor": 1,
            "cflMaxTimeStepSize": 0.005,
            "boundaryHandlingMethod": 2,
            "enableVTKExport": true,
            "dataExportFPS": 25,
            "particleAttributes": "density",
            "DFSPH": {
                "minIterations": 2,
                "maxIterations": 100,
                "maxError": 0.05,
                "maxIterationsV": 100,
                "maxErrorV": 0.1,
                "enableDivergenceSolver": true
            }
        },
        "Materials": [material(name)?],
        "RigidBodies": [{
            "geometryFile": box_model.to_string_lossy(),
            "translation": [0.0, 1.5, 0.0],
            "rotationAxis": [1.0, 0.0, 0.0],
            "rotationAngle": 0,
            "scale": [4.0, 3.0, 1.5],
            "isDynamic": false,
            "isWall": true,
            "mapInvert": true,
            "mapThickness": 0.0,
            "mapResolution": [40, 30, 15]
        }],
        "FluidBlocks": [{
            "denseMode": 0,
            "start": [-0.5, 0.0, -0.5],
            "end": [0.5, 1.0, 0.5],
            "translation": [-1.45, 0.05, 0.0],
            "scale": [1.0, 1.0, 1.0]
        }]
    }))
}

/// A unit cube centred on the origin as Wavefront OBJ, its triangles wound outward.
const UNIT_BOX_OBJ: &str = "v -0.5 -0.5 -0.5\nv 0.5 -0.5 -0.5\nv 0.5 0.5 -0.5\nv -0.5 0.5 -0.5\n\
v -0.5 -0.5 0.5\nv 0.5 -0.5 0.5\nv 0.5 0.5 0.5\nv -0.5 0.5 0.5\n\
f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 4 7 3\nf 4 8 7\nf 1 5 8\nf 1 8 4\nf 2 3 7\nf 2 7 6\n";

/// The totals SPlisHSPlasH prints at the end of a run.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LogTotals {
    /// `Time sum: SimStep`, ms.
    pub step_ms: f64,
    /// `Total number: Time step size` (the sum of the steps), s.
    pub simulated_seconds: f64,
    /// `Total number: DFSPH - iterations`.
    pub pressure_iterations: f64,
    /// `Average number: DFSPH - iterations` (per step).
    pub pressure_iterations_per_step: f64,
    /// `Average number: DFSPH - iterationsV` (per step; 0 where it is not printed).
    pub divergence_iterations_per_step: f64,
}

/// Reads [`LogTotals`] from SPlisHSPlasH's output; `None` if a line other than the divergence
/// average is missing.
pub fn parse_log(text: &str) -> Option<LogTotals> {
    let value = |prefix: &str| {
        text.lines().find_map(|line| line.trim().strip_prefix(prefix)).and_then(|rest| rest.trim().trim_end_matches("ms").trim().parse::<f64>().ok())
    };
    Some(LogTotals {
        step_ms: value("Time sum: SimStep:")?,
        simulated_seconds: value("Total number: Time step size:")?,
        pressure_iterations: value("Total number: DFSPH - iterations:")?,
        pressure_iterations_per_step: value("Average number: DFSPH - iterations:")?,
        divergence_iterations_per_step: value("Average number: DFSPH - iterationsV:").unwrap_or(0.0),
    })
}

/// The float field `name` of a legacy binary (big-endian) VTK particle file as SPlisHSPlasH
/// writes it: `POINTS`, `CELLS`, `CELL_TYPES`, `POINT_DATA` with `SCALARS` and a `FIELD` block.
/// Each block's binary data is skipped by its declared size, never searched for text.
pub fn read_vtk_field(bytes: &[u8], name: &str) -> Result<Vec<f32>, String> {
    let mut at = 0;
    let mut point_data = 0;
    let mut pending_scalars = 0;
    while let Some(text) = next_line(bytes, &mut at) {
        let words: Vec<&str> = text.split_whitespace().collect();
        let number = |k: usize| words.get(k).and_then(|w| w.parse::<usize>().ok());
        let data_bytes = match (words.first().copied(), words.len()) {
            (Some("POINTS"), 3) => number(1).map(|n| 3 * n * type_size(words[2])),
            (Some("CELLS"), 3) => number(2).map(|size| 4 * size),
            (Some("CELL_TYPES"), 2) => number(1).map(|n| 4 * n),
            (Some("POINT_DATA"), 2) => {
                point_data = number(1).unwrap_or(0);
                None
            }
            (Some("SCALARS"), 3 | 4) => {
                pending_scalars = number(3).unwrap_or(1) * point_data * type_size(words[2]);
                None
            }
            (Some("LOOKUP_TABLE"), 2) => Some(std::mem::take(&mut pending_scalars)),
            (Some(array), 4) if number(1).is_some() && number(2).is_some() => {
                let (components, tuples) = (number(1).unwrap_or(0), number(2).unwrap_or(0));
                if array == name && components == 1 && words[3] == "float" {
                    let data = bytes.get(at..at + 4 * tuples).ok_or_else(|| format!("field {name}: the file ends inside it"))?;
                    return Ok(data.chunks_exact(4).map(|c| f32::from_be_bytes([c[0], c[1], c[2], c[3]])).collect());
                }
                Some(components * tuples * type_size(words[3]))
            }
            _ => None,
        };
        if let Some(n) = data_bytes {
            at += n;
            if bytes.get(at) == Some(&b'\n') {
                at += 1;
            }
        }
    }
    Err(format!("no float field {name}"))
}

/// The text line of `bytes` at `at` (without its newline), moving `at` past it.
fn next_line(bytes: &[u8], at: &mut usize) -> Option<String> {
    let rest = bytes.get(*at..)?;
    let length = rest.iter().position(|&b| b == b'\n')?;
    *at += length + 1;
    Some(String::from_utf8_lossy(&rest[..length]).into_owned())
}

/// Bytes of one value of a legacy VTK data type.
fn type_size(name: &str) -> usize {
    match name {
        "double" | "long" | "unsigned_long" => 8,
        "short" | "unsigned_short" => 2,
        "char" | "unsigned_char" | "bit" => 1,
        _ => 4,
    }
}

/// The density measures of [`AnchorRun`] over the frames' densities (kg/m³), the first frame
/// left out of the mean and the maximum as ours leaves out the initial state.
pub fn density_measures(frames: &[Vec<f32>]) -> Option<(f64, f64, f64, f64)> {
    let median = |densities: &[f32]| {
        let mut errors: Vec<f64> = densities.iter().map(|&d| f64::from(d) / REST_DENSITY - 1.0).collect();
        errors.sort_by(f64::total_cmp);
        errors.get(errors.len() / 2).copied()
    };
    let later = frames.get(1..).filter(|later| !later.is_empty())?;
    let mut mean_sum = 0.0;
    let mut max = f64::NEG_INFINITY;
    for densities in later {
        let errors = densities.iter().map(|&d| f64::from(d) / REST_DENSITY - 1.0);
        mean_sum += errors.clone().map(|e| e.max(0.0)).sum::<f64>() / densities.len().max(1) as f64;
        max = errors.fold(max, f64::max);
    }
    Some((mean_sum / later.len() as f64, max, median(&frames[0])?, median(later.last()?)?))
}

/// One SPlisHSPlasH run beside a dam-break row.
#[derive(Debug, Clone, Copy)]
pub struct AnchorRequest<'a> {
    /// Its `SPHSimulator`.
    pub binary: &'a Path,
    /// Our dam-break row (only the DFSPH ones have a counterpart).
    pub name: &'a str,
    /// m.
    pub particle_spacing: f64,
    /// s.
    pub simulated_seconds: f64,
    /// Its OpenMP threads.
    pub threads: usize,
    /// Our wall time per simulated second, for the ratio.
    pub ours_per_second: f64,
}

/// Runs the request in a temporary directory removed after; `None` for a row without a
/// counterpart (nothing is run or written then).
pub fn run(request: &AnchorRequest<'_>) -> Result<Option<AnchorRun>, AnchorError> {
    let dir = std::env::temp_dir().join(format!("viscomelt-bench-splishsplash-{}-{}", std::process::id(), request.name));
    let model = dir.join("unit_box.obj");
    let Some(scene) = scene_json(request.name, request.particle_spacing, &model) else { return Ok(None) };
    let result = run_in(&dir, &model, &scene, request);
    let _ = std::fs::remove_dir_all(&dir);
    result.map(Some)
}

fn run_in(dir: &Path, model: &Path, scene: &serde_json::Value, request: &AnchorRequest<'_>) -> Result<AnchorRun, AnchorError> {
    let AnchorRequest { binary, name, simulated_seconds, threads, ours_per_second, .. } = *request;
    let write = |path: PathBuf, text: &str| std::fs::write(&path, text).map_err(|error| AnchorError::Write { path, error });
    std::fs::create_dir_all(dir).map_err(|error| AnchorError::Write { path: dir.to_path_buf(), error })?;
    write(model.to_path_buf(), UNIT_BOX_OBJ)?;
    let scene_file = dir.join(format!("{name}.json"));
    write(scene_file.clone(), &scene.to_string())?;
    let output_dir = dir.join("output");
    let mut command = Command::new(binary);
    command.arg("--no-gui").arg("--stopAt").arg(simulated_seconds.to_string()).arg("--output-dir").arg(&output_dir).arg(&scene_file);
    command.env("OMP_NUM_THREADS", threads.to_string());
    let shown = format!("{command:?}");
    let output = command.output().map_err(|error| AnchorError::Start { command: shown.clone(), error })?;
    let text = String::from_utf8_lossy(&output.stdout);
    let unreadable = |message: String| AnchorError::Output { command: shown.clone(), message };
    if !output.status.success() {
        return Err(unreadable(format!("{}: {}", output.status, String::from_utf8_lossy(&output.stderr))));
    }
    let totals = parse_log(&text).ok_or_else(|| unreadable("its totals (Time sum: SimStep, Total number: ...) are not in its output".to_owned()))?;
    let frames = read_frames(&output_dir.join("vtk")).map_err(unreadable)?;
    let (density_error_mean, density_error_max, median_density_first, median_density_last) =
        density_measures(&frames).ok_or_else(|| unreadable("fewer than two exported frames".to_owned()))?;
    let step_seconds = totals.step_ms / 1000.0;
    let steps = totals.pressure_iterations / totals.pressure_iterations_per_step.max(f64::MIN_POSITIVE);
    Ok(AnchorRun {
        command: shown.clone(),
        simulated_seconds: totals.simulated_seconds,
        step_seconds,
        steps,
        pressure_iterations_per_step: totals.pressure_iterations_per_step,
        divergence_iterations_per_step: totals.divergence_iterations_per_step,
        density_error_mean,
        density_error_max,
        median_density_first,
        median_density_last,
        ratio: ours_per_second / (step_seconds / totals.simulated_seconds.max(f64::MIN_POSITIVE)),
    })
}

/// The density of every `ParticleData_Fluid_N.vtk` in `dir`, in frame order.
fn read_frames(dir: &Path) -> Result<Vec<Vec<f32>>, String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut numbered: Vec<(u32, PathBuf)> = entries
        .filter_map(|entry| {
            let path = entry.ok()?.path();
            let frame = path.file_stem()?.to_str()?.strip_prefix("ParticleData_Fluid_")?.parse().ok()?;
            Some((frame, path))
        })
        .collect();
    numbered.sort();
    numbered
        .iter()
        .map(|(_, path)| {
            let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
            read_vtk_field(&bytes, "density").map_err(|e| format!("{}: {e}", path.display()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The end of a real run's output (SPlisHSPlasH 2.16.0, its dam break at 0.0125 m radius, 1 s).
    const LOG: &str = "Average time: SimStep: 117.473 ms\n\
Average number: Time step size: 0.00179533\n\
Average number: DFSPH - iterations: 3.54937\n\
Average number: DFSPH - iterationsV: 1.71993\n\
---------------------------------------------------------------------------\n\
\n\
Time sum: SimStep: 65432.8 ms\n\
Total number: Time step size: 1.00000\n\
Total number: DFSPH - iterations: 1977\n\
Total number: DFSPH - iterationsV: 958\n";

    #[test]
    fn log_totals_are_read_from_its_summary() {
        let totals = parse_log(LOG).expect("totals");
        assert_eq!(totals.step_ms, 65432.8);
        assert_eq!(totals.simulated_seconds, 1.0);
        assert_eq!(totals.pressure_iterations, 1977.0);
        assert_eq!(totals.pressure_iterations_per_step, 3.54937);
        assert_eq!(totals.divergence_iterations_per_step, 1.71993);
        // 1977 iterations at 3.54937 a step: the 557 steps of that run, within rounding.
        assert!((totals.pressure_iterations / totals.pressure_iterations_per_step - 557.0).abs() < 0.5);
        assert_eq!(parse_log("Time sum: SimStep: 1 ms\n"), None);
    }

    /// A particle file laid out as SPlisHSPlasH's exporter writes one (big-endian, its id as
    /// `SCALARS`, then a `FIELD` block of two arrays).
    fn vtk_file(densities: &[f32]) -> Vec<u8> {
        let n = densities.len();
        let mut out = b"# vtk DataFile Version 4.1\nSPlisHSPlasH particle data\nBINARY\nDATASET UNSTRUCTURED_GRID\n".to_vec();
        out.extend(format!("POINTS {n} float\n").bytes());
        // Coordinates whose bytes hold newlines and the field's header, which a reader that
        // searched for text instead of skipping the blocks would take for the field.
        out.extend(b"\ndensity 1 5 float\n".iter().cycle().take(12 * n));
        out.push(b'\n');
        out.extend(format!("CELLS {n} {}\n", 2 * n).bytes());
        for k in 0..n {
            out.extend(1u32.to_be_bytes());
            out.extend((k as u32).to_be_bytes());
        }
        out.extend(format!("\nCELL_TYPES {n}\n").bytes());
        for _ in 0..n {
            out.extend(1i32.to_be_bytes());
        }
        out.extend(format!("\nPOINT_DATA {n}\nSCALARS id unsigned_int 1\nLOOKUP_TABLE id_table\n").bytes());
        for k in 0..n {
            out.extend((k as u32).to_be_bytes());
        }
        out.extend(format!("\nFIELD FieldData 2\nvelocity 3 {n} float\n").bytes());
        for _ in 0..3 * n {
            out.extend(0.5f32.to_be_bytes());
        }
        out.extend(format!("\ndensity 1 {n} float\n").bytes());
        for d in densities {
            out.extend(d.to_be_bytes());
        }
        out.push(b'\n');
        out
    }

    #[test]
    fn density_field_is_read_past_the_binary_blocks() {
        let densities = [800.0, 1003.25, 999.5, 1200.0, 10.0];
        let bytes = vtk_file(&densities);
        assert_eq!(read_vtk_field(&bytes, "density").expect("density"), densities);
        assert!(read_vtk_field(&bytes, "pressure").is_err());
        assert!(read_vtk_field(&bytes[..bytes.len() - 9], "density").is_err());
    }

    #[test]
    fn density_measures_leave_out_the_first_frame_and_take_compression_only() {
        let frames = vec![vec![800.0; 5], vec![990.0, 1000.0, 1010.0, 1030.0, 1000.0], vec![1000.0, 1000.0, 1000.0, 1000.0, 1050.0]];
        let (mean, max, first, last) = density_measures(&frames).expect("measures");
        // Frame 2: (0 + 0 + 0.01 + 0.03 + 0) / 5 = 0.008; frame 3: 0.05 / 5 = 0.01.
        assert!((mean - 0.009).abs() < 1e-12, "{mean}");
        assert!((max - 0.05).abs() < 1e-12);
        assert!((first + 0.2).abs() < 1e-12);
        assert_eq!(last, 0.0);
        assert_eq!(density_measures(&frames[..1]), None);
    }

    #[test]
    fn every_dfsph_dam_break_has_a_scene_and_the_rest_have_none() {
        for name in ["dam_break_dfsph", "dam_break_nu0_01", "dam_break_nu1", "dam_break_nu10", "dam_break_nu100"] {
            let scene = scene_json(name, 0.025, Path::new("/box.obj")).expect(name);
            assert_eq!(scene["Configuration"]["particleRadius"], 0.0125);
            assert_eq!(scene["Materials"][0]["density0"], 1000.0);
        }
        let nu100 = scene_json("dam_break_nu100", 0.025, Path::new("/box.obj")).expect("nu100");
        assert_eq!(nu100["Materials"][0]["Weiler et al. 2018"]["viscosity"], 100.0);
        assert_eq!(scene_json("dam_break_nu0_01", 0.025, Path::new("/b.obj")).expect("shipped")["Materials"][0]["Standard viscosity"]["viscosity"], 0.01);
        assert!(scene_json("dam_break_wcsph", 0.025, Path::new("/b.obj")).is_none());
        assert!(scene_json("demo", 0.025, Path::new("/b.obj")).is_none());
    }
}
