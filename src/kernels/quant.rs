//! Post-training int8 quantisation of a GEMM / 1x1 convolution: the quantised weights
//! ([`QuantWeights`]), the input's affine quantisation ([`QuantParams`]) and the scalar reference
//! of the quantised GEMM ([`gemm_q8`]), which the SIMD bodies equal bit for bit.
//!
//! # Scheme
//! * **Input** (activations), per tensor, asymmetric u8: `q = clamp(round_even(x * (1 / s) + zp),
//!   0, 255)`, with `s` and `zp` from a calibrated range ([`QuantParams::from_range`]; a range
//!   that starts at 0, e.g. after ReLU6, gets `zp = 0`).
//! * **Weights**, per output channel, symmetric: `qw = round(w / sw)`, `sw = max|w| / 63`. Seven
//!   bits, not eight: AVX2 has no u8 x i8 dot product into 32 bits, and `vpmaddubsw` adds two
//!   u8 x i8 products into a saturating i16. With `|qw| <= 63` the pair is at most `2 * 255 * 63 =
//!   32130 < 32767`, so it never saturates and every set computes the exact integer sum (oneDNN
//!   and OpenVINO make the same choice on CPUs without VNNI).
//! * **Accumulation** in i32, exact: `acc = sum_k q[k] * qw[k, j]`.
//! * **Output**, fp32, fused: `y = act(fma(acc as f32, s * sw[j], b'[j]) [+ c])`, where `b'[j] =
//!   b[j] - s * sw[j] * zp * sum_k qw[k, j]` folds the zero point into the bias. The activation
//!   runs in the SIMD sets' operation order (h-sigmoid multiplies by 1/6), so the scalar
//!   reference gives the same bits.
//!
//! The input is quantised inside the GEMM, a block of rows at a time into a buffer on the stack,
//! so a quantised layer takes and returns the same f32 tensors as the fp32 one. Rows quantised
//! beforehand ([`quantize_act_rows`], fused with an activation) can be passed instead
//! ([`Q8Rows::U8`], `Kernels::gemm_q8_u8`): the same codes, so the same bits.
//!
//! # Layout
//! `k` is padded to a multiple of 4 and `n` to a multiple of 8 (zero weights). Panel `p` holds
//! columns `8p .. 8p + 8`; inside it, group `g` holds 32 bytes, `[col][k = 4g .. 4g + 4]`:
//! `panels[((p * kp / 4) + g) * 32 + col * 4 + t] = qw[4g + t, 8p + col]`. A broadcast of the
//! four input bytes `q[4g .. 4g + 4]` times that vector (`vpmaddubsw`, then `vpmaddwd` with ones)
//! gives the eight columns' partial sums in i32 lanes.

use super::{Act, KernelError};

/// Largest weight magnitude after quantisation (7 bits: see the module docs).
pub const QW_MAX: i32 = 63;
/// Largest `k` a quantised GEMM takes (the stack buffer of quantised input rows).
pub const K_MAX: usize = 4096;
/// Bytes of quantised input rows a GEMM call holds on its stack.
pub(super) const ROW_BUF: usize = 16 * 1024;

/// Affine u8 quantisation of a tensor: `x ~ (q - zero_point) * scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuantParams {
    /// Step between two codes (> 0, finite).
    pub scale: f32,
    /// The code of 0.0 (0 ..= 255).
    pub zero_point: u8,
}

impl QuantParams {
    /// Parameters covering `[min, max]` widened to contain 0 (so 0.0, the zero padding and a
    /// ReLU's floor, is exact). A range of width 0 gets a scale of 1.
    pub fn from_range(min: f32, max: f32) -> Result<Self, KernelError> {
        if !min.is_finite() || !max.is_finite() || min > max {
            return Err(KernelError::BadQuantRange { min, max });
        }
        let (lo, hi) = (min.min(0.0) as f64, max.max(0.0) as f64);
        if hi - lo <= 0.0 {
            return Ok(Self {
                scale: 1.0,
                zero_point: 0,
            });
        }
        let scale = (hi - lo) / 255.0;
        let zp = (-lo / scale).round().clamp(0.0, 255.0);
        Ok(Self {
            scale: scale as f32,
            zero_point: zp as u8,
        })
    }

    /// The code of `x` (the reference every set's input quantisation equals).
    #[inline]
    pub fn quantize(&self, x: f32) -> u8 {
        quantize_one(x, 1.0 / self.scale, self.zero_point as f32)
    }
}

#[inline]
fn quantize_one(x: f32, inv: f32, zp: f32) -> u8 {
    // Multiply, add, clamp, round half to even: the order of the SIMD bodies (`vmulps`,
    // `vaddps`, `vmaxps`/`vminps`, `vcvtps2dq`). A NaN input becomes 0 there and here.
    let v = x * inv + zp;
    if v.is_nan() {
        return 0;
    }
    v.clamp(0.0, 255.0).round_ties_even() as u8
}

