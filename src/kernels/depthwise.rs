//! SIMD depthwise convolution shared by the AVX2 and AVX-512 sets (see
//! `Kernels::depthwise_f32` for the formula and layout).
//!
//! Loop order: output row, then one channel vector, then the output pixels of the row. Pixels
//! whose horizontal window is inside the image (the interior columns) go in register blocks of
//! 8, 4, 2 and 1 adjacent pixels: the block's accumulators stay in registers across all taps, each
//! weight vector is loaded once per block, and with kernel size and stride as constants the
//! input vectors shared by neighbouring pixels are loaded once (the old loop of one pixel
//! by up to four channel vectors loaded a weight and an input vector per FMA, and was load
//! bound: ~3-5x slower on L2-resident tensors). With stride 1 (and kernel size 3 or 5) blocks
//! that touch a border column are clipped blocks of the same widths ([`block_clip`]); with
//! stride 2 or another kernel size border columns clip the tap ranges one pixel at a time.
//! Border rows clip the vertical taps in every path. The activation runs as a second
//! pass over each finished, cache-hot output row.

use std::ops::Range;

use super::simd::{map_rows, ActMap, Simd};
use super::{conv_out_size, Act, DepthwiseWeights, Window};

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
    win: Window,
    act: Act,
    out: &mut [f32],
    ld_out: usize,
    rows: Range<usize>,
) {
    // SAFETY: forwarded contract (arguments validated by api.rs).
    unsafe {
        macro_rules! go {
            ($ks:literal, $st:literal) => {
                dw::<S, $ks, $st>(input, in_row0, h, w, ld_in, wt, win, act, out, ld_out, rows)
            };
        }
        // api.rs admits stride 1 or 2 only.
        match (wt.ksize, win.stride) {
            (3, 1) => go!(3, 1),
            (3, _) => go!(3, 2),
            (5, 1) => go!(5, 1),
            (5, _) => go!(5, 2),
            (_, 1) => go!(0, 1),
            _ => go!(0, 2),
        }
    }
}

/// Geometry shared by the pixel bodies.
struct Geo {
    w: usize,
    ld_in: usize,
    c: usize,
    ks: usize,
    /// Zero columns before column 0.
    pad_l: usize,
}

/// `n <= LANES` floats; `FULL` (a constant, so the inner loops carry no branch) says `n == LANES`.
#[inline(always)]
unsafe fn ld<S: Simd, const FULL: bool>(p: *const f32, n: usize) -> S::V {
    // SAFETY: p valid for n floats (caller).
    unsafe {
        if FULL {
            S::load(p)
        } else {
            S::load_part(p, n)
        }
    }
}

/// One border output pixel, one vector of `n` channels (`ip`, `tp` already offset to it): the
/// sum over the clipped taps `ky0..ky1 x kx0..kx1` (bias not added).
#[inline(always)]
unsafe fn pixel<S: Simd, const FULL: bool>(
    g: &Geo,
    ip: *const f32,
    tp: *const f32,
    iy0: usize,
    ix0: usize,
    (ky0, ky1): (usize, usize),
    (kx0, kx1): (usize, usize),
    n: usize,
) -> S::V {
    let mut acc = S::zero();
    // SAFETY: taps ky0..ky1, kx0..kx1 map to pixels inside the image (tap_range); channel
    // offsets stay below c; the weight block holds ks * ks rows of c floats.
    unsafe {
        for ky in ky0..ky1 {
            let irow = ip.add(((iy0 + ky - ky0) * g.w + ix0) * g.ld_in);
            let trow = tp.add((ky * g.ks + kx0) * g.c);
            for kx in 0..kx1 - kx0 {
                let x = ld::<S, FULL>(irow.add(kx * g.ld_in), n);
                acc = S::fma(x, ld::<S, FULL>(trow.add(kx * g.c), n), acc);
            }
        }
    }
    acc
}

