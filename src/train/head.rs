//! The MOSTS head in training form: the architecture of `nn::head` (DESIGN.md section 2) with
//! BatchNorm in training mode, a forward that keeps what the backward needs, and the backward.
//!
//! Data flow for a batch of `B` (query features `f1..f4` at strides 4..32, reference `r4`):
//! * texture embeddings: query `encode_texture` on `f4`, reference `encode_texture1` on `r4`
//!   (or the query's with `shared`), each 1x1 -> 256, 3x3 -> 256, 1x1 -> 1024 with BN + ReLU;
//! * `r = avgpool(reference embedding)`, `sim = cos(q, r)` per position;
//! * 4 groups `[q_g * sim, q_g]` through ONE block `embedding.*` (dw 3x3, BN, ReLU, 1x1 -> 1024,
//!   BN, ReLU) and ONE channel attention `ca.*`, summed. The block is called once per group, as a
//!   PyTorch module applied four times: training-mode BN statistics are per group call and the
//!   running statistics are updated four times per step.
//! * decoder `decode2..4`: `relu(bn(conv1x1(concat[up2(x), skip])))` computed as
//!   `up2(x W_a^T) + skip W_b^T` (exact: bilinear resampling is linear and per channel), then
//!   `decode4.3` (1x1 -> 1 with bias), bilinear x4, sigmoid.
//!
//! Activations are `[B * h * w, c]` row-major; the loss gradient comes in at the `input^2`
//! logits. Parameters live in a [`ParamSet`] under the authors' names.

use super::grad::conv::{
    conv1x1_backward, conv1x1_forward, conv3x3_backward, conv3x3_forward, depthwise3x3_backward,
    depthwise3x3_forward,
};
use super::grad::gemm::{gemm, view, view_mut};
use super::grad::norm::{bn_backward_train, bn_forward_eval, bn_forward_train, BnCache, BnRef};
use super::grad::pool::{attention_backward, attention_forward, avg_pool_forward, AttentionCache};
use super::grad::sim::{
    cosine_backward, cosine_forward, group_input_backward, group_input_forward, resize_backward,
    resize_forward, sigmoid,
};
use super::params::{BnIdx, ParamSet};
use crate::nn::features::Shape;
use crate::util::rng::Rng;

/// Texture embedding width.
pub const EMBED: usize = 1024;
const MID: usize = 256;
const GROUP: usize = 256;
const GROUPS: usize = EMBED / GROUP;
const CA_HIDDEN: usize = 64;
const DEC: [usize; 3] = [512, 256, 128];
const COS_EPS: f32 = 1e-8;
/// BatchNorm eps of the head.
const BN_EPS: f32 = 1e-5;

#[derive(Debug, Clone, Copy)]
struct Embed {
    w1: usize,
    bn1: BnIdx,
    w2: usize,
    bn2: BnIdx,
    w3: usize,
    bn3: BnIdx,
}

#[derive(Debug, Clone, Default)]
struct EmbedActs {
    a1: Vec<f32>,
    y1: Vec<f32>,
    c1: BnCache,
    cols: Vec<f32>,
    a2: Vec<f32>,
    y2: Vec<f32>,
    c2: BnCache,
    a3: Vec<f32>,
    y3: Vec<f32>,
    c3: BnCache,
}

impl EmbedActs {
    fn new(m: usize) -> Self {
        Self {
            a1: vec![0.0; m * MID],
            y1: vec![0.0; m * MID],
            c1: BnCache::new(m, MID),
            cols: vec![0.0; m * 9 * MID],
            a2: vec![0.0; m * MID],
            y2: vec![0.0; m * MID],
            c2: BnCache::new(m, MID),
            a3: vec![0.0; m * EMBED],
            y3: vec![0.0; m * EMBED],
            c3: BnCache::new(m, EMBED),
        }
    }
}

#[derive(Debug, Clone, Default)]
struct GroupActs {
    gin: Vec<f32>,
    dw: Vec<f32>,
    dwy: Vec<f32>,
    c_dw: BnCache,
    pw: Vec<f32>,
    pwy: Vec<f32>,
    c_pw: BnCache,
    ca: AttentionCache,
}

