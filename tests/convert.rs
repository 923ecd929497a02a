//! Checkpoint reading and `mosts convert`, against fixtures made by PyTorch
//! (`fixtures/checkpoints/make_fixtures.py`), the registry backbones when they have been fetched
//! (`deploy/fetch-backbones.sh`), and the MOSTS key layout from `../shared/reference/`.
//!
//! Malformed input: every truncation and many corruptions of each fixture, plus a proptest over
//! random byte flips, must give an error or a value, never a panic.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use mosts::nn::checkpoint::{
    convert_checkpoint, detect, read_checkpoint, read_checkpoint_bytes, read_safetensors, Backbone,
    CheckpointError, ConvertOptions, DType, Kind, ModelMeta, Tensor,
};
use proptest::prelude::*;
use serde_json::Value as Json;

const GOOD: &[&str] = &[
    "tiny_zip.pth",
    "tiny_zip_p4.pth",
    "tiny_legacy.pth",
    "nested_zip.pth",
    "nested_legacy.pth",
];

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/checkpoints")
}

fn fixture(name: &str) -> PathBuf {
    fixtures().join(name)
}

fn fixture_bytes(name: &str) -> Vec<u8> {
    std::fs::read(fixture(name)).expect("fixture present")
}

fn expected() -> Json {
    let text = std::fs::read_to_string(fixture("expected.json")).expect("expected.json");
    serde_json::from_str(&text).expect("valid JSON")
}

/// `$MOSTS_SHARED`, else `<crate>/../shared`, else `/work/shared`.
fn shared_dir() -> Option<PathBuf> {
    let candidates = [
        std::env::var_os("MOSTS_SHARED").map(PathBuf::from),
        Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared")),
        Some(PathBuf::from("/work/shared")),
    ];
    candidates
        .into_iter()
        .flatten()
        .find(|p| p.join("reference").is_dir())
}

fn dtype_of(name: &str) -> DType {
    match name {
        "float32" => DType::F32,
        "float64" => DType::F64,
        "float16" => DType::F16,
        "bfloat16" => DType::BF16,
        "int64" => DType::I64,
        "int32" => DType::I32,
        "bool" => DType::Bool,
        other => panic!("dtype {other} not in the fixtures"),
    }
}

/// Compare a tensor with its expected.json entry exactly.
fn check_tensor(file: &str, name: &str, t: &Tensor, e: &Json) {
    let what = format!("{file}: {name}");
    assert_eq!(
        t.dtype,
        dtype_of(e["dtype"].as_str().expect("dtype")),
        "{what}"
    );
    let shape: Vec<usize> = e["shape"]
        .as_array()
        .expect("shape")
        .iter()
        .map(|d| d.as_u64().expect("dim") as usize)
        .collect();
    assert_eq!(t.shape, shape, "{what}");
    let values = e["values"].as_array().expect("values");
    assert_eq!(t.numel(), values.len(), "{what}");
    assert_eq!(t.data.len(), t.numel() * t.dtype.size(), "{what}");
    match t.dtype {
        DType::F64 => {
            for (c, v) in t.data.chunks_exact(8).zip(values) {
                let got = f64::from_le_bytes(c.try_into().expect("8 bytes"));
                assert_eq!(got, v.as_f64().expect("float"), "{what}");
            }
        }
        d if d.is_float() => {
            let got = t.to_f32().expect("floats");
            for (g, v) in got.iter().zip(values) {
                assert_eq!(*g, v.as_f64().expect("float") as f32, "{what}");
            }
        }
        _ => {
            let got = t.to_i64().expect("integers");
            let want: Vec<i64> = values.iter().map(|v| v.as_i64().expect("int")).collect();
            assert_eq!(got, want, "{what}");
        }
    }
}

