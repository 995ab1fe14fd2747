//! The fuzzers' findings as plain tests: every input in `tests/data/fuzz/<target>/` (each once made a fuzz
//! target panic, abort, hang or allocate beyond its size) and every seed in `fuzz/seeds/<target>/` goes
//! through the same checks the fuzz targets run (`fuzz/src/lib.rs`, included here), and headers that claim
//! far more than their file holds are refused at once, within the loader's memory bound.

#[path = "../fuzz/src/lib.rs"]
mod fuzz_checks;

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use viscomelt::mesh::{self, MeshError};

/// The allocation meter is process-wide: one measuring test at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `check` on every file in `dir` (none is fine: a target without findings); returns how many.
fn each_file(dir: &Path, check: impl Fn(&[u8])) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    let mut files: Vec<PathBuf> = entries.map(|e| e.expect("readable entry").path()).filter(|p| p.is_file()).collect();
    files.sort();
    for file in &files {
        let data = std::fs::read(file).expect("readable input");
        let started = Instant::now();
        check(&data);
        // The fuzzers' hang limit is 10 s per input on one core.
        assert!(started.elapsed() < Duration::from_secs(10), "{}: took {:?}", file.display(), started.elapsed());
    }
    files.len()
}

fn check_target(target: &str) -> usize {
    let check = |data: &[u8]| match target {
        "scene" => fuzz_checks::check_scene_text(data),
        "usd_layer" => fuzz_checks::check_usd_layer(data),
        mesh => fuzz_checks::check_mesh_file(&format!("fuzz.{}", mesh.trim_start_matches("mesh_")), data),
    };
    each_file(&root().join("tests/data/fuzz").join(target), check) + each_file(&root().join("fuzz/seeds").join(target), check)
}

#[test]
fn fuzz_findings_and_seeds_load_or_fail_with_the_documented_error() {
    let _serial = serial();
    for target in ["scene", "mesh_obj", "mesh_ply", "mesh_stl", "mesh_off", "usd_layer"] {
        let count = check_target(target);
        assert!(count >= 4, "{target}: only {count} inputs (the seeds alone are 4 or more)");
    }
}

/// Loads `data` as `name`, expecting an error at once and within the loader's memory bound.
fn refused(name: &str, data: &[u8]) -> MeshError {
    let started = Instant::now();
    let (result, peak) = fuzz_checks::peak_heap_during(|| mesh::load_bytes(Path::new(name), data));
    let allowed = fuzz_checks::ALLOCATION_PER_INPUT_BYTE * data.len() + fuzz_checks::ALLOCATION_SLACK;
    assert!(peak <= allowed, "{name}: {peak} heap bytes for {} input bytes (bound {allowed})", data.len());
    assert!(started.elapsed() < Duration::from_secs(1), "{name}: took {:?}", started.elapsed());
    match result {
        Ok(mesh) => panic!("{name}: loaded {} triangles from a lying header", mesh.triangles.len()),
        Err(error) => {
            assert!(error.to_string().contains(name), "{name}: the error does not name the file: {error}");
            error
        }
    }
}

#[test]
fn headers_claiming_two_to_the_forty_elements_are_refused_at_once() {
    let _serial = serial();
    let huge = 1u64 << 40;
    let error = refused("huge.off", format!("OFF\n{huge} {huge} 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n").as_bytes());
    assert!(error.to_string().contains("file ends after 4 of 1099511627776 vertices"), "{error}");

    let header = |format: &str, vertices: u64, extra: &str| {
        format!("ply\nformat {format} 1.0\nelement vertex {vertices}\nproperty float x\nproperty float y\nproperty float z\n{extra}element face 1\nproperty list uchar int vertex_indices\nend_header\n")
    };
    let mut ascii = header("ascii", huge, "").into_bytes();
    ascii.extend_from_slice(b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
    let error = refused("huge_ascii.ply", &ascii);
    assert!(error.to_string().contains("declares 1099511627776 `vertex` elements"), "{error}");

    let mut binary = header("binary_little_endian", huge, "").into_bytes();
    binary.extend(std::iter::repeat_n(0u8, 3 * 12 + 13));
    let error = refused("huge_binary.ply", &binary);
    assert!(error.to_string().contains("at least 12 bytes each"), "{error}");

    // An element without properties costs no bytes per entry: ply-rs-bw would loop 2⁴⁰ times.
    let mut empty = header("binary_little_endian", 3, &format!("element nothing {huge}\n")).into_bytes();
    empty.extend(std::iter::repeat_n(0u8, 3 * 12 + 13));
    let error = refused("empty_elements.ply", &empty);
    assert!(error.to_string().contains("`nothing` elements"), "{error}");

    // Binary STL: a count of 2³² − 1 triangles in 84 + 50 bytes.
    let mut stl = vec![b' '; 80];
    stl.extend_from_slice(&u32::MAX.to_le_bytes());
    stl.extend(std::iter::repeat_n(0u8, 50));
    let error = refused("huge.stl", &stl);
    assert!(error.to_string().contains("declares 4294967295 triangles"), "{error}");
}