#[derive(Debug, Clone, Default)]
struct DecActs {
    low: Vec<f32>,
    z: Vec<f32>,
    y: Vec<f32>,
    c: BnCache,
}

/// Every activation of one batch.
#[derive(Debug, Clone, Default)]
struct Acts {
    batch: usize,
    q: EmbedActs,
    r: EmbedActs,
    rpool: Vec<f32>,
    sim: Vec<f32>,
    groups: Vec<GroupActs>,
    grouped: Vec<f32>,
    dec: [DecActs; 3],
    logits: Vec<f32>,
    up: Vec<f32>,
    /// The baseline residual's pooled raw reference features, similarity map and its upsampling.
    res_pool: Vec<f32>,
    res_sim: Vec<f32>,
    res_up: Vec<f32>,
}

/// One batch of frozen-backbone features: query features at strides 4, 8, 16, 32 and the
/// reference's stride-32 feature, each `[B * h * w, c]`.
#[derive(Debug, Clone, Default)]
pub struct BatchFeatures {
    /// Samples in the batch.
    pub batch: usize,
    /// Query features.
    pub query: [Vec<f32>; 4],
    /// Reference stride-32 feature.
    pub reference: Vec<f32>,
}

impl BatchFeatures {
    /// Zeroed buffers for `batch` samples of features shaped `shapes`.
    pub fn new(batch: usize, shapes: &[Shape; 4]) -> Self {
        Self {
            batch,
            query: shapes.map(|s| vec![0.0; batch * s.len()]),
            reference: vec![0.0; batch * shapes[3].len()],
        }
    }
}

/// The trainable head with its activation buffers.
#[derive(Debug, Clone)]
pub struct TrainHead {
    /// Parameters and running statistics under the authors' names.
    pub params: ParamSet,
    /// Backbone feature shapes (stride 4, 8, 16, 32) for one sample.
    pub shapes: [Shape; 4],
    /// Input side (the output probability map is `input_size^2`).
    pub input_size: usize,
    /// Query and reference share one texture embedding.
    pub shared: bool,
    /// Threads of the GEMMs.
    pub threads: usize,
    /// The baseline residual's scale (`mosts.baseline_residual` of the exported model; 0: none):
    /// the forward adds `residual * (c - mean(c))` to the logits, `c` the cosine map of the raw
    /// stride-32 backbone features of the query and the pooled reference, upsampled. It is a
    /// constant of the sample, so the backward is unchanged.
    pub residual: f32,
    te_q: Embed,
    te_r: Embed,
    dw: usize,
    bn_dw: BnIdx,
    pw: usize,
    bn_pw: BnIdx,
    fc1: usize,
    fc2: usize,
    dec_w: [usize; 3],
    dec_bn: [BnIdx; 3],
    out_w: usize,
    out_b: usize,
    acts: Acts,
}

fn add_embed(ps: &mut ParamSet, p: &str, cin: usize, rng: &mut Rng) -> Embed {
    let w1 = ps.add_conv(&format!("{p}.TE1.0.weight"), MID, cin, 1, rng);
    let bn1 = ps.add_bn(&format!("{p}.TE1.1"), MID);
    let w2 = ps.add_conv(&format!("{p}.TE2.0.weight"), MID, MID, 3, rng);
    let bn2 = ps.add_bn(&format!("{p}.TE2.1"), MID);
    let w3 = ps.add_conv(&format!("{p}.TE3.0.weight"), EMBED, MID, 1, rng);
    let bn3 = ps.add_bn(&format!("{p}.TE3.1"), EMBED);
    Embed {
        w1,
        bn1,
        w2,
        bn2,
        w3,
        bn3,
    }
}

/// BatchNorm forward (training or eval mode) with ReLU.
#[allow(clippy::too_many_arguments)]
fn bn_relu(
    ps: &mut ParamSet,
    bn: BnIdx,
    x: &[f32],
    m: usize,
    c: usize,
    train: bool,
    cache: &mut BnCache,
    y: &mut [f32],
) {
    let ParamSet {
        values, buffers, ..
    } = ps;
    let r = BnRef {
        gamma: &values[bn.gamma],
        beta: &values[bn.beta],
        eps: BN_EPS,
    };
    if train {
        let (lo, hi) = buffers.split_at_mut(bn.var);
        bn_forward_train(x, m, c, r, &mut lo[bn.mean], &mut hi[0], true, cache, y);
    } else {
        bn_forward_eval(x, m, c, r, &buffers[bn.mean], &buffers[bn.var], true, y);
    }
}

