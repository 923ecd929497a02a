//! `mosts ground` end to end: a good frame (outputs and JSON keys) and bad input (missing files,
//! mismatched sizes, all-zero depth, NaN intrinsics, truncated PNG): a clear error naming the
//! problem, never a panic.

mod common;

use std::path::Path;
use std::process::Command;

use common::scene::{cluttered, d455_640};

fn mosts(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .arg("ground")
        .args(args)
        .output()
        .expect("run mosts");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn write_frame(dir: &Path, zero_depth: bool) -> (String, String) {
    let mut r = cluttered(d455_640(), 0.6, 15.0, 0.0, 4).render();
    if zero_depth {
        r.frame.depth.data.fill(0);
    }
    let c = dir.join("c.png");
    let d = dir.join("d.png");
    image::RgbImage::from_raw(640, 480, r.frame.color.data.clone())
        .expect("rgb")
        .save(&c)
        .expect("save color");
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(640, 480, r.frame.depth.data.clone())
        .expect("depth")
        .save(&d)
        .expect("save depth");
    (c.display().to_string(), d.display().to_string())
}

const K: &str = "336.9,432.9,320,240";

#[test]
fn good_frame_writes_outputs_and_json() {
    let dir = tempfile::tempdir().expect("tmp");
    let (c, d) = write_frame(dir.path(), false);
    let p = |n: &str| dir.path().join(n).display().to_string();
    let (ok, stdout, stderr) = mosts(&[
        "--color",
        &c,
        "--depth",
        &d,
        "--depth-scale",
        "0.001",
        "--intrinsics",
        K,
        "--ground-mask",
        &p("m.png"),
        "--masked",
        &p("k.png"),
        "--masked-net",
        &p("n.png"),
        "--overlay",
        &p("o.png"),
        "--grid",
        &p("g.png"),
        "--json",
        &p("r.json"),
        "--repeat",
        "3",
    ]);
    assert!(ok, "{stdout}\n{stderr}");
    let mask = image::open(p("m.png")).expect("mask").to_luma8();
    assert_eq!(mask.dimensions(), (640, 480));
    assert!(mask.pixels().all(|q| q.0[0] == 0 || q.0[0] == 255));
    assert_eq!(
        image::open(p("n.png")).expect("net").to_rgb8().dimensions(),
        (256, 256)
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("r.json")).expect("json")).expect("parse");
    let ny = j["plane"]["normal"][1].as_f64().expect("normal");
    assert!(ny < -0.9, "normal points up in the image: {ny}");
    assert!((j["plane"]["d"].as_f64().expect("d") - 0.6).abs() < 0.03);
    assert!(j["timings_ms"]["total"]["median"].as_f64().is_some());
    assert!(j["timings_ms"]["ransac"]["p90"].as_f64().is_some());
    assert_eq!(j["repeat"], 3);
    assert!(j["inliers"].as_u64().expect("inliers") > 50);
}

fn assert_clear_error(args: &[&str], needle: &str) {
    let (ok, stdout, stderr) = mosts(args);
    assert!(!ok, "should fail: {stdout}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains(needle), "expected '{needle}' in: {stderr}");
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let (c, d) = write_frame(dir.path(), false);
    // Missing file.
    let missing = dir.path().join("nope.png").display().to_string();
    assert_clear_error(
        &[
            "--color",
            &missing,
            "--depth",
            &d,
            "--depth-scale",
            "0.001",
            "--intrinsics",
            K,
        ],
        "nope.png",
    );
    // Mismatched sizes.
    let small = dir.path().join("small.png");
    image::RgbImage::new(320, 240).save(&small).expect("save");
    let small = small.display().to_string();
    assert_clear_error(
        &[
            "--color",
            &small,
            "--depth",
            &d,
            "--depth-scale",
            "0.001",
            "--intrinsics",
            K,
        ],
        "size mismatch",
    );
    // NaN intrinsics.
    assert_clear_error(
        &[
            "--color",
            &c,
            "--depth",
            &d,
            "--depth-scale",
            "0.001",
            "--intrinsics",
            "nan,400,320,240",
        ],
        "intrinsics",
    );
    // Truncated PNG.
    let bytes = std::fs::read(&d).expect("read");
    let trunc = dir.path().join("trunc.png");
    std::fs::write(&trunc, &bytes[..bytes.len() / 2]).expect("write");
    let trunc = trunc.display().to_string();
    assert_clear_error(
        &[
            "--color",
            &c,
            "--depth",
            &trunc,
            "--depth-scale",
            "0.001",
            "--intrinsics",
            K,
        ],
        "trunc.png",
    );
    // 8-bit image given as depth.
    assert_clear_error(
        &[
            "--color",
            &c,
            "--depth",
            &c,
            "--depth-scale",
            "0.001",
            "--intrinsics",
            K,
        ],
        "16-bit",
    );
    // No depth encoding given.
    assert_clear_error(
        &["--color", &c, "--depth", &d, "--intrinsics", K],
        "--depth-scale",
    );
    // All-zero depth.
    let zdir = tempfile::tempdir().expect("tmp");
    let (zc, zd) = write_frame(zdir.path(), true);
    assert_clear_error(
        &[
            "--color",
            &zc,
            "--depth",
            &zd,
            "--depth-scale",
            "0.001",
            "--intrinsics",
            K,
        ],
        "no valid depth",
    );
}
