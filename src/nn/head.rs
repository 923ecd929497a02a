//! The MOSTS head (authors' names): texture embeddings (`encode_texture` for the query,
//! `encode_texture1` for the reference, separate weights), cosine similarity with the pooled
//! reference embedding, local grouping (4 groups of 256 through ONE shared block `embedding.*` and
//! ONE shared channel attention `ca.*`, summed), and the decoder `decode2..4`.
//!
//! Decoder identity used for speed: a 1x1 conv over `concat[up(x), skip]` equals
//! `up(W_a x) + W_b skip + b` (bilinear resampling is linear, per channel, with weights summing to
//! 1), so the wide part of each decoder conv runs at the coarse resolution (a quarter of the
//! pixels). Exact up to float rounding order.
//!
//! Several references: the similarity map is the per-pixel maximum over the references' cosine
//! maps, then the head runs once. With one reference this is the paper's network.

use super::features::Shape;
use super::layers::{Act, Conv2d, ConvKind, ConvSpec, Padding};
use super::ops::{self, Ctx};
use super::profile::{self, HEAD_BASE};
use super::weights::{fold_bn, WeightStore};
use super::NnError;
use crate::kernels::{Act as KAct, PackedWeights};

/// A bias-free FC layer from PyTorch's `[out, in, 1, 1]` weight, packed for the kernels.
fn packed_fc(w: &[f32], n_out: usize, k_in: usize) -> PackedWeights {
    // The shapes are fixed here and the weight store returns tensors of the requested shape
    // (zero-filled with a recorded error otherwise), so packing cannot fail.
    PackedWeights::from_out_in(w, n_out, k_in, None)
        .unwrap_or_else(|e| unreachable!("channel attention {n_out}x{k_in}: {e}"))
}

/// Width of the texture embedding.
pub const EMBED_DIM: usize = 1024;
/// Width of one local group.
const GROUP: usize = 256;
/// Number of local groups.
const GROUPS: usize = EMBED_DIM / GROUP;
/// Hidden width of the channel attention (`ca.fc1`: 1024 -> 64).
const CA_HIDDEN: usize = 64;
/// Eps of PyTorch's CosineSimilarity.
const COS_EPS: f32 = 1e-8;

/// Texture embedding: 1x1 -> 256, 3x3 -> 256, 1x1 -> 1024, each BN + ReLU, no conv bias.
#[derive(Debug, Clone)]
pub struct TextureEmbedding {
    te1: Conv2d,
    te2: Conv2d,
    te3: Conv2d,
}

fn conv(
    ws: &mut WeightStore,
    w: &str,
    bn: &str,
    cin: usize,
    cout: usize,
    k: usize,
    depthwise: bool,
) -> Conv2d {
    Conv2d::load(
        ws,
        ConvSpec {
            weight: w,
            bn: Some(bn),
            bias: None,
            cin,
            cout,
            k,
            stride: 1,
            depthwise,
            padding: Padding::Symmetric,
            act: Act::Relu,
        },
    )
}

impl TextureEmbedding {
    fn load(ws: &mut WeightStore, p: &str, cin: usize) -> Self {
        Self {
            te1: conv(
                ws,
                &format!("{p}.TE1.0.weight"),
                &format!("{p}.TE1.1"),
                cin,
                256,
                1,
                false,
            ),
            te2: conv(
                ws,
                &format!("{p}.TE2.0.weight"),
                &format!("{p}.TE2.1"),
                256,
                256,
                3,
                false,
            ),
            te3: conv(
                ws,
                &format!("{p}.TE3.0.weight"),
                &format!("{p}.TE3.1"),
                256,
                EMBED_DIM,
                1,
                false,
            ),
        }
    }

    fn forward(&self, ctx: &Ctx, x: &[f32], s: Shape, bufs: &mut EmbedBufs) -> Result<(), NnError> {
        let (h, w) = (s.h, s.w);
        self.te1
            .forward(ctx, x, h, w, s.c, &mut bufs.a, 256, &mut bufs.cols)?;
        self.te2
            .forward(ctx, &bufs.a, h, w, 256, &mut bufs.b, 256, &mut bufs.cols)?;
        self.te3.forward(
            ctx,
            &bufs.b,
            h,
            w,
            256,
            &mut bufs.emb,
            EMBED_DIM,
            &mut bufs.cols,
        )?;
        Ok(())
    }
}

