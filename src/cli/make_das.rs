//! `mosts make-das --synthetic`: write a DAS folder (layout in `mosts::eval::das`) from the
//! synthetic camera: masked queries from the ground stage, the floor texture as reference, the
//! drivable label from the per-pixel truth (see `mosts::eval::synthetic_das`).
//! `mosts make-das --rgbd DIR`: the same layout from the real RGB-D frames of Open3D's samples
//! (see `mosts::eval::rgbd_das`).

use std::path::PathBuf;

use anyhow::Context;
use mosts::config::Config;
use mosts::eval::rgbd_das::{make_rgbd_das, RgbdDasOptions};
use mosts::eval::synthetic_das::{make_synthetic_das, SyntheticDasOptions};

/// Arguments of `mosts make-das`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Render the synthetic camera.
    #[arg(long, conflicts_with = "rgbd")]
    pub synthetic: bool,
    /// Instead: the real RGB-D frames (TUM, SUN RGB-D, NYU) of Open3D's samples in DIR (e.g.
    /// ../shared/rgbd/open3d), one scene each; label = the floor geometry finds, pixels without
    /// depth ignored, reference = the floor square in front of the camera.
    #[arg(long, value_name = "DIR")]
    pub rgbd: Option<PathBuf>,
    /// With --rgbd: the query is the whole colour frame (to score the network alone), not the
    /// ground stage's masked image.
    #[arg(long)]
    pub full_frame: bool,
    /// Frames per scene (--synthetic; --frames, --scenes, --seed and the reference sizes do not
    /// apply to --rgbd, which writes one scene per real frame).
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
    let mut cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    if let Some(dir) = &args.rgbd {
        if args.floor_patches.is_some() {
            anyhow::bail!(
                "--floor-patches applies to --synthetic only (real frames have their own floors)"
            );
        }
        let opts = RgbdDasOptions {
            ground: cfg.ground,
            attitude: cfg.attitude,
            full_frame: args.full_frame,
        };
        let frames = make_rgbd_das(dir, &opts, &args.out)
            .with_context(|| format!("writing DAS folder {}", args.out.display()))?;
        for f in &frames {
            println!(
                "{}: floor {:.3}, no depth (ignored) {:.3}, reference {} px at ({}, {})",
                f.scene,
                f.floor_fraction,
                f.ignored_fraction,
                f.reference.side,
                f.reference.x,
                f.reference.y
            );
        }
        println!(
            "wrote {} real frames to {} ({} queries)",
            frames.len(),
            args.out.display(),
            if args.full_frame {
                "whole-frame"
            } else {
                "masked"
            }
        );
        return Ok(());
    }
    if args.full_frame {
        anyhow::bail!(
            "--full-frame applies to --rgbd only (the synthetic set's queries are masked)"
        );
    }
    if !args.synthetic {
        anyhow::bail!("pass --synthetic (the synthetic camera) or --rgbd DIR (real frames)");
    }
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
