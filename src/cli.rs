//! The `viscomelt` command line: a thin layer over [`crate::run_scene`], [`crate::bench`] and
//! the scene loader. Exit codes: 0 ok, 2 bad input, 1 internal failure.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use crate::run::{Progress, RunOptions, RunSummary};
use crate::scene::{self, Scene};
use crate::sim::Simulation;

/// Melts meshes as viscoplastic SPH fluids and writes USD point caches.
#[derive(Debug, Parser)]
#[command(name = "viscomelt", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Simulates a scene file and writes its outputs.
    Run {
        /// The scene (TOML).
        scene: PathBuf,
        #[command(flatten)]
        output: OutputFlags,
        /// Continue from the newest checkpoint beside the cache ([output] checkpoint_every), or start
        /// at frame 1 when there is none; the result is the same as one uninterrupted run.
        #[arg(long)]
        resume: bool,
        /// Leave [output] vdb and mesh out, for `viscomelt surface` to make later.
        #[arg(long)]
        no_surface: bool,
    },
    /// Level sets, temperature grids and the surface mesh of frames of a finished point cache: the
    /// files and stage links the run's [output] vdb / mesh would have written. Several may run at once
    /// on disjoint frame ranges.
    #[cfg(feature = "openvdb")]
    Surface(SurfaceArgs),
    /// Melts the bundled bunny (hot ears, cold body) into out/.
    Demo {
        #[command(flatten)]
        output: OutputFlags,
    },
    /// Validates a scene and prints its particle count and memory estimate; runs nothing.
    Check {
        /// The scene (TOML).
        scene: PathBuf,
    },
    /// Throughput on fixed scenes: particle-steps per second and ms per step per stage.
    Bench {
        /// Steps measured per scene (after warm-up).
        #[arg(long, default_value_t = 20)]
        steps: u32,
        /// Only the scene of this name, or else the scenes whose name contains this.
        #[arg(long)]
        only: Option<String>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Simulated time of each comparison scene (dam breaks, demo) instead of its own, s.
        #[arg(long)]
        time: Option<f64>,
        /// The scale sweep (cost per particle-step, 10k to 1M particles) instead of the scenes.
        #[arg(long)]
        scale: bool,
        /// Also write the level-set benchmarks' particle sets into this directory as binary PLY
        /// (levelset_100k.ply, levelset_1m.ply), e.g. for splashsurf.
        #[arg(long, value_name = "DIR")]
        particles: Option<PathBuf>,
        /// Run this splashsurf binary on the level-set rows' particles, alternating with ours, and
        /// give the ratio (goal: ours no slower).
        #[arg(long, value_name = "BINARY")]
        splashsurf: Option<PathBuf>,
        /// Run this SPlisHSPlasH SPHSimulator after each DFSPH dam-break row on the same scene and
        /// give the ratio per simulated second (goal: ours at most half its time).
        #[arg(long, value_name = "BINARY")]
        splishsplash: Option<PathBuf>,
    },
    /// Renders a contact sheet of a point cache on the CPU (PNG): the level-set surface where the
    /// stage names `.vdb` files, the particles otherwise, coloured by temperature; one panel per frame.
    Preview {
        /// The point cache's top-level stage (`out/melt.usd`, `.usdc` or `.usda`).
        cache: PathBuf,
        /// Frames, comma-separated (default: four spread over the cache).
        #[arg(long, value_delimiter = ',')]
        frames: Vec<i64>,
        /// The PNG to write.
        #[arg(long, default_value = "preview.png")]
        out: PathBuf,
        /// Panel width, pixels.
        #[arg(long, default_value_t = 640)]
        width: u32,
        /// Panel height, pixels.
        #[arg(long, default_value_t = 360)]
        height: u32,
        /// Render the particles even where the cache has level sets.
        #[arg(long)]
        points: bool,
    },
    /// The reference suite (REFERENCES.md) at three or more resolutions, or with --stress the
    /// stiff and extreme suite: a table per case, a CSV, a Markdown report and a PNG plot of error
    /// against wall time. Exits 1 if any row is over its bound.
    Validate {
        /// Run the stress suite instead of the reference cases.
        #[arg(long)]
        stress: bool,
        /// Only this case (repeatable); default all.
        #[arg(long = "case", value_enum)]
        cases: Vec<crate::validate::Case>,
        /// Directory for validation.md, validation.csv and validation.png (with --stress:
        /// stress.md and stress.csv).
        #[arg(long, default_value = "docs")]
        out: PathBuf,
        /// Only the coarsest resolution (stress: the tiny size), as the tests run them.
        #[arg(long)]
        quick: bool,
    },
}

