//! Swap the reference texture of a running mosts service: waits until the service publishes (a
//! traversability grid arrives), sends an image file (PNG, JPEG or PNM, converted to RGB8, at most
//! 1280x720) to `<prefix>reference/image`, then waits until a published traversability grid
//! reports the new reference id.
//!
//! The reference input keeps no history (a restarted service must not replay an old reference), so
//! an image sent while no service is subscribed is lost: hence the wait for a published grid first
//! (a service subscribes to the reference input before it publishes anything).
//!
//! Run: `cargo run --release --example set_reference -- carpet.png --id 7`
//! Prints `reference 7 sent to 1 service(s)` and `reference 7 active from seq N`; exits 1 when no
//! service runs, or none took it, within `--wait-s` seconds (default 5; 0: send at once, do not
//! wait).

use std::time::{Duration, Instant};

use mosts::client::{Client, Wait};
use mosts::publish::PublishConfig;

struct Args {
    file: String,
    id: u64,
    prefix: String,
    root: String,
    wait_s: f64,
}

fn parse_args() -> Result<Args, String> {
    let mut file = None;
    let mut a = Args {
        file: String::new(),
        id: 1,
        prefix: "mosts/".into(),
        root: "/tmp/mosts-iceoryx2".into(),
        wait_s: 5.0,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = || it.next().ok_or(format!("{arg} needs a value"));
        match arg.as_str() {
            "--id" => a.id = value()?.parse().map_err(|e| format!("--id: {e}"))?,
            "--prefix" => a.prefix = value()?,
            "--root" => a.root = value()?,
            "--wait-s" => a.wait_s = value()?.parse().map_err(|e| format!("--wait-s: {e}"))?,
            "-h" | "--help" => {
                println!("set_reference FILE [--id N] [--prefix P] [--root DIR] [--wait-s S]");
                std::process::exit(0);
            }
            _ if file.is_none() && !arg.starts_with("--") => file = Some(arg),
            other => return Err(format!("unknown argument {other}")),
        }
    }
    a.file = file.ok_or("missing image FILE")?;
    Ok(a)
}

/// Release the samples of the services this tool does not read (so `wait` does not return at once).
fn drain_unused(client: &Client) -> Result<(), mosts::client::ClientError> {
    while client.traversability_image.receive()?.is_some() {}
    while client.obstacle_grid.receive()?.is_some() {}
    while client.ground_plane.receive()?.is_some() {}
    while client.status.receive()?.is_some() {}
    Ok(())
}

fn run() -> Result<bool, Box<dyn std::error::Error>> {
    let args = parse_args()?;
    let img = image::open(&args.file)
        .map_err(|e| format!("{}: {e}", args.file))?
        .to_rgb8();
    let cfg = PublishConfig::with_prefix_and_root(&args.prefix, &args.root);
    cfg.validate()?;
    let client = Client::open(&cfg)?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.wait_s.max(0.0));
    if args.wait_s > 0.0 {
        // Sending before the service has subscribed would reach nobody: wait until it publishes.
        let mut running = false;
        while !running && Instant::now() < deadline {
            if client.wait(Duration::from_millis(100))? == Wait::Interrupted {
                return Ok(false);
            }
            drain_unused(&client)?;
            while client.traversability_grid.receive()?.is_some() {
                running = true;
            }
        }
        if !running {
            eprintln!(
                "no mosts service publishes under prefix {} (root {}) within {} s",
                args.prefix, args.root, args.wait_s
            );
            return Ok(false);
        }
    }
    let reached = client.send_reference(args.id, img.width(), img.height(), img.as_raw())?;
    println!("reference {} sent to {reached} service(s)", args.id);
    if args.wait_s <= 0.0 {
        return Ok(true);
    }
    if reached == 0 {
        eprintln!("reference {} reached no service", args.id);
        return Ok(false);
    }
    while Instant::now() < deadline {
        if client.wait(Duration::from_millis(100))? == Wait::Interrupted {
            return Ok(false);
        }
        drain_unused(&client)?;
        while let Some(g) = client.traversability_grid.receive()? {
            let h = g.header().header;
            if h.reference_id == args.id {
                println!("reference {} active from seq {}", args.id, h.sequence);
                return Ok(true);
            }
        }
    }
    eprintln!(
        "reference {} not reported active within {} s",
        args.id, args.wait_s
    );
    Ok(false)
}

fn main() {
    match run() {
        Ok(true) => {}
        Ok(false) => std::process::exit(1),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
