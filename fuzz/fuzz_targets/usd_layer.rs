//! The USD layer readers (crate and text) on arbitrary bytes: see [`viscomelt_fuzz::check_usd_layer`].
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| viscomelt_fuzz::check_usd_layer(data));
