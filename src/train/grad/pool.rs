//! Global average and max pooling and the MOSTS channel attention
//! `x * sigmoid(fc2(relu(fc1(avg(x)))) + fc2(relu(fc1(max(x)))))`, with backward passes.
//! Activations are `g` instances of `n` pixels x `c` channels, row-major (`[g * n, c]`).
//! The max pool routes its gradient to the first maximum, as PyTorch's `AdaptiveMaxPool2d`.

use super::gemm::{gemm, view, view_mut};

/// `out[i, ch] = mean_p x[i, p, ch]`.
pub fn avg_pool_forward(x: &[f32], g: usize, n: usize, c: usize, out: &mut [f32]) {
    for i in 0..g {
        let o = &mut out[i * c..(i + 1) * c];
        o.fill(0.0);
        for row in x[i * n * c..(i + 1) * n * c].chunks_exact(c) {
            o.iter_mut().zip(row).for_each(|(a, v)| *a += v);
        }
        let inv = 1.0 / n as f32;
        o.iter_mut().for_each(|a| *a *= inv);
    }
}

/// `dx[i, p, ch] += dout[i, ch] / n`.
pub fn avg_pool_backward(dout: &[f32], g: usize, n: usize, c: usize, dx: &mut [f32]) {
    let inv = 1.0 / n as f32;
    for i in 0..g {
        let d = &dout[i * c..(i + 1) * c];
        for row in dx[i * n * c..(i + 1) * n * c].chunks_exact_mut(c) {
            row.iter_mut().zip(d).for_each(|(a, v)| *a += v * inv);
        }
    }
}

/// `out[i, ch] = max_p x[i, p, ch]`, `arg` = the first maximising pixel.
pub fn max_pool_forward(x: &[f32], g: usize, n: usize, c: usize, out: &mut [f32], arg: &mut [u32]) {
    for i in 0..g {
        let o = &mut out[i * c..(i + 1) * c];
        let a = &mut arg[i * c..(i + 1) * c];
        o.fill(f32::NEG_INFINITY);
        a.fill(0);
        for (p, row) in x[i * n * c..(i + 1) * n * c].chunks_exact(c).enumerate() {
            for ch in 0..c {
                if row[ch] > o[ch] {
                    o[ch] = row[ch];
                    a[ch] = p as u32;
                }
            }
        }
    }
}

/// `dx[i, arg[i, ch], ch] += dout[i, ch]`.
pub fn max_pool_backward(dout: &[f32], arg: &[u32], g: usize, n: usize, c: usize, dx: &mut [f32]) {
    for i in 0..g {
        for ch in 0..c {
            let p = arg[i * c + ch] as usize;
            dx[(i * n + p) * c + ch] += dout[i * c + ch];
        }
    }
}

/// Saved values of a channel-attention forward over `g` instances.
#[derive(Debug, Clone, Default)]
pub struct AttentionCache {
    avg: Vec<f32>,
    max: Vec<f32>,
    arg: Vec<u32>,
    h_avg: Vec<f32>,
    h_max: Vec<f32>,
    /// The attention weights `sigmoid(...)`, `g * c`.
    pub gate: Vec<f32>,
}

impl AttentionCache {
    /// Buffers for `g` instances of `c` channels and a hidden width `hid`.
    pub fn new(g: usize, c: usize, hid: usize) -> Self {
        Self {
            avg: vec![0.0; g * c],
            max: vec![0.0; g * c],
            arg: vec![0; g * c],
            h_avg: vec![0.0; g * hid],
            h_max: vec![0.0; g * hid],
            gate: vec![0.0; g * c],
        }
    }
}

