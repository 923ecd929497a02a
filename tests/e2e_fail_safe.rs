//! The fail-safe fusion end to end (`[network.fail_safe]`, `mosts::pipeline::failsafe`): a
//! `mosts run --source shm` child gets synthetic frames in lockstep, as in `e2e_pipeline.rs`, and
//! every published traversability image is compared with the test's own recomputation
//! (`e2e_common::Expected`, which runs the same fail-safe on the same frames):
//! * the default model with a reference the floor does not look like (pure black; with the
//!   default model v2 it vetoes 74-91 % of the front ground pixels of these frames, where a
//!   saturated colour such as magenta or green vetoes only 20-45 %): the network vetoes the floor
//!   in front, the frames carry `FLAG_NETWORK_VETO_FRONT` and
//!   `FLAG_GEOMETRY_FALLBACK`, the published classes equal the geometry-only map, and
//!   `Status::network_fallbacks` counts them;
//! * the default model with the floor's own reference (the embedded default): no fail-safe flag,
//!   the network's map is published (it has texture obstacles, so it is not the geometry map);
//! * a network whose output is 0 everywhere: `FLAG_NETWORK_DEGENERATE` and a fallback; 1
//!   everywhere: `FLAG_NETWORK_DEGENERATE` only, the network's (all drivable) map stands.
//!
//! The default-model cases skip with a message when this build embeds no default model.
//! Deadlines bound waiting only; nothing is timed.

mod e2e_common;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use e2e_common::{write_constant_model, Env, Expected, DEADLINE};
use mosts::client::Client;
use mosts::ingest::synthetic::{SyntheticCamera, Truth};
use mosts::ingest::Frame;
use mosts::pipeline::failsafe::Verdict;
use mosts::publish::camera::CameraWriter;
use mosts::publish::layout::*;
use mosts::publish::{FrameHeader, Status};

/// Frames per run (the first ones may have no plane yet: no network, `FLAG_NO_TEXTURE`).
const FRAMES: u64 = 6;

/// The fail-safe's bits of the status flags.
const FAIL_SAFE_FLAGS: u32 =
    FLAG_NETWORK_VETO_FRONT | FLAG_NETWORK_DEGENERATE | FLAG_GEOMETRY_FALLBACK;

/// The network the service runs.
enum Model {
    /// The embedded default model.
    Default,
    /// A model with the constant output `sigmoid(logit)`.
    Constant(f32),
}

/// The reference image the service starts with.
enum Reference {
    /// The embedded default (the synthetic room's floor).
    Default,
    /// A pure-colour image.
    Colour([u8; 3]),
}

/// One published frame with what the test computed for it.
struct Seen {
    header: FrameHeader,
    classes: Vec<u8>,
    geometry: Vec<u8>,
    verdict: Verdict,
    network_ran: bool,
}

/// Everything a run published that the checks need.
struct Run {
    frames: Vec<Seen>,
    last_status: Status,
}

/// Drain every output service; keep the traversability images and the statuses.
fn drain(c: &Client, images: &mut BTreeMap<u64, (FrameHeader, Vec<u8>)>, st: &mut Vec<Status>) {
    while let Some(v) = c.traversability_image.receive().expect("rx") {
        let h = v.header().header;
        images.insert(h.source_frame_id, (h, v.classes().to_vec()));
    }
    while c.traversability_grid.receive().expect("rx").is_some() {}
    while c.obstacle_grid.receive().expect("rx").is_some() {}
    while c.ground_plane.receive().expect("rx").is_some() {}
    while let Some(s) = c.status.receive().expect("rx") {
        st.push(s);
    }
}

fn wait_until(c: &Client, what: &str, mut done: impl FnMut(&Client) -> bool) {
    let start = Instant::now();
    while !done(c) {
        assert!(start.elapsed() < DEADLINE, "no {what} within {DEADLINE:?}");
        // Ready or not, `done` drains and looks again.
        c.wait(Duration::from_millis(200)).expect("wait");
    }
}

