//! `mosts config`: print the documented default configuration or validate a file.

use std::path::PathBuf;

use anyhow::Context;
use mosts::config::{Config, DEFAULT_CONFIG_TOML};

/// Arguments of `mosts config`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print the documented default configuration (deploy/mosts.toml) to stdout.
    #[arg(long)]
    pub print_default: bool,
    /// Parse and validate FILE (unknown keys and out-of-range values are errors); print it resolved.
    #[arg(long, value_name = "FILE")]
    pub check: Option<PathBuf>,
}

/// Run `mosts config`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(path) = &args.check {
        let cfg = Config::load(path)?;
        let text = toml::to_string(&cfg).context("serialising the resolved configuration")?;
        println!("# {} is valid; resolved values:\n{text}", path.display());
        return Ok(());
    }
    if args.print_default {
        print!("{DEFAULT_CONFIG_TOML}");
        return Ok(());
    }
    anyhow::bail!("nothing to do: pass --print-default or --check FILE (see mosts config --help)")
}
