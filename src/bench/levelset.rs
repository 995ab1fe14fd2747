//! The level-set rows of `viscomelt bench`: one frame's `[output] vdb` and `[output] mesh` work on
//! a fixed particle set, phase by phase, and the particle sets written out for splashsurf. With a
//! splashsurf binary ([`SPLASHSURF_ARGUMENTS`]), each row also runs splashsurf's reconstruction of the
//! same particles, alternating with ours frame by frame, and gives the ratio against the goal of
//! issue 12: ours no slower than splashsurf per frame.

use std::io::Write;
use std::path::Path;
#[cfg(feature = "openvdb")]
use std::path::PathBuf;
#[cfg(feature = "openvdb")]
use std::time::Instant;

use serde::Serialize;

use super::process::PeakMemory;
#[cfg(feature = "openvdb")]
use super::process;
#[cfg(feature = "openvdb")]
use crate::Error;

/// Particle spacing of the level-set benchmarks, m.
pub const PARTICLE_SPACING: f64 = 0.005;

/// The level-set benchmarks: name, particles (about), frames timed.
pub const CASES: [(&str, usize, u32); 2] = [("levelset_100k", 100_000, 3), ("levelset_1m", 1_000_000, 1)];

/// One level-set benchmark: the per-frame `[output] vdb` and `[output] mesh` work on a fixed
/// particle set, at the default settings (voxel half the spacing, particle radius one spacing, one
/// Gaussian pass).
#[derive(Debug, Clone, Serialize)]
pub struct LevelSetBenchResult {
    /// Benchmark name.
    pub name: String,
    /// Particles rasterised.
    pub particles: usize,
    /// Particle spacing, m.
    pub particle_spacing: f64,
    /// Voxel edge, m.
    pub voxel_size: f64,
    /// Frames measured (each phase's time is the mean over them).
    pub frames: u32,
    /// Voxels in the narrow band.
    pub active_voxels: usize,
    /// The once-per-run erosion calibration, ms.
    pub calibration_ms: f64,
    /// Wall time per frame of each phase, ms.
    pub wall_ms: Phases,
    /// CPU time (all threads) per frame of each phase, ms: on a shared machine steadier than the
    /// wall time.
    pub cpu_ms: Phases,
    /// Size of one frame's `.vdb`, bytes.
    pub file_bytes: u64,
    /// Faces of the mesh (quads and triangles).
    pub mesh_faces: usize,
    /// Peak resident memory over the benchmark (particles, grid, mesh and the process).
    pub memory: PeakMemory,
    /// Peak resident bytes per particle.
    pub bytes_per_particle: f64,
    /// splashsurf on the same particles, run alternately with ours (with `--splashsurf` only).
    pub splashsurf: Option<SplashsurfRun>,
}

/// splashsurf's arguments after `reconstruct INPUT`, for the particles at [`PARTICLE_SPACING`]: particle
/// radius half the spacing, a marching-cubes cell of one radius (2.5 mm, our voxel), kernel support of
/// two spacings (our SPH support), its default iso threshold, two threads, a binary VTK mesh out.
pub const SPLASHSURF_ARGUMENTS: [&str; 6] = ["-r=0.0025", "-l=2.0", "-c=1.0", "-t=0.6", "-n=2", "-q"];

/// The anchor of a level-set row: splashsurf's whole reconstruction (read the PLY, level set, marching
/// cubes, write the mesh), as a child process.
#[derive(Debug, Clone, Serialize)]
pub struct SplashsurfRun {
    /// The command line of one run.
    pub command: String,
    /// Runs (one after each of our frames).
    pub runs: u32,
    /// Mean wall time per run, ms.
    pub wall_ms: f64,
    /// Mean CPU time (user + system, all threads) per run, ms.
    pub cpu_ms: f64,
    /// Triangles of its mesh (from the VTK file's cell count).
    pub triangles: Option<usize>,
    /// Our total wall time per frame over splashsurf's (the goal: at most 1).
    pub wall_ratio: f64,
    /// The same for CPU time.
    pub cpu_ratio: f64,
}

/// Runs `binary reconstruct input SPLASHSURF_ARGUMENTS -o output`; returns the command line, wall and
/// CPU seconds (from the children's resource usage).
#[cfg(feature = "openvdb")]
fn run_splashsurf(binary: &Path, input: &Path, output: &Path) -> std::io::Result<(String, f64, f64)> {
    let mut command = std::process::Command::new(binary);
    command.arg("reconstruct").arg(input).args(SPLASHSURF_ARGUMENTS).arg("-o").arg(output);
    let line = format!("{} reconstruct {} {} -o {}", binary.display(), input.display(), SPLASHSURF_ARGUMENTS.join(" "), output.display());
    let cpu_before = process::children_cpu_seconds();
    let started = Instant::now();
    let status = command.stdout(std::process::Stdio::null()).status()?;
    let wall = started.elapsed().as_secs_f64();
    if !status.success() {
        return Err(std::io::Error::other(format!("{line}: {status}")));
    }
    Ok((line, wall, process::children_cpu_seconds() - cpu_before))
}

