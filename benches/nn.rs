//! Network latency, one thread, 256x256 inputs: `nn/siamese` (query + reference each frame),
//! `nn/query_only` (cached reference) and `nn/backbone` (MobileNetV3-Large alone). Uses the parity
//! fixture's model when the shared folder is present (`MOSTS_SHARED`, `../shared`, `/work/shared`),
//! else a seeded random model of the same architecture (same cost). `MOSTS_KERNELS` picks the set.
//!
//! `nn_default/<fp32|int8>/<query_only|backbone>`: the model the binary ships (the embedded
//! default, EfficientNet-Lite0, with its int8 calibration), when this build embeds it.
//!
//! On a shared machine set `MOSTS_BENCH_CPU_TIME=1`: each sample is then the thread's CPU time
//! (`kernels::thread_cpu_time`) instead of wall time (one thread: the forward's whole work).

mod common;

use std::path::PathBuf;

use common::run;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use mosts::nn::model::random_store;
use mosts::nn::weights::{ModelMeta, WeightStore};
use mosts::nn::{Engine, EngineOptions, Precision};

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
    run(&mut g, BenchmarkId::from_parameter("siamese"), || {
        let _ = engine.forward(&q, &r).map(|p| p[0]);
    });
    engine.set_reference(&r).expect("reference");
    run(&mut g, BenchmarkId::from_parameter("query_only"), || {
        let _ = engine.forward_query(&q).map(|p| p[0]);
    });
    run(&mut g, BenchmarkId::from_parameter("backbone"), || {
        let _ = engine.forward_backbone(&q);
    });
    g.finish();

    // The shipped model, both precisions.
    if mosts::assets::default_model().is_none() {
        eprintln!("nn_default: this build embeds no default model; skipped");
        return;
    }
    let mut g = c.benchmark_group("nn_default");
    g.throughput(Throughput::Elements(1));
    g.sample_size(20);
    for precision in [Precision::Fp32, Precision::Int8] {
        let options = EngineOptions {
            precision,
            ..EngineOptions::default()
        };
        let mut engine = mosts::assets::load_engine(None, &options).expect("default model");
        let n = engine.input_size();
        let q: Vec<f32> = (0..n * n * 3).map(|i| (i % 251) as f32 / 251.0).collect();
        let r: Vec<f32> = (0..n * n * 3).map(|i| (i % 241) as f32 / 241.0).collect();
        engine.set_reference(&r).expect("reference");
        let name = precision.name();
        run(&mut g, BenchmarkId::new(name, "query_only"), || {
            let _ = engine.forward_query(&q).map(|p| p[0]);
        });
        run(&mut g, BenchmarkId::new(name, "backbone"), || {
            let _ = engine.forward_backbone(&q);
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
