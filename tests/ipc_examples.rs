//! The planner examples end to end against `mosts fake-publisher` (synthetic maps with known
//! content): `examples/planner.rs` must print, for each frame, the distance to the box the fake
//! scene puts ahead and whether the 60 cm x 1 m corridor is free; `examples/set_reference.rs` must
//! swap the reference and see it reported in the published headers.
//!
//! `cargo test` builds the examples next to the test binaries (`target/<profile>/examples/`); a
//! filtered run (`--test ipc_examples`) does not build them: it skips when they are missing and
//! fails when they are older than a source file they were built from (a stale example would test
//! old code), saying so either way.
//!
//! Each test starts the clients only after the fake publisher printed its ready line, i.e. after
//! its services and its reference subscriber exist: a reference sent before that reaches no
//! service and is lost (the reference input has no history, on purpose).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use mosts::publish::{fake, PublishConfig};

struct Root(PublishConfig);

impl Root {
    fn new(test: &str) -> Self {
        let pid = std::process::id();
        Root(PublishConfig::with_prefix_and_root(
            &format!("e{pid}-{test}/"),
            &format!("/tmp/mosts-test-{pid}-{test}"),
        ))
    }
}

impl Drop for Root {
    fn drop(&mut self) {
        drop(mosts::publish::services::create_node::<
            mosts::publish::services::Ipc,
        >(&self.0, "cleanup"));
        let _ = std::fs::remove_dir_all(&self.0.root_path);
    }
}

struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Source files the binary at `exe` was built from, from cargo's dep-info file next to it
/// (`<exe>.d`: `target: dep dep ...`, spaces in paths escaped with a backslash).
fn dep_info_sources(exe: &Path) -> Vec<PathBuf> {
    let Ok(text) = std::fs::read_to_string(exe.with_extension("d")) else {
        return Vec::new();
    };
    let Some((_, deps)) = text.lines().next().and_then(|l| l.split_once(": ")) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut chars = deps.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\\' if chars.peek() == Some(&' ') => cur.push(chars.next().unwrap_or(' ')),
            ' ' => out.push(PathBuf::from(std::mem::take(&mut cur))),
            c => cur.push(c),
        }
    }
    out.push(PathBuf::from(cur));
    out.retain(|p| !p.as_os_str().is_empty());
    out
}

fn example(name: &str) -> Option<PathBuf> {
    // target/<profile>/deps/<this test> -> target/<profile>/examples/<name>
    let exe = std::env::current_exe().ok()?;
    let path = exe.parent()?.parent()?.join("examples").join(name);
    if !path.exists() {
        eprintln!(
            "skipping: {} not built (run the whole `cargo test`, or `cargo build --release --examples`)",
            path.display()
        );
        return None;
    }
    // `cargo test --test ipc_examples` does not rebuild the examples: never run one that is
    // older than its sources (it would test old code and report its bugs as today's).
    let built = std::fs::metadata(&path)
        .and_then(|m| m.modified())
        .expect("example mtime");
    for src in dep_info_sources(&path) {
        if let Ok(changed) = std::fs::metadata(&src).and_then(|m| m.modified()) {
            assert!(
                changed <= built,
                "{} is older than {}: stale example; rebuild it (`cargo build --release --examples`) \
                 or run the whole `cargo test --release`",
                path.display(),
                src.display()
            );
        }
    }
    Some(path)
}

/// Start `mosts fake-publisher` and return once it printed its ready line (its node, services and
/// reference subscriber exist); its further output is drained by a thread.
fn fake_publisher(cfg: &PublishConfig) -> Guard {
    let mut child = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args([
            "fake-publisher",
            "--prefix",
            &cfg.prefix,
            "--root",
            &cfg.root_path,
        ])
        .args(["--rate-hz", "60"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn fake-publisher");
    let stdout = child.stdout.take().expect("piped stdout");
    let guard = Guard(child);
    let mut lines = BufReader::new(stdout).lines();
    match lines.next() {
        Some(Ok(l)) if l.starts_with("fake-publisher ready") => {}
        other => panic!("fake-publisher did not start: {other:?}"),
    }
    std::thread::spawn(move || for _ in lines.by_ref() {});
    guard
}

fn field<'a>(line: &'a str, key: &str) -> &'a str {
    let mut it = line.split_whitespace();
    while let Some(k) = it.next() {
        if k == key {
            return it.next().unwrap_or("");
        }
    }
    panic!("no {key} in {line:?}")
}

