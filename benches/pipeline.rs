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
//! Both print, per pipeline thread, CPU time, time spent runnable but waiting for a core (Linux
//! `/proc/self/task/*/schedstat`) and involuntary context switches per frame, and the load
//! average before and after: a stage slower here than alone is either waiting for a core
//! (contention) or slower on it (cache, frequency, SMT sibling).
//!
//! `MOSTS_BENCH_AFFINITY=auto|off` sets `pipeline.auto_affinity` (default: the configured
//! default); `MOSTS_BENCH_ONLY=frame|camera` runs one part.
//!
//! `cargo bench --bench pipeline -- --warm-up-time 1 --measurement-time 3`

use std::sync::atomic::{AtomicBool, Ordering};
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

/// One thread's scheduler counters: (name, ns on a CPU, ns runnable waiting for a CPU,
/// involuntary context switches).
type ThreadTimes = Vec<(String, u64, u64, u64)>;

/// Scheduler counters of every `mosts-*` thread of this process (empty where /proc lacks them).
fn thread_times() -> ThreadTimes {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return out;
    };
    for e in dir.flatten() {
        let p = e.path();
        let name = std::fs::read_to_string(p.join("comm")).unwrap_or_default();
        let name = name.trim().to_string();
        if !name.starts_with("mosts-") {
            continue;
        }
        let sched = std::fs::read_to_string(p.join("schedstat")).unwrap_or_default();
        let mut it = sched
            .split_whitespace()
            .map(|v| v.parse::<u64>().unwrap_or(0));
        let (cpu, wait) = (it.next().unwrap_or(0), it.next().unwrap_or(0));
        let status = std::fs::read_to_string(p.join("status")).unwrap_or_default();
        let nv = status
            .lines()
            .find_map(|l| l.strip_prefix("nonvoluntary_ctxt_switches:"))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or(0);
        out.push((name, cpu, wait, nv));
    }
    out.sort();
    out
}

fn print_thread_times(what: &str, before: &ThreadTimes, after: &ThreadTimes, frames: u64) {
    let f = frames.max(1) as f64;
    println!("{what}: per frame over {frames} frames (thread: cpu ms, waiting for a core ms, involuntary switches)");
    for (name, cpu, wait, nv) in after {
        let (c0, w0, n0) = before
            .iter()
            .find(|b| &b.0 == name)
            .map_or((0, 0, 0), |b| (b.1, b.2, b.3));
        println!(
            "  {name:<16} cpu {:6.2} ms  wait {:6.2} ms  switches {:5.2}",
            (cpu - c0) as f64 * 1e-6 / f,
            (wait - w0) as f64 * 1e-6 / f,
            (nv - n0) as f64 / f
        );
    }
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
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
    match std::env::var("MOSTS_BENCH_AFFINITY").as_deref() {
        Ok("auto") => cfg.pipeline.auto_affinity = true,
        Ok("off") => cfg.pipeline.auto_affinity = false,
        _ => {}
    }
    println!(
        "pipeline/{tag}: auto_affinity {}, load average {}",
        cfg.pipeline.auto_affinity,
        loadavg()
    );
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
    let t0 = thread_times();
    let n0 = p.frames_published();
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
    print_thread_times(
        "pipeline/frame threads",
        &t0,
        &thread_times(),
        p.frames_published() - n0,
    );
    println!("pipeline/frame: load average after {}", loadavg());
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
    let times0 = thread_times();
    let mut times1 = times0.clone();
    let mut n1 = 0;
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
        // Snapshot while every stage thread still runs (the source ends after its n frames).
        if p.shared().frames_in.load(Ordering::Relaxed) + 2 < n {
            times1 = thread_times();
            n1 = p.frames_published();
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
    print_thread_times("pipeline/camera_30fps threads", &times0, &times1, n1);
    println!("pipeline/camera_30fps: load average after {}", loadavg());
    drop(client);
    cleanup(&cfg);
}

fn main() {
    let frames = frames();
    let only = std::env::var("MOSTS_BENCH_ONLY").unwrap_or_default();
    if only != "camera" {
        let mut c = Criterion::default().configure_from_args();
        bench_frame(&mut c, &frames);
        c.final_summary();
    }
    if only != "frame" {
        camera_rate(&frames);
    }
}
