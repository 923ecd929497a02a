//! The baseline residual (`mosts.baseline_residual`): the engine's logits move by exactly
//! `s * (c - mean(c))`, `c` the training-free baseline's similarity map as `mosts eval-*
//! --baseline` computes it; the Siamese and the cached paths agree; an embedding without its
//! image is refused. Seeded random model, no shared data needed.

use mosts::eval::{Baseline, BaselineConfig};
use mosts::nn::model::random_store;
use mosts::nn::weights::ModelMeta;
use mosts::nn::{Engine, EngineOptions, NnError};

const N: usize = 128;

fn meta(residual: Option<f32>) -> ModelMeta {
    ModelMeta {
        input_size: N,
        baseline_residual: residual,
        ..ModelMeta::default()
    }
}

fn engine(residual: Option<f32>, threads: usize) -> Engine {
    let options = EngineOptions {
        threads,
        max_references: 2,
        ..EngineOptions::default()
    };
    Engine::from_store(random_store(&meta(residual), 11), &options).expect("random model")
}

/// Seeded noise of one texture per image (`seed`), or, for `half`, that texture on the left half
/// and a dark smooth ramp on the right: the query's two regions differ in the backbone's space.
fn rgb_with(seed: usize, half: bool) -> Vec<u8> {
    let mut rng = mosts::util::rng::Rng::new(seed as u64);
    let mut v = vec![0u8; N * N * 3];
    for y in 0..N {
        for x in 0..N {
            for c in 0..3 {
                v[(y * N + x) * 3 + c] = if half && x >= N / 2 {
                    ((x + y) / 8 + 10 * c) as u8
                } else {
                    (rng.below(256) as u8) / (1 + (seed as u8 % 3)) + 40 * c as u8
                };
            }
        }
    }
    v
}

fn rgb(seed: usize) -> Vec<u8> {
    rgb_with(seed, false)
}

fn prepared(e: &Engine, rgb: &[u8]) -> Vec<f32> {
    let mut x = vec![0.0; N * N * 3];
    e.prepare_rgb8(rgb, N, N, &mut x).expect("prepare");
    x
}

fn logit(p: f32) -> f64 {
    let p = p as f64;
    (p / (1.0 - p)).ln()
}

#[test]
fn residual_adds_the_centred_baseline_map_to_the_logits() {
    let (q8, r8) = (rgb_with(2, true), rgb(2));
    let scale = 200.0f32;
    let mut plain = engine(None, 1);
    let mut fused = engine(Some(scale), 1);
    let (q, r) = (prepared(&plain, &q8), prepared(&plain, &r8));
    let p0 = plain.forward(&q, &r).expect("plain").to_vec();
    let p1 = fused.forward(&q, &r).expect("fused").to_vec();
    assert_ne!(p0, p1, "the residual changed nothing");

    let mut b = Baseline::from_store(random_store(&meta(None), 11), BaselineConfig::default(), 1)
        .expect("baseline");
    b.set_reference(&r8, N, N).expect("reference");
    let mut c = vec![0.0f32; N * N];
    b.similarity(&q8, N, N, N, N, &mut c).expect("similarity");
    let mean = c.iter().map(|&v| v as f64).sum::<f64>() / c.len() as f64;
    // A random backbone's map is nearly flat (0.983 .. 0.993 here), hence the large scale.
    assert!(
        c.iter().any(|&v| (v as f64 - mean).abs() > 0.002),
        "a flat similarity map tests nothing"
    );
    let mut checked = 0;
    for i in 0..N * N {
        if p0[i].min(p1[i]) < 1e-30 || p0[i].max(p1[i]) > 1.0 - 1e-4 {
            continue; // the logit is not recoverable from a saturated probability
        }
        let got = logit(p1[i]) - logit(p0[i]);
        let want = scale as f64 * (c[i] as f64 - mean);
        assert!((got - want).abs() < 2e-3, "pixel {i}: {got} vs {want}");
        checked += 1;
    }
    assert!(
        checked > N * N / 2,
        "only {checked} pixels were not saturated"
    );
}