/// Channel attention: `y (+)= x * gate` with `fc1` = `[hid, c]`, `fc2` = `[c, hid]` (PyTorch 1x1
/// conv weights without bias); overwrites `y` unless `accumulate`.
#[allow(clippy::too_many_arguments)]
pub fn attention_forward(
    x: &[f32],
    g: usize,
    n: usize,
    c: usize,
    fc1: &[f32],
    fc2: &[f32],
    hid: usize,
    cache: &mut AttentionCache,
    y: &mut [f32],
    accumulate: bool,
) {
    avg_pool_forward(x, g, n, c, &mut cache.avg);
    max_pool_forward(x, g, n, c, &mut cache.max, &mut cache.arg);
    let w1 = view(fc1, hid, c).transpose();
    gemm(
        1,
        view_mut(&mut cache.h_avg, g, hid),
        view(&cache.avg, g, c),
        w1,
        false,
    );
    gemm(
        1,
        view_mut(&mut cache.h_max, g, hid),
        view(&cache.max, g, c),
        w1,
        false,
    );
    cache.h_avg.iter_mut().for_each(|v| *v = v.max(0.0));
    cache.h_max.iter_mut().for_each(|v| *v = v.max(0.0));
    // fc2 is linear: fc2(h_avg) + fc2(h_max) = fc2(h_avg + h_max).
    let hsum: Vec<f32> = cache
        .h_avg
        .iter()
        .zip(&cache.h_max)
        .map(|(a, b)| a + b)
        .collect();
    let w2 = view(fc2, c, hid).transpose();
    gemm(
        1,
        view_mut(&mut cache.gate, g, c),
        view(&hsum, g, hid),
        w2,
        false,
    );
    cache
        .gate
        .iter_mut()
        .for_each(|v| *v = 1.0 / (1.0 + (-*v).exp()));
    for i in 0..g {
        let s = &cache.gate[i * c..(i + 1) * c];
        for (xr, yr) in x[i * n * c..(i + 1) * n * c]
            .chunks_exact(c)
            .zip(y[i * n * c..(i + 1) * n * c].chunks_exact_mut(c))
        {
            if accumulate {
                yr.iter_mut()
                    .zip(xr)
                    .zip(s)
                    .for_each(|((o, a), b)| *o += a * b);
            } else {
                yr.iter_mut()
                    .zip(xr)
                    .zip(s)
                    .for_each(|((o, a), b)| *o = a * b);
            }
        }
    }
}

/// Backward of [`attention_forward`]: writes `dx`, accumulates `dfc1`, `dfc2`.
#[allow(clippy::too_many_arguments)]
pub fn attention_backward(
    x: &[f32],
    dy: &[f32],
    g: usize,
    n: usize,
    c: usize,
    fc1: &[f32],
    fc2: &[f32],
    hid: usize,
    cache: &AttentionCache,
    dfc1: &mut [f32],
    dfc2: &mut [f32],
    dx: &mut [f32],
) {
    // Direct path and the gradient at the gate.
    let mut dz = vec![0.0f32; g * c];
    for i in 0..g {
        let s = &cache.gate[i * c..(i + 1) * c];
        let dzi = &mut dz[i * c..(i + 1) * c];
        let span = i * n * c..(i + 1) * n * c;
        for ((xr, dyr), dxr) in x[span.clone()]
            .chunks_exact(c)
            .zip(dy[span.clone()].chunks_exact(c))
            .zip(dx[span].chunks_exact_mut(c))
        {
            for ch in 0..c {
                dxr[ch] = dyr[ch] * s[ch];
                dzi[ch] += dyr[ch] * xr[ch];
            }
        }
        for ch in 0..c {
            dzi[ch] *= s[ch] * (1.0 - s[ch]);
        }
    }
    let hsum: Vec<f32> = cache
        .h_avg
        .iter()
        .zip(&cache.h_max)
        .map(|(a, b)| a + b)
        .collect();
    gemm(
        1,
        view_mut(dfc2, c, hid),
        view(&dz, g, c).transpose(),
        view(&hsum, g, hid),
        true,
    );
    let mut dh = vec![0.0f32; g * hid];
    gemm(
        1,
        view_mut(&mut dh, g, hid),
        view(&dz, g, c),
        view(fc2, c, hid),
        false,
    );
    let mask = |h: &[f32]| -> Vec<f32> {
        dh.iter()
            .zip(h)
            .map(|(d, v)| if *v > 0.0 { *d } else { 0.0 })
            .collect()
    };
    let (dha, dhm) = (mask(&cache.h_avg), mask(&cache.h_max));
    gemm(
        1,
        view_mut(dfc1, hid, c),
        view(&dha, g, hid).transpose(),
        view(&cache.avg, g, c),
        true,
    );
    gemm(
        1,
        view_mut(dfc1, hid, c),
        view(&dhm, g, hid).transpose(),
        view(&cache.max, g, c),
        true,
    );
    let (mut davg, mut dmax) = (vec![0.0f32; g * c], vec![0.0f32; g * c]);
    gemm(
        1,
        view_mut(&mut davg, g, c),
        view(&dha, g, hid),
        view(fc1, hid, c),
        false,
    );
    gemm(
        1,
        view_mut(&mut dmax, g, c),
        view(&dhm, g, hid),
        view(fc1, hid, c),
        false,
    );
    avg_pool_backward(&davg, g, n, c, dx);
    max_pool_backward(&dmax, &cache.arg, g, n, c, dx);
}

