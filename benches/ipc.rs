//! `ipc/publish_receive/<payload>`: one zero-copy round through iceoryx2 shared memory, in one
//! process: loan, write the header and the first and last element of the map in place, send
//! (which also notifies the event service), receive on a subscriber, drain its wake-up, read the
//! header and those elements, release. Writing the map itself is the pipeline's work, not IPC, and
//! costs the same whether it goes to shared memory or a private buffer;
//! `ipc/publish_receive_filled/...` adds writing every element (and, for the camera frame,
//! summing one byte per page on the reader side), for comparison.
//!
//! Run: `cargo bench --bench ipc -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use mosts::client::Client;
use mosts::publish::camera::{payload_len, CameraWriter};
use mosts::publish::layout;
use mosts::publish::payload::CameraFrameHeader;
use mosts::publish::services::{self, Ipc};
use mosts::publish::{GridGeometry, GridKind, GroundPlane, PublishConfig, Publisher, Status};

const PAGE: usize = 4096;

fn touch<T: Copy>(data: &mut [T], v: T) {
    if let Some(first) = data.first_mut() {
        *first = v;
    }
    if let Some(last) = data.last_mut() {
        *last = v;
    }
}

fn ends(data: &[u8]) -> u64 {
    u64::from(data[0]) + u64::from(data[data.len() - 1])
}

fn sum_pages(data: &[u8]) -> u64 {
    data.iter().step_by(PAGE).map(|&v| u64::from(v)).sum()
}

fn grid(side: u32) -> GridGeometry {
    GridGeometry {
        width: side,
        height: side,
        resolution_m: 0.05,
        origin_x_m: 0.0,
        origin_y_m: -(side as f32) * 0.025,
        origin_yaw_rad: 0.0,
    }
}

