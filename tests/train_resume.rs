//! N steps uninterrupted give bit-identical parameters, running statistics and optimiser state as
//! N/2 steps, a checkpoint, and N/2 more after `--resume` (same thread count).

mod train_util;

use mosts::nn::checkpoint::read_safetensors;
use mosts::train::checkpoint::state_path;
use mosts::train::optim::{OptimConfig, OptimizerKind};
use mosts::train::run::run;
use mosts::train::trainer::TrainConfig;

fn cfg(tex: &std::path::Path, steps: u64, kind: OptimizerKind) -> TrainConfig {
    TrainConfig {
        textures: tex.to_path_buf(),
        holdout: vec!["c4".into(), "c5".into()],
        backbone: "mobilenetv3".into(),
        steps,
        batch: 3,
        size: 64,
        threads: 2,
        optim: OptimConfig {
            kind,
            warmup: 2,
            step_every: 3,
            ..OptimConfig::default()
        },
        val_every: 2,
        val_samples: 4,
        checkpoint_every: 0,
        log_every: 1,
        ..TrainConfig::default()
    }
}

#[test]
fn resume_continues_exactly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let tex = dir.path().join("textures");
    train_util::make_textures(&tex, 6, 2, 72, 3);
    for kind in [OptimizerKind::Adam, OptimizerKind::Sgd] {
        let full = dir.path().join(format!("full-{kind:?}"));
        let half = dir.path().join(format!("half-{kind:?}"));
        run(cfg(&tex, 4, kind), &full, false, false).expect("full run");
        run(cfg(&tex, 2, kind), &half, false, false).expect("first half");
        let s = run(cfg(&tex, 4, kind), &half, true, false).expect("resumed half");
        assert_eq!(s.steps, 4);
        let a = read_safetensors(&state_path(&full)).expect("full state");
        let b = read_safetensors(&state_path(&half)).expect("resumed state");
        assert_eq!(a.tensors.len(), b.tensors.len());
        for (name, t) in &a.tensors {
            let u = b.tensors.get(name).expect("same tensors");
            assert!(t.data == u.data, "{kind:?}: {name} differs after resume");
        }
        assert_eq!(a.metadata.get("mosts.trainer.step"), Some(&"4".to_string()));
        // The CSV of the resumed run has one row per step, none duplicated.
        let csv = std::fs::read_to_string(half.join("train.csv")).expect("csv");
        assert_eq!(csv.lines().count(), 5, "{csv}");
    }
}
