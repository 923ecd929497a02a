//! Network layers with BatchNorm already folded in and weights repacked for the NHWC loops of
//! [`super::ops`]: convolutions (pointwise, depthwise, dense via im2col) with fused bias and
//! activation, and squeeze-excite. Each layer is built once from PyTorch-layout tensors
//! (`[cout, cin/groups, k, k]`) and then only reads its inputs and writes caller-owned buffers.

use super::ops::{self, kernel_act, Ctx, Geom};
use super::weights::{fold_bn, WeightStore};
use super::{GemmChoice, NnError};
use crate::kernels::{Conv3x3Weights, DepthwiseWeights, PackedWeights, QuantParams, QuantWeights};

/// Activation functions of the supported networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Act {
    /// None.
    Identity,
    /// max(x, 0).
    Relu,
    /// min(max(x, 0), 6).
    Relu6,
    /// x * relu6(x + 3) / 6.
    HSwish,
    /// relu6(x + 3) / 6.
    HSigmoid,
    /// 1 / (1 + exp(-x)).
    Sigmoid,
}

impl Act {
    /// Apply to one value.
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Act::Identity => x,
            Act::Relu => x.max(0.0),
            Act::Relu6 => x.clamp(0.0, 6.0),
            Act::HSwish => x * ((x + 3.0).clamp(0.0, 6.0) / 6.0),
            Act::HSigmoid => (x + 3.0).clamp(0.0, 6.0) / 6.0,
            Act::Sigmoid => 1.0 / (1.0 + (-x).exp()),
        }
    }
}

/// Spatial padding rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Padding {
    /// PyTorch's symmetric zero padding of `(k - 1) / 2` on every side.
    Symmetric,
    /// TensorFlow "SAME": output ceil(n / s), padding split with the extra pixel after.
    Same,
}

/// The three convolution shapes of the supported networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConvKind {
    /// 1x1, stride 1: a GEMM over pixels. Weights `[cin][cout]`.
    Pointwise,
    /// One filter per channel (`groups = channels`). Weights `[k*k][c]`.
    Depthwise,
    /// Full k x k convolution via im2col + GEMM. Weights `[k*k*cin][cout]` in (ky, kx, ci) order.
    Dense,
}

/// A convolution with folded BatchNorm, bias and a fused activation.
#[derive(Debug, Clone)]
pub struct Conv2d {
    /// Shape class.
    pub kind: ConvKind,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel side.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Padding rule.
    pub padding: Padding,
    /// Activation after bias.
    pub act: Act,
    /// Repacked weights (layout depends on `kind`).
    pub weight: Vec<f32>,
    /// Bias (BatchNorm shift folded in).
    pub bias: Vec<f32>,
    /// The kernels' GEMM weights (pointwise and dense).
    packed: Option<PackedWeights>,
    /// The kernels' depthwise weights (k = 3 or 5, either padding: the kernels take the padding
    /// before; other sizes run the loop of `ops`).
    dw: Option<DepthwiseWeights>,
    /// The kernels' dense 3x3 weights (either padding; other sizes use im2col + GEMM).
    conv3: Option<Conv3x3Weights>,
    /// The weight tensor's name in the model file (empty for layers built from parts): the key
    /// of its calibrated input range (`mosts.int8`).
    name: String,
    /// Int8 weights with the input's quantisation, when the engine runs this layer in int8
    /// ([`quantize`](Self::quantize)).
    quant: Option<QuantWeights>,
}

/// Fewest input channels of a dense convolution that int8 runs (the RGB stem, 3 channels, stays
/// fp32: its GEMM is 27 deep, and its input is the image).
pub const INT8_DENSE_MIN_CIN: usize = 16;

fn kerr(layer: &'static str) -> impl Fn(crate::kernels::KernelError) -> NnError {
    move |source| NnError::Kernel { layer, source }
}

/// How to read a convolution from a weight file.
#[derive(Debug, Clone, Copy)]
pub struct ConvSpec<'a> {
    /// The conv weight name.
    pub weight: &'a str,
    /// The BatchNorm prefix that follows it, if any.
    pub bn: Option<&'a str>,
    /// The conv's own bias name, if it has one.
    pub bias: Option<&'a str>,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel side.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Depthwise (`groups = cin = cout`).
    pub depthwise: bool,
    /// Padding rule.
    pub padding: Padding,
    /// Activation.
    pub act: Act,
}