#[derive(Debug, Clone)]
struct EmbedBufs {
    a: Vec<f32>,
    b: Vec<f32>,
    cols: Vec<f32>,
    emb: Vec<f32>,
}

/// One decoder step: `relu(up(W_a x) + W_b skip + b)`.
#[derive(Debug, Clone)]
struct DecoderStep {
    wide: Conv2d,
    skip: Conv2d,
}

impl DecoderStep {
    fn load(ws: &mut WeightStore, p: &str, c_up: usize, c_skip: usize, cout: usize) -> Self {
        let cin = c_up + c_skip;
        let mut w = ws.take(&format!("{p}.0.weight"), &[cout, cin, 1, 1]);
        let mut b = vec![0.0; cout];
        let bn = ws.take_bn(&format!("{p}.1"), cout);
        fold_bn(&mut w, &mut b, &bn);
        let split = |lo: usize, hi: usize| -> Vec<f32> {
            (0..cout)
                .flat_map(|o| w[o * cin + lo..o * cin + hi].to_vec())
                .collect()
        };
        let pw = |c: usize, wt: Vec<f32>, bias: Vec<f32>, act: Act| {
            Conv2d::from_torch(
                ConvKind::Pointwise,
                c,
                cout,
                1,
                1,
                Padding::Symmetric,
                act,
                &wt,
                bias,
            )
        };
        // One file tensor split in two layers: each half is a layer of its own for int8.
        let mut wide = pw(c_up, split(0, c_up), vec![0.0; cout], Act::Identity);
        wide.set_name(format!("{p}.0.weight[up]"));
        let mut skip = pw(c_skip, split(c_up, cin), b, Act::Relu);
        skip.set_name(format!("{p}.0.weight[skip]"));
        Self { wide, skip }
    }

    /// `x` at `xs`, `skip` at twice the size; `low` scratch at `xs` with `cout` channels.
    #[allow(clippy::too_many_arguments)]
    fn forward(
        &self,
        ctx: &Ctx,
        x: &[f32],
        xs: Shape,
        skip: &[f32],
        ss: Shape,
        low: &mut [f32],
        out: &mut [f32],
    ) -> Result<(), NnError> {
        let cout = self.wide.cout;
        self.wide
            .forward(ctx, x, xs.h, xs.w, xs.c, low, cout, &mut [])?;
        ctx.kernels
            .resize_bilinear_f32(low, xs.h, xs.w, cout, cout, out, ss.h, ss.w, cout, 0..ss.h)
            .map_err(|source| NnError::Kernel {
                layer: "decoder resize",
                source,
            })?;
        self.skip
            .forward_accumulate(ctx, skip, ss.npix(), ss.c, out, cout, &mut [])
    }
}

/// The MOSTS head with its buffers for one input size.
#[derive(Debug, Clone)]
pub struct Head {
    te_query: TextureEmbedding,
    te_ref: TextureEmbedding,
    group_dw: Conv2d,
    group_pw: Conv2d,
    ca_fc1: PackedWeights,
    ca_fc2: PackedWeights,
    dec2: DecoderStep,
    dec3: DecoderStep,
    dec4: DecoderStep,
    out_conv: Conv2d,
    shapes: [Shape; 4],
    input_size: usize,
    // Buffers.
    embed: EmbedBufs,
    sim: Vec<f32>,
    sim_one: Vec<f32>,
    grp_in: Vec<f32>,
    grp_dw: Vec<f32>,
    grp_pw: Vec<f32>,
    ca: Vec<f32>,
    grouped: Vec<f32>,
    low: Vec<f32>,
    d16: Vec<f32>,
    d32: Vec<f32>,
    d64: Vec<f32>,
    logits: Vec<f32>,
    /// The baseline residual's scale ([`ModelMeta::baseline_residual`]).
    ///
    /// [`ModelMeta::baseline_residual`]: super::weights::ModelMeta::baseline_residual
    residual: Option<f32>,
    raw_sim: Vec<f32>,
    raw_one: Vec<f32>,
    raw_up: Vec<f32>,
}

impl Head {
    /// Every convolution (for quantising them at load; the channel attention's FC layers are
    /// not convolutions and stay fp32).
    pub fn convs_mut(&mut self) -> Vec<&mut Conv2d> {
        let mut v = Vec::new();
        for te in [&mut self.te_query, &mut self.te_ref] {
            v.extend([&mut te.te1, &mut te.te2, &mut te.te3]);
        }
        v.extend([&mut self.group_dw, &mut self.group_pw]);
        for d in [&mut self.dec2, &mut self.dec3, &mut self.dec4] {
            v.extend([&mut d.wide, &mut d.skip]);
        }
        v.push(&mut self.out_conv);
        v
    }

