//! Command-line interface: one file per subcommand, each with an `Args` (clap) and a `run`.

pub mod config_cmd;
pub mod ground;
pub mod logging;
pub mod record;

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
    /// Run the ground-plane stage on one RGB-D frame: plane, ground mask, masked image, grid.
    Ground(Box<ground::Args>),
    /// Record frames (today: the synthetic camera, with ground truth) in the replay format.
    Record(record::Args),
}

/// Parse the command line and run the chosen subcommand.
pub fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Config(a) => config_cmd::run(a),
        Command::Ground(a) => ground::run(*a),
        Command::Record(a) => record::run(a),
    }
}
