//! `--model` is optional for `mosts segment` and `mosts bench`: without it they use the model
//! embedded in the binary, and a build without one says to pass `--model`. `mosts --version`
//! reports the commit and what is embedded.

use std::process::{Command, Output};

fn mosts(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(args)
        .output()
        .expect("runs")
}

fn write_png(path: &std::path::Path) {
    image::RgbImage::from_pixel(32, 24, image::Rgb([120, 80, 40]))
        .save(path)
        .expect("png");
}

#[test]
fn segment_and_bench_without_model_use_the_embedded_one_or_ask_for_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let q = dir.path().join("q.png");
    write_png(&q);
    let q = q.to_str().expect("utf-8 path");
    for args in [
        vec!["segment", "--query", q, "--reference", q],
        vec!["bench", "--iters", "1", "--json"],
    ] {
        let out = mosts(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        match mosts::assets::default_model() {
            None => {
                assert!(!out.status.success(), "{args:?} succeeded without a model");
                assert!(
                    stderr.contains("pass --model") && stderr.contains("embeds no default model"),
                    "{args:?}: {stderr}"
                );
            }
            Some(_) => assert!(out.status.success(), "{args:?}: {stderr}"),
        }
    }
}

#[test]
fn a_given_model_file_is_named_in_the_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let q = dir.path().join("q.png");
    write_png(&q);
    let missing = dir.path().join("missing.safetensors");
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["segment", "--model"])
        .arg(&missing)
        .arg("--query")
        .arg(&q)
        .arg("--reference")
        .arg(&q)
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("missing.safetensors"), "{stderr}");
    assert!(!stderr.contains("pass --model"), "{stderr}");
}

#[test]
fn version_names_commit_and_embedded_defaults() {
    let out = mosts(&["--version"]);
    assert!(out.status.success());
    let line = String::from_utf8_lossy(&out.stdout);
    assert!(
        line.starts_with(&format!("mosts {} (commit ", env!("CARGO_PKG_VERSION"))),
        "{line}"
    );
    let model = if mosts::assets::default_model().is_some() {
        "embedded"
    } else {
        "none"
    };
    let reference = if mosts::assets::default_reference_png().is_some() {
        "embedded"
    } else {
        "none"
    };
    assert!(line.contains(&format!("default model {model}")), "{line}");
    assert!(
        line.contains(&format!("default reference {reference}")),
        "{line}"
    );
    assert_eq!(
        mosts::service::VERSION,
        line.trim().trim_start_matches("mosts ")
    );
}
