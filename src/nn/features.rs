//! Running a [`BackboneDesc`] on a fixed input size with buffers planned once: every unit owns its
//! NHWC output, blocks share two expansion scratch buffers sized for the widest block, and dense
//! convolutions share one im2col scratch. [`Features::forward`] allocates nothing.

use super::backbone::{BackboneDesc, InvertedResidual, Unit};
use super::ops::{self, Ctx};
use super::profile;
use super::NnError;

/// Spatial size and channels of an NHWC map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    /// Height.
    pub h: usize,
    /// Width.
    pub w: usize,
    /// Channels.
    pub c: usize,
}

impl Shape {
    /// Number of floats.
    pub fn len(&self) -> usize {
        self.h * self.w * self.c
    }
    /// Number of pixels.
    pub fn npix(&self) -> usize {
        self.h * self.w
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A backbone with its activation buffers for one input size.
#[derive(Debug, Clone)]
pub struct Features {
    /// The network.
    pub desc: BackboneDesc,
    /// Input side in pixels.
    pub input_size: usize,
    outs: Vec<Vec<f32>>,
    shapes: Vec<Shape>,
    expanded: Vec<f32>,
    depthwise: Vec<f32>,
    /// The depthwise output as the codes of a quantised project 1x1's input (rows of the
    /// project's `row_bytes`), when that layer runs in int8.
    codes: Vec<u8>,
    scratch: Vec<f32>,
    /// Tensor size from which blocks run in row strips ([`FUSE_MIN_BYTES`]; tests vary it).
    fuse_min_bytes: usize,
    /// Whether a quantised project 1x1 takes the depthwise output as codes (true; tests turn it
    /// off to compare with the float hand-over).
    u8_handoff: bool,
}

impl Features {
    /// Plan buffers for a square `input_size` input.
    pub fn new(desc: BackboneDesc, input_size: usize) -> Self {
        let (mut h, mut w) = (input_size, input_size);
        let mut shapes = Vec::with_capacity(desc.units.len());
        let (mut exp_len, mut dw_len, mut codes_len, mut scratch_len) = (0, 0, 0, 0);
        for u in &desc.units {
            match u {
                Unit::Conv(conv) => {
                    scratch_len = scratch_len.max(conv.scratch_len(h, w));
                    let g = conv.geom(h, w);
                    (h, w) = (g.oh, g.ow);
                }
                Unit::Block(b) => {
                    let hidden = b.dw.cout;
                    exp_len = exp_len.max(h * w * hidden);
                    let g = b.dw.geom(h, w);
                    dw_len = dw_len.max(g.oh * g.ow * hidden);
                    // Rows of `hidden` codes padded to the GEMM's 4-byte groups.
                    codes_len = codes_len.max(g.oh * g.ow * hidden.div_ceil(4) * 4);
                    if let Some(se) = &b.se {
                        scratch_len = scratch_len.max(se.scratch_len());
                    }
                    (h, w) = (g.oh, g.ow);
                }
            }
            shapes.push(Shape { h, w, c: u.cout() });
        }
        let outs = shapes.iter().map(|s| vec![0.0; s.len()]).collect();
        Self {
            desc,
            input_size,
            outs,
            shapes,
            expanded: vec![0.0; exp_len],
            depthwise: vec![0.0; dw_len],
            codes: vec![0; codes_len],
            scratch: vec![0.0; scratch_len],
            fuse_min_bytes: FUSE_MIN_BYTES,
            u8_handoff: true,
        }
    }

    /// Run on an NHWC `input_size x input_size x 3` input.
    pub fn forward(&mut self, ctx: &Ctx, input: &[f32]) -> Result<(), NnError> {
        let s = self.input_size;
        for i in 0..self.desc.units.len() {
            let (before, rest) = self.outs.split_at_mut(i);
            let out = &mut rest[0];
            let (x, xs) = if i == 0 {
                (input, Shape { h: s, w: s, c: 3 })
            } else {
                (before[i - 1].as_slice(), self.shapes[i - 1])
            };
            match &self.desc.units[i] {
                Unit::Conv(conv) => {
                    let _t = profile::span(i * 5);
                    conv.forward(ctx, x, xs.h, xs.w, xs.c, out, conv.cout, &mut self.scratch)?;
                }
                Unit::Block(b) => run_block(
                    ctx,
                    self.fuse_min_bytes,
                    i * 5,
                    b,
                    x,
                    xs,
                    out,
                    &mut self.expanded,
                    &mut self.depthwise,
                    &mut self.scratch,
                    self.u8_handoff.then_some(&mut self.codes),
                )?,
            }
        }
        Ok(())
    }

    /// Feature `i` (0..4: stride 4, 8, 16, 32) of the last forward, NHWC, with its shape.
    pub fn feature(&self, i: usize) -> (&[f32], Shape) {
        let u = self.desc.taps[i];
        (&self.outs[u], self.shapes[u])
    }

    /// Shapes of the four features.
    pub fn feature_shapes(&self) -> [Shape; 4] {
        self.desc.taps.map(|t| self.shapes[t])
    }
}

/// Expanded tensors of at least this size (the L2 of the development VM) run expand +
/// depthwise in row strips. Measured with `MOSTS_PROFILE` (minimum CPU time per call, 256x256,
/// AVX-512): MobileNetV3's 128x128x64 block 540 us fused vs 1070 us in two passes; its
/// 64x64x72 and 32x32x240 blocks (about 1 MB) gain nothing (-40 to +20 us), so they stay
/// unfused.
const FUSE_MIN_BYTES: usize = 2 << 20;
/// Target size of the band of expanded rows one strip holds (stays in L2 while the
/// depthwise conv reads it).
const BAND_BYTES: usize = 256 * 1024;

/// Expand 1x1 and depthwise of block `b` in strips of output rows: the expanded rows a strip
/// reads are computed into a band at the start of `expanded` (rows shared with the next strip
/// are moved to its front, not recomputed), then the depthwise conv reads the band while it is
/// in cache. Same arithmetic as the two whole-tensor passes. With `project` (blocks without
/// SE) each strip's depthwise rows are also activated and projected into it while hot (see
/// [`project_rows`], which takes `codes`). Returns the output size.
#[allow(clippy::too_many_arguments)]
fn expand_depthwise_in_strips(
    ctx: &Ctx,
    b: &InvertedResidual,
    conv: &super::layers::Conv2d,
    x: &[f32],
    xs: Shape,
    band: &mut [f32],
    out: &mut [f32],
    mut project: Option<&mut [f32]>,
    scratch: &mut [f32],
    mut codes: Option<&mut [u8]>,
) -> Result<(usize, usize), NnError> {
    let hidden = b.dw.cout;
    let g = b.dw.geom(xs.h, xs.w);
    let (ks, s, win) = (b.dw.k, b.dw.stride, g.window());
    let row = xs.w * hidden;
    let band_rows = (BAND_BYTES / (4 * row)).max(ks);
    let strip = ((band_rows - ks) / s + 1).max(1);
    let (mut b0, mut b1) = (0usize, 0usize);
    let mut o0 = 0;
    while o0 < g.oh {
        let o1 = (o0 + strip).min(g.oh);
        let (lo, hi) = win.input_rows(&(o0..o1), ks, xs.h);
        if lo >= b1 {
            (b0, b1) = (lo, lo);
        } else if lo > b0 {
            band.copy_within((lo - b0) * row..(b1 - b0) * row, 0);
            b0 = lo;
        }
        if hi > b1 {
            let xin = &x[b1 * xs.w * xs.c..];
            let dst = &mut band[(b1 - b0) * row..];
            conv.forward(ctx, xin, hi - b1, xs.w, xs.c, dst, hidden, scratch)?;
            b1 = hi;
        }
        b.dw.forward_depthwise_band(
            ctx,
            &band[..(b1 - b0) * row],
            b0,
            xs.h,
            xs.w,
            hidden,
            &mut out[o0 * g.ow * hidden..],
            hidden,
            o0..o1,
        )?;
        if let Some(pout) = project.as_deref_mut() {
            project_rows(
                ctx,
                b,
                out,
                pout,
                o0..o1,
                g.ow,
                scratch,
                codes.as_deref_mut(),
            )?;
        }
        o0 = o1;
    }
    Ok((g.oh, g.ow))
}

/// Post-depthwise activation and project 1x1 of output rows `rows` (`ow` pixels each) of a
/// block without SE: `dw` holds the whole depthwise output (only `rows` are touched), `out`
/// the whole block output. Row by row the same arithmetic as the whole-tensor passes. With
/// `codes` (a quantised project layer) the rows reach it as codes ([`project_codes`]).
#[allow(clippy::too_many_arguments)]
fn project_rows(
    ctx: &Ctx,
    b: &InvertedResidual,
    dw: &mut [f32],
    out: &mut [f32],
    rows: std::ops::Range<usize>,
    ow: usize,
    scratch: &mut [f32],
    codes: Option<&mut [u8]>,
) -> Result<(), NnError> {
    let (hidden, cout) = (b.dw.cout, b.project.cout);
    let npix = rows.len() * ow;
    let d = &mut dw[rows.start * ow * hidden..rows.end * ow * hidden];
    ops::act_inplace(d, npix, hidden, hidden, b.post_se_act);
    let o = &mut out[rows.start * ow * cout..];
    match codes {
        Some(codes) => project_codes(ctx, b, d, npix, codes, o),
        None => b
            .project
            .forward(ctx, d, rows.len(), ow, hidden, o, cout, scratch)
            .map(|_| ()),
    }
}

/// The int8 hand-over from the depthwise conv to a quantised project 1x1: the project's input
/// quantisation in one pass over `npix x hidden` floats (`Kernels::quantize_act_u8` without an
/// activation: the same codes as the GEMM's own quantisation), into rows of the GEMM's
/// `row_bytes` at the start of `codes`, then the GEMM on the codes, which then reads bytes
/// instead of quantising floats block by block beside its weight panels. (The activation is
/// not fused here: a block without SE has none after its depthwise conv, whose kernel applies
/// it, and after SE, SE applies it.)
fn project_codes(
    ctx: &Ctx,
    b: &InvertedResidual,
    d: &[f32],
    npix: usize,
    codes: &mut [u8],
    out: &mut [f32],
) -> Result<(), NnError> {
    let (hidden, cout) = (b.dw.cout, b.project.cout);
    let Some((q, ld)) = b.project.u8_input() else {
        return Err(NnError::Kernel {
            layer: "int8 hand-over",
            source: crate::kernels::KernelError::ShapeMismatch {
                what: "project layer without int8 input",
                got: 0,
                expected: 1,
            },
        });
    };
    let n = (npix * ld).min(codes.len());
    let codes = &mut codes[..n];
    // Split over threads as the GEMM is (the pass is memory-bound: weigh it like the
    // depthwise conv).
    let macs = npix * hidden * 8;
    let err = std::sync::Mutex::new(None);
    ops::par_rows(ctx, npix, ld, macs, codes, |rows, c: &mut [u8]| {
        let src = &d[rows.start * hidden..rows.end * hidden];
        let none = crate::kernels::Act::None;
        if let Err(e) = ctx
            .kernels
            .quantize_act_u8(src, rows.len(), hidden, hidden, none, q, c, ld)
        {
            *err.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
        }
    });
    if let Some(source) = err.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(NnError::Kernel {
            layer: "int8 hand-over",
            source,
        });
    }
    b.project.forward_u8(ctx, codes, npix, ld, out, cout)
}

/// Depthwise (no expand) and [`project_rows`] of a block without SE in strips of output rows
/// whose depthwise output fits [`BAND_BYTES`]. Returns the output size.
#[allow(clippy::too_many_arguments)]
fn depthwise_project_in_strips(
    ctx: &Ctx,
    b: &InvertedResidual,
    x: &[f32],
    xs: Shape,
    dw: &mut [f32],
    out: &mut [f32],
    scratch: &mut [f32],
    mut codes: Option<&mut [u8]>,
) -> Result<(usize, usize), NnError> {
    let hidden = b.dw.cout;
    let g = b.dw.geom(xs.h, xs.w);
    let strip = (BAND_BYTES / (4 * g.ow * hidden).max(1)).max(1);
    let mut o0 = 0;
    while o0 < g.oh {
        let o1 = (o0 + strip).min(g.oh);
        let d = &mut dw[o0 * g.ow * hidden..];
        b.dw.forward_depthwise_band(ctx, x, 0, xs.h, xs.w, xs.c, d, hidden, o0..o1)?;
        project_rows(ctx, b, dw, out, o0..o1, g.ow, scratch, codes.as_deref_mut())?;
        o0 = o1;
    }
    Ok((g.oh, g.ow))
}

/// One block. `codes` is the buffer for the int8 hand-over to the project 1x1 ([`project_codes`];
/// `None`: the hand-over is off), used when that layer runs in int8.
#[allow(clippy::too_many_arguments)]
fn run_block(
    ctx: &Ctx,
    fuse_min_bytes: usize,
    slot: usize,
    b: &InvertedResidual,
    x: &[f32],
    xs: Shape,
    out: &mut [f32],
    expanded: &mut [f32],
    depthwise: &mut [f32],
    scratch: &mut [f32],
    codes: Option<&mut [u8]>,
) -> Result<(), NnError> {
    let mut codes = codes.filter(|_| b.project.u8_input().is_some());
    let hidden = b.dw.cout;
    let g = b.dw.geom(xs.h, xs.w);
    let band = b.dw.supports_depthwise_band();
    let strip_expand = matches!(&b.expand, Some(conv)
        if band && xs.npix() * hidden * 4 >= fuse_min_bytes && xs.c == conv.cin);
    // Blocks without SE whose depthwise output is over L2 project each strip while hot.
    let fuse_project = b.se.is_none() && g.oh * g.ow * hidden * 4 >= fuse_min_bytes;
    let strip_dw = b.expand.is_none() && fuse_project && band && xs.c == hidden;
    let t = profile::span(slot + 1);
    let (oh, ow) = match &b.expand {
        Some(conv) if strip_expand => {
            // Profiled as one step (slot + 1): the passes interleave.
            let project = if fuse_project { Some(&mut *out) } else { None };
            let r = expand_depthwise_in_strips(
                ctx,
                b,
                conv,
                x,
                xs,
                expanded,
                depthwise,
                project,
                scratch,
                codes.as_deref_mut(),
            );
            drop(t);
            r?
        }
        Some(conv) => {
            conv.forward(ctx, x, xs.h, xs.w, xs.c, expanded, hidden, scratch)?;
            drop(t);
            let _t = profile::span(slot + 2);
            b.dw.forward(
                ctx, expanded, xs.h, xs.w, hidden, depthwise, hidden, scratch,
            )?
        }
        None if strip_dw => {
            drop(t);
            // Profiled as the depthwise step (slot + 2): it includes the projection.
            let _t = profile::span(slot + 2);
            let codes = codes.as_deref_mut();
            depthwise_project_in_strips(ctx, b, x, xs, depthwise, out, scratch, codes)?
        }
        None => {
            drop(t);
            let _t = profile::span(slot + 2);
            b.dw.forward(ctx, x, xs.h, xs.w, hidden, depthwise, hidden, scratch)?
        }
    };
    let npix = oh * ow;
    if !(fuse_project && strip_expand || strip_dw) {
        let t = profile::span(slot + 3);
        match &b.se {
            Some(se) => se.forward(ctx, depthwise, npix, hidden, scratch, b.post_se_act)?,
            None => ops::act_inplace(depthwise, npix, hidden, hidden, b.post_se_act),
        }
        drop(t);
        let _t = profile::span(slot + 4);
        match codes {
            Some(codes) => project_codes(ctx, b, &depthwise[..npix * hidden], npix, codes, out)?,
            None => {
                b.project
                    .forward(ctx, depthwise, oh, ow, hidden, out, b.project.cout, scratch)?;
            }
        }
    }
    if b.residual {
        let c = b.project.cout;
        ctx.kernels
            .add_f32(out, c, x, c, npix, c, crate::kernels::Act::None)
            .map_err(|source| NnError::Kernel {
                layer: "residual add",
                source,
            })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;
    use std::path::Path;

    use super::*;
    use crate::nn::backbone::expected_backbone_tensors;
    use crate::nn::weights::{BackboneKind, FileKind, ModelMeta, RawTensor, WeightStore};
    use crate::util::rng::Rng;

    /// A backbone of `kind` on random weights for a 64 px input: convolution weights in
    /// `[conv_lo, 0.6)`, every other tensor (BatchNorm, biases) in `[0.05, 0.6)`.
    fn random_backbone(kind: BackboneKind, seed: u64, conv_lo: f32) -> (BackboneDesc, Rng) {
        let mut rng = Rng::new(seed);
        let mut tensors = BTreeMap::new();
        for (name, shape) in expected_backbone_tensors(kind, "") {
            let n = shape.iter().product();
            let lo = if shape.len() == 4 { conv_lo } else { 0.05 };
            let data = (0..n).map(|_| rng.range_f32(lo, 0.6)).collect();
            tensors.insert(name, RawTensor { shape, data });
        }
        let meta = ModelMeta {
            kind: FileKind::Backbone,
            backbone: kind,
            input_size: 64,
            ..ModelMeta::default()
        };
        let mut ws = WeightStore::from_tensors(tensors, meta, Path::new("<random>"));
        (BackboneDesc::load(&mut ws, kind, ""), rng)
    }

    /// Every block in row strips (expand + depthwise, depthwise + project, both) gives the
    /// features of the whole-tensor passes.
    #[test]
    fn strips_equal_whole_tensor_passes() {
        for kind in [
            BackboneKind::MobileNetV2,
            BackboneKind::MobileNetV3Large,
            BackboneKind::EfficientNetLite0,
        ] {
            let (desc, mut rng) = random_backbone(kind, 11, 0.05);
            let x: Vec<f32> = (0..64 * 64 * 3).map(|_| rng.f32()).collect();
            let ctx = Ctx {
                kernels: crate::kernels::best(),
                ..Ctx::scalar()
            };
            let run = |fuse_min_bytes| {
                let mut f = Features::new(desc.clone(), 64);
                f.fuse_min_bytes = fuse_min_bytes;
                f.forward(&ctx, &x).expect("forward");
                (0..4).map(|i| f.feature(i).0.to_vec()).collect::<Vec<_>>()
            };
            let (whole, strips) = (run(usize::MAX), run(0));
            for (i, (a, b)) in whole.iter().zip(&strips).enumerate() {
                let scale = a.iter().fold(1e-6f32, |m, v| m.max(v.abs()));
                let err = a
                    .iter()
                    .zip(b)
                    .map(|(p, q)| (p - q).abs())
                    .fold(0.0, f32::max);
                assert!(
                    err <= 1e-5 * scale,
                    "{kind:?} feature {i}: {err} (scale {scale})"
                );
            }
        }
    }

    /// Int8: a quantised project 1x1 that takes the depthwise output as codes gives the bits of
    /// the float hand-over (the GEMM quantising its float input), in whole-tensor passes and in
    /// strips, for every backbone and every kernel set.
    #[test]
    fn u8_handoff_equals_float_handoff() {
        for kind in [
            BackboneKind::MobileNetV2,
            BackboneKind::MobileNetV3Large,
            BackboneKind::EfficientNetLite0,
        ] {
            // Signed convolution weights (so activations clip on both sides), positive BN.
            let (mut desc, mut rng) = random_backbone(kind, 5, -0.5);
            let x: Vec<f32> = (0..64 * 64 * 3).map(|_| rng.f32()).collect();
            // Quantise every layer int8 runs over one fixed range (no calibration: its table is
            // process-wide and other tests record into it).
            let mut n_project = 0;
            for conv in desc.convs_mut() {
                if conv.quantize(-4.0, 8.0).expect("quantize") {
                    n_project += usize::from(conv.u8_input().is_some());
                }
            }
            assert!(n_project > 10, "{kind:?}: {n_project} quantised 1x1s");
            for kernels in crate::kernels::all_available() {
                let ctx = Ctx {
                    kernels,
                    ..Ctx::scalar()
                };
                let run = |fuse_min_bytes, u8_handoff| {
                    let mut f = Features::new(desc.clone(), 64);
                    f.fuse_min_bytes = fuse_min_bytes;
                    f.u8_handoff = u8_handoff;
                    f.forward(&ctx, &x).expect("forward");
                    (0..4).map(|i| f.feature(i).0.to_vec()).collect::<Vec<_>>()
                };
                for fuse in [usize::MAX, 0] {
                    let (float, codes) = (run(fuse, false), run(fuse, true));
                    for (i, (a, b)) in float.iter().zip(&codes).enumerate() {
                        let same = a.iter().zip(b).all(|(p, q)| p.to_bits() == q.to_bits());
                        assert!(
                            same,
                            "{kind:?} {} fuse {fuse}: feature {i} differs",
                            kernels.name()
                        );
                    }
                }
            }
        }
    }
}
