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

/// The committed pair (model + companion with the optimiser state) exported after N/2 steps and
/// resumed into a new directory, with the textures path given again and the backbone taken from
/// the model file, ends bit-identical to the uninterrupted run; a companion from another step is
/// refused naming it, and so is a run whose model is not the checkpoint's.
#[test]
fn committed_pair_resumes_exactly_and_checks_it_belongs() {
    use mosts::train::committed::{export_pair, train_path_for};
    use mosts::train::run::{run_from, Overrides, Start};

    let dir = tempfile::tempdir().expect("tempdir");
    let tex = dir.path().join("textures");
    train_util::make_textures(&tex, 6, 2, 72, 3);
    let full = dir.path().join("full");
    let half = dir.path().join("half");
    run(cfg(&tex, 4, OptimizerKind::Adam), &full, false, false).expect("full run");
    // The first half is trained from a texture path that is gone when it is resumed.
    let old_tex = dir.path().join("old-textures");
    train_util::make_textures(&old_tex, 6, 2, 72, 3);
    run(cfg(&old_tex, 2, OptimizerKind::Adam), &half, false, false).expect("first half");
    std::fs::remove_dir_all(&old_tex).expect("remove old textures");

    let pair_model = dir.path().join("pair").join("m.safetensors");
    let p = export_pair(&half, &pair_model).expect("export pair");
    assert_eq!(p.step, 2);
    assert_eq!(p.train, train_path_for(&pair_model));
    // The companion holds the optimiser state only: no parameter is stored twice.
    let companion = read_safetensors(&p.train).expect("companion");
    assert!(companion
        .tensors
        .keys()
        .all(|k| k.starts_with("opt_m/") || k.starts_with("opt_v/")));

    let next = dir.path().join("next");
    let start = Start::ResumePair {
        model: pair_model.clone(),
        train: p.train.clone(),
        steps: 4,
        overrides: Overrides {
            textures: Some(tex.clone()),
            ..Overrides::default()
        },
    };
    let s = run_from(start, &next, false).expect("resume from the pair");
    assert_eq!(s.steps, 4);
    let a = read_safetensors(&state_path(&full)).expect("full state");
    let b = read_safetensors(&state_path(&next)).expect("resumed state");
    assert_eq!(a.tensors.len(), b.tensors.len());
    for (name, t) in &a.tensors {
        let u = b.tensors.get(name).expect("same tensors");
        assert!(t.data == u.data, "{name} differs after resuming the pair");
    }

    // A companion that belongs to another model (step 2 vs the full run's step 4).
    let other_model = dir.path().join("other").join("m.safetensors");
    export_pair(&full, &other_model).expect("export full");
    let wrong = train_path_for(&other_model);
    std::fs::copy(&p.train, &wrong).expect("copy companion");
    let err = run_from(
        Start::ResumePair {
            model: other_model.clone(),
            train: wrong.clone(),
            steps: 6,
            overrides: Overrides {
                textures: Some(tex.clone()),
                ..Overrides::default()
            },
        },
        &dir.path().join("bad"),
        false,
    )
    .expect_err("mismatched pair");
    let msg = err.to_string();
    assert!(
        msg.contains(&wrong.display().to_string()) && msg.contains("does not belong"),
        "{msg}"
    );

    // A run directory whose model is not from the checkpoint's step cannot be exported.
    std::fs::copy(
        full.join("model.safetensors"),
        half.join("model.safetensors"),
    )
    .expect("copy");
    let err = export_pair(&half, &dir.path().join("x").join("m.safetensors"))
        .expect_err("model from another step");
    assert!(
        err.to_string()
            .contains(&half.join("model.safetensors").display().to_string()),
        "{err}"
    );
}

/// A run with a feature-space warm-up (`feature_warmup` 3 of 4 steps), stopped inside the warm-up
/// at step 2 and resumed (the bank is rebuilt, the last warm-up step and the first image-space
/// step follow), ends bit-identical to the uninterrupted run; and the warm-up changes the result.
#[test]
fn resume_inside_feature_warmup_continues_exactly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let tex = dir.path().join("textures");
    train_util::make_textures(&tex, 6, 2, 72, 3);
    let warm = |steps| TrainConfig {
        feature_warmup: 3,
        ..cfg(&tex, steps, OptimizerKind::Adam)
    };
    let full = dir.path().join("full");
    let half = dir.path().join("half");
    let plain = dir.path().join("plain");
    run(warm(4), &full, false, false).expect("full run");
    run(warm(2), &half, false, false).expect("first half");
    let s = run(warm(4), &half, true, false).expect("resumed half");
    assert_eq!(s.steps, 4);
    // The summary's per-step times are over the steps this invocation ran.
    assert_eq!(s.steps_run, 2);
    let per = s.per_step();
    assert!(s.times.head_bwd_s > 0.0);
    assert!((per.head_bwd_s * 2.0 - s.times.head_bwd_s).abs() < 1e-12);
    run(cfg(&tex, 4, OptimizerKind::Adam), &plain, false, false).expect("image-space run");
    let a = read_safetensors(&state_path(&full)).expect("full state");
    let b = read_safetensors(&state_path(&half)).expect("resumed state");
    let c = read_safetensors(&state_path(&plain)).expect("plain state");
    assert_eq!(a.tensors.len(), b.tensors.len());
    for (name, t) in &a.tensors {
        let u = b.tensors.get(name).expect("same tensors");
        assert!(
            t.data == u.data,
            "{name} differs after resuming in the warm-up"
        );
    }
    assert!(
        a.tensors.iter().any(|(n, t)| c.tensors[n].data != t.data),
        "the feature warm-up changed nothing"
    );
}

