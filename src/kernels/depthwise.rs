//! SIMD depthwise convolution shared by the AVX2 and AVX-512 sets (see
//! `Kernels::depthwise_f32` for the formula and layout).
//!
//! Loop order: output row, then a block of up to four channel vectors, then the output pixels
//! of the row. A block's `ksize^2` weight vectors stay in L1 while the row is swept (looping
//! pixels outside channels would reload all weights, 67 KB for 672 channels at 5x5, per pixel).
//! Pixels whose whole window is inside the image take a path with the kernel size as a
//! constant (fully unrolled taps); border pixels clip the tap ranges. The activation runs as a
//! second pass over each finished, cache-hot output row.

use std::ops::Range;

use super::simd::{load_n, map_rows, store_n, ActMap, Simd};
use super::{conv_out_size, Act, DepthwiseWeights};

/// Taps `t` in `0..ks` with `0 <= o * stride + t - pad < size`, as `(lo, hi)`.
#[inline(always)]
pub(super) fn tap_range(
    o: usize,
    stride: usize,
    pad: usize,
    ks: usize,
    size: usize,
) -> (usize, usize) {
    let base = o * stride;
    let lo = pad.saturating_sub(base);
    let hi = (size + pad).saturating_sub(base).min(ks);
    (lo, hi.max(lo))
}

/// Entry: dispatch the kernel size to a monomorphised body (0 = generic size).
#[inline(always)]
pub(super) unsafe fn depthwise<S: Simd>(
    input: &[f32],
    in_row0: usize,
    h: usize,
    w: usize,
    ld_in: usize,
    wt: &DepthwiseWeights,
    stride: usize,
    act: Act,
    out: &mut [f32],
    ld_out: usize,
    rows: Range<usize>,
) {
    // SAFETY: forwarded contract (arguments validated by api.rs).
    unsafe {
        match wt.ksize {
            3 => dw::<S, 3>(
                input, in_row0, h, w, ld_in, wt, stride, act, out, ld_out, rows,
            ),
            5 => dw::<S, 5>(
                input, in_row0, h, w, ld_in, wt, stride, act, out, ld_out, rows,
            ),
            _ => dw::<S, 0>(
                input, in_row0, h, w, ld_in, wt, stride, act, out, ld_out, rows,
            ),
        }
    }
}

/// Geometry shared by the pixel bodies.
struct Geo {
    w: usize,
    ld_in: usize,
    c: usize,
    ks: usize,
}

/// One output pixel, `U` vectors of channels from `ch` (the last holding `n_last` lanes):
/// returns the accumulated sums (bias not added).
#[inline(always)]
unsafe fn pixel<S: Simd, const U: usize, const KS: usize>(
    g: &Geo,
    ip: *const f32,
    tp: *const f32,
    iy0: usize,
    ix0: usize,
    (ky0, ky1): (usize, usize),
    (kx0, kx1): (usize, usize),
    n_last: usize,
) -> [S::V; U] {
    let mut acc = [S::zero(); U];
    let n_of = |u: usize| if u + 1 == U { n_last } else { S::LANES };
    // SAFETY: taps ky0..ky1, kx0..kx1 map to pixels inside the image (tap_range); channel
    // offsets stay below c; the weight block holds ks * ks rows of c floats.
    unsafe {
        if KS != 0 && ky0 == 0 && kx0 == 0 && ky1 == KS && kx1 == KS {
            // Two accumulator chains (even / odd taps) hide the FMA latency when U is small
            // (16 channels at AVX-512 width: one vector per pixel).
            let mut odd = [S::zero(); U];
            for ky in 0..KS {
                let irow = ip.add(((iy0 + ky) * g.w + ix0) * g.ld_in);
                let trow = tp.add(ky * KS * g.c);
                for kx in 0..KS {
                    let (ipx, tpx) = (irow.add(kx * g.ld_in), trow.add(kx * g.c));
                    // KS = 5 keeps one chain: its 25 taps already overlap, and unrolling two
                    // chains of them spills (measured slower).
                    let chain = if KS != 3 || (ky * KS + kx).is_multiple_of(2) {
                        &mut acc
                    } else {
                        &mut odd
                    };
                    for (u, a) in chain.iter_mut().enumerate() {
                        let off = u * S::LANES;
                        *a = S::fma(
                            load_n::<S>(ipx.add(off), n_of(u)),
                            load_n::<S>(tpx.add(off), n_of(u)),
                            *a,
                        );
                    }
                }
            }
            for (a, o) in acc.iter_mut().zip(odd) {
                *a = S::add(*a, o);
            }
        } else {
            for ky in ky0..ky1 {
                let irow = ip.add(((iy0 + ky - ky0) * g.w + ix0) * g.ld_in);
                let trow = tp.add((ky * g.ks + kx0) * g.c);
                for kx in 0..kx1 - kx0 {
                    let (ipx, tpx) = (irow.add(kx * g.ld_in), trow.add(kx * g.c));
                    for (u, a) in acc.iter_mut().enumerate() {
                        let off = u * S::LANES;
                        *a = S::fma(
                            load_n::<S>(ipx.add(off), n_of(u)),
                            load_n::<S>(tpx.add(off), n_of(u)),
                            *a,
                        );
                    }
                }
            }
        }
    }
    acc
}

