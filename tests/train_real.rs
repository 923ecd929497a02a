//! Real-photo training and validation on a small stand-in of `shared/textures/` (generated
//! images under the real folder names and held-out file names): the held-out files never reach
//! training, the three real sets are planned from them, and a run validated on them writes
//! `real_val.csv`, `real_curves.png` and the best model by real validation.

mod train_util;

use std::path::Path;

use mosts::train::realsets::{
    floor_holdout_files, load_real_training, load_real_validation, RealTrainOptions,
    RealValOptions, FABRIC_HOLDOUT,
};
use mosts::train::run::run;
use mosts::train::trainer::TrainConfig;

/// Write `root/indoor-floors/<carpet|tiles|wood>/` with two held-out files (from the committed
/// list) and two training files each, `root/fabric-patterns/` with the three held-out classes and
/// one training class, and `root/ambientcg/` with four classes.
fn make_root(root: &Path) {
    let gen = root.join("gen");
    train_util::make_textures(&gen, 8, 4, 200, 5);
    let held = floor_holdout_files();
    let mut src = 0usize;
    let mut take = |dst: &Path| {
        let (c, i) = (src / 4, src % 4);
        src += 1;
        let img = image::open(gen.join(format!("c{c}/{i}.png"))).expect("generated");
        std::fs::create_dir_all(dst.parent().expect("parent")).expect("folder");
        img.save(dst).expect("save");
    };
    for class in ["carpet", "tiles", "wood"] {
        let names: Vec<&String> = held
            .iter()
            .filter(|f| f.starts_with(&format!("{class}/")))
            .take(2)
            .collect();
        for n in names {
            take(&root.join("indoor-floors").join(n));
        }
        for i in 1..=2 {
            take(&root.join(format!("indoor-floors/{class}/train_{i}.jpg")));
        }
    }
    for class in FABRIC_HOLDOUT.iter().chain(&["argyle"]) {
        for i in 1..=2 {
            take(&root.join(format!("fabric-patterns/{class}/{i}.jpg")));
        }
    }
    train_util::make_textures(&root.join("ambientcg"), 4, 2, 72, 9);
    std::fs::remove_dir_all(&gen).expect("cleanup");
}

#[test]
fn held_out_files_stay_out_of_training_and_form_the_real_sets() {
    let dir = tempfile::tempdir().expect("tempdir");
    make_root(dir.path());
    let opts = RealValOptions {
        size: 64,
        ..RealValOptions::default()
    };
    let val = load_real_validation(dir.path(), opts).expect("real sets");
    let names: Vec<&str> = val.iter().map(|v| v.name).collect();
    assert_eq!(names, ["fabric3", "floors3", "floor-same"]);
    assert_eq!(
        val[0].sampler.len(),
        6,
        "one sample per held-out fabric photo"
    );
    assert_eq!(
        val[1].sampler.len(),
        6,
        "one sample per held-out floor photo"
    );
    assert_eq!(
        val[2].sampler.len(),
        6,
        "one sample per held-out floor photo"
    );
    // floor-same: each target's reference is the other half of the same photo.
    for item in val[2].sampler.items() {
        let spec = &item.spec;
        let (t, r) = (spec.layers[0].image, spec.reference.image);
        assert_ne!(t, r, "target and reference are different halves");
        assert_eq!(val[2].set.images[t].path, val[2].set.images[r].path);
    }
    for split in [false, true] {
        let train = load_real_training(
            dir.path(),
            RealTrainOptions {
                split_halves: split,
                max_side: None,
                fabric_by_class: false,
                floor_by_class: false,
            },
        )
        .expect("training photos");
        for t in &train.images {
            let p = t.path.to_string_lossy();
            assert!(!p.contains("validation_"), "held-out floor {p} in training");
            for c in FABRIC_HOLDOUT {
                assert!(
                    !p.contains(&format!("/{c}/")),
                    "held-out fabric {p} in training"
                );
            }
        }
        // 6 training floors + 2 argyle photos, halves when split.
        assert_eq!(train.identities.len(), 8);
        assert_eq!(train.images.len(), if split { 16 } else { 8 });
    }
}

#[test]
fn a_run_validated_on_real_sets_keeps_the_best_model() {
    let dir = tempfile::tempdir().expect("tempdir");
    let root = dir.path().join("textures");
    make_root(&root);
    let out = dir.path().join("run");
    let cfg = TrainConfig {
        textures: root.join("ambientcg"),
        backbone: "mobilenetv3".into(),
        steps: 4,
        batch: 2,
        size: 64,
        threads: 2,
        val_every: 2,
        checkpoint_every: 0,
        log_every: 1,
        real_train: Some(root.clone()),
        real_val: Some(root.clone()),
        split_halves: true,
        ..TrainConfig::default()
    };
    run(cfg, &out, false, false).expect("run");
    let csv = std::fs::read_to_string(out.join("real_val.csv")).expect("real_val.csv");
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 6, "3 sets at steps 2 and 4: {csv}");
    assert!(rows[0].starts_with("2,4,fabric3,"), "{csv}");
    assert!(rows[5].starts_with("4,8,floor-same,"), "{csv}");
    assert!(out.join("real_curves.png").is_file());
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("best.json")).expect("best.json"))
            .expect("json");
    let step = best["step"].as_u64().expect("step");
    assert!(step == 2 || step == 4, "{best}");
    assert!(out.join("best.safetensors").is_file());
    // The score is the mean of the three sets' mIoU at that step.
    let at: Vec<f64> = rows
        .iter()
        .filter(|r| r.starts_with(&format!("{step},")))
        .map(|r| r.split(',').nth(3).expect("miou").parse().expect("number"))
        .collect();
    let mean = at.iter().sum::<f64>() / 3.0;
    assert!((best["score"].as_f64().expect("score") - mean).abs() < 1e-5);
}
