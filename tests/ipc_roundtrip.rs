//! Publisher -> iceoryx2 -> client in one process: every payload arrives intact and in order, the
//! reference input and the camera input work, a subscriber that stops reading never blocks the
//! publisher, and bad requests are errors that name the service.
//!
//! Each test uses its own prefix and root path (parallel tests do not collide) and removes the root.

use std::time::Duration;

use mosts::client::{Client, Wait};
use mosts::ingest::{Frame, ImuSample, IngestError, Next, Source};
use mosts::publish::camera::{CameraWriter, ShmSource};
use mosts::publish::layout::{self, CELL_OCCUPIED};
use mosts::publish::payload::fnv1a64;
use mosts::publish::{fake, GridKind, GroundPlane, PublishConfig, PublishError, Publisher, Status};

struct Root(PublishConfig);

impl Root {
    fn new(test: &str) -> Self {
        let pid = std::process::id();
        Root(PublishConfig::with_prefix_and_root(
            &format!("t{pid}-{test}/"),
            &format!("/tmp/mosts-test-{pid}-{test}"),
        ))
    }
}

impl Drop for Root {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0.root_path);
    }
}

fn publish_frame(p: &Publisher, seq: u64) {
    let mut g = p.loan_grid(GridKind::Obstacles, &fake::GRID).expect("loan");
    g.frame_mut().source_frame_id = seq;
    g.frame_mut().capture_ns = 1000 + seq;
    fake::fill_grid(g.data_mut(), seq, false);
    g.send().expect("send");
    let mut t = p
        .loan_grid(GridKind::Traversability, &fake::GRID)
        .expect("loan");
    t.frame_mut().source_frame_id = seq;
    fake::fill_grid(t.data_mut(), seq, true);
    t.send().expect("send");
    let (w, h) = fake::IMAGE;
    let mut img = p
        .loan_traversability_image(w, h, Some(fake::PROB), 0.5)
        .expect("loan");
    img.frame_mut().source_frame_id = seq;
    let (classes, prob) = img.planes_mut();
    fake::fill_image(classes, prob, seq);
    img.send().expect("send");
    let mut plane = GroundPlane {
        camera_height_m: seq as f32,
        ..GroundPlane::default()
    };
    plane.header.source_frame_id = seq;
    p.publish_ground_plane(&plane).expect("send");
    let status = Status {
        frames_in: seq,
        ..Status::default()
    };
    p.publish_status(&status).expect("send");
}

#[test]
fn every_payload_arrives_in_order_and_intact() {
    let root = Root::new("order");
    let cfg = &root.0;
    let publisher = Publisher::create(cfg).expect("publisher");
    let client = Client::open(cfg).expect("client");
    let mut expect_grid = vec![0i8; 200 * 200];
    let mut expect_trav = vec![0i8; 200 * 200];
    let mut expect_classes = vec![0u8; (fake::IMAGE.0 * fake::IMAGE.1) as usize];
    let mut expect_prob = vec![0u8; (fake::PROB.0 * fake::PROB.1) as usize];
    for seq in 1..=20u64 {
        publish_frame(&publisher, seq);
        // The subscriber keeps up: exactly this frame is queued on every service.
        assert_eq!(
            client.wait(Duration::from_secs(5)).expect("wait"),
            Wait::Ready
        );
        let g = client.obstacle_grid.receive().expect("rx").expect("grid");
        let h = g.header();
        assert_eq!(h.header.sequence, seq);
        assert_eq!(h.header.source_frame_id, seq);
        assert_eq!(h.header.capture_ns, 1000 + seq);
        assert_eq!(h.header.layout_version, layout::LAYOUT_VERSION);
        assert!(h.header.publish_ns > 0);
        assert_eq!((h.width, h.height, h.resolution_m), (200, 200, 0.05));
        fake::fill_grid(&mut expect_grid, seq, false);
        assert_eq!(g.cells(), &expect_grid[..]);
        let d = g.map().nearest_occupied_ahead().expect("box");
        let x = fake::box_near_x_m(seq) + 0.025;
        assert!((d - (x * x + 0.025 * 0.025).sqrt()).abs() < 1e-3, "{d}");
        drop(g);

        let t = client
            .traversability_grid
            .receive()
            .expect("rx")
            .expect("grid");
        assert_eq!(t.header().header.sequence, seq);
        fake::fill_grid(&mut expect_trav, seq, true);
        assert_eq!(t.cells(), &expect_trav[..]);
        assert!(t.cells().iter().filter(|&&c| c == CELL_OCCUPIED).count() > 8);
        drop(t);

        let img = client
            .traversability_image
            .receive()
            .expect("rx")
            .expect("img");
        assert_eq!(img.header().header.sequence, seq);
        fake::fill_image(&mut expect_classes, &mut expect_prob, seq);
        assert_eq!(img.classes(), &expect_classes[..]);
        assert_eq!(img.probability().expect("prob"), &expect_prob[..]);
        drop(img);

        let plane = client.ground_plane.receive().expect("rx").expect("plane");
        assert_eq!(plane.header.sequence, seq);
        assert_eq!(plane.camera_height_m, seq as f32);
        let status = client.status.receive().expect("rx").expect("status");
        assert_eq!(status.frames_in, seq);

        // Nothing else queued.
        assert!(client.obstacle_grid.receive().expect("rx").is_none());
        assert!(client.traversability_image.receive().expect("rx").is_none());
    }
    assert_eq!(
        client.wait(Duration::from_millis(50)).expect("wait"),
        Wait::Timeout
    );
}

