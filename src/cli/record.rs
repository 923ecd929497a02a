//! `mosts record`: write a recording in the replay format (see `mosts::ingest::replay`). Today the
//! source is the synthetic camera (`--synthetic`), whose recordings also carry the ground truth.

use std::path::PathBuf;

use anyhow::Context;
use mosts::config::Config;
use mosts::ingest::replay::record_synthetic;

/// Arguments of `mosts record`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Record the synthetic camera (ray-cast rooms with ground truth). Required: it is the only
    /// source `record` can read today.
    #[arg(long)]
    pub synthetic: bool,
    /// Number of frames to record.
    #[arg(long, default_value_t = 30)]
    pub frames: u64,
    /// Seed of the room, the motion and the noise (overrides `synthetic.seed` of the config).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output directory (created; an existing recording there is not overwritten).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Image width: 848 (848x480) or 640 (640x480), the D455 depth modes.
    #[arg(long, value_parser = ["848", "640"])]
    pub width: Option<String>,
    /// Camera rate written to the stamps and camera.toml, Hz (overrides `synthetic.fps`).
    #[arg(long)]
    pub fps: Option<f32>,
    /// Configuration file whose `[synthetic]` section sets everything else (default: built-in
    /// defaults, as printed by `mosts config --print-default`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Run `mosts record`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !args.synthetic {
        anyhow::bail!(
            "pass --synthetic: the synthetic camera is the only source `mosts record` can record \
             (frames from a live camera driver arrive through the service's shared-memory input)"
        );
    }
    let mut cfg = match &args.config {
        Some(p) => Config::load(p)?.synthetic,
        None => Config::default().synthetic,
    };
    cfg.frames = args.frames;
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(w) = &args.width {
        cfg.width = w.parse().context("--width")?;
        cfg.height = 480;
    }
    if let Some(f) = args.fps {
        cfg.fps = f;
    }
    let t0 = std::time::Instant::now();
    let n = record_synthetic(&cfg, &args.out)
        .with_context(|| format!("recording into {}", args.out.display()))?;
    println!(
        "recorded {n} synthetic frames ({}x{}, seed {}) into {} in {:.1} s",
        cfg.width,
        cfg.height,
        cfg.seed,
        args.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
