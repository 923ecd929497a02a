//! Shared by the benches that time with `MOSTS_BENCH_CPU_TIME` (`kernels`, `nn`).

use std::time::Instant;

use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, BenchmarkId};
use mosts::kernels::thread_cpu_time;

/// Time `f` as one bench: wall time, or thread CPU time with `MOSTS_BENCH_CPU_TIME=1` (time
/// spent waiting for a core on a shared machine is then not counted).
pub fn run(g: &mut BenchmarkGroup<'_, WallTime>, id: BenchmarkId, mut f: impl FnMut()) {
    let cpu = std::env::var("MOSTS_BENCH_CPU_TIME").is_ok_and(|v| v == "1")
        && thread_cpu_time().is_some();
    g.bench_function(id, |b| {
        b.iter_custom(|iters| {
            if cpu {
                let t0 = thread_cpu_time().unwrap_or_default();
                for _ in 0..iters {
                    f();
                }
                thread_cpu_time().unwrap_or_default().saturating_sub(t0)
            } else {
                let t0 = Instant::now();
                for _ in 0..iters {
                    f();
                }
                t0.elapsed()
            }
        })
    });
}
