//! The generated C header against the Rust structs: gcc compiles a program that includes
//! `mosts_payloads.h` (whose own `_Static_assert`s check sizes) and prints `sizeof` / `offsetof` of
//! every field; each line must equal Rust's `size_of` / `offset_of!`. Skips, saying so, without gcc.

use std::fmt::Write as _;
use std::process::Command;

use mosts::publish::cgen::c_struct_name;
use mosts::publish::layout;
use mosts::publish::payload::rust_layouts;

fn have(tool: &str) -> bool {
    Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn c_layout_equals_rust_layout() {
    if !have("gcc") {
        eprintln!("skipping c_layout_equals_rust_layout: gcc not found");
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(
        dir.path().join("mosts_payloads.h"),
        mosts::publish::C_HEADER,
    )
    .expect("write");

    let mut prog = String::from(
        "#include <stdio.h>\n#include <stddef.h>\n#include \"mosts_payloads.h\"\nint main(void) {\n",
    );
    let mut expected = String::new();
    for (name, fields, size, align) in rust_layouts() {
        let c = c_struct_name(name);
        let _ = writeln!(
            prog,
            "  printf(\"{name} size %zu align %zu\\n\", sizeof({c}), _Alignof({c}));"
        );
        let _ = writeln!(expected, "{name} size {size} align {align}");
        for (field, offset, fsize) in fields {
            let _ = writeln!(
                prog,
                "  printf(\"{name}.{field} offset %zu size %zu\\n\", offsetof({c}, {field}), sizeof((({c}*)0)->{field}));"
            );
            let _ = writeln!(expected, "{name}.{field} offset {offset} size {fsize}");
        }
    }
    // Constants and names, spot-checked through the preprocessor.
    let _ = writeln!(
        prog,
        "  printf(\"version %u occupied %d unknown %d drivable %u\\n\", MOSTS_LAYOUT_VERSION, MOSTS_CELL_OCCUPIED, MOSTS_CELL_UNKNOWN, MOSTS_CLASS_DRIVABLE);"
    );
    let _ = writeln!(
        expected,
        "version {} occupied {} unknown {} drivable {}",
        layout::LAYOUT_VERSION,
        layout::CELL_OCCUPIED,
        layout::CELL_UNKNOWN,
        layout::CLASS_DRIVABLE
    );
    let _ = writeln!(
        prog,
        "  printf(\"%s%s %s\\n\", MOSTS_DEFAULT_PREFIX, MOSTS_SERVICE_OBSTACLE_GRID, MOSTS_GRID_HEADER_TYPE_NAME);"
    );
    let _ = writeln!(
        expected,
        "mosts/{} {}",
        layout::SERVICE_OBSTACLE_GRID,
        layout::TYPE_GRID_HEADER
    );
    prog.push_str("  return 0;\n}\n");
    let src = dir.path().join("check.c");
    let exe = dir.path().join("check");
    std::fs::write(&src, &prog).expect("write program");

    let out = Command::new("gcc")
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-o"])
        .arg(&exe)
        .arg(&src)
        .output()
        .expect("run gcc");
    assert!(
        out.status.success(),
        "gcc failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = Command::new(&exe).output().expect("run check");
    assert!(run.status.success());
    let got = String::from_utf8(run.stdout).expect("utf8");
    for (g, e) in got.lines().zip(expected.lines()) {
        assert_eq!(g, e);
    }
    assert_eq!(got.lines().count(), expected.lines().count());
}

#[test]
fn header_compiles_as_cxx() {
    if !have("g++") {
        eprintln!("skipping header_compiles_as_cxx: g++ not found");
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(
        dir.path().join("mosts_payloads.h"),
        mosts::publish::C_HEADER,
    )
    .expect("write");
    let src = dir.path().join("check.cpp");
    std::fs::write(
        &src,
        "#include \"mosts_payloads.h\"\nint main() { mosts_grid_header h{}; return (int)h.width; }\n",
    )
    .expect("write");
    let out = Command::new("g++")
        .args(["-std=c++17", "-Wall", "-Werror", "-fsyntax-only"])
        .arg(&src)
        .output()
        .expect("run g++");
    assert!(
        out.status.success(),
        "g++ failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
