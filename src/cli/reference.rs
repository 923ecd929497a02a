//! `mosts reference --synthetic`: render the floor of a synthetic room as a reference image
//! (`mosts::assets::render_synthetic_reference`). With the default configuration it writes exactly
//! the embedded default, `fixtures/references/default.png` (checked by `tests/assets_reference.rs`).

use std::path::PathBuf;

use anyhow::Context;
use mosts::assets::{render_synthetic_reference, REFERENCE_SIZE_PX, REFERENCE_VIEW_DISTANCE_M};
use mosts::config::Config;

/// Arguments of `mosts reference`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Render the floor of the synthetic camera's room (today the only source).
    #[arg(long, required = true)]
    pub synthetic: bool,
    /// Configuration whose `[synthetic]` section picks the room (default: the built-in defaults).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Room seed (overrides `synthetic.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Image side, pixels.
    #[arg(long, default_value_t = REFERENCE_SIZE_PX)]
    pub size: u32,
    /// Distance from the virtual camera straight down to the floor, metres.
    #[arg(long, default_value_t = REFERENCE_VIEW_DISTANCE_M)]
    pub distance_m: f32,
    /// Output PNG (RGB8); overwritten if it exists.
    #[arg(long, value_name = "FILE.png")]
    pub out: PathBuf,
}

/// Run `mosts reference`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = match &args.config {
        Some(path) => Config::load(path)?.synthetic,
        None => Config::default().synthetic,
    };
    if let Some(seed) = args.seed {
        cfg.seed = seed;
    }
    let img = render_synthetic_reference(&cfg, args.size, args.distance_m)?;
    write_png_small(&img, &args.out)?;
    println!(
        "reference: {} ({}x{}, synthetic seed {}, {} m above the floor)",
        args.out.display(),
        img.width(),
        img.height(),
        cfg.seed,
        args.distance_m
    );
    Ok(())
}

/// Write an RGB8 PNG with the strongest compression (the file is embedded in the binary).
fn write_png_small(img: &image::RgbImage, path: &PathBuf) -> anyhow::Result<()> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let file = std::fs::File::create(path)
        .with_context(|| format!("creating reference image {}", path.display()))?;
    let encoder = PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        CompressionType::Best,
        FilterType::Adaptive,
    );
    encoder
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )
        .with_context(|| format!("writing reference image {}", path.display()))?;
    Ok(())
}
