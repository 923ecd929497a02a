//! The service's configuration file (`Config::from_toml_str`): any text, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = mosts::config::Config::from_toml_str(text, std::path::Path::new("fuzz.toml"));
    }
});
