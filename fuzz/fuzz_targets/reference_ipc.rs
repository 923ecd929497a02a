//! A reference image a planner sends over IPC (`mosts/v3/ReferenceHeader` user header + RGB8
//! payload): the service's check, then what the network thread does with an accepted one (the
//! engine's resize and normalisation into the network input). Input: the header's bytes, then
//! the payload.
//! The body is `targets::reference_ipc` (`fuzz/targets.rs`), shared with `tests/fuzz_regressions.rs`.
#![no_main]

#[path = "../targets.rs"]
mod targets;

libfuzzer_sys::fuzz_target!(init: targets::init(), |data: &[u8]| targets::reference_ipc(data));
