//! `mosts demo`: the whole service for N frames of the synthetic camera or of a recording
//! (`--source replay:DIR`, e.g. one made by `mosts import`), with the embedded default model and
//! reference (or a floor crop taken from the first frame, `--reference-from-frame`), publishing
//! exactly as `mosts run` does, with the source running as fast as the pipeline takes frames
//! (lossless handover). Everything it reports is read back through the shared-memory client like
//! a planner would ([`readback`]): a summary table (end-to-end FPS, per-stage latency p50 / p99,
//! drops), one overlay per frame in `OUT/frames/NNNNNN.png` (NNNNNN = frame seq), `summary.json`
//! ([`summary`]) and the last frame's overlay, probability and grid PNGs.

mod readback;
mod summary;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context};
use mosts::client::{Client, Wait};
use mosts::cloud::{GroundOutput, GroundStage, OccupancyGrid};
use mosts::config::Config;
use mosts::ingest::{Frame, Next, RgbImage, Source};
use mosts::pipeline::floor_reference::{cut, find_floor_crop, MIN_SIDE_PX};
use mosts::pipeline::{Pipeline, StartReference};
use mosts::publish::layout;
use mosts::viz::ground::{grid_panel, save_png};
use mosts::viz::traversability::{class_overlay, drivable_fraction, frame_overlay, save_rgb_png};

use super::run::{load_config, load_engine, load_reference, open_source, parse_source, SourceKind};
use readback::{Collector, Keep, Pending, ReadBack, QUEUE};
use summary::{flag_names, FrameLatency, FrameSummary, PlaneSummary, Summary, Totals};

/// Frames of the synthetic camera when `--frames` is not given.
pub const SYNTHETIC_FRAMES: u64 = 90;

/// Arguments of `mosts demo`.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:\n  \
mosts demo --frames 90 --out /tmp/demo\n  \
mosts import --pairs ../shared/rgbd/open3d/sequence --out /tmp/seq --depth-scale 0.001 \
--intrinsics 525,525,319.5,239.5\n  \
mosts demo --source replay:/tmp/seq --reference-from-frame --out /tmp/demo-seq")]
pub struct Args {
    /// Frame source: `synthetic` or `replay:DIR` (a recording: `mosts record`, `mosts import`).
    #[arg(long, default_value = "synthetic")]
    pub source: String,
    /// Frames to run (default: 90 of the synthetic camera, every frame of a recording).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Folder for the PNGs (frames/, last frame's overlay, probability, grids) and summary.json.
    #[arg(long, default_value = "mosts-demo")]
    pub out: PathBuf,
    /// Model file (default: the embedded model).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Reference floor image (default: `network.reference_paths`, else the embedded reference).
    #[arg(long, conflicts_with = "reference_from_frame")]
    pub reference: Option<PathBuf>,
    /// Take the reference from the first frame instead, as a robot does: the largest square of
    /// floor (ground-plane mask) in front of it, saved as OUT/reference.png.
    #[arg(long)]
    pub reference_from_frame: bool,
    /// Configuration file (prefix, camera, stages); the demo forces an unpaced source, the frame
    /// count and lossless handover.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// iceoryx2 service prefix. Default: `publish.prefix` of `--config` when it sets one other
    /// than the service's `mosts/`, else `mosts-demo/`, so a demo never mixes its frames into a
    /// `mosts run` on the same board (a prefix with a live publisher is refused).
    #[arg(long)]
    pub prefix: Option<String>,
}

/// The demo's own default service prefix.
pub const DEMO_PREFIX: &str = "mosts-demo/";

/// The prefix the demo publishes under (see [`Args::prefix`]).
pub fn demo_prefix(arg: Option<&str>, configured: &str) -> String {
    match arg {
        Some(p) => p.to_string(),
        None if configured != mosts::publish::PublishConfig::default().prefix => {
            configured.to_string()
        }
        None => DEMO_PREFIX.to_string(),
    }
}

