//! A DAS folder ([`super::das`]) made from the synthetic camera and the ground stage.
//!
//! Per scene (one synthetic room, seed `seed + k` for scene `k`): `frames` frames of the camera
//! are rendered, each goes through the ground stage with its IMU samples, and the folder gets
//! * `query/NNNNNN.png`: the ground stage's masked image (camera resolution, non-ground black);
//! * `ground/NNNNNN.png`: its ground mask (255 ground);
//! * `label/NNNNNN.png`: the truth, 255 where the pixel shows the floor (with or without a depth
//!   measurement), 0 on floor patches (flat rugs, mats, spills of another material, when
//!   `synthetic.floor_patches_per_room` > 0), small objects, large obstacles, walls and everything
//!   else;
//! * `reference.png`: the room's floor texture itself, a `reference_extent_m` square patch around
//!   the centre of the camera's path sampled at `reference_px` pixels (the renderer's mip
//!   selection) and shaded as the renderer shades open floor (no objects, no ambient occlusion).
//!
//! Deterministic: the same options give the same files.

use std::path::Path;

use super::{write_png, EvalError};
use crate::cloud::{GroundConfig, GroundOutput, GroundStage};
use crate::ingest::attitude::AttitudeConfig;
use crate::ingest::synthetic::{class, SyntheticCamera, SyntheticConfig, Truth};
use crate::ingest::{Frame, Next, Source};

/// Shading of open floor in the synthetic renderer: ambient 0.6 plus 0.42 times the cosine
/// between the floor normal (0, 0, 1) and its light direction (0.3, 0.2, 1) normalised.
const OPEN_FLOOR_SHADE: f32 = 0.6 + 0.42 / 1.063_014_6;

/// Options of [`make_synthetic_das`].
#[derive(Debug, Clone)]
pub struct SyntheticDasOptions {
    /// Camera and room settings (`seed` and `frames` are overridden per scene).
    pub synthetic: SyntheticConfig,
    /// Ground-stage settings.
    pub ground: GroundConfig,
    /// Attitude-filter settings.
    pub attitude: AttitudeConfig,
    /// Number of rooms.
    pub scenes: usize,
    /// Frames per room.
    pub frames: u64,
    /// Seed of the first room (room `k` uses `seed + k`).
    pub seed: u64,
    /// Reference side, pixels.
    pub reference_px: usize,
    /// Side of the floor patch the reference shows, metres.
    pub reference_extent_m: f32,
}

