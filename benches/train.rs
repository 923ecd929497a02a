//! Trainer throughput at 256 x 256, batch 8, 2 threads: `train/step` (collages, frozen
//! MobileNetV2 backbone on query and reference, head forward, loss, backward, Adam) and
//! `train/head` (head forward + backward alone on fixed features). Random backbone weights (same
//! cost as the ImageNet ones); textures are synthetic noise images in a temporary folder.
//! Throughput is in samples.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use mosts::train::head::BatchFeatures;
use mosts::train::trainer::{TrainConfig, Trainer};
use mosts::util::rng::Rng;

const BATCH: usize = 8;

fn textures(dir: &std::path::Path) {
    let mut rng = Rng::new(1);
    for c in 0..6 {
        let folder = dir.join(format!("c{c}"));
        std::fs::create_dir_all(&folder).expect("folder");
        for i in 0..2 {
            let base = [rng.f32(), rng.f32(), rng.f32()];
            let img = image::RgbImage::from_fn(320, 320, |_, _| {
                let mut px =
                    |k: usize| ((base[k] + 0.2 * rng.normal()).clamp(0.0, 1.0) * 255.0) as u8;
                image::Rgb([px(0), px(1), px(2)])
            });
            img.save(folder.join(format!("{i}.png"))).expect("png");
        }
    }
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("tempdir");
    textures(dir.path());
    let cfg = TrainConfig {
        textures: dir.path().to_path_buf(),
        backbone: "mobilenetv2".into(),
        batch: BATCH,
        size: 256,
        threads: 2,
        ..TrainConfig::default()
    };
    let mut t = Trainer::new(cfg).expect("trainer");
    let mut g = c.benchmark_group("train");
    g.throughput(Throughput::Elements(BATCH as u64));
    g.sample_size(10);
    g.bench_function("step", |b| b.iter(|| t.train_step().map(|r| r.loss).ok()));
    let shapes = t.shapes();
    let mut f = BatchFeatures::new(BATCH, &shapes);
    let mut rng = Rng::new(2);
    for q in f.query.iter_mut().chain(std::iter::once(&mut f.reference)) {
        q.iter_mut().for_each(|v| *v = rng.normal().max(0.0));
    }
    let dz = vec![1e-6f32; BATCH * 256 * 256];
    g.bench_function("head", |b| {
        b.iter(|| {
            t.head.forward(&f, true);
            t.head.backward(&f, &dz);
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
