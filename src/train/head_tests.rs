//! Whole-head gradient check: the analytic gradient of the Combo loss through the training-mode
//! head against central finite differences, for a sample of every kind of parameter.

use super::head::{BatchFeatures, TrainHead};
use super::loss::combo_loss;
use crate::nn::features::Shape;
use crate::util::rng::Rng;

fn shapes() -> [Shape; 4] {
    [
        Shape { h: 8, w: 8, c: 5 },
        Shape { h: 4, w: 4, c: 6 },
        Shape { h: 2, w: 2, c: 7 },
        Shape { h: 2, w: 2, c: 9 },
    ]
}

fn features(rng: &mut Rng, batch: usize) -> BatchFeatures {
    let s = shapes();
    let mut f = BatchFeatures::new(batch, &s);
    for q in f.query.iter_mut() {
        q.iter_mut().for_each(|v| *v = rng.normal().max(0.0));
    }
    f.reference
        .iter_mut()
        .for_each(|v| *v = rng.normal().max(0.0));
    f
}

fn labels(batch: usize, n: usize) -> Vec<u8> {
    (0..batch * n * n)
        .map(|i| (((i % n) < n / 2) ^ (i / n / 3).is_multiple_of(2)) as u8)
        .collect()
}

fn loss_of(head: &mut TrainHead, f: &BatchFeatures, y: &[u8], n: usize) -> (f64, Vec<f32>) {
    let z = head.forward(f, true).to_vec();
    let mut dz = vec![0.0; z.len()];
    let mut total = 0.0;
    let b = f.batch;
    for s in 0..b {
        let r = s * n * n..(s + 1) * n * n;
        total += combo_loss(&z[r.clone()], &y[r.clone()], 1.0 / b as f32, &mut dz[r]).total;
    }
    (total / b as f64, dz)
}

#[test]
fn head_gradients_match_finite_differences() {
    for shared in [false, true] {
        let mut rng = Rng::new(61);
        let n = 32;
        let mut head = TrainHead::new(shapes(), n, shared, 7);
        head.threads = 2;
        let f = features(&mut rng, 2);
        let y = labels(2, n);
        let (_, dz) = loss_of(&mut head, &f, &y, n);
        head.params.zero_grad();
        head.backward(&f, &dz);
        let names = [
            "encode_texture.TE1.0.weight",
            "encode_texture.TE2.0.weight",
            "encode_texture.TE3.1.weight",
            "encode_texture1.TE1.0.weight",
            "encode_texture1.TE3.0.weight",
            "embedding.0.weight",
            "embedding.1.bias",
            "embedding.3.weight",
            "embedding.4.weight",
            "ca.fc1.weight",
            "ca.fc2.weight",
            "decode2.0.weight",
            "decode3.0.weight",
            "decode3.1.weight",
            "decode4.0.weight",
            "decode4.3.weight",
            "decode4.3.bias",
        ];
        for name in names {
            let name = if shared {
                name.replace("encode_texture1.", "encode_texture.")
            } else {
                name.to_string()
            };
            let idx = head.params.index(&name).expect("parameter");
            let x = head.params.values[idx].clone();
            let g = head.params.grads[idx].clone();
            let probe = head.clone();
            let f_of = |v: &[f32]| {
                let mut h = probe.clone();
                h.params.values[idx].copy_from_slice(v);
                loss_of(&mut h, &f, &y, n).0
            };
            // Directional derivative along the gradient: sum over the whole tensor, so kinks of
            // single units (ReLU, max pool) average out; must equal |g|.
            let norm = g.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
            assert!(norm > 1e-6, "{name}: zero gradient");
            let eps = (1e-3 / norm).clamp(1e-4, 1e-2);
            let step = |sign: f64| -> Vec<f32> {
                x.iter()
                    .zip(&g)
                    .map(|(a, d)| (*a as f64 + sign * eps * *d as f64 / norm) as f32)
                    .collect()
            };
            let fd = (f_of(&step(1.0)) - f_of(&step(-1.0))) / (2.0 * eps);
            let rel = (fd - norm).abs() / norm;
            assert!(rel < 5e-2, "{name} (shared {shared}): directional derivative {fd:.6} vs |grad| {norm:.6} (rel {rel:.2e})");
        }
    }
}

#[test]
fn zeroed_output_with_residual_starts_at_the_baseline_map() {
    let mut rng = Rng::new(5);
    let (batch, n, scale) = (2, 16, 7.0f32);
    let f = features(&mut rng, batch);
    let mut head = TrainHead::new(shapes(), n, false, 3);
    head.zero_output();
    head.residual = scale;
    let z = head.forward(&f, false).to_vec();
    let s4 = shapes()[3];
    for b in 0..batch {
        // By hand: pooled reference, cosine per stride-32 cell, bilinear to n x n, centred.
        let q = &f.query[3][b * s4.len()..(b + 1) * s4.len()];
        let r = &f.reference[b * s4.len()..(b + 1) * s4.len()];
        let mut pooled = vec![0.0f32; s4.c];
        crate::nn::ops::global_avg(r, s4.npix(), s4.c, s4.c, &mut pooled);
        let mut cos = vec![0.0f32; s4.npix()];
        crate::nn::ops::cosine_map(q, s4.npix(), s4.c, &pooled, 1e-8, &mut cos);
        let mut up = vec![0.0f32; n * n];
        crate::eval::predictor::resize_map(&cos, s4.w, s4.h, &mut up, n, n);
        let mean = up.iter().map(|&v| v as f64).sum::<f64>() / (n * n) as f64;
        for (i, c) in up.iter().enumerate() {
            let want = scale * (*c - mean as f32);
            let got = z[b * n * n + i];
            assert!(
                (got - want).abs() < 1e-4,
                "sample {b} pixel {i}: {got} vs {want}"
            );
        }
        assert!(
            up.iter().any(|&c| (c as f64 - mean).abs() > 1e-3),
            "flat map"
        );
    }
    // Without the residual a zeroed output is 0 everywhere.
    head.residual = 0.0;
    assert!(head.forward(&f, false).iter().all(|&v| v == 0.0));
}