impl Conv2d {
    /// Read, fold and repack a convolution.
    pub fn load(ws: &mut WeightStore, s: ConvSpec<'_>) -> Self {
        let per_group_in = if s.depthwise { 1 } else { s.cin };
        let mut w = ws.take(s.weight, &[s.cout, per_group_in, s.k, s.k]);
        let mut b = match s.bias {
            Some(name) => ws.take(name, &[s.cout]),
            None => vec![0.0; s.cout],
        };
        if let Some(prefix) = s.bn {
            let bn = ws.take_bn(prefix, s.cout);
            fold_bn(&mut w, &mut b, &bn);
        }
        let kind = if s.depthwise {
            ConvKind::Depthwise
        } else if s.k == 1 && s.stride == 1 {
            ConvKind::Pointwise
        } else {
            ConvKind::Dense
        };
        let mut conv =
            Self::from_torch(kind, s.cin, s.cout, s.k, s.stride, s.padding, s.act, &w, b);
        conv.name = s.weight.to_string();
        conv
    }

    /// The weight tensor's name (the key of the layer's calibrated input range).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Name a layer built with [`from_torch`](Self::from_torch).
    pub fn set_name(&mut self, name: impl Into<String>) {
        self.name = name.into();
    }

    /// Whether int8 can run this layer: a 1x1 convolution (GEMM), or a dense k x k convolution
    /// on a feature map (at least [`INT8_DENSE_MIN_CIN`] input channels: not the RGB stem) run as
    /// im2col + GEMM, with more than one output channel (the decoder's last 1x1 is a dot
    /// product), an activation the quantised GEMM fuses exactly, and `k * k * cin` within the
    /// kernels' limit.
    pub fn supports_int8(&self) -> bool {
        let shape = match self.kind {
            ConvKind::Pointwise => true,
            ConvKind::Dense => self.cin >= INT8_DENSE_MIN_CIN,
            ConvKind::Depthwise => false,
        };
        shape
            && self.cout > 1
            && self.gemm_k() <= crate::kernels::QUANT_K_MAX
            && crate::kernels::quant_supports_act(kernel_act(self.act))
    }

    /// The GEMM's inner dimension: `cin` for a 1x1, `k * k * cin` for im2col.
    fn gemm_k(&self) -> usize {
        match self.kind {
            ConvKind::Dense => self.k * self.k * self.cin,
            _ => self.cin,
        }
    }

    /// Run this layer in int8 from now on, its input quantised over the calibrated range
    /// `[min, max]`; weights quantised per output channel (after BatchNorm folding). Returns
    /// `false` (and changes nothing) for a layer int8 does not run ([`supports_int8`]).
    ///
    /// [`supports_int8`]: Self::supports_int8
    pub fn quantize(&mut self, min: f32, max: f32) -> Result<bool, crate::kernels::KernelError> {
        if !self.supports_int8() {
            return Ok(false);
        }
        let input = QuantParams::from_range(min, max)?;
        self.quant = Some(QuantWeights::from_kn(
            &self.weight,
            self.gemm_k(),
            self.cout,
            Some(&self.bias),
            input,
        )?);
        Ok(true)
    }

    /// Whether the layer runs in int8.
    pub fn is_quantized(&self) -> bool {
        self.quant.is_some()
    }

    /// The quantisation of this layer's input and the bytes per input row its GEMM reads
    /// ([`QuantWeights::row_bytes`]), for a quantised 1x1 convolution (whose input can then be
    /// handed over as codes, [`forward_u8`](Self::forward_u8)); `None` otherwise.
    pub fn u8_input(&self) -> Option<(QuantParams, usize)> {
        match (&self.quant, self.kind) {
            (Some(q), ConvKind::Pointwise) => Some((q.input(), q.row_bytes())),
            _ => None,
        }
    }

