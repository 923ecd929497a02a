//! The `mosts` command: the binary's face. Parses arguments, sets up logging, and hands over to the
//! library. Every subcommand lives in its own file under `src/cli/`.

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    quiet_on_closed_stdout();
    cli::logging::init();
    match cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Exit status of a process ended by SIGPIPE in a shell (128 + 13), which is what a tool like
/// `cat` reports when its reader goes away.
const CLOSED_STDOUT_STATUS: i32 = 141;

/// `mosts config --print-default | head -3` closes the pipe early; Rust ignores SIGPIPE, so the
/// next `println!` panics ("failed printing to stdout: Broken pipe") with a backtrace. End the
/// process quietly with the shell's SIGPIPE status instead; every other panic goes to the default
/// hook as before. (Restoring SIGPIPE itself needs `unsafe`, which stays in `kernels/`; and for
/// `mosts run` a closed socket must stay an error, not a signal.)
fn quiet_on_closed_stdout() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = mosts::ingest::rgbd::panic_message(info.payload()).unwrap_or("");
        if msg.starts_with("failed printing to stdout") && msg.contains("Broken pipe") {
            std::process::exit(CLOSED_STDOUT_STATUS);
        }
        default(info);
    }));
}
