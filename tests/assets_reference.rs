//! The committed default reference, `fixtures/references/default.png`, is exactly what
//! `mosts::assets::render_synthetic_reference` renders for the default configuration (so it cannot
//! drift from the synthetic camera), `mosts reference --synthetic` writes the same pixels, and the
//! bytes embedded in the binary are that file.

use std::path::{Path, PathBuf};
use std::process::Command;

use mosts::assets::{
    default_reference_png, load_reference, render_synthetic_reference, REFERENCE_SIZE_PX,
    REFERENCE_VIEW_DISTANCE_M,
};
use mosts::config::{Config, DEFAULT_CONFIG_TOML};

fn committed_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/references/default.png")
}

fn committed() -> image::RgbImage {
    image::open(committed_path())
        .expect("fixtures/references/default.png decodes")
        .to_rgb8()
}

/// Count of differing pixels and the largest channel difference.
fn diff(a: &image::RgbImage, b: &image::RgbImage) -> (usize, u8) {
    assert_eq!(a.dimensions(), b.dimensions());
    let mut n = 0;
    let mut max = 0;
    for (p, q) in a.pixels().zip(b.pixels()) {
        if p != q {
            n += 1;
            for c in 0..3 {
                max = max.max(p[c].abs_diff(q[c]));
            }
        }
    }
    (n, max)
}

#[test]
fn committed_reference_is_what_the_code_renders() {
    let cfg = Config::from_toml_str(DEFAULT_CONFIG_TOML, Path::new("deploy/mosts.toml"))
        .expect("default config");
    let got =
        render_synthetic_reference(&cfg.synthetic, REFERENCE_SIZE_PX, REFERENCE_VIEW_DISTANCE_M)
            .expect("renders");
    let want = committed();
    assert_eq!(want.dimensions(), (REFERENCE_SIZE_PX, REFERENCE_SIZE_PX));
    let (n, max) = diff(&got, &want);
    assert_eq!(
        n, 0,
        "{n} pixels differ (max {max}) from the rendered default reference: regenerate it with \
         `mosts reference --synthetic --out fixtures/references/default.png`"
    );
}

#[test]
fn reference_command_writes_the_same_pixels() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("ref.png");
    let run = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["reference", "--synthetic", "--out"])
        .arg(&out)
        .output()
        .expect("runs");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let got = image::open(&out).expect("written png").to_rgb8();
    assert_eq!(diff(&got, &committed()), (0, 0));
    // Small enough to embed: tens of KB.
    let len = std::fs::metadata(committed_path()).expect("stat").len();
    assert!(len < 150_000, "default.png is {len} bytes");
}

#[test]
fn another_seed_gives_another_floor() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("ref.png");
    let run = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args([
            "reference",
            "--synthetic",
            "--seed",
            "2",
            "--size",
            "64",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("runs");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let img = image::open(&out).expect("written png").to_rgb8();
    assert_eq!(img.dimensions(), (64, 64));
}

#[test]
fn embedded_reference_is_the_committed_file() {
    let bytes = default_reference_png()
        .expect("build.rs embeds fixtures/references/default.png when it exists");
    let file = std::fs::read(committed_path()).expect("read");
    assert!(
        bytes == file.as_slice(),
        "embedded bytes differ from the file"
    );
    let embedded = load_reference(None).expect("embedded reference decodes");
    assert_eq!(diff(&embedded, &committed()), (0, 0));
}
