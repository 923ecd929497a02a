//! Replay format: `mosts record --synthetic` followed by a replay gives the rendered frames and
//! truth bit for bit; every malformed, missing or truncated file is an error naming the file.

use std::path::{Path, PathBuf};
use std::process::Command;

use mosts::ingest::replay::{record_synthetic, Pacing, ReplaySource, ReplayWriter};
use mosts::ingest::synthetic::{SyntheticCamera, SyntheticConfig, Truth};
use mosts::ingest::{Frame, IngestError, Next, Source};

fn synth_cfg(seed: u64, frames: u64, width: u32) -> SyntheticConfig {
    SyntheticConfig {
        seed,
        frames,
        width,
        height: 480,
        paced: false,
        ..SyntheticConfig::default()
    }
}

/// A small recording (64x48) made with the library writer, for the bad-input tests.
fn small_recording(dir: &Path) -> PathBuf {
    let out = dir.join("rec");
    let mut cfg = synth_cfg(9, 3, 64);
    cfg.height = 48;
    record_synthetic(&cfg, &out).expect("record");
    out
}

fn open_err(dir: &Path) -> String {
    match ReplaySource::open(dir, Pacing::AsFastAsPossible) {
        Ok(_) => panic!("{} opened although it is broken", dir.display()),
        Err(e) => e.to_string(),
    }
}

/// Replays every frame; returns the first error's message.
fn replay_err(dir: &Path) -> String {
    let mut src = match ReplaySource::open(dir, Pacing::AsFastAsPossible) {
        Ok(s) => s,
        Err(e) => return e.to_string(),
    };
    let (mut f, mut t) = (Frame::default(), Truth::default());
    loop {
        match src.next_with_truth(&mut f, &mut t) {
            Ok(Next::End) => panic!("{} replayed although it is broken", dir.display()),
            Ok(_) => {}
            Err(e) => return e.to_string(),
        }
    }
}

#[test]
fn record_then_replay_is_bit_exact() {
    let tmp = tempfile::tempdir().expect("tempdir");
    for width in [848u32, 640] {
        let out = tmp.path().join(format!("rec{width}"));
        let status = Command::new(env!("CARGO_BIN_EXE_mosts"))
            .args([
                "record",
                "--synthetic",
                "--frames",
                "3",
                "--seed",
                "21",
                "--width",
            ])
            .arg(width.to_string())
            .arg("--out")
            .arg(&out)
            .status()
            .expect("run mosts record");
        assert!(status.success());
        let mut cam = SyntheticCamera::new(&synth_cfg(21, 3, width)).expect("camera");
        let mut src = ReplaySource::open(&out, Pacing::AsFastAsPossible).expect("open");
        assert_eq!(src.len(), 3);
        assert!(src.has_truth());
        assert_eq!(src.info().intrinsics, cam.info().intrinsics);
        let (mut want, mut got) = (Frame::default(), Frame::default());
        let (mut want_t, mut got_t) = (Truth::default(), Truth::default());
        let mut n = 0;
        while cam.render_into(&mut want, &mut want_t).expect("render") == Next::Frame {
            assert_eq!(
                src.next_with_truth(&mut got, &mut got_t).expect("replay"),
                Next::Frame
            );
            assert_eq!(got, want, "frame {n}");
            assert_eq!(got_t.labels, want_t.labels);
            assert_eq!(
                (
                    got_t.floor_normal,
                    got_t.floor_d_m,
                    got_t.pitch_rad,
                    got_t.roll_rad,
                    got_t.height_m
                ),
                (
                    want_t.floor_normal,
                    want_t.floor_d_m,
                    want_t.pitch_rad,
                    want_t.roll_rad,
                    want_t.height_m
                )
            );
            n += 1;
        }
        assert_eq!(n, 3);
        assert_eq!(src.next_into(&mut got).expect("end"), Next::End);
    }
}

#[test]
fn paced_replay_delivers_all_frames() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let rec = small_recording(tmp.path());
    let mut src = ReplaySource::open(&rec, Pacing::Fps(200.0)).expect("open");
    let mut f = Frame::default();
    let mut stamps = Vec::new();
    while src.next_into(&mut f).expect("frame") == Next::Frame {
        stamps.push(f.capture_ns);
        assert!(f.imu.iter().all(|s| s.stamp_ns <= f.capture_ns));
    }
    assert_eq!(stamps.len(), 3);
    assert!(stamps.windows(2).all(|w| w[0] < w[1]));
    assert!(ReplaySource::open(&rec, Pacing::Fps(0.0)).is_err());
}

