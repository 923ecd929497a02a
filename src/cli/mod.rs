//! Command-line interface: one file per subcommand, each with an `Args` (clap) and a `run`.

pub mod bench;
pub mod config_cmd;
pub mod logging;
pub mod segment;

use clap::{Parser, Subcommand};

/// Drivable-area perception for indoor robots: RGB-D ground plane + MOSTS texture segmentation,
/// published to planners over iceoryx2 shared memory.
#[derive(Debug, Parser)]
#[command(name = "mosts", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print the documented default configuration, or check a configuration file.
    Config(config_cmd::Args),
    /// Segment a query image against a reference texture image with a MOSTS model.
    Segment(segment::Args),
    /// Time the network: Siamese, cached query-only and backbone-only forwards.
    Bench(bench::Args),
}

/// Parse the command line and run the chosen subcommand.
pub fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Config(a) => config_cmd::run(a),
        Command::Segment(a) => segment::run(a),
        Command::Bench(a) => bench::run(a),
    }
}
