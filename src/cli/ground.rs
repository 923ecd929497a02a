//! `mosts ground`: run the ground-plane stage on one RGB-D frame and write the ground mask, the
//! masked image, overlays and a JSON report with the plane, counts, status and step timings.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use glam::Vec3;
use mosts::cloud::{GroundOutput, GroundStage, StepTimes};
use mosts::config::Config;
use mosts::ingest::attitude::pitch_roll_deg;
use mosts::ingest::rgbd::{read_pair, DepthFormat};
use mosts::util::stats::{median, percentile};
use mosts::viz::ground::{grid_panel, ground_overlay, save_png};
use serde_json::json;

/// Arguments of `mosts ground`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  mosts ground --color TUM_color.png --depth TUM_depth.png \
--depth-format tum --intrinsics 525,525,319.5,239.5 --overlay out.png --json out.json\n  \
mosts ground --color c.png --depth d.png --depth-scale 0.001 --intrinsics 425,425,424,240 \
--gravity 0,9.81,1.2 --repeat 200"
)]
pub struct Args {
    /// Color image (PNG, JPEG or PPM), registered to the depth image.
    #[arg(long, value_name = "C.png")]
    pub color: PathBuf,
    /// Depth image: 16-bit PNG (0 = no measurement), or NYU's little-endian PGM.
    #[arg(long, value_name = "D.png")]
    pub depth: PathBuf,
    /// Metres per depth unit of a plain 16-bit depth image (RealSense: 0.001, TUM: 0.0002).
    #[arg(long, value_name = "S")]
    pub depth_scale: Option<f32>,
    /// Depth encoding shortcut instead of --depth-scale: tum (raw/5000), sun (bit-rotated mm),
    /// nyu (little-endian PGM disparity), sequence (mm).
    #[arg(long, value_name = "tum|sun|nyu|sequence")]
    pub depth_format: Option<DepthFormat>,
    /// Pinhole intrinsics of the depth image in pixels: fx,fy,cx,cy.
    #[arg(long, value_name = "fx,fy,cx,cy", value_parser = parse_floats::<4>)]
    pub intrinsics: [f32; 4],
    /// Gravity direction in the camera frame (x right, y down, z forward), pointing DOWN towards
    /// the floor, any length (e.g. the negated accelerometer reading at rest). Without it the
    /// camera is assumed level and the fit finds the tilt (up to ground.max_tilt_no_imu_deg).
    #[arg(long, value_name = "gx,gy,gz", value_parser = parse_floats::<3>)]
    pub gravity: Option<[f32; 3]>,
    /// Configuration file (its [ground] and [attitude] sections are used); default: built-in.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Write the ground mask: 8-bit PNG, 255 = ground, 0 = not ground, depth image size.
    #[arg(long, value_name = "OUT.png")]
    pub ground_mask: Option<PathBuf>,
    /// Write the masked color image (non-ground pixels black) at camera resolution.
    #[arg(long, value_name = "OUT.png")]
    pub masked: Option<PathBuf>,
    /// Write the masked image at the network's input size (ground.network_size_px, 256).
    #[arg(long, value_name = "OUT.png")]
    pub masked_net: Option<PathBuf>,
    /// Write an overlay for people: ground blue, obstacles red, next to the obstacle grid.
    #[arg(long, value_name = "OUT.png")]
    pub overlay: Option<PathBuf>,
    /// Write the obstacle grid as an image (forward up; unknown grey, free white, occupied red).
    #[arg(long, value_name = "OUT.png")]
    pub grid: Option<PathBuf>,
    /// Write a JSON report: plane (camera frame, normal up), counts, status, timings in ms.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// Run the stage N times on the frame after one warm-up (each run starts without a prior,
    /// like a first frame) and report median and p90 timings.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub repeat: u32,
}

/// Parse `N` comma-separated numbers (`--intrinsics 525,525,319.5,239.5`).
pub fn parse_floats<const N: usize>(s: &str) -> Result<[f32; N], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!("expected {N} comma-separated numbers, got '{s}'"));
    }
    let mut out = [0.0f32; N];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p.parse().map_err(|_| format!("'{p}' is not a number"))?;
    }
    Ok(out)
}

/// Run `mosts ground`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let format = match (args.depth_format, args.depth_scale) {
        (Some(_), Some(_)) => bail!("pass either --depth-scale or --depth-format, not both"),
        (Some(f), None) => f,
        (None, Some(s)) => {
            if !(s.is_finite() && s > 0.0) {
                bail!("--depth-scale {s}: must be a positive number of metres per unit");
            }
            DepthFormat::Raw { scale_m: s }
        }
        (None, None) => bail!("pass --depth-scale S or --depth-format tum|sun|nyu|sequence"),
    };
    let [fx, fy, cx, cy] = args.intrinsics;
    let cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    // The reader's message already names the file and the OS error; no cause chain needed.
    let mut frame = read_pair(&args.color, &args.depth, format, fx, fy, cx, cy)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    if frame.depth.data.iter().all(|&v| v == 0) {
        bail!(
            "{}: no valid depth (every pixel is 0), nothing to fit",
            args.depth.display()
        );
    }
    frame.seq = 0;
    let gravity = args.gravity.map(Vec3::from_array);
    if let Some(g) = gravity {
        if !g.is_finite() || g.length() < 1e-6 {
            bail!("--gravity {g}: must be a finite, non-zero vector");
        }
    }
    let k = frame.intrinsics;
    let mut out = GroundOutput::new(&cfg.ground, &k);
    let mut stage = GroundStage::new(cfg.ground.clone(), cfg.attitude.clone(), k)
        .context("setting up the ground-plane stage")?;

    let repeat = args.repeat.max(1) as usize;
    let mut samples: Vec<[u64; StepTimes::COUNT]> = Vec::with_capacity(repeat);
    if args.repeat > 1 {
        stage.process_with_gravity(&frame, gravity, &mut out)?; // warm-up
    }
    for _ in 0..repeat {
        stage.reset();
        stage.process_with_gravity(&frame, gravity, &mut out)?;
        samples.push(out.timings.as_array());
    }

    write_outputs(&args, &frame, &out)?;
    let report = report_json(&args, &out, &samples);
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&report).context("serialising the report")?;
        std::fs::write(p, text + "\n").with_context(|| format!("writing {}", p.display()))?;
    }
    print_summary(&out, &report);
    Ok(())
}

