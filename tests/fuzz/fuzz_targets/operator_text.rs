//! Fuzz target `operator_text`: see `mulligan_fuzz_targets::operator_text`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| mulligan_fuzz_targets::operator_text(data));
