//! Small helpers shared by several subsystems: a seeded random number generator and timing statistics.
//! Nothing here knows about frames, networks or IPC.

pub mod rng;
pub mod stats;
