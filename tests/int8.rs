//! The int8 path end to end: calibration records every convolution int8 runs; an engine built
//! with `Precision::Int8` quantises exactly those, stays close to fp32 (and measurably further off
//! with a wrong calibration, so the comparison can fail); its Siamese and cached paths and its
//! thread counts give the same bits; a model without calibration is refused with the file named;
//! `mosts quantize` writes a file `--precision int8` runs, skipping the real held-out photos; the
//! embedded default model carries a calibration, so `mosts segment --precision int8` and
//! `network.precision = "int8"` work with it.
//! Seeded random EfficientNet-Lite0 model and the committed default model; no shared data.

use std::path::Path;
use std::process::Command;

use mosts::kernels::Int8Dot;
use mosts::nn::calibrate::{Int8Calibration, Recording, INT8_KEY};
use mosts::nn::model::random_store;
use mosts::nn::weights::{BackboneKind, ModelMeta};
use mosts::nn::{Engine, EngineOptions, KernelChoice, NnError, Precision};

const N: usize = 128;

fn meta(int8: Option<Int8Calibration>) -> ModelMeta {
    ModelMeta {
        backbone: BackboneKind::EfficientNetLite0,
        input_size: N,
        mean: [0.485, 0.456, 0.406],
        std: [0.229, 0.224, 0.225],
        int8,
        ..ModelMeta::default()
    }
}

fn engine(int8: Option<Int8Calibration>, precision: Precision, threads: usize) -> Engine {
    engine_on(int8, precision, threads, KernelChoice::Auto)
}

fn engine_on(
    int8: Option<Int8Calibration>,
    precision: Precision,
    threads: usize,
    kernels: KernelChoice,
) -> Engine {
    let options = EngineOptions {
        threads,
        precision,
        max_references: 2,
        kernels,
        ..EngineOptions::default()
    };
    Engine::from_store(random_store(&meta(int8), 5), &options).expect("random model")
}

/// Seeded textured image `seed` in [0, 1] NHWC.
fn image(seed: u64) -> Vec<f32> {
    let mut rng = mosts::util::rng::Rng::new(seed);
    (0..N * N)
        .flat_map(|p| {
            let (x, y) = (p % N, p / N);
            let base = ((x / (4 + seed as usize % 5) + y / 7) % 3) as f32 / 3.0;
            let n = rng.f32() * 0.3;
            [base + n, 0.5 * base + n, 1.0 - base]
        })
        .collect()
}

/// Calibrate the random model's fp32 engine on a few images.
fn calibration() -> Int8Calibration {
    let mut e = engine(None, Precision::Fp32, 1);
    let rec = Recording::start();
    for s in 0..4 {
        e.forward(&image(10 + s), &image(20 + s)).expect("forward");
    }
    Int8Calibration {
        version: 1,
        images: 4,
        ranges: rec.finish(),
    }
}

fn mean_abs_diff(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() as f64)
        .sum::<f64>()
        / a.len() as f64
}

