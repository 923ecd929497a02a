//! Best-effort CPU pinning of the stage threads (`[pipeline]` `network_cpus`, `stage_cpus`,
//! `auto_affinity`).
//!
//! Why: on a machine with few cores the network stage is the bottleneck, and the other stage
//! threads wake up several times per frame. Left to the scheduler, a woken ground / source /
//! publisher thread is often put on the core the network is running on and preempts it, so the
//! network's wall time per frame grows by the other stages' CPU time. Pinning the network thread
//! to one core and the other stages to the rest keeps them apart.
//!
//! Never fatal: an invalid core or a refused call is logged once per thread and the thread runs
//! unpinned. The network engine's own intra-op workers (`network.threads > 1`) are started by the
//! engine and are not pinned here.

use iceoryx2_bb_posix::thread::{ThreadHandle, ThreadProperties};

use super::PipelineConfig;

/// Which cores each thread gets.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Plan {
    /// Cores of the network thread (empty: not pinned).
    pub network: Vec<usize>,
    /// Cores of the source, ground and publisher threads (empty: not pinned).
    pub stages: Vec<usize>,
}

impl Plan {
    /// The plan for `cfg` on a machine with `cores` usable cores: the configured lists, or with
    /// `auto_affinity` and both lists empty, the network on the last core and the other stages on
    /// the others (nothing pinned on a single core).
    pub fn new(cfg: &PipelineConfig, cores: usize) -> Self {
        if !cfg.network_cpus.is_empty() || !cfg.stage_cpus.is_empty() || !cfg.auto_affinity {
            return Self {
                network: cfg.network_cpus.clone(),
                stages: cfg.stage_cpus.clone(),
            };
        }
        if cores < 2 {
            return Self::default();
        }
        Self {
            network: vec![cores - 1],
            stages: (0..cores - 1).collect(),
        }
    }

    /// The plan for `cfg` on this machine.
    pub fn for_this_machine(cfg: &PipelineConfig) -> Self {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self::new(cfg, cores)
    }
}

/// Pin the calling thread (named `name` in logs) to `cores`; nothing when `cores` is empty.
/// Returns whether the thread is now pinned.
pub fn pin_current(name: &str, cores: &[usize]) -> bool {
    if cores.is_empty() {
        return false;
    }
    let mut me = ThreadHandle::from_self();
    match me.set_affinity(cores) {
        Ok(()) => {
            log::debug!("thread {name} pinned to cores {cores:?}");
            true
        }
        Err(e) => {
            log::warn!("thread {name}: cannot pin to cores {cores:?} ({e:?}); running unpinned");
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_splits_the_network_from_the_other_stages() {
        let auto = PipelineConfig {
            auto_affinity: true,
            ..PipelineConfig::default()
        };
        assert_eq!(
            Plan::new(&auto, 4),
            Plan {
                network: vec![3],
                stages: vec![0, 1, 2]
            }
        );
        assert_eq!(Plan::new(&auto, 1), Plan::default());
        let manual = PipelineConfig {
            auto_affinity: true,
            network_cpus: vec![1],
            ..PipelineConfig::default()
        };
        assert_eq!(
            Plan::new(&manual, 4),
            Plan {
                network: vec![1],
                stages: vec![]
            }
        );
        let off = PipelineConfig {
            auto_affinity: false,
            ..PipelineConfig::default()
        };
        assert_eq!(Plan::new(&off, 4), Plan::default());
    }

    #[test]
    fn a_bad_core_is_not_fatal() {
        let t = std::thread::spawn(|| pin_current("test", &[100_000]));
        assert!(!t.join().expect("thread"));
    }
}