#[test]
fn imu_samples_are_assigned_by_stamp() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let rec = small_recording(tmp.path());
    std::fs::write(
        rec.join("imu.csv"),
        "stamp_ns,ax,ay,az,gx,gy,gz\n\
         900000000,0,-9.8,0,0,0,0\n\
         1000000000,0,-9.8,0,0,0,0\n\
         1000000001,0,-9.8,0,0,0,0\n\
         1066666666,0,-9.8,0,0,0,0\n\
         1066666667,0,-9.8,0,0,0,0\n",
    )
    .expect("write");
    let mut src = ReplaySource::open(&rec, Pacing::AsFastAsPossible).expect("open");
    let mut f = Frame::default();
    let mut counts = Vec::new();
    while src.next_into(&mut f).expect("frame") == Next::Frame {
        counts.push(f.imu.len());
    }
    // Frames at 1.0 s, 1.0333 s, 1.0667 s: (.., 1.0], (1.0, 1.0333], (1.0333, 1.0667].
    assert_eq!(counts, vec![2, 1, 1]);
}

#[test]
fn writer_refuses_to_overwrite_and_checks_frames() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let rec = small_recording(tmp.path());
    let err = ReplayWriter::create(&rec, 30.0, false)
        .err()
        .expect("refused");
    assert!(err.to_string().contains("camera.toml"), "{err}");
    let mut w = ReplayWriter::create(&tmp.path().join("other"), 30.0, false).expect("create");
    let bad = Frame::default();
    assert!(w.write_frame(&bad).is_err());
    assert!(w.write_truth(&Truth::default()).is_err());
}

/// Applies `damage` to a fresh recording and checks the error names `file`.
fn check_damage(name: &str, file: &str, damage: impl FnOnce(&Path), at_open: bool) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let rec = small_recording(tmp.path());
    damage(&rec);
    let msg = if at_open {
        open_err(&rec)
    } else {
        replay_err(&rec)
    };
    assert!(
        msg.contains(file),
        "{name}: error {msg:?} does not name {file}"
    );
}

fn write(p: PathBuf, s: &str) {
    std::fs::write(p, s).expect("write");
}

#[test]
fn broken_metadata_is_a_clear_error() {
    let missing = tempfile::tempdir().expect("tempdir");
    let msg = open_err(&missing.path().join("nope"));
    assert!(msg.contains("nope"), "{msg}");
    check_damage(
        "no camera.toml",
        "camera.toml",
        |d| std::fs::remove_file(d.join("camera.toml")).expect("rm"),
        true,
    );
    check_damage(
        "camera.toml not toml",
        "camera.toml",
        |d| write(d.join("camera.toml"), "width = [[\n"),
        true,
    );
    check_damage(
        "camera.toml unknown key",
        "camera.toml",
        |d| {
            let t = std::fs::read_to_string(d.join("camera.toml")).expect("read");
            write(d.join("camera.toml"), &format!("{t}bogus = 1\n"));
        },
        true,
    );
    check_damage(
        "camera.toml missing fx",
        "camera.toml",
        |d| {
            let t = std::fs::read_to_string(d.join("camera.toml")).expect("read");
            let t: String = t
                .lines()
                .filter(|l| !l.starts_with("fx"))
                .map(|l| format!("{l}\n"))
                .collect();
            write(d.join("camera.toml"), &t);
        },
        true,
    );
    check_damage(
        "camera.toml NaN fx",
        "camera.toml",
        |d| {
            let t = std::fs::read_to_string(d.join("camera.toml")).expect("read");
            let t: String = t
                .lines()
                .map(|l| {
                    if l.starts_with("fx") {
                        "fx = nan\n".to_string()
                    } else {
                        format!("{l}\n")
                    }
                })
                .collect();
            write(d.join("camera.toml"), &t);
        },
        true,
    );
    check_damage(
        "camera.toml zero scale",
        "camera.toml",
        |d| {
            let t = std::fs::read_to_string(d.join("camera.toml")).expect("read");
            write(
                d.join("camera.toml"),
                &t.replace("depth_scale_m = 0.001", "depth_scale_m = 0.0"),
            );
        },
        true,
    );
    check_damage(
        "no frames.csv",
        "frames.csv",
        |d| std::fs::remove_file(d.join("frames.csv")).expect("rm"),
        true,
    );
    check_damage(
        "frames.csv bad header",
        "frames.csv",
        |d| write(d.join("frames.csv"), "a,b\n0,1\n"),
        true,
    );
    check_damage(
        "frames.csv bad number",
        "frames.csv",
        |d| write(d.join("frames.csv"), "seq,capture_ns\n0,abc\n"),
        true,
    );
    check_damage(
        "frames.csv short row",
        "frames.csv",
        |d| write(d.join("frames.csv"), "seq,capture_ns\n0\n"),
        true,
    );
    check_damage(
        "frames.csv not increasing",
        "frames.csv",
        |d| {
            write(
                d.join("frames.csv"),
                "seq,capture_ns\n0,1000000000\n1,1000000000\n",
            )
        },
        true,
    );
    check_damage(
        "frames.csv empty",
        "frames.csv",
        |d| write(d.join("frames.csv"), ""),
        true,
    );
    check_damage(
        "imu.csv bad float",
        "imu.csv",
        |d| {
            write(
                d.join("imu.csv"),
                "stamp_ns,ax,ay,az,gx,gy,gz\n1,0,x,0,0,0,0\n",
            )
        },
        true,
    );
    check_damage(
        "imu.csv inf",
        "imu.csv",
        |d| {
            write(
                d.join("imu.csv"),
                "stamp_ns,ax,ay,az,gx,gy,gz\n1,0,inf,0,0,0,0\n",
            )
        },
        true,
    );
    check_damage(
        "imu.csv not increasing",
        "imu.csv",
        |d| {
            write(
                d.join("imu.csv"),
                "stamp_ns,ax,ay,az,gx,gy,gz\n5,0,0,0,0,0,0\n5,0,0,0,0,0,0\n",
            )
        },
        true,
    );
    check_damage(
        "truth.csv truncated row",
        "truth.csv",
        |d| {
            write(
                d.join("truth.csv"),
                "seq,nx,ny,nz,d_m,pitch_rad,roll_rad,height_m\n0,1,2\n",
            )
        },
        true,
    );
}

