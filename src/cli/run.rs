//! `mosts run`: the service. Builds the pipeline from the configuration, runs until SIGINT /
//! SIGTERM (or the end of a finite source), then drains and exits 0. Talks to systemd through
//! `service::Notifier` (no libsystemd): READY=1 once the services exist, WATCHDOG=1 at half the
//! watchdog interval while outputs make progress or no input is arriving (a frame stream with no
//! outputs is a stall and gets no ping), STATUS=
//! with FPS / latency / drops every `pipeline.report_interval_s`, STOPPING=1 on shutdown.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use mosts::config::Config;
use mosts::ingest::replay::{Pacing, ReplaySource};
use mosts::ingest::synthetic::SyntheticCamera;
use mosts::ingest::Source;
use mosts::nn::Engine;
use mosts::pipeline::stats::STAGE_NAMES;
use mosts::pipeline::{Pipeline, StartReference};
use mosts::publish::camera::ShmSource;
use mosts::publish::layout::STAGE_END_TO_END;
use mosts::publish::Status;
use mosts::service::Notifier;

/// Arguments of `mosts run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file (default: the built-in defaults of deploy/mosts.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Frame source: `synthetic`, `replay:DIR` or `shm` (the camera input service).
    #[arg(long, default_value = "synthetic")]
    pub source: String,
    /// Model file (safetensors); default: `network.model_path`, else the embedded model.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Reference floor image; default: `network.reference_paths`, else the embedded reference.
    #[arg(long)]
    pub reference: Option<PathBuf>,
}

/// Which source `--source` names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceKind {
    /// The synthetic camera.
    Synthetic,
    /// A recorded directory.
    Replay(PathBuf),
    /// The camera input service.
    Shm,
}

/// Parse `--source`.
pub fn parse_source(s: &str) -> anyhow::Result<SourceKind> {
    match s {
        "synthetic" => Ok(SourceKind::Synthetic),
        "shm" => Ok(SourceKind::Shm),
        _ => match s.strip_prefix("replay:") {
            Some(dir) if !dir.is_empty() => Ok(SourceKind::Replay(PathBuf::from(dir))),
            _ => anyhow::bail!("--source {s:?}: expected synthetic, replay:DIR or shm"),
        },
    }
}

/// Open the source; `cfg.synthetic.paced` decides the synthetic camera's pacing.
pub fn open_source(kind: &SourceKind, cfg: &Config) -> anyhow::Result<Box<dyn Source>> {
    Ok(match kind {
        SourceKind::Synthetic => {
            Box::new(SyntheticCamera::new(&cfg.synthetic).context("synthetic camera")?)
        }
        SourceKind::Replay(dir) => {
            let pacing = if cfg.pipeline.lossless {
                Pacing::AsFastAsPossible
            } else {
                let fps = ReplaySource::open(dir, Pacing::AsFastAsPossible)?
                    .info()
                    .fps;
                Pacing::Fps(if fps > 0.0 { fps } else { 30.0 })
            };
            Box::new(ReplaySource::open(dir, pacing)?)
        }
        SourceKind::Shm => Box::new(
            ShmSource::open(
                &cfg.publish,
                Duration::from_millis(cfg.pipeline.source_timeout_ms as u64),
            )
            .context("camera input service")?,
        ),
    })
}

/// The engine from `--model`, `network.model_path` or the embedded default.
pub fn load_engine(model: Option<&Path>, cfg: &Config) -> anyhow::Result<Engine> {
    let path = model.or(cfg.network.model_path.as_deref());
    let engine = mosts::assets::load_engine(path, &cfg.network.engine_options())
        .with_context(|| format!("model {}", mosts::assets::model_name(path)))?;
    log::info!(
        "model {} ({} kernels, {} threads)",
        mosts::assets::model_name(path),
        engine.kernels_name(),
        engine.threads()
    );
    Ok(engine)
}

/// The start reference from `--reference`, `network.reference_paths` or the embedded default.
pub fn load_reference(reference: Option<&Path>, cfg: &Config) -> anyhow::Result<StartReference> {
    let images = match reference {
        Some(p) => vec![mosts::assets::load_reference(Some(p))?],
        None if !cfg.network.reference_paths.is_empty() => cfg
            .network
            .reference_paths
            .iter()
            .map(|p| mosts::assets::load_reference(Some(p)))
            .collect::<Result<_, _>>()?,
        None => vec![mosts::assets::load_reference(None)?],
    };
    let r = StartReference { id: 0, images };
    log::info!(
        "reference id 0 hash {:016x} ({} image(s))",
        r.hash(),
        r.images.len()
    );
    Ok(r)
}

/// Read `--config` or the defaults.
pub fn load_config(path: Option<&Path>) -> anyhow::Result<Config> {
    Ok(match path {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    })
}

