//! End to end across processes: the test renders synthetic frames and feeds them to a
//! `mosts run --source shm` child through the camera input service, one frame at a time (lockstep:
//! the next frame goes out when the outputs of the previous one arrived, so the run is
//! deterministic), reads every output with `mosts::client` and recomputes every map itself with
//! the same library calls in order (`e2e_common::Expected`).
//!
//! * every published sequence number arrives, in order; the maps equal the recomputed ones; a
//!   reference sent by a planner takes effect within one frame; SIGTERM drains and exits 0;
//! * faults: an all-zero depth frame, a NaN IMU sample, a wrong-size image and a malformed input
//!   frame (header contradicting its payload) are flagged (rejected ones also counted in
//!   `Status::frames_rejected`) and the next frame is processed; kill -9 of the service and a restart while the subscriber waits
//!   (it keeps working without reopening); a subscriber killed while holding samples does not
//!   stop the publisher.
//!
//! Deadlines bound waiting only; nothing is timed.

mod e2e_common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use e2e_common::{texture, Env, Expected, Maps, DEADLINE};
use mosts::client::{Client, Wait};
use mosts::ingest::synthetic::SyntheticCamera;
use mosts::ingest::Frame;
use mosts::publish::camera::CameraWriter;
use mosts::publish::layout::*;
use mosts::publish::payload::fnv1a64;
use mosts::publish::{FrameHeader, PublishConfig, Status};

/// Everything received, by service.
#[derive(Default)]
struct Seen {
    images: BTreeMap<u64, (FrameHeader, Vec<u8>, Vec<u8>)>,
    image_seqs: Vec<u64>,
    trav: BTreeMap<u64, (FrameHeader, Vec<i8>)>,
    trav_seqs: Vec<u64>,
    obstacles: BTreeMap<u64, (FrameHeader, Vec<i8>)>,
    obstacle_seqs: Vec<u64>,
    statuses: Vec<Status>,
}

impl Seen {
    fn drain(&mut self, c: &Client) {
        while let Some(v) = c.traversability_image.receive().expect("rx") {
            let h = v.header().header;
            self.image_seqs.push(h.sequence);
            let prob = v.probability().map(|p| p.to_vec()).unwrap_or_default();
            self.images
                .insert(h.source_frame_id, (h, v.classes().to_vec(), prob));
        }
        while let Some(g) = c.traversability_grid.receive().expect("rx") {
            let h = g.header().header;
            self.trav_seqs.push(h.sequence);
            self.trav.insert(h.source_frame_id, (h, g.cells().to_vec()));
        }
        while let Some(g) = c.obstacle_grid.receive().expect("rx") {
            let h = g.header().header;
            self.obstacle_seqs.push(h.sequence);
            self.obstacles
                .insert(h.source_frame_id, (h, g.cells().to_vec()));
        }
        while c.ground_plane.receive().expect("rx").is_some() {}
        while let Some(s) = c.status.receive().expect("rx") {
            self.statuses.push(s);
        }
    }

    fn wait(&mut self, c: &Client, what: &str, mut done: impl FnMut(&Seen) -> bool) {
        let start = Instant::now();
        while !done(self) {
            assert!(start.elapsed() < DEADLINE, "no {what} within {DEADLINE:?}");
            if c.wait(Duration::from_millis(200)).expect("wait") == Wait::Ready {
                self.drain(c);
            }
        }
    }

    /// Wait for all three maps of `frame` and return them with the image header.
    fn frame(&mut self, c: &Client, frame: u64) -> (FrameHeader, Maps) {
        self.wait(c, &format!("outputs of frame {frame}"), |s| {
            s.images.contains_key(&frame)
                && s.trav.contains_key(&frame)
                && s.obstacles.contains_key(&frame)
        });
        let (h, classes, prob) = self.images[&frame].clone();
        let maps = Maps {
            classes,
            prob,
            trav_grid: self.trav[&frame].1.clone(),
            obstacle_grid: self.obstacles[&frame].1.clone(),
        };
        (h, maps)
    }
}