#[test]
fn siamese_and_cached_paths_agree_and_embeddings_alone_are_refused() {
    let (q8, r8, s8) = (rgb(1), rgb(2), rgb(3));
    let mut two = engine(Some(5.0), 2);
    let (q, r, s) = (
        prepared(&two, &q8),
        prepared(&two, &r8),
        prepared(&two, &s8),
    );
    let siamese = two.forward(&q, &r).expect("siamese").to_vec();
    let mut one = engine(Some(5.0), 1);
    one.set_reference(&r).expect("set");
    let cached = one.forward_query(&q).expect("cached").to_vec();
    for (a, b) in siamese.iter().zip(&cached) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
    // After the Siamese call the cached path reuses its reference.
    let again = two.forward_query(&q).expect("again").to_vec();
    assert_eq!(siamese, again);
    // Two references: the residual takes the maximum similarity over them, like the head, so
    // two equal references change nothing and a different second one changes the output.
    one.set_references(&[&r, &r]).expect("two equal");
    assert_eq!(one.forward_query(&q).expect("dup"), &cached[..]);
    one.set_references(&[&r, &s]).expect("two");
    let both = one.forward_query(&q).expect("both").to_vec();
    assert!(both.iter().all(|p| p.is_finite()));
    assert_ne!(both, cached);

    let mut e = vec![0.0; 1024];
    one.reference_embedding(&r, &mut e).expect("embedding");
    match one.set_reference_embeddings(&[&e]) {
        Err(NnError::NeedsReferenceImage) => {}
        other => panic!("expected NeedsReferenceImage, got {other:?}"),
    }
    let mut plain = engine(None, 1);
    plain
        .set_reference_embeddings(&[&e])
        .expect("a plain model takes embeddings");
}

#[test]
fn the_command_sets_reads_and_removes_the_scale_and_refuses_bad_values() {
    use std::process::Command;
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/models/mobilenetv2-v0.safetensors");
    let dir = tempfile::tempdir().expect("tempdir");
    let (a, b) = (
        dir.path().join("a.safetensors"),
        dir.path().join("b.safetensors"),
    );
    let mosts = |args: &[&std::ffi::OsStr]| {
        let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
            .arg("baseline-residual")
            .args(args)
            .output()
            .expect("runs");
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (ok, stdout, stderr) = mosts(&[
        src.as_os_str(),
        "--set".as_ref(),
        "12".as_ref(),
        "--out".as_ref(),
        a.as_os_str(),
    ]);
    assert!(
        ok && stdout.contains("mosts.baseline_residual = 12"),
        "{stdout}{stderr}"
    );
    let (ok, stdout, _) = mosts(&[a.as_os_str()]);
    assert!(ok && stdout.contains("= 12"), "{stdout}");
    assert_eq!(
        Engine::load(&a).expect("loads").meta().baseline_residual,
        Some(12.0)
    );
    // Metadata only: every tensor is byte for byte the source's.
    let (x, y) = (
        mosts::nn::checkpoint::read_safetensors(&src).expect("source"),
        mosts::nn::checkpoint::read_safetensors(&a).expect("written"),
    );
    assert_eq!(x.tensors, y.tensors);
    let (ok, _, _) = mosts(&[
        a.as_os_str(),
        "--set".as_ref(),
        "0".as_ref(),
        "--out".as_ref(),
        b.as_os_str(),
    ]);
    assert!(ok);
    let (ok, stdout, _) = mosts(&[b.as_os_str()]);
    assert!(
        ok && stdout.contains("no mosts.baseline_residual"),
        "{stdout}"
    );
    for bad in ["--set=-1", "--set=1001", "--set=NaN"] {
        let (ok, _, stderr) = mosts(&[a.as_os_str(), bad.as_ref()]);
        assert!(
            !ok && stderr.contains("baseline residual"),
            "{bad}: {stderr}"
        );
    }
}
