//! The similarity part of the head and the resampling of the decoder, with backward passes:
//! cosine similarity of every query pixel with a pooled reference (PyTorch
//! `CosineSimilarity(dim=1, eps=1e-8)`: each norm clamped at eps), the local-grouping input
//! `[q_g * sim, q_g]` (multiply by the similarity map, channel split and concat), bilinear
//! resampling with align_corners = false (the taps of `nn::ops::bilinear_taps`) and its adjoint,
//! and the sigmoid.

use crate::nn::ops::bilinear_taps;

/// `sim[b, p] = <q[b, p], r[b]> / (max(|q[b, p]|, eps) max(|r[b]|, eps))` for `batch` images of
/// `n` pixels and `c` channels.
pub fn cosine_forward(
    q: &[f32],
    batch: usize,
    n: usize,
    c: usize,
    r: &[f32],
    eps: f32,
    sim: &mut [f32],
) {
    for b in 0..batch {
        let rb = &r[b * c..(b + 1) * c];
        let rn = rb.iter().map(|v| v * v).sum::<f32>().sqrt().max(eps);
        for p in 0..n {
            let x = &q[(b * n + p) * c..][..c];
            let (mut dot, mut xx) = (0.0f32, 0.0f32);
            for (a, v) in x.iter().zip(rb) {
                dot += a * v;
                xx += a * a;
            }
            sim[b * n + p] = dot / (xx.sqrt().max(eps) * rn);
        }
    }
}

/// Backward of [`cosine_forward`]: accumulates into `dq` and `dr`.
#[allow(clippy::too_many_arguments)]
pub fn cosine_backward(
    q: &[f32],
    batch: usize,
    n: usize,
    c: usize,
    r: &[f32],
    eps: f32,
    dsim: &[f32],
    dq: &mut [f32],
    dr: &mut [f32],
) {
    for b in 0..batch {
        let rb = &r[b * c..(b + 1) * c];
        let rr = rb.iter().map(|v| v * v).sum::<f32>().sqrt();
        let rn = rr.max(eps);
        let r_live = rr > eps;
        let mut drb = vec![0.0f32; c];
        for p in 0..n {
            let x = &q[(b * n + p) * c..][..c];
            let (mut dot, mut xx) = (0.0f32, 0.0f32);
            for (a, v) in x.iter().zip(rb) {
                dot += a * v;
                xx += a * a;
            }
            let xr = xx.sqrt();
            let xn = xr.max(eps);
            let g = dsim[b * n + p];
            let inv = 1.0 / (xn * rn);
            let s = dot * inv;
            // d s / d x = r / (|x||r|) - s x / |x|^2 (the second term only where |x| > eps).
            let kx = if xr > eps { s / (xr * xr) } else { 0.0 };
            let kr = if r_live { s / (rr * rr) } else { 0.0 };
            let dqp = &mut dq[(b * n + p) * c..][..c];
            for ch in 0..c {
                dqp[ch] += g * (rb[ch] * inv - kx * x[ch]);
                drb[ch] += g * (x[ch] * inv - kr * rb[ch]);
            }
        }
        dr[b * c..(b + 1) * c]
            .iter_mut()
            .zip(&drb)
            .for_each(|(d, v)| *d += v);
    }
}

/// Local-grouping input of group `g` (`width` channels taken from channel `g * width` of the
/// `c`-channel query embedding `q`, `m` rows): `out[p] = [q_g[p] * sim[p], q_g[p]]`
/// (`2 * width` channels).
pub fn group_input_forward(
    q: &[f32],
    m: usize,
    c: usize,
    g: usize,
    width: usize,
    sim: &[f32],
    out: &mut [f32],
) {
    for p in 0..m {
        let src = &q[p * c + g * width..][..width];
        let dst = &mut out[p * 2 * width..][..2 * width];
        let (masked, plain) = dst.split_at_mut(width);
        let s = sim[p];
        masked.iter_mut().zip(src).for_each(|(d, x)| *d = x * s);
        plain.copy_from_slice(src);
    }
}

