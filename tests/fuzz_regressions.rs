//! The fuzz targets' bodies (`fuzz/targets.rs`, the same code `cargo +nightly fuzz` runs) on the
//! committed seed corpora (`fuzz/corpus/<target>/`) and on every kept crash input
//! (`fuzz/regressions/<target>/`): each input must return without a panic. Also checks that every
//! target has seeds and that no input folder names an unknown target.

use std::path::{Path, PathBuf};

#[path = "../fuzz/targets.rs"]
mod targets;

/// The read-only fixture folders `fuzz/run.sh` adds to a target's seeds.
fn fixture_seeds(target: &str) -> &'static [&'static str] {
    match target {
        "config_toml" => &["deploy"],
        "pth_checkpoint" => &["fixtures/checkpoints"],
        "npy" => &["fixtures/nn/lite0_hash", "fixtures/nn/mobilenetv2_hash"],
        _ => &[],
    }
}

/// Files under `path` (a file, or a folder searched recursively: the replay seed is a folder).
/// A missing path gives none.
fn inputs(path: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![path.to_path_buf()];
    while let Some(p) = stack.pop() {
        if p.is_file() {
            out.push(p);
        } else if let Ok(rd) = std::fs::read_dir(&p) {
            stack.extend(rd.filter_map(|e| e.ok().map(|e| e.path())));
        }
    }
    out.sort();
    out
}

fn run(kind: &str, with_fixtures: bool, min_inputs: usize) {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = repo.join("fuzz").join(kind);
    let mut ran = 0;
    for (name, body) in targets::ALL {
        let mut all = inputs(&root.join(name));
        if with_fixtures {
            for dir in fixture_seeds(name) {
                all.extend(inputs(&repo.join(dir)));
            }
        }
        for input in all {
            if input.file_name().is_some_and(|n| n == "README.md") {
                continue;
            }
            let data = std::fs::read(&input).expect("read input");
            let r = std::panic::catch_unwind(|| body(&data));
            assert!(r.is_ok(), "{name} panicked on {}", input.display());
            ran += 1;
        }
    }
    assert!(ran >= min_inputs, "{ran} inputs under {}", root.display());
}

#[test]
fn committed_seeds_run_cleanly() {
    run("corpus", true, 30);
}

#[test]
fn kept_crash_inputs_run_cleanly() {
    run("regressions", false, 0);
}

#[test]
fn every_target_has_seeds_and_every_folder_a_target() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let names: Vec<&str> = targets::ALL.iter().map(|(n, _)| *n).collect();
    for n in &names {
        let committed = !inputs(&root.join("corpus").join(n)).is_empty();
        assert!(
            committed || !fixture_seeds(n).is_empty(),
            "target {n} has no seeds"
        );
    }
    for kind in ["corpus", "regressions"] {
        for dir in std::fs::read_dir(root.join(kind)).expect("read dir") {
            let p = dir.expect("entry").path();
            if p.is_dir() {
                let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
                assert!(names.contains(&n), "{} names no target", p.display());
            }
        }
    }
    // Every target the fuzz crate builds is in the table.
    let manifest = std::fs::read_to_string(root.join("Cargo.toml")).expect("fuzz/Cargo.toml");
    let built = manifest.matches("[[bin]]").count();
    assert_eq!(built, names.len(), "fuzz/Cargo.toml has {built} targets");
}
