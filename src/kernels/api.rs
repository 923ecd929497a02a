//! The public methods of [`Kernels`]: argument checks, then one call through the table.
//!
//! Every method checks slice lengths against the shapes and strides it is given (so the SIMD
//! bodies may use unchecked pointer arithmetic), returns [`KernelError`] on a mismatch, and
//! allocates nothing.

use std::ops::Range;

use super::{
    conv_out_size, quant::Q8Rows, Act, Conv3x3Weights, DepthwiseWeights, Int8Dot, Isa, KernelError,
    Kernels, PackedWeights, QuantParams, QuantWeights, Window,
};

/// Floats needed by `rows` rows of `width` values with stride `ld`.
fn need(rows: usize, width: usize, ld: usize) -> usize {
    if rows == 0 || width == 0 {
        0
    } else {
        (rows - 1) * ld + width
    }
}

fn check_buf(
    what: &'static str,
    len: usize,
    rows: usize,
    width: usize,
    ld: usize,
) -> Result<(), KernelError> {
    if ld < width {
        return Err(KernelError::StrideTooSmall { what, ld, width });
    }
    let needed = need(rows, width, ld);
    if len < needed {
        return Err(KernelError::BufferTooSmall { what, len, needed });
    }
    Ok(())
}

/// A valid [`Window`] for kernel size `k`: stride 1 or 2, padding before at most `k / 2`.
fn check_window(win: Window, k: usize) -> Result<(), KernelError> {
    check_stride(win.stride)?;
    for (what, pad) in [
        ("convolution padding before the first row", win.pad_top),
        ("convolution padding before the first column", win.pad_left),
    ] {
        if pad > k / 2 {
            return Err(KernelError::ShapeMismatch {
                what,
                got: pad,
                expected: k / 2,
            });
        }
    }
    Ok(())
}

fn check_rows(rows: &Range<usize>, h_out: usize) -> Result<(), KernelError> {
    if rows.start > rows.end || rows.end > h_out {
        return Err(KernelError::BadRows {
            start: rows.start,
            end: rows.end,
            h_out,
        });
    }
    Ok(())
}

fn check_stride(stride: usize) -> Result<(), KernelError> {
    if stride != 1 && stride != 2 {
        return Err(KernelError::ShapeMismatch {
            what: "convolution stride (1 or 2)",
            got: stride,
            expected: 1,
        });
    }
    Ok(())
}

impl Kernels {
    /// The instruction set of this table.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// The int8 dot-product instructions of this table's quantised GEMM.
    pub fn int8_dot(&self) -> Int8Dot {
        self.dot
    }

    /// The set's name as [`super::select`] takes it (`avx2`, `avx2-vnni`, ...).
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// GEMM / 1x1 convolution with fused bias and activation:
    /// `c[p * ldc + j] = act(sum_kk a[p * lda + kk] * W[kk, j] + bias[j])` for `p in 0..m`,
    /// `j in 0..w.n()`, `kk in 0..w.k()`.
    ///
    /// `a`: `m` rows of `w.k()` floats with stride `lda >= k` (an NHWC tensor of `m` pixels,
    /// `k` channels, pixel stride `lda`). `c`: `m` rows of `n` with stride `ldc >= n`; only those
    /// `n` floats per row are written. For a row range `p0..p1` pass `&a[p0 * lda..]`,
    /// `&mut c[p0 * ldc..]`, `m = p1 - p0`.
    pub fn gemm_f32(
        &self,
        m: usize,
        a: &[f32],
        lda: usize,
        w: &PackedWeights,
        act: Act,
        c: &mut [f32],
        ldc: usize,
    ) -> Result<(), KernelError> {
        check_buf("gemm a", a.len(), m, w.k, lda)?;
        check_buf("gemm c", c.len(), m, w.n, ldc)?;
        if m == 0 {
            return Ok(());
        }
        // SAFETY: lengths and strides checked above.
        unsafe { (self.gemm)(m, a, lda, w, act, c, ldc) };
        Ok(())
    }

