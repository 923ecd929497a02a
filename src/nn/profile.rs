//! Per-layer CPU-time profile of the forward passes, for finding what to optimise. Off unless
//! the environment variable `MOSTS_PROFILE` is set (to anything but `0`); then every backbone
//! step and head step adds the calling thread's CPU time (`kernels::thread_cpu_time`, so waiting
//! for a core on a shared machine is not counted) to a process-wide table, and
//! [`report`] formats it (`mosts bench` prints nothing extra: the engine prints the report
//! to stderr when it is dropped). Off, a step costs one relaxed load.
//!
//! Slots: backbone unit `u` step `s` (0 a plain conv, 1 expand, 2 depthwise, 3 SE or
//! activation, 4 project + residual) is slot `u * 5 + s`; head steps start at [`HEAD_BASE`].

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;
use std::time::Duration;

/// Slots in the table.
const SLOTS: usize = 512;
/// First slot of the head's steps.
pub const HEAD_BASE: usize = 400;
/// Names of the head's steps (slot `HEAD_BASE + i`).
pub const HEAD_STEPS: [&str; 12] = [
    "head.te_query",
    "head.similarity",
    "head.group_in",
    "head.group_dw",
    "head.group_pw",
    "head.attention",
    "head.dec2",
    "head.dec3",
    "head.dec4",
    "head.out",
    "head.te_ref",
    "head.ref_pool",
];

static NS: [AtomicU64; SLOTS] = [const { AtomicU64::new(0) }; SLOTS];
static CALLS: [AtomicU64; SLOTS] = [const { AtomicU64::new(0) }; SLOTS];
static MIN_NS: [AtomicU64; SLOTS] = [const { AtomicU64::new(u64::MAX) }; SLOTS];

/// Whether profiling is on (read once).
pub fn enabled() -> bool {
    static ON: OnceLock<bool> = OnceLock::new();
    *ON.get_or_init(|| std::env::var("MOSTS_PROFILE").is_ok_and(|v| v != "0"))
}

/// A running measurement of one slot; records when dropped.
pub struct Span {
    slot: usize,
    t0: Option<Duration>,
}

/// Start measuring `slot` (a no-op when profiling is off).
#[inline]
pub fn span(slot: usize) -> Span {
    let t0 = if enabled() {
        crate::kernels::thread_cpu_time()
    } else {
        None
    };
    Span { slot, t0 }
}

impl Drop for Span {
    fn drop(&mut self) {
        if let (Some(t0), Some(t1)) = (self.t0, crate::kernels::thread_cpu_time()) {
            let slot = self.slot.min(SLOTS - 1);
            let ns = t1.saturating_sub(t0).as_nanos() as u64;
            NS[slot].fetch_add(ns, Ordering::Relaxed);
            CALLS[slot].fetch_add(1, Ordering::Relaxed);
            MIN_NS[slot].fetch_min(ns, Ordering::Relaxed);
        }
    }
}

/// The table so far: one line per used slot, `name calls total_ms per_call_us min_us %`,
/// largest first (the minimum per call is the robust figure on a busy machine).
pub fn report() -> String {
    let mut rows: Vec<(String, u64, u64, u64)> = (0..SLOTS)
        .filter_map(|i| {
            let calls = CALLS[i].load(Ordering::Relaxed);
            (calls > 0).then(|| {
                let name = if i >= HEAD_BASE {
                    HEAD_STEPS
                        .get(i - HEAD_BASE)
                        .map_or_else(|| format!("head.{i}"), |s| s.to_string())
                } else {
                    let step = ["unit", "expand", "dw", "se/act", "project"][i % 5];
                    format!("backbone.{}.{step}", i / 5)
                };
                let min = MIN_NS[i].load(Ordering::Relaxed);
                (name, calls, NS[i].load(Ordering::Relaxed), min)
            })
        })
        .collect();
    let total: u64 = rows.iter().map(|r| r.2).sum();
    rows.sort_by_key(|r| std::cmp::Reverse(r.2));
    let min_total: u64 = rows.iter().map(|r| r.3).sum();
    let mut s = format!(
        "{:<28} {:>6} {:>10} {:>10} {:>10} {:>6}\n",
        "step", "calls", "total ms", "us/call", "min us", "%"
    );
    for (name, calls, ns, min) in rows {
        s.push_str(&format!(
            "{name:<28} {calls:>6} {:>10.2} {:>10.1} {:>10.1} {:>6.1}\n",
            ns as f64 / 1e6,
            ns as f64 / 1e3 / calls as f64,
            min as f64 / 1e3,
            100.0 * ns as f64 / total.max(1) as f64
        ));
    }
    s.push_str(&format!(
        "sum of the minima: {:.2} ms\n",
        min_total as f64 / 1e3 / 1e3
    ));
    s
}
