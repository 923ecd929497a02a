//! The `mosts` command: the binary's face. Parses arguments, sets up logging, and hands over to the
//! library. Every subcommand lives in its own file under `src/cli/`.

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    cli::logging::init();
    match cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
