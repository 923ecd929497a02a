//! End-to-end pipeline benches at 848x480 on pre-rendered synthetic frames (`LoopSource`, so the
//! renderer is not measured), random-weight MOSTS model (same cost as a trained one), one engine
//! thread, publishing to iceoryx2 with a subscriber in this process.
//!
//! * `pipeline/frame` (criterion): time per frame at full throughput (lossless handover, the
//!   source as fast as the pipeline takes frames): throughput = 1 / time.
//! * `pipeline/camera_30fps` (printed after criterion): the camera paced at 30 FPS with latest-wins
//!   handover for `MOSTS_BENCH_SECONDS` (default 10) seconds: achieved FPS, drops, and the
//!   camera-to-subscriber latency (capture stamp to the subscriber's receipt of the
//!   traversability image, CLOCK_MONOTONIC) p50 / p99.
//!
//! `cargo bench --bench pipeline -- --warm-up-time 1 --measurement-time 3`

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput};
use mosts::client::{Client, Wait};
use mosts::config::Config;
use mosts::ingest::synthetic::{SyntheticCamera, SyntheticConfig, Truth};
use mosts::ingest::Frame;
use mosts::nn::model::random_store;
use mosts::nn::weights::ModelMeta;
use mosts::nn::{Engine, EngineOptions};
use mosts::pipeline::looped::LoopSource;
use mosts::pipeline::stats::STAGE_NAMES;
use mosts::pipeline::{Pipeline, StartReference};
use mosts::publish::layout::STAGE_END_TO_END;
use mosts::publish::services::monotonic_ns;
use mosts::publish::PublishConfig;

fn frames() -> Vec<Frame> {
    let scfg = SyntheticConfig {
        seed: 1,
        paced: false,
        ..SyntheticConfig::default()
    };
    let mut cam = SyntheticCamera::new(&scfg).expect("camera");
    let mut truth = Truth::default();
    (0..30)
        .map(|_| {
            let mut f = Frame::default();
            cam.render_into(&mut f, &mut truth).expect("render");
            f
        })
        .collect()
}

fn setup(tag: &str, lossless: bool) -> (Config, Engine, StartReference) {
    let pid = std::process::id();
    let mut cfg = Config {
        publish: PublishConfig::with_prefix_and_root(
            &format!("bench{pid}{tag}/"),
            &format!("/tmp/mosts-bench-{pid}-{tag}"),
        ),
        ..Config::default()
    };
    cfg.pipeline.lossless = lossless;
    cfg.publish.traversability_image.buffer_size = 8;
    let engine = Engine::from_store(
        random_store(&ModelMeta::default(), 7),
        &EngineOptions::default(),
    )
    .expect("engine");
    let reference = StartReference {
        id: 0,
        images: vec![image::RgbImage::from_fn(96, 96, |x, y| {
            image::Rgb([(x * 2) as u8, (y * 2) as u8, ((x + y) % 255) as u8])
        })],
    };
    (cfg, engine, reference)
}

fn cleanup(cfg: &Config) {
    let _ = std::fs::remove_dir_all(&cfg.publish.root_path);
}

fn bench_frame(c: &mut Criterion, frames: &[Frame]) {
    let (cfg, engine, reference) = setup("frame", true);
    let source = Box::new(LoopSource::new(frames.to_vec(), 0.0, 0).expect("loop"));
    let stop = Arc::new(AtomicBool::new(false));
    let p = Pipeline::start(&cfg, source, engine, &reference, stop).expect("start");
    let mut g = c.benchmark_group("pipeline");
    g.throughput(Throughput::Elements(1));
    g.sample_size(10);
    g.bench_function("frame", |b| {
        b.iter_custom(|iters| {
            let start_count = p.frames_published();
            let t0 = Instant::now();
            while p.frames_published() < start_count + iters {
                std::thread::sleep(Duration::from_micros(200));
            }
            t0.elapsed()
        })
    });
    g.finish();
    let s = p.status();
    p.stop();
    let _ = p.join();
    println!("pipeline/frame stage latency (last window):");
    for (i, n) in STAGE_NAMES.iter().enumerate() {
        println!(
            "  {n:<11} p50 {:7.2} ms  p99 {:7.2} ms",
            s.latency_p50_ms[i], s.latency_p99_ms[i]
        );
    }
    cleanup(&cfg);
}

fn camera_rate(frames: &[Frame]) {
    let seconds: f64 = std::env::var("MOSTS_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10.0);
    let n = (30.0 * seconds) as u64;
    let (cfg, engine, reference) = setup("cam", false);
    let client = Client::open(&cfg.publish).expect("client");
    let source = Box::new(LoopSource::new(frames.to_vec(), 30.0, n).expect("loop"));
    let stop = Arc::new(AtomicBool::new(false));
    let t0 = Instant::now();
    let p = Pipeline::start(&cfg, source, engine, &reference, stop).expect("start");
    let mut lat_ms = Vec::with_capacity(n as usize);
    let mut last_seq = 0u64;
    let mut lost = 0u64;
    let drain = |lat_ms: &mut Vec<f64>, last_seq: &mut u64, lost: &mut u64| {
        while let Some(v) = client.traversability_image.receive().expect("rx") {
            let now = monotonic_ns();
            let h = v.header().header;
            lat_ms.push(now.saturating_sub(h.capture_ns) as f64 * 1e-6);
            *lost += h.sequence.saturating_sub(*last_seq + 1);
            *last_seq = h.sequence;
        }
        while client.traversability_grid.receive().expect("rx").is_some() {}
        while client.obstacle_grid.receive().expect("rx").is_some() {}
        while client.ground_plane.receive().expect("rx").is_some() {}
        while client.status.receive().expect("rx").is_some() {}
    };
    while !p.is_finished() {
        if client.wait(Duration::from_millis(100)).expect("wait") == Wait::Ready {
            drain(&mut lat_ms, &mut last_seq, &mut lost);
        }
    }
    drain(&mut lat_ms, &mut last_seq, &mut lost);
    let summary = p.join().expect("join");
    let elapsed = t0.elapsed().as_secs_f64();
    let s = summary.status;
    lat_ms.sort_by(f64::total_cmp);
    let q = |f: f64| lat_ms[((f * lat_ms.len() as f64).ceil() as usize).clamp(1, lat_ms.len()) - 1];
    println!(
        "pipeline/camera_30fps: {} of {} frames published in {:.1} s = {:.1} FPS; drops per stage {:?} \
         (total {}); subscriber lost {}; camera-to-subscriber latency p50 {:.1} ms p99 {:.1} ms \
         (max {:.1}); pipeline end-to-end p50 {:.1} ms p99 {:.1} ms",
        s.frames_published,
        s.frames_in,
        elapsed,
        s.frames_published as f64 / elapsed,
        &s.drops[..STAGE_END_TO_END as usize],
        s.drops[STAGE_END_TO_END as usize],
        lost,
        q(0.5),
        q(0.99),
        lat_ms.last().copied().unwrap_or(0.0),
        s.latency_p50_ms[STAGE_END_TO_END as usize],
        s.latency_p99_ms[STAGE_END_TO_END as usize],
    );
    drop(client);
    cleanup(&cfg);
}

fn main() {
    let frames = frames();
    let mut c = Criterion::default().configure_from_args();
    bench_frame(&mut c, &frames);
    c.final_summary();
    camera_rate(&frames);
}
