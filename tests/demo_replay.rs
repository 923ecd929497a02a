//! `mosts demo --source replay:DIR` on recordings: the shared five-frame sequence imported with
//! `mosts import --pairs` (with `--reference-from-frame`), a TUM folder imported with its
//! accelerometer (levelled by the accelerometer-only IMU), and a recorded synthetic sequence
//! (`mosts record --synthetic`). Each checks the per-frame overlays, `summary.json` and the
//! planes read back. Tests that need `../shared/rgbd/` skip with a message when it is absent.

mod common;
mod e2e_common;

use std::path::Path;
use std::process::{Command, Output};

use e2e_common::Env;
use serde_json::Value;

fn mosts(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(args)
        .output()
        .expect("run mosts")
}

fn ok(o: Output) -> String {
    let t = format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "{t}");
    t
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// `mosts demo` on `replay` with the test's prefix, root and random model; returns summary.json.
fn demo(env: &Env, replay: &Path, out: &Path, extra: &[&str]) -> Value {
    let source = format!("replay:{}", s(replay));
    let mut args = vec![
        "demo",
        "--source",
        &source,
        "--out",
        s(out),
        "--config",
        s(&env.config_path),
        "--model",
        s(&env.model),
    ];
    args.extend_from_slice(extra);
    let t = ok(mosts(&args));
    assert!(t.contains("end-to-end:"), "{t}");
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary.json parses")
}

/// Entries of `summary.frames`, checked against `frames/` (one PNG per entry, named by seq).
fn frames(summary: &Value, out: &Path, n: usize) -> Vec<Value> {
    let frames = summary["frames"].as_array().expect("frames").clone();
    assert_eq!(frames.len(), n, "{summary:#}");
    let mut pngs: Vec<String> = std::fs::read_dir(out.join("frames"))
        .expect("frames/")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    pngs.sort();
    let want: Vec<String> = frames
        .iter()
        .map(|f| format!("{:06}.png", f["seq"].as_u64().expect("seq")))
        .collect();
    assert_eq!(pngs, want);
    for f in &frames {
        let name = f["overlay"].as_str().expect("overlay written");
        let img = image::open(out.join(name)).expect("overlay png");
        assert!(img.width() > img.height(), "the grid sits beside the image");
        let lat = &f["latency_ms"];
        assert!(lat["read"].as_f64().expect("read") > 0.0);
        assert!(lat["to_image"].as_f64().expect("to_image") > 0.0);
        assert!(f["drivable_fraction"].as_f64().expect("fraction") >= 0.0);
    }
    assert_eq!(
        summary["totals"]["frames_published"].as_u64(),
        Some(n as u64)
    );
    assert_eq!(
        summary["totals"]["stages"].as_array().map(Vec::len),
        Some(6)
    );
    frames
}

fn flags(f: &Value) -> Vec<&str> {
    f["flags"]
        .as_array()
        .expect("flags")
        .iter()
        .map(|v| v.as_str().expect("name"))
        .collect()
}

fn plane(f: &Value) -> &Value {
    assert!(
        f["plane"].is_object(),
        "frame {} has a plane: {f:#}",
        f["seq"]
    );
    &f["plane"]
}

#[test]
fn the_shared_sequence_imported_as_pairs_replays_with_a_reference_from_its_floor() {
    let Some(shared) = common::shared_dir() else {
        eprintln!("SKIPPED: no shared data folder (set MOSTS_SHARED or place ../shared)");
        return;
    };
    let seq = shared.join("rgbd/open3d/sequence");
    if !seq.join("color").is_dir() {
        eprintln!("SKIPPED: no sequence in {}", seq.display());
        return;
    }
    let env = Env::new("demo-seq");
    let replay = env.dir.path().join("seq");
    ok(mosts(&[
        "import",
        "--pairs",
        s(&seq),
        "--out",
        s(&replay),
        "--depth-scale",
        "0.001",
        "--intrinsics",
        "525,525,319.5,239.5",
    ]));
    let out = env.dir.path().join("out");
    let summary = demo(&env, &replay, &out, &["--reference-from-frame"]);
    let frames = frames(&summary, &out, 5);
    // No IMU: levelled by the fit; the camera is about half a metre above the wooden floor.
    for f in &frames {
        assert!(flags(f).contains(&"imu_missing"), "{f:#}");
        let p = plane(f);
        assert_eq!(p["found"], true, "{f:#}");
        let h = p["camera_height_m"].as_f64().expect("height");
        assert!((0.3..0.8).contains(&h), "height {h}");
        let n: Vec<f64> = p["normal"]
            .as_array()
            .expect("normal")
            .iter()
            .map(|v| v.as_f64().expect("f"))
            .collect();
        assert!(n[1] < -0.95, "the floor normal points up (-y): {n:?}");
        assert!((p["d_m"].as_f64().expect("d") - h).abs() < 1e-3);
    }
    let reference = image::open(out.join("reference.png")).expect("reference.png");
    assert_eq!(reference.width(), reference.height());
    assert!(reference.width() >= 48);
    assert!(summary["reference"]
        .as_str()
        .expect("reference")
        .contains("reference.png"));
    for png in [
        "overlay.png",
        "traversability_grid.png",
        "obstacle_grid.png",
    ] {
        assert!(out.join(png).is_file(), "{png}");
    }
}

