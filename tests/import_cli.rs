//! `mosts import`: the shared five-frame sequence as colour / depth pairs (`--pairs`), a TUM RGB-D
//! folder built here from the shared TUM frame with synthetic stamps and an accelerometer
//! (`--tum`), and bad input: an error naming the file (and line), and no output left behind.
//! Tests that need `../shared/rgbd/` skip with a message when it is absent.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::tum::{color_ns, depth_ns, kinect_accel, make_tum};
use mosts::ingest::replay::{Pacing, ReplaySource};
use mosts::ingest::rgbd::{read_pair, DepthFormat};
use mosts::ingest::{Frame, ImuKind, Next, Source};

fn mosts(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(args)
        .output()
        .expect("run mosts")
}

fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// Every entry of `dir` (the output's parent: no staging directory may be left there).
fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("ls")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn sequence_dir() -> Option<PathBuf> {
    let dir = common::shared_dir()?.join("rgbd/open3d/sequence");
    dir.join("color").is_dir().then_some(dir)
}

#[test]
fn pairs_of_the_shared_sequence_import_losslessly() {
    let Some(seq) = sequence_dir() else {
        eprintln!("SKIPPED: no shared sequence (set MOSTS_SHARED or place ../shared)");
        return;
    };
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("seq");
    let args = [
        "import",
        "--pairs",
        s(&seq),
        "--out",
        s(&out),
        "--depth-scale",
        "0.001",
        "--intrinsics",
        "525,525,319.5,239.5",
        "--fps",
        "10",
    ];
    let o = mosts(&args);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("imported 5 frames 640x480"),
        "{}",
        text(&o)
    );
    assert!(!out.join("imu.csv").exists(), "pairs have no IMU");
    let mut replay = ReplaySource::open(&out, Pacing::AsFastAsPossible).expect("open");
    assert_eq!(replay.len(), 5);
    assert_eq!(replay.info().imu, ImuKind::Absent);
    assert_eq!(replay.info().fps, 10.0);
    let mut frame = Frame::default();
    for k in 0..5u64 {
        assert_eq!(replay.next_into(&mut frame).expect("frame"), Next::Frame);
        assert_eq!(frame.seq, k);
        assert_eq!(frame.capture_ns, k * 100_000_000);
        let stem = format!("{k:05}");
        let want = read_pair(
            &seq.join("color").join(format!("{stem}.jpg")),
            &seq.join("depth").join(format!("{stem}.png")),
            DepthFormat::Sequence,
            525.0,
            525.0,
            319.5,
            239.5,
        )
        .expect("pair");
        assert_eq!(frame.depth.data, want.depth.data, "depth of {stem}");
        assert_eq!(frame.depth.scale_m, 0.001);
        assert_eq!(
            frame.color.data, want.color.data,
            "decoded colour of {stem}"
        );
        assert_eq!(frame.intrinsics, want.intrinsics);
    }
    assert_eq!(replay.next_into(&mut frame).expect("end"), Next::End);

    // An existing recording is refused without --force and replaced with it.
    let o = mosts(&args);
    assert!(!o.status.success());
    assert!(text(&o).contains("--force"), "{}", text(&o));
    let mut forced = args.to_vec();
    forced.push("--force");
    let o = mosts(&forced);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(entries(tmp.path()), vec!["seq"]);
}

#[test]
fn a_tum_folder_imports_with_its_accelerometer() {
    let Some(shared) = common::shared_dir() else {
        eprintln!("SKIPPED: no shared data folder (set MOSTS_SHARED or place ../shared)");
        return;
    };
    let o3d = shared.join("rgbd/open3d");
    if !o3d.join("TUM_color.png").is_file() {
        eprintln!("SKIPPED: no TUM frame in {}", o3d.display());
        return;
    }
    let tmp = tempfile::tempdir().expect("tmp");
    let tum = tmp.path().join("rgbd_dataset_freiburg1_test");
    let accel = kinect_accel(28.0);
    make_tum(
        &tum,
        &o3d.join("TUM_color.png"),
        &o3d.join("TUM_depth.png"),
        6,
        accel,
    );
    let out = tmp.path().join("replay");
    let o = mosts(&["import", "--tum", s(&tum), "--out", s(&out)]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("TUM freiburg1") && t.contains("517.3"), "{t}");
    assert!(t.contains("imported 5 frames"), "{t}");
    assert!(
        t.contains("1 colour and 1 depth images left unpaired"),
        "{t}"
    );

    // Frames are the depth stamps of the pairs within 20 ms, in order.
    let frames = std::fs::read_to_string(out.join("frames.csv")).expect("frames.csv");
    let stamps: Vec<u64> = frames
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).expect("field").parse().expect("ns"))
        .collect();
    let want: Vec<u64> = [0u64, 1, 2, 4, 5].iter().map(|&k| depth_ns(k)).collect();
    assert_eq!(stamps, want);
    for (&d, k) in stamps.iter().zip([0u64, 1, 2, 4, 5]) {
        assert!(d.abs_diff(color_ns(k)) <= 20_000_000);
    }

    let mut replay = ReplaySource::open(&out, Pacing::AsFastAsPossible).expect("open");
    assert_eq!(replay.info().imu, ImuKind::AccelOnly);
    let k = replay.info().intrinsics;
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (517.3, 516.5, 318.6, 255.3));
    let imu = std::fs::read_to_string(out.join("imu.csv")).expect("imu.csv");
    assert!(imu.starts_with("stamp_ns,ax,ay,az\n"), "{imu}");
    let mut frame = Frame::default();
    let mut prev = 0u64;
    while replay.next_into(&mut frame).expect("frame") == Next::Frame {
        assert_eq!(frame.depth.scale_m, 0.0002);
        assert!(!frame.imu.is_empty(), "frame {} has IMU samples", frame.seq);
        for s in &frame.imu {
            assert!(s.stamp_ns > prev && s.stamp_ns <= frame.capture_ns);
            prev = s.stamp_ns;
            // Mapped into our camera frame: (-ax, -ay, az), no gyroscope.
            let a = s.accel_mps2.to_array();
            assert!((a[0] + accel[0]).abs() < 1e-5 && (a[1] + accel[1]).abs() < 1e-5);
            assert!((a[2] - accel[2]).abs() < 1e-5);
            assert_eq!(s.gyro_radps.to_array(), [0.0; 3]);
        }
    }
}