/// Run the service with `model` and `reference` on [`FRAMES`] synthetic frames; `None` when the
/// default model or reference is asked for and this build has none.
fn run(test: &str, model: Model, reference: Reference) -> Option<Run> {
    let mut env = Env::new(test);
    let model_path = env.dir.path().join("fail_safe_model.safetensors");
    match model {
        Model::Default => {
            let Some(bytes) = mosts::assets::default_model() else {
                eprintln!("SKIPPED: this build embeds no default model");
                return None;
            };
            std::fs::write(&model_path, bytes).expect("write model");
        }
        Model::Constant(logit) => write_constant_model(&model_path, 21, logit),
    }
    env.model = model_path;
    let ref_path = env.dir.path().join("fail_safe_reference.png");
    match reference {
        Reference::Default => {
            let Some(bytes) = mosts::assets::default_reference_png() else {
                eprintln!("SKIPPED: this build embeds no default reference");
                return None;
            };
            std::fs::write(&ref_path, bytes).expect("write reference");
        }
        Reference::Colour(rgb) => image::RgbImage::from_pixel(64, 64, image::Rgb(rgb))
            .save(&ref_path)
            .expect("write reference"),
    }
    env.reference = ref_path;
    let client = Client::open(&env.cfg.publish).expect("client");
    let mut svc = env.spawn_run();
    let writer = CameraWriter::create(&env.cfg.publish).expect("camera writer");
    let mut cam = SyntheticCamera::new(&env.cfg.synthetic).expect("camera");
    let mut expected = Expected::new(&env);
    let (mut images, mut statuses) = (BTreeMap::new(), Vec::new());
    let mut frame = Frame::default();
    let mut truth = Truth::default();
    let mut seen = Vec::new();
    for k in 0..FRAMES {
        cam.render_into(&mut frame, &mut truth).expect("render");
        writer.send_frame(&frame).expect("send frame");
        wait_until(&client, &format!("image of frame {k}"), |c| {
            drain(c, &mut images, &mut statuses);
            images.contains_key(&k)
        });
        let (header, classes) = images[&k].clone();
        let want = expected.process(&frame);
        let c = expected.counts;
        println!(
            "{test} frame {k}: flags {:#x}, front {}/{} ground px vetoed, {} low / {} high of {} \
             ground px",
            header.status_flags, c.front_vetoed, c.front_ground, c.low, c.high, c.ground
        );
        assert_eq!(
            classes
                .iter()
                .zip(&want.classes)
                .filter(|(a, b)| a != b)
                .count(),
            0,
            "{test} frame {k}: published classes differ from the recomputed ones"
        );
        let network_ran = !want.prob.is_empty();
        let mut want_flags = expected.verdict.flags();
        if !network_ran {
            want_flags |= FLAG_GEOMETRY_FALLBACK;
        }
        assert_eq!(
            header.status_flags & FAIL_SAFE_FLAGS,
            want_flags,
            "{test} frame {k}: fail-safe flags of {:#x}",
            header.status_flags
        );
        seen.push(Seen {
            header,
            classes,
            geometry: expected.geometry.clone(),
            verdict: expected.verdict,
            network_ran,
        });
    }
    wait_until(&client, "the status of the last frame", |c| {
        drain(c, &mut images, &mut statuses);
        statuses.iter().any(|s| s.frames_published == FRAMES)
    });
    let last_status = *statuses
        .iter()
        .rfind(|s| s.frames_published == FRAMES)
        .expect("status");
    let status = svc.sigterm_and_wait();
    assert!(status.success(), "exit {status:?}:\n{}", svc.log());
    let fallbacks = seen.iter().filter(|s| s.verdict.fallback()).count() as u64;
    assert_eq!(last_status.network_fallbacks, fallbacks, "{test}: counter");
    let log = svc.log();
    let lines = log
        .matches("publishing the geometry-only drivable map")
        .count();
    assert_eq!(
        lines,
        (fallbacks > 0) as usize,
        "{test}: one log line for the first fallback (then every 100th):\n{log}"
    );
    Some(Run {
        frames: seen,
        last_status,
    })
}