/// BatchNorm + ReLU backward: `dy` (overwritten) at the output, `dx` out.
#[allow(clippy::too_many_arguments)]
fn bn_relu_back(
    ps: &mut ParamSet,
    bn: BnIdx,
    dy: &mut [f32],
    y: &[f32],
    m: usize,
    c: usize,
    cache: &BnCache,
    dx: &mut [f32],
) {
    let ParamSet { values, grads, .. } = ps;
    let (lo, hi) = grads.split_at_mut(bn.beta);
    bn_backward_train(
        dy,
        y,
        m,
        c,
        &values[bn.gamma],
        true,
        cache,
        &mut lo[bn.gamma],
        &mut hi[0],
        dx,
    );
}

impl TrainHead {
    /// A head with PyTorch's default initialisation (seeded) for backbone features of `shapes`.
    pub fn new(shapes: [Shape; 4], input_size: usize, shared: bool, seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let mut ps = ParamSet::default();
        let [c1, c2, c3, c4] = shapes.map(|s| s.c);
        let te_q = add_embed(&mut ps, "encode_texture", c4, &mut rng);
        let te_r = if shared {
            te_q
        } else {
            add_embed(&mut ps, "encode_texture1", c4, &mut rng)
        };
        let dw = ps.add_conv("embedding.0.weight", 2 * GROUP, 1, 3, &mut rng);
        let bn_dw = ps.add_bn("embedding.1", 2 * GROUP);
        let pw = ps.add_conv("embedding.3.weight", EMBED, 2 * GROUP, 1, &mut rng);
        let bn_pw = ps.add_bn("embedding.4", EMBED);
        let fc1 = ps.add_conv("ca.fc1.weight", CA_HIDDEN, EMBED, 1, &mut rng);
        let fc2 = ps.add_conv("ca.fc2.weight", EMBED, CA_HIDDEN, 1, &mut rng);
        let ins = [EMBED + c3, DEC[0] + c2, DEC[1] + c1];
        let mut dec_w = [0; 3];
        let mut dec_bn = [BnIdx {
            gamma: 0,
            beta: 0,
            mean: 0,
            var: 0,
        }; 3];
        for i in 0..3 {
            dec_w[i] = ps.add_conv(
                &format!("decode{}.0.weight", i + 2),
                DEC[i],
                ins[i],
                1,
                &mut rng,
            );
            dec_bn[i] = ps.add_bn(&format!("decode{}.1", i + 2), DEC[i]);
        }
        let out_w = ps.add_conv("decode4.3.weight", 1, DEC[2], 1, &mut rng);
        let bound = 1.0 / (DEC[2] as f32).sqrt();
        let out_b = ps.add_uniform("decode4.3.bias", &[1], bound, false, &mut rng);
        Self {
            params: ps,
            shapes,
            input_size,
            shared,
            threads: 1,
            residual: 0.0,
            te_q,
            te_r,
            dw,
            bn_dw,
            pw,
            bn_pw,
            fc1,
            fc2,
            dec_w,
            dec_bn,
            out_w,
            out_b,
            acts: Acts::default(),
        }
    }