impl clap::ValueEnum for crate::validate::Case {
    fn value_variants<'a>() -> &'a [Self] {
        &crate::validate::Case::ALL
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        Some(clap::builder::PossibleValue::new(self.name()).help(self.description()))
    }
}

#[derive(Debug, clap::Args)]
struct OutputFlags {
    /// Output directory (overrides [output] dir).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Number of frames (overrides [scene] frames).
    #[arg(long)]
    frames: Option<u32>,
    /// No progress bar or summary.
    #[arg(long, short)]
    quiet: bool,
    /// Frame statistics and the summary as JSON lines on stdout.
    #[arg(long)]
    json: bool,
}

/// Parses `args` (program name first) and runs the command.
pub fn main_with_args<I, T>(args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    ExitCode::from(exit_status_with_args(args))
}

/// [`main_with_args`] returning the exit status as a number (the Python package's `main`
/// returns it to the interpreter).
pub fn exit_status_with_args<I, T>(args: I) -> u8
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    match execute(cli) {
        Ok(()) => 0,
        Err(error) => {
            if let Some(stopped) = error.downcast_ref::<Stopped>() {
                eprintln!("{stopped}");
                return crate::interrupt::Interrupt::exit_status(stopped.signal);
            }
            eprintln!("error: {error:#}");
            let bad_input = error.downcast_ref::<crate::Error>().is_some_and(crate::Error::is_bad_input);
            if bad_input { 2 } else { 1 }
        }
    }
}

fn execute(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run { scene, output, resume, no_surface } => {
            let loaded = scene::from_toml_file(&scene).map_err(crate::Error::from)?;
            run(&loaded, &output, None, RunOptions { resume, no_surface, ..RunOptions::default() })
        }
        Command::Demo { output } => {
            let (scene, bunny) = crate::bench::demo_scene()?;
            run(&scene, &output, Some(bunny), RunOptions::default())
        }
        #[cfg(feature = "openvdb")]
        Command::Surface(args) => surface(args),
        Command::Check { scene } => check(&scene),
        Command::Bench { steps, only, json, time, scale, particles, splashsurf, splishsplash } => {
            if let Some(dir) = &particles {
                for (name, count, _) in crate::bench::levelset::CASES {
                    let path = dir.join(format!("{name}.ply"));
                    crate::bench::levelset::write_ply(&path, &crate::bench::levelset::ball_of(count))
                        .with_context(|| format!("--particles: cannot write {}", path.display()))?;
                }
            }
            let report = crate::bench::run_benchmarks(&crate::bench::BenchOptions { steps, only, time, scale, splashsurf, splishsplash })?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.table());
            }
            Ok(())
        }
        Command::Validate { stress, cases, out, quick } => validate(stress, cases, &out, quick),
        Command::Preview { cache, frames, out, width, height, points } => preview(&cache, frames, &out, width, height, points),
    }
}

fn preview(cache: &std::path::Path, frames: Vec<i64>, out: &std::path::Path, width: u32, height: u32, points: bool) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let cache = crate::cache::PointCache::open(cache).map_err(crate::Error::from)?;
    let frames = if frames.is_empty() {
        let all = cache.frames();
        let picks: Vec<i64> = (0..4).filter_map(|k| all.get(k * all.len().saturating_sub(1) / 3).copied()).collect();
        let mut picks = picks;
        picks.dedup();
        picks
    } else {
        frames
    };
    let options = crate::preview::PreviewOptions { frames: frames.clone(), panel_width: width, panel_height: height, points_only: points, ..Default::default() };
    let image = crate::preview::render_contact_sheet(&cache, &options).map_err(crate::Error::from)?.image;
    image.write_png(out).map_err(crate::Error::from)?;
    println!("wrote {} ({}×{}, frames {:?}) in {:.1} s", out.display(), image.width, image.height, frames, started.elapsed().as_secs_f64());
    Ok(())
}

