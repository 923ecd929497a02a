//! BatchNorm (training mode with batch statistics and running-statistics update as PyTorch, and
//! eval mode), with an optional fused ReLU, on `[m rows, c channels]` activations.
//!
//! Training mode: `y = act(gamma * (x - mean_b) / sqrt(var_b + eps) + beta)` with the biased batch
//! variance over all `m` rows; then `running = (1 - momentum) * running + momentum * stat` with the
//! unbiased variance (`var_b * m / (m - 1)`), as `torch.nn.BatchNorm2d`. Statistics are summed in
//! f64.

/// PyTorch's default BatchNorm momentum.
pub const BN_MOMENTUM: f32 = 0.1;

/// What the backward pass needs from a training-mode forward.
#[derive(Debug, Clone, Default)]
pub struct BnCache {
    /// Normalised input, `m * c`.
    pub xhat: Vec<f32>,
    /// `1 / sqrt(var_b + eps)` per channel.
    pub invstd: Vec<f32>,
}

impl BnCache {
    /// Buffers for `m x c`.
    pub fn new(m: usize, c: usize) -> Self {
        Self {
            xhat: vec![0.0; m * c],
            invstd: vec![0.0; c],
        }
    }
}

/// The affine parameters and running statistics of one BatchNorm.
#[derive(Debug, Clone, Copy)]
pub struct BnRef<'a> {
    /// Scale.
    pub gamma: &'a [f32],
    /// Shift.
    pub beta: &'a [f32],
    /// Epsilon.
    pub eps: f32,
}

/// Training-mode forward: normalises with batch statistics, writes `cache` and `y`, updates
/// `running_mean` / `running_var` (momentum [`BN_MOMENTUM`]).
#[allow(clippy::too_many_arguments)]
pub fn bn_forward_train(
    x: &[f32],
    m: usize,
    c: usize,
    bn: BnRef<'_>,
    running_mean: &mut [f32],
    running_var: &mut [f32],
    relu: bool,
    cache: &mut BnCache,
    y: &mut [f32],
) {
    let mut mean = vec![0.0f64; c];
    for row in x[..m * c].chunks_exact(c) {
        mean.iter_mut().zip(row).for_each(|(s, v)| *s += *v as f64);
    }
    mean.iter_mut().for_each(|s| *s /= m as f64);
    let mut var = vec![0.0f64; c];
    for row in x[..m * c].chunks_exact(c) {
        for ((s, v), mu) in var.iter_mut().zip(row).zip(&mean) {
            let d = *v as f64 - mu;
            *s += d * d;
        }
    }
    var.iter_mut().for_each(|s| *s /= m as f64);
    let meanf: Vec<f32> = mean.iter().map(|v| *v as f32).collect();
    for ch in 0..c {
        cache.invstd[ch] = (1.0 / (var[ch] + bn.eps as f64).sqrt()) as f32;
        let unbiased = if m > 1 {
            var[ch] * m as f64 / (m - 1) as f64
        } else {
            var[ch]
        };
        running_mean[ch] = (1.0 - BN_MOMENTUM) * running_mean[ch] + BN_MOMENTUM * meanf[ch];
        running_var[ch] = (1.0 - BN_MOMENTUM) * running_var[ch] + BN_MOMENTUM * unbiased as f32;
    }
    let inv = &cache.invstd;
    for ((xr, hr), yr) in x[..m * c]
        .chunks_exact(c)
        .zip(cache.xhat.chunks_exact_mut(c))
        .zip(y[..m * c].chunks_exact_mut(c))
    {
        for ch in 0..c {
            let h = (xr[ch] - meanf[ch]) * inv[ch];
            hr[ch] = h;
            let v = bn.gamma[ch] * h + bn.beta[ch];
            yr[ch] = if relu { v.max(0.0) } else { v };
        }
    }
}

/// Eval-mode forward with the running statistics.
#[allow(clippy::too_many_arguments)]
pub fn bn_forward_eval(
    x: &[f32],
    m: usize,
    c: usize,
    bn: BnRef<'_>,
    running_mean: &[f32],
    running_var: &[f32],
    relu: bool,
    y: &mut [f32],
) {
    let scale: Vec<f32> = (0..c)
        .map(|ch| bn.gamma[ch] / (running_var[ch] + bn.eps).sqrt())
        .collect();
    let shift: Vec<f32> = (0..c)
        .map(|ch| bn.beta[ch] - running_mean[ch] * scale[ch])
        .collect();
    for (xr, yr) in x[..m * c]
        .chunks_exact(c)
        .zip(y[..m * c].chunks_exact_mut(c))
    {
        for ch in 0..c {
            let v = xr[ch] * scale[ch] + shift[ch];
            yr[ch] = if relu { v.max(0.0) } else { v };
        }
    }
}