#[cfg(test)]
mod tests {
    use super::super::check::{assert_grad, probe_loss};
    use super::*;
    use crate::util::rng::Rng;

    fn randn(rng: &mut Rng, n: usize, s: f32) -> Vec<f32> {
        (0..n).map(|_| s * rng.normal()).collect()
    }

    #[test]
    fn pool_gradients() {
        let mut rng = Rng::new(31);
        let (g, n, c) = (3, 7, 5);
        let x = randn(&mut rng, g * n * c, 1.0);
        let probe = randn(&mut rng, g * c, 1.0);
        let favg = |x: &[f32]| {
            let mut o = vec![0.0; g * c];
            avg_pool_forward(x, g, n, c, &mut o);
            probe_loss(&o, &probe)
        };
        let fmax = |x: &[f32]| {
            let (mut o, mut a) = (vec![0.0; g * c], vec![0; g * c]);
            max_pool_forward(x, g, n, c, &mut o, &mut a);
            probe_loss(&o, &probe)
        };
        let mut dx = vec![0.0; x.len()];
        avg_pool_backward(&probe, g, n, c, &mut dx);
        assert_grad("avg pool", &x, &dx, favg);
        let (mut o, mut a) = (vec![0.0; g * c], vec![0; g * c]);
        max_pool_forward(&x, g, n, c, &mut o, &mut a);
        let mut dx = vec![0.0; x.len()];
        max_pool_backward(&probe, &a, g, n, c, &mut dx);
        // Every coordinate: the sparse gradient must match where it is non-zero too.
        assert_grad("max pool", &x, &dx, fmax);
    }

    #[test]
    fn attention_gradients() {
        let mut rng = Rng::new(32);
        let (g, n, c, hid) = (2, 6, 8, 3);
        let x = randn(&mut rng, g * n * c, 1.0);
        let fc1 = randn(&mut rng, hid * c, 0.5);
        let fc2 = randn(&mut rng, c * hid, 0.5);
        let probe = randn(&mut rng, g * n * c, 1.0);
        let f = |x: &[f32], w1: &[f32], w2: &[f32]| {
            let mut cache = AttentionCache::new(g, c, hid);
            let mut y = vec![0.0; g * n * c];
            attention_forward(x, g, n, c, w1, w2, hid, &mut cache, &mut y, false);
            probe_loss(&y, &probe)
        };
        let mut cache = AttentionCache::new(g, c, hid);
        let mut y = vec![0.0; g * n * c];
        attention_forward(&x, g, n, c, &fc1, &fc2, hid, &mut cache, &mut y, false);
        let (mut d1, mut d2, mut dx) = (
            vec![0.0; fc1.len()],
            vec![0.0; fc2.len()],
            vec![0.0; x.len()],
        );
        attention_backward(
            &x, &probe, g, n, c, &fc1, &fc2, hid, &cache, &mut d1, &mut d2, &mut dx,
        );
        assert_grad("attention dx", &x, &dx, |v| f(v, &fc1, &fc2));
        assert_grad("attention dfc1", &fc1, &d1, |v| f(&x, v, &fc2));
        assert_grad("attention dfc2", &fc2, &d2, |v| f(&x, &fc1, v));
    }
}