    /// Read the head's tensors for backbone features of `shapes` (stride 4, 8, 16, 32).
    pub fn load(ws: &mut WeightStore, shapes: [Shape; 4], input_size: usize) -> Self {
        ws.bn_eps = super::weights::BN_EPS;
        let residual = ws.meta.baseline_residual;
        let [c1, c2, c3, c4] = shapes.map(|s| s.c);
        let te_query = TextureEmbedding::load(ws, "encode_texture", c4);
        let te_ref = TextureEmbedding::load(ws, "encode_texture1", c4);
        let group_dw = conv(
            ws,
            "embedding.0.weight",
            "embedding.1",
            2 * GROUP,
            2 * GROUP,
            3,
            true,
        );
        let group_pw = conv(
            ws,
            "embedding.3.weight",
            "embedding.4",
            2 * GROUP,
            EMBED_DIM,
            1,
            false,
        );
        let ca_fc1 = packed_fc(
            &ws.take("ca.fc1.weight", &[CA_HIDDEN, EMBED_DIM, 1, 1]),
            CA_HIDDEN,
            EMBED_DIM,
        );
        let ca_fc2 = packed_fc(
            &ws.take("ca.fc2.weight", &[EMBED_DIM, CA_HIDDEN, 1, 1]),
            EMBED_DIM,
            CA_HIDDEN,
        );
        let dec2 = DecoderStep::load(ws, "decode2", EMBED_DIM, c3, 512);
        let dec3 = DecoderStep::load(ws, "decode3", 512, c2, 256);
        let dec4 = DecoderStep::load(ws, "decode4", 256, c1, 128);
        let out_w = ws.take("decode4.3.weight", &[1, 128, 1, 1]);
        let out_b = ws.take("decode4.3.bias", &[1]);
        let mut out_conv = Conv2d::from_torch(
            ConvKind::Pointwise,
            128,
            1,
            1,
            1,
            Padding::Symmetric,
            Act::Identity,
            &out_w,
            out_b,
        );
        out_conv.set_name("decode4.3.weight");
        let n4 = shapes[3].npix();
        let embed = EmbedBufs {
            a: vec![0.0; n4 * 256],
            b: vec![0.0; n4 * 256],
            cols: vec![0.0; te_query.te2.scratch_len(shapes[3].h, shapes[3].w)],
            emb: vec![0.0; n4 * EMBED_DIM],
        };
        Self {
            te_query,
            te_ref,
            group_dw,
            group_pw,
            ca_fc1,
            ca_fc2,
            dec2,
            dec3,
            dec4,
            out_conv,
            shapes,
            input_size,
            embed,
            sim: vec![0.0; n4],
            sim_one: vec![0.0; n4],
            grp_in: vec![0.0; GROUPS * n4 * 2 * GROUP],
            grp_dw: vec![0.0; GROUPS * n4 * 2 * GROUP],
            grp_pw: vec![0.0; GROUPS * n4 * EMBED_DIM],
            ca: vec![0.0; 3 * EMBED_DIM + 2 * CA_HIDDEN],
            grouped: vec![0.0; n4 * EMBED_DIM],
            low: vec![0.0; shapes[2].npix() * 512],
            d16: vec![0.0; shapes[2].npix() * 512],
            d32: vec![0.0; shapes[1].npix() * 256],
            d64: vec![0.0; shapes[0].npix() * 128],
            logits: vec![0.0; shapes[0].npix()],
            residual,
            raw_sim: vec![0.0; if residual.is_some() { n4 } else { 0 }],
            raw_one: vec![0.0; if residual.is_some() { n4 } else { 0 }],
            raw_up: vec![
                0.0;
                if residual.is_some() {
                    input_size * input_size
                } else {
                    0
                }
            ],
        }
    }

    /// The similarity map of the last forward (stride-32 grid, row-major): per pixel, the
    /// maximum over references of the cosine similarity.
    pub fn similarity(&self) -> &[f32] {
        &self.sim
    }

