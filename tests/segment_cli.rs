//! `mosts segment` end to end on the parity fixture's PNG pair: the written `.npy` is float32
//! [256, 256] and matches the authors' probability map (the PNGs are the exact 8-bit inputs), and
//! the overlay PNG has the query's size. `mosts bench --json` prints the documented keys. Skips
//! when the shared folder is absent.

use std::path::PathBuf;
use std::process::Command;

use mosts::nn::npy::read_npy;

fn parity_dir() -> Option<PathBuf> {
    [
        std::env::var_os("MOSTS_SHARED").map(PathBuf::from),
        Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared")),
        Some(PathBuf::from("/work/shared")),
    ]
    .into_iter()
    .flatten()
    .map(|p| p.join("reference/parity"))
    .find(|p| p.join("meta.json").is_file())
}

#[test]
fn segment_writes_probabilities_and_overlay() {
    let Some(dir) = parity_dir() else {
        println!("SKIP segment_cli: no shared/reference/parity folder");
        return;
    };
    let tmp = tempfile::tempdir().expect("tempdir");
    let npy = tmp.path().join("p.npy");
    let png = tmp.path().join("o.png");
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["segment", "--model"])
        .arg(dir.join("mosts_random.safetensors"))
        .arg("--query")
        .arg(dir.join("query.png"))
        .arg("--reference")
        .arg(dir.join("reference.png"))
        .arg("--probabilities")
        .arg(&npy)
        .arg("--overlay")
        .arg(&png)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got = read_npy(&npy).expect("npy");
    assert_eq!(got.shape, vec![256, 256]);
    let want = read_npy(&dir.join("prob.npy")).expect("prob");
    let err = got
        .data
        .iter()
        .zip(&want.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(err <= 1e-4, "max abs error {err}");
    let img = image::open(&png).expect("overlay png");
    assert_eq!((img.width(), img.height()), (256, 256));

    let model = dir.join("mosts_random.safetensors");
    let j = bench_json(&model, "2", None);
    for k in ["siamese", "query_only", "backbone"] {
        assert!(
            j[k]["median_ms"].as_f64().is_some() && j[k]["p90_ms"].as_f64().is_some(),
            "{j}"
        );
    }
    assert!(j["kernels"].is_string() && j["threads"] == 1, "{j}");

    // `--kernels auto` (the default) follows MOSTS_KERNELS, as the README says.
    let j = bench_json(&model, "1", Some("scalar"));
    assert_eq!(j["kernels"], "scalar", "{j}");
}

/// `mosts bench --iters N --json --model M` (with MOSTS_KERNELS set when given), parsed.
fn bench_json(
    model: &std::path::Path,
    iters: &str,
    kernels_env: Option<&str>,
) -> serde_json::Value {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_mosts"));
    if let Some(k) = kernels_env {
        cmd.env("MOSTS_KERNELS", k);
    }
    let out = cmd
        .args(["bench", "--iters", iters, "--json", "--model"])
        .arg(model)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json")
}
