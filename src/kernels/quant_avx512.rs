//! AVX-512 VNNI body of the quantised GEMM ([`super::quant`]): input rows quantised as in the
//! 256-bit bodies (the same stack block), then `R x 64` register tiles (`R <= 4` rows, four
//! 16-column vectors, up to 16 accumulators of the 32 registers) of `vpdpbusd` on 512 bits: each
//! i32 lane adds the four u8 x i8 products of its column in one instruction. The same integer
//! sums as every other set (7-bit weights: no intermediate can saturate), so the same bits.
//!
//! The weights keep the 8-column panel layout of [`QuantWeights`]: a 16-column vector is the same
//! 4-byte group of two neighbouring panels, the second loaded into the upper 256 bits. A last
//! panel without a neighbour leaves the upper half zero, and the epilogue masks it away.

use std::arch::x86_64::*;

use super::avx512::Avx512;
use super::quant::{Q8Rows, QuantWeights, ROW_BUF};
use super::quant_avx2::{block_rows, epilogue};
use super::Act;

/// One `R x (16 * NV)` tile over all of `kp`: `ab` holds `R` quantised rows at stride `lda`, `wp`
/// the tile's first 8-column panel (the next ones `pstride` bytes apart, `panels` of them
/// exist from `wp` on). Writes columns `j0 .. j0 + cols`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn tile<const R: usize, const NV: usize>(
    ab: *const u8,
    lda: usize,
    kp: usize,
    wp: *const i8,
    pstride: usize,
    panels: usize,
    w: &QuantWeights,
    j0: usize,
    cols: usize,
    act: Act,
    c: *mut f32,
    ldc: usize,
    accumulate: bool,
) {
    // SAFETY: the caller guarantees the tile's rows are in bounds, `panels` panels of `pstride`
    // bytes from `wp` on, and `c` holds `R` rows of `j0 + cols` floats at stride `ldc`.
    unsafe {
        let mut acc = [[_mm512_setzero_si512(); NV]; R];
        for g in 0..kp / 4 {
            let mut wv = [_mm512_setzero_si512(); NV];
            for (v, wv) in wv.iter_mut().enumerate() {
                let lo = _mm256_loadu_si256(wp.add(2 * v * pstride + g * 32) as *const __m256i);
                *wv = if 2 * v + 1 < panels {
                    let hi = _mm256_loadu_si256(
                        wp.add((2 * v + 1) * pstride + g * 32) as *const __m256i
                    );
                    _mm512_inserti64x4::<1>(_mm512_castsi256_si512(lo), hi)
                } else {
                    _mm512_zextsi256_si512(lo)
                };
            }
            for (r, acc) in acc.iter_mut().enumerate() {
                let q = (ab.add(r * lda + g * 4) as *const i32).read_unaligned();
                let av = _mm512_set1_epi32(q);
                for v in 0..NV {
                    acc[v] = _mm512_dpbusd_epi32(acc[v], av, wv[v]);
                }
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            for (v, acc) in acc.iter().enumerate() {
                let col0 = v * 16;
                if col0 >= cols {
                    break;
                }
                let j = j0 + col0;
                let y = _mm512_cvtepi32_ps(*acc);
                let nc = (cols - col0).min(16);
                epilogue::<Avx512>(y, w, j, nc, act, c.add(r * ldc + j), accumulate);
            }
        }
    }
}

/// AVX-512 VNNI quantised GEMM (contract of `quant::gemm_q8`; the kernel table only hands it
/// out when the CPU has `avx512f` and `avx512vnni`).
#[target_feature(enable = "avx512f,avx512vnni,avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn gemm_q8(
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
    let npanels = w.np / QuantWeights::PANEL;
    let cp = c.as_mut_ptr();
    // SAFETY: api.rs checked `a` (m rows of k at lda) and `c` (m rows of n at ldc); `mb * kp <=
    // ROW_BUF`; a tile at column `j0` reads panels `j0 / 8 ..` up to `npanels`, no further.
    unsafe {
        let mut i0 = 0;
        while i0 < m {
            let rows = mb.min(m - i0);
            let (qa, lda) = block_rows(a, i0, rows, w, &mut buf);
            let mut j0 = 0;
            while j0 < w.n {
                let cols = (w.n - j0).min(64);
                let p0 = j0 / QuantWeights::PANEL;
                let wp = w.panels.as_ptr().add(p0 * pstride);
                let panels = npanels - p0;
                let mut r0 = 0;
                while r0 < rows {
                    let rr = (rows - r0).min(4);
                    let ab = qa.add(r0 * lda);
                    let cr = cp.add((i0 + r0) * ldc);
                    macro_rules! t {
                        ($r:literal, $nv:literal) => {
                            tile::<$r, $nv>(
                                ab, lda, kp, wp, pstride, panels, w, j0, cols, act, cr, ldc,
                                accumulate,
                            )
                        };
                    }
                    macro_rules! by_rows {
                        ($nv:literal) => {
                            match rr {
                                4 => t!(4, $nv),
                                3 => t!(3, $nv),
                                2 => t!(2, $nv),
                                _ => t!(1, $nv),
                            }
                        };
                    }
                    match cols.div_ceil(16) {
                        4 => by_rows!(4),
                        3 => by_rows!(3),
                        2 => by_rows!(2),
                        _ => by_rows!(1),
                    }
                    r0 += rr;
                }
                j0 += cols;
            }
            i0 += rows;
        }
    }
}
