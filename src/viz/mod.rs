//! Overlays for people to look at (drawn with tiny-skia): ground masks, grids, segmentation, the
//! published traversability. Plumbing, not hot path.

pub mod ground;
pub mod segment;
pub mod traversability;