#[test]
fn late_joiner_gets_the_last_sample() {
    let root = Root::new("history");
    let publisher = Publisher::create(&root.0).expect("publisher");
    for seq in 1..=3 {
        publish_frame(&publisher, seq);
    }
    let client = Client::open(&root.0).expect("client");
    // History is handed over when the publisher next looks for new subscribers.
    publisher.update_connections().expect("update");
    assert_eq!(
        client.wait(Duration::from_secs(5)).expect("wait"),
        Wait::Ready
    );
    let g = client.obstacle_grid.latest().expect("rx").expect("history");
    assert_eq!(g.header().header.sequence, 3);
}

#[test]
fn stalled_subscriber_never_blocks_the_publisher() {
    let root = Root::new("stall");
    let publisher = Publisher::create(&root.0).expect("publisher");
    let stalled = Client::open(&root.0).expect("stalled client");
    // It holds the maximum number of samples and never reads again.
    publish_frame(&publisher, 1);
    publish_frame(&publisher, 2);
    let held: Vec<_> = (0..2)
        .map(|_| stalled.obstacle_grid.receive().expect("rx").expect("grid"))
        .collect();
    for seq in 3..=300 {
        publish_frame(&publisher, seq);
    }
    // A fresh subscriber sees the newest, the stalled one still holds its two and then finds only
    // the newest `buffer_size` samples (oldest overwritten).
    let fresh = Client::open(&root.0).expect("client");
    publisher.update_connections().expect("update");
    let g = fresh.obstacle_grid.latest().expect("rx").expect("grid");
    assert_eq!(g.header().header.sequence, 300);
    assert_eq!(held[0].header().header.sequence, 1);
    drop(held);
    let mut seqs = vec![];
    while let Some(g) = stalled.obstacle_grid.receive().expect("rx") {
        seqs.push(g.header().header.sequence);
    }
    assert_eq!(seqs, vec![299, 300]);
}

#[test]
fn reference_image_reaches_the_publisher() {
    let root = Root::new("reference");
    let publisher = Publisher::create(&root.0).expect("publisher");
    let client = Client::open(&root.0).expect("client");
    assert!(publisher.try_receive_reference().expect("rx").is_none());
    let (w, h) = (64u32, 48u32);
    let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i % 251) as u8).collect();
    assert_eq!(client.send_reference(9, w, h, &rgb).expect("send"), 1);
    let newer: Vec<u8> = rgb.iter().map(|v| v ^ 0xff).collect();
    client.send_reference(10, w, h, &newer).expect("send");
    let r = publisher
        .try_receive_reference()
        .expect("rx")
        .expect("reference");
    // The newest wins.
    assert_eq!(r.header().header.reference_id, 10);
    assert_eq!((r.header().width, r.header().height), (w, h));
    assert_eq!(r.rgb(), &newer[..]);
    assert_eq!(r.header().header.reference_hash, fnv1a64(&newer));
    drop(r);
    assert!(publisher.try_receive_reference().expect("rx").is_none());

    let err = client
        .send_reference(3, w, h, &rgb[1..])
        .expect_err("bad size");
    assert!(err.to_string().contains("64x48"), "{err}");
    assert!(client.send_reference(0, w, h, &rgb).is_err());
}

#[test]
fn oversized_maps_are_refused_with_the_service_name() {
    let root = Root::new("oversize");
    let publisher = Publisher::create(&root.0).expect("publisher");
    let err = publisher
        .loan_traversability_image(1281, 10, None, 0.5)
        .err()
        .expect("too wide");
    assert!(matches!(err, PublishError::TooLarge { .. }));
    assert!(err.to_string().contains("traversability/image"), "{err}");
    let mut geo = fake::GRID;
    geo.width = 401;
    let err = publisher
        .loan_grid(GridKind::Obstacles, &geo)
        .err()
        .expect("grid too large");
    assert!(err.to_string().contains("obstacles/grid"), "{err}");
}

