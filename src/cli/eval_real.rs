//! `mosts eval-real`: mIoU of a model (or the training-free baseline, or "every pixel is the
//! target") on the real held-out photo sets that training never sees (see
//! `mosts::train::realsets`: `fabric3`, `floors3`, `floor-same`).

use std::path::PathBuf;

use anyhow::Context;
use mosts::eval::real::evaluate_real;
use mosts::train::collage::CollageKind;
use mosts::train::realsets::RealValOptions;

use super::eval_textures::PredictorArgs;

/// Arguments of `mosts eval-real`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to evaluate.
    #[command(flatten)]
    pub predictor: PredictorArgs,
    /// Root of the real photos (holds `indoor-floors/` and `fabric-patterns/`).
    #[arg(long, value_name = "DIR", default_value = "../shared/textures")]
    pub root: PathBuf,
    /// Samples per set (default: one per held-out image: 504, 208, 208).
    #[arg(long)]
    pub samples: Option<usize>,
    /// Seed of the evaluation samples (the trainer's real validation uses 7).
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Collage side in pixels.
    #[arg(long, default_value_t = 256)]
    pub size: usize,
    /// Collage masks of every set: perlin, voronoi or mixed (each sample one of the two)
    /// (default: the protocol's, Voronoi for fabric3 and floors3, Perlin for floor-same).
    #[arg(long)]
    pub kind: Option<CollageKind>,
    /// Worker threads (samples in parallel; the result does not depend on it).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Write the report as JSON.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
}

/// Run `mosts eval-real`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let predictor = args.predictor.build()?;
    let opts = RealValOptions {
        size: args.size,
        samples: args.samples,
        seed: args.seed,
        kind: args.kind,
    };
    let t0 = std::time::Instant::now();
    let reports = evaluate_real(&args.root, opts, args.threads, &predictor)
        .with_context(|| format!("evaluating on the real sets of {}", args.root.display()))?;
    let pct = |v: Option<f64>| match v {
        Some(v) => format!("{:.1}", 100.0 * v),
        None => "n/a".into(),
    };
    println!(
        "{}: real held-out sets of {}, seed {}, {} px",
        predictor.name(),
        args.root.display(),
        args.seed,
        args.size
    );
    let mut sets = serde_json::Map::new();
    for r in &reports {
        let per: Vec<String> = r
            .report
            .classes
            .iter()
            .zip(&r.report.per_class)
            .map(|(c, v)| format!("{c} {}", pct(*v)))
            .collect();
        println!(
            "  {:<11} mIoU {:>5} ({} samples; {})",
            r.name,
            pct(r.report.miou),
            r.report.samples,
            per.join(", ")
        );
        sets.insert(
            r.name.to_string(),
            r.report
                .to_json(&predictor.name(), predictor.method(), r.kind, args.seed),
        );
    }
    println!("({:.1} s)", t0.elapsed().as_secs_f64());
    if let Some(path) = &args.json {
        let j = serde_json::json!({
            "model": predictor.name(),
            "method": predictor.method(),
            "seed": args.seed,
            "size": args.size,
            "sets": sets,
        });
        std::fs::write(path, serde_json::to_string_pretty(&j)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
        println!("report: {}", path.display());
    }
    Ok(())
}
