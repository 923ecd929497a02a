//! The service's configuration file (`Config::from_toml_str`): any text.
//! The body is `targets::config_toml` (`fuzz/targets.rs`), shared with `tests/fuzz_regressions.rs`.
#![no_main]

#[path = "../targets.rs"]
mod targets;

libfuzzer_sys::fuzz_target!(init: targets::init(), |data: &[u8]| targets::config_toml(data));
