//! A short training run on a tiny synthetic texture set must lower the loss and raise the held-out
//! mIoU above chance.
//!
//! Setup: the ImageNet MobileNetV2 backbone taken from the committed default model
//! (`fixtures/models/mobilenetv2-v0.safetensors`, its `encode.*` tensors; the head starts from random
//! weights, nothing of the trained head is used), 128 x 128 inputs, one shared texture
//! embedding, Perlin collages. Textures (`train_util`): 40 classes of 2 images, each class a flat
//! colour with pixel noise; training on c0-c34, evaluation by the authors' protocol on the unseen
//! classes c35-c39 (Voronoi collages, fixed seed, threshold 0.5, background excluded). Held-out
//! colours are new, so the head must learn to compare query and reference rather than remember
//! colours.
//!
//! "Chance" is the better of two trivial predictors on the same evaluation set: every pixel
//! marked as target (the all-target mIoU) and the untrained head. The trained head must beat it
//! by 0.05 mIoU, and the mean loss of the last 30 steps must be at least 15 % below that of the
//! first 30. Seeded throughout; no timing. (With stripes, 64 px or a random backbone, a run this
//! short stays at chance.)

mod train_util;

use std::path::PathBuf;

use mosts::train::collage::Collage;
use mosts::train::dataset::{ClassSelection, LabelMode, LoadOptions, TextureSet};
use mosts::train::metrics::{ConfusionMatrix, EvalSampler};
use mosts::train::trainer::{TrainConfig, Trainer};

fn default_model() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/models/mobilenetv2-v0.safetensors");
    assert!(
        p.is_file(),
        "{} is committed and holds the ImageNet MobileNetV2 backbone this test trains on",
        p.display()
    );
    p
}

#[test]
fn short_training_learns() {
    let dir = tempfile::tempdir().expect("tempdir");
    let tex = dir.path().join("textures");
    train_util::make_textures_with(&tex, 40, 2, 160, 17, 0.0);
    let holdout: Vec<String> = (35..40).map(|c| format!("c{c}")).collect();
    let cfg = TrainConfig {
        textures: tex.clone(),
        holdout: holdout.clone(),
        identity_mode: false,
        backbone: "mobilenetv2".into(),
        backbone_weights: Some(default_model()),
        steps: 300,
        batch: 8,
        size: 128,
        threads: 2,
        shared_embedding: true,
        val_samples: 100,
        optim: mosts::train::optim::OptimConfig {
            lr: 2e-3,
            warmup: 10,
            ..Default::default()
        },
        ..TrainConfig::default()
    };
    // All-target predictor on the same evaluation set.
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
    let all_target = cm.miou().expect("all-target mIoU");

    let mut t = Trainer::new(cfg.clone()).expect("trainer");
    let before = t.validate().expect("validate").expect("held-out").miou;
    let mut losses = Vec::new();
    for _ in 0..cfg.steps {
        losses.push(t.train_step().expect("step").loss);
    }
    let after = t.validate().expect("validate").expect("held-out").miou;
    let first: f64 = losses[..30].iter().sum::<f64>() / 30.0;
    let last: f64 = losses[losses.len() - 30..].iter().sum::<f64>() / 30.0;
    let chance = all_target.max(before);
    eprintln!(
        "loss {first:.4} -> {last:.4}; held-out mIoU untrained {before:.4} -> trained {after:.4} \
         (all-target {all_target:.4})"
    );
    assert!(last < first * 0.85, "loss did not drop: {first} -> {last}");
    assert!(
        after > chance + 0.05,
        "held-out mIoU {after} not above chance {chance} (all-target {all_target}, untrained {before})"
    );
}

/// The same setup trained on feature-space collages only (`feature_warmup` = all steps: blended
/// precomputed backbone features, no backbone forward per sample) must lower the loss too (15 %
/// over 150 steps), and the head must carry over to the image-space evaluation: held-out mIoU
/// above 0.36, the all-target mIoU of this evaluation set (0.310, see `short_training_learns`)
/// plus 0.05.
#[test]
fn short_feature_warmup_lowers_the_loss() {
    let dir = tempfile::tempdir().expect("tempdir");
    let tex = dir.path().join("textures");
    train_util::make_textures_with(&tex, 40, 2, 160, 17, 0.0);
    let holdout: Vec<String> = (35..40).map(|c| format!("c{c}")).collect();
    let steps = 150;
    let cfg = TrainConfig {
        textures: tex.clone(),
        holdout,
        identity_mode: false,
        backbone: "mobilenetv2".into(),
        backbone_weights: Some(default_model()),
        steps,
        batch: 8,
        size: 128,
        threads: 2,
        shared_embedding: true,
        val_samples: 100,
        feature_warmup: steps,
        optim: mosts::train::optim::OptimConfig {
            lr: 2e-3,
            warmup: 10,
            ..Default::default()
        },
        ..TrainConfig::default()
    };
    let mut t = Trainer::new(cfg).expect("trainer");
    let mut losses = Vec::new();
    for _ in 0..steps {
        assert!(t.in_feature_phase());
        losses.push(t.train_step().expect("step").loss);
    }
    let after = t.validate().expect("validate").expect("held-out").miou;
    let first: f64 = losses[..30].iter().sum::<f64>() / 30.0;
    let last: f64 = losses[losses.len() - 30..].iter().sum::<f64>() / 30.0;
    eprintln!(
        "feature space: loss {first:.4} -> {last:.4}; held-out mIoU {after:.4}; bank {:.2} s",
        t.bank_build_s
    );
    assert!(last < first * 0.85, "loss did not drop: {first} -> {last}");
    assert!(
        after > 0.36,
        "held-out mIoU {after} not above all-target + 0.05"
    );
}
