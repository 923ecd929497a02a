//! Synthetic camera cost per frame: `synthetic/render` at 848x480 and 640x480 (one thread), plus
//! scene construction (texture baking) once.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use mosts::ingest::synthetic::{SyntheticCamera, SyntheticConfig, Truth};
use mosts::ingest::Frame;

fn render(c: &mut Criterion) {
    let mut g = c.benchmark_group("synthetic");
    for (w, h) in [(848u32, 480u32), (640, 480)] {
        let cfg = SyntheticConfig {
            width: w,
            height: h,
            paced: false,
            ..SyntheticConfig::default()
        };
        let mut cam = match SyntheticCamera::new(&cfg) {
            Ok(c) => c,
            Err(e) => panic!("synthetic camera: {e}"),
        };
        let (mut frame, mut truth) = (Frame::default(), Truth::default());
        g.throughput(Throughput::Elements(w as u64 * h as u64));
        g.bench_function(BenchmarkId::new("render", format!("{w}x{h}")), |b| {
            b.iter(|| cam.render_into(&mut frame, &mut truth))
        });
    }
    g.sample_size(10);
    g.bench_function("new_scene", |b| {
        let cfg = SyntheticConfig::default();
        b.iter(|| SyntheticCamera::new(&cfg).map(|c| c.scene().objects.len()))
    });
    g.finish();
}

criterion_group!(benches, render);
criterion_main!(benches);