fn write_outputs(
    args: &Args,
    frame: &mosts::ingest::Frame,
    out: &GroundOutput,
) -> anyhow::Result<()> {
    let (w, h) = (frame.depth.width, frame.depth.height);
    if let Some(p) = &args.ground_mask {
        let mut mask = Vec::new();
        out.ground_mask_into(&mut mask);
        save_gray(p, w, h, mask)?;
    }
    if let Some(p) = &args.masked {
        save_rgb(p, w, h, out.masked.data.clone())?;
    }
    if let Some(p) = &args.masked_net {
        let m = &out.masked_net;
        save_rgb(p, m.width, m.height, m.data.clone())?;
    }
    if let Some(p) = &args.overlay {
        save_png(&ground_overlay(&frame.color, &out.labels, &out.grid)?, p)?;
    }
    if let Some(p) = &args.grid {
        save_png(
            &grid_panel(&out.grid, 4 * out.grid.width.max(out.grid.height))?,
            p,
        )?;
    }
    Ok(())
}

fn ensure_parent(p: &Path) -> anyhow::Result<()> {
    if let Some(d) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    Ok(())
}

fn save_gray(p: &Path, w: u32, h: u32, data: Vec<u8>) -> anyhow::Result<()> {
    ensure_parent(p)?;
    let img = image::GrayImage::from_raw(w, h, data).context("mask buffer size")?;
    img.save(p)
        .with_context(|| format!("writing {}", p.display()))
}

fn save_rgb(p: &Path, w: u32, h: u32, data: Vec<u8>) -> anyhow::Result<()> {
    ensure_parent(p)?;
    let img = image::RgbImage::from_raw(w, h, data).context("image buffer size")?;
    img.save(p)
        .with_context(|| format!("writing {}", p.display()))
}

fn report_json(
    args: &Args,
    out: &GroundOutput,
    samples: &[[u64; StepTimes::COUNT]],
) -> serde_json::Value {
    let plane = out.plane.map(|p| {
        let (pitch, roll) = pitch_roll_deg(-p.normal);
        json!({
            "normal": [p.normal.x, p.normal.y, p.normal.z],
            "d": p.d,
            "camera_height_m": p.d,
            "camera_pitch_deg": pitch,
            "camera_roll_deg": roll,
        })
    });
    let mut timings = serde_json::Map::new();
    for (i, name) in StepTimes::NAMES.iter().enumerate().rev() {
        let ms: Vec<f64> = samples.iter().map(|s| s[i] as f64 * 1e-6).collect();
        timings.insert(
            name.to_string(),
            json!({"median": median(&ms), "p90": percentile(&ms, 90.0)}),
        );
    }
    let (unknown, free, occupied) = out.grid.census();
    let c = &out.counts;
    json!({
        "color": args.color.display().to_string(),
        "depth": args.depth.display().to_string(),
        "width": out.masked.width,
        "height": out.masked.height,
        "plane": plane,
        "gravity_used": [out.gravity.x, out.gravity.y, out.gravity.z],
        "status": out.status.names().collect::<Vec<_>>(),
        "status_bits": out.status.0,
        "inliers": c.inliers,
        "counts": {
            "points": c.points,
            "voxels": c.voxels,
            "candidates": c.candidates,
            "seeds": c.seeds,
            "inliers": c.inliers,
            "hypotheses": c.hypotheses,
        },
        "pixels": {
            "ground": out.label_counts.ground,
            "obstacle": out.label_counts.obstacle,
            "no_depth": out.label_counts.no_depth,
        },
        "grid": {
            "width": out.grid.width,
            "height": out.grid.height,
            "resolution_m": out.grid.resolution_m,
            "origin_m": out.grid.origin_m,
            "frame": "x forward, y left, origin on the floor below the camera",
            "unknown": unknown,
            "free": free,
            "occupied": occupied,
        },
        "repeat": samples.len(),
        "timings_ms": timings,
    })
}

fn print_summary(out: &GroundOutput, report: &serde_json::Value) {
    match out.plane {
        Some(p) => println!(
            "plane: normal [{:.4}, {:.4}, {:.4}] d {:.3} m ({} inliers)",
            p.normal.x, p.normal.y, p.normal.z, p.d, out.counts.inliers
        ),
        None => println!("plane: none"),
    }
    println!("status: {}", out.status);
    println!(
        "pixels: ground {} obstacle {} no-depth {}",
        out.label_counts.ground, out.label_counts.obstacle, out.label_counts.no_depth
    );
    if let Some(t) = report["timings_ms"]["total"].as_object() {
        println!(
            "total: median {:.3} ms, p90 {:.3} ms over {} run(s)",
            t["median"].as_f64().unwrap_or(f64::NAN),
            t["p90"].as_f64().unwrap_or(f64::NAN),
            report["repeat"]
        );
    }
}
