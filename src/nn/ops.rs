//! The engine's inner loops on NHWC float32 data with pixel strides (`ld`, elements between
//! consecutive pixels), so results can land in a channel slice of a wider buffer (concat without
//! copies). This is the only file of `nn` that does arithmetic over whole tensors: when the SIMD
//! kernels of `crate::kernels` cover an op, it is called from here.
//!
//! GEMM goes through faer (runtime-dispatched SIMD inside faer); the other loops are written so the
//! compiler vectorises the channel dimension.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

use super::layers::Act;

/// C[m x n] (row stride `ldc`) = / += A[m x k] (row stride `lda`) * B[k x n] (contiguous).
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    lda: usize,
    b: &[f32],
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    if m == 0 || n == 0 {
        return;
    }
    let a_len = (m - 1) * lda + k;
    let c_len = (m - 1) * ldc + n;
    let a = MatRef::from_row_major_slice_with_stride(&a[..a_len], m, k, lda);
    let b = MatRef::from_row_major_slice(&b[..k * n], k, n);
    // faer 0.24.4's `from_row_major_slice_with_stride_mut` builds a column-major view (its row and
    // column strides are swapped), so build the transpose of a column-major view instead.
    let c =
        MatMut::from_column_major_slice_with_stride_mut(&mut c[..c_len], n, m, ldc).transpose_mut();
    let accum = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    matmul(c, accum, a, b, 1.0f32, Par::Seq);
}

/// Add `bias` to the first `bias.len()` channels of each of `npix` pixels (stride `ld`) and apply
/// `act`.
pub fn bias_act(data: &mut [f32], npix: usize, ld: usize, bias: &[f32], act: Act) {
    let c = bias.len();
    for p in 0..npix {
        let row = &mut data[p * ld..p * ld + c];
        match act {
            Act::Identity => row.iter_mut().zip(bias).for_each(|(x, b)| *x += b),
            Act::Relu => row
                .iter_mut()
                .zip(bias)
                .for_each(|(x, b)| *x = (*x + b).max(0.0)),
            Act::Relu6 => row
                .iter_mut()
                .zip(bias)
                .for_each(|(x, b)| *x = (*x + b).clamp(0.0, 6.0)),
            _ => row
                .iter_mut()
                .zip(bias)
                .for_each(|(x, b)| *x = act.apply(*x + b)),
        }
    }
}

/// Apply `act` in place to the first `c` channels of `npix` pixels.
pub fn act_inplace(data: &mut [f32], npix: usize, ld: usize, c: usize, act: Act) {
    if act == Act::Identity {
        return;
    }
    for p in 0..npix {
        data[p * ld..p * ld + c]
            .iter_mut()
            .for_each(|x| *x = act.apply(*x));
    }
}

/// Geometry of a spatial convolution: input size, kernel, stride, padding before (top/left).
#[derive(Debug, Clone, Copy)]
pub struct Geom {
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output height.
    pub oh: usize,
    /// Output width.
    pub ow: usize,
    /// Kernel side.
    pub k: usize,
    /// Stride.
    pub s: usize,
    /// Padding above.
    pub pad_t: usize,
    /// Padding left.
    pub pad_l: usize,
}

/// Depthwise convolution: `wt` is `[k*k][c]`, output = act(conv + bias).
#[allow(clippy::too_many_arguments)]
pub fn depthwise(
    input: &[f32],
    ld_in: usize,
    g: Geom,
    c: usize,
    wt: &[f32],
    bias: &[f32],
    act: Act,
    out: &mut [f32],
    ld_out: usize,
) {
    for oy in 0..g.oh {
        for ox in 0..g.ow {
            let o = (oy * g.ow + ox) * ld_out;
            let acc = &mut out[o..o + c];
            acc.copy_from_slice(&bias[..c]);
            for ky in 0..g.k {
                let iy = (oy * g.s + ky) as isize - g.pad_t as isize;
                if iy < 0 || iy >= g.h as isize {
                    continue;
                }
                for kx in 0..g.k {
                    let ix = (ox * g.s + kx) as isize - g.pad_l as isize;
                    if ix < 0 || ix >= g.w as isize {
                        continue;
                    }
                    let i = (iy as usize * g.w + ix as usize) * ld_in;
                    let x = &input[i..i + c];
                    let wk = &wt[(ky * g.k + kx) * c..(ky * g.k + kx + 1) * c];
                    for ((a, xv), wv) in acc.iter_mut().zip(x).zip(wk) {
                        *a += xv * wv;
                    }
                }
            }
            match act {
                Act::Identity => {}
                Act::Relu => acc.iter_mut().for_each(|v| *v = v.max(0.0)),
                Act::Relu6 => acc.iter_mut().for_each(|v| *v = v.clamp(0.0, 6.0)),
                _ => acc.iter_mut().for_each(|v| *v = act.apply(*v)),
            }
        }
    }
}

