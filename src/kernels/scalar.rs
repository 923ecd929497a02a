//! Scalar reference kernels: plain loops in the order the formulas in `api.rs` state them.
//! They are the ground truth the SIMD bodies are tested against, and the `scalar` kernel set.
//!
//! Arguments are validated by the `Kernels` methods; indexing here is bounds-checked anyway, so
//! these functions are safe (declared `unsafe fn` only to share the table's pointer types).
//! `#[inline]` pieces (`bilinear_index`, the im2col row builder) are reused by the SIMD bodies.

pub(super) use super::quant::{gemm_q8, quantize_act_rows};
use std::ops::Range;

use super::{conv_out_size, Act, Conv3x3Weights, DepthwiseWeights, PackedWeights, Window};

const P: usize = PackedWeights::PANEL;

/// Reference GEMM, one 16-column panel at a time, `kk` ascending, bias added last.
pub(super) unsafe fn gemm(
    m: usize,
    a: &[f32],
    lda: usize,
    w: &PackedWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
) {
    // SAFETY: same contract.
    unsafe { gemm_into(m, a, lda, w, act, c, ldc, false) }
}

/// Reference accumulating GEMM: `c = act(c + a * W + bias)`.
pub(super) unsafe fn gemm_acc(
    m: usize,
    a: &[f32],
    lda: usize,
    w: &PackedWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
) {
    // SAFETY: same contract.
    unsafe { gemm_into(m, a, lda, w, act, c, ldc, true) }
}

/// The reference GEMM body; `accumulate` adds the old `c` before the bias.
pub(super) unsafe fn gemm_into(
    m: usize,
    a: &[f32],
    lda: usize,
    w: &PackedWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let (k, ldb) = (w.k, w.ldb);
    for pj in 0..w.n_panels() {
        let cols = (w.n - pj * P).min(P);
        for p in 0..m {
            let row = &a[p * lda..p * lda + k];
            let mut acc = [0.0f32; P];
            for (kk, &av) in row.iter().enumerate() {
                let b = &w.w[kk * ldb + pj * P..kk * ldb + pj * P + P];
                for (s, &bv) in acc.iter_mut().zip(b) {
                    *s += av * bv;
                }
            }
            let out = &mut c[p * ldc + pj * P..p * ldc + pj * P + cols];
            for (j, o) in out.iter_mut().enumerate() {
                let old = if accumulate { *o } else { 0.0 };
                *o = act.apply(old + acc[j] + w.bias[pj * P + j]);
            }
        }
    }
}

/// Reference depthwise convolution (taps in `ky`, `kx` order, bias added last).
pub(super) unsafe fn depthwise(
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
    let (c, ks, stride) = (wt.c, wt.ksize, win.stride);
    let w_out = conv_out_size(w, ks, stride);
    for oy in rows.clone() {
        for ox in 0..w_out {
            let o = ((oy - rows.start) * w_out + ox) * ld_out;
            for ch in 0..c {
                let mut s = 0.0f32;
                for ky in 0..ks {
                    let iy = (oy * stride + ky) as isize - win.pad_top as isize;
                    if iy < 0 || iy >= h as isize {
                        continue;
                    }
                    for kx in 0..ks {
                        let ix = (ox * stride + kx) as isize - win.pad_left as isize;
                        if ix < 0 || ix >= w as isize {
                            continue;
                        }
                        let i = ((iy as usize - in_row0) * w + ix as usize) * ld_in + ch;
                        s += input[i] * wt.taps[(ky * ks + kx) * c + ch];
                    }
                }
                out[o + ch] = act.apply(s + wt.bias[ch]);
            }
        }
    }
}

