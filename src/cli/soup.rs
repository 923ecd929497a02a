//! `mosts soup`: the element-wise mean of several model files of one architecture
//! ([`mosts::nn::soup`]), e.g. checkpoints of one training lineage. The result is checked by
//! loading it as the engine would; its operating threshold is chosen again on validation data.

use std::path::PathBuf;

use anyhow::Context;
use mosts::nn::checkpoint::write_safetensors;
use mosts::nn::soup::soup;
use mosts::nn::weights::WeightStore;

/// Arguments of `mosts soup`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The model files to average (at least two, one architecture and backbone).
    #[arg(value_name = "M.safetensors", required = true, num_args = 2..)]
    pub models: Vec<PathBuf>,
    /// Where to write the average.
    #[arg(long, value_name = "OUT.safetensors")]
    pub out: PathBuf,
}

/// Run `mosts soup`.
pub fn run(a: Args) -> anyhow::Result<()> {
    if a.models.iter().any(|m| m == &a.out) {
        anyhow::bail!(
            "--out {} is one of the inputs: write the average to a new file",
            a.out.display()
        );
    }
    let s = soup(&a.models)?;
    write_safetensors(
        &a.out,
        s.file.tensors.iter().map(|(n, t)| (n.as_str(), t)),
        &s.file.metadata,
    )
    .with_context(|| format!("writing {}", a.out.display()))?;
    WeightStore::load(&a.out)
        .with_context(|| format!("the average {} does not load as a model", a.out.display()))?;
    println!(
        "{}: mean of {} models ({} tensors averaged, {} the same in every input and copied)",
        a.out.display(),
        s.models,
        s.averaged,
        s.copied
    );
    println!(
        "no operating threshold stored: choose one on validation data (mosts eval-das --thresholds ...) \
         and store it with `mosts threshold {} --set T`",
        a.out.display()
    );
    Ok(())
}
