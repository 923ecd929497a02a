//! Model files: the safetensors header, tensors and the `mosts.*` metadata
//! (`WeightStore::from_bytes`), then building the engine from a store that parsed
//! (`Engine::from_store`: architecture, shapes and metadata checked against each other).
//! The body is `targets::safetensors_weights` (`fuzz/targets.rs`), shared with `tests/fuzz_regressions.rs`.
#![no_main]

#[path = "../targets.rs"]
mod targets;

libfuzzer_sys::fuzz_target!(init: targets::init(), |data: &[u8]| targets::safetensors_weights(data));
