//! `mosts demo`: the whole service on the embedded defaults (synthetic camera, default model,
//! default reference) for N frames, publishing exactly as `mosts run` does, with the synthetic
//! camera running as fast as the pipeline takes frames (lossless handover). Prints a summary
//! table (end-to-end FPS, per-stage latency p50 / p99, drops) and writes overlay and grid PNGs
//! of the last frame, read back through the shared-memory client like a planner would.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use mosts::client::{Client, Wait};
use mosts::cloud::OccupancyGrid;
use mosts::ingest::{Frame, IngestError, Next, RgbImage, Source, SourceInfo};
use mosts::pipeline::stats::STAGE_NAMES;
use mosts::pipeline::Pipeline;
use mosts::publish::layout::{self, STAGE_END_TO_END};
use mosts::viz::ground::{grid_panel, save_png};

use super::run::{load_config, load_engine, load_reference, open_source, SourceKind};

/// Arguments of `mosts demo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Frames to run.
    #[arg(long, default_value_t = 90)]
    pub frames: u64,
    /// Folder for the PNGs (overlay, probability, grids).
    #[arg(long, default_value = "mosts-demo")]
    pub out: PathBuf,
    /// Model file (default: the embedded model).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Reference floor image (default: the embedded reference).
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Configuration file (prefix, camera, stages); the demo forces an unpaced synthetic camera
    /// of `--frames` frames and lossless handover.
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

/// The color images of the last frames a source delivered (for the overlay).
type Recent = Arc<Mutex<Vec<(u64, RgbImage)>>>;

/// A source that remembers the color of its last few frames.
struct Keep {
    inner: Box<dyn Source>,
    recent: Recent,
}

impl Source for Keep {
    fn info(&self) -> &SourceInfo {
        self.inner.info()
    }

    fn next_into(&mut self, frame: &mut Frame) -> Result<Next, IngestError> {
        let r = self.inner.next_into(frame)?;
        if r == Next::Frame {
            if let Ok(mut v) = self.recent.lock() {
                if v.len() >= 4 {
                    v.remove(0);
                }
                v.push((frame.seq, frame.color.clone()));
            }
        }
        Ok(r)
    }
}

/// The last outputs read back from shared memory.
#[derive(Default)]
struct Last {
    seq: Option<u64>,
    width: u32,
    height: u32,
    classes: Vec<u8>,
    prob: Vec<u8>,
    prob_side: u32,
    trav_grid: Vec<i8>,
    obstacle_grid: Vec<i8>,
}

fn drain(client: &Client, last: &mut Last) -> anyhow::Result<()> {
    while let Some(v) = client.traversability_image.receive()? {
        let h = *v.header();
        last.seq = Some(h.header.source_frame_id);
        last.width = h.width;
        last.height = h.height;
        last.classes.clear();
        last.classes.extend_from_slice(v.classes());
        last.prob.clear();
        if let Some(p) = v.probability() {
            last.prob.extend_from_slice(p);
            last.prob_side = h.prob_width;
        }
    }
    while let Some(g) = client.traversability_grid.receive()? {
        last.trav_grid.clear();
        last.trav_grid.extend_from_slice(g.cells());
    }
    while let Some(g) = client.obstacle_grid.receive()? {
        last.obstacle_grid.clear();
        last.obstacle_grid.extend_from_slice(g.cells());
    }
    while client.ground_plane.receive()?.is_some() {}
    while client.status.receive()?.is_some() {}
    Ok(())
}

