//! Drivable-area evaluation (`mosts::eval::das`, `mosts make-das`, `mosts eval-das`) on a small
//! folder made by the synthetic camera and the ground stage: the folder is deterministic, scores
//! are in [0, 1], the ground-only score equals a direct count over the written PNGs, the 2-class
//! metric matches a hand-computed confusion matrix, and missing, corrupt or wrong-size files give
//! errors naming the file.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use mosts::eval::das::{evaluate_das, evaluate_das_sweep, ground_only_score, DasDataset, DasScore};
use mosts::eval::synthetic_das::{make_synthetic_das, SyntheticDasOptions};
use mosts::eval::Predictor;
use mosts::ingest::synthetic::SyntheticConfig;
use mosts::nn::model::random_store;
use mosts::nn::weights::ModelMeta;
use mosts::nn::{Engine, EngineOptions};
use mosts::train::metrics::ConfusionMatrix;

fn small_options() -> SyntheticDasOptions {
    SyntheticDasOptions {
        synthetic: SyntheticConfig {
            width: 212,
            height: 120,
            floor_texture_size: 256,
            ..SyntheticConfig::default()
        },
        scenes: 2,
        frames: 3,
        seed: 7,
        reference_px: 64,
        ..SyntheticDasOptions::default()
    }
}

fn make(dir: &Path) -> DasDataset {
    let s = make_synthetic_das(&small_options(), dir).expect("make-das");
    assert_eq!(s.frames, 6);
    assert_eq!(s.scenes, vec!["synthetic_0007", "synthetic_0008"]);
    assert!(s.drivable_fraction > 0.05 && s.drivable_fraction < 0.95);
    DasDataset::open(dir).expect("open")
}

fn random_model() -> Predictor {
    let meta = ModelMeta {
        input_size: 64,
        ..ModelMeta::default()
    };
    let e = Engine::from_store(random_store(&meta, 4), &EngineOptions::default()).expect("model");
    Predictor::model(e, "random")
}

fn gray(path: &Path) -> Vec<u8> {
    image::open(path).expect("png").to_luma8().into_raw()
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = walk(dir);
    v.sort();
    v
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).expect("dir").flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn hand_computed_two_class_confusion() {
    // label  1 1 1 0 0 1 0
    // pred   1 0 1 1 0 1 0  -> TP 3, FN 1, FP 1, TN 2
    let mut cm = ConfusionMatrix::new(1);
    cm.add(
        0,
        &[1, 1, 1, 0, 0, 1, 0],
        &[0.9, 0.2, 0.5, 0.7, 0.1, 1.0, 0.49],
    )
    .expect("add");
    let s = DasScore::from_confusion(cm);
    let drivable = 3.0 / 5.0; // TP / (TP + FN + FP)
    let not_drivable = 2.0 / 4.0; // TN / (TN + FP + FN)
    assert!((s.drivable_iou.expect("d") - drivable).abs() < 1e-12);
    assert!((s.not_drivable_iou.expect("n") - not_drivable).abs() < 1e-12);
    assert!((s.miou.expect("m") - (drivable + not_drivable) / 2.0).abs() < 1e-12);
}

