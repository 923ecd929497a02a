//! `.npy` arrays (parity fixtures): header dictionary, dtype, shape against the data length.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = mosts::nn::npy::parse_npy(data, std::path::Path::new("fuzz.npy"));
});