/// Fill one im2col row for output pixel `(oy, ox)`: `dst[(ky * 3 + kx) * cin + ci]`, zeros
/// outside the image. `dst.len() == 9 * cin`.
#[inline]
pub(super) fn im2col_row(
    input: &[f32],
    h: usize,
    w: usize,
    cin: usize,
    ld_in: usize,
    win: Window,
    oy: usize,
    ox: usize,
    dst: &mut [f32],
) {
    let ix0 = (ox * win.stride) as isize - win.pad_left as isize;
    for ky in 0..3 {
        let iy = (oy * win.stride + ky) as isize - win.pad_top as isize;
        let drow = &mut dst[ky * 3 * cin..(ky + 1) * 3 * cin];
        if iy < 0 || iy >= h as isize {
            drow.fill(0.0);
            continue;
        }
        let base = iy as usize * w;
        if ld_in == cin && ix0 >= 0 && ix0 + 2 < w as isize {
            // Interior of a dense input: the three taps of this row are contiguous.
            let i = (base + ix0 as usize) * cin;
            if cin == 3 {
                // The RGB stem: a constant-length copy, not a memcpy call.
                drow[..9].copy_from_slice(&input[i..i + 9]);
            } else {
                drow.copy_from_slice(&input[i..i + 3 * cin]);
            }
            continue;
        }
        for kx in 0..3 {
            let ix = ix0 + kx as isize;
            let d = &mut drow[kx * cin..(kx + 1) * cin];
            if ix < 0 || ix >= w as isize {
                d.fill(0.0);
            } else {
                let i = (base + ix as usize) * ld_in;
                d.copy_from_slice(&input[i..i + cin]);
            }
        }
    }
}

/// im2col over chunks of `CHUNK_PIXELS` output pixels, then GEMM with `gemm_fn`.
#[inline(always)]
pub(super) unsafe fn conv3x3_with(
    gemm_fn: super::GemmFn,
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
    scratch: &mut [f32],
) {
    let w_out = conv_out_size(w, 3, win.stride);
    let k = 9 * wt.cin;
    let total = rows.len() * w_out;
    let mut q0 = 0;
    while q0 < total {
        let n = (total - q0).min(Conv3x3Weights::CHUNK_PIXELS);
        for q in 0..n {
            let (oy, ox) = (rows.start + (q0 + q) / w_out, (q0 + q) % w_out);
            im2col_row(
                input,
                h,
                w,
                wt.cin,
                ld_in,
                win,
                oy,
                ox,
                &mut scratch[q * k..(q + 1) * k],
            );
        }
        // SAFETY: scratch holds n rows of k (n <= CHUNK_PIXELS); out holds `total` pixels of
        // stride ld_out >= cout, checked by the caller.
        unsafe {
            gemm_fn(
                n,
                &scratch[..n * k],
                k,
                &wt.packed,
                act,
                &mut out[q0 * ld_out..],
                ld_out,
            )
        };
        q0 += n;
    }
}

/// Reference dense 3x3 convolution: im2col + the reference GEMM.
pub(super) unsafe fn conv3x3(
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
    scratch: &mut [f32],
) {
    // SAFETY: same contract as this function.
    unsafe {
        conv3x3_with(
            gemm, input, h, w, ld_in, wt, win, act, out, ld_out, rows, scratch,
        )
    }
}

/// Reference activation (in place when `src` is `None`).
pub(super) unsafe fn act(
    src: Option<&[f32]>,
    ld_src: usize,
    dst: &mut [f32],
    ld_dst: usize,
    pixels: usize,
    c: usize,
    act: Act,
) {
    for p in 0..pixels {
        for ch in 0..c {
            let v = match src {
                Some(s) => s[p * ld_src + ch],
                None => dst[p * ld_dst + ch],
            };
            dst[p * ld_dst + ch] = act.apply(v);
        }
    }
}

/// Reference global average (sum over pixels in order, then divide) and max pool.
pub(super) unsafe fn pool(
    x: &[f32],
    pixels: usize,
    c: usize,
    ld: usize,
    avg: Option<&mut [f32]>,
    max: Option<&mut [f32]>,
) {
    if let Some(avg) = avg {
        for (ch, o) in avg[..c].iter_mut().enumerate() {
            let mut s = 0.0f32;
            for p in 0..pixels {
                s += x[p * ld + ch];
            }
            *o = s / pixels as f32;
        }
    }
    if let Some(max) = max {
        for (ch, o) in max[..c].iter_mut().enumerate() {
            let mut m = f32::NEG_INFINITY;
            for p in 0..pixels {
                m = m.max(x[p * ld + ch]);
            }
            *o = m;
        }
    }
}

/// Reference per-channel scale with activation.
pub(super) unsafe fn scale(x: &mut [f32], pixels: usize, c: usize, ld: usize, s: &[f32], act: Act) {
    for p in 0..pixels {
        for ch in 0..c {
            x[p * ld + ch] = act.apply(x[p * ld + ch] * s[ch]);
        }
    }
}