fn validate(stress: bool, cases: Vec<crate::validate::Case>, out: &std::path::Path, quick: bool) -> anyhow::Result<()> {
    use crate::validate::{self, report};
    let mut progress = |r: &validate::CaseResult| {
        eprintln!("{:<24} {:<34} {:>8} particles  E2 {:.3e}  {:.2} s", r.case, r.series, r.particles, r.error.e2, r.wall_seconds);
    };
    let results = if stress {
        validate::run_stress(quick, &mut progress).map_err(crate::Error::from)?
    } else {
        validate::run_suite(&validate::SuiteOptions { cases: cases.clone(), quick }, &mut progress).map_err(crate::Error::from)?
    };
    print!("{}", report::table(&results));
    let mut command = String::from("cargo run --release -- validate");
    if stress {
        command.push_str(" --stress");
    }
    if quick {
        command.push_str(" --quick");
    }
    for case in &cases {
        command.push_str(&format!(" --case {}", case.name()));
    }
    command.push_str(&format!(" --out {}", out.display()));
    let suite = if stress { report::Suite::Stress } else { report::Suite::Reference };
    let mut appendix = String::new();
    if !stress {
        let mut edges = Vec::new();
        for kernel in [crate::scene::KernelKind::Wendland, crate::scene::KernelKind::Cubic] {
            edges.extend(validate::stability::measure(kernel).map_err(crate::Error::from)?);
        }
        appendix = format!("## Explicit stability edges\n\n{}\n{}", validate::stability::EXPLANATION, validate::stability::markdown(&edges));
        print!("{appendix}");
    }
    for file in report::write_report(&results, suite, out, &command, &appendix).map_err(crate::Error::from)? {
        println!("wrote {}", file.display());
    }
    let failing: Vec<String> = results.iter().filter(|r| !r.passes()).map(|r| format!("{} {} at {:.3e} m", r.case, r.series, r.particle_spacing)).collect();
    if !failing.is_empty() {
        anyhow::bail!("{} row(s) over their bound or failed: {}", failing.len(), failing.join(", "));
    }
    Ok(())
}

/// A run that SIGINT or SIGTERM ended at a substep, after its summary was printed: exit status 128 + signal.
#[derive(Debug)]
struct Stopped {
    signal: i32,
    /// The frame in progress, dropped.
    frame: u32,
    usd_path: PathBuf,
}

impl std::fmt::Display for Stopped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = match self.signal {
            crate::interrupt::SIGINT => "SIGINT".to_owned(),
            crate::interrupt::SIGTERM => "SIGTERM".to_owned(),
            other => format!("signal {other}"),
        };
        write!(
            f,
            "viscomelt: stopped by {name} during frame {}; it was dropped, frames 1 to {} are in {}",
            self.frame,
            self.frame - 1,
            self.usd_path.display()
        )
    }
}

impl std::error::Error for Stopped {}

fn run(scene: &Scene, flags: &OutputFlags, mesh: Option<crate::mesh::TriMesh>, options: RunOptions) -> anyhow::Result<()> {
    let interrupt = crate::interrupt::Interrupt::new();
    // SIGINT and SIGTERM end the run at the next substep (see `crate::interrupt`).
    let _signals = crate::interrupt::SignalGuard::install(&interrupt, &[crate::interrupt::SIGINT, crate::interrupt::SIGTERM]).context("cannot install the SIGINT/SIGTERM handlers")?;
    let options = RunOptions { out_dir: flags.out.clone(), frames: flags.frames, interrupt: Some(interrupt), ..options };
    let frames = options.frames.unwrap_or(scene.scene.frames);
    let bar = if flags.quiet || flags.json {
        ProgressBar::hidden()
    } else {
        let bar = ProgressBar::new(u64::from(frames));
        bar.set_style(
            ProgressStyle::with_template("{bar:30} frame {pos}/{len} {msg} [{elapsed_precise} < {eta_precise}]")
                .expect("valid template"),
        );
        bar
    };
    let json = flags.json;
    let mut on_progress = |p: Progress<'_>| {
        bar.set_position(u64::from(p.frame));
        bar.set_message(format!("substeps {} dt {:.2e}–{:.2e} s", p.stats.substeps, p.stats.dt_min.min(p.stats.dt_max), p.stats.dt_max));
        if json {
            println!("{}", serde_json::to_string(p.stats).expect("stats serialise"));
        }
        std::ops::ControlFlow::Continue(())
    };
    let summary = match mesh {
        Some(mesh) => crate::run::run_scene_with_meshes(scene, &options, vec![(0, mesh)], &mut on_progress),
        None => crate::run_scene(scene, &options, &mut on_progress),
    }
    .map_err(anyhow::Error::from)
    .with_context(|| format!("{}: the run stopped; every frame written so far is readable", scene.source.display_name()))?;
    bar.finish_and_clear();
    if json {
        println!("{}", serde_json::json!({ "summary": summary_json(&summary) }));
    } else if !flags.quiet {
        print_summary(&summary);
    }
    match summary.interrupted {
        Some(signal) => Err(Stopped { signal, frame: summary.last_frame.frame + 1, usd_path: summary.usd_path }.into()),
        None => Ok(()),
    }
}

