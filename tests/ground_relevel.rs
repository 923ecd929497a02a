//! The ground stage without an IMU on steeply pitched cameras: the plane against an offline
//! RANSAC + SVD fit (`common::offline_fit`) on the real frames of `../shared/rgbd/` as recorded
//! and re-pitched to 44-50 degrees down, and against the truth on synthetic rooms seen by a camera
//! mounted 45 degrees down, all without IMU samples. Goals (issue 12): normal within 0.3 degrees,
//! ground-mask IoU at least 0.98. Real frames skip, saying so, when the shared folder is absent.

mod common;

use common::offline_fit::{ground_mask, iou, reference_fit, repitch, repitch_rotation};
use mosts::cloud::{GroundConfig, GroundOutput, GroundStage, GroundStatus, Plane};
use mosts::ingest::attitude::AttitudeConfig;
use mosts::ingest::rgbd::{open3d_samples, read_pair};
use mosts::ingest::synthetic::{SyntheticCamera, SyntheticConfig, Truth};
use mosts::ingest::{Frame, Next};

/// One frame on a fresh stage (no prior, no IMU: the level fallback and the re-levelling).
fn fit_fresh(frame: &Frame) -> GroundOutput {
    let cfg = GroundConfig::default();
    let k = frame.intrinsics;
    let mut out = GroundOutput::new(&cfg, &k);
    let mut stage = GroundStage::new(cfg, AttitudeConfig::default(), k).expect("stage");
    stage.process(frame, &mut out).expect("process");
    out
}

struct Score {
    angle_deg: f32,
    height_m: f32,
    iou: f64,
}

fn score(frame: &Frame, out: &GroundOutput, truth: &Plane) -> Score {
    let cfg = GroundConfig::default();
    let Some(p) = out.plane else {
        return Score {
            angle_deg: 180.0,
            height_m: f32::INFINITY,
            iou: 0.0,
        };
    };
    let mut mask = Vec::new();
    out.ground_mask_into(&mut mask);
    let want = ground_mask(
        frame,
        truth,
        cfg.ground_threshold_m,
        cfg.ground_threshold_per_m,
    );
    Score {
        angle_deg: p.normal.angle_between(truth.normal).to_degrees(),
        height_m: (p.d - truth.d).abs(),
        iou: iou(&mask, &want),
    }
}

fn pitch_deg(p: &Plane) -> f32 {
    // Camera forward (z) below the horizontal: the normal's z component is -sin(pitch).
    (-p.normal.z).clamp(-1.0, 1.0).asin().to_degrees()
}

