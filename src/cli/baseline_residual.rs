//! `mosts baseline-residual`: print or set the baseline residual a model file carries
//! (`mosts.baseline_residual` metadata). With a scale `s`, the engine adds
//! `s * (c - mean(c))` to the network's logits before the sigmoid, where `c` is the training-free
//! baseline's similarity map (cosine of the query's and the pooled reference's stride-32 backbone
//! features, upsampled to the input size) and the mean is that map's own. At `s` large the output
//! is the baseline's decision at its mean threshold; at 0 it is the network alone. Setting it
//! rewrites the file's metadata only: every tensor stays byte for byte.

use std::path::PathBuf;

use anyhow::Context;
use mosts::nn::weights::{WeightStore, RESIDUAL_KEY, RESIDUAL_MAX};

/// Arguments of `mosts baseline-residual`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The model file (safetensors).
    #[arg(value_name = "M.safetensors")]
    pub model: PathBuf,
    /// Store this scale (0 removes the key: the network alone).
    #[arg(long, value_name = "S")]
    pub set: Option<f32>,
    /// With --set: write the result here instead of rewriting the model file in place.
    #[arg(long, value_name = "OUT.safetensors", requires = "set")]
    pub out: Option<PathBuf>,
}

/// Run `mosts baseline-residual`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let Some(s) = a.set else {
        let ws = WeightStore::load(&a.model)
            .with_context(|| format!("reading model {}", a.model.display()))?;
        match ws.meta.baseline_residual {
            Some(s) => println!("{}: {RESIDUAL_KEY} = {s}", a.model.display()),
            None => println!(
                "{}: no {RESIDUAL_KEY} (the network alone)",
                a.model.display()
            ),
        }
        return Ok(());
    };
    if !(s.is_finite() && (0.0..=RESIDUAL_MAX).contains(&s)) {
        anyhow::bail!("--set {s}: the baseline residual is a scale in [0, {RESIDUAL_MAX}]");
    }
    let value = (s > 0.0).then(|| s.to_string());
    let out = super::threshold::rewrite_metadata(&a.model, a.out, RESIDUAL_KEY, value.as_deref())?;
    println!("{}: {RESIDUAL_KEY} = {s}", out.display());
    Ok(())
}