    /// Accumulating GEMM / 1x1 convolution: `c[p * ldc + j] = act(c[p * ldc + j] + sum_kk
    /// a[p * lda + kk] * W[kk, j] + bias[j])`, same shapes and strides as
    /// [`gemm_f32`](Self::gemm_f32) (e.g. the second half of a 1x1 conv over a channel concat
    /// whose first half is already in `c`).
    pub fn gemm_acc_f32(
        &self,
        m: usize,
        a: &[f32],
        lda: usize,
        w: &PackedWeights,
        act: Act,
        c: &mut [f32],
        ldc: usize,
    ) -> Result<(), KernelError> {
        check_buf("gemm_acc a", a.len(), m, w.k, lda)?;
        check_buf("gemm_acc c", c.len(), m, w.n, ldc)?;
        if m == 0 {
            return Ok(());
        }
        // SAFETY: lengths and strides checked above.
        unsafe { (self.gemm_acc)(m, a, lda, w, act, c, ldc) };
        Ok(())
    }

    /// Quantised GEMM / 1x1 convolution (see `quant`): the rows of `a` are quantised with
    /// `w.input()`, multiplied by the int8 weights with exact i32 sums, and dequantised with
    /// bias and activation fused: `c[p * ldc + j] = act(acc[p, j] * scale[j] + bias'[j])`, or
    /// `act(c[p * ldc + j] + ...)` with `accumulate`. Shapes and strides as
    /// [`gemm_f32`](Self::gemm_f32); every kernel set gives the same bits.
    pub fn gemm_q8_f32(
        &self,
        m: usize,
        a: &[f32],
        lda: usize,
        w: &QuantWeights,
        act: Act,
        c: &mut [f32],
        ldc: usize,
        accumulate: bool,
    ) -> Result<(), KernelError> {
        check_buf("gemm_q8 a", a.len(), m, w.k, lda)?;
        self.gemm_q8_rows(m, Q8Rows::F32(a, lda), w, act, c, ldc, accumulate)
    }

    /// The quantised GEMM on input rows the caller has checked: checks `c`, then dispatches.
    #[allow(clippy::too_many_arguments)]
    fn gemm_q8_rows(
        &self,
        m: usize,
        a: Q8Rows<'_>,
        w: &QuantWeights,
        act: Act,
        c: &mut [f32],
        ldc: usize,
        accumulate: bool,
    ) -> Result<(), KernelError> {
        check_buf("gemm_q8 c", c.len(), m, w.n, ldc)?;
        if m == 0 {
            return Ok(());
        }
        // SAFETY: `a` checked by the callers, `c` above.
        unsafe { (self.gemm_q8)(m, a, w, act, c, ldc, accumulate) };
        Ok(())
    }

    /// [`gemm_q8_f32`](Self::gemm_q8_f32) on rows already quantised with `w.input()` (by
    /// [`quantize_act_u8`](Self::quantize_act_u8)): `m` rows of `w.k()` codes at stride `lda`,
    /// each read for [`QuantWeights::row_bytes`] bytes (the bytes past `k` meet zero weights),
    /// so `a` holds at least `(m - 1) * lda + w.row_bytes()` bytes. The same bits as
    /// `gemm_q8_f32` on the floats the codes came from.
    #[allow(clippy::too_many_arguments)]
    pub fn gemm_q8_u8(
        &self,
        m: usize,
        a: &[u8],
        lda: usize,
        w: &QuantWeights,
        act: Act,
        c: &mut [f32],
        ldc: usize,
        accumulate: bool,
    ) -> Result<(), KernelError> {
        if lda < w.k() {
            return Err(KernelError::StrideTooSmall {
                what: "gemm_q8 u8 a",
                ld: lda,
                width: w.k(),
            });
        }
        // The last row is read for `row_bytes`, the others up to the next row.
        let needed = need(m, w.row_bytes(), lda);
        if a.len() < needed {
            return Err(KernelError::BufferTooSmall {
                what: "gemm_q8 u8 a",
                len: a.len(),
                needed,
            });
        }
        self.gemm_q8_rows(m, Q8Rows::U8(a, lda), w, act, c, ldc, accumulate)
    }

