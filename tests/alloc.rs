//! The steady state allocates nothing: a counting global allocator wraps the system one, and
//! Siamese, cached (one and several references) and backbone-only forwards run after warm-up
//! while allocations are counted, with 1, 2 and 3 intra-op threads (the persistent pool hands
//! work over without allocating). Uses a seeded random model, so it needs no shared data.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use mosts::nn::calibrate::{Int8Calibration, Recording};
use mosts::nn::model::random_store;
use mosts::nn::weights::ModelMeta;
use mosts::nn::{Engine, EngineOptions, Precision};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call unchanged to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Steady-state forwards of an engine with `threads` intra-op threads; returns the number of
/// allocations counted. The counter is global, so the two thread counts run in one test, one
/// after the other (the pool's workers are idle between forwards).
fn count_steady_state_allocations(threads: usize, precision: Precision) -> usize {
    let mut meta = ModelMeta {
        input_size: 128,
        ..ModelMeta::default()
    };
    let options = EngineOptions {
        max_references: 2,
        threads,
        precision,
        ..EngineOptions::default()
    };
    let n = meta.input_size;
    let q: Vec<f32> = (0..n * n * 3).map(|i| (i % 255) as f32 / 255.0).collect();
    let r: Vec<f32> = (0..n * n * 3).map(|i| (i % 97) as f32 / 97.0).collect();
    if precision == Precision::Int8 {
        // Calibrate on the pair itself (the recording allocates; it ends before counting).
        let mut fp = Engine::from_store(random_store(&meta, 5), &EngineOptions::default())
            .expect("random model");
        let rec = Recording::start();
        fp.forward(&q, &r).expect("calibration forward");
        meta.int8 = Some(Int8Calibration {
            version: 1,
            images: 1,
            ranges: rec.finish(),
        });
    }
    let mut engine = Engine::from_store(random_store(&meta, 5), &options).expect("random model");
    assert_eq!(engine.int8_layers() > 0, precision == Precision::Int8);
    // Warm-up (lazy initialisation in dependencies, thread-locals of the caller and of every
    // worker: the first GEMM with k >= 32 on a thread reserves its packing buffer).
    for _ in 0..2 {
        engine.forward(&q, &r).expect("siamese");
        engine.set_references(&[&r, &q]).expect("two references");
        engine.forward_query(&q).expect("cached");
        engine.forward_backbone(&q).expect("backbone");
    }

    ALLOCS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    for _ in 0..3 {
        engine.forward(&q, &r).expect("siamese");
        engine.forward_query(&q).expect("cached");
        engine.set_references(&[&r, &q]).expect("two references");
        engine.forward_query(&q).expect("cached, two references");
        engine.forward_backbone(&q).expect("backbone");
    }
    COUNTING.store(false, Ordering::SeqCst);
    ALLOCS.load(Ordering::SeqCst)
}

#[test]
fn forwards_allocate_nothing_after_warm_up() {
    // 3 threads: the Siamese forward splits them 1 + 2, so nested splits run too.
    for precision in [Precision::Fp32, Precision::Int8] {
        for threads in [1, 2, 3] {
            let n_alloc = count_steady_state_allocations(threads, precision);
            assert_eq!(
                n_alloc, 0,
                "{n_alloc} allocations during steady-state {precision:?} forwards with {threads} threads"
            );
        }
    }
}