/// Colors of the traversability classes (unknown, drivable, texture obstacle, geometric obstacle).
const CLASS_RGB: [[f32; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [40.0, 200.0, 60.0],
    [255.0, 170.0, 0.0],
    [230.0, 30.0, 30.0],
];

fn overlay(color: &RgbImage, classes: &[u8]) -> image::RgbImage {
    let mut img = image::RgbImage::new(color.width, color.height);
    for ((px, c), &k) in img
        .pixels_mut()
        .zip(color.data.chunks_exact(3))
        .zip(classes)
    {
        let rgb = [c[0] as f32, c[1] as f32, c[2] as f32];
        let out = if k == layout::CLASS_UNKNOWN {
            rgb.map(|v| v * 0.35)
        } else {
            let t = CLASS_RGB[(k as usize).min(3)];
            [0, 1, 2].map(|i| rgb[i] + (t[i] - rgb[i]) * 0.45)
        };
        px.0 = out.map(|v| v as u8);
    }
    img
}

/// Run `mosts demo`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = load_config(args.config.as_deref())?;
    cfg.synthetic.paced = false;
    cfg.synthetic.frames = args.frames.max(1);
    cfg.pipeline.lossless = true;
    cfg.publish.prefix = demo_prefix(args.prefix.as_deref(), &cfg.publish.prefix);
    let live = mosts::publish::services::live_publishers(
        &cfg.publish,
        layout::SERVICE_TRAVERSABILITY_IMAGE,
    )
    .context("checking for a running service")?;
    if live > 0 {
        anyhow::bail!(
            "a mosts service is already publishing under prefix {:?} (iceoryx2 root {}): \
             stop it or give the demo another --prefix",
            cfg.publish.prefix,
            cfg.publish.root_path
        );
    }
    let engine = load_engine(args.model.as_deref(), &cfg)?;
    let reference = load_reference(args.reference.as_deref(), &cfg)?;
    let recent: Recent = Arc::default();
    let source = Box::new(Keep {
        inner: open_source(&SourceKind::Synthetic, &cfg)?,
        recent: recent.clone(),
    });
    let stop = Arc::new(AtomicBool::new(false));
    let pipeline =
        Pipeline::start(&cfg, source, engine, &reference, stop).context("starting the pipeline")?;
    let client = Client::open(&cfg.publish).context("opening the demo's own subscriber")?;
    let mut last = Last::default();
    while !pipeline.is_finished() {
        if client.wait(Duration::from_millis(100))? == Wait::Ready {
            drain(&client, &mut last)?;
        }
    }
    drain(&client, &mut last)?;
    let summary = pipeline.join().context("pipeline")?;
    let s = summary.status;

    let published = s.frames_published;
    let fps = published as f64 / summary.elapsed_s.max(1e-9);
    println!(
        "mosts demo: {} frames {}x{}, prefix {}",
        published, cfg.synthetic.width, cfg.synthetic.height, cfg.publish.prefix
    );
    println!(
        "{:<12} {:>9} {:>9} {:>7}",
        "stage", "p50 ms", "p99 ms", "drops"
    );
    for (i, name) in STAGE_NAMES.iter().enumerate() {
        println!(
            "{:<12} {:>9.2} {:>9.2} {:>7}",
            name, s.latency_p50_ms[i], s.latency_p99_ms[i], s.drops[i]
        );
    }
    println!(
        "end-to-end: {fps:.1} FPS ({published} frames in {:.2} s, {} read, {} rejected, {} dropped)",
        summary.elapsed_s,
        s.frames_in,
        summary.frames_rejected,
        s.drops[STAGE_END_TO_END as usize]
    );

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let Some(seq) = last.seq else {
        anyhow::bail!("no traversability image was read back from shared memory");
    };
    let color = recent
        .lock()
        .ok()
        .and_then(|v| v.iter().find(|(s, _)| *s == seq).map(|(_, c)| c.clone()));
    let mut written = Vec::new();
    if let Some(color) = color.filter(|c| c.width == last.width && c.height == last.height) {
        let p = args.out.join("overlay.png");
        overlay(&color, &last.classes)
            .save(&p)
            .with_context(|| format!("writing {}", p.display()))?;
        written.push(p);
    }
    if !last.prob.is_empty() {
        let p = args.out.join("probability.png");
        image::GrayImage::from_raw(last.prob_side, last.prob_side, last.prob.clone())
            .context("probability map size")?
            .save(&p)
            .with_context(|| format!("writing {}", p.display()))?;
        written.push(p);
    }
    for (name, cells) in [
        ("traversability_grid.png", &last.trav_grid),
        ("obstacle_grid.png", &last.obstacle_grid),
    ] {
        let mut g = OccupancyGrid::new(&cfg.ground.grid);
        if cells.len() == g.data.len() {
            g.data.copy_from_slice(cells);
            let p = args.out.join(name);
            save_png(&grid_panel(&g, 480)?, &p)?;
            written.push(p);
        }
    }
    println!("frame {seq}:");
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
