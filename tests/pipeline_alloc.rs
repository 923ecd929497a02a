//! The threaded pipeline allocates nothing in the steady state: a global allocator counts every
//! allocation of every thread (this binary holds this one test only) while 200 frames go
//! source -> ground -> network -> fusion -> iceoryx2, twice: with a random model (the network's
//! verdict published) and with a model that vetoes everything (the fail-safe's geometry fallback
//! on every frame the network runs on). Frames are rendered before counting and
//! played by `LoopSource`; the handover is lossless so every frame crosses every stage.
//!
//! The one exception is inside iceoryx2 0.10: each loaned sample boxes a 48-byte shared state
//! (`Rc<ChunkMutInnerSharedState>`, `SampleMutUninit::new` -> `ChunkMutSharedState::new`, for
//! every service type; no setting avoids it), on the threads that own ports: the publisher thread
//! and the ground thread (obstacle grid and plane). The test allows exactly that (at most one
//! small allocation per loan) there and nothing at all on the source and network threads.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mosts::config::Config;
use mosts::ingest::synthetic::{SyntheticCamera, SyntheticConfig, Truth};
use mosts::ingest::Frame;
use mosts::nn::model::{expected_tensors, random_store, random_tensor};
use mosts::nn::weights::{ModelMeta, RawTensor, WeightStore};
use mosts::nn::{Engine, EngineOptions};
use mosts::pipeline::looped::LoopSource;
use mosts::pipeline::{Pipeline, StartReference};
use mosts::publish::PublishConfig;

struct Counting;

