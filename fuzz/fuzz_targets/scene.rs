//! The scene parser and validation on arbitrary text: see [`viscomelt_fuzz::check_scene_text`].
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| viscomelt_fuzz::check_scene_text(data));
