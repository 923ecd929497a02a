//! 256-bit bodies of the quantised GEMM ([`super::quant`]): input rows quantised 8 floats at a
//! time into a stack block, then `R x 16` register tiles (`R <= 4` rows, two 8-column panels) of
//! 4-byte dot products into i32 lanes, the fp32 epilogue fused. Every column tile streams its
//! panels once per row block, so a weight panel stays in L1 while the block's row tiles use it.
//!
//! Two dot products, the same integer sums:
//! * [`gemm_q8`] (AVX2): `vpmaddubsw` (u8 x i8 pairs into i16, never saturating with 7-bit
//!   weights) then `vpmaddwd` with ones (i16 pairs into i32) and `vpaddd`: three instructions per
//!   32 products.
//! * [`gemm_q8_vnni`] (AVX-VNNI, the VEX-encoded `vpdpbusd` of Alder Lake and later cores and of
//!   AMD Zen 5): the four u8 x i8 products of a lane added into its i32 accumulator in one
//!   instruction, without an i16 step.

use std::arch::x86_64::*;

use super::avx2::Avx2;
use super::quant::{Q8Rows, QuantParams, QuantWeights, ROW_BUF};
use super::simd::{act_v, Simd};
use super::Act;

/// Quantise `rows` rows of `w.k` floats (stride `lda`) into `buf` (stride `w.kp`, padding 0):
/// the same bits as `quant::quantize_rows`.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn quantize_rows(
    a: *const f32,
    lda: usize,
    rows: usize,
    w: &QuantWeights,
    buf: *mut u8,
) {
    // SAFETY: the caller guarantees `rows` rows of `w.k` floats at stride `lda` behind `a` and
    // `rows * w.kp` bytes behind `buf`.
    unsafe {
        let inv = _mm256_set1_ps(w.inv_in);
        let zp = _mm256_set1_ps(w.zp);
        let (lo, hi) = (_mm256_setzero_ps(), _mm256_set1_ps(255.0));
        for r in 0..rows {
            let src = a.add(r * lda);
            let dst = buf.add(r * w.kp);
            let mut kk = 0;
            while kk + 8 <= w.k {
                let q8 = quantize8(_mm256_loadu_ps(src.add(kk)), inv, zp, lo, hi);
                _mm_storel_epi64(dst.add(kk) as *mut __m128i, q8);
                kk += 8;
            }
            for t in kk..w.k {
                *dst.add(t) = w.input().quantize(*src.add(t));
            }
            for t in w.k..w.kp {
                *dst.add(t) = 0;
            }
        }
    }
}

/// The codes of 8 floats in the low 8 bytes (the reference's operation order: multiply, add,
/// clamp to `[lo, hi] = [0, 255]`, round half to even).
#[inline(always)]
unsafe fn quantize8(x: __m256, inv: __m256, zp: __m256, lo: __m256, hi: __m256) -> __m128i {
    // SAFETY: register-only arithmetic (avx2 callers).
    unsafe {
        let v = _mm256_add_ps(_mm256_mul_ps(x, inv), zp);
        // max(v, 0) returns 0 for a NaN v (its second operand), as the reference does.
        let v = _mm256_min_ps(_mm256_max_ps(v, lo), hi);
        let q = _mm256_cvtps_epi32(v);
        // 8 i32 in 0..=255 -> 8 bytes.
        let q16 = _mm_packs_epi32(_mm256_castsi256_si128(q), _mm256_extracti128_si256(q, 1));
        _mm_packus_epi16(q16, q16)
    }
}

/// Fused activation and input quantisation (contract of `quant::quantize_act_rows`): per
/// pixel, 8 channels at a time through the AVX2 activation (`simd::act_v`, the activation
/// kernel's) and [`quantize8`]; the channels past the last multiple of 8 through a vector
/// loaded in part, so every channel takes the same operations.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn quantize_act_rows(
    src: &[f32],
    ld_src: usize,
    pixels: usize,
    c: usize,
    act: Act,
    q: QuantParams,
    dst: &mut [u8],
    ld_dst: usize,
) {
    // SAFETY: api.rs checked `pixels` rows of `c` values at the two strides.
    unsafe {
        let inv = _mm256_set1_ps(1.0 / q.scale);
        let zp = _mm256_set1_ps(q.zero_point as f32);
        let (lo, hi) = (_mm256_setzero_ps(), _mm256_set1_ps(255.0));
        let (sp, dp) = (src.as_ptr(), dst.as_mut_ptr());
        for p in 0..pixels {
            let (s, d) = (sp.add(p * ld_src), dp.add(p * ld_dst));
            let mut ch = 0;
            while ch + 8 <= c {
                let x = act_v::<Avx2>(_mm256_loadu_ps(s.add(ch)), act);
                _mm_storel_epi64(d.add(ch) as *mut __m128i, quantize8(x, inv, zp, lo, hi));
                ch += 8;
            }
            if ch < c {
                let n = c - ch;
                let x = act_v::<Avx2>(Avx2::load_part(s.add(ch), n), act);
                let bytes = _mm_cvtsi128_si64(quantize8(x, inv, zp, lo, hi)).to_le_bytes();
                std::ptr::copy_nonoverlapping(bytes.as_ptr(), d.add(ch), n);
            }
        }
    }
}

