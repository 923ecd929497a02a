//! Build script: renders the C header of the shared-memory payload layouts, `mosts_payloads.h`,
//! from `src/publish/layout.rs` (the same file the library compiles, so the header cannot drift).
//!
//! Outputs: `$OUT_DIR/mosts_payloads.h` (embedded as `mosts::publish::C_HEADER`, printed by
//! `mosts c-header`) and a copy at `<target dir>/include/mosts_payloads.h`, or in the directory
//! named by the environment variable `MOSTS_HEADER_DIR` when set.

#[allow(dead_code)]
#[path = "src/publish/layout.rs"]
mod layout;

#[allow(dead_code)]
#[path = "src/publish/cgen.rs"]
mod cgen;

use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=src/publish/layout.rs");
    println!("cargo:rerun-if-changed=src/publish/cgen.rs");
    println!("cargo:rerun-if-env-changed=MOSTS_HEADER_DIR");
    embed_optional_assets();
    embed_build_info();
    let header = cgen::c_header();
    let out_dir = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::write(out_dir.join("mosts_payloads.h"), &header).expect("write header to OUT_DIR");

    // OUT_DIR is <target>/<profile>/build/mosts-<hash>/out (or <target>/<triple>/<profile>/...):
    // find the `build` component and put `include/` next to the profile's directory.
    let stable = match std::env::var_os("MOSTS_HEADER_DIR") {
        Some(dir) => Some(PathBuf::from(dir)),
        None => out_dir
            .ancestors()
            .find(|p| p.file_name().is_some_and(|n| n == "build"))
            .and_then(|build| build.parent())
            .and_then(|profile| profile.parent())
            .map(|target| target.join("include")),
    };
    if let Some(dir) = stable {
        // Best effort: a read-only target dir must not fail the build.
        if std::fs::create_dir_all(&dir).is_ok() {
            let path = dir.join("mosts_payloads.h");
            let unchanged = std::fs::read_to_string(&path).is_ok_and(|old| old == header);
            if !unchanged {
                let _ = std::fs::write(&path, &header);
            }
        }
    }
}

/// Turn on `cfg(mosts_default_model)` / `cfg(mosts_default_reference)` when the default model and
/// reference exist in the source tree (`src/assets.rs` embeds them).
fn embed_optional_assets() {
    for (cfg, path) in [
        ("mosts_default_model", "fixtures/models/default.safetensors"),
        ("mosts_default_reference", "fixtures/references/default.png"),
    ] {
        println!("cargo::rustc-check-cfg=cfg({cfg})");
        if std::path::Path::new(path).is_file() {
            println!("cargo:rustc-cfg={cfg}");
        }
    }
    // Cargo scans a watched directory for any change, so a model added or replaced later rebuilds.
    println!("cargo:rerun-if-changed=fixtures/models");
    println!("cargo:rerun-if-changed=fixtures/references");
}

/// Set `MOSTS_GIT_COMMIT` (12 hex digits, `-dirty` when tracked files differ from the commit, or
/// `unknown` outside git) and `MOSTS_BUILD_INFO` (the commit and which defaults are embedded) for
/// `mosts --version`. Best effort: a build from a tarball without git works and says `unknown`;
/// the environment variable `MOSTS_GIT_COMMIT` overrides the detection (packaging).
fn embed_build_info() {
    println!("cargo:rerun-if-env-changed=MOSTS_GIT_COMMIT");
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    // Only existing files: cargo re-runs the script on every build for a path that is missing
    // (a branch ref that lives in packed-refs).
    let watch = |p: Option<String>| {
        if let Some(p) = p.filter(|p| std::path::Path::new(p).exists()) {
            println!("cargo:rerun-if-changed={p}");
        }
    };
    let commit = match std::env::var("MOSTS_GIT_COMMIT") {
        Ok(c) if !c.is_empty() => c,
        _ => match git(&["rev-parse", "--short=12", "HEAD"]) {
            Some(hash) => {
                // Re-run when HEAD moves (commit, checkout). Not on the index: `git status` in a
                // shell may rewrite it, and each re-run recompiles the crate.
                watch(git(&["rev-parse", "--git-path", "HEAD"]));
                if let Some(r) = git(&["symbolic-ref", "-q", "HEAD"]) {
                    watch(git(&["rev-parse", "--git-path", &r]));
                }
                // ... and when a source compiled into the binary changes, for the dirty flag.
                for p in ["src", "Cargo.toml", "Cargo.lock", "deploy/mosts.toml"] {
                    println!("cargo:rerun-if-changed={p}");
                }
                // --no-optional-locks: never rewrite the index from a build.
                let dirty = git(&[
                    "--no-optional-locks",
                    "status",
                    "--porcelain",
                    "--untracked-files=no",
                ])
                .is_some_and(|s| !s.is_empty());
                if dirty {
                    format!("{hash}-dirty")
                } else {
                    hash
                }
            }
            None => "unknown".to_string(),
        },
    };
    let embedded = |path: &str| {
        if std::path::Path::new(path).is_file() {
            "embedded"
        } else {
            "none"
        }
    };
    println!("cargo:rustc-env=MOSTS_GIT_COMMIT={commit}");
    println!(
        "cargo:rustc-env=MOSTS_BUILD_INFO=commit {commit}, default model {}, default reference {}",
        embedded("fixtures/models/default.safetensors"),
        embedded("fixtures/references/default.png"),
    );
}
