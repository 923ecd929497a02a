//! A reader that goes away early (`mosts config --print-default | head -1`) ends the command
//! quietly with the shell's SIGPIPE status (141), not with a panic and a backtrace.

use std::process::{Command, Stdio};

#[test]
fn a_closed_stdout_ends_quietly() {
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["config", "--print-default"])
        .stdout(Stdio::from(writer))
        .stderr(Stdio::piped())
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(141), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