    fn ensure(&mut self, batch: usize) {
        if self.acts.batch == batch {
            return;
        }
        let [s1, s2, s3, s4] = self.shapes;
        let m4 = batch * s4.npix();
        let fine = [batch * s3.npix(), batch * s2.npix(), batch * s1.npix()];
        let coarse = [m4, fine[0], fine[1]];
        let n = self.input_size;
        self.acts = Acts {
            batch,
            q: EmbedActs::new(m4),
            r: EmbedActs::new(m4),
            rpool: vec![0.0; batch * EMBED],
            sim: vec![0.0; m4],
            groups: (0..GROUPS)
                .map(|_| GroupActs {
                    gin: vec![0.0; m4 * 2 * GROUP],
                    dw: vec![0.0; m4 * 2 * GROUP],
                    dwy: vec![0.0; m4 * 2 * GROUP],
                    c_dw: BnCache::new(m4, 2 * GROUP),
                    pw: vec![0.0; m4 * EMBED],
                    pwy: vec![0.0; m4 * EMBED],
                    c_pw: BnCache::new(m4, EMBED),
                    ca: AttentionCache::new(batch, EMBED, CA_HIDDEN),
                })
                .collect(),
            grouped: vec![0.0; m4 * EMBED],
            dec: [0, 1, 2].map(|i| DecActs {
                low: vec![0.0; coarse[i] * DEC[i]],
                z: vec![0.0; fine[i] * DEC[i]],
                y: vec![0.0; fine[i] * DEC[i]],
                c: BnCache::new(fine[i], DEC[i]),
            }),
            logits: vec![0.0; fine[2]],
            up: vec![0.0; batch * n * n],
            res_pool: Vec::new(),
            res_sim: Vec::new(),
            res_up: Vec::new(),
        };
    }

    fn embed_forward(&mut self, reference: bool, x: &[f32], batch: usize, train: bool) {
        let s4 = self.shapes[3];
        let m = batch * s4.npix();
        let t = self.threads;
        let e = if reference { self.te_r } else { self.te_q };
        let a = if reference {
            &mut self.acts.r
        } else {
            &mut self.acts.q
        };
        let ps = &mut self.params;
        conv1x1_forward(t, x, m, s4.c, &ps.values[e.w1], MID, &mut a.a1, false);
        bn_relu(ps, e.bn1, &a.a1, m, MID, train, &mut a.c1, &mut a.y1);
        conv3x3_forward(
            t,
            &a.y1,
            batch,
            s4.h,
            s4.w,
            MID,
            &ps.values[e.w2],
            MID,
            &mut a.cols,
            &mut a.a2,
        );
        bn_relu(ps, e.bn2, &a.a2, m, MID, train, &mut a.c2, &mut a.y2);
        conv1x1_forward(t, &a.y2, m, MID, &ps.values[e.w3], EMBED, &mut a.a3, false);
        bn_relu(ps, e.bn3, &a.a3, m, EMBED, train, &mut a.c3, &mut a.y3);
    }