    /// The average-pooled reference texture embedding of stride-32 reference features, into `r`.
    pub fn reference_embedding(
        &mut self,
        ctx: &Ctx,
        feat4: &[f32],
        r: &mut [f32],
    ) -> Result<(), NnError> {
        let s = self.shapes[3];
        let t = profile::span(HEAD_BASE + 10);
        self.te_ref.forward(ctx, feat4, s, &mut self.embed)?;
        drop(t);
        let _t = profile::span(HEAD_BASE + 11);
        ops::global_avg(&self.embed.emb, s.npix(), EMBED_DIM, EMBED_DIM, r);
        Ok(())
    }

    /// The model's baseline residual scale, if it has one.
    pub fn baseline_residual(&self) -> Option<f32> {
        self.residual
    }

    /// Run the query branch's head on the query's four features with pooled reference embeddings
    /// `refs` (`EMBED_DIM` floats each, concatenated, at least one); writes `input_size^2`
    /// probabilities. `raw_refs` are the references' average-pooled stride-32 backbone features
    /// (the stride-32 channel count each, in the order of `refs`), read only by a model with a
    /// baseline residual.
    pub fn forward(
        &mut self,
        ctx: &Ctx,
        feats: [&[f32]; 4],
        refs: &[f32],
        raw_refs: &[f32],
        prob: &mut [f32],
    ) -> Result<(), NnError> {
        let [s1, s2, s3, s4] = self.shapes;
        let n4 = s4.npix();
        let t = profile::span(HEAD_BASE);
        self.te_query.forward(ctx, feats[3], s4, &mut self.embed)?;
        drop(t);
        let t = profile::span(HEAD_BASE + 1);
        let emb = &self.embed.emb;
        // Similarity: max over references.
        self.sim.fill(f32::NEG_INFINITY);
        for r in refs.chunks_exact(EMBED_DIM) {
            ops::cosine_map(emb, n4, EMBED_DIM, r, COS_EPS, &mut self.sim_one);
            self.sim
                .iter_mut()
                .zip(&self.sim_one)
                .for_each(|(m, v)| *m = m.max(*v));
        }
        // Local grouping input: group g rows [g*n4, (g+1)*n4) = [emb_g * sim, emb_g].
        drop(t);
        let t = profile::span(HEAD_BASE + 2);
        let w2 = 2 * GROUP;
        for g in 0..GROUPS {
            for p in 0..n4 {
                let src = &emb[p * EMBED_DIM + g * GROUP..p * EMBED_DIM + (g + 1) * GROUP];
                let dst = &mut self.grp_in[(g * n4 + p) * w2..(g * n4 + p + 1) * w2];
                let (masked, plain) = dst.split_at_mut(GROUP);
                let sv = self.sim[p];
                masked.iter_mut().zip(src).for_each(|(d, x)| *d = x * sv);
                plain.copy_from_slice(src);
            }
        }
        drop(t);
        let t = profile::span(HEAD_BASE + 3);
        for g in 0..GROUPS {
            let span = g * n4 * w2..(g + 1) * n4 * w2;
            self.group_dw.forward(
                ctx,
                &self.grp_in[span.clone()],
                s4.h,
                s4.w,
                w2,
                &mut self.grp_dw[span],
                w2,
                &mut [],
            )?;
        }
        drop(t);
        let t = profile::span(HEAD_BASE + 4);
        // One GEMM for the 4 groups (shared weights).
        self.group_pw.forward(
            ctx,
            &self.grp_dw,
            GROUPS * s4.h,
            s4.w,
            w2,
            &mut self.grp_pw,
            EMBED_DIM,
            &mut [],
        )?;
        drop(t);
        let t = profile::span(HEAD_BASE + 5);
        // Shared channel attention per group, summed: sigmoid(fc2(relu(fc1(avg))) +
        // fc2(relu(fc1(max)))) = sigmoid(fc2(relu(fc1(avg)) + relu(fc1(max)))) (fc2 is linear
        // without bias), so fc1 runs once on both pooled vectors and fc2 once on their sum.
        let k = ctx.kernels;
        let (pools, rest) = self.ca.split_at_mut(2 * EMBED_DIM);
        let (att, hidden) = rest.split_at_mut(EMBED_DIM);
        let kerr = |layer| move |source| NnError::Kernel { layer, source };
        for g in 0..GROUPS {
            let x = &self.grp_pw[g * n4 * EMBED_DIM..(g + 1) * n4 * EMBED_DIM];
            let (avg, mx) = pools.split_at_mut(EMBED_DIM);
            k.global_avg_max_pool_f32(x, n4, EMBED_DIM, EMBED_DIM, avg, mx)
                .map_err(kerr("attention pool"))?;
            k.gemm_f32(
                2,
                pools,
                EMBED_DIM,
                &self.ca_fc1,
                KAct::Relu,
                hidden,
                CA_HIDDEN,
            )
            .map_err(kerr("attention fc1"))?;
            let (h_avg, h_max) = hidden.split_at_mut(CA_HIDDEN);
            h_avg
                .iter_mut()
                .zip(h_max.iter())
                .for_each(|(a, b)| *a += b);
            k.fc_f32(h_avg, &self.ca_fc2, KAct::Sigmoid, att)
                .map_err(kerr("attention fc2"))?;
            k.scale_channels_add_f32(
                x,
                EMBED_DIM,
                att,
                &mut self.grouped,
                EMBED_DIM,
                n4,
                EMBED_DIM,
                g > 0,
            )
            .map_err(kerr("attention scale"))?;
        }
        drop(t);
        let t = profile::span(HEAD_BASE + 6);
        // Decoder.
        let g4 = Shape { c: EMBED_DIM, ..s4 };
        self.dec2.forward(
            ctx,
            &self.grouped,
            g4,
            feats[2],
            s3,
            &mut self.low,
            &mut self.d16,
        )?;
        drop(t);
        let t = profile::span(HEAD_BASE + 7);
        let d16s = Shape { c: 512, ..s3 };
        self.dec3.forward(
            ctx,
            &self.d16,
            d16s,
            feats[1],
            s2,
            &mut self.low,
            &mut self.d32,
        )?;
        drop(t);
        let t = profile::span(HEAD_BASE + 8);
        let d32s = Shape { c: 256, ..s2 };
        self.dec4.forward(
            ctx,
            &self.d32,
            d32s,
            feats[0],
            s1,
            &mut self.low,
            &mut self.d64,
        )?;
        drop(t);
        let _t = profile::span(HEAD_BASE + 9);
        self.out_conv.forward(
            ctx,
            &self.d64,
            s1.h,
            s1.w,
            128,
            &mut self.logits,
            1,
            &mut [],
        )?;
        let n = self.input_size;
        ctx.kernels
            .resize_bilinear_f32(&self.logits, s1.h, s1.w, 1, 1, prob, n, n, 1, 0..n)
            .map_err(|source| NnError::Kernel {
                layer: "output resize",
                source,
            })?;
        if let Some(scale) = self.residual {
            self.add_baseline_residual(
                ctx,
                scale,
                feats[3],
                refs.len() / EMBED_DIM,
                raw_refs,
                prob,
            )?;
        }
        ctx.kernels
            .act_inplace_f32(prob, n * n, 1, 1, KAct::Sigmoid)
            .map_err(|source| NnError::Kernel {
                layer: "output sigmoid",
                source,
            })
    }