#[test]
fn synthetic_folder_scores_and_ground_only_matches_a_direct_count() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let ds = make(tmp.path());
    assert_eq!(ds.scenes.len(), 2);
    assert_eq!(ds.frames.len(), 6);
    // Same options, same files.
    let again = tempfile::tempdir().expect("tempdir");
    make(again.path());
    let (a, b) = (files(tmp.path()), files(again.path()));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            std::fs::read(x).expect("x"),
            std::fs::read(y).expect("y"),
            "{}",
            x.display()
        );
    }

    let report = evaluate_das(&ds, &random_model(), 2).expect("eval");
    assert_eq!((report.scenes, report.frames), (2, 6));
    for s in [&report.pipeline, &report.network, &report.ground] {
        for v in [s.miou, s.drivable_iou, s.not_drivable_iou] {
            let v = v.expect("defined");
            assert!((0.0..=1.0).contains(&v), "{v}");
        }
    }
    // Direct count over the PNGs.
    let (mut tp, mut fp, mut fn_, mut tn) = (0u64, 0u64, 0u64, 0u64);
    for f in &ds.frames {
        let label = gray(&f.label);
        let ground = gray(f.ground.as_ref().expect("ground mask written"));
        for (&l, &g) in label.iter().zip(&ground) {
            match (l != 0, g != 0) {
                (true, true) => tp += 1,
                (false, true) => fp += 1,
                (true, false) => fn_ += 1,
                (false, false) => tn += 1,
            }
        }
    }
    let d = tp as f64 / (tp + fp + fn_) as f64;
    let n = tn as f64 / (tn + fp + fn_) as f64;
    let want = (d + n) / 2.0;
    assert!((report.ground.miou.expect("g") - want).abs() < 1e-12);
    assert_eq!(ground_only_score(&ds).expect("ground only"), report.ground);
    // The ground plane finds most of the floor in these rooms.
    assert!(want > 0.6, "ground-only mIoU {want}");

    // Every pixel drivable: the pipeline is the ground mask, the network alone the label share.
    let all = evaluate_das(&ds, &Predictor::AllTarget, 1).expect("all");
    assert_eq!(all.pipeline.confusion, report.ground.confusion);
    let share = (tp + fn_) as f64 / (tp + fp + fn_ + tn) as f64;
    assert!((all.network.drivable_iou.expect("d") - share).abs() < 1e-12);
    // Thread count does not matter.
    let one = evaluate_das(&ds, &random_model(), 1).expect("one thread");
    assert_eq!(one, report);

    // Threshold sweep: the same pass, the main scores unchanged; t = 0.5 is the main score,
    // t = 0 marks every ground pixel (the ground plane alone), higher t keeps fewer pixels.
    let sweep =
        evaluate_das_sweep(&ds, &random_model(), 2, &[0.0, 0.3, 0.5, 0.7, 1.0]).expect("sweep");
    assert_eq!(sweep.sweep.len(), 5);
    assert_eq!(
        (&sweep.pipeline, &sweep.network, &sweep.ground),
        (&report.pipeline, &report.network, &report.ground)
    );
    assert_eq!(sweep.sweep[2].threshold, 0.5);
    assert_eq!(sweep.sweep[2].pipeline, report.pipeline);
    assert_eq!(sweep.sweep[2].network, report.network);
    assert_eq!(sweep.sweep[0].pipeline.confusion, report.ground.confusion);
    let predicted = |s: &DasScore| s.confusion.count(1, 1) + s.confusion.count(0, 1);
    for w in sweep.sweep.windows(2) {
        assert!(predicted(&w[1].pipeline) <= predicted(&w[0].pipeline));
        assert!(predicted(&w[1].network) <= predicted(&w[0].network));
    }
    let j = sweep.to_json("random", "model");
    assert_eq!(j["thresholds"].as_array().map(|a| a.len()), Some(5));
    assert_eq!(j["thresholds"][2]["pipeline"], j["pipeline"]);
    assert!(report
        .to_json("random", "model")
        .get("thresholds")
        .is_none());
    for bad in [-0.1f32, 1.5, f32::NAN] {
        let err = evaluate_das_sweep(&ds, &Predictor::AllTarget, 1, &[0.5, bad])
            .expect_err("out of range");
        assert!(err.to_string().contains("threshold"), "{err}");
    }
}

