//! SIMD direct dense 3x3 convolution for few input channels (the stems: RGB in, 16 or 32 out,
//! stride 2), shared by the AVX2 and AVX-512 sets; see `Kernels::conv3x3_f32` for the formula.
//!
//! With `cin <= MAX_CIN` an im2col row is only `9 * cin <= 36` floats, so im2col + GEMM spends
//! more time writing and re-reading the patch matrix than multiplying. Here each output pixel
//! accumulates `9 * cin` broadcast-input x weight-vector FMAs straight from the input, for `P`
//! neighbouring pixels at once (independent accumulator chains hide the FMA latency), in column
//! blocks of up to four vectors of output channels. Pixels whose window leaves the image (the
//! borders) run one at a time with clipped tap ranges. Bias and activation are applied in
//! registers before the single store.
//!
//! Weights are the GEMM layout of [`Conv3x3Weights`]: row `(ky * 3 + kx) * cin + ci` of `ldb`
//! floats (padded with zeros to a multiple of 16 columns, so full vector loads are in bounds).

use std::ops::Range;

use super::depthwise::tap_range;
use super::simd::{act_v, load_n, store_n, Simd};
use super::{conv_out_size, Act, Conv3x3Weights, Window};

/// Largest input channel count sent to the direct kernel.
pub(super) const MAX_CIN: usize = 4;

/// Geometry shared by the tiles.
struct Geo {
    w: usize,
    ld_in: usize,
    cin: usize,
    stride: usize,
    /// Zero columns before column 0 (0 or 1).
    pad_l: usize,
    ldb: usize,
    ld_out: usize,
}

/// `P` output pixels `stride` apart in the input, vectors `U` of the column block whose weights
/// start at `wp`; taps `ky0..ky1` x `kx0..kx1`, the first tap of pixel 0 at input `(iy0, ix0)`.
// Index loops over the constant tile shape unroll fully and keep the accumulators in registers.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
unsafe fn tile<S: Simd, const U: usize, const P: usize>(
    g: &Geo,
    ip: *const f32,
    wp: *const f32,
    bias: &[S::V; U],
    (iy0, ix0): (usize, usize),
    (ky0, ky1): (usize, usize),
    (kx0, kx1): (usize, usize),
    op: *mut f32,
    n_last: usize,
    act: Act,
) {
    // SAFETY: the caller's tap ranges keep every input read inside the image; weight rows
    // (ky * 3 + kx) * cin + ci < 9 * cin hold ldb >= U * LANES floats from wp; op holds P
    // pixels of stride ld_out with the block's columns.
    unsafe {
        let mut acc = [*bias; P];
        for ky in ky0..ky1 {
            let irow = ip.add(((iy0 + ky - ky0) * g.w + ix0) * g.ld_in);
            for kx in kx0..kx1 {
                let ipx = irow.add((kx - kx0) * g.ld_in);
                for ci in 0..g.cin {
                    let wr = wp.add(((ky * 3 + kx) * g.cin + ci) * g.ldb);
                    let mut wv = [S::zero(); U];
                    for u in 0..U {
                        wv[u] = S::load(wr.add(u * S::LANES));
                    }
                    for p in 0..P {
                        let xv = S::splat(*ipx.add(p * g.stride * g.ld_in + ci));
                        for u in 0..U {
                            acc[p][u] = S::fma(xv, wv[u], acc[p][u]);
                        }
                    }
                }
            }
        }
        for p in 0..P {
            let o = op.add(p * g.ld_out);
            for u in 0..U {
                let n = if u + 1 == U { n_last } else { S::LANES };
                store_n::<S>(o.add(u * S::LANES), act_v::<S>(acc[p][u], act), n);
            }
        }
    }
}

/// One output row, one column block of `U` vectors starting at column `col`.
#[inline(always)]
unsafe fn row_block<S: Simd, const U: usize, const P: usize>(
    g: &Geo,
    input: *const f32,
    wt: &Conv3x3Weights,
    w_out: usize,
    iy0: usize,
    ky: (usize, usize),
    orow: *mut f32,
    col: usize,
    act: Act,
) {
    let cols = (wt.cout - col).min(U * S::LANES);
    let n_last = cols - (U - 1) * S::LANES;
    // SAFETY: bias is padded to ldb >= col + U * LANES; see `tile` for the rest.
    unsafe {
        let wp = wt.packed.w.as_ptr().add(col);
        let mut bias = [S::zero(); U];
        for (u, b) in bias.iter_mut().enumerate() {
            *b = load_n::<S>(wt.packed.bias.as_ptr().add(col + u * S::LANES), S::LANES);
        }
        let ip = input;
        let mut ox = 0;
        while ox < w_out {
            let kx = tap_range(ox, g.stride, g.pad_l, 3, g.w);
            let ix0 = ox * g.stride + kx.0 - g.pad_l;
            let o = orow.add(ox * g.ld_out + col);
            // The tile's last pixel reads columns up to (ox + P - 1) * s - pad_l + 2.
            let tile_inside =
                kx == (0, 3) && ox + P <= w_out && (ox + P - 1) * g.stride + 3 <= g.w + g.pad_l;
            if tile_inside {
                tile::<S, U, P>(g, ip, wp, &bias, (iy0, ix0), ky, kx, o, n_last, act);
                ox += P;
            } else {
                tile::<S, U, 1>(g, ip, wp, &bias, (iy0, ix0), ky, kx, o, n_last, act);
                ox += 1;
            }
        }
    }
}

/// Direct 3x3 convolution for `wt.cin <= MAX_CIN`; same contract as the table entry.
#[inline(always)]
pub(super) unsafe fn conv3x3_direct<S: Simd>(
    input: &[f32],
    h: usize,
    w: usize,
    ld_in: usize,
    wt: &Conv3x3Weights,
    win: Window,
    act: Act,
    out: &mut [f32],
    ld_out: usize,
    rows: Range<usize>,
) {
    let stride = win.stride;
    let w_out = conv_out_size(w, 3, stride);
    let g = Geo {
        w,
        ld_in,
        cin: wt.cin,
        stride,
        pad_l: win.pad_left,
        ldb: wt.packed.ldb,
        ld_out,
    };
    let block = 4 * S::LANES;
    for oy in rows.clone() {
        let ky = tap_range(oy, stride, win.pad_top, 3, h);
        let iy0 = oy * stride + ky.0 - win.pad_top;
        // SAFETY: out holds rows.len() * w_out pixels of stride ld_out >= cout (validated);
        // column blocks cover 0..cout.
        unsafe {
            let orow = out.as_mut_ptr().add((oy - rows.start) * w_out * ld_out);
            let ip = input.as_ptr();
            let mut col = 0;
            while col < wt.cout {
                let a = (ip, wt, w_out, iy0, ky, orow, col, act);
                match (wt.cout - col).div_ceil(S::LANES) {
                    1 => row_block::<S, 1, 8>(&g, a.0, a.1, a.2, a.3, a.4, a.5, a.6, a.7),
                    2 => row_block::<S, 2, 4>(&g, a.0, a.1, a.2, a.3, a.4, a.5, a.6, a.7),
                    3 => row_block::<S, 3, 2>(&g, a.0, a.1, a.2, a.3, a.4, a.5, a.6, a.7),
                    _ => row_block::<S, 4, 2>(&g, a.0, a.1, a.2, a.3, a.4, a.5, a.6, a.7),
                }
                col += block;
            }
        }
    }
}