    /// A quantised 1x1 convolution on input rows already quantised with its input parameters
    /// ([`u8_input`](Self::u8_input), e.g. by `Kernels::quantize_act_u8`): `npix` rows of
    /// `cin` codes at stride `ld_in` (each read for `row_bytes`). The same bits as
    /// [`forward`](Self::forward) on the floats the codes came from. Split over threads like
    /// `forward`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_u8(
        &self,
        ctx: &Ctx,
        input: &[u8],
        npix: usize,
        ld_in: usize,
        out: &mut [f32],
        ld_out: usize,
    ) -> Result<(), NnError> {
        let q = match (&self.quant, self.kind) {
            (Some(q), ConvKind::Pointwise) => q,
            _ => {
                return Err(kerr("int8 gemm (u8 input)")(
                    crate::kernels::KernelError::ShapeMismatch {
                        what: "u8 input to a layer that is not a quantised 1x1 convolution",
                        got: 0,
                        expected: 1,
                    },
                ))
            }
        };
        let err = std::sync::Mutex::new(None);
        let act = kernel_act(self.act);
        ops::par_rows(
            ctx,
            npix,
            ld_out,
            npix * self.cin * self.cout,
            out,
            |rows, out| {
                let a = &input[(rows.start * ld_in).min(input.len())..];
                if let Err(e) =
                    ctx.kernels
                        .gemm_q8_u8(rows.len(), a, ld_in, q, act, out, ld_out, false)
                {
                    *err.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                }
            },
        );
        match err.into_inner().unwrap_or_else(|p| p.into_inner()) {
            Some(e) => Err(kerr("int8 gemm (u8 input)")(e)),
            None => Ok(()),
        }
    }

    /// Build from a folded PyTorch-layout weight `[cout, cin/groups, k, k]` and bias.
    #[allow(clippy::too_many_arguments)]
    pub fn from_torch(
        kind: ConvKind,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        padding: Padding,
        act: Act,
        w: &[f32],
        bias: Vec<f32>,
    ) -> Self {
        let kk = k * k;
        let mut weight = vec![0.0; w.len()];
        match kind {
            ConvKind::Pointwise => {
                for o in 0..cout {
                    for i in 0..cin {
                        weight[i * cout + o] = w[o * cin + i];
                    }
                }
            }
            ConvKind::Depthwise => {
                for ch in 0..cout {
                    for t in 0..kk {
                        weight[t * cout + ch] = w[ch * kk + t];
                    }
                }
            }
            ConvKind::Dense => {
                for o in 0..cout {
                    for ci in 0..cin {
                        for t in 0..kk {
                            weight[(t * cin + ci) * cout + o] = w[(o * cin + ci) * kk + t];
                        }
                    }
                }
            }
        }
        // Packing cannot fail for the shapes built here (lengths match by construction); a
        // failure leaves the layer on the loops of `ops`.
        let (packed, dw) = match kind {
            ConvKind::Pointwise | ConvKind::Dense => (
                PackedWeights::from_kn(&weight, kk * cin, cout, Some(&bias)).ok(),
                None,
            ),
            // Both paddings: the kernels take the padding before the first row and column
            // (TF "SAME" at stride 2 pads less before than after: EfficientNet-Lite0's
            // stride-2 depthwise layers), and their output size equals `geom`'s for odd k.
            ConvKind::Depthwise if k == 3 || k == 5 => (
                None,
                DepthwiseWeights::from_pytorch(w, cout, k, Some(&bias)).ok(),
            ),
            ConvKind::Depthwise => (None, None),
        };
        let conv3 = (kind == ConvKind::Dense && k == 3)
            .then(|| Conv3x3Weights::from_pytorch(w, cout, cin, Some(&bias)).ok())
            .flatten();
        Self {
            kind,
            cin,
            cout,
            k,
            stride,
            padding,
            act,
            weight,
            bias,
            packed,
            dw,
            conv3,
            name: String::new(),
            quant: None,
        }
    }

    /// `out[p] = act(W x[p] + b)` for `npix` rows of `k = weight rows` inputs (pointwise or
    /// im2col'ed dense).
    #[allow(clippy::too_many_arguments)]
    fn gemm(
        &self,
        ctx: &Ctx,
        npix: usize,
        kdim: usize,
        a: &[f32],
        lda: usize,
        out: &mut [f32],
        ld_out: usize,
    ) -> Result<(), NnError> {
        let err = std::sync::Mutex::new(None);
        ops::par_rows(
            ctx,
            npix,
            ld_out,
            npix * kdim * self.cout,
            out,
            |rows, out| {
                let (m, a) = (rows.len(), &a[rows.start * lda..]);
                if let (Some(q), true) = (&self.quant, kdim == self.gemm_k()) {
                    let act = kernel_act(self.act);
                    if let Err(e) = ctx
                        .kernels
                        .gemm_q8_f32(m, a, lda, q, act, out, ld_out, false)
                    {
                        *err.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                    }
                    return;
                }
                match (&self.packed, ctx.gemm) {
                    (Some(p), GemmChoice::Kernels) => {
                        if let Err(e) =
                            ctx.kernels
                                .gemm_f32(m, a, lda, p, kernel_act(self.act), out, ld_out)
                        {
                            *err.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                        }
                    }
                    _ => {
                        ops::gemm(m, kdim, self.cout, a, lda, &self.weight, out, ld_out, false);
                        ops::bias_act(out, m, ld_out, &self.bias, self.act);
                    }
                }
            },
        );
        match err.into_inner().unwrap_or_else(|p| p.into_inner()) {
            Some(e) => Err(kerr("gemm")(e)),
            None => Ok(()),
        }
    }

    /// Pointwise only: `out = act(out + W x + b)` (decoder skip branch), through the kernels'
    /// accumulating GEMM (split over threads like [`forward`](Self::forward)). `tmp` is no
    /// longer used (the GEMM accumulates into `out`); it is kept so callers need not change.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_accumulate(
        &self,
        ctx: &Ctx,
        input: &[f32],
        npix: usize,
        ld_in: usize,
        out: &mut [f32],
        ld_out: usize,
        _tmp: &mut [f32],
    ) -> Result<(), NnError> {
        super::calibrate::observe(&self.name, input, npix, self.cin, ld_in);
        let packed = match ctx.gemm {
            GemmChoice::Kernels => self.packed.as_ref(),
            GemmChoice::Faer => None,
        };
        if self.quant.is_none() && packed.is_none() {
            ops::gemm(
                npix,
                self.cin,
                self.cout,
                input,
                ld_in,
                &self.weight,
                out,
                ld_out,
                true,
            );
            ops::bias_act(out, npix, ld_out, &self.bias, self.act);
            return Ok(());
        }
        // The kernels' accumulating GEMM, int8 where the layer is quantised.
        let err = std::sync::Mutex::new(None);
        let act = kernel_act(self.act);
        let macs = npix * self.cin * self.cout;
        ops::par_rows(ctx, npix, ld_out, macs, out, |rows, out| {
            let (m, a) = (rows.len(), &input[rows.start * ld_in..]);
            let r = match (&self.quant, packed) {
                (Some(q), _) => ctx
                    .kernels
                    .gemm_q8_f32(m, a, ld_in, q, act, out, ld_out, true),
                (None, Some(p)) => ctx.kernels.gemm_acc_f32(m, a, ld_in, p, act, out, ld_out),
                (None, None) => Ok(()),
            };
            if let Err(e) = r {
                *err.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
            }
        });
        let what = if self.quant.is_some() {
            "int8 gemm (accumulate)"
        } else {
            "gemm (accumulate)"
        };
        match err.into_inner().unwrap_or_else(|p| p.into_inner()) {
            Some(e) => Err(kerr(what)(e)),
            None => Ok(()),
        }
    }

    /// Whether [`forward_depthwise_band`](Self::forward_depthwise_band) can run this layer (a
    /// depthwise conv on the kernels' weights).
    pub fn supports_depthwise_band(&self) -> bool {
        self.kind == ConvKind::Depthwise && self.dw.is_some()
    }

    /// Depthwise only: output rows `rows` of an `h x w` input of which `band` holds the rows
    /// from `in_row0` on (every row those outputs read; see `Kernels::depthwise_rows_f32`).
    /// `out` starts at output row `rows.start`, pixel stride `ld_out`. Split over threads by
    /// rows. For running a block in row strips so the expanded tensor stays in cache.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_depthwise_band(
        &self,
        ctx: &Ctx,
        band: &[f32],
        in_row0: usize,
        h: usize,
        w: usize,
        ld_in: usize,
        out: &mut [f32],
        ld_out: usize,
        rows: std::ops::Range<usize>,
    ) -> Result<(), NnError> {
        let Some(dw) = self
            .dw
            .as_ref()
            .filter(|_| self.kind == ConvKind::Depthwise)
        else {
            return Err(NnError::Kernel {
                layer: "depthwise band",
                source: crate::kernels::KernelError::ShapeMismatch {
                    what: "depthwise band on a layer without kernel depthwise weights (k)",
                    got: self.k,
                    expected: 3,
                },
            });
        };
        let g = self.geom(h, w);
        let err = std::sync::Mutex::new(None);
        let macs = rows.len() * g.ow * self.cout * self.k * self.k * 8;
        let act = kernel_act(self.act);
        ops::par_rows(ctx, rows.len(), g.ow * ld_out, macs, out, |r, out| {
            let r = rows.start + r.start..rows.start + r.end;
            if let Err(e) = ctx.kernels.depthwise_rows_padded_f32(
                band,
                in_row0,
                h,
                w,
                ld_in,
                dw,
                g.window(),
                act,
                out,
                ld_out,
                r,
            ) {
                *err.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
            }
        });
        match err.into_inner().unwrap_or_else(|p| p.into_inner()) {
            Some(e) => Err(kerr("depthwise band")(e)),
            None => Ok(()),
        }
    }

    /// Output side and padding before for an input side `n`.
    pub fn out_side(&self, n: usize) -> (usize, usize) {
        match self.padding {
            Padding::Symmetric => {
                let p = (self.k - 1) / 2;
                ((n + 2 * p - self.k) / self.stride + 1, p)
            }
            Padding::Same => {
                let out = n.div_ceil(self.stride);
                let total = ((out - 1) * self.stride + self.k).saturating_sub(n);
                (out, total / 2)
            }
        }
    }

    /// The geometry for an `h x w` input.
    pub fn geom(&self, h: usize, w: usize) -> Geom {
        let (oh, pad_t) = self.out_side(h);
        let (ow, pad_l) = self.out_side(w);
        Geom {
            h,
            w,
            oh,
            ow,
            k: self.k,
            s: self.stride,
            pad_t,
            pad_l,
        }
    }

    /// im2col scratch length needed for an `h x w` input (0 unless dense).
    pub fn scratch_len(&self, h: usize, w: usize) -> usize {
        match self.kind {
            ConvKind::Dense => {
                let g = self.geom(h, w);
                let im2col = g.oh * g.ow * self.k * self.k * self.cin;
                im2col.max(self.conv3.as_ref().map_or(0, |c| c.scratch_len()))
            }
            _ => 0,
        }
    }

    /// Run on an `h x w` NHWC input with pixel stride `ld_in`; writes `oh x ow x cout` with pixel
    /// stride `ld_out`. Returns (oh, ow).
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        ctx: &Ctx,
        input: &[f32],
        h: usize,
        w: usize,
        ld_in: usize,
        out: &mut [f32],
        ld_out: usize,
        scratch: &mut [f32],
    ) -> Result<(usize, usize), NnError> {
        let g = self.geom(h, w);
        let npix = g.oh * g.ow;
        // Calibration: every 1x1's input, and every dense conv's int8 can run.
        if self.kind == ConvKind::Pointwise || self.supports_int8() {
            super::calibrate::observe(&self.name, input, h * w, self.cin, ld_in);
        }
        match self.kind {
            ConvKind::Pointwise => self.gemm(ctx, npix, self.cin, input, ld_in, out, ld_out)?,
            ConvKind::Depthwise => match &self.dw {
                Some(dw) => {
                    let err = std::sync::Mutex::new(None);
                    // Depthwise is memory-bound: weigh its work more before splitting.
                    let macs = npix * self.cout * self.k * self.k * 8;
                    ops::par_rows(ctx, g.oh, g.ow * ld_out, macs, out, |rows, out| {
                        let act = kernel_act(self.act);
                        if let Err(e) = ctx.kernels.depthwise_rows_padded_f32(
                            input,
                            0,
                            h,
                            w,
                            ld_in,
                            dw,
                            g.window(),
                            act,
                            out,
                            ld_out,
                            rows,
                        ) {
                            *err.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                        }
                    });
                    if let Some(e) = err.into_inner().unwrap_or_else(|p| p.into_inner()) {
                        return Err(kerr("depthwise")(e));
                    }
                }
                None => ops::depthwise(
                    input,
                    ld_in,
                    g,
                    self.cout,
                    &self.weight,
                    &self.bias,
                    self.act,
                    out,
                    ld_out,
                ),
            },
            ConvKind::Dense => match (&self.conv3, ctx.gemm) {
                _ if self.quant.is_some() => {
                    // Int8: im2col, then the quantised GEMM. Padding taps are 0.0, which every
                    // calibrated range contains (and quantises exactly).
                    let kk = self.gemm_k();
                    ops::im2col(input, ld_in, g, self.cin, scratch);
                    self.gemm(ctx, npix, kk, scratch, kk, out, ld_out)?;
                }
                (Some(c3), GemmChoice::Kernels) => {
                    // One scratch block per task: rows split over as many tasks as fit.
                    let per = c3.scratch_len().max(1);
                    let max_tasks = scratch.len() / per;
                    let blocks: [std::sync::Mutex<Option<&mut [f32]>>;
                        crate::kernels::pool::MAX_TASKS] =
                        std::array::from_fn(|_| std::sync::Mutex::new(None));
                    for (slot, block) in blocks.iter().zip(scratch.chunks_mut(per)) {
                        *slot.lock().unwrap_or_else(|p| p.into_inner()) = Some(block);
                    }
                    let err = std::sync::Mutex::new(None);
                    let macs = npix * 9 * self.cin * self.cout;
                    let act = kernel_act(self.act);
                    ops::par_rows_indexed(
                        ctx,
                        g.oh,
                        g.ow * ld_out,
                        macs,
                        max_tasks.max(1),
                        out,
                        |i, rows, out| {
                            let mut block = blocks[i].lock().unwrap_or_else(|p| p.into_inner());
                            let scratch = block.as_deref_mut().unwrap_or_default();
                            if let Err(e) = ctx.kernels.conv3x3_padded_f32(
                                input,
                                h,
                                w,
                                ld_in,
                                c3,
                                g.window(),
                                act,
                                out,
                                ld_out,
                                rows,
                                scratch,
                            ) {
                                *err.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                            }
                        },
                    );
                    if let Some(e) = err.into_inner().unwrap_or_else(|p| p.into_inner()) {
                        return Err(kerr("conv3x3")(e));
                    }
                }
                _ => {
                    let kk = self.k * self.k * self.cin;
                    ops::im2col(input, ld_in, g, self.cin, scratch);
                    self.gemm(ctx, npix, kk, scratch, kk, out, ld_out)?;
                }
            },
        }
        Ok((g.oh, g.ow))
    }
}