    /// Activation and input quantisation in one pass: `dst[p * ld_dst + ch] =
    /// q.quantize(act(src[p * ld_src + ch]))` for `pixels x c` values, the activation as
    /// [`act_f32`](Self::act_f32) of this set computes it, so the codes equal that activation
    /// followed by the quantisation inside [`gemm_q8_f32`](Self::gemm_q8_f32). Bytes of `dst`
    /// past `c` in a row are not written.
    #[allow(clippy::too_many_arguments)]
    pub fn quantize_act_u8(
        &self,
        src: &[f32],
        pixels: usize,
        c: usize,
        ld_src: usize,
        act: Act,
        q: QuantParams,
        dst: &mut [u8],
        ld_dst: usize,
    ) -> Result<(), KernelError> {
        check_buf("quantize_act src", src.len(), pixels, c, ld_src)?;
        check_buf("quantize_act dst", dst.len(), pixels, c, ld_dst)?;
        if !(q.scale.is_finite() && q.scale > 0.0) {
            return Err(KernelError::BadQuantRange {
                min: q.scale,
                max: q.scale,
            });
        }
        if pixels == 0 || c == 0 {
            return Ok(());
        }
        // SAFETY: checked above.
        unsafe { (self.quantize_act)(src, ld_src, pixels, c, act, q, dst, ld_dst) };
        Ok(())
    }

    /// Fully connected layer on one vector: `out[j] = act(sum_kk x[kk] * W[kk, j] + bias[j])`.
    /// `x.len() >= w.k()`, `out.len() >= w.n()` (a GEMM with `m = 1`).
    pub fn fc_f32(
        &self,
        x: &[f32],
        w: &PackedWeights,
        act: Act,
        out: &mut [f32],
    ) -> Result<(), KernelError> {
        self.gemm_f32(1, x, w.k, w, act, out, w.n)
    }

    /// Depthwise `ksize x ksize` convolution, zero padding `ksize / 2`, stride 1 or 2, per-channel
    /// bias, fused activation: `out(oy, ox, ch) = act(bias[ch] + sum_{ky,kx} in(oy * s + ky - p,
    /// ox * s + kx - p, ch) * w[ch, ky, kx])`.
    ///
    /// `input`: `h x w` pixels of `c = weights.channels()` channels, pixel stride `ld_in >= c`.
    /// Output is `h_out x w_out` with `h_out = conv_out_size(h, ksize, stride)` (same for w).
    /// Computes output rows `rows` (`rows.end <= h_out`); `out` starts at output pixel
    /// `(rows.start, 0)` and holds `rows.len() * w_out` pixels of stride `ld_out >= c`.
    pub fn depthwise_f32(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        ld_in: usize,
        weights: &DepthwiseWeights,
        stride: usize,
        act: Act,
        out: &mut [f32],
        ld_out: usize,
        rows: Range<usize>,
    ) -> Result<(), KernelError> {
        check_buf("depthwise input", input.len(), h * w, weights.c, ld_in)?;
        self.depthwise_rows_f32(
            input, 0, h, w, ld_in, weights, stride, act, out, ld_out, rows,
        )
    }

    /// [`depthwise_f32`](Self::depthwise_f32) on an input that holds only a band of the image:
    /// `input` starts at image row `in_row0` and holds every row the output rows `rows` read
    /// (rows `rows.start * stride - ksize / 2 ..= (rows.end - 1) * stride + ksize / 2`, clipped
    /// to `0..h`; `h` is still the whole image's height, which decides the zero padding). For
    /// running a layer in row strips whose input band is computed just before (cache-resident
    /// intermediate tensors).
    pub fn depthwise_rows_f32(
        &self,
        input: &[f32],
        in_row0: usize,
        h: usize,
        w: usize,
        ld_in: usize,
        weights: &DepthwiseWeights,
        stride: usize,
        act: Act,
        out: &mut [f32],
        ld_out: usize,
        rows: Range<usize>,
    ) -> Result<(), KernelError> {
        let win = Window::symmetric(weights.ksize, stride);
        self.depthwise_rows_padded_f32(
            input, in_row0, h, w, ld_in, weights, win, act, out, ld_out, rows,
        )
    }

