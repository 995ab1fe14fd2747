//! The soak (slow tier, `cargo test --release --test soak -- --ignored`): 1,000 frames of a wax block melting
//! on a hot plate at low resolution, through the real CLI. Memory stays flat (the peak resident memory at
//! frame 10 and at the end within 5 %), no statistic is ever NaN, the energy balance residual stays
//! within its bound, and the cache has one clip per frame.
//!
//! The energy bound: the residual (thermal energy gained − heat taken in) is what the heat steps fail to
//! conserve. The pair terms of conduction cancel exactly and each step's heat enters the particles'
//! enthalpy, latent heat included (`Material::temperature_after`), so what is left is the round-off of
//! f64 sums: of order ε · E per step for a thermal energy E ≈ 10⁵ J, at most 9,000 steps × 2.2e-16 ×
//! 10⁵ J ≈ 2e-7 J even if every step's rounding added up, while the heat taken in is of order 10⁴ J. The
//! test allows 1e-9 of the largest heat taken in, the bound of tests/heat.rs. (Before the enthalpy
//! update the lagged apparent heat capacity let particles step over part of the latent heat: a residual
//! of 3 % of the heat taken in on this scene.)

use std::process::Command;

const FRAMES: usize = 1000;

const SCENE: &str = r#"
[scene]
fps = 24
frames = 1000
particle_spacing = 0.01
[[material]]
name = "wax"
preset = "paraffin_wax"
[[object]]
name = "block"
material = "wax"
primitive = { box = { min = [0.0, 0.0, 0.0], max = [0.1, 0.1, 0.1] } }
temperature = { uniform = 40.0 }
[[collider]]
ground = { height = 0.0 }
temperature = 90.0
[thermal]
ambient = 20.0
surface_transfer = 10.0
time_scale = 1000.0
[output]
attributes = ["velocity", "temperature", "phase"]
"#;

/// `VmRSS` and `VmHWM` of process `pid`, bytes.
fn resident(pid: u32) -> Option<(f64, f64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| -> Option<f64> {
        let line = status.lines().find(|l| l.starts_with(name))?;
        Some(line.split_whitespace().nth(1)?.parse::<f64>().ok()? * 1024.0)
    };
    Some((field("VmRSS:")?, field("VmHWM:")?))
}

#[cfg(target_os = "linux")]
#[test]
#[ignore = "slow tier: 1,000 frames (minutes); run with --ignored"]
fn a_thousand_frames_of_melting_keep_memory_flat_and_the_energy_balanced() {
    let dir = std::env::temp_dir().join(format!("viscomelt-soak-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let scene = dir.join("soak.toml");
    std::fs::write(&scene, SCENE).expect("write scene");
    let out = dir.join("out");
    let started = std::time::Instant::now();
    let mut frames = Vec::new();
    let mut summary = None;
    let mut samples = Vec::new();
    let mut command = Command::new(env!("CARGO_BIN_EXE_viscomelt"));
    command.arg("run").arg(&scene).arg("--out").arg(&out).arg("--json");
    let mut on_line = |pid: u32, line: &str| {
        let record: serde_json::Value = serde_json::from_str(line).expect("JSON lines");
        if let Some(s) = record.get("summary") {
            summary = Some(s.clone());
            return;
        }
        let frame = record["frame"].as_u64().expect("frame number") as usize;
        if [10, 100, 500, FRAMES - 1].contains(&frame)
            && let Some(rss) = resident(pid)
        {
            samples.push((frame, rss));
        }
        frames.push(record);
    };
    let (code, final_peak) = viscomelt::bench::memory::run_measured_with_output(&mut command, &mut on_line).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(code, 0, "the CLI failed");
    let wall = started.elapsed().as_secs_f64();

    assert_eq!(frames.len(), FRAMES, "one statistics line per frame");
    let summary = summary.expect("a summary line");
    for frame in &frames {
        for (key, value) in frame.as_object().expect("an object") {
            if let Some(number) = value.as_f64() {
                assert!(number.is_finite(), "frame {}: {key} = {number}", frame["frame"]);
            }
        }
    }
    let exchanged: f64 = frames.iter().map(|f| f["heat_in"].as_f64().expect("heat_in")).fold(0.0, |max: f64, h| max.max(h.abs()));
    let worst = frames.iter().map(|f| f["energy_balance_residual"].as_f64().expect("residual").abs()).fold(0.0, f64::max);
    let last = &frames[FRAMES - 1];
    let melted = last["melted_fraction"].as_f64().expect("melted fraction");

    let clips = std::fs::read_dir(out.join("melt.frames"))
        .expect("clips")
        .filter(|e| {
            let name = e.as_ref().expect("entry").file_name().to_string_lossy().into_owned();
            name.starts_with("melt.") && name.ends_with(".usda") && !name.contains("manifest")
        })
        .count();
    let (_, (_, peak_at_10)) = samples.iter().copied().find(|(frame, _)| *frame == 10).expect("a sample at frame 10");
    println!("soak: {FRAMES} frames, {} steps in {wall:.0} s; melted {:.1} %", summary["steps"], 100.0 * melted);
    for (frame, (rss, peak)) in &samples {
        println!("  frame {frame}: RSS {:.1} MiB, peak so far {:.1} MiB", rss / 1048576.0, peak / 1048576.0);
    }
    println!("  final peak {:.1} MiB ({:+.2} % from frame 10)", final_peak / 1048576.0, 100.0 * (final_peak / peak_at_10 - 1.0));
    println!("  largest |energy residual| {worst:.3e} J with up to {exchanged:.3e} J taken in ({:.2e} of it)", worst / exchanged);
    std::fs::remove_dir_all(&dir).expect("clean up");

    assert_eq!(clips, FRAMES, "one clip per frame");
    assert!((final_peak / peak_at_10 - 1.0).abs() <= 0.05, "peak {final_peak} vs {peak_at_10} at frame 10");
    assert!(melted > 0.2, "the block melts: {melted}");
    assert!(worst <= 1e-9 * exchanged, "energy residual {worst:e} J, heat taken in {exchanged:e} J");
}
