//! Running as a system service: the systemd notification protocol ([`notify`]).
//!
//! Nothing here knows about frames or stages; the pipeline and `mosts run` call it.

pub mod notify;

pub use notify::{Notifier, NotifyError};
