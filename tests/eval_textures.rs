//! Texture evaluation (`mosts::eval::textures`, `mosts eval-textures`): the metric plumbing against
//! counts made by hand from the rendered collages, the baseline path, determinism for a seed and
//! independence from the thread count, and bad inputs (missing class, unreadable image) reported
//! with the offending name.

mod common;

use std::path::Path;
use std::process::Command;

use mosts::eval::textures::{evaluate_textures, protocol_collage_config, TextureEvalOptions};
use mosts::eval::{
    resolve_model, Baseline, BaselineConfig, BaselineFeatures, EvalError, Predictor, ThresholdRule,
    AMBIENTCG_HOLDOUT,
};
use mosts::nn::model::random_store;
use mosts::nn::weights::ModelMeta;
use mosts::nn::{Engine, EngineOptions};
use mosts::train::collage::{Collage, CollageKind};
use mosts::train::dataset::{ClassSelection, LabelMode, LoadOptions, RgbImage, TextureSet};
use mosts::train::metrics::EvalSampler;
use mosts::util::rng::Rng;

const SIZE: usize = 64;

/// Three classes of three noisy flat-colour images each.
fn tiny_set() -> TextureSet {
    let mut rng = Rng::new(5);
    let colours = [
        ("red", [200u8, 40, 30]),
        ("green", [30, 180, 60]),
        ("blue", [40, 50, 210]),
    ];
    let mut items = Vec::new();
    for (name, c) in colours {
        for _ in 0..3 {
            let data = (0..48 * 48)
                .flat_map(|_| c.map(|v| v.saturating_add((rng.f32() * 30.0) as u8)))
                .collect();
            items.push((
                name.to_string(),
                RgbImage {
                    width: 48,
                    height: 48,
                    data,
                },
            ));
        }
    }
    TextureSet::from_images(items, LabelMode::Class).expect("set")
}

fn options(kind: CollageKind, samples: usize, seed: u64, threads: usize) -> TextureEvalOptions {
    TextureEvalOptions {
        collage: protocol_collage_config(kind, SIZE),
        samples: Some(samples),
        seed,
        threads,
    }
}

fn random_baseline(threshold: ThresholdRule, features: BaselineFeatures) -> Predictor {
    let meta = ModelMeta {
        input_size: 64,
        ..ModelMeta::default()
    };
    let cfg = BaselineConfig {
        features,
        threshold,
    };
    let b = Baseline::from_store(random_store(&meta, 3), cfg, 1).expect("baseline");
    Predictor::Baseline(Box::new(b))
}

#[test]
fn all_target_iou_equals_the_hand_count() {
    let set = tiny_set();
    let opts = options(CollageKind::Voronoi, 24, 11, 1);
    let report = evaluate_textures(&set, &opts, &Predictor::AllTarget).expect("eval");
    assert_eq!(report.samples, 24);
    // By hand: predicting every pixel, class c has TP = its label pixels, FP = the rest of its
    // samples' pixels, FN = 0, so IoU = label pixels / all pixels of its samples.
    let mut sampler = EvalSampler::new(&set, opts.collage.clone(), Some(24), 11).expect("sampler");
    let (mut on, mut all) = ([0u64; 3], [0u64; 3]);
    let mut c = Collage::default();
    for i in 0..24 {
        let class = sampler.render(&set, i, &mut c).expect("sample");
        on[class] += c.label.iter().map(|&v| v as u64).sum::<u64>();
        all[class] += c.label.len() as u64;
        assert_eq!(class, i % 3, "sample i targets class i mod C");
    }
    for k in 0..3 {
        let want = on[k] as f64 / all[k] as f64;
        let got = report.per_class[k].expect("iou");
        assert!((got - want).abs() < 1e-12, "class {k}: {got} vs {want}");
        assert_eq!(report.confusion.count(k + 1, k + 1), on[k]);
        assert_eq!(report.confusion.count(0, k + 1), all[k] - on[k]);
        assert_eq!(report.confusion.count(k + 1, 0), 0);
    }
    let mean = (0..3).map(|k| on[k] as f64 / all[k] as f64).sum::<f64>() / 3.0;
    assert!((report.miou.expect("miou") - mean).abs() < 1e-12);
    let j = report.to_json("all-target", "all-target", CollageKind::Voronoi, 11);
    assert_eq!(j["samples"], 24);
    assert_eq!(j["kind"], "voronoi");
    assert!(
        (j["per_class"]["green"].as_f64().expect("green") - on[1] as f64 / all[1] as f64).abs()
            < 1e-12
    );
}

#[test]
fn baseline_at_the_lowest_threshold_is_all_target_and_otsu_is_in_range() {
    let set = tiny_set();
    let opts = options(CollageKind::Perlin, 9, 2, 1);
    let all = evaluate_textures(&set, &opts, &Predictor::AllTarget).expect("all");
    let low = random_baseline(ThresholdRule::Fixed(-1.0), BaselineFeatures::Stride32);
    let got = evaluate_textures(&set, &opts, &low).expect("baseline");
    assert_eq!(got.confusion, all.confusion);
    for features in [BaselineFeatures::Stride16, BaselineFeatures::Both] {
        let otsu = random_baseline(ThresholdRule::Otsu, features);
        let r = evaluate_textures(&set, &opts, &otsu).expect("otsu");
        let m = r.miou.expect("miou");
        assert!((0.0..=1.0).contains(&m), "{features}: {m}");
        assert_ne!(
            r.confusion, all.confusion,
            "{features}: Otsu must split some maps"
        );
    }
}