fn bench_ipc(c: &mut Criterion) {
    let pid = std::process::id();
    let cfg = PublishConfig::with_prefix_and_root(
        &format!("bench{pid}/"),
        &format!("/tmp/mosts-bench-{pid}"),
    );
    let publisher = Publisher::create(&cfg).expect("publisher");
    let client = Client::open(&cfg).expect("client");
    let mut g = c.benchmark_group("ipc/publish_receive");
    g.throughput(Throughput::Elements(1));

    for (name, w, h, prob) in [
        (
            "traversability_image_1280x720_prob256",
            1280,
            720,
            Some((256, 256)),
        ),
        ("traversability_image_848x480", 848, 480, None),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut loan = publisher
                    .loan_traversability_image(w, h, prob, 0.5)
                    .expect("loan");
                loan.frame_mut().source_frame_id = 1;
                touch(loan.data_mut(), 1);
                loan.send().expect("send");
                client.drain_events().expect("drain");
                let v = client
                    .traversability_image
                    .receive()
                    .expect("rx")
                    .expect("sample");
                black_box((v.header().header.sequence, ends(v.classes())))
            })
        });
    }
    for side in [200u32, 400] {
        let geo = grid(side);
        g.bench_function(format!("traversability_grid_{side}x{side}"), |b| {
            b.iter(|| {
                let mut loan = publisher
                    .loan_grid(GridKind::Traversability, &geo)
                    .expect("loan");
                loan.frame_mut().source_frame_id = 1;
                touch(loan.data_mut(), 1);
                loan.send().expect("send");
                client.drain_events().expect("drain");
                let v = client
                    .traversability_grid
                    .receive()
                    .expect("rx")
                    .expect("sample");
                black_box((v.header().header.sequence, v.cells()[0]))
            })
        });
    }
    g.bench_function("ground_plane", |b| {
        let plane = GroundPlane::default();
        b.iter(|| {
            publisher.publish_ground_plane(&plane).expect("send");
            client.drain_events().expect("drain");
            black_box(client.ground_plane.receive().expect("rx").expect("sample"))
        })
    });
    g.bench_function("status", |b| {
        let status = Status::default();
        b.iter(|| {
            publisher.publish_status(&status).expect("send");
            client.drain_events().expect("drain");
            black_box(client.status.receive().expect("rx").expect("sample"))
        })
    });

    // The largest payload of all: a 1280x720 RGB-D camera frame (4.6 MB) on the input service,
    // read by a raw subscriber (ShmSource would add its copy into an ingest::Frame).
    let writer = CameraWriter::create(&cfg).expect("camera writer");
    let node = services::create_node::<Ipc>(&cfg, "bench-camera-reader").expect("node");
    let (_, svc) = services::open_slice_service::<u8, CameraFrameHeader, Ipc>(
        &node,
        &cfg,
        layout::SERVICE_CAMERA_FRAME,
        &cfg.camera,
        services::camera_limits(&cfg),
    )
    .expect("camera service");
    let sub = svc.subscriber_builder().create().expect("subscriber");
    let (w, h) = (layout::MAX_IMAGE_WIDTH, layout::MAX_IMAGE_HEIGHT);
    assert_eq!(payload_len(w, h, w, h), 1280 * 720 * 5);
    g.bench_function("camera_frame_1280x720_rgbd", |b| {
        b.iter(|| {
            let mut loan = writer.loan((w, h), (w, h)).expect("loan");
            loan.header_mut().header.source_frame_id = 1;
            let (color, depth) = loan.planes_mut();
            touch(color, 1);
            touch(depth, 1u16);
            loan.send().expect("send");
            let s = sub.receive().expect("rx").expect("sample");
            black_box((s.user_header().header.sequence, ends(s.payload())))
        })
    });
    g.finish();

    let mut g = c.benchmark_group("ipc/publish_receive_filled");
    g.throughput(Throughput::Elements(1));
    g.bench_function("traversability_image_1280x720_prob256", |b| {
        b.iter(|| {
            let mut loan = publisher
                .loan_traversability_image(1280, 720, Some((256, 256)), 0.5)
                .expect("loan");
            loan.data_mut().fill(layout::CLASS_DRIVABLE);
            loan.send().expect("send");
            client.drain_events().expect("drain");
            let v = client
                .traversability_image
                .receive()
                .expect("rx")
                .expect("sample");
            black_box(v.header().header.sequence)
        })
    });
    g.bench_function("camera_frame_1280x720_rgbd", |b| {
        b.iter(|| {
            let mut loan = writer.loan((w, h), (w, h)).expect("loan");
            let (color, depth) = loan.planes_mut();
            color.fill(7);
            depth.fill(1000);
            loan.send().expect("send");
            let s = sub.receive().expect("rx").expect("sample");
            black_box((s.user_header().header.sequence, sum_pages(s.payload())))
        })
    });
    g.finish();

    // One way, across threads, with the subscriber asleep in `Client::wait` (WaitSet on the event
    // service): from the publish stamp to the subscriber holding the sample.
    let mut g = c.benchmark_group("ipc/wake_one_way");
    g.throughput(Throughput::Elements(1));
    let (lat_tx, lat_rx) = std::sync::mpsc::channel::<u64>();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let reader = {
        let (cfg, stop) = (cfg.clone(), stop.clone());
        std::thread::spawn(move || {
            let client = Client::open(&cfg).expect("client");
            let _ = lat_tx.send(0); // ready
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                if client
                    .wait(std::time::Duration::from_millis(50))
                    .expect("wait")
                    != mosts::client::Wait::Ready
                {
                    continue;
                }
                while let Some(p) = client.ground_plane.receive().expect("rx") {
                    let now = mosts::publish::services::monotonic_ns();
                    let _ = lat_tx.send(now.saturating_sub(p.header.publish_ns));
                }
                while client.status.receive().expect("rx").is_some() {}
            }
        })
    };
    lat_rx.recv().expect("reader ready");
    g.bench_function("ground_plane", |b| {
        let plane = GroundPlane::default();
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            for _ in 0..iters {
                publisher.publish_ground_plane(&plane).expect("send");
                total += std::time::Duration::from_nanos(lat_rx.recv().expect("latency"));
            }
            total
        })
    });
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = reader.join();
    g.finish();
    drop((sub, svc, node, writer, client, publisher));
    let _ = std::fs::remove_dir_all(&cfg.root_path);
}

criterion_group!(benches, bench_ipc);
criterion_main!(benches);