    /// Forward a batch; `train` selects training-mode BatchNorm (batch statistics, running
    /// statistics updated) or eval mode. Returns the `B * input^2` logits (before the sigmoid).
    pub fn forward(&mut self, f: &BatchFeatures, train: bool) -> &[f32] {
        let batch = f.batch;
        self.ensure(batch);
        let [s1, s2, s3, s4] = self.shapes;
        let n4 = s4.npix();
        let m4 = batch * n4;
        let t = self.threads;
        self.embed_forward(false, &f.query[3], batch, train);
        self.embed_forward(true, &f.reference, batch, train);
        let a = &mut self.acts;
        avg_pool_forward(&a.r.y3, batch, n4, EMBED, &mut a.rpool);
        cosine_forward(&a.q.y3, batch, n4, EMBED, &a.rpool, COS_EPS, &mut a.sim);
        let ps = &mut self.params;
        for g in 0..GROUPS {
            let ga = &mut a.groups[g];
            group_input_forward(&a.q.y3, m4, EMBED, g, GROUP, &a.sim, &mut ga.gin);
            depthwise3x3_forward(
                &ga.gin,
                batch,
                s4.h,
                s4.w,
                2 * GROUP,
                &ps.values[self.dw],
                &mut ga.dw,
            );
            bn_relu(
                ps,
                self.bn_dw,
                &ga.dw,
                m4,
                2 * GROUP,
                train,
                &mut ga.c_dw,
                &mut ga.dwy,
            );
            conv1x1_forward(
                t,
                &ga.dwy,
                m4,
                2 * GROUP,
                &ps.values[self.pw],
                EMBED,
                &mut ga.pw,
                false,
            );
            bn_relu(
                ps,
                self.bn_pw,
                &ga.pw,
                m4,
                EMBED,
                train,
                &mut ga.c_pw,
                &mut ga.pwy,
            );
            attention_forward(
                &ga.pwy,
                batch,
                n4,
                EMBED,
                &ps.values[self.fc1],
                &ps.values[self.fc2],
                CA_HIDDEN,
                &mut ga.ca,
                &mut a.grouped,
                g > 0,
            );
        }
        // Decoder.
        let coarse = [s4, s3, s2];
        let skips = [s3, s2, s1];
        for i in 0..3 {
            let (xs, ss) = (coarse[i], skips[i]);
            let cup = if i == 0 { EMBED } else { DEC[i - 1] };
            let cout = DEC[i];
            let cin = cup + ss.c;
            let (before, rest) = a.dec.split_at_mut(i);
            let d = &mut rest[0];
            let x: &[f32] = if i == 0 { &a.grouped } else { &before[i - 1].y };
            let w = view(&ps.values[self.dec_w[i]], cout, cin);
            let mc = batch * xs.npix();
            let mf = batch * ss.npix();
            gemm(
                t,
                view_mut(&mut d.low, mc, cout),
                view(x, mc, cup),
                w.subcols(0, cup).transpose(),
                false,
            );
            resize_forward(&d.low, batch, xs.h, xs.w, cout, ss.h, ss.w, &mut d.z, false);
            gemm(
                t,
                view_mut(&mut d.z, mf, cout),
                view(&f.query[2 - i], mf, ss.c),
                w.subcols(cup, ss.c).transpose(),
                true,
            );
            bn_relu(
                ps,
                self.dec_bn[i],
                &d.z,
                mf,
                cout,
                train,
                &mut d.c,
                &mut d.y,
            );
        }
        let m1 = batch * s1.npix();
        conv1x1_forward(
            t,
            &a.dec[2].y,
            m1,
            DEC[2],
            &ps.values[self.out_w],
            1,
            &mut a.logits,
            false,
        );
        let b = ps.values[self.out_b][0];
        a.logits.iter_mut().for_each(|v| *v += b);
        let n = self.input_size;
        resize_forward(&a.logits, batch, s1.h, s1.w, 1, n, n, &mut a.up, false);
        if self.residual > 0.0 {
            add_baseline_residual(self.residual, f, s4, n, a);
        }
        &self.acts.up
    }

    /// Zero the output convolution (`decode4.3`, weight and bias): the head then starts at
    /// logit 0 everywhere, so with a baseline residual the first forward is the baseline's map
    /// (`sigmoid(residual * (c - mean(c)))`) and training adds to it.
    pub fn zero_output(&mut self) {
        self.params.values[self.out_w].fill(0.0);
        self.params.values[self.out_b].fill(0.0);
    }

    /// Probabilities of the last forward (`sigmoid` of its logits) into `out`.
    pub fn probabilities(&self, out: &mut [f32]) {
        out.iter_mut()
            .zip(&self.acts.up)
            .for_each(|(o, z)| *o = sigmoid(*z));
    }