/// The cell count of a legacy VTK file's `CELLS n size` line, where it can be read.
#[cfg(feature = "openvdb")]
fn vtk_cells(path: &Path) -> Option<usize> {
    let bytes = std::fs::read(path).ok()?;
    let at = bytes.windows(6).position(|w| w == b"CELLS ")?;
    let rest = &bytes[at + 6..];
    let end = rest.iter().position(|&b| b == b' ' || b == b'\n')?;
    std::str::from_utf8(&rest[..end]).ok()?.parse().ok()
}

/// The phases of one frame's level-set work.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Phases {
    /// The signed distance to the clipped union of spheres on the band, into the grid.
    pub level_set: f64,
    /// `LevelSetFilter` (one Gaussian pass at the defaults), then the erosion and its band tracking.
    pub filter: f64,
    /// Writing the blosc-compressed `.vdb` atomically (temporary file, fsync, rename).
    pub write: f64,
    /// `volumeToMesh` at adaptivity 0.
    pub mesh: f64,
    /// The four together.
    pub total: f64,
}

/// Lattice points `(i + ½, j + ½, k + ½) × particle_spacing` inside the ball of `radius` around
/// the origin: a solid sampled the way the mesh sampler does it, about 4/3 π (radius / spacing)³
/// particles.
pub fn lattice_ball(particle_spacing: f64, radius: f64) -> Vec<glam::Vec3> {
    let n = (radius / particle_spacing).ceil() as i64;
    let mut points = Vec::new();
    for i in -n..n {
        for j in -n..n {
            for k in -n..n {
                let p = [i, j, k].map(|c| (c as f64 + 0.5) * particle_spacing);
                if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] < radius * radius {
                    points.push(glam::Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32));
                }
            }
        }
    }
    points
}

/// The lattice ball of about `particles` particles at [`PARTICLE_SPACING`].
pub fn ball_of(particles: usize) -> Vec<glam::Vec3> {
    let radius = (3.0 * particles as f64 / (4.0 * std::f64::consts::PI)).cbrt() * PARTICLE_SPACING;
    lattice_ball(PARTICLE_SPACING, radius)
}

/// Writes `points` as a binary little-endian PLY with float x, y, z: what splashsurf (and most
/// tools) read.
pub fn write_ply(path: &Path, points: &[glam::Vec3]) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    write!(out, "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n", points.len())?;
    for p in points {
        for c in p.to_array() {
            out.write_all(&c.to_le_bytes())?;
        }
    }
    out.flush()
}

