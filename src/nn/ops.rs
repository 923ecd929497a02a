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
use super::GemmChoice;
use crate::kernels::{self, Kernels};

/// What every layer's forward needs besides its data: the kernel table and the GEMM backend.
#[derive(Debug, Clone, Copy)]
pub struct Ctx {
    /// The kernel set (scalar, AVX2 or AVX-512 bodies).
    pub kernels: &'static Kernels,
    /// Which GEMM the 1x1 and dense convolutions use.
    pub gemm: GemmChoice,
    /// Intra-op threads (1 = the calling thread only).
    pub threads: usize,
    /// Smallest work (multiply-accumulates) split over threads; [`PAR_MIN_MACS`] normally.
    pub par_min_macs: usize,
}

/// Smallest multiply-accumulate count worth splitting over scoped threads (the fallback when no
/// pool is installed: a scoped thread costs tens of microseconds to start).
pub const PAR_MIN_MACS: usize = 4 << 20;

/// Smallest multiply-accumulate count worth splitting over the engine's persistent pool (about
/// 60 us of work; a hand-over costs a few microseconds while the workers spin, but far more when
/// the machine is oversubscribed). Measured on the 2-core VM while other builds ran, 2 threads:
/// 512 K gave the slowest query-only forward, 2 M and 4 M the fastest, 8 M was slower again.
/// `MOSTS_PAR_MIN_MACS` overrides it (read when an engine is built).
pub const POOL_MIN_MACS: usize = 2 << 20;

/// Run `f(rows, out_chunk)` over `rows` split into up to `threads` contiguous ranges, each with
/// the slice of `out` that starts at row `r0` (`row_stride` elements per row); the calling thread
/// takes the first range. With one thread, or `work_macs` under `ctx.par_min_macs`, runs inline.
///
/// Inside [`kernels::pool::ThreadPool::install`] (the engine's forwards) the ranges run on the
/// installed pool, at most its size, and nothing is allocated; outside it (a `Ctx` built by
/// hand with `threads > 1`) scoped threads are started, which allocates.
pub fn par_rows<T: Send, F>(
    ctx: &Ctx,
    rows: usize,
    row_stride: usize,
    work_macs: usize,
    out: &mut [T],
    f: F,
) where
    F: Fn(std::ops::Range<usize>, &mut [T]) + Sync,
{
    par_rows_indexed(
        ctx,
        rows,
        row_stride,
        work_macs,
        usize::MAX,
        out,
        |_, r, o| f(r, o),
    );
}

/// One task's rows and output slice, taken by the task that runs it.
type RowChunk<'a, T> = std::sync::Mutex<Option<(std::ops::Range<usize>, &'a mut [T])>>;