impl Default for SyntheticDasOptions {
    fn default() -> Self {
        Self {
            synthetic: SyntheticConfig::default(),
            ground: GroundConfig::default(),
            attitude: AttitudeConfig::default(),
            scenes: 1,
            frames: 10,
            seed: 1,
            reference_px: 256,
            reference_extent_m: 1.0,
        }
    }
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticDasSummary {
    /// Scene folder names.
    pub scenes: Vec<String>,
    /// Frames written in all.
    pub frames: u64,
    /// Fraction of label pixels that are drivable.
    pub drivable_fraction: f64,
    /// Fraction of the floor-plane pixels (open floor and floor patches, with or without depth)
    /// that show a floor patch.
    pub floor_patch_fraction: f64,
}

/// The drivable label of a truth image: 255 on open floor (with or without depth), else 0 (floor
/// patches of another material are floor geometrically but not drivable).
pub fn drivable_label(truth: &Truth, out: &mut Vec<u8>) {
    out.clear();
    out.extend(
        truth
            .labels
            .iter()
            .map(|&l| if class::is_drivable(l) { 255 } else { 0 }),
    );
}

/// Write the folder; `out` must not hold a DAS folder already (no file is overwritten).
pub fn make_synthetic_das(
    opts: &SyntheticDasOptions,
    out: &Path,
) -> Result<SyntheticDasSummary, EvalError> {
    if opts.scenes == 0 || opts.frames == 0 {
        return Err(EvalError::OutOfRange {
            field: "scenes x frames",
            value: format!("{} x {}", opts.scenes, opts.frames),
            expected: "at least one scene of at least one frame",
        });
    }
    if !(16..=4096).contains(&opts.reference_px)
        || !opts.reference_extent_m.is_finite()
        || opts.reference_extent_m <= 0.0
    {
        return Err(EvalError::OutOfRange {
            field: "reference",
            value: format!(
                "{} px over {} m",
                opts.reference_px, opts.reference_extent_m
            ),
            expected: "16-4096 px over a positive extent",
        });
    }
    let mkdir = |p: &Path| {
        std::fs::create_dir_all(p).map_err(|e| EvalError::Write {
            path: p.to_path_buf(),
            message: e.to_string(),
        })
    };
    let mut summary = SyntheticDasSummary {
        scenes: Vec::new(),
        frames: 0,
        drivable_fraction: 0.0,
        floor_patch_fraction: 0.0,
    };
    let (mut drivable, mut pixels) = (0u64, 0u64);
    let (mut plane, mut patch) = (0u64, 0u64);
    for k in 0..opts.scenes {
        let seed = opts.seed + k as u64;
        let name = format!("synthetic_{seed:04}");
        let dir = out.join(&name);
        if dir.join("reference.png").exists() {
            return Err(EvalError::Write {
                path: dir,
                message: "already holds a DAS scene; not overwritten".into(),
            });
        }
        for sub in ["query", "label", "ground"] {
            mkdir(&dir.join(sub))?;
        }
        let cfg = SyntheticConfig {
            seed,
            frames: opts.frames,
            paced: false,
            ..opts.synthetic.clone()
        };
        let mut cam = SyntheticCamera::new(&cfg).map_err(|e| EvalError::Stage(e.to_string()))?;
        let (reference, side) = floor_reference(&cam, opts.reference_px, opts.reference_extent_m);
        write_png(&dir.join("reference.png"), &reference, side, side, 3)?;
        let intrinsics = cam.info().intrinsics;
        let mut stage = GroundStage::new(opts.ground.clone(), opts.attitude.clone(), intrinsics)
            .map_err(|e| EvalError::Stage(e.to_string()))?;
        let mut ground_out = GroundOutput::new(&opts.ground, &intrinsics);
        let (mut frame, mut truth) = (Frame::default(), Truth::default());
        let (mut label, mut mask) = (Vec::new(), Vec::new());
        while cam
            .render_into(&mut frame, &mut truth)
            .map_err(|e| EvalError::Stage(e.to_string()))?
            == Next::Frame
        {
            stage
                .process(&frame, &mut ground_out)
                .map_err(|e| EvalError::Stage(e.to_string()))?;
            let (w, h) = (frame.color.width as usize, frame.color.height as usize);
            let file = format!("{:06}.png", frame.seq);
            let masked = &ground_out.masked;
            write_png(&dir.join("query").join(&file), &masked.data, w, h, 3)?;
            ground_out.ground_mask_into(&mut mask);
            write_png(&dir.join("ground").join(&file), &mask, w, h, 1)?;
            drivable_label(&truth, &mut label);
            write_png(&dir.join("label").join(&file), &label, w, h, 1)?;
            drivable += label.iter().filter(|&&v| v != 0).count() as u64;
            pixels += label.len() as u64;
            for &l in &truth.labels {
                plane += u64::from(class::is_floor_plane(l));
                patch += u64::from(l & !class::NO_DEPTH_FLAG == class::FLOOR_PATCH);
            }
            summary.frames += 1;
        }
        summary.scenes.push(name);
    }
    summary.drivable_fraction = drivable as f64 / pixels.max(1) as f64;
    summary.floor_patch_fraction = patch as f64 / plane.max(1) as f64;
    Ok(summary)
}

/// The room's floor texture over a `extent_m` square around the path centre, `px` pixels a side.
fn floor_reference(cam: &SyntheticCamera, px: usize, extent_m: f32) -> (Vec<u8>, usize) {
    let scene = cam.scene();
    let texture = &scene.materials[scene.floor_material];
    let step = extent_m / px as f32;
    let x0 = scene.path_center.x - 0.5 * extent_m;
    let y0 = scene.path_center.y - 0.5 * extent_m;
    let mut rgb = Vec::with_capacity(px * px * 3);
    for y in 0..px {
        for x in 0..px {
            let s = x0 + (x as f32 + 0.5) * step;
            let t = y0 + (y as f32 + 0.5) * step;
            let texel = texture.sample(s.max(0.0), t.max(0.0), step);
            rgb.extend(
                texel
                    .iter()
                    .map(|&c| (c as f32 * OPEN_FLOOR_SHADE).round().min(255.0) as u8),
            );
        }
    }
    (rgb, px)
}