/// How four u8 x i8 products per i32 lane are added into an accumulator.
pub(super) trait Dot4 {
    /// `acc + sum_t a[4l + t] * w[4l + t]` in every i32 lane `l` (exact for 7-bit weights).
    unsafe fn dot(acc: __m256i, a: __m256i, w: __m256i) -> __m256i;
}

/// `vpmaddubsw` + `vpmaddwd` with ones + `vpaddd` (AVX2).
pub(super) struct Madd;

impl Dot4 for Madd {
    #[inline(always)]
    unsafe fn dot(acc: __m256i, a: __m256i, w: __m256i) -> __m256i {
        // SAFETY: only reached from `avx2` target-feature bodies.
        unsafe {
            let t = _mm256_madd_epi16(_mm256_maddubs_epi16(a, w), _mm256_set1_epi16(1));
            _mm256_add_epi32(acc, t)
        }
    }
}

/// `vpdpbusd` (AVX-VNNI).
pub(super) struct AvxVnni;

impl Dot4 for AvxVnni {
    #[inline(always)]
    unsafe fn dot(acc: __m256i, a: __m256i, w: __m256i) -> __m256i {
        // SAFETY: only reached from `avxvnni` target-feature bodies.
        unsafe { _mm256_dpbusd_avx_epi32(acc, a, w) }
    }
}

