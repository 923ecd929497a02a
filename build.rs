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