/// im2col for a dense convolution: row p of `cols` (`k*k*c` wide) holds the input patch of output
/// pixel p in (ky, kx, channel) order, zeros outside the image.
pub fn im2col(input: &[f32], ld_in: usize, g: Geom, c: usize, cols: &mut [f32]) {
    let kk = g.k * g.k * c;
    for oy in 0..g.oh {
        for ox in 0..g.ow {
            let row = &mut cols[(oy * g.ow + ox) * kk..(oy * g.ow + ox + 1) * kk];
            for ky in 0..g.k {
                let iy = (oy * g.s + ky) as isize - g.pad_t as isize;
                for kx in 0..g.k {
                    let ix = (ox * g.s + kx) as isize - g.pad_l as isize;
                    let dst = &mut row[(ky * g.k + kx) * c..(ky * g.k + kx + 1) * c];
                    if iy < 0 || iy >= g.h as isize || ix < 0 || ix >= g.w as isize {
                        dst.fill(0.0);
                    } else {
                        let i = (iy as usize * g.w + ix as usize) * ld_in;
                        dst.copy_from_slice(&input[i..i + c]);
                    }
                }
            }
        }
    }
}

/// Source index and weight pairs of bilinear resampling with align_corners = false (PyTorch's
/// `area_pixel_compute_source_index`: src = (dst + 0.5) * in / out - 0.5, clamped at 0).
pub fn bilinear_taps(n_in: usize, n_out: usize, dst: usize) -> (usize, usize, f32, f32) {
    let scale = n_in as f32 / n_out as f32;
    let src = ((dst as f32 + 0.5) * scale - 0.5).max(0.0);
    let i0 = (src as usize).min(n_in - 1);
    let i1 = if i0 + 1 < n_in { i0 + 1 } else { i0 };
    let l1 = src - i0 as f32;
    (i0, i1, 1.0 - l1, l1)
}

/// Bilinear resize (align_corners = false) of `c` channels from `h x w` to `oh x ow`.
/// When `accumulate`, adds into `out` instead of overwriting.
#[allow(clippy::too_many_arguments)]
pub fn resize_bilinear(
    input: &[f32],
    ld_in: usize,
    h: usize,
    w: usize,
    c: usize,
    out: &mut [f32],
    ld_out: usize,
    oh: usize,
    ow: usize,
    accumulate: bool,
) {
    for oy in 0..oh {
        let (y0, y1, wy0, wy1) = bilinear_taps(h, oh, oy);
        for ox in 0..ow {
            let (x0, x1, wx0, wx1) = bilinear_taps(w, ow, ox);
            let a = &input[(y0 * w + x0) * ld_in..(y0 * w + x0) * ld_in + c];
            let b = &input[(y0 * w + x1) * ld_in..(y0 * w + x1) * ld_in + c];
            let cc = &input[(y1 * w + x0) * ld_in..(y1 * w + x0) * ld_in + c];
            let d = &input[(y1 * w + x1) * ld_in..(y1 * w + x1) * ld_in + c];
            let o = &mut out[(oy * ow + ox) * ld_out..(oy * ow + ox) * ld_out + c];
            for i in 0..c {
                let v = wy0 * (wx0 * a[i] + wx1 * b[i]) + wy1 * (wx0 * cc[i] + wx1 * d[i]);
                if accumulate {
                    o[i] += v;
                } else {
                    o[i] = v;
                }
            }
        }
    }
}

