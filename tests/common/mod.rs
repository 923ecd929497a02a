//! Shared helpers of the integration tests.
#![allow(dead_code)]

pub mod offline_fit;
pub mod scene;
pub mod tum;

use std::path::PathBuf;

/// The shared data folder: `$MOSTS_SHARED`, then `<crate root>/../shared`, then `/work/shared`.
pub fn shared_dir() -> Option<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let candidates = [
        std::env::var_os("MOSTS_SHARED").map(PathBuf::from),
        Some(root.join("../shared")),
        Some(PathBuf::from("/work/shared")),
    ];
    candidates.into_iter().flatten().find(|p| p.is_dir())
}
