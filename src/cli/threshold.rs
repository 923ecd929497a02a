//! `mosts threshold`: print or set the operating threshold a model file carries
//! (`mosts.drivable_threshold` metadata; the service uses it unless `network.drivable_threshold`
//! overrides it). Setting it rewrites the file's metadata only: every tensor stays byte for byte.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mosts::nn::checkpoint::{read_safetensors, write_safetensors};
use mosts::nn::weights::{WeightStore, THRESHOLD_KEY};

/// Arguments of `mosts threshold`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The model file (safetensors).
    #[arg(value_name = "M.safetensors")]
    pub model: PathBuf,
    /// Store this threshold (a probability in [0, 1]) in the file's metadata.
    #[arg(long, value_name = "T")]
    pub set: Option<f32>,
    /// With --set: write the result here instead of rewriting the model file in place.
    #[arg(long, value_name = "OUT.safetensors", requires = "set")]
    pub out: Option<PathBuf>,
}

/// Run `mosts threshold`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let Some(t) = a.set else {
        let ws = WeightStore::load(&a.model)
            .with_context(|| format!("reading model {}", a.model.display()))?;
        match ws.meta.drivable_threshold {
            Some(t) => println!("{}: {THRESHOLD_KEY} = {t}", a.model.display()),
            None => println!(
                "{}: no {THRESHOLD_KEY} (the service uses network.drivable_threshold, else 0.5)",
                a.model.display()
            ),
        }
        return Ok(());
    };
    if !(0.0..=1.0).contains(&t) {
        anyhow::bail!("--set {t}: a threshold is a probability in [0, 1]");
    }
    let out = rewrite_metadata(&a.model, a.out, THRESHOLD_KEY, Some(&t.to_string()))?;
    println!("{}: {THRESHOLD_KEY} = {t}", out.display());
    Ok(())
}

/// Set (`Some`) or remove (`None`) one metadata key of a model file, every tensor byte for byte,
/// writing to `out` or in place; returns the path written.
pub fn rewrite_metadata(
    model: &Path,
    out: Option<PathBuf>,
    key: &str,
    value: Option<&str>,
) -> anyhow::Result<PathBuf> {
    let mut file =
        read_safetensors(model).with_context(|| format!("reading model {}", model.display()))?;
    match value {
        Some(v) => file.metadata.insert(key.to_string(), v.to_string()),
        None => file.metadata.remove(key),
    };
    let out = out.unwrap_or_else(|| model.to_path_buf());
    write_safetensors(
        &out,
        file.tensors.iter().map(|(n, t)| (n.as_str(), t)),
        &file.metadata,
    )
    .with_context(|| format!("writing {}", out.display()))?;
    Ok(out)
}