/// The frames the network ran on (a plane was found).
fn with_network(r: &Run) -> impl Iterator<Item = &Seen> {
    r.frames.iter().filter(|s| s.network_ran)
}

#[test]
fn a_reference_the_floor_does_not_match_falls_back_to_geometry() {
    let Some(r) = run("veto", Model::Default, Reference::Colour([0, 0, 0])) else {
        return;
    };
    let ran: Vec<&Seen> = with_network(&r).collect();
    assert!(ran.len() >= 3, "the network ran on {} frames", ran.len());
    for s in &ran {
        let h = &s.header;
        assert!(
            h.has_flag(FLAG_NETWORK_VETO_FRONT) && h.has_flag(FLAG_GEOMETRY_FALLBACK),
            "frame {}: flags {:#x}",
            h.source_frame_id,
            h.status_flags
        );
        assert_eq!(s.classes, s.geometry, "frame {}", h.source_frame_id);
        assert!(s.classes.contains(&CLASS_DRIVABLE));
        assert!(!s.classes.contains(&CLASS_TEXTURE_OBSTACLE));
    }
    assert_eq!(r.last_status.network_fallbacks, ran.len() as u64);
    assert!(r.last_status.header.has_flag(FLAG_GEOMETRY_FALLBACK));
}

#[test]
fn the_floors_own_reference_keeps_the_network_map() {
    let Some(r) = run("match", Model::Default, Reference::Default) else {
        return;
    };
    let ran: Vec<&Seen> = with_network(&r).collect();
    assert!(ran.len() >= 3, "the network ran on {} frames", ran.len());
    for s in &ran {
        let h = &s.header;
        assert!(
            !h.has_flag(FLAG_NETWORK_VETO_FRONT | FLAG_GEOMETRY_FALLBACK),
            "frame {}: flags {:#x}",
            h.source_frame_id,
            h.status_flags
        );
        assert!(s.classes.contains(&CLASS_DRIVABLE));
    }
    // The network's verdict is what went out: somewhere it vetoed floor the geometry accepts.
    assert!(ran.iter().any(|s| s.classes != s.geometry));
    assert_eq!(r.last_status.network_fallbacks, 0);
}

#[test]
fn an_all_zero_network_is_degenerate_and_falls_back() {
    let r = run(
        "zero",
        Model::Constant(-30.0),
        Reference::Colour([90, 90, 90]),
    )
    .expect("run");
    let ran: Vec<&Seen> = with_network(&r).collect();
    assert!(ran.len() >= 3, "the network ran on {} frames", ran.len());
    for s in &ran {
        let h = &s.header;
        assert!(
            h.has_flag(FLAG_NETWORK_DEGENERATE | FLAG_NETWORK_VETO_FRONT)
                && h.has_flag(FLAG_GEOMETRY_FALLBACK),
            "frame {}: flags {:#x}",
            h.source_frame_id,
            h.status_flags
        );
        assert!(s.verdict.degenerate_low, "frame {}", h.source_frame_id);
        assert_eq!(s.classes, s.geometry, "frame {}", h.source_frame_id);
    }
    assert_eq!(r.last_status.network_fallbacks, ran.len() as u64);
}

#[test]
fn an_all_one_network_is_flagged_but_not_a_fallback() {
    let r = run(
        "one",
        Model::Constant(30.0),
        Reference::Colour([90, 90, 90]),
    )
    .expect("run");
    let ran: Vec<&Seen> = with_network(&r).collect();
    assert!(ran.len() >= 3, "the network ran on {} frames", ran.len());
    for s in &ran {
        let h = &s.header;
        assert!(
            h.has_flag(FLAG_NETWORK_DEGENERATE)
                && !h.has_flag(FLAG_GEOMETRY_FALLBACK | FLAG_NETWORK_VETO_FRONT),
            "frame {}: flags {:#x}",
            h.source_frame_id,
            h.status_flags
        );
        // Everything accepted: the network's map is the geometry map.
        assert_eq!(s.classes, s.geometry, "frame {}", h.source_frame_id);
    }
    assert_eq!(r.last_status.network_fallbacks, 0);
}