    /// [`depthwise_rows_f32`](Self::depthwise_rows_f32) with the padding before the first row
    /// and column given by `win` (TensorFlow "SAME" at stride 2): `out(oy, ox, ch) = act(bias[ch]
    /// + sum_{ky,kx} in(oy * s + ky - pad_top, ox * s + kx - pad_left, ch) * w[ch, ky, kx])`,
    /// zeros outside the image, output size `conv_out_size` as there. The band holds the rows
    /// `rows.start * s - pad_top ..= (rows.end - 1) * s + ksize - 1 - pad_top`, clipped to `0..h`.
    pub fn depthwise_rows_padded_f32(
        &self,
        input: &[f32],
        in_row0: usize,
        h: usize,
        w: usize,
        ld_in: usize,
        weights: &DepthwiseWeights,
        win: Window,
        act: Act,
        out: &mut [f32],
        ld_out: usize,
        rows: Range<usize>,
    ) -> Result<(), KernelError> {
        check_window(win, weights.ksize)?;
        let (c, ks, stride) = (weights.c, weights.ksize, win.stride);
        let (h_out, w_out) = (conv_out_size(h, ks, stride), conv_out_size(w, ks, stride));
        check_rows(&rows, h_out)?;
        check_buf("depthwise out", out.len(), rows.len() * w_out, c, ld_out)?;
        if rows.is_empty() || w_out == 0 {
            return Ok(());
        }
        let (lo, hi) = win.input_rows(&rows, ks, h);
        if in_row0 > lo {
            return Err(KernelError::ShapeMismatch {
                what: "depthwise first input row held (in_row0)",
                got: in_row0,
                expected: lo,
            });
        }
        check_buf(
            "depthwise input band",
            input.len(),
            (hi - in_row0) * w,
            c,
            ld_in,
        )?;
        // SAFETY: lengths, strides, window, rows and the input band checked above.
        unsafe {
            (self.depthwise)(
                input, in_row0, h, w, ld_in, weights, win, act, out, ld_out, rows,
            )
        };
        Ok(())
    }

    /// Dense 3x3 convolution, zero padding 1, stride 1 or 2, bias and activation fused:
    /// `out(oy, ox, co) = act(bias[co] + sum_{ky,kx,ci} in(oy * s + ky - 1, ox * s + kx - 1, ci) *
    /// w[co, ci, ky, kx])`.
    ///
    /// `input`: `h x w` pixels of `weights.cin()` channels, stride `ld_in`. Output `h_out x w_out`
    /// (`conv_out_size(h, 3, stride)`); computes rows `rows`, `out` starts at output pixel
    /// `(rows.start, 0)`, pixel stride `ld_out >= cout`. `scratch`: at least
    /// [`Conv3x3Weights::scratch_len`] floats (im2col block; contents are overwritten).
    pub fn conv3x3_f32(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        ld_in: usize,
        weights: &Conv3x3Weights,
        stride: usize,
        act: Act,
        out: &mut [f32],
        ld_out: usize,
        rows: Range<usize>,
        scratch: &mut [f32],
    ) -> Result<(), KernelError> {
        let win = Window::symmetric(3, stride);
        self.conv3x3_padded_f32(
            input, h, w, ld_in, weights, win, act, out, ld_out, rows, scratch,
        )
    }

    /// [`conv3x3_f32`](Self::conv3x3_f32) with the padding before the first row and column
    /// given by `win` (0 or 1 each; TensorFlow "SAME" at stride 2): taps at `(oy * s + ky -
    /// pad_top, ox * s + kx - pad_left)`, zeros outside the image, the same output size.
    pub fn conv3x3_padded_f32(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        ld_in: usize,
        weights: &Conv3x3Weights,
        win: Window,
        act: Act,
        out: &mut [f32],
        ld_out: usize,
        rows: Range<usize>,
        scratch: &mut [f32],
    ) -> Result<(), KernelError> {
        check_window(win, 3)?;
        check_buf("conv3x3 input", input.len(), h * w, weights.cin, ld_in)?;
        let (h_out, w_out) = (
            conv_out_size(h, 3, win.stride),
            conv_out_size(w, 3, win.stride),
        );
        check_rows(&rows, h_out)?;
        check_buf(
            "conv3x3 out",
            out.len(),
            rows.len() * w_out,
            weights.cout,
            ld_out,
        )?;
        if scratch.len() < weights.scratch_len() {
            return Err(KernelError::BufferTooSmall {
                what: "conv3x3 scratch",
                len: scratch.len(),
                needed: weights.scratch_len(),
            });
        }
        if rows.is_empty() || w_out == 0 {
            return Ok(());
        }
        // SAFETY: lengths, strides, window, rows and scratch size checked above.
        unsafe {
            (self.conv3x3)(
                input, h, w, ld_in, weights, win, act, out, ld_out, rows, scratch,
            )
        };
        Ok(())
    }

