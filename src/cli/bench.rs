//! `mosts bench`: latency of the Siamese forward, the cached (query-only) forward and the backbone
//! alone, after warm-up, on a fixed synthetic input pair.

use std::path::PathBuf;
use std::time::Instant;

use mosts::nn::{EngineOptions, GemmChoice, KernelChoice, Precision};
use mosts::util::rng::Rng;

/// Arguments of `mosts bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Model file (safetensors with the authors' tensor names). Default: the model embedded in
    /// the binary, when this build has one (`mosts --version` says); otherwise required.
    #[arg(long, value_name = "M.safetensors")]
    pub model: Option<PathBuf>,
    /// Intra-op threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Kernel set: auto, avx512-vnni, avx512, avx2-vnni, avx2 or scalar.
    #[arg(long, default_value = "auto")]
    pub kernels: KernelChoice,
    /// GEMM backend of the 1x1 and dense convolutions: faer or kernels.
    #[arg(long, default_value = "kernels")]
    pub gemm: GemmChoice,
    /// Layer arithmetic: fp32, or int8 (needs a model file made by `mosts quantize`).
    #[arg(long, default_value = "fp32")]
    pub precision: Precision,
    /// Timed iterations per mode (after as many warm-up runs as a tenth of that, at least 3).
    #[arg(long, default_value_t = 50)]
    pub iters: usize,
    /// Print one JSON object on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

fn time(
    iters: usize,
    mut f: impl FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<(f64, f64, f64)> {
    for _ in 0..(iters / 10).max(3) {
        f()?;
    }
    let mut ms = Vec::with_capacity(iters);
    for _ in 0..iters {
        let t = Instant::now();
        f()?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    Ok((percentile(&ms, 0.5), percentile(&ms, 0.9), ms[0]))
}

/// Run `mosts bench`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.iters >= 1, "--iters must be at least 1");
    let options = EngineOptions {
        threads: args.threads,
        kernels: args.kernels,
        gemm: args.gemm,
        max_references: 1,
        precision: args.precision,
    };
    let mut engine = super::segment::load_model(args.model.as_deref(), &options)?;
    let n = engine.input_size();
    let mut rng = Rng::new(1);
    let query: Vec<f32> = (0..n * n * 3).map(|_| rng.f32()).collect();
    let reference: Vec<f32> = (0..n * n * 3).map(|_| rng.f32()).collect();
    let siamese = time(args.iters, || {
        engine.forward(&query, &reference)?;
        Ok(())
    })?;
    engine.set_reference(&reference)?;
    let query_only = time(args.iters, || {
        engine.forward_query(&query)?;
        Ok(())
    })?;
    let backbone = time(args.iters, || {
        engine.forward_backbone(&query)?;
        Ok(())
    })?;
    let kernels = engine.kernels_name();
    if args.json {
        let j = |(m, p, lo): (f64, f64, f64)| serde_json::json!({"median_ms": m, "p90_ms": p, "min_ms": lo});
        let out = serde_json::json!({
            "siamese": j(siamese),
            "query_only": j(query_only),
            "backbone": j(backbone),
            "kernels": kernels,
            "gemm": format!("{:?}", args.gemm).to_lowercase(),
            "threads": args.threads,
            "precision": args.precision.name(),
            "int8_layers": engine.int8_layers(),
            "denormals": mosts::util::fpu::mode_name(),
        });
        println!("{out}");
    } else {
        println!(
            "kernels {kernels}, {} ({} int8 layers), threads {}, {} iterations, {}",
            args.precision.name(),
            engine.int8_layers(),
            args.threads,
            args.iters,
            mosts::util::fpu::mode_name()
        );
        for (name, (m, p, lo)) in [
            ("siamese", siamese),
            ("query_only", query_only),
            ("backbone", backbone),
        ] {
            println!("{name:>11}: median {m:8.2} ms  p90 {p:8.2} ms  min {lo:8.2} ms");
        }
    }
    Ok(())
}