/// Tiny valid frames for the error tests (no shared data needed).
fn tiny_pngs(dir: &Path, names: &[(&str, &str)]) {
    for (c, d) in names {
        let cp = dir.join(c);
        let dp = dir.join(d);
        std::fs::create_dir_all(cp.parent().expect("dir")).expect("mkdir");
        std::fs::create_dir_all(dp.parent().expect("dir")).expect("mkdir");
        image::RgbImage::from_pixel(8, 6, image::Rgb([90, 60, 30]))
            .save(&cp)
            .expect("color");
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(8, 6, image::Luma([5000]))
            .save(&dp)
            .expect("depth");
    }
}

#[test]
fn a_bad_tum_line_names_file_and_line_and_leaves_nothing() {
    let tmp = tempfile::tempdir().expect("tmp");
    let tum = tmp.path().join("tum");
    tiny_pngs(&tum, &[("rgb/1.0.png", "depth/1.0.png")]);
    std::fs::write(
        tum.join("rgb.txt"),
        "# timestamp filename\n1.000000 rgb/1.0.png\n",
    )
    .unwrap();
    std::fs::write(tum.join("depth.txt"), "1.001 depth/1.0.png\n").unwrap();
    let accel = "# accelerometer data\n# file: x\n# timestamp ax ay az\n\
                 0.99 0 9.8 0\n0.995 0 9.8 0\n\n1.0 0 9.8 zero\n";
    std::fs::write(tum.join("accelerometer.txt"), accel).unwrap();
    let parent = tmp.path().join("out");
    std::fs::create_dir(&parent).expect("mkdir");
    let out = parent.join("replay");
    let o = mosts(&["import", "--tum", s(&tum), "--out", s(&out)]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(
        t.contains("accelerometer.txt:7:") && t.contains("\"zero\""),
        "{t}"
    );
    assert!(entries(&parent).is_empty(), "{:?}", entries(&parent));

    // A bad list line.
    std::fs::write(tum.join("accelerometer.txt"), "1.0 0 9.8 0\n").unwrap();
    std::fs::write(tum.join("depth.txt"), "1.001 depth/1.0.png extra\n").unwrap();
    let o = mosts(&["import", "--tum", s(&tum), "--out", s(&out)]);
    assert!(text(&o).contains("depth.txt:1:"), "{}", text(&o));

    // An image that is missing once frames are being written: the staging directory goes too.
    tiny_pngs(&tum, &[("rgb/1.1.png", "depth/1.1.png")]);
    std::fs::write(
        tum.join("depth.txt"),
        "1.001 depth/1.0.png\n1.101 depth/1.1.png\n",
    )
    .unwrap();
    std::fs::write(
        tum.join("rgb.txt"),
        "1.0 rgb/1.0.png\n1.1 rgb/gone.png\n", // listed, not there
    )
    .unwrap();
    let o = mosts(&["import", "--tum", s(&tum), "--out", s(&out)]);
    let t = text(&o);
    assert!(!o.status.success() && t.contains("gone.png"), "{t}");
    assert!(entries(&parent).is_empty(), "{:?}", entries(&parent));
}

#[test]
fn unmatched_pairs_are_refused_naming_the_file() {
    let tmp = tempfile::tempdir().expect("tmp");
    let pairs = tmp.path().join("pairs");
    tiny_pngs(
        &pairs,
        &[
            ("color/0.png", "depth/0.png"),
            ("color/1.jpg", "depth/2.png"),
        ],
    );
    let out = tmp.path().join("replay");
    let o = mosts(&[
        "import",
        "--pairs",
        s(&pairs),
        "--out",
        s(&out),
        "--depth-scale",
        "0.001",
        "--intrinsics",
        "10,10,4,3",
    ]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("1.jpg") && t.contains("no depth image"), "{t}");
    assert!(!out.exists());
    // --pairs without its parameters.
    let o = mosts(&["import", "--pairs", s(&pairs), "--out", s(&out)]);
    assert!(text(&o).contains("--depth-scale"), "{}", text(&o));
}
