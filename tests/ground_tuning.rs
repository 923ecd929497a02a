//! Measurement behind the outlier-removal and range defaults (`cargo test --release --test
//! ground_tuning -- --ignored --nocapture`): for each setting, over synthetic rooms with truth, the
//! plane error, the share of RANSAC candidates that are true floor, and the stage's mean time per
//! frame (noisy on a shared machine: compare rows of one run only).

use mosts::cloud::{GroundConfig, GroundOutput, GroundStage};
use mosts::ingest::attitude::AttitudeConfig;
use mosts::ingest::synthetic::{SyntheticCamera, SyntheticConfig, Truth};
use mosts::ingest::Frame;

#[test]
#[ignore = "measurement, prints a table"]
fn outlier_and_range_settings() {
    let mut seqs = Vec::new();
    for seed in 1..=4u64 {
        let mut frames = Vec::new();
        let scfg = SyntheticConfig {
            seed,
            paced: false,
            ..SyntheticConfig::default()
        };
        let mut cam = SyntheticCamera::new(&scfg).expect("camera");
        let mut truth = Truth::default();
        for _ in 0..6 {
            let mut f = Frame::default();
            cam.render_into(&mut f, &mut truth).expect("render");
            frames.push((f, truth.clone()));
        }
        seqs.push(frames);
    }
    println!(
        "radius_m k max_range_m stride | mean_err_deg max_err_deg | cand/voxel | voxels | mean_ms (total) voxel+outlier_ms"
    );
    for &(r, k, range, stride) in &[
        (0.0f32, 0u32, 5.0f32, 2u32),
        (0.03, 1, 5.0, 2),
        (0.03, 2, 5.0, 2),
        (0.03, 3, 5.0, 2),
        (0.05, 2, 5.0, 2),
        (0.05, 3, 5.0, 2),
        (0.04, 2, 5.0, 2),
        (0.05, 2, 4.0, 2),
        (0.03, 2, 5.0, 3),
        (0.03, 2, 5.0, 4),
        (0.05, 2, 5.0, 3),
        (0.05, 2, 5.0, 4),
        (0.05, 1, 5.0, 4),
    ] {
        let cfg = GroundConfig {
            outlier_radius_m: r,
            outlier_min_neighbors: k,
            fit_max_range_m: range,
            fit_stride_px: stride,
            ..GroundConfig::default()
        };
        let kk = seqs[0][0].0.intrinsics;
        let mut out = GroundOutput::new(&cfg, &kk);
        let mut stage = GroundStage::new(cfg, AttitudeConfig::default(), kk).expect("stage");
        let (mut sum_err, mut max_err, mut n) = (0.0f32, 0.0f32, 0);
        let (mut t_total, mut t_outlier) = (0u64, 0u64);
        let (mut cands, mut voxels) = (0usize, 0usize);
        for (f, t) in seqs.iter().flat_map(|s| s.iter()) {
            if f.seq == 0 {
                stage.reset(); // a new room: no prior, no attitude
            }
            stage.process(f, &mut out).expect("process");
            let e = out.plane.map_or(90.0, |p| {
                p.normal.angle_between(t.floor_normal).to_degrees()
            });
            sum_err += e;
            max_err = max_err.max(e);
            n += 1;
            t_total += out.timings.total_ns;
            t_outlier += out.timings.outlier_ns + out.timings.voxel_ns;
            cands += out.counts.candidates;
            voxels += out.counts.voxels;
        }
        println!(
            "{r:.2} {k} {range:.1} {stride} | {:.3} {:.3} | {:.3} | {} | {:.2} {:.2}",
            sum_err / n as f32,
            max_err,
            cands as f64 / voxels as f64,
            voxels / n,
            t_total as f64 * 1e-6 / n as f64,
            t_outlier as f64 * 1e-6 / n as f64
        );
    }
}