/// [`par_rows`] with the task index (`0..tasks`, `tasks <= max_tasks`) passed first, e.g. to
/// pick a per-task scratch buffer.
pub fn par_rows_indexed<T: Send, F>(
    ctx: &Ctx,
    rows: usize,
    row_stride: usize,
    work_macs: usize,
    max_tasks: usize,
    out: &mut [T],
    f: F,
) where
    F: Fn(usize, std::ops::Range<usize>, &mut [T]) + Sync,
{
    use crate::kernels::pool;
    use std::sync::Mutex;
    let team = pool::current_threads();
    let limit = team
        .unwrap_or(ctx.threads)
        .min(rows)
        .min(max_tasks)
        .min(pool::MAX_TASKS);
    let t = ctx.threads.min(limit).max(1);
    if t == 1 || work_macs < ctx.par_min_macs {
        f(0, 0..rows, out);
        return;
    }
    let per = rows.div_ceil(t);
    let chunks: [RowChunk<'_, T>; pool::MAX_TASKS] = std::array::from_fn(|_| Mutex::new(None));
    let mut rest = out;
    let (mut r0, mut n) = (0, 0);
    while r0 < rows {
        let r1 = (r0 + per).min(rows);
        let take = if r1 == rows {
            rest.len()
        } else {
            (r1 - r0) * row_stride
        };
        let cut = take.min(rest.len());
        let (head, tail) = std::mem::take(&mut rest).split_at_mut(cut);
        *chunks[n].lock().unwrap_or_else(|p| p.into_inner()) = Some((r0..r1, head));
        rest = tail;
        r0 = r1;
        n += 1;
    }
    let task = |i: usize| {
        let chunk = chunks[i].lock().unwrap_or_else(|p| p.into_inner()).take();
        if let Some((range, out)) = chunk {
            f(i, range, out);
        }
    };
    if team.is_some() {
        pool::run(n, &task);
        return;
    }
    std::thread::scope(|s| {
        for i in 1..n {
            let task = &task;
            s.spawn(move || task(i));
        }
        task(0);
    });
}

impl Ctx {
    /// The scalar reference kernels with their GEMM (the test reference path).
    pub fn scalar() -> Self {
        Self {
            kernels: kernels::for_isa(kernels::Isa::Scalar).unwrap_or_else(kernels::best),
            gemm: GemmChoice::Kernels,
            threads: 1,
            par_min_macs: PAR_MIN_MACS,
        }
    }
}

/// The kernels' spelling of an activation.
pub fn kernel_act(a: Act) -> kernels::Act {
    match a {
        Act::Identity => kernels::Act::None,
        Act::Relu => kernels::Act::Relu,
        Act::Relu6 => kernels::Act::Relu6,
        Act::HSwish => kernels::Act::HardSwish,
        Act::HSigmoid => kernels::Act::HardSigmoid,
        Act::Sigmoid => kernels::Act::Sigmoid,
    }
}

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

/// Apply `f` to every element of `row`, after adding `bias` when given. Monomorphised per
/// activation so the loop vectorises.
#[inline(always)]
fn map_row<F: Fn(f32) -> f32>(row: &mut [f32], bias: Option<&[f32]>, f: F) {
    match bias {
        Some(b) => row.iter_mut().zip(b).for_each(|(x, b)| *x = f(*x + b)),
        None => row.iter_mut().for_each(|x| *x = f(*x)),
    }
}

/// Apply `act` to a row (with optional bias), dispatching once per row.
#[inline]
pub fn act_row(row: &mut [f32], bias: Option<&[f32]>, act: Act) {
    match act {
        Act::Identity => map_row(row, bias, |x| x),
        Act::Relu => map_row(row, bias, |x| x.max(0.0)),
        Act::Relu6 => map_row(row, bias, |x| x.clamp(0.0, 6.0)),
        Act::HSwish => map_row(row, bias, |x| x * ((x + 3.0).clamp(0.0, 6.0) * (1.0 / 6.0))),
        Act::HSigmoid => map_row(row, bias, |x| (x + 3.0).clamp(0.0, 6.0) * (1.0 / 6.0)),
        Act::Sigmoid => map_row(row, bias, |x| 1.0 / (1.0 + (-x).exp())),
    }
}

/// Add `bias` to the first `bias.len()` channels of each of `npix` pixels (stride `ld`) and apply
/// `act`.
pub fn bias_act(data: &mut [f32], npix: usize, ld: usize, bias: &[f32], act: Act) {
    let c = bias.len();
    for p in 0..npix {
        act_row(&mut data[p * ld..p * ld + c], Some(bias), act);
    }
}

/// Apply `act` in place to the first `c` channels of `npix` pixels.
pub fn act_inplace(data: &mut [f32], npix: usize, ld: usize, c: usize, act: Act) {
    if act == Act::Identity {
        return;
    }
    for p in 0..npix {
        act_row(&mut data[p * ld..p * ld + c], None, act);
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

impl Geom {
    /// The stride and padding before, as the kernels take them (their output size,
    /// `conv_out_size`, equals `oh x ow` for the odd kernel sizes they run).
    pub fn window(&self) -> crate::kernels::Window {
        crate::kernels::Window {
            stride: self.s,
            pad_top: self.pad_t,
            pad_left: self.pad_l,
        }
    }
}

/// Channels per register-resident accumulator block in [`depthwise`].
const DW_BLOCK: usize = 16;

/// Depthwise convolution: `wt` is `[k*k][c]`, output = act(conv + bias). Channels are processed
/// in blocks of [`DW_BLOCK`] whose accumulators stay in registers across all taps.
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
    let full = c / DW_BLOCK * DW_BLOCK;
    for oy in 0..g.oh {
        let y0 = (oy * g.s) as isize - g.pad_t as isize;
        let ky_lo = (-y0).max(0) as usize;
        let ky_hi = ((g.h as isize - y0).min(g.k as isize)).max(0) as usize;
        for ox in 0..g.ow {
            let x0 = (ox * g.s) as isize - g.pad_l as isize;
            let kx_lo = (-x0).max(0) as usize;
            let kx_hi = ((g.w as isize - x0).min(g.k as isize)).max(0) as usize;
            let o = (oy * g.ow + ox) * ld_out;
            let orow = &mut out[o..o + c];
            let mut cb = 0;
            while cb < full {
                let mut acc = [0.0f32; DW_BLOCK];
                acc.copy_from_slice(&bias[cb..cb + DW_BLOCK]);
                for ky in ky_lo..ky_hi {
                    let iy = (y0 + ky as isize) as usize;
                    for kx in kx_lo..kx_hi {
                        let ix = (x0 + kx as isize) as usize;
                        let i = (iy * g.w + ix) * ld_in + cb;
                        let x: &[f32; DW_BLOCK] = input[i..i + DW_BLOCK]
                            .try_into()
                            .unwrap_or(&[0.0; DW_BLOCK]);
                        let t = (ky * g.k + kx) * c + cb;
                        let w: &[f32; DW_BLOCK] =
                            wt[t..t + DW_BLOCK].try_into().unwrap_or(&[0.0; DW_BLOCK]);
                        for j in 0..DW_BLOCK {
                            acc[j] += x[j] * w[j];
                        }
                    }
                }
                orow[cb..cb + DW_BLOCK].copy_from_slice(&acc);
                cb += DW_BLOCK;
            }
            if full < c {
                let tail = &mut orow[full..];
                tail.copy_from_slice(&bias[full..c]);
                for ky in ky_lo..ky_hi {
                    let iy = (y0 + ky as isize) as usize;
                    for kx in kx_lo..kx_hi {
                        let ix = (x0 + kx as isize) as usize;
                        let i = (iy * g.w + ix) * ld_in;
                        let t = (ky * g.k + kx) * c;
                        for ((a, xv), wv) in tail
                            .iter_mut()
                            .zip(&input[i + full..i + c])
                            .zip(&wt[t + full..t + c])
                        {
                            *a += xv * wv;
                        }
                    }
                }
            }
            act_row(orow, None, act);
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

/// Mean of `v` summed in f64, rounded to f32 (0 for an empty slice): four interleaved
/// partial sums (`v[4i + j]` into sum `j`, added `(s0 + s1) + (s2 + s3)`, then the tail), so the
/// 65,536 values of the upsampled baseline map are not one dependent chain of adds. The engine
/// and the trainer centre the baseline residual with this one function.
pub fn mean_f64(v: &[f32]) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = [0.0f64; 4];
    let chunks = v.chunks_exact(4);
    let tail = chunks.remainder();
    for c in chunks {
        for (s, &x) in s.iter_mut().zip(c) {
            *s += x as f64;
        }
    }
    let total = (s[0] + s[1]) + (s[2] + s[3]) + tail.iter().map(|&x| x as f64).sum::<f64>();
    (total / v.len() as f64) as f32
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

    /// The interleaved mean equals the sequential f64 mean (to f32 rounding) for every tail
    /// length, and is 0 for an empty slice.
    #[test]
    fn mean_f64_follows_the_sequential_sum() {
        let mut rng = Rng::new(3);
        assert_eq!(mean_f64(&[]), 0.0);
        for n in [1usize, 2, 3, 4, 5, 7, 64, 1001, 65536] {
            let v: Vec<f32> = (0..n).map(|_| rng.range_f32(-1.0, 3.0)).collect();
            let seq = (v.iter().map(|&x| x as f64).sum::<f64>() / n as f64) as f32;
            let got = mean_f64(&v);
            assert!(
                (got - seq).abs() <= 1e-6 * seq.abs().max(1.0),
                "{n}: {got} vs {seq}"
            );
        }
        assert_eq!(mean_f64(&[0.25; 9]), 0.25);
    }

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

#[cfg(test)]
mod resize_tests {
    use super::*;

    /// PyTorch `F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)` of
    /// [[1, 2], [3, 4]] (computed with PyTorch 2.x).
    #[test]
    fn bilinear_x2_matches_pytorch() {
        let x = [1.0f32, 2.0, 3.0, 4.0];
        let mut out = [0.0f32; 16];
        resize_bilinear(&x, 1, 2, 2, 1, &mut out, 1, 4, 4, false);
        let want = [
            1.0, 1.25, 1.75, 2.0, 1.5, 1.75, 2.25, 2.5, 2.5, 2.75, 3.25, 3.5, 3.0, 3.25, 3.75, 4.0,
        ];
        assert_eq!(out, want);
    }
}