#[test]
fn bad_files_give_errors_naming_the_file() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let ds = make(tmp.path());
    let frame = ds.frames[1].clone();

    // Wrong-size label.
    let saved = std::fs::read(&frame.label).expect("label");
    image::save_buffer(&frame.label, &[0u8; 12], 4, 3, image::ExtendedColorType::L8).expect("png");
    let err = evaluate_das(&ds, &Predictor::AllTarget, 1).expect_err("wrong size");
    let msg = err.to_string();
    assert!(
        msg.contains(&frame.label.display().to_string()) && msg.contains("4x3"),
        "{msg}"
    );
    std::fs::write(&frame.label, &saved).expect("restore");

    // Corrupt query.
    let saved = std::fs::read(&frame.query).expect("query");
    std::fs::write(&frame.query, b"\x89PNG garbage").expect("write");
    let err = evaluate_das(&ds, &Predictor::AllTarget, 1).expect_err("corrupt");
    assert!(
        err.to_string().contains(&frame.query.display().to_string()),
        "{err}"
    );
    std::fs::write(&frame.query, &saved).expect("restore");

    // Wrong-size ground mask.
    let g = frame.ground.clone().expect("ground");
    image::save_buffer(&g, &[0u8; 4], 2, 2, image::ExtendedColorType::L8).expect("png");
    let err = ground_only_score(&ds).expect_err("wrong size mask");
    assert!(err.to_string().contains(&g.display().to_string()), "{err}");

    // Missing label: found when the folder is opened.
    std::fs::remove_file(&frame.label).expect("rm");
    let err = DasDataset::open(tmp.path()).expect_err("missing label");
    assert!(
        err.to_string().contains(&frame.label.display().to_string()),
        "{err}"
    );

    // Missing reference.
    let reference = ds.scenes[0].reference.clone();
    std::fs::remove_file(&reference).expect("rm");
    let err = DasDataset::open(tmp.path()).expect_err("missing reference");
    assert!(
        err.to_string().contains(&reference.display().to_string()),
        "{err}"
    );

    // Not a DAS folder at all.
    let empty = tempfile::tempdir().expect("tempdir");
    let err = DasDataset::open(empty.path()).expect_err("empty");
    assert!(err.to_string().contains("no frames"), "{err}");
}

#[test]
fn cli_make_das_then_eval_das() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("das");
    let cfg = tmp.path().join("small.toml");
    std::fs::write(
        &cfg,
        "[synthetic]\nwidth = 160\nheight = 96\nfloor_texture_size = 256\n",
    )
    .expect("config");
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args([
            "make-das",
            "--synthetic",
            "--frames",
            "2",
            "--seed",
            "3",
            "--reference-px",
            "64",
        ])
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(&dir)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dir.join("synthetic_0003/query/000001.png").is_file());

    // No --model: the embedded default, or the documented error in a build without one.
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["eval-das", "--dataset"])
        .arg(&dir)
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
        assert!(out.status.success(), "{stderr}");
    }

    let json = tmp.path().join("das.json");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_mosts"));
    cmd.args(["eval-das", "--dataset"])
        .arg(&dir)
        .arg("--json")
        .arg(&json);
    // The shared random-weight model when present, else the trivial predictor.
    let model = common::shared_dir()
        .map(|s| s.join("reference/parity/mosts_random.safetensors"))
        .filter(|p| p.is_file());
    match &model {
        Some(m) => cmd.arg("--model").arg(m),
        None => {
            println!("no shared random model: evaluating --all-target");
            cmd.arg("--all-target")
        }
    };
    let out = cmd.output().expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("parse");
    assert_eq!(j["frames"], 2);
    for key in ["pipeline", "network_only", "ground_only"] {
        let m = j[key]["miou"].as_f64().expect("miou");
        assert!((0.0..=1.0).contains(&m), "{key}: {m}");
    }
    assert_eq!(j["miou"], j["pipeline"]["miou"]);

    // A threshold sweep on the command line; an out-of-range threshold is an error naming it.
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args([
            "eval-das",
            "--all-target",
            "--thresholds",
            "0.3,0.5",
            "--dataset",
        ])
        .arg(&dir)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("t 0.300") && stdout.contains("t 0.500"),
        "{stdout}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args([
            "eval-das",
            "--all-target",
            "--thresholds",
            "0.5,2",
            "--dataset",
        ])
        .arg(&dir)
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("threshold"),
        "{stderr}"
    );

    // make-das --floor-patches overrides the configuration and reports the patch share.
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["make-das", "--synthetic", "--frames", "2", "--seed", "3"])
        .args(["--reference-px", "64", "--floor-patches", "3", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(tmp.path().join("patches"))
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("floor patches"), "{stdout}");
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["make-das", "--synthetic", "--floor-patches", "99", "--out"])
        .arg(tmp.path().join("bad"))
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("floor_patches_per_room"),
        "{stderr}"
    );
}

