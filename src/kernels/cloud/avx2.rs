//! AVX2 bodies of the ground-plane kernels: full vector blocks here, tails in the scalar code.
//! Same bits as the scalar reference (no FMA: multiplies and adds in the scalar order).
//! Callers (the `CloudKernels` methods) have checked every length; each function requires
//! AVX2 and FMA (the `Isa::Avx2` check).

use std::arch::x86_64::*;

use super::{scalar, PlaneLabelParams};

/// Plane labels of one row, 16 pixels per step.
///
/// # Safety
/// AVX2 required; `col_term.len() >= depth.len()` and `labels.len() >= depth.len()`.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn plane_labels(
    depth: &[u16],
    col_term: &[f32],
    p: PlaneLabelParams,
    labels: &mut [u8],
) -> (usize, usize) {
    let n = depth.len();
    let body = n / 16 * 16;
    let scale = _mm256_set1_ps(p.scale_m);
    let row_term = _mm256_set1_ps(p.row_term);
    let d = _mm256_set1_ps(p.d);
    let t0 = _mm256_set1_ps(p.threshold_m);
    let t1 = _mm256_set1_ps(p.threshold_per_m);
    let abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
    let two = _mm256_set1_epi32(2);
    let zero = _mm256_setzero_si256();
    // Per-lane counts (each lane sees at most n / 8 pixels: no overflow).
    let mut on_acc = _mm256_setzero_si256();
    let mut nd_acc = _mm256_setzero_si256();
    let label8 = |raw: __m256i, col: *const f32| -> __m256i {
        let missing = _mm256_cmpeq_epi32(raw, zero);
        let z = _mm256_mul_ps(_mm256_cvtepi32_ps(raw), scale);
        let c = _mm256_loadu_ps(col);
        let h = _mm256_add_ps(_mm256_mul_ps(z, _mm256_add_ps(c, row_term)), d);
        let thr = _mm256_add_ps(t0, _mm256_mul_ps(t1, z));
        let on = _mm256_cmp_ps::<_CMP_LT_OQ>(_mm256_and_ps(h, abs_mask), thr);
        // 2 + (-1 on the plane) = 1; then 0 where the depth is missing.
        _mm256_andnot_si256(missing, _mm256_add_epi32(two, _mm256_castps_si256(on)))
    };
    let one = _mm256_set1_epi32(1);
    let mut i = 0;
    while i < body {
        // SAFETY: i + 16 <= n; depth, col_term and labels hold at least n entries.
        let raw = _mm256_loadu_si256(depth.as_ptr().add(i) as *const __m256i);
        let lo = _mm256_cvtepu16_epi32(_mm256_castsi256_si128(raw));
        let hi = _mm256_cvtepu16_epi32(_mm256_extracti128_si256::<1>(raw));
        let la = label8(lo, col_term.as_ptr().add(i));
        let lb = label8(hi, col_term.as_ptr().add(i + 8));
        on_acc = _mm256_sub_epi32(on_acc, _mm256_cmpeq_epi32(la, one));
        on_acc = _mm256_sub_epi32(on_acc, _mm256_cmpeq_epi32(lb, one));
        nd_acc = _mm256_sub_epi32(nd_acc, _mm256_cmpeq_epi32(lo, zero));
        nd_acc = _mm256_sub_epi32(nd_acc, _mm256_cmpeq_epi32(hi, zero));
        // packs interleaves the 128-bit lanes: [a0-3, b0-3 | a4-7, b4-7]; restore the order.
        let p16 = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packs_epi32(la, lb));
        let p8 = _mm_packus_epi16(
            _mm256_castsi256_si128(p16),
            _mm256_extracti128_si256::<1>(p16),
        );
        _mm_storeu_si128(labels.as_mut_ptr().add(i) as *mut __m128i, p8);
        i += 16;
    }
    let sum = |v: __m256i| -> usize {
        let mut a = [0u32; 8];
        // SAFETY: `a` holds 8 u32, one 256-bit store.
        _mm256_storeu_si256(a.as_mut_ptr() as *mut __m256i, v);
        a.iter().map(|&x| x as usize).sum()
    };
    let (on_t, nd_t) =
        scalar::plane_labels(&depth[body..], &col_term[body..n], p, &mut labels[body..n]);
    (sum(on_acc) + on_t, sum(nd_acc) + nd_t)
}

