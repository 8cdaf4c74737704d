//! Fuzz target `episode_recording`: see `mulligan_fuzz_targets::episode_recording`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| mulligan_fuzz_targets::episode_recording(data));
