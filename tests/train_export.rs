//! The trainer's exported checkpoint runs in `nn::Engine` with the same probabilities as the
//! trainer's own eval-mode forward, after a few training steps (so BatchNorm running statistics
//! and weights have moved), for both embedding layouts.

mod train_util;

use mosts::nn::{Engine, EngineOptions};
use mosts::train::checkpoint::model_path;
use mosts::train::trainer::{TrainConfig, Trainer};
use mosts::util::rng::Rng;

fn check(shared: bool, backbone: &str) {
    check_with(shared, backbone, 0.0);
}

fn check_with(shared: bool, backbone: &str, residual: f32) {
    let dir = tempfile::tempdir().expect("tempdir");
    let tex = dir.path().join("textures");
    train_util::make_textures(&tex, 4, 2, 80, 5);
    let cfg = TrainConfig {
        textures: tex,
        backbone: backbone.into(),
        steps: 3,
        batch: 2,
        size: 64,
        threads: 2,
        shared_embedding: shared,
        val_every: 0,
        checkpoint_every: 0,
        log_every: 1,
        baseline_residual: residual,
        ..TrainConfig::default()
    };
    let out = dir.path().join("run");
    mosts::train::run::run(cfg.clone(), &out, false, false).expect("train");
    // Rebuild the trainer from the checkpoint and compare with the engine on the exported file.
    let mut trainer = Trainer::new(cfg).expect("trainer");
    mosts::train::checkpoint::load_state(&mut trainer, &out).expect("load state");
    assert_eq!(trainer.step, 3);
    let mut engine =
        Engine::load_with(&model_path(&out), &EngineOptions::default()).expect("engine");
    let carried = engine.meta().baseline_residual;
    assert_eq!(carried, (residual > 0.0).then_some(residual));
    let mut rng = Rng::new(9);
    let n = 64 * 64 * 3;
    let q: Vec<f32> = (0..n).map(|_| rng.f32()).collect();
    let r: Vec<f32> = (0..n).map(|_| rng.f32()).collect();
    let want = trainer.predict(&q, &r).expect("predict");
    let got = engine.forward(&q, &r).expect("engine forward").to_vec();
    let err = want
        .iter()
        .zip(&got)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    let spread = want.iter().fold(0.0f32, |m, v| m.max((v - want[0]).abs()));
    assert!(
        err < 1e-4,
        "shared {shared} {backbone}: max abs error {err}"
    );
    assert!(
        spread > 1e-3,
        "the output is flat, the comparison proves little ({spread})"
    );
}

#[test]
fn exported_model_matches_trainer_two_embeddings() {
    check(false, "mobilenetv3");
}

#[test]
fn exported_model_matches_trainer_shared_embedding() {
    check(true, "mobilenetv2");
}

/// With a baseline residual the exported file carries it and the engine adds the same map; the
/// run started at the baseline (output convolution at zero) and moved from there in 3 steps.
#[test]
fn exported_model_matches_trainer_with_baseline_residual() {
    check_with(false, "mobilenetv3", 50.0);
}
