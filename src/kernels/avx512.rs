//! AVX-512F kernel set: 512-bit registers, masked loads and stores for channel tails, GEMM
//! micro-tile 6 rows x 64 columns (24 accumulators, four weight panels).

/// The quantised GEMM runs the AVX2 body (no VNNI body yet).
pub(super) use super::quant_avx2::{gemm_q8, quantize_act_rows};
use std::arch::x86_64::*;

use super::gemm::{
    gemm_blocked, gemm_loops, gemm_tile, gemv_n1, tile_rows, tile_rows12, use_blocked,
};
use super::simd::{simd_entry_points, Simd};

/// Marker type of the AVX-512 register set.
#[derive(Clone, Copy)]
pub(super) struct Avx512;

#[inline(always)]
fn mask(n: usize) -> __mmask16 {
    ((1u32 << n) - 1) as __mmask16
}

// SAFETY: every method is only reached from `#[target_feature(enable = "avx512f,avx2,fma")]`
// entry points, which the dispatch table only hands out when the CPU has them.
unsafe impl Simd for Avx512 {
    const LANES: usize = 16;
    const MR: usize = 6;
    const NP: usize = 4;
    const BMR: usize = 12;
    const BNP: usize = 2;
    type V = __m512;
    #[inline(always)]
    unsafe fn splat(x: f32) -> __m512 {
        unsafe { _mm512_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> __m512 {
        unsafe { _mm512_loadu_ps(p) }
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: __m512) {
        unsafe { _mm512_storeu_ps(p, v) }
    }
    #[inline(always)]
    unsafe fn load_part(p: *const f32, n: usize) -> __m512 {
        unsafe { _mm512_maskz_loadu_ps(mask(n), p) }
    }
    #[inline(always)]
    unsafe fn store_part(p: *mut f32, v: __m512, n: usize) {
        unsafe { _mm512_mask_storeu_ps(p, mask(n), v) }
    }
    #[inline(always)]
    unsafe fn add(a: __m512, b: __m512) -> __m512 {
        unsafe { _mm512_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn sub(a: __m512, b: __m512) -> __m512 {
        unsafe { _mm512_sub_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mul(a: __m512, b: __m512) -> __m512 {
        unsafe { _mm512_mul_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn div(a: __m512, b: __m512) -> __m512 {
        unsafe { _mm512_div_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn min(a: __m512, b: __m512) -> __m512 {
        unsafe { _mm512_min_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn max(a: __m512, b: __m512) -> __m512 {
        unsafe { _mm512_max_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn fma(a: __m512, b: __m512, c: __m512) -> __m512 {
        unsafe { _mm512_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn round(a: __m512) -> __m512 {
        unsafe { _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(a) }
    }
    #[inline(always)]
    unsafe fn pow2i(n: __m512) -> __m512 {
        unsafe {
            let e = _mm512_add_epi32(_mm512_cvtps_epi32(n), _mm512_set1_epi32(127));
            _mm512_castsi512_ps(_mm512_slli_epi32::<23>(e))
        }
    }
    #[inline(always)]
    unsafe fn hsum(a: __m512) -> f32 {
        unsafe { _mm512_reduce_add_ps(a) }
    }
}

simd_entry_points!(Avx512, "avx512f,avx2,fma");

/// GEMM: 6x64 tiles (four panels); 6x48, 6x32, 6x16 for the last panels.
#[target_feature(enable = "avx512f,avx2,fma")]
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
        unsafe { gemv_n1::<Avx512>(m, a, lda, w, act, c, ldc, accumulate) };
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
#[target_feature(enable = "avx512f,avx2,fma")]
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
#[target_feature(enable = "avx512f,avx2,fma")]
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
#[target_feature(enable = "avx512f,avx2,fma")]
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
        gemm_loops::<Avx512>(m, a, lda, w, c, ldc, accumulate, |t| match t.panels {
            4 => tile_rows!(
                Avx512, 4, t.rows, t.kc, t.a, t.lda, t.b, t.ldb, t.pstride, t.bias, act, t.c, ldc,
                t.cols, t.first, t.last
            ),
            3 => tile_rows!(
                Avx512, 3, t.rows, t.kc, t.a, t.lda, t.b, t.ldb, t.pstride, t.bias, act, t.c, ldc,
                t.cols, t.first, t.last
            ),
            2 => tile_rows!(
                Avx512, 2, t.rows, t.kc, t.a, t.lda, t.b, t.ldb, t.pstride, t.bias, act, t.c, ldc,
                t.cols, t.first, t.last
            ),
            _ => tile_rows!(
                Avx512, 1, t.rows, t.kc, t.a, t.lda, t.b, t.ldb, t.pstride, t.bias, act, t.c, ldc,
                t.cols, t.first, t.last
            ),
        })
    }
}

/// The blocked GEMM over the panel-major weights (12x32 tiles (two panels), 12x16 for an odd last panel).
#[target_feature(enable = "avx512f,avx2,fma")]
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
        gemm_blocked::<Avx512>(m, a, lda, w, c, ldc, accumulate, |t| match t.panels {
            2 => tile_rows12!(
                Avx512, 2, t.rows, t.kc, t.a, t.lda, t.b, t.ldb, t.pstride, t.bias, act, t.c, ldc,
                t.cols, t.first, t.last
            ),
            _ => tile_rows12!(
                Avx512, 1, t.rows, t.kc, t.a, t.lda, t.b, t.ldb, t.pstride, t.bias, act, t.c, ldc,
                t.cols, t.first, t.last
            ),
        })
    }
}
