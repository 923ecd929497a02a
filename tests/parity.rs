//! Parity with the authors' PyTorch network: `../shared/reference/parity/` (random weights with
//! randomised BatchNorm, a real query/reference pair, the four backbone features, the pooled reference
//! embedding and the probability map, all NCHW float32). Asserts max abs error <= 1e-4 in Siamese and
//! cached modes, for every kernel set this CPU has (scalar, AVX2, AVX-512) with each GEMM backend
//! (faer, the kernels' own), and with two intra-op threads. Skips, saying so, when the shared folder is absent.

use std::path::{Path, PathBuf};

use mosts::kernels::Isa;
use mosts::nn::model::chw_to_hwc;
use mosts::nn::npy::read_npy;
use mosts::nn::{Engine, EngineOptions, GemmChoice, KernelChoice};

const TOL: f32 = 1e-4;

fn shared_dir() -> Option<PathBuf> {
    let candidates = [
        std::env::var_os("MOSTS_SHARED").map(PathBuf::from),
        Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared")),
        Some(PathBuf::from("/work/shared")),
    ];
    candidates
        .into_iter()
        .flatten()
        .find(|p| p.join("reference/parity/meta.json").is_file())
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Max abs errors of one engine configuration on the fixture, by output name.
fn errors(dir: &Path, options: &EngineOptions) -> Vec<(&'static str, f32)> {
    let input = |name: &str| {
        let a = read_npy(&dir.join(name)).expect("fixture input");
        assert_eq!(a.shape, vec![1, 3, 256, 256]);
        chw_to_hwc(&a.data, 3, 256, 256)
    };
    let (query, reference) = (input("query.npy"), input("reference.npy"));
    let mut engine =
        Engine::load_with(&dir.join("mosts_random.safetensors"), options).expect("model loads");
    let expect_prob = read_npy(&dir.join("prob.npy")).expect("prob");
    let expect_ref = read_npy(&dir.join("ref_embed.npy")).expect("ref_embed");

    let prob = engine
        .forward(&query, &reference)
        .expect("siamese")
        .to_vec();
    let got_ref = engine
        .reference_embeddings()
        .next()
        .expect("one ref")
        .to_vec();
    let mut errs = vec![
        ("prob (siamese)", max_abs(&prob, &expect_prob.data)),
        ("ref_embed", max_abs(&got_ref, &expect_ref.data)),
    ];
    for (i, name) in ["feat1", "feat2", "feat3", "feat4"].into_iter().enumerate() {
        let e = read_npy(&dir.join(format!("query_{name}.npy"))).expect("feature");
        let (c, h, w) = (e.shape[1], e.shape[2], e.shape[3]);
        let (got, s) = engine.feature(i);
        assert_eq!((s.c, s.h, s.w), (c, h, w), "{name} shape");
        errs.push((name, max_abs(got, &chw_to_hwc(&e.data, c, h, w))));
    }
    // Cached mode: the reference branch once, then query-only forwards.
    engine.set_reference(&reference).expect("set_reference");
    let cached = engine.forward_query(&query).expect("cached").to_vec();
    errs.push(("prob (cached)", max_abs(&cached, &expect_prob.data)));
    errs
}

#[test]
fn parity_with_authors_network() {
    let Some(shared) = shared_dir() else {
        println!("SKIP parity: no shared/reference/parity folder (set MOSTS_SHARED)");
        return;
    };
    let dir = shared.join("reference/parity");
    let mut failures = Vec::new();
    for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
        let kernels = match isa {
            Isa::Scalar => KernelChoice::Scalar,
            Isa::Avx2 => KernelChoice::Avx2,
            Isa::Avx512 => KernelChoice::Avx512,
        };
        for gemm in [GemmChoice::Faer, GemmChoice::Kernels] {
            let options = EngineOptions {
                kernels,
                gemm,
                ..EngineOptions::default()
            };
            for (name, e) in errors(&dir, &options) {
                println!("parity [{isa} kernels, {gemm:?} gemm] {name}: max abs error {e:.3e}");
                if e > TOL {
                    failures.push(format!("[{isa}, {gemm:?}] {name}: {e} > {TOL}"));
                }
            }
        }
    }
    // Intra-op threads split GEMM and depthwise rows: same result.
    let options = EngineOptions {
        threads: 2,
        ..EngineOptions::default()
    };
    for (name, e) in errors(&dir, &options) {
        println!("parity [auto kernels, 2 threads] {name}: max abs error {e:.3e}");
        if e > TOL {
            failures.push(format!("[2 threads] {name}: {e} > {TOL}"));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