/// RGB8 masking, 16 pixels (48 bytes) per step.
///
/// # Safety
/// AVX2 required; `color` and `out` hold `3 * labels.len()` bytes.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn mask(color: &[u8], labels: &[u8], keep: u8, out: &mut [u8]) {
    let n = labels.len();
    let body = n / 16 * 16;
    let key = _mm_set1_epi8(keep as i8);
    // Byte j of the 48 output bytes takes the mask of pixel j / 3.
    let spread01 = _mm256_setr_epi8(
        0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4, 5, 5, 5, 6, 6, 6, 7, 7, 7, 8, 8, 8, 9, 9, 9,
        10, 10,
    );
    let spread2 = _mm_setr_epi8(
        10, 11, 11, 11, 12, 12, 12, 13, 13, 13, 14, 14, 14, 15, 15, 15,
    );
    let mut i = 0;
    while i < body {
        // SAFETY: i + 16 <= n labels; 3 * (i + 16) <= color.len() and out.len().
        let m = _mm_cmpeq_epi8(
            _mm_loadu_si128(labels.as_ptr().add(i) as *const __m128i),
            key,
        );
        let m01 = _mm256_shuffle_epi8(_mm256_broadcastsi128_si256(m), spread01);
        let m2 = _mm_shuffle_epi8(m, spread2);
        let c = color.as_ptr().add(3 * i);
        let o = out.as_mut_ptr().add(3 * i);
        let c01 = _mm256_loadu_si256(c as *const __m256i);
        let c2 = _mm_loadu_si128(c.add(32) as *const __m128i);
        _mm256_storeu_si256(o as *mut __m256i, _mm256_and_si256(c01, m01));
        _mm_storeu_si128(o.add(32) as *mut __m128i, _mm_and_si128(c2, m2));
        i += 16;
    }
    scalar::mask(
        &color[3 * body..],
        &labels[body..],
        keep,
        &mut out[3 * body..],
    );
}

/// Weighted sum of u8 rows, 16 columns per step, every tap summed in registers.
///
/// # Safety
/// AVX2 required; `src` holds `(weights.len() - 1) * stride + cols` bytes (when there are
/// weights), `out` at least `cols` floats, `stride >= cols`.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn rows(src: &[u8], stride: usize, cols: usize, weights: &[f32], out: &mut [f32]) {
    if weights.is_empty() {
        // No rows at all: `src` may be empty.
        out[..cols].fill(0.0);
        return;
    }
    let body = cols / 16 * 16;
    let mut i = 0;
    while i < body {
        // `0.0 + w0 * v0` is `w0 * v0` bit for bit (products are >= +0): start from zero anyway,
        // as the scalar code does.
        let mut a0 = _mm256_setzero_ps();
        let mut a1 = _mm256_setzero_ps();
        for (k, &w) in weights.iter().enumerate() {
            // SAFETY: k * stride + i + 16 <= (len - 1) * stride + cols <= src.len().
            let b = _mm_loadu_si128(src.as_ptr().add(k * stride + i) as *const __m128i);
            let v0 = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(b));
            let v1 = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_srli_si128::<8>(b)));
            let wv = _mm256_set1_ps(w);
            a0 = _mm256_add_ps(a0, _mm256_mul_ps(wv, v0));
            a1 = _mm256_add_ps(a1, _mm256_mul_ps(wv, v1));
        }
        // SAFETY: i + 16 <= cols <= out.len().
        _mm256_storeu_ps(out.as_mut_ptr().add(i), a0);
        _mm256_storeu_ps(out.as_mut_ptr().add(i + 8), a1);
        i += 16;
    }
    if body < cols {
        scalar::rows(&src[body..], stride, cols - body, weights, &mut out[body..]);
    }
}

/// Horizontal pass, one output pixel per step: its three channels in one 128-bit register (the
/// fourth lane, the next pixel's red, is summed and dropped).
///
/// # Safety
/// AVX2 required; `row.len() >= 3 * src_w`, `weights.len() >= start.len() * taps`,
/// `out.len() >= 3 * start.len()`.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn resample(
    row: &[f32],
    src_w: usize,
    start: &[u32],
    weights: &[f32],
    taps: usize,
    out: &mut [u8],
) {
    let lo = _mm_setzero_ps();
    let hi = _mm_set1_ps(255.0);
    let half = _mm_set1_ps(0.5);
    for (x, &s) in start.iter().enumerate() {
        let s = s as usize;
        let w = &weights[x * taps..(x + 1) * taps];
        // The 4-float load of the last tap reads one float past its pixel: it must be in `row`.
        if s + taps > src_w || (s + taps) * 3 + 1 > row.len() {
            let px = scalar::resample_pixel(row, src_w, s, w);
            out[3 * x..3 * x + 3].copy_from_slice(&px);
            continue;
        }
        let mut acc = half;
        for (k, &wk) in w.iter().enumerate() {
            // SAFETY: (s + k) * 3 + 4 <= (s + taps) * 3 + 1 <= row.len().
            let v = _mm_loadu_ps(row.as_ptr().add((s + k) * 3));
            acc = _mm_add_ps(acc, _mm_mul_ps(_mm_set1_ps(wk), v));
        }
        let q = _mm_cvttps_epi32(_mm_min_ps(_mm_max_ps(acc, lo), hi));
        let b = _mm_packus_epi16(_mm_packus_epi32(q, q), q);
        let px = (_mm_cvtsi128_si32(b) as u32).to_le_bytes();
        out[3 * x..3 * x + 3].copy_from_slice(&px[..3]);
    }
}
