//! `mosts quantize`: post-training int8 calibration of a model file. Runs the fp32 engine over
//! calibration photos (each the query, its central half the reference, so both branches and the
//! head see real inputs), records the input range of every 1x1 convolution int8 runs, and writes
//! a copy of the model whose metadata carries them (`mosts.int8`; every tensor byte for byte).
//! The real held-out photos are never used (`realsets::is_real_holdout`). `--precision int8` then
//! quantises those layers at load: weights per output channel after BatchNorm folding, inputs with
//! the calibrated ranges.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mosts::nn::calibrate::{Int8Calibration, Recording, INT8_KEY};
use mosts::nn::{EngineOptions, Precision};
use mosts::train::realsets::is_real_holdout;

/// Arguments of `mosts quantize`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The fp32 model file to calibrate.
    #[arg(long, value_name = "M.safetensors")]
    pub model: PathBuf,
    /// Folder of calibration photos (searched recursively for .jpg, .jpeg, .png), e.g.
    /// ../shared/textures: its real held-out photos are skipped.
    #[arg(long, value_name = "DIR")]
    pub calibration: PathBuf,
    /// Output model file (the input's tensors plus the calibration in its metadata).
    #[arg(long, value_name = "M.int8.safetensors")]
    pub out: PathBuf,
    /// Calibration photos used, evenly spaced over the sorted list.
    #[arg(long, default_value_t = 300)]
    pub images: usize,
    /// Intra-op threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

fn collect_images(dir: &Path, out: &mut Vec<PathBuf>) -> anyhow::Result<()> {
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("reading folder {}", dir.display()))?;
    for e in entries {
        let path = e
            .with_context(|| format!("reading folder {}", dir.display()))?
            .path();
        if path.is_dir() {
            collect_images(&path, out)?;
        } else if path
            .extension()
            .and_then(|x| x.to_str())
            .is_some_and(|x| matches!(x.to_ascii_lowercase().as_str(), "jpg" | "jpeg" | "png"))
        {
            out.push(path);
        }
    }
    Ok(())
}

/// The calibration photos under `dir` minus the real held-out ones, sorted, then `n` evenly
/// spaced; and how many held-out photos were skipped.
fn calibration_images(dir: &Path, n: usize) -> anyhow::Result<(Vec<PathBuf>, usize)> {
    let mut all = Vec::new();
    collect_images(dir, &mut all)?;
    all.sort();
    let total = all.len();
    all.retain(|p| {
        let real = std::fs::canonicalize(p).unwrap_or_else(|_| p.clone());
        !is_real_holdout(&real) && !is_real_holdout(p)
    });
    let skipped = total - all.len();
    anyhow::ensure!(
        !all.is_empty(),
        "no calibration photos (.jpg, .jpeg, .png) under {} outside the real held-out sets",
        dir.display()
    );
    if all.len() > n {
        let len = all.len();
        all = (0..n).map(|i| all[i * len / n].clone()).collect();
    }
    Ok((all, skipped))
}

/// The central half (each side) of an image.
fn central_half(rgb: &[u8], w: usize, h: usize) -> (Vec<u8>, usize, usize) {
    let (cw, ch) = ((w / 2).max(1), (h / 2).max(1));
    let (x0, y0) = ((w - cw) / 2, (h - ch) / 2);
    let mut out = Vec::with_capacity(cw * ch * 3);
    for y in y0..y0 + ch {
        out.extend_from_slice(&rgb[(y * w + x0) * 3..(y * w + x0 + cw) * 3]);
    }
    (out, cw, ch)
}

/// Run `mosts quantize`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.images >= 1, "--images must be at least 1");
    let (images, skipped) = calibration_images(&args.calibration, args.images)?;
    let options = EngineOptions {
        threads: args.threads,
        max_references: 1,
        ..EngineOptions::default()
    };
    let mut engine = super::segment::load_model(Some(&args.model), &options)?;
    let n = engine.input_size();
    let (mut query, mut reference) = (vec![0.0; n * n * 3], vec![0.0; n * n * 3]);
    let t0 = std::time::Instant::now();
    let recording = Recording::start();
    let mut used = 0;
    for path in &images {
        let (rgb, w, h) = match super::segment::load_rgb8(path) {
            Ok(img) => img,
            Err(e) => {
                log::warn!("skipping calibration photo: {e:#}");
                continue;
            }
        };
        let (crop, cw, chh) = central_half(&rgb, w, h);
        engine.prepare_rgb8(&rgb, w, h, &mut query)?;
        engine.prepare_rgb8(&crop, cw, chh, &mut reference)?;
        engine
            .forward(&query, &reference)
            .with_context(|| format!("running the fp32 model on {}", path.display()))?;
        used += 1;
    }
    let ranges = recording.finish();
    anyhow::ensure!(used > 0, "no calibration photo could be read");
    let cal = Int8Calibration {
        version: 1,
        images: used,
        ranges,
    };
    super::threshold::rewrite_metadata(
        &args.model,
        Some(args.out.clone()),
        INT8_KEY,
        Some(&cal.to_json()),
    )?;
    // Load it back in int8: the ranges parse and every calibrated layer quantises.
    let int8 = mosts::nn::Engine::load_with(
        &args.out,
        &EngineOptions {
            precision: Precision::Int8,
            ..options
        },
    )
    .with_context(|| format!("loading {} in int8", args.out.display()))?;
    println!(
        "{}: {} layer ranges from {used} calibration photos of {} ({skipped} real held-out photos skipped) in {:.1} s; {} layers run in int8 with --precision int8",
        args.out.display(),
        cal.ranges.len(),
        args.calibration.display(),
        t0.elapsed().as_secs_f64(),
        int8.int8_layers()
    );
    Ok(())
}