#[test]
fn planner_reports_distance_and_corridor() {
    let Some(planner) = example("planner") else {
        return;
    };
    let root = Root::new("planner");
    let cfg = &root.0;
    let _publisher = fake_publisher(cfg);
    let out = Command::new(planner)
        .args(["--prefix", &cfg.prefix, "--root", &cfg.root_path])
        .args(["--frames", "25", "--timeout-s", "20"])
        .output()
        .expect("run planner");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "planner failed: {}\n{text}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 26, "{text}");
    // The summary counts the gaps in the sequence numbers it printed (a planner that keeps up has
    // none; one descheduled for longer than its queue lasts on a loaded machine may have some).
    let summary = lines.pop().unwrap_or_default();
    let seqs: Vec<u64> = lines
        .iter()
        .map(|l| field(l, "seq").parse().expect("seq"))
        .collect();
    let gaps: u64 = seqs.windows(2).map(|w| w[1].saturating_sub(w[0] + 1)).sum();
    assert_eq!(summary, format!("summary frames 25 lost {gaps}"), "{text}");
    let mut last_seq = 0;
    let (mut blocked, mut free) = (0, 0);
    for line in lines {
        assert!(line.starts_with("seq "), "{line}");
        let seq: u64 = field(line, "seq").parse().expect("seq");
        assert!(seq > last_seq, "in order: {line}");
        last_seq = seq;
        let frame: u64 = field(line, "frame").parse().expect("frame");
        // The box's nearest cell centre: 2.5 cm behind its near edge, 2.5 cm off the centre line.
        let x = fake::box_near_x_m(frame) + 0.025;
        let want = (x * x + 0.025f32 * 0.025).sqrt();
        let got: f32 = field(line, "nearest_obstacle_m").parse().expect("distance");
        assert!((got - want).abs() < 0.002, "{line}: want {want}");
        if x <= 1.0 {
            blocked += 1;
            assert_eq!(field(line, "corridor"), "blocked", "{line}");
            let at: f32 = field(line, "at_m").parse().expect("at_m");
            assert!((at - x).abs() < 0.002, "{line}");
        } else {
            free += 1;
            assert_eq!(field(line, "corridor"), "free", "{line}");
        }
        // Cells with x < 0.3 m are unknown in the fake scene: 6 of the 20 corridor columns.
        assert_eq!(field(line, "unknown_pct"), "30", "{line}");
    }
    assert!(blocked > 0 && free > 0, "both cases seen");
}

#[test]
fn set_reference_swaps_the_reference() {
    let Some(set_reference) = example("set_reference") else {
        return;
    };
    let root = Root::new("setref");
    let cfg = &root.0;
    let dir = tempfile::tempdir().expect("tempdir");
    let png = dir.path().join("carpet.png");
    let img = image::RgbImage::from_fn(32, 24, |x, y| image::Rgb([x as u8 * 8, y as u8 * 10, 99]));
    img.save(&png).expect("write png");
    let _publisher = fake_publisher(cfg);
    let out = Command::new(set_reference)
        .arg(&png)
        .args([
            "--id",
            "42",
            "--prefix",
            &cfg.prefix,
            "--root",
            &cfg.root_path,
        ])
        .args(["--wait-s", "20"])
        .output()
        .expect("run set_reference");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "set_reference failed: {}\n{text}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("reference 42 sent to 1 service(s)"), "{text}");
    assert!(text.contains("reference 42 active from seq"), "{text}");
}

/// Files under the iceoryx2 root (node and service records; empty folders do not count).
fn files_under(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out
}

/// A planner that gets SIGTERM while `Client::open` creates its node and services (a supervisor
/// stopping it right after a restart) must still remove everything it wrote under the iceoryx2
/// root: the default action of SIGTERM would kill it halfway, leaving records that no dead-node
/// cleanup removes (the 1-minute soak caught one). Each planner is stopped at a different moment
/// of its start-up, from before `open` to after it; none may leave a file.
#[test]
fn planner_stopped_while_opening_leaves_nothing() {
    let Some(planner) = example("planner") else {
        return;
    };
    let root = Root::new("sigterm-open");
    let cfg = &root.0;
    let mut captured = 0;
    for i in 0..30u64 {
        let mut child = Command::new(&planner)
            .args(["--prefix", &cfg.prefix, "--root", &cfg.root_path])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn planner");
        std::thread::sleep(std::time::Duration::from_micros(500 * (i % 15)));
        let ok = Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status()
            .expect("kill");
        assert!(ok.success());
        let status = child.wait().expect("wait planner");
        // Exit 0: the signal was captured (during `open` or later); killed by the signal: it came
        // before `open`, when nothing was written yet.
        if status.success() {
            captured += 1;
        }
        let left = files_under(Path::new(&cfg.root_path));
        assert!(
            left.is_empty(),
            "planner {i} stopped {} us after its start ({:?}) left {} file(s) under {}: {:?}",
            500 * (i % 15),
            status,
            left.len(),
            cfg.root_path,
            left
        );
    }
    assert!(
        captured > 0,
        "no planner got as far as opening its client before the SIGTERM"
    );
}
