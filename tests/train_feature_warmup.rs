//! Feature-space collages (`feature_warmup`): a step's batch is the same bit for bit for a seed
//! whatever the thread count (bank and samples), its labels are the image path's labels for the
//! same step (same masks), other steps give other batches, and the warm-up is the only phase
//! that uses the bank (`feature_warmup` 0 never builds it).

mod train_util;

use mosts::train::trainer::{TrainConfig, Trainer};

fn cfg(tex: &std::path::Path, threads: usize) -> TrainConfig {
    TrainConfig {
        textures: tex.to_path_buf(),
        holdout: vec!["c4".into(), "c5".into()],
        backbone: "mobilenetv3".into(),
        steps: 4,
        batch: 3,
        size: 64,
        threads,
        feature_warmup: 2,
        val_every: 0,
        checkpoint_every: 0,
        ..TrainConfig::default()
    }
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn feature_batches_are_deterministic_and_share_the_image_path_masks() {
    let dir = tempfile::tempdir().expect("tempdir");
    let tex = dir.path().join("textures");
    train_util::make_textures(&tex, 6, 2, 72, 11);
    let mut one = Trainer::new(cfg(&tex, 1)).expect("trainer, 1 thread");
    let mut two = Trainer::new(cfg(&tex, 2)).expect("trainer, 2 threads");
    assert!(one.in_feature_phase());
    assert!(one.prepare_feature_bank().expect("bank").is_some());
    assert!(
        one.prepare_feature_bank().expect("bank").is_none(),
        "built once"
    );

    one.fill_batch(5, true).expect("feature batch");
    two.fill_batch(5, true).expect("feature batch");
    let (fa, la) = one.batch();
    let (fb, lb) = two.batch();
    for l in 0..4 {
        assert_eq!(bits(&fa.query[l]), bits(&fb.query[l]), "query level {l}");
    }
    assert_eq!(bits(&fa.reference), bits(&fb.reference), "reference");
    assert_eq!(la, lb, "labels");
    let (feat_q, feat_labels) = (fa.query.clone(), la.to_vec());
    assert!(feat_q.iter().all(|q| q.iter().all(|v| v.is_finite())));

    // The image path of the same step draws the same masks, so the same labels.
    one.fill_batch(5, false).expect("image batch");
    let (fi, li) = one.batch();
    assert_eq!(li, feat_labels.as_slice(), "labels of the image path");
    assert!(li.contains(&1) && li.contains(&0));
    assert_ne!(
        bits(&fi.query[3]),
        bits(&feat_q[3]),
        "blended, not backbone, features"
    );

    // Another step, another batch; the same step again, the same batch.
    one.fill_batch(6, true).expect("feature batch");
    assert_ne!(one.batch().1, feat_labels.as_slice());
    one.fill_batch(5, true).expect("feature batch");
    assert_eq!(bits(&one.batch().0.query[0]), bits(&feat_q[0]));

    // Training steps: two in feature space, then image space.
    for s in 0..4 {
        assert_eq!(two.in_feature_phase(), s < 2);
        let r = two.train_step().expect("step");
        assert!(r.loss.is_finite());
    }
    let mut plain = Trainer::new(TrainConfig {
        feature_warmup: 0,
        ..cfg(&tex, 2)
    })
    .expect("trainer");
    assert!(!plain.in_feature_phase());
    assert!(plain.prepare_feature_bank().expect("no bank").is_none());
}
