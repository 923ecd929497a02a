//! A DAS folder ([`super::das`]) made from the real RGB-D frames of Open3D's sample data
//! (`../shared/rgbd/open3d/`: the TUM, SUN RGB-D and NYU Depth v2 frames; the living-room
//! sequence is rendered, not photographed, and is left out).
//!
//! One scene per frame, each frame through the ground stage (no IMU: the stage assumes a level
//! camera and finds the tilt, as `mosts ground` does), and the folder gets
//! * `query/000000.png`: the ground stage's masked image (what the pipeline's network sees), or
//!   with `full_frame` the whole colour frame (the network alone, as a planner without the ground
//!   stage would run it);
//! * `ground/000000.png`: the ground mask (255 ground);
//! * `label/000000.png`: the truth, 255 on the floor. These frames hold no flat obstacle (no rug,
//!   mat or other floor material), so the floor is what geometry finds: a pixel with depth within
//!   the ground stage's band of the fitted plane. The label therefore equals the ground mask, the
//!   ground plane alone scores 100 by construction, and the set measures two things: the network
//!   alone against the real floor, and how much real floor the network wrongly vetoes behind the
//!   ground stage (the cost of the network in the pipeline);
//! * `ignore/000000.png`: 255 where the frame has no depth (its truth unknown: the sensor's border
//!   strips, black or shiny surfaces, the far end of a corridor), left out of every score;
//! * `reference.png`: the floor square in front of the camera that a robot would take
//!   ([`crate::pipeline::floor_reference::find_floor_crop`], as `mosts demo
//!   --reference-from-frame`).
//!
//! Deterministic: the same frames and options give the same files.

use std::path::Path;

use super::{write_png, EvalError};
use crate::cloud::{GroundConfig, GroundOutput, GroundStage, Label};
use crate::ingest::attitude::AttitudeConfig;
use crate::ingest::rgbd::{open3d_samples, primesense_intrinsics, read_pair};
use crate::pipeline::floor_reference::{cut, find_floor_crop, FloorCrop};

/// Options of [`make_rgbd_das`].
#[derive(Debug, Clone, Default)]
pub struct RgbdDasOptions {
    /// Ground-stage settings.
    pub ground: GroundConfig,
    /// Attitude-filter settings.
    pub attitude: AttitudeConfig,
    /// Write the whole colour frame as the query instead of the masked image.
    pub full_frame: bool,
}

/// One frame written by [`make_rgbd_das`].
#[derive(Debug, Clone, PartialEq)]
pub struct RgbdDasFrame {
    /// Scene folder name (the sample's name, lower case).
    pub scene: String,
    /// Share of the frame's pixels labelled floor.
    pub floor_fraction: f64,
    /// Share of the frame's pixels without depth (ignored).
    pub ignored_fraction: f64,
    /// Where the reference was cut.
    pub reference: FloorCrop,
}

/// Write the DAS folder of the real frames under `open3d_dir` into `out` (created; an existing
/// scene is an error, never overwritten). Errors name the file: a missing folder or frame set,
/// unreadable frames, a frame without a floor plane or without a floor square in front.
pub fn make_rgbd_das(
    open3d_dir: &Path,
    opts: &RgbdDasOptions,
    out: &Path,
) -> Result<Vec<RgbdDasFrame>, EvalError> {
    let samples: Vec<_> = open3d_samples(open3d_dir)
        .into_iter()
        .filter(|s| !s.0.starts_with("sequence"))
        .collect();
    if samples.is_empty() {
        return Err(EvalError::Missing {
            what: "real RGB-D frames (TUM_color.png / TUM_depth.png, SUN_..., NYU_...) in",
            path: open3d_dir.to_path_buf(),
        });
    }
    let mkdir = |p: &Path| {
        std::fs::create_dir_all(p).map_err(|e| EvalError::Write {
            path: p.to_path_buf(),
            message: e.to_string(),
        })
    };
    let pinhole = primesense_intrinsics();
    let mut written = Vec::new();
    for (name, color_path, depth_path, format) in samples {
        let scene = name.to_ascii_lowercase();
        let dir = out.join(&scene);
        if dir.join("reference.png").exists() {
            return Err(EvalError::Write {
                path: dir,
                message: "already holds a DAS scene; not overwritten".into(),
            });
        }
        let (fx, fy, cx, cy) = (pinhole.fx, pinhole.fy, pinhole.cx, pinhole.cy);
        let frame = read_pair(&color_path, &depth_path, format, fx, fy, cx, cy).map_err(|e| {
            EvalError::Read {
                path: color_path.clone(),
                message: e.to_string(),
            }
        })?;
        let k = frame.intrinsics;
        let mut stage = GroundStage::new(opts.ground.clone(), opts.attitude.clone(), k)
            .map_err(|e| EvalError::Stage(e.to_string()))?;
        let mut g = GroundOutput::new(&opts.ground, &k);
        stage
            .process(&frame, &mut g)
            .map_err(|e| EvalError::Stage(e.to_string()))?;
        if g.plane.is_none() {
            return Err(EvalError::Format {
                path: depth_path,
                message: format!(
                    "the ground stage found no floor plane ({})",
                    g.status.names().collect::<Vec<_>>().join(", ")
                ),
            });
        }
        let (w, h) = (k.width as usize, k.height as usize);
        let crop =
            find_floor_crop(&g.labels, k.width, k.height).ok_or_else(|| EvalError::Format {
                path: depth_path.clone(),
                message: "no square of floor in front of the camera for the reference".into(),
            })?;
        let reference = cut(&frame.color, crop).ok_or_else(|| EvalError::Format {
            path: color_path.clone(),
            message: "the floor square lies outside the colour image".into(),
        })?;
        for sub in ["query", "label", "ground", "ignore"] {
            mkdir(&dir.join(sub))?;
        }
        let side = crop.side as usize;
        write_png(
            &dir.join("reference.png"),
            reference.as_raw(),
            side,
            side,
            3,
        )?;
        let file = "000000.png";
        let query = if opts.full_frame {
            &frame.color.data
        } else {
            &g.masked.data
        };
        write_png(&dir.join("query").join(file), query, w, h, 3)?;
        let mut mask = Vec::new();
        g.ground_mask_into(&mut mask);
        write_png(&dir.join("ground").join(file), &mask, w, h, 1)?;
        write_png(&dir.join("label").join(file), &mask, w, h, 1)?;
        let ignore: Vec<u8> = g
            .labels
            .iter()
            .map(|&l| if l == Label::NoDepth as u8 { 255 } else { 0 })
            .collect();
        write_png(&dir.join("ignore").join(file), &ignore, w, h, 1)?;
        let n = (w * h).max(1) as f64;
        written.push(RgbdDasFrame {
            scene,
            floor_fraction: mask.iter().filter(|&&v| v != 0).count() as f64 / n,
            ignored_fraction: ignore.iter().filter(|&&v| v != 0).count() as f64 / n,
            reference: crop,
        });
    }
    Ok(written)
}