fn summary_json(summary: &RunSummary) -> serde_json::Value {
    serde_json::json!({
        "particles": summary.particles,
        "boundary_particles": summary.boundary_particles,
        "frames": summary.frames,
        "steps": summary.steps,
        "wall_seconds": summary.wall_seconds,
        "usd": summary.usd_path,
        "stages": summary.stages,
        "last_frame": summary.last_frame,
        "notes": summary.notes,
        "interrupted": summary.interrupted,
        "resumed_from": summary.resumed_from,
    })
}

fn print_summary(summary: &RunSummary) {
    println!(
        "wrote {} ({} of {} frames, {} particles, {} boundary particles) in {:.1} s, {} steps",
        summary.usd_path.display(),
        summary.last_frame.frame,
        summary.frames,
        summary.particles,
        summary.boundary_particles,
        summary.wall_seconds,
        summary.steps
    );
    let last = &summary.last_frame;
    println!(
        "last frame: max speed {:.3} m/s, melted {:.1} %, density error mean {:.3} % max {:.3} %, energy residual {:.3e} J",
        last.max_speed,
        100.0 * last.melted_fraction,
        100.0 * last.density_error_mean,
        100.0 * last.density_error_max,
        last.energy_balance_residual
    );
    println!(
        "last frame solvers: {} substeps, DFSPH {} density + {} divergence iterations (solve error {:.2e}), {} CG iterations, {} rigid particles in {} bodies",
        last.substeps,
        last.pressure_iterations,
        last.divergence_iterations,
        last.density_solve_error,
        last.cg_iterations,
        last.rigid_particles,
        last.rigid_clusters
    );
    println!("stages:\n{}", summary.stages.summary());
    for note in &summary.notes {
        println!("note: {note}");
    }
}

fn check(path: &std::path::Path) -> anyhow::Result<()> {
    // What the program itself occupies (code, libraries), before any scene is read: a run has it too.
    let program = crate::sim::memory::resident_bytes();
    let scene = scene::from_toml_file(path).map_err(crate::Error::from)?;
    let simulation = Simulation::new(&scene).map_err(crate::Error::from).with_context(|| path.display().to_string())?;
    let particles = simulation.particles().len();
    let boundary = simulation.boundary().len();
    let estimate = simulation.memory_estimate(&crate::sim::memory::Methods::of_scene(&scene));
    let mib = |bytes: f64| bytes / 1048576.0;
    println!("{}: ok", path.display());
    for (name, count) in simulation.object_names().iter().zip(&simulation.setup_report().particles_per_object) {
        println!("  object {name:?}: {count} particles");
    }
    println!("  {particles} particles, {boundary} boundary particles");
    println!(
        "  memory estimate: {:.1} MiB peak resident ({:.1} MiB of arrays: {:.0} B per particle with {:.1} neighbour pairs each, {:.0} fluid-boundary pairs; {:.1} MiB the program itself)",
        mib(estimate.heap_bytes() + program.unwrap_or(0) as f64),
        mib(estimate.heap_bytes()),
        estimate.peak_bytes_per_particle(),
        estimate.pairs_per_particle,
        estimate.wall_pairs,
        mib(program.unwrap_or(0) as f64),
    );
    for note in crate::run::setup_notes(&scene, &simulation) {
        println!("  note: {note}");
    }
    Ok(())
}

#[cfg(feature = "openvdb")]
#[derive(Debug, clap::Args)]
struct SurfaceArgs {
    /// The point cache's stage (`viscomelt run` output, .usda or .usd).
    cache: PathBuf,
    /// Frames to surface, `A-B` or `A` (default: every frame of the cache).
    #[arg(long, value_parser = parse_frame_range)]
    frames: Option<(i64, i64)>,
    /// Directory for the .vdb files and the mesh stage (default: beside the cache).
    #[arg(long)]
    out: Option<PathBuf>,
    /// The scene the cache came from: [output] vdb and mesh, the spacing and the stage settings.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Write level sets with this file pattern (one run of `#`), as [output] vdb.pattern.
    #[arg(long)]
    vdb: Option<String>,
    /// [output] vdb.voxel_size, m.
    #[arg(long)]
    voxel_size: Option<f64>,
    /// [output] vdb.particle_radius, m.
    #[arg(long)]
    particle_radius: Option<f64>,
    /// [output] vdb.smoothing (passes).
    #[arg(long)]
    smoothing: Option<u32>,
    /// [output] vdb.filter: mean, gaussian, median, mean_curvature or laplacian.
    #[arg(long, value_parser = parse_filter)]
    filter: Option<crate::scene::SmoothingFilter>,
    /// [output] vdb.filter_width, voxels.
    #[arg(long)]
    filter_width: Option<u32>,
    /// [output] vdb.temperature: add the temperature grid.
    #[arg(long)]
    temperature: bool,
    /// Write the surface mesh stage with this file name, as [output] mesh.
    #[arg(long)]
    mesh: Option<String>,
    /// [output] mesh adaptivity in [0, 1].
    #[arg(long)]
    adaptivity: Option<f64>,
    /// No progress bar or summary.
    #[arg(long, short)]
    quiet: bool,
    /// The summary as a JSON line on stdout.
    #[arg(long)]
    json: bool,
}