/// One `R x (8 * NV)` tile over all of `kp`: `ab` holds `R` quantised rows at stride `lda`, `wp`
/// the tile's first panel (the second is `pstride` bytes on). Writes columns `j0 .. j0 + cols`.
#[inline(always)]
unsafe fn tile<D: Dot4, const R: usize, const NV: usize>(
    ab: *const u8,
    lda: usize,
    kp: usize,
    wp: *const i8,
    pstride: usize,
    w: &QuantWeights,
    j0: usize,
    cols: usize,
    act: Act,
    c: *mut f32,
    ldc: usize,
    accumulate: bool,
) {
    // SAFETY: the caller guarantees the tile's rows and panels are in bounds and `c` holds `R`
    // rows of `j0 + cols` floats at stride `ldc`.
    unsafe {
        let mut acc = [[_mm256_setzero_si256(); NV]; R];
        for g in 0..kp / 4 {
            let mut wv = [_mm256_setzero_si256(); NV];
            for (v, wv) in wv.iter_mut().enumerate() {
                *wv = _mm256_loadu_si256(wp.add(v * pstride + g * 32) as *const __m256i);
            }
            for (r, acc) in acc.iter_mut().enumerate() {
                let q = (ab.add(r * lda + g * 4) as *const i32).read_unaligned();
                let av = _mm256_set1_epi32(q);
                for v in 0..NV {
                    acc[v] = D::dot(acc[v], av, wv[v]);
                }
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            for (v, acc) in acc.iter().enumerate() {
                let col0 = v * 8;
                if col0 >= cols {
                    break;
                }
                let j = j0 + col0;
                let y = _mm256_cvtepi32_ps(*acc);
                let nc = (cols - col0).min(8);
                epilogue::<Avx2>(y, w, j, nc, act, c.add(r * ldc + j), accumulate);
            }
        }
    }
}

/// The fused epilogue of one vector of sums (as floats) for columns `j .. j + nc` (`nc <=
/// S::LANES`): `act(fma(sum, scale, bias) [+ dst])` stored to `dst`. Shared by the 256- and
/// 512-bit bodies; the order of operations is the scalar reference's.
#[inline(always)]
pub(super) unsafe fn epilogue<S: Simd>(
    sums: S::V,
    w: &QuantWeights,
    j: usize,
    nc: usize,
    act: Act,
    dst: *mut f32,
    accumulate: bool,
) {
    // SAFETY: the caller guarantees `j + nc <= w.n` and `nc` floats behind `dst`; `scale` and
    // `bias` hold `np >= w.n` floats (full loads only when `nc == S::LANES`).
    unsafe {
        let (sp, bp) = (w.scale.as_ptr().add(j), w.bias.as_ptr().add(j));
        if nc == S::LANES {
            let mut y = S::fma(sums, S::load(sp), S::load(bp));
            if accumulate {
                y = S::add(y, S::load(dst));
            }
            S::store(dst, act_v::<S>(y, act));
        } else {
            let mut y = S::fma(sums, S::load_part(sp, nc), S::load_part(bp, nc));
            if accumulate {
                y = S::add(y, S::load_part(dst, nc));
            }
            S::store_part(dst, act_v::<S>(y, act), nc);
        }
    }
}

/// AVX2 quantised GEMM (contract of `quant::gemm_q8`).
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn gemm_q8(
    m: usize,
    a: Q8Rows<'_>,
    w: &QuantWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    // SAFETY: the caller's contract, passed on.
    unsafe { gemm_q8_with::<Madd>(m, a, w, act, c, ldc, accumulate) }
}

/// AVX-VNNI quantised GEMM (contract of `quant::gemm_q8`; the kernel table only hands it out
/// when the CPU has `avxvnni`).
#[target_feature(enable = "avx2,fma,avxvnni")]
pub(super) unsafe fn gemm_q8_vnni(
    m: usize,
    a: Q8Rows<'_>,
    w: &QuantWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    // SAFETY: the caller's contract, passed on.
    unsafe { gemm_q8_with::<AvxVnni>(m, a, w, act, c, ldc, accumulate) }
}

#[inline(always)]
unsafe fn gemm_q8_with<D: Dot4>(
    m: usize,
    a: Q8Rows<'_>,
    w: &QuantWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let mut buf = [0u8; ROW_BUF];
    let mb = w.block_rows();
    let kp = w.kp;
    let pstride = kp * QuantWeights::PANEL;
    let cp = c.as_mut_ptr();
    // SAFETY: api.rs checked `a` (m rows of k at lda; u8 rows: kp bytes readable from each)
    // and `c` (m rows of n at ldc); `mb * kp <= ROW_BUF`; panels are `np / 8` blocks of
    // `pstride` bytes and tiles stay below `np`.
    unsafe {
        let mut i0 = 0;
        while i0 < m {
            let rows = mb.min(m - i0);
            let (qa, lda) = block_rows(a, i0, rows, w, &mut buf);
            let mut j0 = 0;
            while j0 < w.n {
                let cols = (w.n - j0).min(16);
                let wp = w.panels.as_ptr().add((j0 / 8) * pstride);
                let mut r0 = 0;
                while r0 < rows {
                    let rr = (rows - r0).min(4);
                    let ab = qa.add(r0 * lda);
                    let cr = cp.add((i0 + r0) * ldc);
                    macro_rules! t {
                        ($r:literal, $nv:literal) => {
                            tile::<D, $r, $nv>(
                                ab, lda, kp, wp, pstride, w, j0, cols, act, cr, ldc, accumulate,
                            )
                        };
                    }
                    match (rr, cols > 8) {
                        (4, true) => t!(4, 2),
                        (3, true) => t!(3, 2),
                        (2, true) => t!(2, 2),
                        (1, true) => t!(1, 2),
                        (4, false) => t!(4, 1),
                        (3, false) => t!(3, 1),
                        (2, false) => t!(2, 1),
                        _ => t!(1, 1),
                    }
                    r0 += rr;
                }
                j0 += cols;
            }
            i0 += rows;
        }
    }
}

/// The quantised rows `i0 .. i0 + rows` of a GEMM's input and their stride: float rows quantised
/// into `buf` (stride `kp`), u8 rows where they are. Shared by the 256- and 512-bit bodies.
///
/// # Safety
/// `a` holds rows `i0 .. i0 + rows` (api.rs) and `rows * w.kp <= buf.len()`.
#[inline(always)]
pub(super) unsafe fn block_rows(
    a: Q8Rows<'_>,
    i0: usize,
    rows: usize,
    w: &QuantWeights,
    buf: &mut [u8; ROW_BUF],
) -> (*const u8, usize) {
    // SAFETY: the caller's contract.
    unsafe {
        match a {
            Q8Rows::F32(a, lda) => {
                quantize_rows(a.as_ptr().add(i0 * lda), lda, rows, w, buf.as_mut_ptr());
                (buf.as_ptr(), w.kp)
            }
            Q8Rows::U8(a, lda) => (a.as_ptr().add(i0 * lda), lda),
        }
    }
}
