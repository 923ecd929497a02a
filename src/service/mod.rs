//! Running as a system service: the systemd notification protocol ([`notify`]) and what the
//! binary reports about its build ([`VERSION`], [`GIT_COMMIT`]).
//!
//! Nothing here knows about frames or stages; the pipeline and `mosts run` call it.

pub mod notify;

pub use notify::{Notifier, NotifyError};

/// The git commit the binary was built from: 12 hex digits, with `-dirty` when tracked files
/// differed from it, or `unknown` (built outside git); `$MOSTS_GIT_COMMIT` at build time overrides.
pub const GIT_COMMIT: &str = env!("MOSTS_GIT_COMMIT");

/// `mosts --version`: package version, commit and whether a default model and reference are
/// embedded, e.g. `0.1.0 (commit 0123456789ab, default model none, default reference embedded)`.
pub const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (",
    env!("MOSTS_BUILD_INFO"),
    ")"
);