#[test]
fn a_tum_folder_imported_with_its_accelerometer_replays_levelled_by_the_imu() {
    let Some(shared) = common::shared_dir() else {
        eprintln!("SKIPPED: no shared data folder (set MOSTS_SHARED or place ../shared)");
        return;
    };
    let o3d = shared.join("rgbd/open3d");
    if !o3d.join("TUM_color.png").is_file() {
        eprintln!("SKIPPED: no TUM frame in {}", o3d.display());
        return;
    }
    let env = Env::new("demo-tum");
    let tum = env.dir.path().join("rgbd_dataset_freiburg1_test");
    // The shared TUM frame's floor lies 28 degrees below the optical axis (the plane fit without
    // IMU finds 28.3): the accelerometer at rest says the same.
    let pitch = 28.0f64;
    common::tum::make_tum(
        &tum,
        &o3d.join("TUM_color.png"),
        &o3d.join("TUM_depth.png"),
        6,
        common::tum::kinect_accel(pitch as f32),
    );
    let replay = env.dir.path().join("replay");
    ok(mosts(&["import", "--tum", s(&tum), "--out", s(&replay)]));
    let out = env.dir.path().join("out");
    let summary = demo(&env, &replay, &out, &[]);
    for f in frames(&summary, &out, 5) {
        let fl = flags(&f);
        assert!(
            !fl.contains(&"imu_missing") && !fl.contains(&"imu_stale"),
            "{f:#}"
        );
        let p = plane(&f);
        assert_eq!(p["found"], true, "{f:#}");
        // The published attitude is the accelerometer's; the plane agrees with it.
        let imu_pitch = p["pitch_deg"].as_f64().expect("pitch");
        assert!((imu_pitch - pitch).abs() < 0.5, "IMU pitch {imu_pitch}");
        assert!(p["roll_deg"].as_f64().expect("roll").abs() < 0.5);
        let plane_pitch = p["plane_pitch_deg"].as_f64().expect("plane pitch");
        assert!(
            (plane_pitch - pitch).abs() < 3.0,
            "plane pitch {plane_pitch}"
        );
        let h = p["camera_height_m"].as_f64().expect("height");
        assert!((1.5..2.0).contains(&h), "height {h}");
    }
}

#[test]
fn a_recorded_synthetic_sequence_replays_frame_by_frame() {
    let env = Env::new("demo-rec");
    let replay = env.dir.path().join("rec");
    ok(mosts(&[
        "record",
        "--synthetic",
        "--frames",
        "6",
        "--width",
        "640",
        "--seed",
        "3",
        "--out",
        s(&replay),
    ]));
    let out = env.dir.path().join("out");
    let summary = demo(&env, &replay, &out, &["--frames", "4"]);
    let truth = std::fs::read_to_string(replay.join("truth.csv")).expect("truth.csv");
    let heights: Vec<f64> = truth
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(7).expect("height_m").parse().expect("f"))
        .collect();
    for f in frames(&summary, &out, 4) {
        assert!(!flags(&f).contains(&"imu_missing"), "{f:#}");
        let seq = f["seq"].as_u64().expect("seq") as usize;
        let p = plane(&f);
        assert_eq!(p["found"], true, "{f:#}");
        let h = p["camera_height_m"].as_f64().expect("height");
        assert!(
            (h - heights[seq]).abs() < 0.05,
            "seq {seq}: {h} vs {}",
            heights[seq]
        );
    }
}