/// Reference per-channel scale-accumulate.
pub(super) unsafe fn scale_add(
    x: &[f32],
    ld_x: usize,
    s: &[f32],
    acc: &mut [f32],
    ld_acc: usize,
    pixels: usize,
    c: usize,
    accumulate: bool,
) {
    for p in 0..pixels {
        for ch in 0..c {
            let v = x[p * ld_x + ch] * s[ch];
            let a = &mut acc[p * ld_acc + ch];
            *a = if accumulate { *a + v } else { v };
        }
    }
}

/// Reference residual add with activation.
pub(super) unsafe fn add(
    x: &mut [f32],
    ld_x: usize,
    y: &[f32],
    ld_y: usize,
    pixels: usize,
    c: usize,
    act: Act,
) {
    for p in 0..pixels {
        for ch in 0..c {
            x[p * ld_x + ch] = act.apply(x[p * ld_x + ch] + y[p * ld_y + ch]);
        }
    }
}

/// Reference per-pixel scalar multiply.
pub(super) unsafe fn mul_map(x: &mut [f32], pixels: usize, c: usize, ld: usize, s: &[f32]) {
    for p in 0..pixels {
        for ch in 0..c {
            x[p * ld + ch] *= s[p];
        }
    }
}

/// PyTorch's `compute_source_index_and_lambda` (UpSampleKernel.cpp) for `align_corners =
/// false`: returns `(i0, i1, l0, l1)`. `scale = in_size as f32 / out_size as f32`.
#[inline]
pub(super) fn bilinear_index(
    scale: f32,
    dst: usize,
    in_size: usize,
    out_size: usize,
) -> (usize, usize, f32, f32) {
    if in_size == out_size {
        return (dst, dst, 1.0, 0.0);
    }
    let real = scale * (dst as f32 + 0.5) - 0.5;
    let real = if real < 0.0 { 0.0 } else { real };
    let i0 = (real.floor() as usize).min(in_size - 1);
    let l1 = (real - i0 as f32).clamp(0.0, 1.0);
    let i1 = if i0 < in_size - 1 { i0 + 1 } else { i0 };
    (i0, i1, 1.0 - l1, l1)
}

/// Reference bilinear resize (see `Kernels::resize_bilinear_f32`).
pub(super) unsafe fn resize(
    input: &[f32],
    h_in: usize,
    w_in: usize,
    c: usize,
    ld_in: usize,
    out: &mut [f32],
    h_out: usize,
    w_out: usize,
    ld_out: usize,
    rows: Range<usize>,
) {
    let sy = h_in as f32 / h_out as f32;
    let sx = w_in as f32 / w_out as f32;
    for oy in rows.clone() {
        let (y0, y1, ly0, ly1) = bilinear_index(sy, oy, h_in, h_out);
        for ox in 0..w_out {
            let (x0, x1, lx0, lx1) = bilinear_index(sx, ox, w_in, w_out);
            let (i00, i01) = ((y0 * w_in + x0) * ld_in, (y0 * w_in + x1) * ld_in);
            let (i10, i11) = ((y1 * w_in + x0) * ld_in, (y1 * w_in + x1) * ld_in);
            let o = ((oy - rows.start) * w_out + ox) * ld_out;
            for ch in 0..c {
                let t0 = input[i00 + ch] * lx0 + input[i01 + ch] * lx1;
                let t1 = input[i10 + ch] * lx0 + input[i11 + ch] * lx1;
                out[o + ch] = t0 * ly0 + t1 * ly1;
            }
        }
    }
}

/// `eps` of PyTorch's `CosineSimilarity` default.
pub(super) const COSINE_EPS: f32 = 1e-8;

/// Reference cosine similarity, PyTorch 2.x order: normalise each vector by its clamped norm,
/// then sum the products.
pub(super) unsafe fn cosine(
    x: &[f32],
    pixels: usize,
    c: usize,
    ld: usize,
    r: &[f32],
    out: &mut [f32],
) {
    let nr = r[..c]
        .iter()
        .map(|v| v * v)
        .sum::<f32>()
        .sqrt()
        .max(COSINE_EPS);
    for (p, o) in out[..pixels].iter_mut().enumerate() {
        let xp = &x[p * ld..p * ld + c];
        let nx = xp.iter().map(|v| v * v).sum::<f32>().sqrt().max(COSINE_EPS);
        *o = xp
            .iter()
            .zip(&r[..c])
            .map(|(a, b)| (a / nx) * (b / nr))
            .sum();
    }
}
