//! Latency windows and the status report: per-stage p50 / p99 over the last frames, FPS over the
//! report interval. Fixed-size rings sized at start; computing the percentiles selects in a
//! preallocated scratch buffer (no allocation, no sort).

use crate::publish::layout;
use crate::publish::payload::STAGES;

/// The last `capacity` latencies of one stage, milliseconds.
#[derive(Debug, Clone)]
pub struct LatencyWindow {
    ring: Vec<f32>,
    next: usize,
    len: usize,
    scratch: Vec<f32>,
}

impl LatencyWindow {
    /// An empty window of `capacity` samples (at least 1).
    pub fn new(capacity: usize) -> Self {
        let c = capacity.max(1);
        Self {
            ring: vec![0.0; c],
            next: 0,
            len: 0,
            scratch: Vec::with_capacity(c),
        }
    }

    /// Add one sample, milliseconds (non-finite values are ignored).
    pub fn record(&mut self, ms: f32) {
        if !ms.is_finite() {
            return;
        }
        self.ring[self.next] = ms;
        self.next = (self.next + 1) % self.ring.len();
        self.len = (self.len + 1).min(self.ring.len());
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no sample was recorded.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The `q`-quantile (0..=1, nearest rank) of the held samples; 0 when empty.
    pub fn quantile(&mut self, q: f32) -> f32 {
        if self.len == 0 {
            return 0.0;
        }
        self.scratch.clear();
        self.scratch.extend_from_slice(&self.ring[..self.len]);
        let n = self.len;
        let k = ((q.clamp(0.0, 1.0) * n as f32).ceil() as usize).clamp(1, n) - 1;
        let (_, v, _) = self
            .scratch
            .select_nth_unstable_by(k, |a, b| a.total_cmp(b));
        *v
    }
}

/// Per-stage latency windows indexed by `layout::STAGE_*`.
#[derive(Debug, Clone)]
pub struct StageStats {
    windows: Vec<LatencyWindow>,
}

impl StageStats {
    /// Windows of `capacity` frames for every stage.
    pub fn new(capacity: usize) -> Self {
        Self {
            windows: (0..STAGES).map(|_| LatencyWindow::new(capacity)).collect(),
        }
    }

    /// Record stage `stage` (`layout::STAGE_*`).
    pub fn record(&mut self, stage: u32, ms: f32) {
        if let Some(w) = self.windows.get_mut(stage as usize) {
            w.record(ms);
        }
    }

    /// (p50, p99) of every stage, milliseconds.
    pub fn percentiles(&mut self) -> ([f32; STAGES], [f32; STAGES]) {
        let mut p50 = [0.0; STAGES];
        let mut p99 = [0.0; STAGES];
        for (i, w) in self.windows.iter_mut().enumerate() {
            p50[i] = w.quantile(0.5);
            p99[i] = w.quantile(0.99);
        }
        (p50, p99)
    }
}

/// Display names of the stages, indexed by `layout::STAGE_*`.
pub const STAGE_NAMES: [&str; STAGES] = {
    let mut n = [""; STAGES];
    n[layout::STAGE_SOURCE as usize] = "source";
    n[layout::STAGE_GROUND as usize] = "ground";
    n[layout::STAGE_NETWORK as usize] = "network";
    n[layout::STAGE_FUSION as usize] = "fusion";
    n[layout::STAGE_PUBLISH as usize] = "publish";
    n[layout::STAGE_END_TO_END as usize] = "end_to_end";
    n
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_window() {
        let mut w = LatencyWindow::new(100);
        assert_eq!(w.quantile(0.5), 0.0);
        for i in 1..=100 {
            w.record(i as f32);
        }
        assert_eq!(w.quantile(0.5), 50.0);
        assert_eq!(w.quantile(0.99), 99.0);
        assert_eq!(w.quantile(1.0), 100.0);
        // The ring forgets the oldest.
        for _ in 0..100 {
            w.record(1000.0);
        }
        assert_eq!(w.quantile(0.5), 1000.0);
        w.record(f32::NAN);
        assert_eq!(w.len(), 100);
    }

    #[test]
    fn names_cover_every_stage() {
        assert!(STAGE_NAMES.iter().all(|n| !n.is_empty()));
    }
}
