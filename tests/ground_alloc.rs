//! The ground-plane stage allocates nothing per frame after warm-up: a counting global allocator
//! over many frames (synthetic rooms with IMU, the same rooms seen from a camera pitched 25 degrees
//! without IMU samples (re-levelling and the point refinement), a table scene that triggers the
//! lowest-plane search, an all-zero depth frame, the prior path, log-odds fusion).

mod common;

#[path = "common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::{allocs, CountingAlloc};

use common::scene::{cluttered, d455_848, Aabb, Scene};
use mosts::cloud::{GroundConfig, GroundOutput, GroundStage, GroundStatus};
use mosts::ingest::attitude::AttitudeConfig;
use mosts::ingest::synthetic::{SyntheticCamera, SyntheticConfig, Truth};
use mosts::ingest::{Frame, ImuKind};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

#[test]
fn steady_state_allocates_nothing() {
    // Frames prepared before counting.
    let scfg = SyntheticConfig {
        seed: 3,
        paced: false,
        ..SyntheticConfig::default()
    };
    let mut cam = SyntheticCamera::new(&scfg).expect("camera");
    let mut frames: Vec<Frame> = Vec::new();
    let mut truth = Truth::default();
    for _ in 0..12 {
        let mut f = Frame::default();
        cam.render_into(&mut f, &mut truth).expect("render");
        frames.push(f);
    }
    let k = d455_848();
    let mut table = Scene::new(k, 1.2, 35.0, 2.0);
    table.boxes.push(Aabb::slab(1.2, 0.0, 1.5, 2.4, 2.2, 0.72));
    table.wall_z_m = Some(3.5);
    let mut t = table.render().frame;
    let mut zero = cluttered(k, 0.5, 10.0, 0.0, 2).render().frame;
    zero.depth.data.fill(0);
    // Interleave: the zero frame breaks the plane (prior used), the table frame has no IMU.
    let mut seq = Vec::new();
    for (i, f) in frames.into_iter().enumerate() {
        seq.push(f);
        if i % 4 == 3 {
            zero.seq = 100 + i as u64;
            seq.push(zero.clone());
        }
    }
    t.seq = 999;
    seq.push(t);
    for fusion in [false, true] {
        let mut cfg = GroundConfig::default();
        cfg.grid.fusion = fusion;
        let mut out = GroundOutput::new(&cfg, &k);
        let mut stage = GroundStage::new(cfg, AttitudeConfig::default(), k).expect("stage");
        // Warm-up: one pass.
        for f in &seq {
            stage.process(f, &mut out).expect("process");
        }
        let mut flags = GroundStatus::OK;
        let before = allocs();
        for _ in 0..3 {
            for f in &seq {
                stage.process(f, &mut out).expect("process");
                flags.insert(out.status);
            }
        }
        let n = allocs() - before;
        assert_eq!(n, 0, "fusion={fusion}: {n} allocations in the steady state");
        // The frames did exercise the fallback paths.
        assert!(
            flags.contains(GroundStatus::PRIOR_USED | GroundStatus::NO_DEPTH),
            "{flags}"
        );
    }
}

#[test]
fn no_imu_relevelling_allocates_nothing() {
    // A source without IMU (a new stage, as the pipeline builds for it) and a camera pitched 25
    // degrees: the first plane is tilted, so the stage re-levels and refines on points.
    let mut pitched = SyntheticCamera::new(&SyntheticConfig {
        seed: 5,
        paced: false,
        mount_pitch_deg: 25.0,
        ..SyntheticConfig::default()
    })
    .expect("pitched camera");
    let mut truth = Truth::default();
    let mut seq = Vec::new();
    for _ in 0..6 {
        let mut f = Frame::default();
        pitched.render_into(&mut f, &mut truth).expect("render");
        f.imu.clear();
        seq.push(f);
    }
    let k = seq[0].intrinsics;
    let cfg = GroundConfig::default();
    let mut out = GroundOutput::new(&cfg, &k);
    let mut stage = GroundStage::new(cfg, AttitudeConfig::default(), k).expect("stage");
    stage.set_imu_kind(ImuKind::Absent);
    let mut flags = GroundStatus::OK;
    for f in &seq {
        stage.process(f, &mut out).expect("process");
    }
    let before = allocs();
    for _ in 0..3 {
        // Each pass starts the sequence again: the first frame has no prior to level by.
        stage.reset();
        for f in &seq {
            stage.process(f, &mut out).expect("process");
            flags.insert(out.status);
        }
    }
    let n = allocs() - before;
    assert_eq!(n, 0, "{n} allocations in the steady state without IMU");
    assert!(flags.contains(GroundStatus::RELEVELLED), "{flags}");
}