// One test: the calibration table is process-wide, so recordings must not run concurrently.
#[test]
fn int8_engine_follows_fp32_and_its_paths_agree() {
    let cal = calibration();
    // Lite0: 15 expand + 16 project + the final 1x1; head: 2 x 2 embedding 1x1s, the two
    // embeddings' 3x3s, the grouping 1x1, 3 x 2 decoder halves, and the decoder's 128 -> 1
    // output conv, which is recorded but stays fp32 (a dot product). The RGB stem stays fp32.
    assert_eq!(cal.ranges.len(), 46, "{:?}", cal.ranges.keys());
    assert!(cal.ranges.contains_key("encode_texture.TE2.0.weight"));
    assert!(cal
        .ranges
        .contains_key("encode._blocks.3._expand_conv.weight"));
    assert!(cal.ranges.contains_key("decode3.0.weight[skip]"));

    let (q, r) = (image(1), image(2));
    let mut fp = engine(None, Precision::Fp32, 1);
    let p_fp = fp.forward(&q, &r).expect("fp32").to_vec();
    let mut int8 = engine(Some(cal.clone()), Precision::Int8, 1);
    assert_eq!(int8.int8_layers(), 45);
    assert_eq!(int8.precision(), Precision::Int8);
    let p8 = int8.forward(&q, &r).expect("int8").to_vec();
    let d = mean_abs_diff(&p8, &p_fp);
    assert!(p8 != p_fp, "int8 changed nothing");
    assert!(d < 0.02, "int8 is {d} off fp32 on average");

    // A calibration 20x too narrow clips most activations: far further off, so the bound above
    // is a real test.
    let mut narrow = cal.clone();
    for v in narrow.ranges.values_mut() {
        *v = [v[0] / 20.0, v[1] / 20.0];
    }
    let mut bad = engine(Some(narrow), Precision::Int8, 1);
    let d_bad = mean_abs_diff(bad.forward(&q, &r).expect("narrow"), &p_fp);
    eprintln!("int8 vs fp32: mean abs prob diff {d:.5}; narrow calibration {d_bad:.5}");
    assert!(d_bad > 5.0 * d, "narrow calibration {d_bad} vs {d}");

    // The same file in fp32 ignores the calibration.
    let mut fp_cal = engine(Some(cal.clone()), Precision::Fp32, 1);
    assert_eq!(fp_cal.int8_layers(), 0);
    assert_eq!(fp_cal.forward(&q, &r).expect("fp32 with cal"), &p_fp[..]);

    // Cached reference = Siamese, and 2 threads = 1 thread, bit for bit.
    int8.set_reference(&r).expect("reference");
    assert_eq!(int8.forward_query(&q).expect("cached"), &p8[..]);
    let mut two = engine(Some(cal.clone()), Precision::Int8, 2);
    assert_eq!(two.forward(&q, &r).expect("2 threads"), &p8[..]);
    two.set_reference(&r).expect("reference");
    assert_eq!(two.forward_query(&q).expect("2 threads cached"), &p8[..]);

    // The VNNI bodies of the int8 GEMM give the bits of the set without VNNI (same fp32
    // kernels, same exact integer sums), on every set this CPU has.
    for (plain, vnni, dot) in [
        (KernelChoice::Avx2, KernelChoice::Avx2Vnni, Int8Dot::AvxVnni),
        (
            KernelChoice::Avx512,
            KernelChoice::Avx512Vnni,
            Int8Dot::Avx512Vnni,
        ),
    ] {
        if !dot.is_available() {
            eprintln!("{dot:?}: not on this CPU, {} not compared", vnni.name());
            continue;
        }
        let mut a = engine_on(Some(cal.clone()), Precision::Int8, 1, plain);
        let mut b = engine_on(Some(cal.clone()), Precision::Int8, 1, vnni);
        assert_eq!(b.kernels_name(), vnni.name());
        let pa = a.forward(&q, &r).expect("plain").to_vec();
        assert_eq!(b.forward(&q, &r).expect("vnni"), &pa[..], "{}", vnni.name());
    }
}