/// Per-channel mean over `npix` pixels into `out[..c]`.
pub fn global_avg(input: &[f32], npix: usize, ld: usize, c: usize, out: &mut [f32]) {
    out[..c].fill(0.0);
    for p in 0..npix {
        for (o, x) in out[..c].iter_mut().zip(&input[p * ld..p * ld + c]) {
            *o += x;
        }
    }
    let inv = 1.0 / npix as f32;
    out[..c].iter_mut().for_each(|o| *o *= inv);
}

/// Per-channel maximum over `npix` pixels into `out[..c]`.
pub fn global_max(input: &[f32], npix: usize, ld: usize, c: usize, out: &mut [f32]) {
    out[..c].fill(f32::NEG_INFINITY);
    for p in 0..npix {
        for (o, x) in out[..c].iter_mut().zip(&input[p * ld..p * ld + c]) {
            *o = o.max(*x);
        }
    }
}

/// Multiply the first `c` channels of every pixel by `scale[..c]` (squeeze-excite, attention).
pub fn scale_channels(data: &mut [f32], npix: usize, ld: usize, scale: &[f32]) {
    let c = scale.len();
    for p in 0..npix {
        data[p * ld..p * ld + c]
            .iter_mut()
            .zip(scale)
            .for_each(|(x, s)| *x *= s);
    }
}

/// Dense vector-matrix product y[n] = act(x[k] * W[k x n] + b) (fully connected layers).
pub fn fc(x: &[f32], w: &[f32], bias: Option<&[f32]>, n: usize, act: Act, y: &mut [f32]) {
    match bias {
        Some(b) => y[..n].copy_from_slice(&b[..n]),
        None => y[..n].fill(0.0),
    }
    for (i, xv) in x.iter().enumerate() {
        for (yv, wv) in y[..n].iter_mut().zip(&w[i * n..(i + 1) * n]) {
            *yv += xv * wv;
        }
    }
    y[..n].iter_mut().for_each(|v| *v = act.apply(*v));
}

/// Cosine similarity (PyTorch's `CosineSimilarity(dim=1, eps)`: dot / (max(|x|, eps) * max(|r|,
/// eps))) of every pixel's `c` channels with `r`.
pub fn cosine_map(input: &[f32], npix: usize, ld: usize, r: &[f32], eps: f32, out: &mut [f32]) {
    let c = r.len();
    let rn = r.iter().map(|v| v * v).sum::<f32>().sqrt().max(eps);
    for p in 0..npix {
        let x = &input[p * ld..p * ld + c];
        let (mut dot, mut xx) = (0.0f32, 0.0f32);
        for (a, b) in x.iter().zip(r) {
            dot += a * b;
            xx += a * a;
        }
        out[p] = dot / (xx.sqrt().max(eps) * rn);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    fn naive_gemm(m: usize, k: usize, n: usize, a: &[f32], lda: usize, b: &[f32]) -> Vec<f32> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut acc = 0.0f64;
                for l in 0..k {
                    acc += a[i * lda + l] as f64 * b[l * n + j] as f64;
                }
                c[i * n + j] = acc as f32;
            }
        }
        c
    }

    #[test]
    fn gemm_matches_naive_with_strides() {
        let mut rng = Rng::new(7);
        for &(m, k, n, lda, ldc) in &[
            (1, 1, 1, 1, 1),
            (64, 27, 16, 27, 16),
            (37, 13, 5, 20, 9),
            (4096, 128, 1, 128, 1),
            (100, 960, 256, 960, 300),
        ] {
            let a: Vec<f32> = (0..(m - 1) * lda + k).map(|_| rng.f32() - 0.5).collect();
            let b: Vec<f32> = (0..k * n).map(|_| rng.f32() - 0.5).collect();
            let mut c = vec![7.0f32; (m - 1) * ldc + n];
            gemm(m, k, n, &a, lda, &b, &mut c, ldc, false);
            let want = naive_gemm(m, k, n, &a, lda, &b);
            for i in 0..m {
                for j in 0..n {
                    assert!(
                        (c[i * ldc + j] - want[i * n + j]).abs() < 1e-4,
                        "{m}x{k}x{n} at {i},{j}"
                    );
                }
            }
        }
    }
}
