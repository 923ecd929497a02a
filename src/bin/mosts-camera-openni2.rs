//! `mosts-camera-openni2`: publishes an OpenNI 2 camera (PrimeSense Carmine / Xtion, Orbbec
//! Astra, Kinect v1 through its OpenNI2 driver) into the camera input service
//! `<prefix>camera/frame`, for `mosts run --source shm`. Registered depth (hardware
//! depth-to-colour registration) and RGB8 colour, intrinsics from the colour stream's field of
//! view; no IMU. Runs until SIGINT / SIGTERM. Built with `--features openni2` (links libOpenNI2).

#[path = "camera_common/mod.rs"]
mod camera_common;

use std::process::ExitCode;

use anyhow::Context;
use camera_common::PublishArgs;
use clap::Parser;
use mosts::camera_drivers::openni2::{list_devices, OpenNi2Camera, OpenNi2Options};

/// Publish an OpenNI 2 RGB-D camera into <prefix>camera/frame.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    publish: PublishArgs,
    /// Device URI (see --list); default: the first device found.
    #[arg(long)]
    uri: Option<String>,
    /// Width of depth and colour, pixels.
    #[arg(long, default_value_t = 640)]
    width: u32,
    /// Height of depth and colour, pixels.
    #[arg(long, default_value_t = 480)]
    height: u32,
    /// Frames per second.
    #[arg(long, default_value_t = 30)]
    fps: u32,
    /// Colour field of view "H,V" in degrees, for devices that do not report one.
    #[arg(long)]
    fov_deg: Option<String>,
    /// Do not ask for depth-to-colour registration and treat the images as registered (only for
    /// devices that register by themselves, or OpenNI's "Dummy" test device).
    #[arg(long)]
    assume_registered: bool,
    /// List the devices OpenNI finds and exit.
    #[arg(long)]
    list: bool,
}

fn parse_fov(s: &str) -> anyhow::Result<(f32, f32)> {
    let v: Vec<f32> = s
        .split(',')
        .map(|p| p.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--fov-deg {s:?}: expected H,V in degrees"))?;
    match v[..] {
        [h, v] => Ok((h.to_radians(), v.to_radians())),
        _ => anyhow::bail!("--fov-deg {s:?}: expected two numbers H,V"),
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let stop = camera_common::start()?;
    if args.list {
        for d in list_devices().context("listing OpenNI devices")? {
            println!(
                "{}\t{} {}\tusb {:04x}:{:04x}",
                d.uri, d.vendor, d.name, d.usb_vendor_id, d.usb_product_id
            );
        }
        return Ok(());
    }
    let opts = OpenNi2Options {
        uri: args.uri.clone(),
        width: args.width,
        height: args.height,
        fps: args.fps,
        fov_rad: args.fov_deg.as_deref().map(parse_fov).transpose()?,
        assume_registered: args.assume_registered,
    };
    let camera = OpenNi2Camera::open(&opts).context("opening the OpenNI2 camera")?;
    camera_common::publish(camera, &args.publish, &stop)
}

fn main() -> ExitCode {
    camera_common::exit(run(Args::parse()))
}