/// One output row for the channel block `ch..ch + (U - 1) * LANES + n_last`.
#[inline(always)]
unsafe fn row_block<S: Simd, const U: usize, const KS: usize>(
    g: &Geo,
    ip: *const f32,
    wt: &DepthwiseWeights,
    stride: usize,
    w_out: usize,
    ky: (usize, usize),
    iy0: usize,
    orow: *mut f32,
    ld_out: usize,
    ch: usize,
    n_last: usize,
) {
    let pad = g.ks / 2;
    // SAFETY: see `pixel`; orow holds w_out pixels of stride ld_out.
    unsafe {
        let (ipc, tpc, bpc) = (
            ip.add(ch),
            wt.taps.as_ptr().add(ch),
            wt.bias.as_ptr().add(ch),
        );
        let mut bias = [S::zero(); U];
        for (u, b) in bias.iter_mut().enumerate() {
            let n = if u + 1 == U { n_last } else { S::LANES };
            *b = load_n::<S>(bpc.add(u * S::LANES), n);
        }
        for ox in 0..w_out {
            let kx = tap_range(ox, stride, pad, g.ks, g.w);
            let ix0 = ox * stride + kx.0 - pad;
            let acc = pixel::<S, U, KS>(g, ipc, tpc, iy0, ix0, ky, kx, n_last);
            let o = orow.add(ox * ld_out + ch);
            for u in 0..U {
                let n = if u + 1 == U { n_last } else { S::LANES };
                store_n::<S>(o.add(u * S::LANES), S::add(acc[u], bias[u]), n);
            }
        }
    }
}

#[inline(always)]
unsafe fn dw<S: Simd, const KS: usize>(
    input: &[f32],
    in_row0: usize,
    h: usize,
    w: usize,
    ld_in: usize,
    wt: &DepthwiseWeights,
    stride: usize,
    act: Act,
    out: &mut [f32],
    ld_out: usize,
    rows: Range<usize>,
) {
    let (c, ks) = (wt.c, wt.ksize);
    let pad = ks / 2;
    let w_out = conv_out_size(w, ks, stride);
    let g = Geo { w, ld_in, c, ks };
    let (ip, op) = (input.as_ptr(), out.as_mut_ptr());
    for oy in rows.clone() {
        let ky = tap_range(oy, stride, pad, ks, h);
        // Rows are addressed relative to the first row `input` holds.
        let iy0 = oy * stride + ky.0 - pad - in_row0;
        // SAFETY: out holds rows.len() * w_out pixels (validated); blocks cover 0..c.
        unsafe {
            let orow = op.add((oy - rows.start) * w_out * ld_out);
            let mut ch = 0;
            while ch + 4 * S::LANES <= c {
                row_block::<S, 4, KS>(
                    &g,
                    ip,
                    wt,
                    stride,
                    w_out,
                    ky,
                    iy0,
                    orow,
                    ld_out,
                    ch,
                    S::LANES,
                );
                ch += 4 * S::LANES;
            }
            let rest = c - ch;
            let u = rest.div_ceil(S::LANES);
            let n_last = rest.wrapping_sub(u.saturating_sub(1) * S::LANES);
            macro_rules! block {
                ($u:literal) => {
                    row_block::<S, $u, KS>(
                        &g, ip, wt, stride, w_out, ky, iy0, orow, ld_out, ch, n_last,
                    )
                };
            }
            match u {
                0 => {}
                1 => block!(1),
                2 => block!(2),
                3 => block!(3),
                _ => block!(4),
            }
            if act != Act::None {
                map_rows::<S>(orow, ld_out, orow, ld_out, w_out, c, &ActMap(act));
            }
        }
    }
}