/// Squeeze-excite of MobileNetV3: x * h_sigmoid(fc2(relu(fc1(avgpool(x))))) with Linear layers
/// (`fc.0`, `fc.2`, with bias).
#[derive(Debug, Clone)]
pub struct SqueezeExcite {
    /// Channels.
    pub c: usize,
    /// Reduced width.
    pub r: usize,
    w1: Vec<f32>,
    b1: Vec<f32>,
    w2: Vec<f32>,
    b2: Vec<f32>,
    gate: Act,
    /// The kernels' weights of fc1 and fc2.
    packed: Option<(PackedWeights, PackedWeights)>,
}

impl SqueezeExcite {
    /// Read `prefix.fc.0.{weight,bias}` and `prefix.fc.2.{weight,bias}`.
    pub fn load(ws: &mut WeightStore, prefix: &str, c: usize, r: usize) -> Self {
        let w1 = ws.take(&format!("{prefix}.fc.0.weight"), &[r, c]);
        let b1 = ws.take(&format!("{prefix}.fc.0.bias"), &[r]);
        let w2 = ws.take(&format!("{prefix}.fc.2.weight"), &[c, r]);
        let b2 = ws.take(&format!("{prefix}.fc.2.bias"), &[c]);
        let packed = PackedWeights::from_out_in(&w1, r, c, Some(&b1))
            .ok()
            .zip(PackedWeights::from_out_in(&w2, c, r, Some(&b2)).ok());
        Self {
            c,
            r,
            w1: transpose(&w1, r, c),
            b1,
            w2: transpose(&w2, c, r),
            b2,
            gate: Act::HSigmoid,
            packed,
        }
    }