thread_local! {
    static IN: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn trace() {
    if !TRACE.load(Ordering::Relaxed) || COUNT.load(Ordering::Relaxed) > 12 {
        return;
    }
    let _ = IN.try_with(|g| {
        if !g.get() {
            g.set(true);
            let bt = std::backtrace::Backtrace::force_capture();
            eprintln!("ALLOC in {:?}:\n{bt}", std::thread::current().name());
            g.set(false);
        }
    });
}

static ARMED: AtomicBool = AtomicBool::new(false);
static COUNT: AtomicU64 = AtomicU64::new(0);
/// Allocations made on the threads that own iceoryx2 ports (publisher, ground).
static PUBLISHER: AtomicU64 = AtomicU64::new(0);
/// Largest publisher-thread allocation, bytes.
static PUBLISHER_SIZE: AtomicU64 = AtomicU64::new(0);

fn on_publisher_thread() -> bool {
    IN.try_with(|g| {
        if g.get() {
            return false;
        }
        g.set(true);
        let yes = matches!(
            std::thread::current().name(),
            Some("mosts-publisher" | "mosts-ground")
        );
        g.set(false);
        yes
    })
    .unwrap_or(false)
}

fn count(size: usize) {
    if on_publisher_thread() {
        PUBLISHER.fetch_add(1, Ordering::Relaxed);
        PUBLISHER_SIZE.fetch_max(size as u64, Ordering::Relaxed);
    } else {
        COUNT.fetch_add(1, Ordering::Relaxed);
        trace();
    }
}
/// `MOSTS_ALLOC_TRACE=1` prints the backtraces of the first allocations (debugging this test).
static TRACE: AtomicBool = AtomicBool::new(false);

// SAFETY: forwards to the system allocator; the counters are atomics.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.load(Ordering::Relaxed) {
            count(layout.size());
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if ARMED.load(Ordering::Relaxed) {
            count(new_size);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn wait_published(p: &Pipeline, n: u64) {
    let deadline = Instant::now() + Duration::from_secs(600);
    while p.frames_published() < n {
        assert!(!p.is_finished(), "pipeline ended early");
        assert!(Instant::now() < deadline, "no progress");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A random model whose output 1x1 conv is zero with bias -30: probability ~0 everywhere, so the
/// fail-safe falls back to geometry on every frame the network runs on.
fn all_vetoing_store(meta: &ModelMeta, seed: u64) -> WeightStore {
    let mut rng = mosts::util::rng::Rng::new(seed);
    let mut tensors = std::collections::BTreeMap::new();
    for (name, shape) in expected_tensors(meta) {
        let mut data = random_tensor(&name, &shape, &mut rng);
        match name.as_str() {
            "decode4.3.weight" => data.fill(0.0),
            "decode4.3.bias" => data.fill(-30.0),
            _ => {}
        }
        tensors.insert(name, RawTensor { shape, data });
    }
    WeightStore::from_tensors(tensors, meta.clone(), std::path::Path::new("<all vetoing>"))
}

#[test]
fn steady_state_allocates_nothing() {
    TRACE.store(
        std::env::var_os("MOSTS_ALLOC_TRACE").is_some(),
        Ordering::Relaxed,
    );
    // The network's verdict published, then (the fail-safe's path) geometry on every frame.
    let plain = measure("plain", random_store(&ModelMeta::default(), 3));
    assert_eq!(
        plain, 0,
        "the random model trips the fail-safe: the plain path is not measured"
    );
    let fallbacks = measure("fallback", all_vetoing_store(&ModelMeta::default(), 3));
    assert!(fallbacks >= 150, "{fallbacks} fallback frames");
}

/// Run 240 frames with the model in `store`, count the allocations of frames 30..230 and check
/// them; returns the number of fail-safe fallback frames.
fn measure(label: &str, store: WeightStore) -> u64 {
    COUNT.store(0, Ordering::SeqCst);
    PUBLISHER.store(0, Ordering::SeqCst);
    PUBLISHER_SIZE.store(0, Ordering::SeqCst);
    let pid = std::process::id();
    let mut cfg = Config {
        publish: PublishConfig::with_prefix_and_root(
            &format!("palloc{pid}{label}/"),
            &format!("/tmp/mosts-test-palloc-{pid}-{label}"),
        ),
        synthetic: SyntheticConfig {
            seed: 4,
            width: 640,
            paced: false,
            ..SyntheticConfig::default()
        },
        ..Config::default()
    };
    cfg.pipeline.lossless = true;
    cfg.pipeline.status_interval_ms = 0; // a status with every frame: exercised too
    let mut cam = SyntheticCamera::new(&cfg.synthetic).expect("camera");
    let mut truth = Truth::default();
    let mut frames = Vec::new();
    for i in 0..6 {
        let mut f = Frame::default();
        cam.render_into(&mut f, &mut truth).expect("render");
        if i == 3 {
            f.depth.data.fill(0); // a no-depth frame (no plane, network skipped)
        }
        frames.push(f);
    }
    let reference = StartReference {
        id: 0,
        images: vec![image::RgbImage::from_fn(64, 64, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 4) as u8, 90])
        })],
    };
    let engine = Engine::from_store(store, &EngineOptions::default()).expect("engine");
    let total = 240;
    let source = Box::new(LoopSource::new(frames, 0.0, total).expect("loop"));
    let stop = Arc::new(AtomicBool::new(false));
    let p = Pipeline::start(&cfg, source, engine, &reference, stop).expect("start");
    wait_published(&p, 30);
    let published0 = p.frames_published();
    ARMED.store(true, Ordering::SeqCst);
    wait_published(&p, 230);
    ARMED.store(false, Ordering::SeqCst);
    let frames = p.frames_published() - published0;
    let n = COUNT.load(Ordering::SeqCst);
    let on_publisher = PUBLISHER.load(Ordering::SeqCst);
    let summary = p.join().expect("join");
    let _ = std::fs::remove_dir_all(&cfg.publish.root_path);
    assert_eq!(summary.status.frames_published, total);
    assert_eq!(
        n, 0,
        "{label}: {n} allocations in the stage threads during {frames} frames"
    );
    // iceoryx2 0.10 boxes one small shared state (`Rc<ChunkMutInnerSharedState>`) per loaned
    // sample; that is all the port-owning threads may allocate: at most 5 loans per frame
    // (traversability image and grid and status on the publisher thread, obstacle grid and
    // ground plane on the ground thread), never a map buffer.
    let size = PUBLISHER_SIZE.load(Ordering::SeqCst);
    let fallbacks = summary.status.network_fallbacks;
    println!(
        "{label}: publisher and ground threads: {on_publisher} allocations of {size} bytes in \
         {frames} frames ({fallbacks} fail-safe fallback frames)"
    );
    assert!(
        on_publisher <= 5 * (frames + 2),
        "{label}: {on_publisher} allocations on the publisher and ground threads in {frames} frames"
    );
    assert!(
        size <= 256,
        "{label}: a {size}-byte allocation on the publisher or ground thread"
    );
    fallbacks
}