fn camera_frame(seq: u64, w: u32, h: u32) -> Frame {
    let mut f = Frame {
        seq,
        capture_ns: 5_000 + seq,
        ..Frame::default()
    };
    f.intrinsics.width = w;
    f.intrinsics.height = h;
    f.color_intrinsics = f.intrinsics;
    f.color.reshape(w, h);
    for (i, v) in f.color.data.iter_mut().enumerate() {
        *v = (i as u64 * 7 + seq) as u8;
    }
    f.depth.reshape(w, h);
    f.depth.scale_m = 0.001;
    for (i, v) in f.depth.data.iter_mut().enumerate() {
        *v = (i as u64 * 13 + seq) as u16;
    }
    f.imu = (0..3)
        .map(|k| ImuSample {
            stamp_ns: seq * 10 + k,
            accel_mps2: glam::Vec3::new(0.0, -9.81, k as f32),
            gyro_radps: glam::Vec3::splat(0.01),
        })
        .collect();
    f
}

#[test]
fn camera_input_feeds_the_shm_source() {
    let root = Root::new("camera");
    let mut source = ShmSource::open(&root.0, Duration::from_millis(100)).expect("source");
    let writer = CameraWriter::create(&root.0).expect("writer");
    let mut frame = Frame::default();
    assert_eq!(source.next_into(&mut frame).expect("idle"), Next::Idle);
    let sent = camera_frame(4, 64, 48);
    assert_eq!(writer.send_frame(&sent).expect("send"), 1);
    assert_eq!(source.next_into(&mut frame).expect("frame"), Next::Frame);
    assert_eq!(frame, sent);
    assert_eq!(source.info().intrinsics, sent.intrinsics);

    // A malformed frame (depth plane larger than the payload claims) is skipped, the next one
    // is delivered.
    let mut bad = writer.loan((64, 48), (64, 48)).expect("loan");
    bad.header_mut().depth_width = 65;
    bad.send().expect("send");
    writer.send_frame(&camera_frame(5, 64, 48)).expect("send");
    assert_eq!(source.next_into(&mut frame).expect("frame"), Next::Frame);
    assert_eq!(frame.seq, 5);
    assert_eq!(
        source.rejected_frames(),
        0,
        "the newer frame superseded the bad one"
    );
    let mut bad = writer.loan((64, 48), (64, 48)).expect("loan");
    bad.header_mut().depth_width = 65;
    bad.send().expect("send");
    match source.next_into(&mut frame) {
        Err(IngestError::FrameRejected { reason, .. }) => {
            assert!(reason.contains("depth 65x48"), "{reason}")
        }
        other => panic!("a malformed frame must be reported, got {other:?}"),
    }
    assert_eq!(source.rejected_frames(), 1);
    assert_eq!(source.next_into(&mut frame).expect("idle"), Next::Idle);
    writer.send_frame(&camera_frame(6, 32, 24)).expect("send");
    assert_eq!(source.next_into(&mut frame).expect("frame"), Next::Frame);
    assert_eq!(frame, camera_frame(6, 32, 24));
}

#[test]
fn shm_source_is_send() {
    fn assert_send<T: Send>() {}
    assert_send::<ShmSource>();
}

#[test]
fn client_with_default_queues_opens_a_differently_configured_service() {
    let root = Root::new("qos");
    let mut service_cfg = root.0.clone();
    service_cfg.max_subscribers = 12;
    service_cfg.max_nodes = 40;
    service_cfg.obstacle_grid.buffer_size = 1;
    service_cfg.obstacle_grid.history_size = 0;
    service_cfg.traversability_image.buffer_size = 6;
    let publisher = Publisher::create(&service_cfg).expect("publisher");
    // The planner only knows prefix and root.
    let client = Client::open(&root.0).expect("client opens whatever limits exist");
    publish_frame(&publisher, 1);
    publish_frame(&publisher, 2);
    let grids: Vec<u64> = std::iter::from_fn(|| {
        client
            .obstacle_grid
            .receive()
            .expect("rx")
            .map(|g| g.header().header.sequence)
    })
    .collect();
    assert_eq!(grids, vec![2], "buffer of one: the newest only");
    let images = std::iter::from_fn(|| client.traversability_image.receive().expect("rx")).count();
    assert_eq!(images, 2);
}
