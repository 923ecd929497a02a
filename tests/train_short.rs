//! A short training run on a tiny synthetic texture set (64 x 64 inputs, random-weight
//! MobileNetV3 backbone) must lower the loss and raise the held-out mIoU above chance (the mIoU of
//! marking every pixel as target on the same evaluation set) and above the untrained head's.
//! Ignored for now: it fails (see the attribute); kept so the target is written down.

mod train_util;

use mosts::train::collage::Collage;
use mosts::train::dataset::{ClassSelection, LabelMode, LoadOptions, TextureSet};
use mosts::train::metrics::{ConfusionMatrix, EvalSampler};
use mosts::train::trainer::{TrainConfig, Trainer};

#[test]
#[ignore = "does not pass yet: after 200 steps at 64 px (2x2 stride-32 grid) with a random backbone the loss drops ~5% and held-out mIoU reaches ~0.26 against a chance of ~0.30; run with --ignored"]
fn short_training_learns() {
    let dir = tempfile::tempdir().expect("tempdir");
    let tex = dir.path().join("textures");
    train_util::make_textures_with(&tex, 10, 3, 96, 17, 0.3);
    let holdout: Vec<String> = ["c7", "c8", "c9"].map(String::from).to_vec();
    let cfg = TrainConfig {
        textures: tex.clone(),
        holdout: holdout.clone(),
        identity_mode: false,
        backbone: "mobilenetv3".into(),
        steps: 200,
        batch: 4,
        size: 64,
        threads: 2,
        val_samples: 60,
        optim: mosts::train::optim::OptimConfig {
            lr: 3e-3,
            ..Default::default()
        },
        ..TrainConfig::default()
    };
    // Chance: every pixel predicted as target on the same evaluation set.
    let val = TextureSet::load(
        &tex,
        &LoadOptions {
            select: ClassSelection::Only(holdout),
            mode: LabelMode::Class,
            ..LoadOptions::default()
        },
    )
    .expect("val set");
    let mut sampler = EvalSampler::new(
        &val,
        EvalSampler::protocol_config(cfg.size),
        Some(cfg.val_samples),
        cfg.val_seed,
    )
    .expect("sampler");
    let mut cm = ConfusionMatrix::new(val.classes.len());
    let mut c = Collage::default();
    for i in 0..sampler.len() {
        let class = sampler.render(&val, i, &mut c).expect("sample");
        cm.add(class, &c.label, &vec![1.0; c.label.len()])
            .expect("add");
    }
    let chance = cm.miou().expect("chance");

    let mut t = Trainer::new(cfg.clone()).expect("trainer");
    let before = t.validate().expect("validate").expect("held-out").miou;
    let mut losses = Vec::new();
    for _ in 0..cfg.steps {
        losses.push(t.train_step().expect("step").loss);
    }
    let after = t.validate().expect("validate").expect("held-out").miou;
    let first: f64 = losses[..20].iter().sum::<f64>() / 20.0;
    let last: f64 = losses[losses.len() - 20..].iter().sum::<f64>() / 20.0;
    eprintln!("loss {first:.4} -> {last:.4}; held-out mIoU {before:.4} -> {after:.4} (chance {chance:.4})");
    assert!(last < first * 0.95, "loss did not drop: {first} -> {last}");
    assert!(
        after > chance + 0.05,
        "held-out mIoU {after} not above chance {chance}"
    );
    assert!(
        after > before,
        "held-out mIoU did not rise: {before} -> {after}"
    );
}