    /// Scratch floats needed (pooled vector, hidden, gate).
    pub fn scratch_len(&self) -> usize {
        2 * self.c + self.r
    }

    /// Rescale `npix` pixels of `data` (stride `ld`) in place, then apply `post_act` (fused).
    pub fn forward(
        &self,
        ctx: &Ctx,
        data: &mut [f32],
        npix: usize,
        ld: usize,
        scratch: &mut [f32],
        post_act: Act,
    ) -> Result<(), NnError> {
        let (pooled, rest) = scratch.split_at_mut(self.c);
        let (hidden, gate) = rest.split_at_mut(self.r);
        let gate = &mut gate[..self.c];
        match &self.packed {
            Some((p1, p2)) => {
                let k = ctx.kernels;
                k.global_avg_pool_f32(data, npix, self.c, ld, pooled)
                    .map_err(kerr("se pool"))?;
                k.fc_f32(pooled, p1, kernel_act(Act::Relu), hidden)
                    .map_err(kerr("se fc1"))?;
                k.fc_f32(hidden, p2, kernel_act(self.gate), gate)
                    .map_err(kerr("se fc2"))?;
                k.scale_channels_f32(data, npix, self.c, ld, gate, kernel_act(post_act))
                    .map_err(kerr("se scale"))?;
            }
            None => {
                ops::global_avg(data, npix, ld, self.c, pooled);
                ops::fc(pooled, &self.w1, Some(&self.b1), self.r, Act::Relu, hidden);
                ops::fc(hidden, &self.w2, Some(&self.b2), self.c, self.gate, gate);
                ops::scale_channels(data, npix, ld, gate);
                ops::act_inplace(data, npix, ld, self.c, post_act);
            }
        }
        Ok(())
    }
}

