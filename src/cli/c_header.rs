//! `mosts c-header`: print the generated C header of the payload layouts (`mosts_payloads.h`) or
//! write it to a file, for C/C++ planners using iceoryx2's C/C++ bindings.

use std::path::PathBuf;

use anyhow::Context;

/// Arguments of `mosts c-header`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Write the header to FILE instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Run `mosts c-header`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match &args.out {
        Some(path) => std::fs::write(path, mosts::publish::C_HEADER)
            .with_context(|| format!("writing {}", path.display())),
        None => {
            print!("{}", mosts::publish::C_HEADER);
            Ok(())
        }
    }
}