/// Backward of [`group_input_forward`]: accumulates into `dq` (its group's channels) and `dsim`.
#[allow(clippy::too_many_arguments)]
pub fn group_input_backward(
    q: &[f32],
    m: usize,
    c: usize,
    g: usize,
    width: usize,
    sim: &[f32],
    dout: &[f32],
    dq: &mut [f32],
    dsim: &mut [f32],
) {
    for p in 0..m {
        let src = &q[p * c + g * width..][..width];
        let d = &dout[p * 2 * width..][..2 * width];
        let (dm, dp) = d.split_at(width);
        let s = sim[p];
        let mut acc = 0.0f32;
        let dst = &mut dq[p * c + g * width..][..width];
        for i in 0..width {
            dst[i] += dm[i] * s + dp[i];
            acc += dm[i] * src[i];
        }
        dsim[p] += acc;
    }
}

/// Bilinear resampling (align_corners = false) of `batch` images `h x w x c` to `oh x ow`;
/// overwrites `out`, or adds to it when `accumulate`.
#[allow(clippy::too_many_arguments)]
pub fn resize_forward(
    x: &[f32],
    batch: usize,
    h: usize,
    w: usize,
    c: usize,
    oh: usize,
    ow: usize,
    out: &mut [f32],
    accumulate: bool,
) {
    let tx: Vec<_> = (0..ow).map(|o| bilinear_taps(w, ow, o)).collect();
    for b in 0..batch {
        let xb = &x[b * h * w * c..(b + 1) * h * w * c];
        let ob = &mut out[b * oh * ow * c..(b + 1) * oh * ow * c];
        for oy in 0..oh {
            let (y0, y1, wy0, wy1) = bilinear_taps(h, oh, oy);
            for (ox, &(x0, x1, wx0, wx1)) in tx.iter().enumerate() {
                let a = &xb[(y0 * w + x0) * c..][..c];
                let bb = &xb[(y0 * w + x1) * c..][..c];
                let cc = &xb[(y1 * w + x0) * c..][..c];
                let d = &xb[(y1 * w + x1) * c..][..c];
                let o = &mut ob[(oy * ow + ox) * c..][..c];
                for i in 0..c {
                    let v = wy0 * (wx0 * a[i] + wx1 * bb[i]) + wy1 * (wx0 * cc[i] + wx1 * d[i]);
                    if accumulate {
                        o[i] += v;
                    } else {
                        o[i] = v;
                    }
                }
            }
        }
    }
}

/// Adjoint of [`resize_forward`]: `dx = R^T dout` (overwrites `dx`).
#[allow(clippy::too_many_arguments)]
pub fn resize_backward(
    dout: &[f32],
    batch: usize,
    h: usize,
    w: usize,
    c: usize,
    oh: usize,
    ow: usize,
    dx: &mut [f32],
) {
    let tx: Vec<_> = (0..ow).map(|o| bilinear_taps(w, ow, o)).collect();
    dx[..batch * h * w * c].fill(0.0);
    for b in 0..batch {
        let db = &dout[b * oh * ow * c..(b + 1) * oh * ow * c];
        let xb = &mut dx[b * h * w * c..(b + 1) * h * w * c];
        for oy in 0..oh {
            let (y0, y1, wy0, wy1) = bilinear_taps(h, oh, oy);
            for (ox, &(x0, x1, wx0, wx1)) in tx.iter().enumerate() {
                let g = &db[(oy * ow + ox) * c..][..c];
                for (iy, wy) in [(y0, wy0), (y1, wy1)] {
                    for (ix, wx) in [(x0, wx0), (x1, wx1)] {
                        let k = wy * wx;
                        let dst = &mut xb[(iy * w + ix) * c..][..c];
                        dst.iter_mut().zip(g).for_each(|(d, v)| *d += k * v);
                    }
                }
            }
        }
    }
}

/// Logistic sigmoid.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

#[cfg(test)]
mod tests {
    use super::super::check::{assert_grad, probe_loss};
    use super::*;
    use crate::util::rng::Rng;