/// Backward of [`bn_forward_train`]. `dy` is the gradient at `y` and is overwritten (ReLU mask
/// applied from `y` when `relu`); accumulates `dgamma`, `dbeta`; writes `dx`.
#[allow(clippy::too_many_arguments)]
pub fn bn_backward_train(
    dy: &mut [f32],
    y: &[f32],
    m: usize,
    c: usize,
    gamma: &[f32],
    relu: bool,
    cache: &BnCache,
    dgamma: &mut [f32],
    dbeta: &mut [f32],
    dx: &mut [f32],
) {
    if relu {
        dy[..m * c].iter_mut().zip(&y[..m * c]).for_each(|(d, v)| {
            if *v <= 0.0 {
                *d = 0.0
            }
        });
    }
    let (mut sdy, mut sdyx) = (vec![0.0f64; c], vec![0.0f64; c]);
    for (dr, hr) in dy[..m * c].chunks_exact(c).zip(cache.xhat.chunks_exact(c)) {
        for ch in 0..c {
            sdy[ch] += dr[ch] as f64;
            sdyx[ch] += (dr[ch] * hr[ch]) as f64;
        }
    }
    let mut a = vec![0.0f32; c];
    let mut b = vec![0.0f32; c];
    let mut k = vec![0.0f32; c];
    for ch in 0..c {
        dgamma[ch] += sdyx[ch] as f32;
        dbeta[ch] += sdy[ch] as f32;
        k[ch] = gamma[ch] * cache.invstd[ch];
        a[ch] = (sdy[ch] / m as f64) as f32;
        b[ch] = (sdyx[ch] / m as f64) as f32;
    }
    for ((dr, hr), xr) in dy[..m * c]
        .chunks_exact(c)
        .zip(cache.xhat.chunks_exact(c))
        .zip(dx[..m * c].chunks_exact_mut(c))
    {
        for ch in 0..c {
            xr[ch] = k[ch] * (dr[ch] - a[ch] - hr[ch] * b[ch]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::check::{assert_grad, probe_loss};
    use super::*;
    use crate::util::rng::Rng;

    fn randn(rng: &mut Rng, n: usize, s: f32, o: f32) -> Vec<f32> {
        (0..n).map(|_| o + s * rng.normal()).collect()
    }

    #[test]
    fn batchnorm_train_gradients_and_running_stats() {
        let mut rng = Rng::new(21);
        let (m, c) = (30, 6);
        let x = randn(&mut rng, m * c, 2.0, 0.5);
        let gamma = randn(&mut rng, c, 0.3, 1.0);
        let beta = randn(&mut rng, c, 0.3, 0.0);
        let probe = randn(&mut rng, m * c, 1.0, 0.0);
        for relu in [false, true] {
            let f = |x: &[f32], g: &[f32], b: &[f32]| {
                let (mut rm, mut rv) = (vec![0.0; c], vec![1.0; c]);
                let mut cache = BnCache::new(m, c);
                let mut y = vec![0.0; m * c];
                let bn = BnRef {
                    gamma: g,
                    beta: b,
                    eps: 1e-5,
                };
                bn_forward_train(x, m, c, bn, &mut rm, &mut rv, relu, &mut cache, &mut y);
                probe_loss(&y, &probe)
            };
            let (mut rm, mut rv) = (vec![0.0; c], vec![1.0; c]);
            let mut cache = BnCache::new(m, c);
            let mut y = vec![0.0; m * c];
            let bn = BnRef {
                gamma: &gamma,
                beta: &beta,
                eps: 1e-5,
            };
            bn_forward_train(&x, m, c, bn, &mut rm, &mut rv, relu, &mut cache, &mut y);
            let mut dy = probe.clone();
            let (mut dg, mut db, mut dx) = (vec![0.0; c], vec![0.0; c], vec![0.0; m * c]);
            bn_backward_train(
                &mut dy, &y, m, c, &gamma, relu, &cache, &mut dg, &mut db, &mut dx,
            );
            assert_grad("bn dx", &x, &dx, |v| f(v, &gamma, &beta));
            assert_grad("bn dgamma", &gamma, &dg, |v| f(&x, v, &beta));
            assert_grad("bn dbeta", &beta, &db, |v| f(&x, &gamma, v));
            // Running statistics: 0.9 * init + 0.1 * (mean, unbiased var) of channel 0.
            let col: Vec<f64> = (0..m).map(|r| x[r * c] as f64).collect();
            let mu = col.iter().sum::<f64>() / m as f64;
            let var = col.iter().map(|v| (v - mu) * (v - mu)).sum::<f64>() / (m - 1) as f64;
            assert!((rm[0] as f64 - 0.1 * mu).abs() < 1e-5);
            assert!((rv[0] as f64 - (0.9 + 0.1 * var)).abs() < 1e-4);
        }
    }

    #[test]
    fn batchnorm_eval_uses_running_stats() {
        let x = [1.0f32, -2.0, 3.0, 4.0];
        let mut y = [0.0f32; 4];
        let bn = BnRef {
            gamma: &[2.0, 1.0],
            beta: &[0.5, -1.0],
            eps: 0.0,
        };
        bn_forward_eval(&x, 2, 2, bn, &[1.0, 0.0], &[4.0, 1.0], false, &mut y);
        assert_eq!(y, [0.5, -3.0, 2.5, 3.0]);
        bn_forward_eval(&x, 2, 2, bn, &[1.0, 0.0], &[4.0, 1.0], true, &mut y);
        assert_eq!(y, [0.5, 0.0, 2.5, 3.0]);
    }
}