    /// `logits += scale * (c - mean(c))`: `c` the baseline's similarity map (per stride-32
    /// position the maximum over references of the cosine similarity of the raw backbone
    /// features, as the head's own map takes the maximum), upsampled like the logits.
    fn add_baseline_residual(
        &mut self,
        ctx: &Ctx,
        scale: f32,
        feat4: &[f32],
        n_refs: usize,
        raw_refs: &[f32],
        logits: &mut [f32],
    ) -> Result<(), NnError> {
        let s4 = self.shapes[3];
        let n = self.input_size;
        if n_refs == 0 || raw_refs.len() != n_refs * s4.c {
            return Err(NnError::InputShape {
                what: "pooled reference backbone features".into(),
                found: vec![raw_refs.len()],
                expected: vec![n_refs, s4.c],
            });
        }
        self.raw_sim.fill(f32::NEG_INFINITY);
        for r in raw_refs.chunks_exact(s4.c) {
            ops::cosine_map(feat4, s4.npix(), s4.c, r, COS_EPS, &mut self.raw_one);
            self.raw_sim
                .iter_mut()
                .zip(&self.raw_one)
                .for_each(|(m, v)| *m = m.max(*v));
        }
        ctx.kernels
            .resize_bilinear_f32(
                &self.raw_sim,
                s4.h,
                s4.w,
                1,
                1,
                &mut self.raw_up,
                n,
                n,
                1,
                0..n,
            )
            .map_err(|source| NnError::Kernel {
                layer: "baseline residual resize",
                source,
            })?;
        let mean = ops::mean_f64(&self.raw_up);
        logits
            .iter_mut()
            .zip(&self.raw_up)
            .for_each(|(z, c)| *z += scale * (c - mean));
        Ok(())
    }
}