/// A quantised GEMM right-hand side `W[k, n]` with its input quantisation and fused
/// dequantisation (see the module docs for the layout).
#[derive(Debug, Clone, PartialEq)]
pub struct QuantWeights {
    pub(super) k: usize,
    pub(super) n: usize,
    /// `k` rounded up to a multiple of 4.
    pub(super) kp: usize,
    /// `n` rounded up to a multiple of 8.
    pub(super) np: usize,
    pub(super) panels: Vec<i8>,
    /// Per column: `input.scale * sw[j]` (zero past `n`).
    pub(super) scale: Vec<f32>,
    /// Per column: the bias with the zero point folded in (zero past `n`).
    pub(super) bias: Vec<f32>,
    /// `1 / input.scale`.
    pub(super) inv_in: f32,
    /// `input.zero_point` as f32.
    pub(super) zp: f32,
    input: QuantParams,
    /// Per column weight scale `sw[j]`.
    wscale: Vec<f32>,
}

impl QuantWeights {
    /// Columns per panel.
    pub const PANEL: usize = 8;

    /// Quantise a row-major `k x n` matrix `w_kn[kk * n + j]` (input channel `kk`, output `j`)
    /// with its bias (absent: zeros), for inputs quantised by `input`.
    pub fn from_kn(
        w_kn: &[f32],
        k: usize,
        n: usize,
        bias: Option<&[f32]>,
        input: QuantParams,
    ) -> Result<Self, KernelError> {
        if k == 0 || n == 0 {
            return Err(KernelError::ShapeMismatch {
                what: "QuantWeights dimension (k or n)",
                got: 0,
                expected: 1,
            });
        }
        if k > K_MAX {
            return Err(KernelError::ShapeMismatch {
                what: "QuantWeights k (at most K_MAX)",
                got: k,
                expected: K_MAX,
            });
        }
        if w_kn.len() != k * n {
            return Err(KernelError::ShapeMismatch {
                what: "QuantWeights::from_kn weights",
                got: w_kn.len(),
                expected: k * n,
            });
        }
        if let Some(b) = bias {
            if b.len() != n {
                return Err(KernelError::ShapeMismatch {
                    what: "QuantWeights bias",
                    got: b.len(),
                    expected: n,
                });
            }
        }
        if !(input.scale.is_finite() && input.scale > 0.0) {
            return Err(KernelError::BadQuantRange {
                min: input.scale,
                max: input.scale,
            });
        }
        if let Some(bad) = w_kn
            .iter()
            .chain(bias.unwrap_or(&[]))
            .find(|v| !v.is_finite())
        {
            return Err(KernelError::NonFiniteWeight { value: *bad });
        }
        let (kp, np) = (k.div_ceil(4) * 4, n.div_ceil(Self::PANEL) * Self::PANEL);
        let mut panels = vec![0i8; kp * np];
        let mut scale = vec![0.0f32; np];
        let mut bias_p = vec![0.0f32; np];
        let mut wscale = vec![0.0f32; n];
        let zp = input.zero_point as f64;
        for j in 0..n {
            let amax = (0..k)
                .map(|kk| w_kn[kk * n + j].abs())
                .fold(0.0f32, f32::max);
            let sw = if amax > 0.0 {
                amax as f64 / QW_MAX as f64
            } else {
                1.0
            };
            let (p, col) = (j / Self::PANEL, j % Self::PANEL);
            let mut colsum = 0i64;
            for kk in 0..k {
                let q = (w_kn[kk * n + j] as f64 / sw)
                    .round()
                    .clamp(-QW_MAX as f64, QW_MAX as f64) as i8;
                colsum += q as i64;
                panels[((p * kp / 4) + kk / 4) * 32 + col * 4 + kk % 4] = q;
            }
            let s = input.scale as f64 * sw;
            let b = bias.map_or(0.0, |b| b[j] as f64);
            wscale[j] = sw as f32;
            scale[j] = s as f32;
            bias_p[j] = (b - s * zp * colsum as f64) as f32;
        }
        Ok(Self {
            k,
            n,
            kp,
            np,
            panels,
            scale,
            bias: bias_p,
            inv_in: 1.0 / input.scale,
            zp: input.zero_point as f32,
            input,
            wscale,
        })
    }

    /// Inner dimension (input channels).
    pub fn k(&self) -> usize {
        self.k
    }

    /// Output columns (output channels).
    pub fn n(&self) -> usize {
        self.n
    }

    /// The input quantisation.
    pub fn input(&self) -> QuantParams {
        self.input
    }

    /// Quantised weight `qw[kk, j]`.
    pub fn get(&self, kk: usize, j: usize) -> i8 {
        let (p, col) = (j / Self::PANEL, j % Self::PANEL);
        self.panels[((p * self.kp / 4) + kk / 4) * 32 + col * 4 + kk % 4]
    }

