//! `mosts fake-publisher` (hidden): publishes the synthetic maps of `mosts::publish::fake` on every
//! service, paced at `--rate-hz`, so planners (`examples/planner.rs`) and tests can run before the
//! real pipeline exists. Reference images sent by planners are picked up between frames and show
//! up in the headers (`reference_id`, `reference_hash`, `FLAG_REFERENCE_CHANGED`). SIGINT or
//! SIGTERM stop it cleanly.

use std::time::{Duration, Instant};

use anyhow::Context;
use mosts::publish::layout::{self, STAGE_END_TO_END};
use mosts::publish::payload::fnv1a64;
use mosts::publish::services::{self, monotonic_ns};
use mosts::publish::{fake, GridKind, GroundPlane, PublishConfig, Publisher, Status};

/// Arguments of `mosts fake-publisher`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Service name prefix.
    #[arg(long, default_value = "mosts/")]
    pub prefix: String,
    /// iceoryx2 root path.
    #[arg(long, default_value = "/tmp/mosts-iceoryx2")]
    pub root: String,
    /// Frames to publish (0: until killed).
    #[arg(long, default_value_t = 0)]
    pub frames: u64,
    /// Frames per second.
    #[arg(long, default_value_t = 30.0)]
    pub rate_hz: f64,
    /// First frame number (to continue a sequence after a restart).
    #[arg(long, default_value_t = 1)]
    pub first_frame: u64,
}

/// Run `mosts fake-publisher`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = PublishConfig::with_prefix_and_root(&args.prefix, &args.root);
    cfg.validate()?;
    // SIGINT / SIGTERM end the loop so the node is removed cleanly; captured from before the node
    // exists.
    let stopped_early = services::capture_termination_signals();
    let stop = iceoryx2_bb_posix::signal::SignalHandler::termination_requested;
    let publisher = Publisher::create(&cfg).context("creating the publisher")?;
    let period = Duration::from_secs_f64(1.0 / args.rate_hz.max(0.1));
    let (mut reference_id, mut reference_hash) = (0u64, fnv1a64(&[]));
    let mut next = Instant::now();
    let mut frame = args.first_frame;
    let mut sent = 0u64;
    println!("fake-publisher ready prefix {}", cfg.prefix);
    while !stopped_early && (args.frames == 0 || sent < args.frames) && !stop() {
        let mut flags = 0;
        if let Some(r) = publisher.try_receive_reference()? {
            reference_id = r.header().header.reference_id;
            reference_hash = fnv1a64(r.rgb());
            flags |= layout::FLAG_REFERENCE_CHANGED;
            println!(
                "reference {reference_id} {}x{}",
                r.header().width,
                r.header().height
            );
        }
        let capture_ns = monotonic_ns();
        let stamp = |h: &mut mosts::publish::FrameHeader| {
            h.source_frame_id = frame;
            h.capture_ns = capture_ns;
            h.status_flags = flags;
            h.reference_id = reference_id;
            h.reference_hash = reference_hash;
        };

        let mut obstacles = publisher.loan_grid(GridKind::Obstacles, &fake::GRID)?;
        stamp(obstacles.frame_mut());
        fake::fill_grid(obstacles.data_mut(), frame, false);
        obstacles.send()?;

        let mut plane = GroundPlane {
            normal: [0.0, -1.0, 0.0],
            d_m: 0.3,
            camera_height_m: 0.3,
            inliers: 5000,
            points: 8000,
            ..GroundPlane::default()
        };
        stamp(&mut plane.header);
        publisher.publish_ground_plane(&plane)?;

        let (w, h) = fake::IMAGE;
        let mut image = publisher.loan_traversability_image(w, h, Some(fake::PROB), 0.5)?;
        stamp(image.frame_mut());
        let (classes, prob) = image.planes_mut();
        fake::fill_image(classes, prob, frame);
        image.send()?;

        let mut trav = publisher.loan_grid(GridKind::Traversability, &fake::GRID)?;
        stamp(trav.frame_mut());
        fake::fill_grid(trav.data_mut(), frame, true);
        trav.send()?;

        if sent.is_multiple_of(30) {
            let mut status = Status {
                fps: args.rate_hz as f32,
                stage_count: layout::STAGE_COUNT,
                frames_in: sent + 1,
                frames_published: sent + 1,
                ..Status::default()
            };
            status.latency_p50_ms[STAGE_END_TO_END as usize] = 1.0;
            stamp(&mut status.header);
            publisher.publish_status(&status)?;
        }

        sent += 1;
        frame += 1;
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
    println!("fake-publisher done after {sent} frames");
    Ok(())
}