#[test]
fn real_frames_without_imu_match_the_offline_fit_when_pitched_steeply() {
    let Some(shared) = common::shared_dir() else {
        eprintln!("SKIPPED: no shared data folder (set MOSTS_SHARED or place ../shared)");
        return;
    };
    let dir = shared.join("rgbd/open3d");
    let samples = open3d_samples(&dir);
    if samples.is_empty() {
        eprintln!("SKIPPED: no RGB-D samples under {}", dir.display());
        return;
    }
    let mut failures = Vec::new();
    let mut cases = 0;
    for (name, color, depth, format) in samples
        .iter()
        .filter(|s| !s.0.starts_with("sequence") || s.0.ends_with('0'))
    {
        let frame = read_pair(color, depth, *format, 525.0, 525.0, 319.5, 239.5).expect("read");
        let first = fit_fresh(&frame);
        let hint = first.plane.expect("a plane on the recorded frame").normal;
        let base = reference_fit(&frame, hint).expect("offline fit");
        let base_pitch = pitch_deg(&base);
        // As recorded, then pitched further down to about 44 degrees (the case) and
        // 50 (beyond the no-IMU tilt limit of the first fit: two refits; the floor left in view
        // is small, so the goal there is looser).
        for (target, max_deg, min_iou) in [
            (None, 0.3, 0.98),
            (Some(44.0f32), 0.3, 0.98),
            (Some(50.0), 0.5, 0.96),
        ] {
            let extra = target.map_or(0.0, |t| t - base_pitch);
            let f = if extra == 0.0 {
                frame.clone()
            } else {
                repitch(&frame, extra)
            };
            let hint = repitch_rotation(extra) * base.normal;
            let Some(truth) = reference_fit(&f, hint) else {
                println!("{name} +{extra:.1} deg: too little floor left in view for the offline fit, skipped");
                continue;
            };
            let out = fit_fresh(&f);
            assert!(out.status.contains(GroundStatus::IMU_MISSING));
            let s = score(&f, &out, &truth);
            cases += 1;
            println!(
                "{name} pitch {:.1} deg: stage vs offline {:.2} deg, {:.3} m, IoU {:.4} ({})",
                pitch_deg(&truth),
                s.angle_deg,
                s.height_m,
                s.iou,
                out.status
            );
            if s.angle_deg > max_deg || s.iou < min_iou {
                failures.push(format!(
                    "{name} pitch {:.1}: {:.2} deg, IoU {:.4}",
                    pitch_deg(&truth),
                    s.angle_deg,
                    s.iou
                ));
            }
        }
    }
    assert!(cases >= 8, "too few cases ({cases})");
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn synthetic_rooms_45_degrees_down_without_imu_find_the_true_floor() {
    let mut failures = Vec::new();
    for seed in 1..=6u64 {
        let scfg = SyntheticConfig {
            seed,
            width: 640,
            paced: false,
            mount_pitch_deg: 45.0,
            max_tilt_deg: 5.0,
            ..SyntheticConfig::default()
        };
        let mut cam = SyntheticCamera::new(&scfg).expect("camera");
        let k = scfg.intrinsics();
        let cfg = GroundConfig::default();
        let mut seq_out = GroundOutput::new(&cfg, &k);
        let mut seq_stage = GroundStage::new(cfg, AttitudeConfig::default(), k).expect("stage");
        let (mut frame, mut truth) = (Frame::default(), Truth::default());
        for f in 0..8 {
            if cam.render_into(&mut frame, &mut truth).expect("render") == Next::End {
                break;
            }
            frame.imu.clear();
            let want = Plane {
                normal: truth.floor_normal,
                d: truth.floor_d_m,
            };
            // The first frame of a run (fresh stage) and the running sequence (prior levelling).
            let fresh = fit_fresh(&frame);
            seq_stage.process(&frame, &mut seq_out).expect("process");
            for (what, out) in [("fresh", &fresh), ("sequence", &seq_out)] {
                let s = score(&frame, out, &want);
                println!(
                    "seed {seed} frame {f} {what}: pitch {:.1} deg, {:.2} deg, {:.3} m, IoU {:.4} ({})",
                    pitch_deg(&want),
                    s.angle_deg,
                    s.height_m,
                    s.iou,
                    out.status
                );
                if s.angle_deg > 0.3 || s.iou < 0.98 {
                    failures.push(format!(
                        "seed {seed} frame {f} {what}: {:.2} deg, IoU {:.4}",
                        s.angle_deg, s.iou
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn the_offline_fit_recovers_a_known_plane() {
    // A synthetic level room: the offline fit against the renderer's truth.
    let scfg = SyntheticConfig {
        seed: 3,
        width: 640,
        paced: false,
        ..SyntheticConfig::default()
    };
    let mut cam = SyntheticCamera::new(&scfg).expect("camera");
    let (mut frame, mut truth) = (Frame::default(), Truth::default());
    cam.render_into(&mut frame, &mut truth).expect("render");
    let p = reference_fit(&frame, truth.floor_normal).expect("fit");
    let err = p.normal.angle_between(truth.floor_normal).to_degrees();
    assert!(err < 0.2, "offline fit {err} deg from truth");
    assert!(
        (p.d - truth.floor_d_m).abs() < 0.005,
        "{} vs {}",
        p.d,
        truth.floor_d_m
    );
}
