//! The .ply loader on arbitrary bytes: see [`viscomelt_fuzz::check_mesh_file`].
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| viscomelt_fuzz::check_mesh_file("fuzz.ply", data));
