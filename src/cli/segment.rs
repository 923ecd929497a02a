//! `mosts segment`: run the MOSTS network on one query / reference image pair.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mosts::nn::npy::write_npy;
use mosts::nn::{Engine, EngineOptions, GemmChoice, KernelChoice, Precision};

/// Arguments of `mosts segment`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Model file (safetensors with the authors' tensor names). Default: the model embedded in
    /// the binary, when this build has one (`mosts --version` says); otherwise required.
    #[arg(long, value_name = "M.safetensors")]
    pub model: Option<PathBuf>,
    /// Query image (any size; resized bilinearly to the model input).
    #[arg(long, value_name = "Q.png")]
    pub query: PathBuf,
    /// Reference image of the drivable texture (any size).
    #[arg(long, value_name = "R.png")]
    pub reference: PathBuf,
    /// Write the probability map (float32 .npy, shape [input, input], before any resize).
    #[arg(long, value_name = "OUT.npy")]
    pub probabilities: Option<PathBuf>,
    /// Write the query with drivable pixels tinted blue and the rest red (PNG, query size).
    #[arg(long, value_name = "OUT.png")]
    pub overlay: Option<PathBuf>,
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
}

/// The model at `path`, or the embedded default; without either the error says to pass `--model`.
pub(crate) fn load_model(path: Option<&Path>, options: &EngineOptions) -> anyhow::Result<Engine> {
    let engine = mosts::assets::load_engine(path, options);
    match path {
        Some(p) => engine.with_context(|| format!("loading model {}", p.display())),
        // The error names the embedded model, or says that there is none and to pass --model.
        None => Ok(engine?),
    }
}

pub(crate) fn load_rgb8(path: &Path) -> anyhow::Result<(Vec<u8>, usize, usize)> {
    let img = mosts::ingest::rgbd::open_limited(path)
        .map_err(|e| anyhow::anyhow!("reading image {}: {e}", path.display()))?
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok((img.into_raw(), w, h))
}

/// Run `mosts segment`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let options = EngineOptions {
        threads: args.threads,
        kernels: args.kernels,
        gemm: args.gemm,
        max_references: 1,
        precision: args.precision,
    };
    let mut engine = load_model(args.model.as_deref(), &options)?;
    let n = engine.input_size();
    let (q_rgb, qw, qh) = load_rgb8(&args.query)?;
    let (r_rgb, rw, rh) = load_rgb8(&args.reference)?;
    let mut query = vec![0.0; n * n * 3];
    let mut reference = vec![0.0; n * n * 3];
    engine.prepare_rgb8(&q_rgb, qw, qh, &mut query)?;
    engine.prepare_rgb8(&r_rgb, rw, rh, &mut reference)?;
    let prob = engine.forward(&query, &reference)?.to_vec();
    let drivable = prob.iter().filter(|p| **p >= 0.5).count() as f64 / prob.len() as f64;
    println!("drivable fraction (p >= 0.5): {:.3}", drivable);
    if let Some(path) = &args.probabilities {
        write_npy(path, &[n, n], &prob)?;
        println!("probabilities: {}", path.display());
    }
    if let Some(path) = &args.overlay {
        let mut rgb = q_rgb;
        mosts::viz::segment::overlay_rgb8(&mut rgb, qw, qh, &prob, n, 0.5);
        let img =
            image::RgbImage::from_raw(qw as u32, qh as u32, rgb).context("overlay buffer size")?;
        img.save(path)
            .with_context(|| format!("writing overlay {}", path.display()))?;
        println!("overlay: {}", path.display());
    }
    Ok(())
}