/// `P` adjacent interior output pixels (whole horizontal window inside the image; the first
/// reads input columns from `ix0`), one vector of `n` channels, vertical taps `ky0..ky1`:
/// the sums in registers (bias not added), taps in `ky`, `kx` order per pixel.
#[inline(always)]
unsafe fn block<S: Simd, const P: usize, const KS: usize, const ST: usize, const FULL: bool>(
    g: &Geo,
    ip: *const f32,
    tp: *const f32,
    iy0: usize,
    ix0: usize,
    (ky0, ky1): (usize, usize),
    n: usize,
) -> [S::V; P] {
    let ks = if KS != 0 { KS } else { g.ks };
    let mut acc = [S::zero(); P];
    // SAFETY: rows ky0..ky1 are inside the image (tap_range); columns ix0 .. ix0 + (P - 1) *
    // ST + ks are inside (interior block, checked by the caller); channels below c.
    unsafe {
        for ky in ky0..ky1 {
            let irow = ip.add(((iy0 + ky - ky0) * g.w + ix0) * g.ld_in);
            let trow = tp.add(ky * ks * g.c);
            for kx in 0..ks {
                let wv = ld::<S, FULL>(trow.add(kx * g.c), n);
                for (p, a) in acc.iter_mut().enumerate() {
                    let x = ld::<S, FULL>(irow.add((p * ST + kx) * g.ld_in), n);
                    *a = S::fma(x, wv, *a);
                }
            }
        }
    }
    acc
}

/// `P` adjacent output pixels from column `ox` whose horizontal windows may leave the image
/// (the border columns, and rows too narrow for an interior block), with `P` independent
/// accumulators (one dependent chain of FMAs per border pixel was latency bound: 8x8 maps are
/// 75 % border with a 5x5 kernel). Per kernel row the `KS` weight vectors stay in registers and
/// the block's input columns are visited once each, left to right: a column inside the image is
/// loaded once and feeds every (pixel, tap) pair that reads it; a column outside is skipped. Per
/// pixel the taps are still summed in `ky`, `kx` order, and only taps inside the image, so the
/// same sums as [`pixel`]. Stride 1 only; `KS` is 3 or 5 (not the generic size).
#[inline(always)]
unsafe fn block_clip<S: Simd, const P: usize, const KS: usize, const FULL: bool>(
    g: &Geo,
    ip: *const f32,
    tp: *const f32,
    iy0: usize,
    ox: usize,
    (ky0, ky1): (usize, usize),
    n: usize,
) -> [S::V; P] {
    debug_assert!(KS != 0);
    // First input column of the block (negative inside the left padding).
    let c0 = ox as isize - g.pad_l as isize;
    let mut acc = [S::zero(); P];
    // SAFETY: rows ky0..ky1 are inside the image (tap_range); only columns inside the image are
    // loaded; channels below c; the weight block holds ks * ks rows of c floats.
    unsafe {
        for ky in ky0..ky1 {
            let irow = ip.add((iy0 + ky - ky0) * g.w * g.ld_in);
            let trow = tp.add(ky * KS * g.c);
            let mut wv = [S::zero(); KS];
            for (kx, v) in wv.iter_mut().enumerate() {
                *v = ld::<S, FULL>(trow.add(kx * g.c), n);
            }
            for j in 0..P - 1 + KS {
                let ix = c0 + j as isize;
                if ix < 0 || ix as usize >= g.w {
                    continue;
                }
                let x = ld::<S, FULL>(irow.add(ix as usize * g.ld_in), n);
                // Pixel p reads column j with tap kx = j - p.
                for (kx, v) in wv.iter().enumerate() {
                    if j >= kx && j - kx < P {
                        acc[j - kx] = S::fma(x, *v, acc[j - kx]);
                    }
                }
            }
        }
    }
    acc
}

