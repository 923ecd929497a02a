//! `mosts run` talks to systemd without libsystemd: with `$NOTIFY_SOCKET` pointing at a datagram
//! socket of this test and `$WATCHDOG_USEC` set, it sends READY=1 (after the first frame),
//! WATCHDOG=1 pings while frames flow, STATUS= lines with FPS / latency / drops, and STOPPING=1 on
//! SIGTERM, then exits 0. The synthetic camera paces itself (30 FPS); nothing is timed.

mod e2e_common;

use std::os::unix::net::UnixDatagram;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use e2e_common::{Env, DEADLINE};

#[test]
fn ready_watchdog_status_stopping() {
    let mut env = Env::new("notify");
    env.cfg.pipeline.report_interval_s = 0.2;
    env.cfg.pipeline.lossless = false;
    env.cfg.synthetic.paced = true;
    std::fs::write(&env.config_path, toml::to_string(&env.cfg).expect("toml")).expect("config");
    let sock_path = env.dir.path().join("notify.sock");
    let sock = UnixDatagram::bind(&sock_path).expect("bind");
    sock.set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    let mut child = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .arg("run")
        .arg("--config")
        .arg(&env.config_path)
        .args(["--source", "synthetic", "--model"])
        .arg(&env.model)
        .arg("--reference")
        .arg(&env.reference)
        .env("NOTIFY_SOCKET", &sock_path)
        .env("WATCHDOG_USEC", "400000")
        .env_remove("WATCHDOG_PID")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    let mut got: Vec<String> = Vec::new();
    let mut buf = vec![0u8; 4096];
    let start = Instant::now();
    let mut termed = false;
    let status = loop {
        assert!(start.elapsed() < DEADLINE, "messages so far: {got:?}");
        if let Ok(n) = sock.recv(&mut buf) {
            got.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        let has = |p: &str| got.iter().any(|m| m.starts_with(p));
        if !termed && has("READY=1") && has("WATCHDOG=1") && has("STATUS=fps=") {
            let ok = Command::new("kill")
                .args(["-TERM", &child.id().to_string()])
                .status()
                .expect("kill");
            assert!(ok.success());
            termed = true;
        }
        if let Some(s) = child.try_wait().expect("wait") {
            while let Ok(n) = sock.recv(&mut buf) {
                got.push(String::from_utf8_lossy(&buf[..n]).into_owned());
            }
            break s;
        }
    };
    let _ = child.kill();
    assert!(termed, "exited before SIGTERM: {status:?} {got:?}");
    assert!(status.success(), "{status:?}");
    let pos = |p: &str| got.iter().position(|m| m.starts_with(p));
    let ready = pos("READY=1").expect("READY");
    let stopping = pos("STOPPING=1").expect("STOPPING");
    assert!(ready < stopping, "{got:?}");
    assert!(
        pos("WATCHDOG=1").expect("WATCHDOG") > ready,
        "pings start after READY"
    );
    let status_line = got
        .iter()
        .find(|m| m.starts_with("STATUS="))
        .expect("STATUS");
    for key in ["fps=", "e2e_p50_ms=", "e2e_p99_ms=", "drops=", "fallbacks="] {
        assert!(status_line.contains(key), "{status_line}");
    }
}