    /// Backward of the last training-mode forward given `dz` (gradient at the `B * input^2`
    /// logits); accumulates into `params.grads`.
    pub fn backward(&mut self, f: &BatchFeatures, dz: &[f32]) {
        let batch = self.acts.batch;
        let [s1, s2, s3, s4] = self.shapes;
        let n4 = s4.npix();
        let m4 = batch * n4;
        let m1 = batch * s1.npix();
        let t = self.threads;
        let n = self.input_size;
        let a = &mut self.acts;
        let ps = &mut self.params;
        // Output conv and upsampling.
        let mut dlog = vec![0.0f32; m1];
        resize_backward(dz, batch, s1.h, s1.w, 1, n, n, &mut dlog);
        ps.grads[self.out_b][0] += dlog.iter().sum::<f32>();
        let mut dy = vec![0.0f32; m1 * DEC[2]];
        {
            let (vals, grads) = (&ps.values, &mut ps.grads);
            conv1x1_backward(
                t,
                &a.dec[2].y,
                m1,
                DEC[2],
                &vals[self.out_w],
                1,
                &dlog,
                &mut grads[self.out_w],
                Some(&mut dy),
            );
        }
        // Decoder, last to first.
        let coarse = [s4, s3, s2];
        let skips = [s3, s2, s1];
        for i in (0..3).rev() {
            let (xs, ss) = (coarse[i], skips[i]);
            let cup = if i == 0 { EMBED } else { DEC[i - 1] };
            let cout = DEC[i];
            let cin = cup + ss.c;
            let mc = batch * xs.npix();
            let mf = batch * ss.npix();
            let mut dzf = vec![0.0f32; mf * cout];
            bn_relu_back(
                ps,
                self.dec_bn[i],
                &mut dy,
                &a.dec[i].y,
                mf,
                cout,
                &a.dec[i].c,
                &mut dzf,
            );
            let mut dlow = vec![0.0f32; mc * cout];
            resize_backward(&dzf, batch, xs.h, xs.w, cout, ss.h, ss.w, &mut dlow);
            let x: &[f32] = if i == 0 { &a.grouped } else { &a.dec[i - 1].y };
            let (vals, grads) = (&ps.values, &mut ps.grads);
            let mut gw = view_mut(&mut grads[self.dec_w[i]], cout, cin);
            gemm(
                t,
                gw.as_mut().subcols_mut(cup, ss.c),
                view(&dzf, mf, cout).transpose(),
                view(&f.query[2 - i], mf, ss.c),
                true,
            );
            gemm(
                t,
                gw.subcols_mut(0, cup),
                view(&dlow, mc, cout).transpose(),
                view(x, mc, cup),
                true,
            );
            let mut dx = vec![0.0f32; mc * cup];
            let w = view(&vals[self.dec_w[i]], cout, cin);
            gemm(
                t,
                view_mut(&mut dx, mc, cup),
                view(&dlow, mc, cout),
                w.subcols(0, cup),
                false,
            );
            dy = dx;
        }
        // dy is now the gradient at `grouped` (m4 x EMBED): the same for every group.
        let dgrouped = dy;
        let mut dq = vec![0.0f32; m4 * EMBED];
        let mut dsim = vec![0.0f32; m4];
        let mut dx = vec![0.0f32; m4 * EMBED];
        let mut dpw = vec![0.0f32; m4 * EMBED];
        let mut ddwy = vec![0.0f32; m4 * 2 * GROUP];
        let mut ddw = vec![0.0f32; m4 * 2 * GROUP];
        let mut dgin = vec![0.0f32; m4 * 2 * GROUP];
        for g in 0..GROUPS {
            let ga = &a.groups[g];
            {
                let (vals, grads) = (&ps.values, &mut ps.grads);
                let (lo, hi) = grads.split_at_mut(self.fc2);
                attention_backward(
                    &ga.pwy,
                    &dgrouped,
                    batch,
                    n4,
                    EMBED,
                    &vals[self.fc1],
                    &vals[self.fc2],
                    CA_HIDDEN,
                    &ga.ca,
                    &mut lo[self.fc1],
                    &mut hi[0],
                    &mut dx,
                );
            }
            bn_relu_back(
                ps, self.bn_pw, &mut dx, &ga.pwy, m4, EMBED, &ga.c_pw, &mut dpw,
            );
            {
                let (vals, grads) = (&ps.values, &mut ps.grads);
                conv1x1_backward(
                    t,
                    &ga.dwy,
                    m4,
                    2 * GROUP,
                    &vals[self.pw],
                    EMBED,
                    &dpw,
                    &mut grads[self.pw],
                    Some(&mut ddwy),
                );
            }
            bn_relu_back(
                ps,
                self.bn_dw,
                &mut ddwy,
                &ga.dwy,
                m4,
                2 * GROUP,
                &ga.c_dw,
                &mut ddw,
            );
            {
                let (vals, grads) = (&ps.values, &mut ps.grads);
                depthwise3x3_backward(
                    &ga.gin,
                    batch,
                    s4.h,
                    s4.w,
                    2 * GROUP,
                    &vals[self.dw],
                    &ddw,
                    &mut grads[self.dw],
                    &mut dgin,
                );
            }
            group_input_backward(
                &a.q.y3, m4, EMBED, g, GROUP, &a.sim, &dgin, &mut dq, &mut dsim,
            );
        }
        let mut drpool = vec![0.0f32; batch * EMBED];
        cosine_backward(
            &a.q.y3,
            batch,
            n4,
            EMBED,
            &a.rpool,
            COS_EPS,
            &dsim,
            &mut dq,
            &mut drpool,
        );
        // Average pool backward into the reference embedding.
        let mut dr = vec![0.0f32; m4 * EMBED];
        let inv = 1.0 / n4 as f32;
        for b in 0..batch {
            let d = &drpool[b * EMBED..(b + 1) * EMBED];
            for row in dr[b * n4 * EMBED..(b + 1) * n4 * EMBED].chunks_exact_mut(EMBED) {
                row.iter_mut().zip(d).for_each(|(o, v)| *o = v * inv);
            }
        }
        let (te_q, te_r) = (self.te_q, self.te_r);
        embed_backward(ps, te_q, &a.q, &f.query[3], batch, s4, t, dq);
        embed_backward(ps, te_r, &a.r, &f.reference, batch, s4, t, dr);
    }
}

