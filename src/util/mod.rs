//! Small helpers shared by several subsystems: a seeded random number generator, timing statistics
//! and the floating-point mode guard.
//! Nothing here knows about frames, networks or IPC.

pub mod fpu;
pub mod rng;
pub mod stats;