    fn randn(rng: &mut Rng, n: usize) -> Vec<f32> {
        (0..n).map(|_| rng.normal()).collect()
    }

    #[test]
    fn cosine_gradients_and_value() {
        let mut rng = Rng::new(41);
        let (b, n, c) = (2, 5, 7);
        let q = randn(&mut rng, b * n * c);
        let r = randn(&mut rng, b * c);
        let probe = randn(&mut rng, b * n);
        let f = |q: &[f32], r: &[f32]| {
            let mut s = vec![0.0; b * n];
            cosine_forward(q, b, n, c, r, 1e-8, &mut s);
            probe_loss(&s, &probe)
        };
        let (mut dq, mut dr) = (vec![0.0; q.len()], vec![0.0; r.len()]);
        cosine_backward(&q, b, n, c, &r, 1e-8, &probe, &mut dq, &mut dr);
        assert_grad("cosine dq", &q, &dq, |v| f(v, &r));
        assert_grad("cosine dr", &r, &dr, |v| f(&q, v));
        let mut s = vec![0.0; b * n];
        let same: Vec<f32> = (0..b * n)
            .flat_map(|i| r[(i / n) * c..(i / n + 1) * c].to_vec())
            .collect();
        cosine_forward(&same, b, n, c, &r, 1e-8, &mut s);
        assert!(s.iter().all(|v| (v - 1.0).abs() < 1e-5));
    }

    #[test]
    fn group_input_gradients() {
        let mut rng = Rng::new(42);
        let (m, width, groups) = (6, 3, 2);
        let c = width * groups;
        let q = randn(&mut rng, m * c);
        let sim = randn(&mut rng, m);
        let probe = randn(&mut rng, m * 2 * width);
        let f = |q: &[f32], s: &[f32]| {
            let mut o = vec![0.0; m * 2 * width];
            group_input_forward(q, m, c, 1, width, s, &mut o);
            probe_loss(&o, &probe)
        };
        let (mut dq, mut ds) = (vec![0.0; q.len()], vec![0.0; m]);
        group_input_backward(&q, m, c, 1, width, &sim, &probe, &mut dq, &mut ds);
        assert_grad("group dq", &q, &dq, |v| f(v, &sim));
        assert_grad("group dsim", &sim, &ds, |v| f(&q, v));
    }

    #[test]
    fn resize_adjoint_and_gradients() {
        let mut rng = Rng::new(43);
        for (h, oh) in [(4, 8), (4, 16), (3, 6)] {
            let (b, c) = (2, 3);
            let x = randn(&mut rng, b * h * h * c);
            let probe = randn(&mut rng, b * oh * oh * c);
            let f = |x: &[f32]| {
                let mut o = vec![0.0; b * oh * oh * c];
                resize_forward(x, b, h, h, c, oh, oh, &mut o, false);
                probe_loss(&o, &probe)
            };
            let mut dx = vec![0.0; x.len()];
            resize_backward(&probe, b, h, h, c, oh, oh, &mut dx);
            assert_grad("resize", &x, &dx, f);
        }
        // Matches the engine's resize on PyTorch's 2x2 -> 4x4 example.
        let mut out = [0.0f32; 16];
        resize_forward(&[1.0, 2.0, 3.0, 4.0], 1, 2, 2, 1, 4, 4, &mut out, false);
        assert_eq!(out[1], 1.25);
        assert_eq!(out[5], 1.75);
    }

    #[test]
    fn sigmoid_gradient() {
        let x = [-3.0f32, -0.5, 0.0, 0.7, 4.0];
        let probe = [1.0f32, -2.0, 0.5, 1.5, -1.0];
        let f = |x: &[f32]| {
            let y: Vec<f32> = x.iter().map(|v| sigmoid(*v)).collect();
            probe_loss(&y, &probe)
        };
        let d: Vec<f32> = x
            .iter()
            .zip(&probe)
            .map(|(v, p)| {
                let s = sigmoid(*v);
                p * s * (1.0 - s)
            })
            .collect();
        assert_grad("sigmoid", &x, &d, f);
    }
}
