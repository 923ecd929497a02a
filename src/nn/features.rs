//! Running a [`BackboneDesc`] on a fixed input size with buffers planned once: every unit owns its
//! NHWC output, blocks share two expansion scratch buffers sized for the widest block, and dense
//! convolutions share one im2col scratch. [`Features::forward`] allocates nothing.

use super::backbone::{BackboneDesc, InvertedResidual, Unit};
use super::ops::{self, Ctx};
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
    scratch: Vec<f32>,
}

impl Features {
    /// Plan buffers for a square `input_size` input.
    pub fn new(desc: BackboneDesc, input_size: usize) -> Self {
        let (mut h, mut w) = (input_size, input_size);
        let mut shapes = Vec::with_capacity(desc.units.len());
        let (mut exp_len, mut dw_len, mut scratch_len) = (0, 0, 0);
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
            scratch: vec![0.0; scratch_len],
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
                    conv.forward(ctx, x, xs.h, xs.w, xs.c, out, conv.cout, &mut self.scratch)?;
                }
                Unit::Block(b) => run_block(
                    ctx,
                    b,
                    x,
                    xs,
                    out,
                    &mut self.expanded,
                    &mut self.depthwise,
                    &mut self.scratch,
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

#[allow(clippy::too_many_arguments)]
fn run_block(
    ctx: &Ctx,
    b: &InvertedResidual,
    x: &[f32],
    xs: Shape,
    out: &mut [f32],
    expanded: &mut [f32],
    depthwise: &mut [f32],
    scratch: &mut [f32],
) -> Result<(), NnError> {
    let hidden = b.dw.cout;
    let e: &[f32] = match &b.expand {
        Some(conv) => {
            conv.forward(ctx, x, xs.h, xs.w, xs.c, expanded, hidden, scratch)?;
            expanded
        }
        None => x,
    };
    let (oh, ow) =
        b.dw.forward(ctx, e, xs.h, xs.w, hidden, depthwise, hidden, scratch)?;
    let npix = oh * ow;
    match &b.se {
        Some(se) => se.forward(ctx, depthwise, npix, hidden, scratch, b.post_se_act)?,
        None => ops::act_inplace(depthwise, npix, hidden, hidden, b.post_se_act),
    }
    b.project
        .forward(ctx, depthwise, oh, ow, hidden, out, b.project.cout, scratch)?;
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