fn assert_maps_eq(frame: u64, got: &Maps, want: &Maps) {
    let diff = |a: &[u8], b: &[u8]| a.iter().zip(b).filter(|(x, y)| x != y).count();
    let diff_i = |a: &[i8], b: &[i8]| a.iter().zip(b).filter(|(x, y)| x != y).count();
    assert_eq!(
        got.classes.len(),
        want.classes.len(),
        "frame {frame}: class image size"
    );
    assert_eq!(
        diff(&got.classes, &want.classes),
        0,
        "frame {frame}: class pixels differ"
    );
    assert_eq!(
        got.prob.len(),
        want.prob.len(),
        "frame {frame}: probability plane"
    );
    assert_eq!(
        diff(&got.prob, &want.prob),
        0,
        "frame {frame}: probabilities differ"
    );
    assert_eq!(
        diff_i(&got.trav_grid, &want.trav_grid),
        0,
        "frame {frame}: traversability grid differs"
    );
    assert_eq!(
        diff_i(&got.obstacle_grid, &want.obstacle_grid),
        0,
        "frame {frame}: obstacle grid differs"
    );
}

fn in_order_from_one(seqs: &[u64]) -> bool {
    seqs.iter().copied().eq(1..=seqs.len() as u64)
}

#[test]
fn maps_sequences_and_reference_swap() {
    let env = Env::new("main");
    let client = Client::open(&env.cfg.publish).expect("client");
    let mut svc = env.spawn_run();
    let writer = CameraWriter::create(&env.cfg.publish).expect("camera writer");
    let mut cam = SyntheticCamera::new(&env.cfg.synthetic).expect("camera");
    let mut expected = Expected::new(&env);
    let mut seen = Seen::default();
    let new_ref = texture(40, 32, 2);
    let new_hash = fnv1a64(new_ref.as_raw());
    let (swap_at, frames) = (8u64, 16u64);
    let mut frame = Frame::default();
    for k in 0..frames {
        cam.next_frame(&mut frame);
        if k == swap_at {
            let n = client
                .send_reference(7, new_ref.width(), new_ref.height(), new_ref.as_raw())
                .expect("send reference");
            assert_eq!(n, 1, "the service receives references");
        }
        writer.send_frame(&frame).expect("send frame");
        let (h, got) = seen.frame(&client, k);
        // The swap takes effect with the frame sent after it, or the one after that (a frame
        // may already be past the network when the reference arrives: within one frame).
        match k {
            _ if k < swap_at => assert_eq!(h.reference_id, 0, "frame {k}"),
            _ if k > swap_at => assert_eq!(h.reference_id, 7, "frame {k}: swap not in effect"),
            _ => {}
        }
        if h.reference_id == 7 && expected.reference_id != 7 {
            assert!(
                h.has_flag(FLAG_REFERENCE_CHANGED),
                "frame {k}: changed flag"
            );
            assert_eq!(h.reference_hash, new_hash);
            expected.set_reference(7, &new_ref);
        } else {
            assert!(!h.has_flag(FLAG_REFERENCE_CHANGED), "frame {k}");
        }
        let want = expected.process(&frame);
        assert_maps_eq(k, &got, &want);
    }
    seen.drain(&client);
    for (name, seqs) in [
        ("traversability image", &seen.image_seqs),
        ("traversability grid", &seen.trav_seqs),
        ("obstacle grid", &seen.obstacle_seqs),
    ] {
        assert!(in_order_from_one(seqs), "{name} sequences: {seqs:?}");
        assert_eq!(seqs.len() as u64, frames, "{name}: every frame once");
    }
    let last = seen.statuses.last().expect("status");
    assert_eq!(last.frames_published, frames);
    assert_eq!(last.drops, [0; 6], "lossless run");
    let status = svc.sigterm_and_wait();
    assert!(status.success(), "exit {status:?}:\n{}", svc.log());
    let log = svc.log();
    assert!(log.contains("msg=\"ready"), "{log}");
    assert!(log.contains("draining"), "{log}");
}

/// Frame `f` shrunk to `w x h` (a driver that changed resolution): consistent in itself.
fn shrunk(f: &Frame, w: u32, h: u32) -> Frame {
    let mut s = f.clone();
    s.color.reshape(w, h);
    s.depth.reshape(w, h);
    s.intrinsics.width = w;
    s.intrinsics.height = h;
    s.color_intrinsics = s.intrinsics;
    s
}

