//! Fuzz target `task_output`: see `mulligan_fuzz_targets::task_output`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| mulligan_fuzz_targets::task_output(data));