/// One line: fps, end-to-end p50/p99, drops, rejected input frames, fail-safe fallbacks, frames.
pub fn status_line(s: &Status) -> String {
    let e = STAGE_END_TO_END as usize;
    let drops: u64 = s.drops[e];
    let mut line = format!(
        "fps={:.1} e2e_p50_ms={:.1} e2e_p99_ms={:.1} frames_in={} published={} drops={drops} \
         rejected={} fallbacks={}",
        s.fps,
        s.latency_p50_ms[e],
        s.latency_p99_ms[e],
        s.frames_in,
        s.frames_published,
        s.frames_rejected,
        s.network_fallbacks
    );
    for (i, name) in STAGE_NAMES.iter().enumerate().take(e) {
        line.push_str(&format!(" {name}_p50_ms={:.1}", s.latency_p50_ms[i]));
    }
    line.push_str(&format!(" flags=0x{:x}", s.header.status_flags));
    line
}

/// Run `mosts run`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = load_config(args.config.as_deref())?;
    let kind = parse_source(&args.source)?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .with_context(|| format!("installing the handler of signal {sig}"))?;
    }
    let mut notifier = Notifier::from_env();
    let engine = load_engine(args.model.as_deref(), &cfg)?;
    let reference = load_reference(args.reference.as_deref(), &cfg)?;
    let source = open_source(&kind, &cfg)?;
    log::info!(
        "source {} prefix {} root {}",
        source.info().name,
        cfg.publish.prefix,
        cfg.publish.root_path
    );
    // READY once the services exist (planners can connect); a live source may then stay silent
    // for a while (camera driver not up yet), which is waiting, not a hang: keep the watchdog fed.
    let waiting = AtomicBool::new(true);
    let started = std::thread::scope(|scope| {
        scope.spawn(|| ping_while(&waiting));
        let r = Pipeline::start_with(&cfg, source, engine, &reference, stop.clone(), || {
            log::info!("ready: services up, waiting for the first frame");
            if let Err(e) = notifier.ready() {
                log::warn!("sd_notify READY: {e}");
            }
        });
        waiting.store(false, Ordering::Relaxed);
        r
    });
    let pipeline = match started {
        Ok(p) => p,
        Err(mosts::pipeline::PipelineError::NoFrame(name)) if stop.load(Ordering::Relaxed) => {
            log::info!("stopped before the first frame of {name}");
            let _ = notifier.stopping();
            return Ok(());
        }
        Err(e) => return Err(e).context("starting the pipeline"),
    };
    supervise(&pipeline, &cfg, &stop, &mut notifier);
    let _ = notifier.stopping();
    log::info!("stopping: draining the pipeline");
    pipeline.stop();
    let summary = pipeline.join().context("pipeline")?;
    log::info!(
        "stopped after {:.1} s: {}",
        summary.elapsed_s,
        status_line(&summary.status)
    );
    Ok(())
}

/// Feed the systemd watchdog (its own notifier) until `waiting` turns false.
fn ping_while(waiting: &AtomicBool) {
    let mut n = Notifier::from_env();
    let Some(every) = n.watchdog_interval().map(|d| d / 2) else {
        return;
    };
    let mut last = Instant::now();
    while waiting.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(20));
        if last.elapsed() >= every {
            if let Err(e) = n.watchdog() {
                log::warn!("sd_notify WATCHDOG: {e}");
            }
            last = Instant::now();
        }
    }
}

/// The supervising loop: watchdog, status lines; returns on a stop request or when the pipeline
/// ended by itself.
fn supervise(pipeline: &Pipeline, cfg: &Config, stop: &AtomicBool, notifier: &mut Notifier) {
    let tick = Duration::from_millis(50);
    let report_every = Duration::from_secs_f32(cfg.pipeline.report_interval_s);
    let watchdog_every = notifier.watchdog_interval().map(|d| d / 2);
    let mut first_published = false;
    let mut last_report = Instant::now();
    let mut last_ping = Instant::now();
    let mut published_at_ping = 0u64;
    let mut input_at_ping = 0u64;
    while !stop.load(Ordering::Relaxed) && !pipeline.is_finished() {
        std::thread::sleep(tick);
        let published = pipeline.frames_published();
        let input = pipeline.shared().frames_in.load(Ordering::Relaxed);
        if !first_published && published > 0 {
            first_published = true;
            log::info!("first frame published");
        }
        if let Some(every) = watchdog_every {
            // Alive = outputs made progress, or no input arrived (a silent camera is waiting,
            // not a hang). Frames coming in but nothing going out is a stall: no ping, and
            // systemd restarts us.
            let progressed = published > published_at_ping || input == input_at_ping;
            if last_ping.elapsed() >= every && progressed {
                if let Err(e) = notifier.watchdog() {
                    log::warn!("sd_notify WATCHDOG: {e}");
                }
                last_ping = Instant::now();
                published_at_ping = published;
                input_at_ping = input;
            }
        }
        if last_report.elapsed() >= report_every {
            last_report = Instant::now();
            let line = status_line(&pipeline.status());
            log::info!("status {line}");
            if let Err(e) = notifier.status(&line) {
                log::warn!("sd_notify STATUS: {e}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_parse() {
        assert_eq!(parse_source("synthetic").unwrap(), SourceKind::Synthetic);
        assert_eq!(parse_source("shm").unwrap(), SourceKind::Shm);
        assert_eq!(
            parse_source("replay:/data/r").unwrap(),
            SourceKind::Replay("/data/r".into())
        );
        assert!(parse_source("replay:").is_err());
        assert!(parse_source("usb").is_err());
    }
}