/// A companion copied beside another model is refused naming it before anything else is loaded:
/// the texture folder given does not even exist.
#[test]
fn mismatched_pair_is_refused_before_loading_textures() {
    use mosts::train::committed::{export_pair, train_path_for};
    use mosts::train::run::{run_from, Overrides, Start};

    let dir = tempfile::tempdir().expect("tempdir");
    let tex = dir.path().join("textures");
    train_util::make_textures(&tex, 6, 2, 72, 3);
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    run(cfg(&tex, 1, OptimizerKind::Adam), &a, false, false).expect("run a");
    let mut other = cfg(&tex, 1, OptimizerKind::Adam);
    other.seed = 7;
    run(other, &b, false, false).expect("run b");
    let pa = export_pair(&a, &dir.path().join("pa").join("m.safetensors")).expect("export a");
    let mb = dir.path().join("pb").join("m.safetensors");
    export_pair(&b, &mb).expect("export b");
    let wrong = train_path_for(&mb);
    std::fs::copy(&pa.train, &wrong).expect("copy companion");
    let err = run_from(
        Start::ResumePair {
            model: mb.clone(),
            train: wrong.clone(),
            steps: 2,
            overrides: Overrides {
                textures: Some(dir.path().join("no-such-textures")),
                ..Overrides::default()
            },
        },
        &dir.path().join("bad"),
        false,
    )
    .expect_err("mismatched pair");
    let msg = err.to_string();
    assert!(
        msg.contains(&wrong.display().to_string()) && msg.contains("does not belong"),
        "{msg}"
    );
}

/// `keep_points` keeps every validation point's model (`points/step-NNNNNN.safetensors`) without
/// changing the weights: the last point is the run's final model (same tensors and metadata), and the run's
/// state is the same as without it. Two points average (`mosts soup`) into a file the engine loads,
/// with each differing tensor the mean of the two.
#[test]
fn kept_points_are_the_runs_models_and_average() {
    use mosts::nn::soup::soup;
    use mosts::train::run::{point_file_name, POINTS_DIR};

    let dir = tempfile::tempdir().expect("tempdir");
    let tex = dir.path().join("textures");
    train_util::make_textures(&tex, 6, 2, 72, 3);
    let plain = dir.path().join("plain");
    let kept = dir.path().join("kept");
    run(cfg(&tex, 4, OptimizerKind::Adam), &plain, false, false).expect("plain run");
    let with_points = TrainConfig {
        keep_points: true,
        ..cfg(&tex, 4, OptimizerKind::Adam)
    };
    run(with_points, &kept, false, false).expect("run keeping points");
    let points = kept.join(POINTS_DIR);
    let mut names: Vec<String> = std::fs::read_dir(&points)
        .expect("points folder")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, vec![point_file_name(2), point_file_name(4)]);
    assert!(!plain.join(POINTS_DIR).exists());
    // (Compared as read: the header's key order is not fixed by the safetensors writer.)
    let last = read_safetensors(&points.join(point_file_name(4))).expect("last point");
    let model = read_safetensors(&kept.join("model.safetensors")).expect("model");
    assert!(last == model, "the last point is not the run's model");
    let a = read_safetensors(&state_path(&plain)).expect("plain state");
    let b = read_safetensors(&state_path(&kept)).expect("kept state");
    for (name, t) in &a.tensors {
        assert!(
            t.data == b.tensors[name].data,
            "{name} differs with keep_points"
        );
    }

    let p2 = points.join(point_file_name(2));
    let p4 = points.join(point_file_name(4));
    let s = soup(&[p2.clone(), p4.clone()]).expect("soup");
    assert!(
        s.averaged > 0 && s.copied > 0,
        "{} / {}",
        s.averaged,
        s.copied
    );
    let (x, y) = (
        read_safetensors(&p2).expect("p2"),
        read_safetensors(&p4).expect("p4"),
    );
    for (name, t) in &s.file.tensors {
        let (u, v) = (
            x.tensors[name].to_f32().unwrap(),
            y.tensors[name].to_f32().unwrap(),
        );
        for ((m, a), b) in t.to_f32().unwrap().iter().zip(&u).zip(&v) {
            let want = ((f64::from(*a) + f64::from(*b)) / 2.0) as f32;
            assert_eq!(m.to_bits(), want.to_bits(), "{name}");
        }
    }
    let out = dir.path().join("soup.safetensors");
    mosts::nn::checkpoint::write_safetensors(
        &out,
        s.file.tensors.iter().map(|(n, t)| (n.as_str(), t)),
        &s.file.metadata,
    )
    .expect("write soup");
    mosts::nn::Engine::load(&out).expect("the soup loads");
}
