//! Fuzz target `ros2_message`: see `mulligan_fuzz_targets::ros2_message`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| mulligan_fuzz_targets::ros2_message(data));
