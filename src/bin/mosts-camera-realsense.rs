//! `mosts-camera-realsense`: publishes an Intel RealSense camera (D455, or another D400) into the
//! camera input service `<prefix>camera/frame`, for `mosts run --source shm`: depth aligned to
//! colour, RGB8 colour, the colour intrinsics, and the accelerometer / gyroscope samples since the
//! previous frame, paired and rotated into the camera frame, all stamped on CLOCK_MONOTONIC. Runs
//! until SIGINT / SIGTERM. Built with `--features realsense` (links librealsense2 2.50 or later).

#[path = "camera_common/mod.rs"]
mod camera_common;

use std::process::ExitCode;

use anyhow::Context;
use camera_common::PublishArgs;
use clap::Parser;
use mosts::camera_drivers::realsense::{RealSenseCamera, RealSenseOptions};

/// Publish an Intel RealSense RGB-D + IMU camera into <prefix>camera/frame.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    publish: PublishArgs,
    /// Serial number of the camera; default: the first one found.
    #[arg(long)]
    serial: Option<String>,
    /// Width of depth and colour, pixels (at most 1280; D455 colour: 1280x720, 848x480, 640x480, ...).
    #[arg(long, default_value_t = 848)]
    width: u32,
    /// Height of depth and colour, pixels (at most 720).
    #[arg(long, default_value_t = 480)]
    height: u32,
    /// Frames per second of depth and colour.
    #[arg(long, default_value_t = 30)]
    fps: u32,
    /// Do not stream the IMU (cameras without one: D415, D435).
    #[arg(long)]
    no_imu: bool,
    /// Accelerometer rate, Hz (0: the SDK's choice; D455: 63 or 250).
    #[arg(long, default_value_t = 0)]
    accel_hz: u32,
    /// Gyroscope rate, Hz (0: the SDK's choice; D455: 200 or 400).
    #[arg(long, default_value_t = 0)]
    gyro_hz: u32,
    /// IMU axes: "on" rotates samples with the SDK's IMU-to-colour extrinsics, "off" takes them as
    /// delivered (already in the depth axes, per librealsense's documentation).
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    imu_extrinsics: String,
}

fn run(args: Args) -> anyhow::Result<()> {
    let stop = camera_common::start()?;
    let max = (
        mosts::publish::layout::MAX_IMAGE_WIDTH,
        mosts::publish::layout::MAX_IMAGE_HEIGHT,
    );
    anyhow::ensure!(
        args.width <= max.0 && args.height <= max.1,
        "{}x{} exceeds the camera service's largest frame {}x{}",
        args.width,
        args.height,
        max.0,
        max.1
    );
    let opts = RealSenseOptions {
        serial: args.serial.clone(),
        width: args.width,
        height: args.height,
        fps: args.fps,
        imu: !args.no_imu,
        accel_hz: args.accel_hz,
        gyro_hz: args.gyro_hz,
        imu_extrinsics: args.imu_extrinsics == "on",
    };
    let camera = RealSenseCamera::open(&opts).context("opening the RealSense camera")?;
    camera_common::publish(camera, &args.publish, &stop)
}

fn main() -> ExitCode {
    camera_common::exit(run(Args::parse()))
}
