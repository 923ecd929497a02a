//! `mosts convert IN.pth OUT.safetensors`: PyTorch checkpoint (zip or legacy format) to
//! safetensors with the `mosts.*` metadata, without Python. See `mosts::nn::checkpoint`.

use std::path::PathBuf;

use anyhow::Context;
use mosts::nn::checkpoint::{convert_checkpoint, parse_rgb, Backbone, ConvertOptions, Kind};

/// Arguments of `mosts convert`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// PyTorch checkpoint (.pth/.pt; zip or legacy format; bare state_dict or a dict holding one).
    pub input: PathBuf,
    /// Safetensors file to write (replaced atomically if it exists).
    pub output: PathBuf,
    /// Backbone family: mobilenetv3-large, mobilenetv2 or efficientnet-lite0 (default: detected
    /// from the tensor names).
    #[arg(long, value_parser = parse_backbone)]
    pub backbone: Option<Backbone>,
    /// What the file holds: model (whole MOSTS network) or backbone (default: detected).
    #[arg(long, value_parser = parse_kind)]
    pub kind: Option<Kind>,
    /// Square input side the network expects, in pixels.
    #[arg(long, default_value_t = 256)]
    pub input_size: u32,
    /// Per-channel input mean after /255, as r,g,b (needs --std; default: no normalisation).
    #[arg(long, requires = "std", value_name = "R,G,B")]
    pub mean: Option<String>,
    /// Per-channel input std after /255, as r,g,b (needs --mean).
    #[arg(long, requires = "mean", value_name = "R,G,B")]
    pub std: Option<String>,
    /// Keep float16/bfloat16 tensors as they are instead of converting them to float32.
    #[arg(long)]
    pub keep_f16: bool,
}

fn parse_backbone(s: &str) -> Result<Backbone, String> {
    s.parse()
}

fn parse_kind(s: &str) -> Result<Kind, String> {
    s.parse()
}

fn rgb(s: &str, what: &str) -> anyhow::Result<[f32; 3]> {
    parse_rgb(s).map_err(|e| anyhow::anyhow!("--{what}: {e}"))
}

/// Run `mosts convert`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mean_std = match (&args.mean, &args.std) {
        (Some(m), Some(s)) => Some((rgb(m, "mean")?, rgb(s, "std")?)),
        _ => None,
    };
    let opts = ConvertOptions {
        backbone: args.backbone,
        kind: args.kind,
        input_size: args.input_size,
        mean_std,
        keep_half: args.keep_f16,
    };
    let summary = convert_checkpoint(&args.input, &args.output, &opts)
        .with_context(|| format!("converting {}", args.input.display()))?;
    println!(
        "{} -> {}: {summary}",
        args.input.display(),
        args.output.display()
    );
    Ok(())
}
