//! Fuzz target `ros2_settings`: see `mulligan_fuzz_targets::ros2_settings`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| mulligan_fuzz_targets::ros2_settings(data));