#[test]
fn broken_frames_are_a_clear_error() {
    check_damage(
        "missing color",
        "color/000001.png",
        |d| std::fs::remove_file(d.join("color/000001.png")).expect("rm"),
        false,
    );
    check_damage(
        "missing depth",
        "depth/000002.png",
        |d| std::fs::remove_file(d.join("depth/000002.png")).expect("rm"),
        false,
    );
    check_damage(
        "truncated depth",
        "depth/000001.png",
        |d| {
            let p = d.join("depth/000001.png");
            let b = std::fs::read(&p).expect("read");
            std::fs::write(&p, &b[..b.len() / 2]).expect("truncate");
        },
        false,
    );
    check_damage(
        "not a png",
        "color/000000.png",
        |d| write(d.join("color/000000.png"), "hello"),
        false,
    );
    check_damage(
        "8-bit depth",
        "depth/000000.png",
        |d| {
            image::save_buffer(
                d.join("depth/000000.png"),
                &[0u8; 64 * 48],
                64,
                48,
                image::ExtendedColorType::L8,
            )
            .expect("png");
        },
        false,
    );
    check_damage(
        "wrong depth size",
        "depth/000000.png",
        |d| {
            image::save_buffer(
                d.join("depth/000000.png"),
                &[0u8; 32 * 48 * 2],
                32,
                48,
                image::ExtendedColorType::L16,
            )
            .expect("png");
        },
        false,
    );
    check_damage(
        "wrong color size",
        "color/000001.png",
        |d| {
            image::save_buffer(
                d.join("color/000001.png"),
                &[0u8; 64 * 40 * 3],
                64,
                40,
                image::ExtendedColorType::Rgb8,
            )
            .expect("png");
        },
        false,
    );
    check_damage(
        "16-bit color",
        "color/000000.png",
        |d| {
            image::save_buffer(
                d.join("color/000000.png"),
                &[0u8; 64 * 48 * 6],
                64,
                48,
                image::ExtendedColorType::Rgb16,
            )
            .expect("png");
        },
        false,
    );
    check_damage(
        "missing truth labels",
        "truth/000001.png",
        |d| std::fs::remove_file(d.join("truth/000001.png")).expect("rm"),
        false,
    );
    check_damage(
        "truth row missing",
        "truth.csv",
        |d| {
            let t = std::fs::read_to_string(d.join("truth.csv")).expect("read");
            let t: String = t.lines().take(2).map(|l| format!("{l}\n")).collect();
            write(d.join("truth.csv"), &t);
        },
        false,
    );
}

#[test]
fn replay_without_truth_says_so() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let rec = small_recording(tmp.path());
    std::fs::remove_file(rec.join("truth.csv")).expect("rm");
    let mut src = ReplaySource::open(&rec, Pacing::AsFastAsPossible).expect("open");
    assert!(!src.has_truth());
    let (mut f, mut t) = (Frame::default(), Truth::default());
    let err = src.next_with_truth(&mut f, &mut t).expect_err("no truth");
    assert!(
        matches!(err, IngestError::Io { .. }) && err.to_string().contains("truth.csv"),
        "{err}"
    );
}