#[test]
fn fixtures_match_torch_load() {
    let exp = expected();
    for file in GOOD {
        let sd = read_checkpoint(&fixture(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        let e = exp["files"][*file]
            .as_object()
            .expect("file in expected.json");
        let want: Vec<&str> = e.keys().map(String::as_str).collect();
        let mut got = sd.names();
        let mut want_sorted = want.clone();
        got.sort_unstable();
        want_sorted.sort_unstable();
        assert_eq!(got, want_sorted, "{file}: names");
        for (name, t) in &sd.tensors {
            check_tensor(file, name, t, &e[name]);
        }
    }
}

#[test]
fn zip_legacy_and_protocol_4_agree_and_keep_order() {
    let a = read_checkpoint(&fixture("tiny_zip.pth")).expect("zip");
    let b = read_checkpoint(&fixture("tiny_legacy.pth")).expect("legacy");
    let c = read_checkpoint(&fixture("tiny_zip_p4.pth")).expect("zip protocol 4");
    assert_eq!(a, b);
    assert_eq!(a, c);
    assert_eq!(a.names()[..3], ["conv.weight", "conv.bias", "bn.weight"]);
    // Views of one shared storage: rows 2..4 of `shared.full`, and its transpose.
    let full = a.get("shared.full").and_then(Tensor::to_f32).expect("full");
    let rows = a.get("shared.rows").and_then(Tensor::to_f32).expect("rows");
    assert_eq!(rows, full[10..20]);
    let tr = a.get("view.transposed").expect("transposed");
    assert_eq!(tr.shape, vec![5, 6]);
    let trv = tr.to_f32().expect("floats");
    assert_eq!(trv[6], full[1]);
    assert_eq!(
        a.get("bn.num_batches_tracked").and_then(Tensor::to_i64),
        Some(vec![123_456_789_012])
    );
}

#[test]
fn nested_checkpoint_and_module_prefix() {
    for file in ["nested_zip.pth", "nested_legacy.pth"] {
        let sd = read_checkpoint(&fixture(file)).expect("nested");
        assert_eq!(sd.found_under, vec!["state_dict".to_string()], "{file}");
        assert!(sd.stripped_module_prefix, "{file}");
        assert_eq!(
            sd.names(),
            ["fc.weight", "fc.bias", "bn.num_batches_tracked"],
            "{file}"
        );
    }
}

#[test]
fn no_state_dict_lists_top_level_keys() {
    match read_checkpoint(&fixture("no_state_dict.pth")) {
        Err(CheckpointError::NoStateDict { keys, .. }) => {
            assert!(keys.iter().any(|k| k.contains("epoch")), "{keys:?}");
            assert!(keys.iter().any(|k| k.contains("losses")), "{keys:?}");
        }
        other => panic!("expected NoStateDict, got {other:?}"),
    }
}

#[test]
fn malicious_pickles_are_refused_by_name() {
    let cases = [
        ("malicious_reduce.pth", "system"),
        ("malicious_legacy.pth", "system"),
        ("malicious_eval.pth", "builtins.eval"),
        (
            "malicious_load_from_bytes.pth",
            "torch.storage._load_from_bytes",
        ),
    ];
    let marker = Path::new("/tmp/mosts_pwned");
    let before = marker.exists();
    for (file, what) in cases {
        match read_checkpoint(&fixture(file)) {
            Err(e @ CheckpointError::Forbidden { .. }) => {
                let msg = e.to_string();
                assert!(msg.contains(what) && msg.contains(file), "{file}: {msg}");
            }
            other => panic!("{file}: expected a refusal, got {other:?}"),
        }
    }
    assert_eq!(marker.exists(), before, "nothing may be executed");
}

#[test]
fn every_truncation_is_an_error() {
    for file in GOOD {
        let bytes = fixture_bytes(file);
        for n in 0..bytes.len() {
            assert!(
                read_checkpoint_bytes(&bytes[..n], file).is_err(),
                "{file} truncated to {n} bytes was accepted"
            );
        }
    }
}

#[test]
fn corruption_at_every_offset_never_panics() {
    for file in GOOD {
        let bytes = fixture_bytes(file);
        let mut buf = bytes.clone();
        for i in 0..bytes.len() {
            for v in [0x00, 0xff, bytes[i] ^ 0x80, bytes[i].wrapping_add(1)] {
                buf[i] = v;
                let _ = read_checkpoint_bytes(&buf, file);
            }
            buf[i] = bytes[i];
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]
    #[test]
    fn random_byte_flips_never_panic(file in 0..GOOD.len(), flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..16)) {
        let mut bytes = fixture_bytes(GOOD[file]);
        for (i, x) in flips {
            let i = i.index(bytes.len());
            bytes[i] ^= x;
        }
        let _ = read_checkpoint_bytes(&bytes, GOOD[file]);
    }
}

#[test]
fn convert_command_writes_metadata_and_dtypes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("tiny.safetensors");
    let status = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .arg("convert")
        .arg(fixture("tiny_legacy.pth"))
        .arg(&out)
        .args([
            "--backbone",
            "mobilenetv2",
            "--kind",
            "backbone",
            "--input-size",
            "224",
        ])
        .args(["--mean", "0.485,0.456,0.406", "--std", "0.229,0.224,0.225"])
        .output()
        .expect("run mosts");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let stdout = String::from_utf8_lossy(&status.stdout);
    assert!(
        stdout.contains("17 tensors")
            && stdout.contains("kind backbone")
            && stdout.contains("backbone mobilenetv2"),
        "{stdout}"
    );
    let f = read_safetensors(&out).expect("read back");
    let meta = ModelMeta::from_map(&f.metadata).expect("mosts metadata");
    assert_eq!(
        (meta.kind, meta.backbone, meta.input_size),
        (Kind::Backbone, Backbone::MobileNetV2, 224)
    );
    assert_eq!(meta.mean, Some([0.485, 0.456, 0.406]));
    assert_eq!(meta.source, "tiny_legacy.pth");
    assert_eq!(f.tensors["half.weight"].dtype, DType::F32);
    assert_eq!(f.tensors["bn.running_var"].dtype, DType::F32);
    assert_eq!(f.tensors["bn.num_batches_tracked"].dtype, DType::I64);
    assert_eq!(
        f.tensors["bn.num_batches_tracked"].shape,
        Vec::<usize>::new()
    );
    assert_eq!(f.tensors["ids"].dtype, DType::I32);
    let sd = read_checkpoint(&fixture("tiny_legacy.pth")).expect("read");
    for (name, t) in &sd.tensors {
        assert_eq!(f.tensors[name].to_f32(), t.to_f32(), "{name}");
    }

    // --keep-f16, and no mean/std = no normalisation keys.
    let out2 = dir.path().join("tiny16.safetensors");
    let opts = ConvertOptions {
        backbone: Some(Backbone::MobileNetV2),
        kind: Some(Kind::Model),
        keep_half: true,
        ..ConvertOptions::default()
    };
    convert_checkpoint(&fixture("tiny_zip.pth"), &out2, &opts).expect("convert");
    let f2 = read_safetensors(&out2).expect("read back");
    assert_eq!(f2.tensors["half.weight"].dtype, DType::F16);
    assert_eq!(f2.tensors["bf16.weight"].dtype, DType::BF16);
    assert!(!f2.metadata.contains_key("mosts.mean") && !f2.metadata.contains_key("mosts.std"));
    assert_eq!(f2.metadata["mosts.kind"], "model");
}

#[test]
fn convert_command_errors_are_clear() {
    let dir = tempfile::tempdir().expect("temp dir");
    let run = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_mosts"))
            .arg("convert")
            .args(args)
            .output()
            .expect("run mosts");
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let out = dir.path().join("x.safetensors");
    let out = out.to_str().expect("utf-8 path");
    // Names that say nothing about the backbone.
    let (ok, err) = run(&[fixture("tiny_zip.pth").to_str().expect("path"), out]);
    assert!(!ok && err.contains("--kind"), "{err}");
    let (ok, err) = run(&[
        fixture("malicious_reduce.pth").to_str().expect("path"),
        out,
        "--kind",
        "model",
        "--backbone",
        "mobilenetv2",
    ]);
    assert!(
        !ok && err.contains("refusing") && err.contains("system"),
        "{err}"
    );
    let (ok, err) = run(&[
        fixture("tiny_zip.pth").to_str().expect("path"),
        out,
        "--backbone",
        "resnet50",
    ]);
    assert!(!ok && err.contains("resnet50"), "{err}");
    let (ok, err) = run(&[
        "/nonexistent/x.pth",
        out,
        "--kind",
        "model",
        "--backbone",
        "mobilenetv2",
    ]);
    assert!(!ok && err.contains("/nonexistent/x.pth"), "{err}");
    assert!(!Path::new(out).exists());
}

/// The registry backbones, when `deploy/fetch-backbones.sh` has fetched them.
#[test]
fn registry_backbones_match_torch_digests() {
    let dir = std::env::var_os("MOSTS_BACKBONES")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/backbones"));
    let text = std::fs::read_to_string(fixture("backbones_expected.json")).expect("digests");
    let digests: Json = serde_json::from_str(&text).expect("JSON");
    let cases = [
        ("mobilenet_v2-b0353104.pth", Backbone::MobileNetV2, 314),
        (
            "efficientnet-lite0-57934424.pth",
            Backbone::EfficientNetLite0,
            296,
        ),
    ];
    for (file, backbone, count) in cases {
        let path = dir.join("pth").join(file);
        if !path.exists() {
            eprintln!(
                "skipping {file}: not under {} (run deploy/fetch-backbones.sh)",
                dir.display()
            );
            continue;
        }
        let sd = read_checkpoint(&path).expect("registry backbone");
        assert_eq!(sd.tensors.len(), count, "{file}");
        assert_eq!(
            detect(sd.names()),
            (Some(Kind::Backbone), Some(backbone)),
            "{file}"
        );
        let rows = digests["files"][file].as_array().expect("digest rows");
        assert_eq!(rows.len(), count);
        for (row, (name, t)) in rows.iter().zip(&sd.tensors) {
            assert_eq!(row[0].as_str(), Some(name.as_str()), "{file}: order");
            let shape: Vec<usize> = row[2]
                .as_array()
                .expect("shape")
                .iter()
                .map(|d| d.as_u64().expect("dim") as usize)
                .collect();
            assert_eq!(t.shape, shape, "{file}: {name}");
            let v: Vec<f64> = t
                .to_f32()
                .expect("values")
                .iter()
                .map(|&x| f64::from(x))
                .collect();
            let (sum, abs): (f64, f64) = (v.iter().sum(), v.iter().map(|x| x.abs()).sum());
            // Sums in another order: relative 1e-9 is far above f64 rounding, far below any error.
            let tol = 1e-9 * (abs + 1.0);
            assert!(
                (sum - row[3].as_f64().expect("sum")).abs() <= tol,
                "{file}: {name} sum {sum}"
            );
            assert!(
                (abs - row[4].as_f64().expect("abs")).abs() <= tol,
                "{file}: {name} |sum| {abs}"
            );
            // f32 values: exact once the JSON number is rounded back to f32.
            let first = v.first().copied().unwrap_or(0.0) as f32;
            let last = v.last().copied().unwrap_or(0.0) as f32;
            assert_eq!(
                first,
                row[5].as_f64().expect("first") as f32,
                "{file}: {name}"
            );
            assert_eq!(
                last,
                row[6].as_f64().expect("last") as f32,
                "{file}: {name}"
            );
        }
        // and the conversion of it
        let out = tempfile::tempdir().expect("temp dir");
        let target = out.path().join("b.safetensors");
        let summary =
            convert_checkpoint(&path, &target, &ConvertOptions::default()).expect("convert");
        assert_eq!(
            (summary.meta.kind, summary.meta.backbone, summary.tensors),
            (Kind::Backbone, backbone, count)
        );
    }
}

/// The authors' MOSTS layout: the shared parity weights are in it; its names detect as a
/// MOSTS model. When torch is importable, the weights are also saved as .pth in both formats by
/// PyTorch and read back here, bit for bit.
#[test]
fn mosts_layout_round_trip() {
    let Some(shared) = shared_dir() else {
        eprintln!("skipping: no shared/ folder (set MOSTS_SHARED)");
        return;
    };
    let keys_path = shared.join("reference/mosts_state_dict_keys.txt");
    let st_path = shared.join("reference/parity/mosts_random.safetensors");
    let keys = std::fs::read_to_string(&keys_path).expect("key list");
    let keys: Vec<(&str, &str, &str)> = keys
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let mut p = l.split('\t');
            (
                p.next().unwrap_or(""),
                p.next().unwrap_or(""),
                p.next().unwrap_or(""),
            )
        })
        .collect();
    assert_eq!(keys.len(), 378);
    assert_eq!(
        detect(keys.iter().map(|k| k.0)),
        (Some(Kind::Model), Some(Backbone::MobileNetV3Large))
    );
    let reference = read_safetensors(&st_path).expect("parity weights");
    for (name, dtype, shape) in &keys {
        let t = &reference.tensors[*name];
        assert_eq!(t.dtype.name(), *dtype, "{name}");
        assert_eq!(format!("{:?}", t.shape), *shape, "{name}");
    }

    let torch_ok = Command::new("python3")
        .args(["-c", "import torch"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !torch_ok {
        eprintln!("skipping the .pth part: python3 with torch is not available");
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let status = Command::new("python3")
        .arg(fixture("mosts_pth_from_safetensors.py"))
        .args([&st_path, &keys_path, dir.path()])
        .status()
        .expect("run python3");
    assert!(status.success());
    for file in ["mosts_zip.pth", "mosts_legacy.pth"] {
        let out = dir.path().join(format!("{file}.safetensors"));
        let summary = convert_checkpoint(&dir.path().join(file), &out, &ConvertOptions::default())
            .expect("convert");
        assert_eq!(
            (summary.meta.kind, summary.meta.backbone, summary.tensors),
            (Kind::Model, Backbone::MobileNetV3Large, 378)
        );
        assert_eq!(summary.parameters, 6_597_297, "{file}");
        let sd = read_checkpoint(&dir.path().join(file)).expect("read");
        let names: Vec<&str> = keys.iter().map(|k| k.0).collect();
        assert_eq!(sd.names(), names, "{file}: order");
        let converted = read_safetensors(&out).expect("read back");
        let a: BTreeMap<&String, &Tensor> = converted.tensors.iter().collect();
        let b: BTreeMap<&String, &Tensor> = reference.tensors.iter().collect();
        assert!(a == b, "{file}: tensors differ from the parity weights");
    }
}
