//! What every fuzz input must satisfy, shared by the fuzz targets (`fuzz/fuzz_targets`, built with
//! `cargo +nightly fuzz`) and the regression test over the inputs they found (`tests/fuzz_regressions.rs`,
//! plain `cargo test`, which includes this file as a module).
//!
//! * A mesh file either loads into a mesh that keeps [`viscomelt::mesh::TriMesh`]'s guarantees (and that the
//!   winding number, the measures and the lattice sampling then handle), or gives a
//!   [`viscomelt::mesh::MeshError`] naming the file. The loader's peak heap use stays within
//!   [`ALLOCATION_PER_INPUT_BYTE`] × the file size + [`ALLOCATION_SLACK`]: a header that claims more elements
//!   than the file holds is an error before anything is reserved for them.
//! * Scene text either parses and validates into a scene that survives a TOML round trip unchanged (a
//!   NaN or an infinity that slipped past validation would not), or gives a
//!   [`viscomelt::scene::SceneError`] naming the file.
//!
//! No panic, no abort: a panic is the fuzzer's crash, and so is an allocation over [`ALLOCATION_CEILING`]
//! (the meter aborts the process there, before the system could be asked for it).

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use viscomelt::mesh::{self, MeshError, TriMesh, WindingNumber};
use viscomelt::scene::{self, SceneSource};

/// Heap bytes a loader may hold at its peak per byte of input: text of a few bytes per vertex or
/// triangle becomes a few dozen bytes of vectors (the parsed values, the index lists, the triangles and
/// the growth of their vectors). A count taken from a header instead of the data breaks it by orders of
/// magnitude.
pub const ALLOCATION_PER_INPUT_BYTE: usize = 64;

/// Fixed heap allowance of a loader, bytes: ply-rs-bw reserves up to 65,536 elements ahead of the data.
pub const ALLOCATION_SLACK: usize = 4 << 20;

/// No single allocation in a fuzz run may be larger (inputs are at most a few hundred kB).
pub const ALLOCATION_CEILING: usize = 1 << 30;

/// A global allocator that counts live heap bytes and their peak.
pub struct Meter;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

impl Meter {
    fn grew(size: usize) {
        if size > ALLOCATION_CEILING {
            // Allocators must not unwind; abort is what the fuzzer records as a crash with its input.
            std::process::abort();
        }
        let live = LIVE.fetch_add(size, Ordering::Relaxed) + size;
        PEAK.fetch_max(live, Ordering::Relaxed);
    }
}

// SAFETY: every call forwards to the system allocator with the same layout; the counters are atomics.
unsafe impl GlobalAlloc for Meter {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        Self::grew(layout.size());
        // SAFETY: the caller's layout contract is passed on unchanged.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        Self::grew(layout.size());
        // SAFETY: as for `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, pointer: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: `pointer` came from this allocator with `layout`.
        unsafe { System.dealloc(pointer, layout) }
    }

    unsafe fn realloc(&self, pointer: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // Counted as the new block arriving before the old one leaves, as a moving realloc does.
        Self::grew(new_size);
        // SAFETY: as for `alloc`; `pointer` came from this allocator with `layout`.
        let moved = unsafe { System.realloc(pointer, layout, new_size) };
        if moved.is_null() {
            LIVE.fetch_sub(new_size, Ordering::Relaxed);
        } else {
            LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        }
        moved
    }
}

#[global_allocator]
static METER: Meter = Meter;

/// Runs `work` and returns its result with the most heap bytes it held at once beyond what was live
/// before it. Meaningful while no other thread allocates (the fuzzer runs one input at a time).
pub fn peak_heap_during<R>(work: impl FnOnce() -> R) -> (R, usize) {
    let before = LIVE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let result = work();
    (result, PEAK.load(Ordering::Relaxed).saturating_sub(before))
}

/// One rayon worker: sampling runs in parallel, and a fuzzer gets one core.
fn single_threaded() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // Only fails when a pool exists already, which is as good.
        let _ = rayon::ThreadPoolBuilder::new().num_threads(1).build_global();
    });
}

/// Loads `data` as the mesh file `name` (its extension picks the loader) and checks the contract in
/// the module docs; panics on a breach.
pub fn check_mesh_file(name: &str, data: &[u8]) {
    single_threaded();
    let path = Path::new(name);
    let (loaded, peak) = peak_heap_during(|| mesh::load_bytes(path, data));
    let allowed = ALLOCATION_PER_INPUT_BYTE * data.len() + ALLOCATION_SLACK;
    assert!(peak <= allowed, "{name}: loading {} bytes held {peak} heap bytes at its peak, more than {allowed}", data.len());
    match loaded {
        Ok(mesh) => check_mesh(name, &mesh),
        Err(error) => check_mesh_error(name, &error),
    }
}