/// `a.up += scale * (c - mean(c))` per sample: `c` the cosine similarity of the raw stride-32
/// query features with the sample's pooled raw reference features, upsampled to `n x n` (the
/// engine's `nn::head` does the same).
fn add_baseline_residual(scale: f32, f: &BatchFeatures, s4: Shape, n: usize, a: &mut Acts) {
    let batch = f.batch;
    let n4 = s4.npix();
    a.res_pool.resize(batch * s4.c, 0.0);
    a.res_sim.resize(batch * n4, 0.0);
    a.res_up.resize(batch * n * n, 0.0);
    avg_pool_forward(&f.reference, batch, n4, s4.c, &mut a.res_pool);
    cosine_forward(
        &f.query[3],
        batch,
        n4,
        s4.c,
        &a.res_pool,
        COS_EPS,
        &mut a.res_sim,
    );
    resize_forward(&a.res_sim, batch, s4.h, s4.w, 1, n, n, &mut a.res_up, false);
    for (z, c) in
        a.up.chunks_exact_mut(n * n)
            .zip(a.res_up.chunks_exact(n * n))
    {
        let mean = crate::nn::ops::mean_f64(c);
        z.iter_mut()
            .zip(c)
            .for_each(|(z, c)| *z += scale * (c - mean));
    }
}

#[allow(clippy::too_many_arguments)]
fn embed_backward(
    ps: &mut ParamSet,
    e: Embed,
    a: &EmbedActs,
    x: &[f32],
    batch: usize,
    s4: Shape,
    t: usize,
    mut dy3: Vec<f32>,
) {
    let m = batch * s4.npix();
    let mut da3 = vec![0.0f32; m * EMBED];
    bn_relu_back(ps, e.bn3, &mut dy3, &a.y3, m, EMBED, &a.c3, &mut da3);
    let mut dy2 = vec![0.0f32; m * MID];
    conv1x1_backward(
        t,
        &a.y2,
        m,
        MID,
        &ps.values[e.w3],
        EMBED,
        &da3,
        &mut ps.grads[e.w3],
        Some(&mut dy2),
    );
    let mut da2 = vec![0.0f32; m * MID];
    bn_relu_back(ps, e.bn2, &mut dy2, &a.y2, m, MID, &a.c2, &mut da2);
    let mut dy1 = vec![0.0f32; m * MID];
    let mut dcols = vec![0.0f32; a.cols.len()];
    conv3x3_backward(
        t,
        &a.cols,
        batch,
        s4.h,
        s4.w,
        MID,
        &ps.values[e.w2],
        MID,
        &da2,
        &mut ps.grads[e.w2],
        &mut dcols,
        Some(&mut dy1),
    );
    let mut da1 = vec![0.0f32; m * MID];
    bn_relu_back(ps, e.bn1, &mut dy1, &a.y1, m, MID, &a.c1, &mut da1);
    conv1x1_backward(
        t,
        x,
        m,
        s4.c,
        &ps.values[e.w1],
        MID,
        &da1,
        &mut ps.grads[e.w1],
        None,
    );
}
