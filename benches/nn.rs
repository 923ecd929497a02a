//! Network latency, one thread, 256x256 inputs: `nn/siamese` (query + reference each frame),
//! `nn/query_only` (cached reference) and `nn/backbone` (MobileNetV3-Large alone). Uses the parity
//! fixture's model when the shared folder is present (`MOSTS_SHARED`, `../shared`, `/work/shared`),
//! else a seeded random model of the same architecture (same cost). `MOSTS_KERNELS` picks the set.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use mosts::nn::model::random_store;
use mosts::nn::weights::{ModelMeta, WeightStore};
use mosts::nn::{Engine, EngineOptions};

fn model_store() -> WeightStore {
    let candidates = [
        std::env::var_os("MOSTS_SHARED").map(PathBuf::from),
        Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared")),
        Some(PathBuf::from("/work/shared")),
    ];
    for dir in candidates.into_iter().flatten() {
        let p = dir.join("reference/parity/mosts_random.safetensors");
        if let Ok(ws) = WeightStore::load(&p) {
            return ws;
        }
    }
    random_store(&ModelMeta::default(), 1)
}

fn bench(c: &mut Criterion) {
    let mut engine = Engine::from_store(model_store(), &EngineOptions::default()).expect("model");
    let n = engine.input_size();
    let q: Vec<f32> = (0..n * n * 3).map(|i| (i % 251) as f32 / 251.0).collect();
    let r: Vec<f32> = (0..n * n * 3).map(|i| (i % 241) as f32 / 241.0).collect();
    let mut g = c.benchmark_group("nn");
    g.throughput(Throughput::Elements(1));
    g.sample_size(20);
    g.bench_function("siamese", |b| {
        b.iter(|| engine.forward(&q, &r).map(|p| p[0]).ok())
    });
    engine.set_reference(&r).expect("reference");
    g.bench_function("query_only", |b| {
        b.iter(|| engine.forward_query(&q).map(|p| p[0]).ok())
    });
    g.bench_function("backbone", |b| b.iter(|| engine.forward_backbone(&q).ok()));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
