//! Collage generation speed: one 256 x 256 training sample (query, reference, label) from
//! synthetic 512 x 512 textures, Perlin against Voronoi, plus the Perlin mask alone.
//! Run: `cargo bench --bench collage -- --warm-up-time 1 --measurement-time 3`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use mosts::train::collage::{Collage, CollageConfig, CollageGenerator, CollageKind};
use mosts::train::dataset::{LabelMode, RgbImage, TextureSet};
use mosts::train::perlin::PerlinMasker;
use mosts::util::rng::Rng;

fn textures() -> TextureSet {
    let mut rng = Rng::new(1);
    let items = (0..24)
        .map(|i| {
            let data = (0..512 * 512 * 3).map(|_| rng.below(256) as u8).collect();
            (
                format!("class{}", i / 3),
                RgbImage {
                    width: 512,
                    height: 512,
                    data,
                },
            )
        })
        .collect();
    TextureSet::from_images(items, LabelMode::Class).expect("synthetic set")
}

fn bench(c: &mut Criterion) {
    let set = textures();
    let mut g = c.benchmark_group("collage");
    g.throughput(Throughput::Elements(1));
    for kind in [CollageKind::Perlin, CollageKind::Voronoi] {
        let cfg = CollageConfig {
            kind,
            ..CollageConfig::default()
        };
        let mut gen = CollageGenerator::new(cfg).expect("config");
        let mut out = Collage::default();
        let mut rng = Rng::new(7);
        g.bench_function(format!("sample_256/{kind}"), |b| {
            b.iter(|| gen.generate_into(&set, &mut rng, &mut out).expect("sample"))
        });
    }
    let mut masker = PerlinMasker::new(256);
    let mut mask = vec![0u8; 256 * 256];
    let mut rng = Rng::new(3);
    g.bench_function("perlin_mask_256", |b| {
        b.iter(|| masker.mask(&mut rng, 2, &mut mask))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
