//! Generic SIMD bodies (pending).
