//! Fuzz target `campaign_summary`: see `mulligan_fuzz_targets::campaign_summary`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| mulligan_fuzz_targets::campaign_summary(data));
