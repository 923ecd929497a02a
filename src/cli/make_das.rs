//! `mosts make-das --synthetic`: write a DAS folder (layout in `mosts::eval::das`) from the
//! synthetic camera: masked queries from the ground stage, the floor texture as reference, the
//! drivable label from the per-pixel truth (see `mosts::eval::synthetic_das`).

use std::path::PathBuf;

use anyhow::Context;
use mosts::config::Config;
use mosts::eval::synthetic_das::{make_synthetic_das, SyntheticDasOptions};

/// Arguments of `mosts make-das`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Render the synthetic camera. Required: it is the only source today.
    #[arg(long)]
    pub synthetic: bool,
    /// Frames per scene.
    #[arg(long, default_value_t = 10)]
    pub frames: u64,
    /// Number of scenes (rooms); scene k uses seed + k.
    #[arg(long, default_value_t = 1)]
    pub scenes: usize,
    /// Seed of the first room.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder (created; existing scenes are not overwritten).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Reference side, pixels.
    #[arg(long, default_value_t = 256)]
    pub reference_px: usize,
    /// Side of the floor patch the reference shows, metres.
    #[arg(long, default_value_t = 1.0)]
    pub reference_extent_m: f32,
    /// Configuration file whose `[synthetic]`, `[ground]` and `[attitude]` sections are used
    /// (e.g. `synthetic.texture_dir` for photographed floors).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Flat floor patches per room (rugs, mats, spills of another material: floor to the ground
    /// stage, not drivable in the label); overrides `synthetic.floor_patches_per_room`.
    #[arg(long, value_name = "N")]
    pub floor_patches: Option<usize>,
}

/// Run `mosts make-das`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !args.synthetic {
        anyhow::bail!("pass --synthetic: the synthetic camera is the only source of make-das");
    }
    let mut cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    if let Some(n) = args.floor_patches {
        cfg.synthetic.floor_patches_per_room = n;
        cfg.synthetic
            .validate()
            .context("--floor-patches with the [synthetic] settings")?;
    }
    let opts = SyntheticDasOptions {
        synthetic: cfg.synthetic,
        ground: cfg.ground,
        attitude: cfg.attitude,
        scenes: args.scenes,
        frames: args.frames,
        seed: args.seed,
        reference_px: args.reference_px,
        reference_extent_m: args.reference_extent_m,
    };
    let t0 = std::time::Instant::now();
    let s = make_synthetic_das(&opts, &args.out)
        .with_context(|| format!("writing DAS folder {}", args.out.display()))?;
    println!(
        "wrote {} frames in {} scenes to {} (drivable fraction {:.3}, floor patches {:.3} of the \
         floor; {:.1} s)",
        s.frames,
        s.scenes.len(),
        args.out.display(),
        s.drivable_fraction,
        s.floor_patch_fraction,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
