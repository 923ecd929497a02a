//! `mosts import`: convert a recording in another layout into the replay format
//! (`mosts::ingest::import`): a TUM RGB-D sequence (`--tum`) or a folder of colour / depth pairs
//! (`--pairs`). The output appears complete or not at all.

use std::path::PathBuf;

use anyhow::{bail, Context};
use mosts::ingest::import::{pairs, tum, ImportReport};

use super::ground::parse_floats;

/// Arguments of `mosts import`.
#[derive(Debug, clap::Args)]
#[command(
    group(clap::ArgGroup::new("input").required(true).args(["tum", "pairs"])),
    after_help = "Examples:\n  \
mosts import --tum rgbd_dataset_freiburg1_desk --out fr1_desk\n  \
mosts import --pairs sequence --out seq --depth-scale 0.001 --intrinsics 525,525,319.5,239.5\n  \
mosts demo --source replay:seq --out demo-seq"
)]
pub struct Args {
    /// A TUM RGB-D sequence: rgb.txt, depth.txt, optional accelerometer.txt (no gyroscope), depth
    /// PNGs in 1/5000 m. Intrinsics default to TUM's calibration of the Kinect named by
    /// `freiburg1|2|3` in the directory name (fr1 517.3,516.5,318.6,255.3; fr2
    /// 520.9,521.0,325.1,249.7; fr3 535.4,539.2,320.1,247.6), else the ROS default
    /// 525,525,319.5,239.5. Colour and depth are paired by nearest stamp within 20 ms.
    #[arg(long, value_name = "DIR")]
    pub tum: Option<PathBuf>,
    /// A folder with color/*.png|jpg and depth/*.png of matching names (needs --depth-scale and
    /// --intrinsics).
    #[arg(long, value_name = "DIR")]
    pub pairs: Option<PathBuf>,
    /// The recording to write (must not exist or be empty, unless --force).
    #[arg(long, value_name = "REPLAY")]
    pub out: PathBuf,
    /// Pinhole intrinsics of the registered images in pixels.
    #[arg(long, value_name = "fx,fy,cx,cy", value_parser = parse_floats::<4>)]
    pub intrinsics: Option<[f32; 4]>,
    /// Metres per depth unit of the pairs' 16-bit depth PNGs (millimetres: 0.001).
    #[arg(long, value_name = "S")]
    pub depth_scale: Option<f32>,
    /// Frame rate of the pairs, Hz (their stamps are made from it).
    #[arg(long, value_name = "F", default_value_t = 30.0)]
    pub fps: f32,
    /// Replace an existing non-empty --out.
    #[arg(long)]
    pub force: bool,
}

/// Run `mosts import`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let (input, report) = if let Some(dir) = &args.tum {
        if args.depth_scale.is_some() {
            bail!("--depth-scale applies to --pairs; TUM depth is always 1/5000 m");
        }
        let opts = tum::TumOptions {
            intrinsics: args.intrinsics,
            force: args.force,
            ..tum::TumOptions::default()
        };
        let r = tum::import(dir, &args.out, &opts)
            .with_context(|| format!("importing the TUM sequence {}", dir.display()))?;
        (dir, r)
    } else if let Some(dir) = &args.pairs {
        let (Some(depth_scale_m), Some(intrinsics)) = (args.depth_scale, args.intrinsics) else {
            bail!("--pairs needs --depth-scale S and --intrinsics fx,fy,cx,cy");
        };
        let opts = pairs::PairsOptions {
            depth_scale_m,
            intrinsics,
            fps: args.fps,
            force: args.force,
        };
        let r = pairs::import(dir, &args.out, &opts)
            .with_context(|| format!("importing the pairs under {}", dir.display()))?;
        (dir, r)
    } else {
        bail!("pass --tum DIR or --pairs DIR");
    };
    print_report(input, &report, t0.elapsed().as_secs_f64());
    Ok(())
}

fn print_report(input: &std::path::Path, r: &ImportReport, seconds: f64) {
    let k = r.intrinsics;
    println!(
        "imported {} frames {}x{} from {} into {} in {seconds:.1} s",
        r.frames,
        k.width,
        k.height,
        input.display(),
        r.out.display()
    );
    println!(
        "intrinsics {} (fx,fy,cx,cy = {},{},{},{}), {:.2} fps",
        r.intrinsics_source, k.fx, k.fy, k.cx, k.cy, r.fps
    );
    if r.max_pair_dt_ns > 0 || r.unmatched_color > 0 || r.unmatched_depth > 0 {
        println!(
            "pairs: largest colour-depth stamp difference {:.1} ms; {} colour and {} depth \
             images left unpaired",
            r.max_pair_dt_ns as f64 * 1e-6,
            r.unmatched_color,
            r.unmatched_depth
        );
    }
    if r.imu_samples > 0 || r.imu_after_last_frame > 0 {
        println!(
            "IMU: {} accelerometer samples (no gyroscope){}",
            r.imu_samples,
            if r.imu_after_last_frame > 0 {
                format!(", {} after the last frame left out", r.imu_after_last_frame)
            } else {
                String::new()
            }
        );
    }
}