/// The reference cut from the floor in front of the robot in the source's first frame (a
/// separate reading of the source: the pipeline's own starts at the first frame again).
fn reference_from_first_frame(
    kind: &SourceKind,
    cfg: &Config,
    out: &Path,
) -> anyhow::Result<image::RgbImage> {
    let mut source = open_source(kind, cfg)?;
    let mut frame = Frame::default();
    if source.next_into(&mut frame)? != Next::Frame {
        bail!("--reference-from-frame: the source has no frame");
    }
    let k = frame.intrinsics;
    if (frame.color.width, frame.color.height) != (k.width, k.height) {
        bail!(
            "--reference-from-frame needs colour registered to depth (colour {}x{}, depth {}x{})",
            frame.color.width,
            frame.color.height,
            k.width,
            k.height
        );
    }
    let mut stage = GroundStage::new(cfg.ground.clone(), cfg.attitude.clone(), k)?;
    stage.set_imu_kind(source.info().imu);
    let mut ground = GroundOutput::new(&cfg.ground, &k);
    stage.process(&frame, &mut ground)?;
    if ground.plane.is_none() {
        bail!(
            "--reference-from-frame: no floor plane in frame {} ({})",
            frame.seq,
            ground.status.names().collect::<Vec<_>>().join(", ")
        );
    }
    let crop = find_floor_crop(&ground.labels, k.width, k.height).with_context(|| {
        format!(
            "--reference-from-frame: no {MIN_SIDE_PX} px square of floor in front of the robot \
             in frame {}",
            frame.seq
        )
    })?;
    let img = cut(&frame.color, crop).context("floor crop outside the image")?;
    let path = out.join("reference.png");
    img.save(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    println!(
        "reference: {}x{} px floor crop at ({}, {}) of frame {} -> {}",
        crop.side,
        crop.side,
        crop.x,
        crop.y,
        frame.seq,
        path.display()
    );
    Ok(img)
}

/// Turn one read-back frame into its summary entry and overlay PNG; hands back the frame's
/// colour image (for the last frame's pictures).
fn report_frame(
    rec: &ReadBack,
    pending: &Pending,
    grid: &mut OccupancyGrid,
    out: &Path,
) -> anyhow::Result<(FrameSummary, Option<RgbImage>)> {
    let delivered = pending.take(rec.seq);
    let img = &rec.image;
    let mut overlay = None;
    if let Some(d) = delivered
        .as_ref()
        .filter(|d| (d.color.width, d.color.height) == (img.width, img.height))
    {
        let name = format!("frames/{:06}.png", rec.seq);
        let path = out.join(&name);
        let pic = if rec.grid.len() == grid.data.len() {
            grid.data.copy_from_slice(&rec.grid);
            frame_overlay(&d.color, &img.classes, grid)?
        } else {
            class_overlay(&d.color, &img.classes)?
        };
        save_rgb_png(&pic, &path)?;
        overlay = Some(name);
    }
    let since = |ns: u64| {
        delivered
            .as_ref()
            .map(|d| ns.saturating_sub(d.delivered_ns) as f32 * 1e-6)
    };
    let summary = FrameSummary {
        seq: rec.seq,
        capture_ns: img.capture_ns,
        status_flags: img.flags,
        flags: flag_names(img.flags),
        plane: rec.plane.as_ref().map(PlaneSummary::from_payload),
        drivable_fraction: drivable_fraction(&img.classes),
        latency_ms: FrameLatency {
            read: delivered.as_ref().map_or(0.0, |d| d.read_ms),
            to_plane: rec.plane.and_then(|p| since(p.header.publish_ns)),
            to_image: since(img.publish_ns),
        },
        overlay,
    };
    Ok((summary, delivered.map(|d| d.color)))
}

/// The last frame's pictures, as the demo always wrote them.
fn write_last(
    last: &ReadBack,
    color: Option<&RgbImage>,
    obstacle_grid: &[i8],
    cfg: &Config,
    out: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let img = &last.image;
    if let Some(color) = color.filter(|c| (c.width, c.height) == (img.width, img.height)) {
        let p = out.join("overlay.png");
        class_overlay(color, &img.classes)?
            .save(&p)
            .with_context(|| format!("writing {}", p.display()))?;
        written.push(p);
    }
    if !img.prob.is_empty() {
        let p = out.join("probability.png");
        image::GrayImage::from_raw(img.prob_side, img.prob_side, img.prob.clone())
            .context("probability map size")?
            .save(&p)
            .with_context(|| format!("writing {}", p.display()))?;
        written.push(p);
    }
    for (name, cells) in [
        ("traversability_grid.png", &last.grid[..]),
        ("obstacle_grid.png", obstacle_grid),
    ] {
        let mut g = OccupancyGrid::new(&cfg.ground.grid);
        if cells.len() == g.data.len() {
            g.data.copy_from_slice(cells);
            let p = out.join(name);
            save_png(&grid_panel(&g, 480)?, &p)?;
            written.push(p);
        }
    }
    Ok(written)
}

/// Run `mosts demo`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let kind = parse_source(&args.source)?;
    if kind == SourceKind::Shm {
        bail!("--source shm: the demo runs a finite source (synthetic or replay:DIR)");
    }
    let mut cfg = load_config(args.config.as_deref())?;
    cfg.synthetic.paced = false;
    let limit = match (&kind, args.frames) {
        (SourceKind::Synthetic, n) => {
            cfg.synthetic.frames = n.unwrap_or(SYNTHETIC_FRAMES).max(1);
            None
        }
        (_, n) => n.map(|n| n.max(1)),
    };
    cfg.pipeline.lossless = true;
    cfg.publish.prefix = demo_prefix(args.prefix.as_deref(), &cfg.publish.prefix);
    for q in [
        &mut cfg.publish.traversability_image,
        &mut cfg.publish.traversability_grid,
        &mut cfg.publish.obstacle_grid,
        &mut cfg.publish.ground_plane,
        &mut cfg.publish.status,
    ] {
        q.buffer_size = q.buffer_size.max(QUEUE);
    }
    let live = mosts::publish::services::live_publishers(
        &cfg.publish,
        layout::SERVICE_TRAVERSABILITY_IMAGE,
    )
    .context("checking for a running service")?;
    if live > 0 {
        bail!(
            "a mosts service is already publishing under prefix {:?} (iceoryx2 root {}): \
             stop it or give the demo another --prefix",
            cfg.publish.prefix,
            cfg.publish.root_path
        );
    }
    let frames_dir = args.out.join("frames");
    std::fs::create_dir_all(&frames_dir)
        .with_context(|| format!("creating {}", frames_dir.display()))?;
    let engine = load_engine(args.model.as_deref(), &cfg)?;
    let (reference, reference_name) = if args.reference_from_frame {
        let img = reference_from_first_frame(&kind, &cfg, &args.out)?;
        let r = StartReference {
            id: 0,
            images: vec![img],
        };
        (
            r,
            format!(
                "first-frame floor crop ({})",
                args.out.join("reference.png").display()
            ),
        )
    } else {
        let name = match (&args.reference, cfg.network.reference_paths.is_empty()) {
            (Some(p), _) => p.display().to_string(),
            (None, false) => "network.reference_paths".into(),
            (None, true) => "embedded".into(),
        };
        (load_reference(args.reference.as_deref(), &cfg)?, name)
    };
    let pending = Arc::new(Pending::default());
    let source = Box::new(Keep::new(open_source(&kind, &cfg)?, pending.clone(), limit));
    let source_name = source.info().name.clone();
    let stop = Arc::new(AtomicBool::new(false));
    // The demo's subscriber connects as soon as the services exist, before the first frame
    // flows, so that it receives every frame (a later one would get only the history).
    let mut client = None;
    let pipeline = Pipeline::start_with(&cfg, source, engine, &reference, stop, || {
        client = Some(Client::open(&cfg.publish));
    })
    .context("starting the pipeline")?;
    let client = match client {
        Some(c) => c.context("opening the demo's own subscriber")?,
        None => bail!("the pipeline started without its services"),
    };

    let mut collector = Collector::default();
    let mut grid = OccupancyGrid::new(&cfg.ground.grid);
    let mut frames = Vec::new();
    let mut last: Option<(ReadBack, Option<RgbImage>)> = None;
    let mut drawing_s = 0.0f64;
    loop {
        let finished = pipeline.is_finished();
        if finished || client.wait(Duration::from_millis(100))? == Wait::Ready {
            collector.drain(&client)?;
        }
        for rec in collector.complete(finished) {
            let t0 = std::time::Instant::now();
            let (f, color) = report_frame(&rec, &pending, &mut grid, &args.out)?;
            drawing_s += t0.elapsed().as_secs_f64();
            frames.push(f);
            last = Some((rec, color));
        }
        if finished {
            break;
        }
    }
    let summary = pipeline.join().context("pipeline")?;
    let totals = Totals::new(
        &summary.status,
        summary.elapsed_s,
        summary.frames_rejected,
        frames.len() as u64,
    );
    let Some((last, last_color)) = last else {
        bail!("no traversability image was read back from shared memory");
    };
    println!(
        "mosts demo: {} frames {}x{} from {}, prefix {}",
        totals.frames_published,
        last.image.width,
        last.image.height,
        source_name,
        cfg.publish.prefix
    );
    totals.print();
    let written = write_last(
        &last,
        last_color.as_ref(),
        &collector.obstacle_grid,
        &cfg,
        &args.out,
    )?;
    let json = Summary {
        source: source_name,
        model: mosts::assets::model_name(
            args.model.as_deref().or(cfg.network.model_path.as_deref()),
        ),
        reference: reference_name,
        prefix: cfg.publish.prefix.clone(),
        frames,
        totals,
    };
    let json_path = args.out.join("summary.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("writing {}", json_path.display()))?;
    let overlays = json.frames.iter().filter(|f| f.overlay.is_some()).count();
    println!(
        "{overlays} overlays in {} ({:.1} ms each on the reading thread, beside the pipeline), {}",
        frames_dir.display(),
        1e3 * drawing_s / overlays.max(1) as f64,
        json_path.display()
    );
    println!("frame {}:", last.seq);
    for p in written {
        println!("  {}", p.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_demo_never_takes_the_service_prefix_by_default() {
        assert_eq!(demo_prefix(None, "mosts/"), DEMO_PREFIX);
        assert_eq!(demo_prefix(None, "robot7/"), "robot7/");
        assert_eq!(demo_prefix(Some("mine/"), "robot7/"), "mine/");
    }
}
