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

#[test]
fn a_small_file_declaring_a_huge_image_is_refused() {
    // fuzz/regressions/color_image/timeout-progressive-jpeg-6924x65296.jpg: 244 bytes that the
    // colour reader once decoded into a 6924 x 65296 image (seconds, gigabytes after to_rgb8).
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/regressions/color_image/timeout-progressive-jpeg-6924x65296.jpg");
    let data = std::fs::read(&path).expect("regression input");
    // Refused (from the header, before any pixel is decoded), with the file named.
    let err = mosts::ingest::rgbd::color_from_bytes(&data, &path).expect_err("must be refused");
    assert!(err.to_string().contains("timeout-progressive"), "{err}");
}

#[test]
fn absurd_intrinsics_do_not_size_a_huge_voxel_grid() {
    // fuzz/regressions/camera_payload/oom-tiny-focal-length.bin: a camera input sample whose
    // intrinsics are valid (finite, positive) but describe a ray thousands of times longer than
    // its depth; the ground stage once sized a 2 GiB voxel column table for it.
    use mosts::cloud::stage::{fit_extent_m, MAX_FIT_RAY};
    use mosts::publish::payload::CameraFrameHeader;
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/regressions/camera_payload/oom-tiny-focal-length.bin");
    let data = std::fs::read(&path).expect("regression input");
    let n = std::mem::size_of::<CameraFrameHeader>();
    assert!(data.len() >= n);
    // SAFETY: every field of the header is an integer or a float (any bit pattern is valid) and
    // `data` holds at least `n` bytes.
    let h: CameraFrameHeader = unsafe { std::ptr::read_unaligned(data.as_ptr().cast()) };
    let mut frame = mosts::ingest::Frame::default();
    mosts::publish::camera::frame_from_sample(&h, &data[n..], &mut frame).expect("accepted");
    let k = frame.intrinsics;
    let range = mosts::config::Config::default().ground.fit_max_range_m;
    let unclamped = (k.cx.abs().max((k.width as f32 - k.cx).abs()) / k.fx).hypot(1.0);
    assert!(
        unclamped > 100.0,
        "the input still has its absurd ray: {k:?}"
    );
    assert!(fit_extent_m(&k, range) <= MAX_FIT_RAY * range, "{k:?}");
}
