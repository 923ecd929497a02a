//! A minimal planner: subscribes to the mosts grids and prints one line per received
//! traversability grid:
//!
//! ```text
//! seq 17 frame 17 nearest_obstacle_m 0.825 corridor blocked at_m 0.825 unknown_pct 30
//! ```
//!
//! `nearest_obstacle_m`: Euclidean distance to the nearest occupied cell centre ahead (x > 0) in the
//! traversability grid or the latest obstacle grid (`none` when there is none). `corridor`: whether
//! the 60 cm wide corridor over the next metre straight ahead is `free` (no occupied cell and at
//! least `--min-observed` of it observed), `blocked` (at the nearest occupied cell) or `unknown`.
//!
//! On exit it prints `summary frames N lost M`: M counts the traversability grids it never saw (gaps
//! in the published sequence numbers: a planner slower than the camera loses the oldest queued
//! grids on its own side; the publisher never waits for it). `--sleep-ms` makes it such a slow
//! planner (it sleeps after each grid; `deploy/soak.sh` runs one).
//!
//! Run: `cargo run --release --example planner -- --frames 10` next to a running `mosts run` (or
//! `mosts fake-publisher`). Exits 0 after `--frames` frames, or on Ctrl-C / SIGTERM.

use std::time::Duration;

use mosts::client::{grid::Corridor, Client, GridView, Wait};
use mosts::publish::PublishConfig;

const CORRIDOR_LENGTH_M: f32 = 1.0;
const CORRIDOR_WIDTH_M: f32 = 0.6;

struct Args {
    frames: u64,
    prefix: String,
    root: String,
    min_observed: f32,
    timeout_s: f64,
    sleep: Duration,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        frames: 0,
        prefix: "mosts/".into(),
        root: "/tmp/mosts-iceoryx2".into(),
        min_observed: 0.5,
        timeout_s: 0.0,
        sleep: Duration::ZERO,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--frames" => a.frames = value()?.parse().map_err(|e| format!("--frames: {e}"))?,
            "--prefix" => a.prefix = value()?,
            "--root" => a.root = value()?,
            "--min-observed" => {
                a.min_observed = value()?
                    .parse()
                    .map_err(|e| format!("--min-observed: {e}"))?
            }
            "--timeout-s" => {
                a.timeout_s = value()?.parse().map_err(|e| format!("--timeout-s: {e}"))?
            }
            "--sleep-ms" => {
                a.sleep =
                    Duration::from_millis(value()?.parse().map_err(|e| format!("--sleep-ms: {e}"))?)
            }
            "-h" | "--help" => {
                println!(
                    "planner [--frames N] [--prefix P] [--root DIR] [--min-observed F] [--timeout-s S] \
                     [--sleep-ms MS]\n\
                     --timeout-s: exit 1 when no frame arrives for S seconds (0: wait forever)\n\
                     --sleep-ms: sleep MS after each grid (a slow planner)"
                );
                std::process::exit(0);
            }
            other => return Err(format!("unknown argument {other}")),
        }
    }
    Ok(a)
}

fn merge(a: Corridor, b: Option<Corridor>) -> Corridor {
    let Some(b) = b else { return a };
    Corridor {
        cells: a.cells,
        occupied: a.occupied + b.occupied,
        unknown: a.unknown,
        blocked_at_m: match (a.blocked_at_m, b.blocked_at_m) {
            (Some(x), Some(y)) => Some(x.min(y)),
            (x, y) => x.or(y),
        },
    }
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = parse_args()?;
    let cfg = PublishConfig::with_prefix_and_root(&args.prefix, &args.root);
    cfg.validate()?;
    let client = Client::open(&cfg)?;
    let mut obstacles = None;
    let mut seen = 0u64;
    let mut lost = 0u64;
    let mut last_seq: Option<u64> = None;
    let mut idle = Duration::ZERO;
    let step = Duration::from_millis(200);
    'frames: while args.frames == 0 || seen < args.frames {
        match client.wait(step)? {
            Wait::Interrupted => break,
            Wait::Timeout => {
                idle += step;
                if args.timeout_s > 0.0 && idle.as_secs_f64() >= args.timeout_s {
                    eprintln!("no frame for {} s", args.timeout_s);
                    println!("summary frames {seen} lost {lost}");
                    std::process::exit(1);
                }
                continue;
            }
            Wait::Ready => idle = Duration::ZERO,
        }
        // Keep the newest obstacle grid; it usually arrives before the matching traversability grid.
        // Release the held one first: a subscriber may borrow only `max_borrowed` samples at once.
        if client.obstacle_grid.has_samples()? {
            drop(obstacles.take());
            obstacles = client.obstacle_grid.latest()?;
        }
        // Samples this planner does not use: release them so their queues never hold it up.
        while client.traversability_image.receive()?.is_some() {}
        while client.ground_plane.receive()?.is_some() {}
        while client.status.receive()?.is_some() {}
        while let Some(trav) = client.traversability_grid.receive()? {
            let h = trav.header().header;
            // A publisher restart starts its sequence again at 0: count gaps within one run only.
            if let Some(prev) = last_seq.filter(|&p| h.sequence > p) {
                lost += h.sequence - prev - 1;
            }
            last_seq = Some(h.sequence);
            // The obstacle grid of a frame is published before its traversability grid, but it may
            // still be queued: catch up when the held one is older, and overlay only a grid of the
            // same frame (a planner must not mix maps of different poses).
            let held_frame = obstacles
                .as_ref()
                .map(|o: &GridView| o.header().header.source_frame_id);
            if held_frame.is_none_or(|f| f < h.source_frame_id)
                && client.obstacle_grid.has_samples()?
            {
                drop(obstacles.take());
                obstacles = client.obstacle_grid.latest()?;
            }
            let map = trav.map();
            let obstacle_map = obstacles
                .as_ref()
                .filter(|o| o.header().header.source_frame_id == h.source_frame_id)
                .map(|o| o.map());
            let nearest = [
                map.nearest_occupied_ahead(),
                obstacle_map.and_then(|m| m.nearest_occupied_ahead()),
            ]
            .into_iter()
            .flatten()
            .reduce(f32::min);
            let corridor = merge(
                map.corridor(CORRIDOR_LENGTH_M, CORRIDOR_WIDTH_M),
                obstacle_map.map(|m| m.corridor(CORRIDOR_LENGTH_M, CORRIDOR_WIDTH_M)),
            );
            let state = match corridor.blocked_at_m {
                Some(at) => format!("blocked at_m {at:.3}"),
                None if corridor.is_free(args.min_observed) => "free".to_string(),
                None => "unknown".to_string(),
            };
            let nearest = nearest.map_or("none".to_string(), |d| format!("{d:.3}"));
            println!(
                "seq {} frame {} nearest_obstacle_m {nearest} corridor {state} unknown_pct {:.0} reference {}",
                h.sequence,
                h.source_frame_id,
                corridor.unknown_fraction() * 100.0,
                h.reference_id
            );
            seen += 1;
            if args.frames != 0 && seen >= args.frames {
                break;
            }
            if !args.sleep.is_zero() {
                drop(trav);
                std::thread::sleep(args.sleep);
                // A slow planner always finds a backlog here and never returns to `wait`.
                if Client::stop_requested() {
                    break 'frames;
                }
            }
        }
    }
    println!("summary frames {seen} lost {lost}");
    Ok(())
}