#[test]
fn bad_frames_are_flagged_and_the_next_is_processed() {
    let env = Env::new("faults");
    let client = Client::open(&env.cfg.publish).expect("client");
    let _svc = env.spawn_run();
    let writer = CameraWriter::create(&env.cfg.publish).expect("camera writer");
    let mut cam = SyntheticCamera::new(&env.cfg.synthetic).expect("camera");
    let mut expected = Expected::new(&env);
    let mut seen = Seen::default();
    let mut frame = Frame::default();
    let mut seq = 0u64;
    let mut send = |frame: &mut Frame, seen: &mut Seen, expected: &mut Expected| {
        frame.seq = seq;
        seq += 1;
        writer.send_frame(frame).expect("send");
        let (h, got) = seen.frame(&client, frame.seq);
        assert_maps_eq(frame.seq, &got, &expected.process(frame));
        h
    };
    for _ in 0..2 {
        cam.next_frame(&mut frame);
        let h = send(&mut frame, &mut seen, &mut expected);
        assert!(!h.has_flag(FLAG_NO_DEPTH | FLAG_IMU_INVALID | FLAG_INPUT_INVALID));
    }
    // All-zero depth.
    cam.next_frame(&mut frame);
    frame.depth.data.fill(0);
    let h = send(&mut frame, &mut seen, &mut expected);
    assert!(h.has_flag(FLAG_NO_DEPTH), "flags {:#x}", h.status_flags);
    cam.next_frame(&mut frame);
    let h = send(&mut frame, &mut seen, &mut expected);
    assert!(!h.has_flag(FLAG_NO_DEPTH), "flags {:#x}", h.status_flags);
    // A NaN IMU sample.
    cam.next_frame(&mut frame);
    assert!(!frame.imu.is_empty());
    frame.imu[0].accel_mps2.x = f32::NAN;
    let h = send(&mut frame, &mut seen, &mut expected);
    assert!(h.has_flag(FLAG_IMU_INVALID), "flags {:#x}", h.status_flags);
    cam.next_frame(&mut frame);
    let h = send(&mut frame, &mut seen, &mut expected);
    assert!(!h.has_flag(FLAG_IMU_INVALID), "flags {:#x}", h.status_flags);
    // A wrong-size image: rejected (reported on the status at once), the next frame processed
    // and flagged.
    cam.next_frame(&mut frame);
    let mut bad = shrunk(&frame, 320, 240);
    bad.seq = 1000;
    writer.send_frame(&bad).expect("send");
    seen.wait(&client, "a status reporting the rejected frame", |s| {
        s.statuses
            .iter()
            .any(|st| st.header.has_flag(FLAG_INPUT_INVALID) && st.frames_rejected == 1)
    });
    let h = send(&mut frame, &mut seen, &mut expected);
    assert!(
        h.has_flag(FLAG_INPUT_INVALID),
        "flags {:#x}",
        h.status_flags
    );
    assert!(!seen.images.contains_key(&1000));
    cam.next_frame(&mut frame);
    let h = send(&mut frame, &mut seen, &mut expected);
    assert!(
        !h.has_flag(FLAG_INPUT_INVALID),
        "flags {:#x}",
        h.status_flags
    );
    // A malformed input frame (its header claims a depth plane the payload does not hold):
    // rejected by the shared-memory source, reported and counted the same way.
    let statuses_before = seen.statuses.len();
    let mut loan = writer.loan((64, 48), (64, 48)).expect("loan");
    loan.header_mut().header.source_frame_id = 2000;
    loan.header_mut().depth_width = 65;
    loan.send().expect("send");
    seen.wait(&client, "a status reporting the malformed frame", |s| {
        s.statuses[statuses_before..]
            .iter()
            .any(|st| st.header.has_flag(FLAG_INPUT_INVALID) && st.frames_rejected == 2)
    });
    cam.next_frame(&mut frame);
    let h = send(&mut frame, &mut seen, &mut expected);
    assert!(
        h.has_flag(FLAG_INPUT_INVALID),
        "flags {:#x}",
        h.status_flags
    );
    assert!(!seen.images.contains_key(&2000));
    cam.next_frame(&mut frame);
    let h = send(&mut frame, &mut seen, &mut expected);
    assert!(
        !h.has_flag(FLAG_INPUT_INVALID),
        "flags {:#x}",
        h.status_flags
    );
}

