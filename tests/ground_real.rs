//! The ground-plane stage on the real RGB-D frames in `../shared/rgbd/` (TUM, SUN, NYU, Open3D's
//! living-room sequence; no IMU: the camera is treated as level and the fit finds the tilt).
//! Skips with a message when the folder is absent. Overlays go to `target/ground_real/`.

mod common;

use std::path::PathBuf;

use mosts::cloud::{GroundConfig, GroundOutput, GroundStage, GroundStatus};
use mosts::ingest::attitude::AttitudeConfig;
use mosts::ingest::rgbd::{open3d_samples, read_pair};
use mosts::viz::ground::{ground_overlay, save_png};

#[test]
fn plausible_floor_on_every_real_frame() {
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
    let out_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/ground_real");
    let mut seq_stage: Option<(GroundStage, GroundOutput)> = None;
    for (name, color, depth, format) in &samples {
        let mut frame =
            read_pair(color, depth, *format, 525.0, 525.0, 319.5, 239.5).expect("read pair");
        let cfg = GroundConfig::default();
        let k = frame.intrinsics;
        // Single frames run on a fresh stage; the sequence frames share one (the prior carries).
        let is_seq = name.starts_with("sequence");
        let mut fresh = None;
        let (stage, out) = if is_seq {
            seq_stage.get_or_insert_with(|| {
                let out = GroundOutput::new(&cfg, &k);
                (
                    GroundStage::new(cfg.clone(), AttitudeConfig::default(), k).expect("stage"),
                    out,
                )
            })
        } else {
            let out = GroundOutput::new(&cfg, &k);
            fresh.insert((
                GroundStage::new(cfg, AttitudeConfig::default(), k).expect("stage"),
                out,
            ))
        };
        frame.seq = name.len() as u64;
        stage.process(&frame, out).expect("process");
        let overlay = ground_overlay(&frame.color, &out.labels, &out.grid).expect("overlay");
        save_png(&overlay, &out_dir.join(format!("{name}_overlay.png"))).expect("save");
        let plane = out
            .plane
            .unwrap_or_else(|| panic!("{name}: no plane ({})", out.status));
        let n = plane.normal;
        println!(
            "{name}: normal [{:.3}, {:.3}, {:.3}] d {:.3} m, tilt from camera up {:.1} deg, ground {} px, {}",
            n.x,
            n.y,
            n.z,
            plane.d,
            n.angle_between(glam::Vec3::NEG_Y).to_degrees(),
            out.label_counts.ground,
            out.status
        );
        assert!(out.status.contains(GroundStatus::IMU_MISSING));
        // A hand-held or robot camera 0.3-2 m above the floor, looking level or down: the floor
        // normal points up in the image (-y) and somewhat towards the camera (-z), never away.
        assert!(
            (0.3..=2.0).contains(&plane.d),
            "{name}: camera height {}",
            plane.d
        );
        assert!(
            n.y < -0.6,
            "{name}: normal {n} is not near the image's up direction"
        );
        assert!(
            n.z < 0.1,
            "{name}: normal {n} would mean the camera looks up"
        );
        assert!(
            out.label_counts.ground > 5_000,
            "{name}: only {} ground pixels",
            out.label_counts.ground
        );
    }
    println!("overlays written to {}", out_dir.display());
}
