//! Model files: safetensors header, tensors and the `mosts.*` metadata (`WeightStore::from_bytes`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ =
        mosts::nn::weights::WeightStore::from_bytes(data, std::path::Path::new("fuzz.safetensors"));
});