/// One output row for the channel vector at `ch` (`n` lanes).
#[inline(always)]
unsafe fn row_vec<S: Simd, const KS: usize, const ST: usize, const FULL: bool>(
    g: &Geo,
    ip: *const f32,
    wt: &DepthwiseWeights,
    (ky, iy0): ((usize, usize), usize),
    (w_out, ox_lo, ox_hi): (usize, usize, usize),
    orow: *mut f32,
    ld_out: usize,
    ch: usize,
    n: usize,
) {
    let pad = g.pad_l;
    // SAFETY: see `pixel` and `block`; orow holds w_out pixels of stride ld_out, ch + n <= c.
    unsafe {
        let (ipc, tpc) = (ip.add(ch), wt.taps.as_ptr().add(ch));
        let bias = ld::<S, FULL>(wt.bias.as_ptr().add(ch), n);
        // A macro, not a closure: closures lose the caller's target features (out-of-line calls).
        macro_rules! put {
            ($ox:expr, $v:expr) => {{
                let o = orow.add($ox * ld_out + ch);
                if FULL {
                    S::store(o, S::add($v, bias))
                } else {
                    S::store_part(o, S::add($v, bias), n)
                }
            }};
        }
        let mut ox = 0;
        macro_rules! blocks {
            ($p:literal) => {
                let acc = block::<S, $p, KS, ST, FULL>(g, ipc, tpc, iy0, ox * ST - pad, ky, n);
                for (p, a) in acc.into_iter().enumerate() {
                    put!(ox + p, a);
                }
                ox += $p;
            };
        }
        if KS != 0 && ST == 1 {
            // The whole row in blocks of 8 / 4 / 2 / 1 pixels, interior or clipped (stride 2 has
            // at most one or two border pixels a side, and its clipped blocks measured slower
            // than the per-pixel loop below).
            macro_rules! any_block {
                ($p:literal) => {{
                    // A variable: with `$p` = 1 clippy reads `ox + 1 <= ox_hi` as `ox < ox_hi`.
                    let np: usize = $p;
                    if ox >= ox_lo && ox + np <= ox_hi {
                        blocks!($p);
                    } else {
                        let acc = block_clip::<S, $p, KS, FULL>(g, ipc, tpc, iy0, ox, ky, n);
                        for (p, a) in acc.into_iter().enumerate() {
                            put!(ox + p, a);
                        }
                        ox += $p;
                    }
                }};
            }
            while ox < w_out {
                match w_out - ox {
                    8.. => any_block!(8),
                    4..=7 => any_block!(4),
                    2 | 3 => any_block!(2),
                    _ => any_block!(1),
                }
            }
            return;
        }
        for ox in (0..ox_lo).chain(ox_hi..w_out) {
            let kx = tap_range(ox, ST, pad, g.ks, g.w);
            let ix0 = ox * ST + kx.0 - pad;
            put!(ox, pixel::<S, FULL>(g, ipc, tpc, iy0, ix0, ky, kx, n));
        }
        ox = ox_lo;
        while ox + 8 <= ox_hi {
            blocks!(8);
        }
        if ox + 4 <= ox_hi {
            blocks!(4);
        }
        if ox + 2 <= ox_hi {
            blocks!(2);
        }
        while ox < ox_hi {
            blocks!(1);
        }
    }
}

#[inline(always)]
unsafe fn dw<S: Simd, const KS: usize, const ST: usize>(
    input: &[f32],
    in_row0: usize,
    h: usize,
    w: usize,
    ld_in: usize,
    wt: &DepthwiseWeights,
    win: Window,
    act: Act,
    out: &mut [f32],
    ld_out: usize,
    rows: Range<usize>,
) {
    let (c, ks) = (wt.c, wt.ksize);
    debug_assert!(KS == 0 || KS == ks);
    let (pad_t, pad) = (win.pad_top, win.pad_left);
    let w_out = conv_out_size(w, ks, ST);
    let g = Geo {
        w,
        ld_in,
        c,
        ks,
        pad_l: pad,
    };
    // Interior columns: ox * ST >= pad and ox * ST - pad + ks <= w.
    let ox_lo = pad.div_ceil(ST).min(w_out);
    let ox_hi = if w + pad >= ks {
        ((w + pad - ks) / ST + 1).min(w_out)
    } else {
        0
    }
    .max(ox_lo);
    debug_assert!((ox_lo..ox_hi).all(|ox| tap_range(ox, ST, pad, ks, w) == (0, ks)));
    let (ip, op) = (input.as_ptr(), out.as_mut_ptr());
    for oy in rows.clone() {
        let ky = tap_range(oy, ST, pad_t, ks, h);
        // Rows are addressed relative to the first row `input` holds.
        let iy0 = oy * ST + ky.0 - pad_t - in_row0;
        // SAFETY: out holds rows.len() * w_out pixels (validated); vectors cover 0..c.
        unsafe {
            let orow = op.add((oy - rows.start) * w_out * ld_out);
            let mut ch = 0;
            while ch < c {
                let n = (c - ch).min(S::LANES);
                let (y, x) = ((ky, iy0), (w_out, ox_lo, ox_hi));
                if n == S::LANES {
                    row_vec::<S, KS, ST, true>(&g, ip, wt, y, x, orow, ld_out, ch, n);
                } else {
                    row_vec::<S, KS, ST, false>(&g, ip, wt, y, x, orow, ld_out, ch, n);
                }
                ch += n;
            }
            if act != Act::None {
                map_rows::<S>(orow, ld_out, orow, ld_out, w_out, c, &ActMap(act));
            }
        }
    }
}
