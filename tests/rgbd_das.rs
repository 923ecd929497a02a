//! `mosts make-das --rgbd` (`mosts::eval::rgbd_das`) on the real RGB-D frames of
//! `../shared/rgbd/open3d/`: one scene per real frame (TUM, SUN, NYU; the rendered living room left
//! out), the label is the ground stage's floor, pixels without depth are ignored, the reference is
//! a floor square cut from the frame, the ground plane alone scores 100 by construction, the
//! masked and whole-frame queries differ only off the floor, and an existing scene is never
//! overwritten. Skips with a message when the shared folder is absent.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use mosts::eval::das::{evaluate_das, ground_only_score, DasDataset};
use mosts::eval::rgbd_das::{make_rgbd_das, RgbdDasOptions};
use mosts::eval::Predictor;

fn open3d() -> Option<PathBuf> {
    let dir = common::shared_dir()?.join("rgbd/open3d");
    dir.join("TUM_color.png").is_file().then_some(dir)
}

fn gray(path: &Path) -> Vec<u8> {
    image::open(path).expect("png").to_luma8().into_raw()
}

fn rgb(path: &Path) -> Vec<u8> {
    image::open(path).expect("png").to_rgb8().into_raw()
}

#[test]
fn real_frames_make_a_scored_das_folder() {
    let Some(src) = open3d() else {
        eprintln!("SKIPPED: no ../shared/rgbd/open3d (set MOSTS_SHARED)");
        return;
    };
    let tmp = tempfile::tempdir().expect("tempdir");
    let (masked, full) = (tmp.path().join("masked"), tmp.path().join("full"));
    let frames = make_rgbd_das(&src, &RgbdDasOptions::default(), &masked).expect("masked set");
    let opts = RgbdDasOptions {
        full_frame: true,
        ..RgbdDasOptions::default()
    };
    let frames_full = make_rgbd_das(&src, &opts, &full).expect("full set");
    assert_eq!(frames, frames_full, "the same stage, labels and crops");
    let names: Vec<&str> = frames.iter().map(|f| f.scene.as_str()).collect();
    assert_eq!(names, ["tum", "sun", "nyu"]);
    for f in &frames {
        // Measured on these frames: floor 15-28 % of the pixels, no depth 7-19 %.
        assert!((0.10..0.40).contains(&f.floor_fraction), "{f:?}");
        assert!((0.03..0.30).contains(&f.ignored_fraction), "{f:?}");
        assert!(f.reference.side >= 48, "{f:?}");
        let dir = masked.join(&f.scene);
        let label = gray(&dir.join("label/000000.png"));
        assert_eq!(label, gray(&dir.join("ground/000000.png")));
        let ignore = gray(&dir.join("ignore/000000.png"));
        assert!(label
            .iter()
            .zip(&ignore)
            .all(|(&l, &i)| !(l != 0 && i != 0)));
        // The masked query is the whole frame on the floor and black elsewhere.
        let q = rgb(&dir.join("query/000000.png"));
        let qf = rgb(&full.join(&f.scene).join("query/000000.png"));
        for (i, &l) in label.iter().enumerate() {
            let (a, b) = (&q[3 * i..3 * i + 3], &qf[3 * i..3 * i + 3]);
            if l != 0 {
                assert_eq!(a, b);
            } else {
                assert_eq!(a, [0, 0, 0]);
            }
        }
        // The reference is cut from the frame at the crop.
        let r = image::open(dir.join("reference.png"))
            .expect("ref")
            .to_rgb8();
        assert_eq!(r.dimensions(), (f.reference.side, f.reference.side));
        let (x, y) = (f.reference.x as usize, f.reference.y as usize);
        assert_eq!(
            &r.as_raw()[..3],
            &qf[3 * (y * 640 + x)..3 * (y * 640 + x) + 3]
        );
    }
    let ds = DasDataset::open(&full).expect("open");
    assert_eq!(ds.frames.len(), 3);
    let g = ground_only_score(&ds).expect("ground only");
    assert_eq!(g.miou, Some(1.0));
    // All-target on the scored pixels: drivable IoU = the floor share of the pixels with depth.
    let r = evaluate_das(&ds, &Predictor::AllTarget, 2).expect("eval");
    let (floor, scored): (f64, f64) = frames.iter().fold((0.0, 0.0), |(a, b), f| {
        (a + f.floor_fraction, b + 1.0 - f.ignored_fraction)
    });
    let d = r.network.drivable_iou.expect("drivable");
    assert!(
        (d - floor / scored).abs() < 1e-9,
        "{d} vs {}",
        floor / scored
    );
    assert_eq!(r.network.not_drivable_iou, Some(0.0));

    // Never overwrites; a folder without the frames is an error naming it.
    let err = make_rgbd_das(&src, &RgbdDasOptions::default(), &masked).expect_err("exists");
    assert!(err.to_string().contains("not overwritten"), "{err}");
    let err = make_rgbd_das(
        tmp.path(),
        &RgbdDasOptions::default(),
        &tmp.path().join("x"),
    )
    .expect_err("no frames");
    assert!(
        err.to_string().contains(&tmp.path().display().to_string()),
        "{err}"
    );
}

#[test]
fn cli_make_das_rgbd() {
    let Some(src) = open3d() else {
        eprintln!("SKIPPED: no ../shared/rgbd/open3d (set MOSTS_SHARED)");
        return;
    };
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["make-das", "--full-frame", "--rgbd"])
        .arg(&src)
        .arg("--out")
        .arg(tmp.path().join("full"))
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("wrote 3 real frames") && stdout.contains("whole-frame"),
        "{stdout}"
    );
    // --full-frame needs --rgbd; --rgbd and --synthetic exclude each other.
    for args in [
        vec!["make-das", "--synthetic", "--full-frame", "--out", "x"],
        vec!["make-das", "--synthetic", "--rgbd", "y", "--out", "x"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
            .args(&args)
            .current_dir(tmp.path())
            .output()
            .expect("runs");
        assert!(!out.status.success(), "{args:?}");
    }
}
