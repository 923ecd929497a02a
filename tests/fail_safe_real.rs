//! The fusion fail-safe on the real RGB-D frames of `../shared/rgbd/` with the embedded default
//! model: a reference cut from the frame's own floor in front of the camera keeps the network's
//! map (no fallback), a reference that matches nothing on the floor (pure black) makes the network
//! veto the floor in front, and the frame falls back to the geometry-only map, flagged. Skips with
//! a message when the shared folder is absent.

mod common;

use mosts::cloud::{GroundConfig, GroundOutput, GroundStage};
use mosts::eval::resolve_model;
use mosts::ingest::attitude::AttitudeConfig;
use mosts::ingest::rgbd::{open3d_samples, read_pair};
use mosts::nn::{EngineOptions, FailSafeConfig, NetworkConfig};
use mosts::pipeline::failsafe::{FailSafe, Verdict};
use mosts::pipeline::fusion::{fuse_geometry_only, ProbUpsampler};
use mosts::pipeline::stages::cache_reference;
use mosts::pipeline::StartReference;

/// The bottom-centre box the fail-safe watches (its default front region), cut from `img`.
fn front_crop(img: &image::RgbImage, cfg: &FailSafeConfig) -> image::RgbImage {
    let (w, h) = img.dimensions();
    let cw = (w as f32 * cfg.front_cols_fraction) as u32;
    let ch = (h as f32 * cfg.front_rows_fraction) as u32;
    image::imageops::crop_imm(img, (w - cw) / 2, h - ch, cw, ch).to_image()
}

#[test]
fn own_floor_keeps_the_network_and_a_foreign_reference_falls_back() {
    let Some(shared) = common::shared_dir() else {
        eprintln!("SKIPPED: no shared data folder (set MOSTS_SHARED or place ../shared)");
        return;
    };
    let samples = open3d_samples(&shared.join("rgbd/open3d"));
    if samples.is_empty() {
        eprintln!("SKIPPED: no RGB-D samples under {}", shared.display());
        return;
    }
    let Ok(mut engine) = resolve_model(None, &EngineOptions::default()) else {
        eprintln!("SKIPPED: this build embeds no default model");
        return;
    };
    let net = NetworkConfig::default();
    let threshold = net.threshold_for(engine.meta()).0;
    let fs_cfg = net.fail_safe.clone();
    let n = engine.input_size();
    let mut input = vec![0.0f32; n * n * 3];
    let (mut kept, mut fell_back) = (0, 0);
    for (name, color, depth, format) in samples.iter().filter(|s| !s.0.starts_with("sequence")) {
        let frame = read_pair(color, depth, *format, 525.0, 525.0, 319.5, 239.5).expect("pair");
        let k = frame.intrinsics;
        let gcfg = GroundConfig::default();
        let mut out = GroundOutput::new(&gcfg, &k);
        let mut stage = GroundStage::new(gcfg, AttitudeConfig::default(), k).expect("stage");
        stage.process(&frame, &mut out).expect("ground");
        if out.plane.is_none() {
            continue;
        }
        let rgb = image::RgbImage::from_raw(
            frame.color.width,
            frame.color.height,
            frame.color.data.clone(),
        )
        .expect("rgb");
        let fs = FailSafe::new(&fs_cfg, k.width, k.height);
        let mut up = ProbUpsampler::new(k.width, k.height, n as u32);
        let mut classes = vec![0u8; out.labels.len()];
        let mut geometry = vec![0u8; out.labels.len()];
        fuse_geometry_only(&out.labels, &mut geometry);
        let mut run = |reference: image::RgbImage, classes: &mut Vec<u8>| -> Verdict {
            let r = StartReference {
                id: 1,
                images: vec![reference],
            };
            cache_reference(&mut engine, &r).expect("reference");
            let m = &out.masked_net;
            engine
                .prepare_rgb8(&m.data, m.width as usize, m.height as usize, &mut input)
                .expect("prepare");
            let p = engine.forward_query(&input).expect("forward");
            fs.fuse(&mut up, &out.labels, p, threshold, classes).0
        };
        let own = run(front_crop(&rgb, &fs_cfg), &mut classes);
        let black = run(image::RgbImage::new(128, 128), &mut classes);
        println!("{name}: own floor {own:?}; black reference {black:?}");
        if black.fallback() {
            assert_eq!(
                classes, geometry,
                "{name}: a fallback publishes geometry only"
            );
        }
        kept += usize::from(!own.fallback());
        fell_back += usize::from(black.fallback());
        assert!(
            !own.fallback(),
            "{name}: the frame's own floor triggered the fail-safe"
        );
    }
    assert!(kept >= 2, "own-floor references ran on {kept} real frames");
    assert!(
        fell_back >= 1,
        "a black reference vetoed the front floor on none of the real frames"
    );
}