#[cfg(feature = "openvdb")]
fn parse_frame_range(text: &str) -> Result<(i64, i64), String> {
    let number = |s: &str| s.trim().parse::<i64>().map_err(|_| format!("{s:?} is not a frame number"));
    let (first, last) = match text.split_once('-') {
        Some((a, b)) => (number(a)?, number(b)?),
        None => (number(text)?, number(text)?),
    };
    if last < first {
        return Err(format!("the range {text:?} ends before it starts"));
    }
    Ok((first, last))
}

#[cfg(feature = "openvdb")]
fn parse_filter(text: &str) -> Result<crate::scene::SmoothingFilter, String> {
    serde_json::from_value(serde_json::Value::String(text.to_owned())).map_err(|e| e.to_string())
}

#[cfg(feature = "openvdb")]
fn surface(args: SurfaceArgs) -> anyhow::Result<()> {
    let scene = match &args.scene {
        Some(path) => Some(scene::from_toml_file(path).map_err(crate::Error::from)?),
        None => None,
    };
    let from_scene = |pick: fn(&Scene) -> Option<crate::scene::VdbSpec>| scene.as_ref().and_then(pick);
    let vdb_flags = args.vdb.is_some() || args.voxel_size.is_some() || args.particle_radius.is_some() || args.smoothing.is_some() || args.filter.is_some() || args.filter_width.is_some() || args.temperature;
    let vdb = vdb_flags.then(|| {
        let mut spec = from_scene(|s| s.output.vdb.clone()).unwrap_or_default();
        spec.pattern = args.vdb.clone().unwrap_or(spec.pattern);
        spec.voxel_size = args.voxel_size.or(spec.voxel_size);
        spec.particle_radius = args.particle_radius.or(spec.particle_radius);
        spec.smoothing = args.smoothing.unwrap_or(spec.smoothing);
        spec.filter = args.filter.unwrap_or(spec.filter);
        spec.filter_width = args.filter_width.unwrap_or(spec.filter_width);
        spec.temperature |= args.temperature;
        spec
    });
    let mesh = (args.mesh.is_some() || args.adaptivity.is_some()).then(|| {
        let mut spec = scene.as_ref().and_then(|s| s.output.mesh.clone()).unwrap_or_default();
        spec.file = args.mesh.clone().unwrap_or(spec.file);
        spec.adaptivity = args.adaptivity.unwrap_or(spec.adaptivity);
        spec
    });
    let options = crate::surfacing::SurfaceOptions { cache: args.cache.clone(), frames: args.frames, out_dir: args.out.clone(), scene, vdb, mesh };
    let bar = if args.quiet || args.json { ProgressBar::hidden() } else { ProgressBar::new(0) };
    bar.set_style(ProgressStyle::with_template("{bar:30} frame {msg} {pos}/{len} [{elapsed_precise} < {eta_precise}]").expect("valid template"));
    let summary = crate::surfacing::surface_cache(&options, &mut |frame, done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        bar.set_message(frame.to_string());
        std::ops::ControlFlow::Continue(())
    })
    .map_err(anyhow::Error::from)
    .with_context(|| format!("{}: surfacing stopped; every frame surfaced so far is complete and linked", args.cache.display()))?;
    bar.finish_and_clear();
    let frames = match (summary.frames.first(), summary.frames.last()) {
        (Some(a), Some(b)) => format!("frames {a}-{b}"),
        _ => "no frames".to_owned(),
    };
    if args.json {
        println!("{}", serde_json::json!({ "surface": { "frames": summary.frames, "vdb": summary.vdb_files, "mesh": summary.mesh_stage, "wall_seconds": summary.wall_seconds } }));
    } else if !args.quiet {
        println!("surfaced {frames} of {} in {:.1} s ({} .vdb files{})", args.cache.display(), summary.wall_seconds, summary.vdb_files.len(), summary.mesh_stage.as_ref().map(|m| format!(", mesh stage {}", m.display())).unwrap_or_default());
    }
    Ok(())
}
