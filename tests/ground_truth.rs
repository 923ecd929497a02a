//! The ground-plane stage on the synthetic camera's rooms (ballbot-like motion, IMU at 200 Hz,
//! D455-like noise, tables, furniture, walls, small objects) against its per-pixel truth, across
//! seeds and both D455 resolutions. Thresholds are asserted.

use glam::Vec3;
use mosts::cloud::{GroundConfig, GroundOutput, GroundStage, Label};
use mosts::ingest::attitude::AttitudeConfig;
use mosts::ingest::synthetic::{class, SyntheticCamera, SyntheticConfig, Truth};
use mosts::ingest::{Frame, Next};

#[derive(Debug, Default)]
struct Worst {
    normal_deg: f32,
    height_m: f32,
    iou: f64,
    high_ground: f64,
    obstacle_missed: f64,
}

fn height_above_truth(frame: &Frame, truth: &Truth, i: usize) -> Option<f32> {
    let k = frame.intrinsics;
    let raw = frame.depth.data[i];
    if raw == 0 {
        return None;
    }
    let z = raw as f32 * frame.depth.scale_m;
    let (u, v) = ((i % k.width as usize) as f32, (i / k.width as usize) as f32);
    let p = Vec3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
    Some(truth.floor_normal.dot(p) + truth.floor_d_m)
}

fn run_sequence(seed: u64, width: u32, frames: u64, worst: &mut Worst) {
    let scfg = SyntheticConfig {
        seed,
        width,
        paced: false,
        ..SyntheticConfig::default()
    };
    let mut cam = SyntheticCamera::new(&scfg).expect("camera");
    let k = scfg.intrinsics();
    let cfg = GroundConfig::default();
    let mut out = GroundOutput::new(&cfg, &k);
    let mut stage = GroundStage::new(cfg, AttitudeConfig::default(), k).expect("stage");
    let mut frame = Frame::default();
    let mut truth = Truth::default();
    for f in 0..frames {
        if cam.render_into(&mut frame, &mut truth).expect("render") == Next::End {
            break;
        }
        stage.process(&frame, &mut out).expect("process");
        let what = format!("seed {seed} {width}px frame {f} status {}", out.status);
        let plane = out.plane.unwrap_or_else(|| panic!("{what}: no plane"));
        let err = plane.normal.angle_between(truth.floor_normal).to_degrees();
        let dh = (plane.d - truth.floor_d_m).abs();
        assert!(err < 2.0, "{what}: normal error {err} deg");
        assert!(
            dh < 0.04,
            "{what}: height {} vs truth {}",
            plane.d,
            truth.floor_d_m
        );
        // Floor IoU over pixels with depth; small objects (< 5 cm, invisible to depth by design:
        // the texture network's job) are left out of both sides.
        let (mut inter, mut uni) = (0usize, 0usize);
        let (mut high, mut high_ground) = (0usize, 0usize);
        let (mut obst, mut obst_missed) = (0usize, 0usize);
        for (i, (&t, &l)) in truth.labels.iter().zip(&out.labels).enumerate() {
            if t & class::NO_DEPTH_FLAG != 0 || t == class::SMALL_OBJECT {
                continue;
            }
            // Floor patches (other material, zero height) are floor to the ground stage.
            let is_floor = class::is_floor_plane(t);
            let is_ground = l == Label::Ground as u8;
            inter += (is_floor && is_ground) as usize;
            uni += (is_floor || is_ground) as usize;
            if !is_floor {
                let h = height_above_truth(&frame, &truth, i).unwrap_or(0.0);
                // Clearly off the floor (more than the largest ground threshold plus noise).
                if h > 0.10 {
                    high += 1;
                    high_ground += is_ground as usize;
                    if t == class::LARGE_OBSTACLE {
                        obst += 1;
                        obst_missed += (l != Label::Obstacle as u8) as usize;
                    }
                }
            }
        }
        let iou = inter as f64 / uni.max(1) as f64;
        let hg = high_ground as f64 / high.max(1) as f64;
        let om = obst_missed as f64 / obst.max(1) as f64;
        assert!(iou > 0.85, "{what}: floor IoU {iou}");
        assert!(
            hg < 0.002,
            "{what}: {hg} of the points 10 cm above the floor are ground"
        );
        assert!(
            om < 0.002,
            "{what}: {om} of the obstacle points 10 cm up missed"
        );
        worst.normal_deg = worst.normal_deg.max(err);
        worst.height_m = worst.height_m.max(dh);
        worst.iou = if f == 0 && worst.iou == 0.0 {
            iou
        } else {
            worst.iou.min(iou)
        };
        worst.high_ground = worst.high_ground.max(hg);
        worst.obstacle_missed = worst.obstacle_missed.max(om);
    }
}

#[test]
fn synthetic_rooms_across_seeds_848() {
    let mut w = Worst {
        iou: 1.0,
        ..Worst::default()
    };
    for seed in 1..=4 {
        run_sequence(seed, 848, 8, &mut w);
    }
    println!("848x480 worst: {w:?}");
}

#[test]
fn synthetic_rooms_across_seeds_640() {
    let mut w = Worst {
        iou: 1.0,
        ..Worst::default()
    };
    for seed in 11..=13 {
        run_sequence(seed, 640, 8, &mut w);
    }
    println!("640x480 worst: {w:?}");
}