/// Times the level-set outputs of one frame of the lattice ball of about `particles` particles,
/// over `frames` frames, writing into a temporary directory that is removed after; with `splashsurf`
/// (its binary), runs its reconstruction of the same particles after each of our frames.
#[cfg(feature = "openvdb")]
pub fn measure_level_set(name: &str, particles: usize, frames: u32, splashsurf: Option<&PathBuf>) -> Result<LevelSetBenchResult, Error> {
    use crate::export::ExportError;
    use crate::export::vdb::{LevelSetBuilder, LevelSetSettings, VdbError, VdbSequenceWriter};

    let memory = process::start();
    let positions = ball_of(particles);
    let settings = LevelSetSettings::new(&crate::scene::VdbSpec::default(), PARTICLE_SPACING);
    let voxel_size = settings.voxel_size;
    let started = Instant::now();
    let builder = LevelSetBuilder::new(settings).map_err(ExportError::from)?;
    let calibration_ms = 1000.0 * started.elapsed().as_secs_f64();

    let dir = std::env::temp_dir().join(format!("viscomelt-bench-{}", std::process::id()));
    let result = (|| -> Result<LevelSetBenchResult, VdbError> {
        let writer = VdbSequenceWriter::create(&dir, "surface.####.vdb")?;
        let frames = frames.max(1);
        let io_error = |path: &Path| {
            let path = path.to_path_buf();
            move |error| VdbError::Io { path, error }
        };
        let ply = dir.join(format!("{name}.ply"));
        if splashsurf.is_some() {
            write_ply(&ply, &positions).map_err(io_error(&ply))?;
        }
        let mesh_file = dir.join(format!("{name}_splashsurf.vtk"));
        let mut anchor: Option<(String, f64, f64)> = None;
        let (mut wall, mut cpu) = (Phases::default(), Phases::default());
        let (mut active_voxels, mut file_bytes, mut mesh_faces) = (0, 0, 0);
        let mut clock = (Instant::now(), process::cpu_seconds());
        let mut lap = |wall_slot: &mut f64, cpu_slot: &mut f64| {
            let now = (Instant::now(), process::cpu_seconds());
            *wall_slot += (now.0 - clock.0).as_secs_f64();
            *cpu_slot += now.1 - clock.1;
            clock = now;
        };
        for frame in 1..=i64::from(frames) {
            lap(&mut 0.0, &mut 0.0);
            let mut level_set = builder.rasterise(frame, &positions)?;
            lap(&mut wall.level_set, &mut cpu.level_set);
            builder.smooth(frame, &mut level_set)?;
            lap(&mut wall.filter, &mut cpu.filter);
            let path = writer.write(frame, &level_set)?;
            lap(&mut wall.write, &mut cpu.write);
            let mesh = level_set.to_mesh(0.0).map_err(|error| VdbError::OpenVdb { frame, error })?;
            lap(&mut wall.mesh, &mut cpu.mesh);
            file_bytes = std::fs::metadata(&path).map_err(|error| VdbError::Io { path: path.clone(), error })?.len();
            active_voxels = level_set.active_voxel_count();
            mesh_faces = mesh.quads.len() + mesh.triangles.len();
            drop((mesh, level_set));
            if let Some(binary) = splashsurf {
                let (line, wall, cpu) = run_splashsurf(binary, &ply, &mesh_file).map_err(io_error(binary))?;
                let sum = anchor.get_or_insert((line, 0.0, 0.0));
                sum.1 += wall;
                sum.2 += cpu;
            }
        }
        let per_frame = |p: Phases| {
            let ms = |s: f64| 1000.0 * s / f64::from(frames);
            Phases {
                level_set: ms(p.level_set),
                filter: ms(p.filter),
                write: ms(p.write),
                mesh: ms(p.mesh),
                total: ms(p.level_set + p.filter + p.write + p.mesh),
            }
        };
        let memory = memory.finish();
        let (wall_ms, cpu_ms) = (per_frame(wall), per_frame(cpu));
        let splashsurf = anchor.map(|(command, wall, cpu)| {
            let (wall, cpu) = (1000.0 * wall / f64::from(frames), 1000.0 * cpu / f64::from(frames));
            SplashsurfRun {
                command,
                runs: frames,
                wall_ms: wall,
                cpu_ms: cpu,
                triangles: vtk_cells(&mesh_file),
                wall_ratio: wall_ms.total / wall,
                cpu_ratio: cpu_ms.total / cpu,
            }
        });
        Ok(LevelSetBenchResult {
            name: name.to_owned(),
            particles: positions.len(),
            particle_spacing: PARTICLE_SPACING,
            voxel_size,
            frames,
            active_voxels,
            calibration_ms,
            wall_ms,
            cpu_ms,
            file_bytes,
            mesh_faces,
            memory,
            bytes_per_particle: memory.bytes_per_particle(positions.len()),
            splashsurf,
        })
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result.map_err(|e| Error::Export(e.into()))
}

/// The table of level-set results: wall and CPU ms per frame of each phase.
pub fn table(results: &[LevelSetBenchResult]) -> String {
    let mut out = String::from("level sets per frame, ms wall (ms CPU, all threads)\n");
    out.push_str(&format!(
        "{:<14} {:>9} {:>8} {:>7} {:>15} {:>15} {:>13} {:>13} {:>15} {:>6} {:>7} {:>6}\n",
        "level set", "particles", "voxels", "calib", "level set", "filter", "write", "mesh", "total", "MiB", "faces", "B/part"
    ));
    let pair = |wall: f64, cpu: f64| format!("{wall:.0} ({cpu:.0})");
    for r in results {
        let (w, c) = (&r.wall_ms, &r.cpu_ms);
        out.push_str(&format!(
            "{:<14} {:>9} {:>8} {:>7.0} {:>15} {:>15} {:>13} {:>13} {:>15} {:>6.2} {:>7} {:>6.0}\n",
            r.name,
            r.particles,
            r.active_voxels,
            r.calibration_ms,
            pair(w.level_set, c.level_set),
            pair(w.filter, c.filter),
            pair(w.write, c.write),
            pair(w.mesh, c.mesh),
            pair(w.total, c.total),
            r.file_bytes as f64 / (1024.0 * 1024.0),
            r.mesh_faces,
            r.bytes_per_particle
        ));
    }
    for r in results {
        if let Some(s) = &r.splashsurf {
            out.push_str(&format!(
                "{:<14} splashsurf {} (ms wall (CPU), mean of {}, {} triangles): ours / splashsurf {:.2} wall, {:.2} CPU (goal <= 1)\n",
                r.name,
                pair(s.wall_ms, s.cpu_ms),
                s.runs,
                s.triangles.map_or("?".to_owned(), |t| t.to_string()),
                s.wall_ratio,
                s.cpu_ratio
            ));
        }
    }
    if let Some(s) = results.iter().find_map(|r| r.splashsurf.as_ref()) {
        out.push_str(&format!("splashsurf command: {}\n", s.command));
    }
    out
}