#[test]
fn deterministic_for_a_seed_and_independent_of_threads() {
    let set = tiny_set();
    let p = random_baseline(ThresholdRule::Mean, BaselineFeatures::Stride32);
    let a = evaluate_textures(&set, &options(CollageKind::Voronoi, 10, 4, 1), &p).expect("a");
    let b = evaluate_textures(&set, &options(CollageKind::Voronoi, 10, 4, 3), &p).expect("b");
    let c = evaluate_textures(&set, &options(CollageKind::Voronoi, 10, 4, 1), &p).expect("c");
    assert_eq!(a.confusion, b.confusion);
    assert_eq!(a.confusion, c.confusion);
    let d = evaluate_textures(&set, &options(CollageKind::Voronoi, 10, 5, 1), &p).expect("d");
    assert_ne!(
        a.confusion, d.confusion,
        "another seed, another evaluation set"
    );
}

#[test]
fn a_model_predictor_runs_and_no_default_model_is_a_clear_error() {
    let set = tiny_set();
    let meta = ModelMeta {
        input_size: 64,
        ..ModelMeta::default()
    };
    let engine =
        Engine::from_store(random_store(&meta, 8), &EngineOptions::default()).expect("model");
    let p = Predictor::model(engine, "random");
    let r = evaluate_textures(&set, &options(CollageKind::Perlin, 6, 1, 2), &p).expect("eval");
    let m = r.miou.expect("miou");
    assert!((0.0..=1.0).contains(&m));
    if mosts::assets::default_model().is_none() {
        let err = resolve_model(None, &EngineOptions::default()).expect_err("no default");
        assert!(matches!(err, EvalError::NoDefaultModel));
        assert_eq!(
            err.to_string(),
            "no embedded default model in this build; pass --model"
        );
    } else {
        assert!(resolve_model(None, &EngineOptions::default()).is_ok());
    }
}

#[test]
fn identity_mode_sets_are_refused() {
    let set = TextureSet::from_images(
        vec![
            (
                "a".into(),
                RgbImage {
                    width: 8,
                    height: 8,
                    data: vec![1; 192],
                },
            ),
            (
                "b".into(),
                RgbImage {
                    width: 8,
                    height: 8,
                    data: vec![200; 192],
                },
            ),
        ],
        LabelMode::Identity,
    )
    .expect("set");
    let err = evaluate_textures(
        &set,
        &options(CollageKind::Voronoi, 2, 0, 1),
        &Predictor::AllTarget,
    )
    .expect_err("identity mode");
    assert!(err.to_string().contains("class mode"), "{err}");
}

fn write_texture_folder(root: &Path) {
    let mut rng = Rng::new(9);
    for (class, base) in [("stone", 90u8), ("sand", 200u8)] {
        let dir = root.join(class);
        std::fs::create_dir_all(&dir).expect("mkdir");
        for i in 0..2 {
            let data: Vec<u8> = (0..32 * 32 * 3)
                .map(|_| base.saturating_add((rng.f32() * 40.0) as u8))
                .collect();
            image::save_buffer(
                dir.join(format!("{i}.png")),
                &data,
                32,
                32,
                image::ExtendedColorType::Rgb8,
            )
            .expect("png");
        }
    }
    std::fs::write(root.join("sand").join("broken.png"), b"not a png").expect("write");
}

#[test]
fn cli_reports_unreadable_images_and_missing_classes() {
    let tmp = tempfile::tempdir().expect("tempdir");
    write_texture_folder(tmp.path());
    let json = tmp.path().join("r.json");
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args([
            "eval-textures",
            "--all-target",
            "--classes",
            "stone,sand",
            "--samples",
            "4",
        ])
        .arg("--textures")
        .arg(tmp.path())
        .arg("--json")
        .arg(&json)
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("broken.png"),
        "unreadable image not reported: {stderr}"
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("parse");
    assert_eq!(j["samples"], 4);
    assert_eq!(j["model"], "all-target");
    assert!(j["miou"].as_f64().is_some_and(|m| (0.0..=1.0).contains(&m)));
    assert!(j["per_class"]["stone"].is_number() && j["per_class"]["sand"].is_number());
    assert!(j["skipped"][0]
        .as_str()
        .is_some_and(|s| s.contains("broken.png")));

    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["eval-textures", "--all-target", "--classes", "stone,marble"])
        .arg("--textures")
        .arg(tmp.path())
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("marble"),
        "missing class not named: {stderr}"
    );

    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["eval-textures", "--classes", "stone,sand"])
        .arg("--textures")
        .arg(tmp.path())
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    if mosts::assets::default_model().is_none() {
        assert!(!out.status.success());
        assert!(
            stderr.contains("no embedded default model in this build; pass --model"),
            "{stderr}"
        );
    } else {
        // The embedded model evaluates the two classes.
        assert!(out.status.success(), "{stderr}");
    }
}

#[test]
fn the_standard_holdout_classes_exist_in_ambientcg() {
    let Some(shared) = common::shared_dir() else {
        println!("SKIP: no shared folder");
        return;
    };
    let root = shared.join("textures/ambientcg");
    if !root.is_dir() {
        println!("SKIP: no {}", root.display());
        return;
    }
    let opts = LoadOptions {
        select: ClassSelection::Only(AMBIENTCG_HOLDOUT.iter().map(|s| s.to_string()).collect()),
        ..LoadOptions::default()
    };
    let set = TextureSet::load(&root, &opts).expect("holdout classes load");
    assert_eq!(set.classes, AMBIENTCG_HOLDOUT.map(String::from).to_vec());
    assert!(set.images.len() >= 100, "{} images", set.images.len());
}
