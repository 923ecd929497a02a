//! `mosts eval-das`: drivable-area mIoU over a folder of (masked query, reference, label) triples
//! (layout in `mosts::eval::das`), for the network behind the ground stage, the network alone and
//! the ground plane alone.

use std::path::PathBuf;

use anyhow::Context;
use mosts::eval::das::{evaluate_das_sweep, DasDataset};

use super::eval_textures::PredictorArgs;

/// Arguments of `mosts eval-das`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to evaluate.
    #[command(flatten)]
    pub predictor: PredictorArgs,
    /// The DAS folder: `<scene>/reference.png`, `<scene>/query/*.png`, `<scene>/label/*.png`,
    /// optionally `<scene>/ground/*.png`.
    #[arg(long, value_name = "DIR")]
    pub dataset: PathBuf,
    /// Worker threads (frames in parallel; the result does not depend on it).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Write the report as JSON.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// Also score the pipeline (ground && p >= t) and the network alone (p >= t) at these
    /// thresholds, e.g. 0.3,0.4,0.5,0.6,0.7 (the main scores stay at 0.5). Choose one on a
    /// validation set, not on the set you report. The baseline's map is already thresholded by
    /// its own rule (--baseline-threshold), so its sweep is flat.
    #[arg(long, value_delimiter = ',', value_name = "T,...")]
    pub thresholds: Vec<f32>,
}

/// Run `mosts eval-das`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let ds = DasDataset::open(&args.dataset)
        .with_context(|| format!("opening DAS folder {}", args.dataset.display()))?;
    let predictor = args.predictor.build()?;
    let t0 = std::time::Instant::now();
    let report = evaluate_das_sweep(&ds, &predictor, args.threads, &args.thresholds)?;
    let pct = |v: Option<f64>| match v {
        Some(v) => format!("{:.1}", 100.0 * v),
        None => "n/a".into(),
    };
    println!(
        "{}: {} frames in {} scenes ({:.1} s)",
        predictor.name(),
        report.frames,
        report.scenes,
        t0.elapsed().as_secs_f64()
    );
    for (what, s) in [
        ("pipeline (ground && p >= 0.5)", &report.pipeline),
        ("network alone (p >= 0.5)", &report.network),
        ("ground plane alone", &report.ground),
    ] {
        println!(
            "  {what:<30} mIoU {}  (drivable {}, not drivable {})",
            pct(s.miou),
            pct(s.drivable_iou),
            pct(s.not_drivable_iou)
        );
    }
    if !report.sweep.is_empty() {
        println!("  threshold sweep:");
    }
    for s in &report.sweep {
        println!(
            "    t {:.3}  pipeline mIoU {} (drivable {}, not drivable {})  network alone mIoU {}",
            s.threshold,
            pct(s.pipeline.miou),
            pct(s.pipeline.drivable_iou),
            pct(s.pipeline.not_drivable_iou),
            pct(s.network.miou)
        );
    }
    if let Some(path) = &args.json {
        let j = report.to_json(&predictor.name(), predictor.method());
        std::fs::write(path, serde_json::to_string_pretty(&j)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
        println!("report: {}", path.display());
    }
    Ok(())
}