    /// Activation out of place: `dst[p * ld_dst + ch] = act(src[p * ld_src + ch])` for
    /// `p in 0..pixels`, `ch in 0..c`.
    pub fn act_f32(
        &self,
        src: &[f32],
        ld_src: usize,
        dst: &mut [f32],
        ld_dst: usize,
        pixels: usize,
        c: usize,
        act: Act,
    ) -> Result<(), KernelError> {
        check_buf("act src", src.len(), pixels, c, ld_src)?;
        check_buf("act dst", dst.len(), pixels, c, ld_dst)?;
        // SAFETY: checked above.
        unsafe { (self.act)(Some(src), ld_src, dst, ld_dst, pixels, c, act) };
        Ok(())
    }

    /// Activation in place on `pixels x c` values with pixel stride `ld`.
    pub fn act_inplace_f32(
        &self,
        x: &mut [f32],
        pixels: usize,
        c: usize,
        ld: usize,
        act: Act,
    ) -> Result<(), KernelError> {
        check_buf("act x", x.len(), pixels, c, ld)?;
        if act == Act::None {
            return Ok(());
        }
        // SAFETY: checked above.
        unsafe { (self.act)(None, 0, x, ld, pixels, c, act) };
        Ok(())
    }

    fn pool(
        &self,
        x: &[f32],
        pixels: usize,
        c: usize,
        ld: usize,
        avg: Option<&mut [f32]>,
        max: Option<&mut [f32]>,
    ) -> Result<(), KernelError> {
        check_buf("pool x", x.len(), pixels, c, ld)?;
        if pixels == 0 {
            return Err(KernelError::ShapeMismatch {
                what: "global pool pixels",
                got: 0,
                expected: 1,
            });
        }
        for o in [&avg, &max].into_iter().flatten() {
            check_buf("pool out", o.len(), 1, c, c)?;
        }
        // SAFETY: checked above.
        unsafe { (self.pool)(x, pixels, c, ld, avg, max) };
        Ok(())
    }

    /// Global average pool: `out[ch] = (sum_p x[p * ld + ch]) / pixels` (`pixels >= 1`,
    /// `out.len() >= c`).
    pub fn global_avg_pool_f32(
        &self,
        x: &[f32],
        pixels: usize,
        c: usize,
        ld: usize,
        out: &mut [f32],
    ) -> Result<(), KernelError> {
        self.pool(x, pixels, c, ld, Some(out), None)
    }

    /// Global max pool: `out[ch] = max_p x[p * ld + ch]`.
    pub fn global_max_pool_f32(
        &self,
        x: &[f32],
        pixels: usize,
        c: usize,
        ld: usize,
        out: &mut [f32],
    ) -> Result<(), KernelError> {
        self.pool(x, pixels, c, ld, None, Some(out))
    }

    /// Average and max pool in one pass (channel attention).
    pub fn global_avg_max_pool_f32(
        &self,
        x: &[f32],
        pixels: usize,
        c: usize,
        ld: usize,
        avg: &mut [f32],
        max: &mut [f32],
    ) -> Result<(), KernelError> {
        self.pool(x, pixels, c, ld, Some(avg), Some(max))
    }

    /// Per-channel scale in place with fused activation (squeeze-excite):
    /// `x[p * ld + ch] = act(x[p * ld + ch] * s[ch])` (`s.len() >= c`).
    pub fn scale_channels_f32(
        &self,
        x: &mut [f32],
        pixels: usize,
        c: usize,
        ld: usize,
        s: &[f32],
        act: Act,
    ) -> Result<(), KernelError> {
        check_buf("scale x", x.len(), pixels, c, ld)?;
        check_buf("scale s", s.len(), 1, c, c)?;
        // SAFETY: checked above.
        unsafe { (self.scale)(x, pixels, c, ld, s, act) };
        Ok(())
    }

    /// Per-channel scale accumulated into another tensor:
    /// `acc[p * ld_acc + ch] (+)= x[p * ld_x + ch] * s[ch]`; `accumulate = false` overwrites
    /// `acc` (first term of a sum), `true` adds to it.
    pub fn scale_channels_add_f32(
        &self,
        x: &[f32],
        ld_x: usize,
        s: &[f32],
        acc: &mut [f32],
        ld_acc: usize,
        pixels: usize,
        c: usize,
        accumulate: bool,
    ) -> Result<(), KernelError> {
        check_buf("scale_add x", x.len(), pixels, c, ld_x)?;
        check_buf("scale_add acc", acc.len(), pixels, c, ld_acc)?;
        check_buf("scale_add s", s.len(), 1, c, c)?;
        // SAFETY: checked above.
        unsafe { (self.scale_add)(x, ld_x, s, acc, ld_acc, pixels, c, accumulate) };
        Ok(())
    }

