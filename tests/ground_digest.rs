//! The ground-plane stage's results are pinned: a 64-bit FNV-1a digest of every output (labels,
//! masked images, grid, planes, counts, status) over fixed synthetic sequences, for every kernel
//! set this CPU runs, with and without grid fusion. Speed work must leave the digest unchanged;
//! a deliberate change of the stage's results updates `EXPECTED` (and says why in the commit).
//!
//! The digest of the unoptimised stage (commit 450f24e) was taken by this test before the
//! fused kernels replaced the per-step loops. The no-IMU re-levelling and the final refinement on
//! the sampled points (issue 12) act only on frames levelled without gravity: these sequences
//! still give that digest with the defaults and with both switched off, and a no-IMU sequence of
//! a camera pitched 40 degrees down pins the new path (`NO_IMU_EXPECTED`).

mod common;

use common::scene::{d455_848, Aabb, Scene};
use mosts::cloud::{GroundConfig, GroundOutput, GroundStage};
use mosts::ingest::attitude::AttitudeConfig;
use mosts::ingest::synthetic::{SyntheticCamera, SyntheticConfig, Truth};
use mosts::ingest::Frame;
use mosts::kernels::{cloud, Isa};

/// Digest of the outputs of commit 450f24e (before the fused ground-plane kernels).
const EXPECTED: u64 = 0xc573_9c52_8288_6864;

/// Digest of the no-IMU sequence (re-levelling and point refinement, commit of issue 12).
const NO_IMU_EXPECTED: u64 = 0x06e5_09f2_e4be_1e45;

struct Fnv(u64);

impl Fnv {
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= x as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.bytes(&v.to_bits().to_le_bytes());
    }
}

fn digest_output(h: &mut Fnv, out: &GroundOutput) {
    h.u64(out.seq);
    h.u64(out.status.0 as u64);
    for p in [out.plane, out.plane_levelled] {
        match p {
            Some(p) => {
                h.f32(p.normal.x);
                h.f32(p.normal.y);
                h.f32(p.normal.z);
                h.f32(p.d);
            }
            None => h.u64(u64::MAX),
        }
    }
    h.bytes(&out.labels);
    let lc = out.label_counts;
    for v in [lc.ground, lc.obstacle, lc.no_depth] {
        h.u64(v as u64);
    }
    h.bytes(&out.masked.data);
    h.bytes(&out.masked_net.data);
    h.bytes(&out.grid.data.iter().map(|&v| v as u8).collect::<Vec<u8>>());
    let c = out.counts;
    for v in [c.points, c.voxels, c.candidates, c.seeds, c.inliers] {
        h.u64(v as u64);
    }
    h.u64(c.hypotheses as u64);
}

fn synthetic(width: u32, seed: u64, n: usize) -> Vec<Frame> {
    let cfg = SyntheticConfig {
        seed,
        width,
        paced: false,
        ..SyntheticConfig::default()
    };
    let mut cam = SyntheticCamera::new(&cfg).expect("synthetic camera");
    let mut truth = Truth::default();
    (0..n)
        .map(|_| {
            let mut f = Frame::default();
            cam.render_into(&mut f, &mut truth).expect("render");
            f
        })
        .collect()
}

#[test]
fn stage_outputs_match_the_pinned_digest() {
    check_digest(GroundConfig::default(), EXPECTED);
}

#[test]
fn without_relevel_and_point_refinement_the_stage_gives_the_same_digest() {
    let cfg = GroundConfig {
        relevel_no_imu: false,
        point_refine: mosts::cloud::PointRefine::Off,
        ..GroundConfig::default()
    };
    check_digest(cfg, EXPECTED);
}

#[test]
fn no_imu_steep_camera_outputs_match_the_pinned_digest() {
    let cfg = SyntheticConfig {
        seed: 5,
        width: 640,
        paced: false,
        mount_pitch_deg: 40.0,
        ..SyntheticConfig::default()
    };
    let mut cam = SyntheticCamera::new(&cfg).expect("synthetic camera");
    let mut truth = Truth::default();
    let frames: Vec<Frame> = (0..6)
        .map(|_| {
            let mut f = Frame::default();
            cam.render_into(&mut f, &mut truth).expect("render");
            f.imu.clear();
            f
        })
        .collect();
    for ks in kernel_sets() {
        let mut h = Fnv(0xcbf2_9ce4_8422_2325);
        let gcfg = GroundConfig::default();
        let k = frames[0].intrinsics;
        let mut out = GroundOutput::new(&gcfg, &k);
        let mut stage = GroundStage::new(gcfg, AttitudeConfig::default(), k).expect("stage");
        stage.set_kernels(ks);
        for f in &frames {
            stage.process(f, &mut out).expect("process");
            assert!(out.status.contains(mosts::cloud::GroundStatus::IMU_MISSING));
            digest_output(&mut h, &out);
        }
        println!("{} no IMU: digest {:#018x}", ks.isa(), h.0);
        assert_eq!(
            h.0,
            NO_IMU_EXPECTED,
            "{}: no-IMU outputs changed (digest {:#018x}, pinned {NO_IMU_EXPECTED:#018x})",
            ks.isa(),
            h.0
        );
    }
}

/// The ground-plane kernel sets this CPU runs, each once (AVX-512 CPUs run the AVX2 set).
fn kernel_sets() -> Vec<&'static cloud::CloudKernels> {
    let mut isas: Vec<&'static cloud::CloudKernels> = Vec::new();
    for isa in Isa::ALL {
        if let Some(ks) = cloud::for_isa(isa) {
            if !isas.iter().any(|k| k.isa() == ks.isa()) {
                isas.push(ks);
            }
        }
    }
    isas
}

fn check_digest(base: GroundConfig, expected: u64) {
    // A table scene without IMU (lowest-plane search) and the synthetic rooms at both sizes.
    let k = d455_848();
    let mut table = Scene::new(k, 1.2, 35.0, 2.0);
    table.boxes.push(Aabb::slab(1.2, 0.0, 1.5, 2.4, 2.2, 0.72));
    table.wall_z_m = Some(3.5);
    let mut t = table.render().frame;
    t.seq = 999;
    let mut seqs = vec![synthetic(848, 7, 10), synthetic(640, 11, 6)];
    seqs[0].push(t);

    let mut isas = Vec::new();
    for isa in Isa::ALL {
        if let Some(ks) = cloud::for_isa(isa) {
            if !isas
                .iter()
                .any(|&k: &&cloud::CloudKernels| k.isa() == ks.isa())
            {
                isas.push(ks);
            }
        }
    }
    let mut digests = Vec::new();
    for ks in &isas {
        let mut h = Fnv(0xcbf2_9ce4_8422_2325);
        for fusion in [false, true] {
            for seq in &seqs {
                let mut cfg = base.clone();
                cfg.grid.fusion = fusion;
                let k = seq[0].intrinsics;
                let mut out = GroundOutput::new(&cfg, &k);
                let mut stage = GroundStage::new(cfg, AttitudeConfig::default(), k).expect("stage");
                stage.set_kernels(ks);
                for f in seq {
                    stage.process(f, &mut out).expect("process");
                    digest_output(&mut h, &out);
                }
            }
        }
        println!("{}: digest {:#018x}", ks.isa(), h.0);
        digests.push((ks.isa(), h.0));
    }
    for (isa, d) in digests {
        assert_eq!(
            d, expected,
            "{isa}: stage outputs changed (digest {d:#018x}, pinned {expected:#018x})"
        );
    }
}
