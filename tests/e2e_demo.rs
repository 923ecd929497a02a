//! `mosts demo` runs the whole pipeline for N frames, prints the summary table (per-stage p50 /
//! p99 and drops, end-to-end `<n> FPS`) and writes the overlay, probability and grid PNGs of the
//! last frame, read back through shared memory; it refuses a prefix a running service publishes
//! under.

mod e2e_common;

use std::process::Command;

use e2e_common::Env;

#[test]
fn demo_prints_the_table_and_writes_pngs() {
    let env = Env::new("demo");
    let out = env.dir.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["demo", "--frames", "6", "--out"])
        .arg(&out)
        .arg("--model")
        .arg(&env.model)
        .arg("--reference")
        .arg(&env.reference)
        .arg("--config")
        .arg(&env.config_path)
        .output()
        .expect("run demo");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for stage in [
        "source",
        "ground",
        "network",
        "fusion",
        "publish",
        "end_to_end",
    ] {
        assert!(stdout.lines().any(|l| l.starts_with(stage)), "{stdout}");
    }
    let fps_line = stdout
        .lines()
        .find(|l| l.starts_with("end-to-end:"))
        .expect("summary line");
    let fps: f64 = fps_line
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .expect("<n> FPS");
    assert!(fps > 0.0 && fps_line.contains(" FPS"), "{fps_line}");
    assert!(fps_line.contains("6 frames"), "{fps_line}");
    for png in [
        "overlay.png",
        "probability.png",
        "traversability_grid.png",
        "obstacle_grid.png",
    ] {
        let img = image::open(out.join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        assert!(img.width() > 0);
    }
    let overlay = image::open(out.join("overlay.png")).expect("overlay");
    assert_eq!(
        (overlay.width(), overlay.height()),
        (env.cfg.synthetic.width, env.cfg.synthetic.height)
    );
}

#[test]
fn demo_refuses_a_prefix_with_a_running_service() {
    let env = Env::new("demo-busy");
    // Stands in for a `mosts run` publishing under the same prefix and root.
    let _service = mosts::publish::Publisher::create(&env.cfg.publish).expect("publisher");
    let o = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["demo", "--frames", "2", "--out"])
        .arg(env.dir.path().join("out"))
        .arg("--model")
        .arg(&env.model)
        .arg("--reference")
        .arg(&env.reference)
        .arg("--config")
        .arg(&env.config_path)
        .output()
        .expect("run demo");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the demo must refuse: {stderr}");
    assert!(stderr.contains("already publishing"), "{stderr}");
    assert!(stderr.contains(&env.cfg.publish.prefix), "{stderr}");
}