/// Transpose a row-major `rows x cols` matrix (PyTorch `[out, in]` Linear -> `[in][out]`).
pub fn transpose(w: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; w.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = w[r * cols + c];
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    /// Plain-loop convolution on NHWC input with PyTorch-layout weights `[cout, cin/g, k, k]`.
    #[allow(clippy::too_many_arguments)]
    fn naive_conv(
        x: &[f32],
        h: usize,
        w: usize,
        cin: usize,
        wt: &[f32],
        b: &[f32],
        cout: usize,
        k: usize,
        s: usize,
        groups: usize,
        pad_t: usize,
        pad_l: usize,
        oh: usize,
        ow: usize,
        act: Act,
    ) -> Vec<f32> {
        let cpg_in = cin / groups;
        let cpg_out = cout / groups;
        let mut out = vec![0.0; oh * ow * cout];
        for oy in 0..oh {
            for ox in 0..ow {
                for o in 0..cout {
                    let g = o / cpg_out;
                    let mut acc = b[o] as f64;
                    for ci in 0..cpg_in {
                        for ky in 0..k {
                            for kx in 0..k {
                                let iy = (oy * s + ky) as isize - pad_t as isize;
                                let ix = (ox * s + kx) as isize - pad_l as isize;
                                if iy < 0 || ix < 0 || iy >= h as isize || ix >= w as isize {
                                    continue;
                                }
                                let xv = x[(iy as usize * w + ix as usize) * cin + g * cpg_in + ci];
                                acc += xv as f64 * wt[((o * cpg_in + ci) * k + ky) * k + kx] as f64;
                            }
                        }
                    }
                    out[(oy * ow + ox) * cout + o] = act.apply(acc as f32);
                }
            }
        }
        out
    }

    /// Every kernel set this CPU has, with each GEMM backend.
    pub(crate) fn all_ctx() -> Vec<Ctx> {
        let mut v = Vec::new();
        for isa in crate::kernels::Isa::ALL {
            if let Some(k) = crate::kernels::for_isa(isa) {
                for gemm in [GemmChoice::Faer, GemmChoice::Kernels] {
                    for threads in [1, 3] {
                        v.push(Ctx {
                            kernels: k,
                            gemm,
                            threads,
                            par_min_macs: 0,
                        });
                    }
                }
            }
        }
        v
    }

    #[test]
    fn every_conv_kind_matches_a_naive_loop() {
        let mut rng = Rng::new(3);
        let cases = [
            (ConvKind::Pointwise, 9, 7, 37, 19, 1, 1, Padding::Symmetric),
            (ConvKind::Depthwise, 7, 6, 35, 35, 3, 1, Padding::Symmetric),
            (ConvKind::Depthwise, 9, 8, 19, 19, 5, 2, Padding::Symmetric),
            (ConvKind::Depthwise, 8, 8, 40, 40, 3, 2, Padding::Same),
            // TF "SAME" at stride 2, on the kernels with less padding before than after: odd
            // and even sides, 3x3 and 5x5 (EfficientNet-Lite0's stride-2 depthwise layers).
            (ConvKind::Depthwise, 9, 12, 24, 24, 3, 2, Padding::Same),
            (ConvKind::Depthwise, 16, 11, 19, 19, 5, 2, Padding::Same),
            (ConvKind::Depthwise, 13, 13, 8, 8, 5, 1, Padding::Same),
            (ConvKind::Dense, 11, 10, 3, 16, 3, 2, Padding::Symmetric),
            (ConvKind::Dense, 6, 6, 5, 7, 3, 1, Padding::Same),
            // The Lite0 stem (RGB, 3x3, stride 2, "SAME") and a wider "SAME" 3x3.
            (ConvKind::Dense, 16, 15, 3, 32, 3, 2, Padding::Same),
            (ConvKind::Dense, 9, 10, 12, 20, 3, 2, Padding::Same),
        ]
        .map(|(kind, h, w, cin, cout, k, s, pad)| (kind, h, w, cin, cout, k, s, pad, Act::Relu6));
        let mut all = cases.to_vec();
        all.push((
            ConvKind::Pointwise,
            5,
            3,
            37,
            21,
            1,
            1,
            Padding::Symmetric,
            Act::HSwish,
        ));
        for (kind, h, w, cin, cout, k, s, pad, act) in all {
            let groups = if kind == ConvKind::Depthwise { cin } else { 1 };
            let wt: Vec<f32> = (0..cout * (cin / groups) * k * k)
                .map(|_| rng.normal())
                .collect();
            let b: Vec<f32> = (0..cout).map(|_| rng.normal()).collect();
            let x: Vec<f32> = (0..h * w * cin).map(|_| rng.normal()).collect();
            let conv = Conv2d::from_torch(kind, cin, cout, k, s, pad, act, &wt, b.clone());
            let g = conv.geom(h, w);
            let mut out = vec![0.0; g.oh * g.ow * cout];
            let mut scratch = vec![0.0; conv.scratch_len(h, w)];
            let want = naive_conv(
                &x, h, w, cin, &wt, &b, cout, k, s, groups, g.pad_t, g.pad_l, g.oh, g.ow, act,
            );
            for ctx in all_ctx() {
                out.fill(f32::NAN);
                conv.forward(&ctx, &x, h, w, cin, &mut out, cout, &mut scratch)
                    .expect("forward");
                let err = out
                    .iter()
                    .zip(&want)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f32::max);
                let isa = ctx.kernels.isa();
                assert!(
                    err < 1e-4,
                    "{kind:?} {h}x{w} {cin}->{cout} k{k} s{s} {pad:?} {isa} {:?}: err {err}",
                    ctx.gemm
                );
            }
        }
    }

    /// Int8 dense convolutions (im2col + quantised GEMM): near the naive fp32 loop (within the
    /// quantisation's error, far tighter than a wrong range gives), equal bits on every kernel
    /// set and thread count (the kernels are bit-exact), and the RGB stem is not offered.
    #[test]
    fn int8_dense_conv_follows_the_naive_loop() {
        let mut rng = Rng::new(9);
        for (h, w, cin, cout, s, pad) in [
            (8, 8, 32, 24, 1, Padding::Symmetric),
            (9, 7, 20, 9, 2, Padding::Same),
        ] {
            let k = 3;
            let wt: Vec<f32> = (0..cout * cin * k * k)
                .map(|_| rng.normal() * 0.1)
                .collect();
            let b: Vec<f32> = (0..cout).map(|_| rng.normal() * 0.1).collect();
            let x: Vec<f32> = (0..h * w * cin).map(|_| rng.f32() * 4.0 - 1.0).collect();
            let act = Act::Relu;
            let mut conv =
                Conv2d::from_torch(ConvKind::Dense, cin, cout, k, s, pad, act, &wt, b.clone());
            assert!(conv.supports_int8());
            let g = conv.geom(h, w);
            let want = naive_conv(
                &x, h, w, cin, &wt, &b, cout, k, s, 1, g.pad_t, g.pad_l, g.oh, g.ow, act,
            );
            let mut scratch = vec![0.0; conv.scratch_len(h, w)];
            let mut out = vec![0.0; g.oh * g.ow * cout];
            let mean_err = |conv: &Conv2d, out: &mut Vec<f32>, scratch: &mut Vec<f32>| {
                let mut first: Option<Vec<f32>> = None;
                for ctx in all_ctx() {
                    out.fill(f32::NAN);
                    conv.forward(&ctx, &x, h, w, cin, out, cout, scratch)
                        .expect("forward");
                    match &first {
                        None => first = Some(out.clone()),
                        Some(f) if conv.is_quantized() => assert_eq!(f, out, "{:?}", ctx.gemm),
                        Some(_) => {}
                    }
                }
                // Mean absolute error over the outputs.
                out.iter()
                    .zip(&want)
                    .map(|(a, b)| (a - b).abs() as f64)
                    .sum::<f64>()
                    / out.len() as f64
            };
            assert!(conv.quantize(-1.0, 3.0).expect("range"));
            let e8 = mean_err(&conv, &mut out, &mut scratch);
            // Per tap an input step of 4 / 255 and a weight step of max|w| / 63 (~0.006): about
            // 0.005 of rounding per tap, random over 9 * cin taps: a few hundredths (measured
            // 0.014 and 0.009; a clipping range 0.78 and 0.91).
            assert!(e8 > 0.0 && e8 < 0.05, "int8 mean error {e8}");
            assert!(conv.quantize(-0.05, 0.15).expect("range"));
            let wrong = mean_err(&conv, &mut out, &mut scratch);
            assert!(
                wrong > 10.0 * e8,
                "a clipping range gives {wrong} against {e8}"
            );
        }
        let stem = Conv2d::from_torch(
            ConvKind::Dense,
            3,
            16,
            3,
            2,
            Padding::Symmetric,
            Act::Relu,
            &vec![0.1; 16 * 27],
            vec![0.0; 16],
        );
        assert!(!stem.supports_int8());
    }

    #[test]
    fn same_padding_matches_tensorflow() {
        let conv = Conv2d::from_torch(
            ConvKind::Depthwise,
            1,
            1,
            3,
            2,
            Padding::Same,
            Act::Identity,
            &[0.0; 9],
            vec![0.0],
        );
        // 256 -> 128 with total padding 1: none before, one after.
        assert_eq!(conv.out_side(256), (128, 0));
        let conv5 = Conv2d::from_torch(
            ConvKind::Depthwise,
            1,
            1,
            5,
            2,
            Padding::Same,
            Act::Identity,
            &[0.0; 25],
            vec![0.0],
        );
        assert_eq!(conv5.out_side(64), (32, 1));
    }
}