    /// Residual add in place with fused activation: `x[p * ld_x + ch] = act(x[p * ld_x + ch] +
    /// y[p * ld_y + ch])`.
    pub fn add_f32(
        &self,
        x: &mut [f32],
        ld_x: usize,
        y: &[f32],
        ld_y: usize,
        pixels: usize,
        c: usize,
        act: Act,
    ) -> Result<(), KernelError> {
        check_buf("add x", x.len(), pixels, c, ld_x)?;
        check_buf("add y", y.len(), pixels, c, ld_y)?;
        // SAFETY: checked above.
        unsafe { (self.add)(x, ld_x, y, ld_y, pixels, c, act) };
        Ok(())
    }

    /// Multiply every pixel by its own scalar: `x[p * ld + ch] *= s[p]` (`s.len() >= pixels`),
    /// e.g. the query embedding times its cosine-similarity map.
    pub fn mul_pixel_map_f32(
        &self,
        x: &mut [f32],
        pixels: usize,
        c: usize,
        ld: usize,
        s: &[f32],
    ) -> Result<(), KernelError> {
        check_buf("mul_map x", x.len(), pixels, c, ld)?;
        check_buf("mul_map s", s.len(), 1, pixels, pixels)?;
        // SAFETY: checked above.
        unsafe { (self.mul_map)(x, pixels, c, ld, s) };
        Ok(())
    }

    /// Bilinear resize with PyTorch `F.interpolate(mode="bilinear", align_corners=False)`
    /// semantics for a given output size (scale `in / out` per axis, as with `size=` or with
    /// `scale_factor=` for integer factors): source coordinate `(dst + 0.5) * in / out - 0.5`
    /// clamped to `>= 0`, `i0 = min(floor(src), in - 1)`, `i1 = min(i0 + 1, in - 1)`,
    /// `l1 = clamp(src - i0, 0, 1)`, `l0 = 1 - l1`; an axis with `in == out` is copied;
    /// `out = l0y * (x00 * l0x + x01 * l1x) + l1y * (x10 * l0x + x11 * l1x)`, without FMA, so
    /// every ISA gives the same bits. Against PyTorch 2.x on the CPU the results agree to about
    /// one ulp (max abs error 4.8e-7 for values in [-2, 2] on `fixtures/kernels/`): the
    /// indices and weights are PyTorch's, its rounding order is not reproduced.
    ///
    /// `input`: `h_in x w_in` pixels of `c` channels, stride `ld_in`; output `h_out x w_out`,
    /// rows `rows` computed, `out` starts at output pixel `(rows.start, 0)`, stride `ld_out`.
    pub fn resize_bilinear_f32(
        &self,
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
    ) -> Result<(), KernelError> {
        if h_in == 0 || w_in == 0 {
            return Err(KernelError::ShapeMismatch {
                what: "resize input size",
                got: 0,
                expected: 1,
            });
        }
        check_buf("resize input", input.len(), h_in * w_in, c, ld_in)?;
        check_rows(&rows, h_out)?;
        check_buf("resize out", out.len(), rows.len() * w_out, c, ld_out)?;
        if rows.is_empty() || w_out == 0 || c == 0 {
            return Ok(());
        }
        // SAFETY: checked above.
        unsafe { (self.resize)(input, h_in, w_in, c, ld_in, out, h_out, w_out, ld_out, rows) };
        Ok(())
    }

    /// Cosine similarity of `r[0..c]` with every pixel, PyTorch 2.x `CosineSimilarity(dim=1,
    /// eps)` semantics with `eps = 1e-8`: each norm is clamped separately,
    /// `out[p] = sum_ch (x[p, ch] / max(||x_p||, eps)) * (r[ch] / max(||r||, eps))`.
    /// `out.len() >= pixels`.
    pub fn cosine_similarity_f32(
        &self,
        x: &[f32],
        pixels: usize,
        c: usize,
        ld: usize,
        r: &[f32],
        out: &mut [f32],
    ) -> Result<(), KernelError> {
        check_buf("cosine x", x.len(), pixels, c, ld)?;
        check_buf("cosine r", r.len(), 1, c, c)?;
        check_buf("cosine out", out.len(), 1, pixels, pixels)?;
        // SAFETY: checked above.
        unsafe { (self.cosine)(x, pixels, c, ld, r, out) };
        Ok(())
    }
}
