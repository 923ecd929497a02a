//! What both camera driver binaries share: the publishing options (`--config`, `--prefix`,
//! `--root`), the logger of `mosts`, SIGINT / SIGTERM handling, and the run of
//! `mosts::camera_drivers::run_bridge` with its exit report, and systemd's READY=1 / STOPPING=1
//! (the units are `Type=notify`). Included by each binary with
//! `#[path]` (this folder has no `main.rs`, so cargo builds no binary of its own from it).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use mosts::camera_drivers::{run_bridge, BridgeConfig, CameraDevice};
use mosts::config::Config;
use mosts::publish::camera::CameraWriter;
use mosts::publish::PublishConfig;
use mosts::service::Notifier;

#[path = "../../cli/logging.rs"]
pub mod logging;

/// Where to publish. Without `--config` the service's built-in defaults apply (prefix `mosts/`,
/// root `/tmp/mosts-iceoryx2`); `--prefix` / `--root` override either.
#[derive(Debug, clap::Args)]
pub struct PublishArgs {
    /// The service's configuration file (mosts.toml): its [publish] section (prefix, root_path,
    /// queue sizes of publish.camera) is used, so driver and service agree.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Service name prefix (overrides the config's publish.prefix).
    #[arg(long)]
    pub prefix: Option<String>,
    /// iceoryx2 root path (overrides the config's publish.root_path; "/run/mosts" under systemd).
    #[arg(long)]
    pub root: Option<String>,
    /// Stop after this many published frames (0: until SIGINT / SIGTERM).
    #[arg(long, default_value_t = 0)]
    pub frames: u64,
    /// Bad frames in a row after which the driver exits with an error (systemd restarts it).
    #[arg(long, default_value_t = 90)]
    pub max_bad_frames: u32,
    /// Seconds without a frame after which the driver exits with an error (0: never).
    #[arg(long, default_value_t = 10.0)]
    pub max_stall_s: f64,
}

impl PublishArgs {
    /// The publishing configuration these options name.
    pub fn publish_config(&self) -> anyhow::Result<PublishConfig> {
        let mut cfg = match &self.config {
            Some(path) => {
                Config::load(path)
                    .with_context(|| format!("reading {}", path.display()))?
                    .publish
            }
            None => PublishConfig::default(),
        };
        if let Some(p) = &self.prefix {
            cfg.prefix = p.clone();
        }
        if let Some(r) = &self.root {
            cfg.root_path = r.clone();
        }
        cfg.validate().context("publish settings")?;
        Ok(cfg)
    }
}

/// Set up logging and the stop flag (SIGINT / SIGTERM).
pub fn start() -> anyhow::Result<Arc<AtomicBool>> {
    logging::init();
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .with_context(|| format!("installing the handler of signal {sig}"))?;
    }
    Ok(stop)
}

/// Publish `device`'s frames until stopped; the device is dropped (its handles released) before
/// this returns.
pub fn publish(
    mut device: impl CameraDevice,
    args: &PublishArgs,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let cfg = args.publish_config()?;
    let writer = CameraWriter::create(&cfg).context("opening the camera input service")?;
    log::info!(
        "{}; publishing to {}camera/frame under {}",
        device.describe(),
        cfg.prefix,
        cfg.root_path
    );
    // Under systemd (Type=notify): the camera streams and the service exists.
    let mut notifier = Notifier::from_env();
    if let Err(e) = notifier.ready() {
        log::warn!("sd_notify READY: {e}");
    }
    let bridge = BridgeConfig {
        max_frames: args.frames,
        max_consecutive_bad_frames: args.max_bad_frames.max(1),
        max_stall: Duration::from_secs_f64(args.max_stall_s.clamp(0.0, 1e6)),
        ..BridgeConfig::default()
    };
    let result = run_bridge(&mut device, &writer, &bridge, &|| {
        stop.load(Ordering::Relaxed)
    });
    if let Ok(stats) = &result {
        log::info!(
            "stopping after {} frames ({} bad, {} timeouts)",
            stats.published,
            stats.bad_frames,
            stats.timeouts
        );
    }
    let _ = notifier.stopping();
    // Release the SDK's handles (streams, device, SDK shutdown) before the service's node.
    drop(device);
    result?;
    log::info!("camera released, exiting");
    Ok(())
}

/// `main`'s tail: print the error chain and map to an exit code.
pub fn exit(result: anyhow::Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