    /// The weight scale of column `j` (`W[kk, j] ~ qw[kk, j] * weight_scale(j)`).
    pub fn weight_scale(&self, j: usize) -> f32 {
        self.wscale[j]
    }

    /// The bytes a quantised GEMM reads from each u8 input row: `k` rounded up to 4 (a
    /// stride for buffers of quantised rows, [`Kernels::gemm_q8_u8`]).
    ///
    /// [`Kernels::gemm_q8_u8`]: super::Kernels::gemm_q8_u8
    pub fn row_bytes(&self) -> usize {
        self.kp
    }

    /// Rows of quantised input one block of the GEMM holds (a multiple of 4, 4 to 16).
    pub(super) fn block_rows(&self) -> usize {
        ((ROW_BUF / self.kp) / 4 * 4).clamp(4, 16)
    }
}

/// Quantise `rows` rows of `w.k` floats (stride `lda`) into `buf` (stride `w.kp`, padding 0).
pub(super) fn quantize_rows(a: &[f32], lda: usize, rows: usize, w: &QuantWeights, buf: &mut [u8]) {
    for r in 0..rows {
        let src = &a[r * lda..r * lda + w.k];
        let dst = &mut buf[r * w.kp..(r + 1) * w.kp];
        for (d, &x) in dst.iter_mut().zip(src) {
            *d = quantize_one(x, w.inv_in, w.zp);
        }
        dst[w.k..].fill(0);
    }
}

/// The epilogue's activation in the SIMD sets' operation order (`simd::act_v`: h-sigmoid
/// multiplies by 1/6). Its input is finite (an integer sum times a finite scale plus a finite
/// bias), where `clamp` equals the SIMD sets' max-then-min.
#[inline]
pub(super) fn act_q(x: f32, act: Act) -> f32 {
    let hsig = |x: f32| (x + 3.0).clamp(0.0, 6.0) * (1.0 / 6.0);
    match act {
        Act::None => x,
        Act::Relu => x.max(0.0),
        Act::Relu6 => x.clamp(0.0, 6.0),
        Act::HardSwish => x * hsig(x),
        Act::HardSigmoid => hsig(x),
        // Not offered to quantised layers (`supports_act`); the reference keeps the formula.
        Act::Sigmoid => 1.0 / (1.0 + (-x).exp()),
    }
}

/// Whether a quantised GEMM may fuse `act` (every set gives the same bits for these).
pub fn supports_act(act: Act) -> bool {
    !matches!(act, Act::Sigmoid)
}

/// The rows a quantised GEMM multiplies: floats it quantises itself with the weights' input
/// parameters, or codes already quantised with them ([`quantize_act_rows`]), `m` rows at stride
/// `lda`. A u8 row is read for `kp` bytes (`k` rounded up to 4): the bytes past `k` meet zero
/// weights, so whatever they hold adds nothing.
#[derive(Debug, Clone, Copy)]
pub(super) enum Q8Rows<'a> {
    /// Float rows (`lda >= k`).
    F32(&'a [f32], usize),
    /// Quantised rows (`lda >= k`, `kp` bytes readable from every row's start).
    U8(&'a [u8], usize),
}

/// Reference of the fused activation and input quantisation: `dst[p, ch] = q(act(src[p,
/// ch]))` with `q` as [`QuantParams::quantize`] and the scalar set's activation, so the codes
/// equal the scalar activation kernel followed by the GEMM's own quantisation.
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
    let (inv, zp) = (1.0 / q.scale, q.zero_point as f32);
    for p in 0..pixels {
        let (s, d) = (&src[p * ld_src..p * ld_src + c], &mut dst[p * ld_dst..]);
        for (d, &x) in d.iter_mut().zip(s) {
            *d = quantize_one(act.apply(x), inv, zp);
        }
    }
}

/// Reference quantised GEMM: `c[p, j] = act(fma(acc as f32, scale[j], bias[j]) [+ c[p, j]])`
/// with `acc = sum_kk q(a[p, kk]) * qw[kk, j]` in i32 (see the module docs).
pub(super) unsafe fn gemm_q8(
    m: usize,
    a: Q8Rows<'_>,
    w: &QuantWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let mut buf = [0u8; K_MAX];
    for p in 0..m {
        let row: &[u8] = match a {
            Q8Rows::F32(a, lda) => {
                quantize_rows(&a[p * lda..], lda, 1, w, &mut buf);
                &buf
            }
            Q8Rows::U8(a, lda) => &a[p * lda..],
        };
        for j in 0..w.n {
            let acc: i32 = (0..w.k)
                .map(|kk| row[kk] as i32 * w.get(kk, j) as i32)
                .sum();
            let mut y = (acc as f32).mul_add(w.scale[j], w.bias[j]);
            if accumulate {
                y += c[p * ldc + j];
            }
            c[p * ldc + j] = act_q(y, act);
        }
    }
}
