//! Fuzz target `campaign_config`: see `mulligan_fuzz_targets::campaign_config`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| mulligan_fuzz_targets::campaign_config(data));