#[test]
fn int8_without_calibration_is_refused() {
    let options = EngineOptions {
        precision: Precision::Int8,
        ..EngineOptions::default()
    };
    match Engine::from_store(random_store(&meta(None), 5), &options) {
        Err(e @ NnError::NotCalibrated { .. }) => {
            let text = e.to_string();
            assert!(
                text.contains("<random>") && text.contains("mosts quantize"),
                "{text}"
            );
        }
        other => panic!("expected NotCalibrated, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn bad_calibration_metadata_names_the_file_and_key() {
    let p = Path::new("m.safetensors");
    let ok = r#"{"version":1,"images":3,"ranges":{"a.weight":[-1.0,2.0]}}"#;
    assert_eq!(Int8Calibration::parse(p, ok).expect("ok").ranges.len(), 1);
    for bad in [
        "not json",
        r#"{"version":2,"images":3,"ranges":{}}"#,
        r#"{"version":1,"images":3,"ranges":{"a.weight":[2.0,1.0]}}"#,
        r#"{"version":1,"images":3,"ranges":{"a.weight":[1.0]}}"#,
        r#"{"version":1,"images":3,"ranges":{},"extra":1}"#,
    ] {
        let e = Int8Calibration::parse(p, bad).expect_err(bad).to_string();
        assert!(e.contains("m.safetensors") && e.contains(INT8_KEY), "{e}");
    }
}

fn write_png(path: &Path, seed: u8) {
    std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
    let img = image::RgbImage::from_fn(96, 80, |x, y| {
        image::Rgb([(x as u8).wrapping_mul(seed), (y as u8) ^ seed, seed])
    });
    img.save(path).expect("png");
}

fn mosts(args: &[&std::ffi::OsStr]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(args)
        .output()
        .expect("runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

#[test]
fn quantize_cli_writes_a_model_int8_runs_and_skips_held_out_photos() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cal = dir.path().join("photos");
    write_png(&cal.join("fabric-patterns/plaid/a.png"), 3);
    write_png(&cal.join("indoor-floors/wood/train_5.png"), 7);
    // Held out: a whole fabric class and a listed floor photo.
    write_png(&cal.join("fabric-patterns/zebra/b.png"), 11);
    std::fs::create_dir_all(cal.join("indoor-floors/carpet")).expect("mkdir");
    image::RgbImage::from_pixel(64, 64, image::Rgb([9, 9, 9]))
        .save(cal.join("indoor-floors/carpet/validation_1.jpg"))
        .expect("jpg");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/models/default.safetensors");
    let out = dir.path().join("m.int8.safetensors");
    let (ok, text) = mosts(&[
        "quantize".as_ref(),
        "--model".as_ref(),
        model.as_os_str(),
        "--calibration".as_ref(),
        cal.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(ok, "{text}");
    assert!(text.contains("from 2 calibration photos"), "{text}");
    assert!(text.contains("(2 real held-out photos skipped)"), "{text}");
    assert!(text.contains("45 layers run in int8"), "{text}");
    let f = mosts::nn::checkpoint::read_safetensors(&out).expect("written");
    let src = mosts::nn::checkpoint::read_safetensors(&model).expect("source");
    assert!(f.metadata.contains_key(INT8_KEY));
    for (name, t) in &src.tensors {
        assert!(f.tensors[name].data == t.data, "{name} changed");
    }

    let bench = |m: &Path| {
        mosts(&[
            "bench".as_ref(),
            "--model".as_ref(),
            m.as_os_str(),
            "--precision".as_ref(),
            "int8".as_ref(),
            "--iters".as_ref(),
            "1".as_ref(),
        ])
    };
    let (ok, text) = bench(&out);
    assert!(ok && text.contains("int8 (45 int8 layers)"), "{text}");
    let uncalibrated = model.with_file_name("real-soup.safetensors");
    let (ok, text) = bench(&uncalibrated);
    assert!(!ok && text.contains("no int8 calibration"), "{text}");
    // A folder of held-out photos only is an error that says so.
    let held = dir.path().join("held/fabric-patterns/zebra");
    write_png(&held.join("c.png"), 5);
    let (ok, text) = mosts(&[
        "quantize".as_ref(),
        "--model".as_ref(),
        model.as_os_str(),
        "--calibration".as_ref(),
        dir.path().join("held").as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(
        !ok && text.contains("outside the real held-out sets"),
        "{text}"
    );
}

#[test]
fn embedded_default_runs_in_int8_and_the_config_accepts_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The committed synthetic floor (the embedded reference) as query, its own crop as reference.
    let q = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/references/default.png");
    let r = dir.path().join("r.png");
    let img = image::open(&q).expect("reference png").to_rgb8();
    let (w, h) = (img.width(), img.height());
    image::imageops::crop_imm(&img, w / 4, h / 4, w / 2, h / 2)
        .to_image()
        .save(&r)
        .expect("crop");
    let probs = |precision: &str| {
        let out = dir.path().join(format!("{precision}.npy"));
        let (ok, text) = mosts(&[
            "segment".as_ref(),
            "--query".as_ref(),
            q.as_os_str(),
            "--reference".as_ref(),
            r.as_os_str(),
            "--precision".as_ref(),
            precision.as_ref(),
            "--probabilities".as_ref(),
            out.as_os_str(),
        ]);
        assert!(ok, "{text}");
        let bytes = std::fs::read(&out).expect("npy");
        // float32 .npy: the last 256 * 256 * 4 bytes are the map.
        let data = &bytes[bytes.len() - 256 * 256 * 4..];
        data.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect::<Vec<f32>>()
    };
    let (fp, q8) = (probs("fp32"), probs("int8"));
    assert!(fp != q8, "int8 changed nothing");
    let d = mean_abs_diff(&fp, &q8);
    // Decisions at the model's operating threshold (its metadata) that int8 flips.
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/models/default.safetensors");
    let file = mosts::nn::checkpoint::read_safetensors(&model).expect("default model");
    let t: f32 = file
        .metadata
        .get("mosts.drivable_threshold")
        .and_then(|v| v.parse().ok())
        .expect("the default model stores its operating threshold");
    let flips = fp
        .iter()
        .zip(&q8)
        .filter(|(a, b)| (**a >= t) != (**b >= t))
        .count();
    let flipped = flips as f64 / fp.len() as f64;
    let worst = fp
        .iter()
        .zip(&q8)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    // A decision can only flip where fp32 lies within the largest int8 change of the threshold;
    // how many pixels lie there depends on the model, not on int8.
    let near = fp.iter().filter(|a| (**a - t).abs() < worst).count() as f64 / fp.len() as f64;
    eprintln!(
        "embedded default: int8 vs fp32 mean abs prob diff {d:.4}, largest {worst:.3}, \
         decisions flipped {flipped:.4} at t {t} ({near:.3} of the pixels within reach)"
    );
    // Measured on this image (the floor texture itself, its own crop as reference): v7 at its 0.7
    // 0.032 mean, 0.26 largest, 5.4 % of the decisions flipped (65 % of the pixels within reach;
    // its map is less saturated here than on robot views); v6 at its 0.7 0.038, 0.24, 6.1 %; v5
    // at its 0.1 0.017, 0.22, 0.09 %; v4 at its 0.2 0.018 and 0.18 %. The accuracy of int8 (v7:
    // within 1.2 mIoU of fp32 per draw of the real held-out sets, within 0.1 in every DAS
    // pipeline, up to 2.5 lower on the synthetic rooms' network-alone maps) is measured in the
    // model card, not here.
    assert!(d < 0.05, "embedded default: int8 {d} off fp32 on average");
    assert!(
        worst < 0.35,
        "embedded default: int8 moves a probability by {worst}"
    );
    assert!(
        flipped < 0.1 && flipped <= near,
        "int8 flips {flipped} of the decisions ({near} within reach)"
    );

    let cfg = dir.path().join("mosts.toml");
    std::fs::write(&cfg, "[network]\nprecision = \"int8\"\n").expect("config");
    let (ok, text) = mosts(&["config".as_ref(), "--check".as_ref(), cfg.as_os_str()]);
    assert!(ok, "{text}");
    std::fs::write(&cfg, "[network]\nprecision = \"int4\"\n").expect("config");
    let (ok, text) = mosts(&["config".as_ref(), "--check".as_ref(), cfg.as_os_str()]);
    assert!(!ok && text.contains("precision"), "{text}");
}
