//! avx512 kernel set. PROVISIONAL: the SIMD bodies are not written yet; every entry point
//! forwards to the scalar reference so the table and its API exist.

pub(super) use super::scalar::{
    act, add, conv3x3, cosine, depthwise, gemm, mul_map, pool, resize, scale, scale_add,
};
