//! Fuzz target `planner_request`: see `mulligan_fuzz_targets::planner_request`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| mulligan_fuzz_targets::planner_request(data));