/// A mesh error names the file it came from.
fn check_mesh_error(name: &str, error: &MeshError) {
    let message = error.to_string();
    assert!(message.contains(name), "the error does not name {name}: {message}");
}

/// The guarantees of [`TriMesh::from_arrays`], then what the scene does with a mesh: measures, the winding
/// number, a coarse lattice sample.
fn check_mesh(name: &str, mesh: &TriMesh) {
    assert!(!mesh.triangles.is_empty(), "{name}: a loaded mesh has no triangles");
    assert!(mesh.vertices.iter().all(|v| v.is_finite()), "{name}: a loaded mesh has a non-finite vertex");
    for triangle in &mesh.triangles {
        assert!(triangle.iter().all(|&i| (i as usize) < mesh.vertices.len()), "{name}: triangle {triangle:?} out of range");
        assert!(triangle[0] != triangle[1] && triangle[1] != triangle[2] && triangle[2] != triangle[0], "{name}: degenerate {triangle:?}");
    }
    if let Some(values) = &mesh.vertex_values {
        assert_eq!(values.len(), mesh.vertices.len(), "{name}: per-vertex values");
        assert!(values.iter().all(|v| v.is_finite()), "{name}: a non-finite per-vertex value");
    }
    let topology = mesh.topology();
    assert_eq!(topology.triangles, mesh.triangles.len(), "{name}: topology");
    assert!(topology.components >= 1 && topology.components <= topology.vertices, "{name}: {topology:?}");
    assert!(mesh.signed_volume().is_finite() && mesh.surface_area().is_finite(), "{name}: measures");

    let (min, max) = mesh.bounds();
    let winding = WindingNumber::new(mesh);
    let centre = 0.5 * (min + max);
    let value = winding.at(centre);
    assert!(value.is_finite(), "{name}: winding number {value} at the centre {centre}");
    // About 8 lattice points along the largest extent: cheap, and it runs the whole sampling path.
    let spacing = (max - min).max_element() / 8.0;
    match mesh::sample_mesh(mesh, spacing) {
        Ok(sample) => {
            // Lattice points lie in [min + spacing/2, max + spacing/2]; the margin is f32 rounding.
            let margin = 1e-3 * spacing + 1e-6 * min.abs().max(max.abs()).max_element();
            for p in &sample.positions {
                let inside = (0..3).all(|k| p[k] >= min[k] + 0.5 * spacing - margin && p[k] <= max[k] + 0.5 * spacing + margin);
                assert!(inside, "{name}: sample {p} outside the bounds {min} … {max}");
            }
        }
        Err(error) => check_mesh_error(name, &error),
    }
}

/// Parses `data` as the scene file `fuzz.toml` and checks the contract in the module docs; panics on a
/// breach.
pub fn check_scene_text(data: &[u8]) {
    // A scene file is UTF-8 (`from_toml_file` reports anything else as a read error).
    let Ok(text) = std::str::from_utf8(data) else { return };
    let source = || SceneSource { file: Some("fuzz.toml".into()) };
    match scene::from_toml_str(text, source()) {
        Ok(parsed) => {
            let written = toml::to_string(&parsed).unwrap_or_else(|error| panic!("a valid scene does not serialise: {error}"));
            let reread = scene::from_toml_str(&written, source())
                .unwrap_or_else(|error| panic!("a valid scene written back is rejected: {error}\n{written}"));
            assert!(reread == parsed, "a valid scene changes in a TOML round trip:\n{written}");
        }
        Err(error) => {
            let message = error.to_string();
            assert!(message.starts_with("fuzz.toml"), "the error does not start with the file name: {message}");
        }
    }
}

/// Parses `data` as the USD layer `fuzz.usd` (either encoding, by its first bytes) and checks that it
/// decodes or gives a [`viscomelt::usd::read::ReadError`] naming the file, holding no more heap at its peak
/// than [`ALLOCATION_PER_INPUT_BYTE`] × the file size + [`ALLOCATION_SLACK`] (crate sections declare their
/// sizes and counts: a claim beyond the file is an error before anything is reserved). Panics on a breach.
pub fn check_usd_layer(data: &[u8]) {
    let name = "fuzz.usd";
    let (parsed, peak) = peak_heap_during(|| viscomelt::usd::read::parse_layer(data, Path::new(name)));
    let allowed = ALLOCATION_PER_INPUT_BYTE * data.len() + ALLOCATION_SLACK;
    assert!(peak <= allowed, "{name}: decoding {} bytes held {peak} heap bytes at its peak, more than {allowed}", data.len());
    match parsed {
        Ok(layer) => {
            for path in layer.specs.keys() {
                assert!(path.starts_with('/'), "{name}: a spec path {path:?} is not absolute");
            }
        }
        Err(error) => {
            let message = error.to_string();
            assert!(message.contains(name), "the error does not name {name}: {message}");
        }
    }
}
