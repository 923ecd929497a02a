//! AVX2 + FMA kernel set (the target board): 256-bit registers, `maskload`/`maskstore` for
//! channel tails, GEMM micro-tile 6 rows x 16 columns (12 accumulators).

pub(super) use super::quant_avx2::{gemm_q8, quantize_act_rows};
use std::arch::x86_64::*;

use super::gemm::{gemm_blocked, gemm_loops, gemm_tile, gemv_n1, tile_rows, use_blocked};
use super::simd::{simd_entry_points, Simd};

/// Marker type of the AVX2 register set.
#[derive(Clone, Copy)]
pub(super) struct Avx2;

#[inline(always)]
unsafe fn mask(n: usize) -> __m256i {
    // SAFETY: register-only (caller runs with avx2).
    unsafe {
        _mm256_cmpgt_epi32(
            _mm256_set1_epi32(n as i32),
            _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
        )
    }
}

// SAFETY: every method is only reached from `#[target_feature(enable = "avx2,fma")]` entry
// points, which the dispatch table only hands out when the CPU has avx2 and fma.
unsafe impl Simd for Avx2 {
    const LANES: usize = 8;
    const MR: usize = 6;
    const NP: usize = 1;
    const BMR: usize = 6;
    const BNP: usize = 1;
    type V = __m256;
    #[inline(always)]
    unsafe fn splat(x: f32) -> __m256 {
        unsafe { _mm256_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> __m256 {
        unsafe { _mm256_loadu_ps(p) }
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: __m256) {
        unsafe { _mm256_storeu_ps(p, v) }
    }
    #[inline(always)]
    unsafe fn load_part(p: *const f32, n: usize) -> __m256 {
        unsafe { _mm256_maskload_ps(p, mask(n)) }
    }
    #[inline(always)]
    unsafe fn store_part(p: *mut f32, v: __m256, n: usize) {
        unsafe { _mm256_maskstore_ps(p, mask(n), v) }
    }
    #[inline(always)]
    unsafe fn add(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn sub(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_sub_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mul(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_mul_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn div(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_div_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn min(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_min_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn max(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_max_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn fma(a: __m256, b: __m256, c: __m256) -> __m256 {
        unsafe { _mm256_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn round(a: __m256) -> __m256 {
        unsafe { _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(a) }
    }
    #[inline(always)]
    unsafe fn pow2i(n: __m256) -> __m256 {
        unsafe {
            let e = _mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127));
            _mm256_castsi256_ps(_mm256_slli_epi32::<23>(e))
        }
    }
    #[inline(always)]
    unsafe fn hsum(a: __m256) -> f32 {
        unsafe {
            let s = _mm_add_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps::<1>(a));
            let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
            let s = _mm_add_ss(s, _mm_shuffle_ps::<1>(s, s));
            _mm_cvtss_f32(s)
        }
    }
}

simd_entry_points!(Avx2, "avx2,fma");

/// GEMM: 6x16 tiles (one weight panel, two registers wide).
#[target_feature(enable = "avx2,fma")]
unsafe fn gemm_impl(
    m: usize,
    a: &[f32],
    lda: usize,
    w: &PackedWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    if w.n == 1 {
        // SAFETY: arguments validated by api.rs.
        unsafe { gemv_n1::<Avx2>(m, a, lda, w, act, c, ldc, accumulate) };
        return;
    }
    if use_blocked(m, w.k) {
        // SAFETY: arguments validated by api.rs.
        unsafe { gemm_big(m, a, lda, w, act, c, ldc, accumulate) };
        return;
    }
    gemm_own(m, a, lda, w, act, c, ldc, accumulate)
}

/// GEMM (see `gemm_impl`).
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn gemm(
    m: usize,
    a: &[f32],
    lda: usize,
    w: &PackedWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
) {
    // SAFETY: forwarded contract.
    unsafe { gemm_impl(m, a, lda, w, act, c, ldc, false) }
}

/// Accumulating GEMM: `c = act(c + a * W + bias)`.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn gemm_acc(
    m: usize,
    a: &[f32],
    lda: usize,
    w: &PackedWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
) {
    // SAFETY: forwarded contract.
    unsafe { gemm_impl(m, a, lda, w, act, c, ldc, true) }
}

/// Our own register-tiled GEMM.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn gemm_own(
    m: usize,
    a: &[f32],
    lda: usize,
    w: &PackedWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    // SAFETY: arguments validated by api.rs; gemm_loops passes in-bounds tile pointers.
    unsafe {
        gemm_loops::<Avx2>(m, a, lda, w, c, ldc, accumulate, |t| {
            tile_rows!(
                Avx2, 2, t.rows, t.kc, t.a, t.lda, t.b, t.ldb, t.pstride, t.bias, act, t.c, ldc,
                t.cols, t.first, t.last
            )
        })
    }
}

/// The blocked GEMM over the panel-major weights (6x16 tiles (one panel, two registers wide)).
#[target_feature(enable = "avx2,fma")]
unsafe fn gemm_big(
    m: usize,
    a: &[f32],
    lda: usize,
    w: &PackedWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    // SAFETY: arguments validated by api.rs; gemm_blocked passes in-bounds tile pointers.
    unsafe {
        gemm_blocked::<Avx2>(m, a, lda, w, c, ldc, accumulate, |t| {
            tile_rows!(
                Avx2, 2, t.rows, t.kc, t.a, t.lda, t.b, t.ldb, t.pstride, t.bias, act, t.c, ldc,
                t.cols, t.first, t.last
            )
        })
    }
}
