//! The backbones behind one description:
//! * torchvision MobileNetV2 and EfficientNet-Lite0 (PyPI `efficientnet-lite-pytorch`) with
//!   deterministic hash weights against PyTorch's features (`fixtures/nn/{mobilenetv2,lite0}_hash/`,
//!   made by `fixtures/nn/make_backbone_fixture.py`);
//! * the tensor names and shapes each description reads equal those of the real ImageNet
//!   checkpoints (`fixtures/nn/*_keys.txt`, listed from the PyPI packages' .pth files);
//! * every backbone inside a whole MOSTS model (head widths following the backbone) gives the same
//!   output on the fast path as on the scalar reference kernels.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mosts::nn::backbone::{expected_backbone_tensors, BackboneDesc};
use mosts::nn::features::Features;
use mosts::nn::model::{chw_to_hwc, random_store};
use mosts::nn::npy::read_npy;
use mosts::nn::ops::Ctx;
use mosts::nn::weights::{BackboneKind, FileKind, ModelMeta, RawTensor, WeightStore};
use mosts::nn::{Engine, EngineOptions, GemmChoice, KernelChoice};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/nn")
}

fn fnv1a64(s: &str) -> u64 {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    for b in s.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x100_0000_01B3);
    }
    h
}

/// Uniform [0, 1) floats, the same as `u01` in make_backbone_fixture.py.
fn hash_u01(name: &str, n: usize) -> Vec<f32> {
    let seed = fnv1a64(name);
    (1..=n as u64)
        .map(|i| {
            let mut z = seed.wrapping_add(i.wrapping_mul(0x9E37_79B9_7F4A_7C15));
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            ((z >> 40) as f64 / (1u64 << 24) as f64) as f32
        })
        .collect()
}

/// Same rule as `hash_tensor` in make_backbone_fixture.py.
fn hash_tensor(name: &str, shape: &[usize]) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let u = hash_u01(name, n);
    if name.ends_with("running_var") {
        u.iter().map(|v| 0.5 + v).collect()
    } else if name.ends_with("running_mean") || name.ends_with("bias") {
        u.iter().map(|v| 0.2 * (v - 0.5)).collect()
    } else if shape.len() == 1 {
        u.iter().map(|v| 0.75 + 0.5 * v).collect()
    } else {
        let fan_in: usize = shape[1..].iter().product();
        let scale = (4.5f64 / fan_in as f64).sqrt() as f32;
        u.iter().map(|v| (2.0 * v - 1.0) * scale).collect()
    }
}

#[test]
fn mobilenet_v2_matches_torchvision() {
    check_hash_fixture(
        BackboneKind::MobileNetV2,
        "mobilenetv2_hash",
        [24, 32, 96, 1280],
    );
}

#[test]
fn efficientnet_lite0_matches_its_pytorch_code() {
    check_hash_fixture(
        BackboneKind::EfficientNetLite0,
        "lite0_hash",
        [24, 40, 112, 1280],
    );
}

fn check_hash_fixture(kind: BackboneKind, folder: &str, channels: [usize; 4]) {
    let dir = fixtures().join(folder);
    let mut tensors = BTreeMap::new();
    for (name, shape) in expected_backbone_tensors(kind, "") {
        let data = hash_tensor(&name, &shape);
        tensors.insert(name, RawTensor { shape, data });
    }
    let meta = ModelMeta {
        kind: FileKind::Backbone,
        backbone: kind,
        input_size: 64,
        ..ModelMeta::default()
    };
    let mut ws = WeightStore::from_tensors(tensors, meta, Path::new("<hash>"));
    let desc = BackboneDesc::load(&mut ws, kind, "");
    ws.finish().expect("every tensor used");
    assert_eq!(desc.feature_channels(), channels);
    let x = chw_to_hwc(&hash_u01("input", 3 * 64 * 64), 3, 64, 64);
    for ctx in [
        Ctx::scalar(),
        Ctx {
            kernels: mosts::kernels::best(),
            gemm: GemmChoice::Faer,
            threads: 2,
            par_min_macs: 0,
        },
    ] {
        let mut f = Features::new(desc.clone(), 64);
        f.forward(&ctx, &x).expect("forward");
        for i in 0..4 {
            let want = read_npy(&dir.join(format!("feat{}.npy", i + 1))).expect("fixture");
            let (c, h, w) = (want.shape[1], want.shape[2], want.shape[3]);
            let (got, s) = f.feature(i);
            assert_eq!((s.c, s.h, s.w), (c, h, w));
            let want = chw_to_hwc(&want.data, c, h, w);
            let scale = want.iter().fold(1.0f32, |m, v| m.max(v.abs()));
            let err = got
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            assert!(
                err <= 1e-4 * scale,
                "feature {i}: max abs error {err} (scale {scale})"
            );
        }
    }
}

fn read_keys(file: &str) -> Vec<(String, Vec<usize>)> {
    let text = std::fs::read_to_string(fixtures().join(file)).expect("key list");
    text.lines()
        .filter(|l| !l.is_empty())
        .map(|l| {
            let (name, shape) = l.split_once('\t').expect("name<TAB>shape");
            let dims = shape
                .trim_matches(|c| c == '[' || c == ']')
                .split(',')
                .filter(|s| !s.trim().is_empty())
                .map(|s| s.trim().parse().expect("dim"))
                .collect();
            (name.to_string(), dims)
        })
        .collect()
}

#[test]
fn descriptions_read_exactly_the_imagenet_checkpoints() {
    for (kind, file) in [
        (BackboneKind::MobileNetV2, "mobilenetv2_keys.txt"),
        (
            BackboneKind::EfficientNetLite0,
            "efficientnet_lite0_keys.txt",
        ),
    ] {
        let mut want = read_keys(file);
        let mut got = expected_backbone_tensors(kind, "");
        want.sort();
        got.sort();
        assert_eq!(got, want, "{kind:?}");
    }
}

#[test]
fn every_backbone_in_a_mosts_model_matches_the_scalar_reference() {
    for kind in [
        BackboneKind::MobileNetV3Large,
        BackboneKind::MobileNetV2,
        BackboneKind::EfficientNetLite0,
    ] {
        let meta = ModelMeta {
            backbone: kind,
            input_size: 64,
            ..ModelMeta::default()
        };
        let run = |kernels, gemm| {
            let options = EngineOptions {
                kernels,
                gemm,
                ..EngineOptions::default()
            };
            let mut e = Engine::from_store(random_store(&meta, 21), &options).expect("model");
            let n = e.input_size();
            let q: Vec<f32> = (0..n * n * 3)
                .map(|i| ((i * 7) % 255) as f32 / 255.0)
                .collect();
            let r: Vec<f32> = (0..n * n * 3)
                .map(|i| ((i * 13) % 251) as f32 / 251.0)
                .collect();
            let p = e.forward(&q, &r).expect("forward").to_vec();
            let f4 = e.feature(3).0.to_vec();
            (p, f4)
        };
        let (p_ref, f_ref) = run(KernelChoice::Scalar, GemmChoice::Kernels);
        let (p_fast, f_fast) = run(KernelChoice::Auto, GemmChoice::Faer);
        let scale = f_ref.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        let ef = f_ref
            .iter()
            .zip(&f_fast)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        let ep = p_ref
            .iter()
            .zip(&p_fast)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(
            ef <= 1e-4 * scale,
            "{kind:?} stride-32 feature: {ef} (scale {scale})"
        );
        assert!(ep <= 1e-4, "{kind:?} probability: {ep}");
    }
}
