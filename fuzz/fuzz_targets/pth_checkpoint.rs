//! PyTorch checkpoints: the zip container and the restricted pickle reader, legacy format too
//! (`read_checkpoint_bytes`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = mosts::nn::checkpoint::read_checkpoint_bytes(data, "fuzz.pth");
});