#[test]
fn service_sigkill_and_restart_while_the_subscriber_waits() {
    let env = Env::new("restart");
    let client = Client::open(&env.cfg.publish).expect("client");
    let writer = CameraWriter::create(&env.cfg.publish).expect("camera writer");
    let mut cam = SyntheticCamera::new(&env.cfg.synthetic).expect("camera");
    let mut seen = Seen::default();
    let mut frame = Frame::default();
    for run in 0..2u64 {
        let mut svc = env.spawn_run();
        let mut expected = Expected::new(&env); // a restarted service starts without a prior
        for _ in 0..3 {
            cam.next_frame(&mut frame);
            writer.send_frame(&frame).expect("send");
            let (h, got) = seen.frame(&client, frame.seq);
            assert_maps_eq(frame.seq, &got, &expected.process(&frame));
            assert_eq!(
                h.sequence,
                (frame.seq % 3) + 1,
                "run {run}: sequences restart at 1"
            );
        }
        svc.sigkill();
    }
}

/// Child mode of `killed_subscriber_does_not_stop_the_publisher`: hold samples until killed.
#[test]
#[ignore = "child process of killed_subscriber_does_not_stop_the_publisher"]
fn child_holds_samples() {
    let (Ok(prefix), Ok(root)) = (
        std::env::var("MOSTS_TEST_PREFIX"),
        std::env::var("MOSTS_TEST_ROOT"),
    ) else {
        return;
    };
    let client =
        Client::open(&PublishConfig::with_prefix_and_root(&prefix, &root)).expect("client");
    let mut held = vec![];
    while held.len() < 2 {
        client.wait(Duration::from_millis(100)).expect("wait");
        if let Some(v) = client.traversability_image.receive().expect("rx") {
            held.push(v);
        }
    }
    println!("holding {} samples", held.len());
    std::thread::sleep(Duration::from_secs(120));
}

#[test]
fn killed_subscriber_does_not_stop_the_publisher() {
    let env = Env::new("deadsub");
    let client = Client::open(&env.cfg.publish).expect("client");
    let _svc = env.spawn_run();
    let writer = CameraWriter::create(&env.cfg.publish).expect("camera writer");
    let mut cam = SyntheticCamera::new(&env.cfg.synthetic).expect("camera");
    let mut seen = Seen::default();
    let mut frame = Frame::default();
    let mut holder = Command::new(std::env::current_exe().expect("test exe"))
        .args(["--exact", "child_holds_samples", "--ignored", "--nocapture"])
        .env("MOSTS_TEST_PREFIX", &env.cfg.publish.prefix)
        .env("MOSTS_TEST_ROOT", &env.cfg.publish.root_path)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn holder");
    let (tx, rx) = std::sync::mpsc::channel();
    let out = holder.stdout.take().expect("piped");
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if line.contains("holding") {
                let _ = tx.send(());
            }
        }
    });
    let start = Instant::now();
    loop {
        cam.next_frame(&mut frame);
        writer.send_frame(&frame).expect("send");
        seen.frame(&client, frame.seq);
        if rx.try_recv().is_ok() {
            break;
        }
        assert!(
            start.elapsed() < DEADLINE,
            "the holder never held its samples"
        );
    }
    // Killed mid-read, samples still borrowed.
    let _ = holder.kill();
    let _ = holder.wait();
    let first = frame.seq + 1;
    for _ in 0..12 {
        cam.next_frame(&mut frame);
        writer.send_frame(&frame).expect("send");
        seen.frame(&client, frame.seq);
    }
    assert!((first..=frame.seq).all(|f| seen.images.contains_key(&f)));
    assert!(in_order_from_one(&seen.image_seqs), "{:?}", seen.image_seqs);
}

/// Render the next synthetic frame.
trait NextFrame {
    fn next_frame(&mut self, f: &mut Frame);
}

impl NextFrame for SyntheticCamera {
    fn next_frame(&mut self, f: &mut Frame) {
        let mut t = mosts::ingest::synthetic::Truth::default();
        self.render_into(f, &mut t).expect("render");
    }
}