/// Write a one-scene DAS folder of 4x2 frames by hand: query grey, label, ground and (optionally)
/// ignore masks as given (1 = set).
fn hand_folder(dir: &Path, label: &[u8; 8], ground: &[u8; 8], ignore: Option<&[u8; 8]>) {
    let scene = dir.join("s");
    let mut subs = vec!["query", "label", "ground"];
    if ignore.is_some() {
        subs.push("ignore");
    }
    for sub in subs {
        std::fs::create_dir_all(scene.join(sub)).expect("mkdir");
    }
    let save = |p: PathBuf, data: &[u8], ch: image::ExtendedColorType| {
        image::save_buffer(p, data, 4, 2, ch).expect("png")
    };
    let mask = |m: &[u8; 8]| m.iter().map(|&v| v * 255).collect::<Vec<u8>>();
    image::save_buffer(
        scene.join("reference.png"),
        &[128u8; 12],
        2,
        2,
        image::ExtendedColorType::Rgb8,
    )
    .expect("png");
    let l8 = image::ExtendedColorType::L8;
    save(
        scene.join("query/000000.png"),
        &[128u8; 24],
        image::ExtendedColorType::Rgb8,
    );
    save(scene.join("label/000000.png"), &mask(label), l8);
    save(scene.join("ground/000000.png"), &mask(ground), l8);
    if let Some(ig) = ignore {
        save(scene.join("ignore/000000.png"), &mask(ig), l8);
    }
}

#[test]
fn ignored_pixels_leave_every_score() {
    let label = [1, 1, 0, 0, 1, 0, 1, 0];
    let ground = [1, 0, 1, 0, 1, 1, 0, 0];
    let ignore = [0, 1, 1, 0, 0, 0, 1, 0];
    let kept: Vec<usize> = (0..8).filter(|&i| ignore[i] == 0).collect();
    let with = tempfile::tempdir().expect("tempdir");
    hand_folder(with.path(), &label, &ground, Some(&ignore));
    // The same frame with the ignored pixels cut out scores the same: a 5x1 folder.
    let mut direct = ConfusionMatrix::new(1);
    let l: Vec<u8> = kept.iter().map(|&i| label[i]).collect();
    let g: Vec<f32> = kept.iter().map(|&i| f32::from(ground[i])).collect();
    direct.add(0, &l, &g).expect("add");
    let ds = DasDataset::open(with.path()).expect("open");
    assert!(ds.frames[0].ignore.is_some());
    let s = ground_only_score(&ds).expect("ground only");
    assert_eq!(s.confusion, direct);
    // label 1,0,1,0,0 / ground 1,0,1,1,0 on the kept pixels: TP 2, FP 1, TN 2, FN 0.
    assert!((s.drivable_iou.expect("d") - 2.0 / 3.0).abs() < 1e-12);
    assert!((s.not_drivable_iou.expect("n") - 2.0 / 3.0).abs() < 1e-12);
    // The network's scores leave them out too: all-target marks the 5 kept pixels drivable.
    let r = evaluate_das(&ds, &Predictor::AllTarget, 1).expect("eval");
    let mut all = ConfusionMatrix::new(1);
    all.add(0, &l, &[1.0; 5]).expect("add");
    assert_eq!(r.network.confusion, all);
    assert_eq!(r.ground.confusion, direct);

    // Without the ignore masks every pixel counts: another score.
    let without = tempfile::tempdir().expect("tempdir");
    hand_folder(without.path(), &label, &ground, None);
    let s2 = ground_only_score(&DasDataset::open(without.path()).expect("open")).expect("score");
    assert_ne!(s2.confusion, direct);

    // A wrong-size ignore mask and a missing one are errors naming the file.
    let ig = with.path().join("s/ignore/000000.png");
    image::save_buffer(&ig, &[0u8; 4], 2, 2, image::ExtendedColorType::L8).expect("png");
    let err = ground_only_score(&ds).expect_err("wrong size");
    assert!(
        err.to_string().contains(&ig.display().to_string()) && err.to_string().contains("2x2"),
        "{err}"
    );
    std::fs::remove_file(&ig).expect("rm");
    let err = DasDataset::open(with.path()).expect_err("missing ignore mask");
    assert!(err.to_string().contains(&ig.display().to_string()), "{err}");
}
