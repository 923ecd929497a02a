//! Ground-plane stage benches: `ground/frame` (the whole stage, steady state with IMU and prior) at
//! 848x480 and 640x480 on synthetic rooms (`/scalar`: the scalar kernel set, for the SIMD
//! ratio in one run), and every step on its own at 848x480 (the kernel steps once per set).
//! Before the benches it prints each step's median (ms) from the stage's own timers.
//!
//! `ground/real/...`: real 640x480 Kinect frames of `../shared/rgbd/` without IMU, each run as
//! the first frame of a sequence (no prior: level fallback, re-levelling, refinement on the
//! points), as recorded and re-pitched to 44 degrees down; `/legacy` is the same frame with the
//! re-levelling and point refinement off, for the ratio in one run. Skipped, saying so, when the
//! shared folder is absent.
//!
//! Run: `cargo bench --bench ground -- --warm-up-time 1 --measurement-time 3`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::Vec3;
use mosts::cloud::deproject::{
    deproject_keyed, deproject_levelled, DeprojectParams, DeprojectScratch, Points, RayTables,
    VoxelKeys,
};
use mosts::cloud::grid::{update_grid, GridInput, GridScratch, OccupancyGrid};
use mosts::cloud::mask::{mask_color, Resizer};
use mosts::cloud::outlier::{OutlierFilter, OutlierParams};
use mosts::cloud::pca::PcaRefiner;
use mosts::cloud::ransac::{PlaneSearch, RansacParams};
use mosts::cloud::segment::{classify, classify_masked, ClassifyParams};
use mosts::cloud::voxel::VoxelGrid;
use mosts::cloud::{GroundConfig, GroundOutput, GroundStage, StepTimes};
use mosts::ingest::attitude::{levelled_from_camera, AttitudeConfig};
use mosts::ingest::synthetic::{SyntheticCamera, SyntheticConfig, Truth};
use mosts::ingest::{Frame, RgbImage};
use mosts::kernels::cloud::{self, CloudKernels};
use mosts::kernels::Isa;
use mosts::util::rng::Rng;

#[path = "../tests/common/offline_fit.rs"]
mod offline_fit;

fn frames(width: u32, n: usize) -> Vec<Frame> {
    let cfg = SyntheticConfig {
        seed: 7,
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

/// The ground-plane kernel sets this CPU runs (scalar first; AVX-512 CPUs run the AVX2 set).
fn kernel_sets() -> Vec<&'static CloudKernels> {
    let mut v: Vec<&'static CloudKernels> = Vec::new();
    for isa in [Isa::Scalar, Isa::Avx2] {
        if let Some(k) = cloud::for_isa(isa) {
            v.push(k);
        }
    }
    v
}

/// Median of each step over `rounds` passes of the sequence, printed in ms.
fn print_step_medians(label: &str, stage: &mut GroundStage, fs: &[Frame], out: &mut GroundOutput) {
    let rounds = 20;
    let mut samples: Vec<[u64; StepTimes::COUNT]> = Vec::with_capacity(rounds * fs.len());
    for _ in 0..rounds {
        for f in fs {
            stage.process(f, out).expect("process");
            samples.push(out.timings.as_array());
        }
    }
    let mut line = format!("{label} step medians (ms):");
    for (j, name) in StepTimes::NAMES.iter().enumerate() {
        let mut v: Vec<u64> = samples.iter().map(|s| s[j]).collect();
        v.sort_unstable();
        line += &format!(" {name}={:.3}", v[v.len() / 2] as f64 * 1e-6);
    }
    println!("{line}");
}

fn bench_frame(c: &mut Criterion) {
    let mut g = c.benchmark_group("ground");
    for width in [848u32, 640] {
        let fs = frames(width, 16);
        let k = fs[0].intrinsics;
        let cfg = GroundConfig::default();
        let mut out = GroundOutput::new(&cfg, &k);
        let mut stage = GroundStage::new(cfg, AttitudeConfig::default(), k).expect("stage");
        for f in &fs {
            stage.process(f, &mut out).expect("warm-up");
        }
        g.throughput(Throughput::Elements(1));
        // `frame/WxH` runs the process-wide kernel set; `frame/WxH/scalar` the scalar one.
        for (suffix, ks) in [("", cloud::best()), ("/scalar", kernel_sets()[0])] {
            stage.set_kernels(ks);
            print_step_medians(
                &format!("{width}x480 {}", ks.isa()),
                &mut stage,
                &fs,
                &mut out,
            );
            let mut i = 0usize;
            g.bench_function(format!("frame/{width}x480{suffix}"), |b| {
                b.iter(|| {
                    // Replay the sequence (the prior carries from frame to frame, as on a
                    // robot); the attitude filter sees each frame's IMU samples once per pass.
                    let f = &fs[i % fs.len()];
                    i += 1;
                    stage.process(black_box(f), &mut out).expect("process");
                    black_box(out.counts.inliers)
                })
            });
        }
    }
    g.finish();
}

fn bench_steps(c: &mut Criterion) {
    let fs = frames(848, 2);
    let f = &fs[1];
    let k = f.intrinsics;
    let cfg = GroundConfig::default();
    // The reference result: plane and levelling from the full stage.
    let mut out = GroundOutput::new(&cfg, &k);
    let mut stage = GroundStage::new(cfg.clone(), AttitudeConfig::default(), k).expect("stage");
    stage.process(&fs[0], &mut out).expect("process");
    stage.process(f, &mut out).expect("process");
    let lev = levelled_from_camera(out.gravity);
    let plane_cam = out.plane.expect("plane");
    let plane_lev = out.plane_levelled.expect("plane");

    let rays = RayTables::new(&k);
    let s = cfg.fit_stride_px as usize;
    let max_points = (k.width as usize).div_ceil(s) * (k.height as usize).div_ceil(s);
    let dp = DeprojectParams {
        stride: s,
        scale_m: f.depth.scale_m,
        min_z_m: cfg.fit_min_range_m,
        max_z_m: cfg.fit_max_range_m,
    };
    let mut pts = Points::with_capacity(max_points);
    let mut vox = VoxelGrid::new(
        max_points,
        Vec3::new(cfg.voxel_x_m, cfg.voxel_y_m, cfg.voxel_z_m),
        mosts::cloud::stage::fit_extent_m(&k, cfg.fit_max_range_m),
        (k.width as usize).div_ceil(s),
    );
    let mut cands = Points::with_capacity(max_points);
    let op = OutlierParams {
        radius_m: cfg.outlier_radius_m,
        min_neighbors: cfg.outlier_min_neighbors,
        voxel_m: [cfg.voxel_x_m, cfg.voxel_y_m, cfg.voxel_z_m],
    };
    let mut filter = OutlierFilter::with_capacity(op, max_points);
    deproject_levelled(&f.depth.data, &rays, dp, lev, &mut pts);
    vox.build(&pts);
    filter.run(&vox, &mut cands);
    println!(
        "848x480 step inputs: {} points, {} voxels, {} candidates",
        pts.len(),
        vox.len(),
        cands.len()
    );

    let mut g = c.benchmark_group("ground/step");
    g.bench_function("deproject", |b| {
        b.iter(|| deproject_levelled(black_box(&f.depth.data), &rays, dp, lev, &mut pts))
    });
    let mut keys = VoxelKeys::with_capacity(max_points);
    let mut dscratch = DeprojectScratch::new(&rays, s);
    for ks in kernel_sets() {
        g.bench_function(format!("deproject_keyed/{}", ks.isa()), |b| {
            b.iter(|| {
                deproject_keyed(
                    ks,
                    black_box(&f.depth.data),
                    &rays,
                    dp,
                    lev,
                    vox.inv_size(),
                    &mut dscratch,
                    &mut pts,
                    &mut keys,
                )
                .expect("deproject")
            })
        });
    }
    g.bench_function("voxel", |b| b.iter(|| vox.build(black_box(&pts))));
    g.bench_function("voxel_keyed", |b| {
        b.iter(|| vox.build_keyed(black_box(&pts), &keys))
    });
    g.bench_function("outlier_all_voxels", |b| {
        b.iter(|| filter.run(black_box(&vox), &mut cands))
    });
    // As in the stage: only the voxels up to two layers above the lowest half.
    let mut ys: Vec<f32> = vox.centroids.y.iter().map(|&y| -y).collect();
    let kth = ys.len() / 2;
    let cut = -*ys.select_nth_unstable_by(kth, |a, b| a.total_cmp(b)).1 - 2.0 * cfg.voxel_y_m;
    g.bench_function("outlier", |b| {
        b.iter(|| filter.run_below(black_box(&vox), cut, &mut cands))
    });
    let rp = RansacParams {
        iterations: cfg.ransac_iterations,
        prior_iterations: cfg.ransac_prior_iterations,
        max_rounds: cfg.ransac_max_rounds,
        threshold_m: cfg.ransac_threshold_m,
        eval_points: cfg.ransac_eval_points as usize,
        seed_fraction: cfg.seed_fraction,
        max_tilt_deg: cfg.max_tilt_imu_deg,
        min_height_m: cfg.min_camera_height_m,
        max_height_m: cfg.max_camera_height_m,
        prior_max_angle_deg: cfg.prior_max_angle_deg,
        prior_max_jump_m: cfg.prior_max_height_jump_m,
        below_margin_m: cfg.below_margin_m,
        max_below_fraction: cfg.max_below_fraction,
        min_inliers: cfg.min_plane_inliers as usize,
    };
    let mut search = PlaneSearch::new(max_points, cfg.ransac_eval_points as usize);
    g.bench_function("ransac_no_prior", |b| {
        b.iter(|| {
            let mut rng = Rng::new(1);
            search.search(black_box(&cands), &rp, None, &mut rng)
        })
    });
    g.bench_function("ransac_prior", |b| {
        b.iter(|| {
            let mut rng = Rng::new(1);
            search.search(black_box(&cands), &rp, Some(plane_lev), &mut rng)
        })
    });
    let mut pca = PcaRefiner::new();
    g.bench_function("pca", |b| {
        b.iter(|| pca.refine(black_box(&cands), plane_lev, cfg.ransac_threshold_m, 2))
    });
    let cp = ClassifyParams {
        scale_m: f.depth.scale_m,
        threshold_m: cfg.ground_threshold_m,
        threshold_per_m: cfg.ground_threshold_per_m,
    };
    let mut col = vec![0f32; k.width as usize];
    let mut labels = vec![0u8; (k.width * k.height) as usize];
    let mut masked = vec![0u8; labels.len() * 3];
    let mut resizer = Resizer::new(k.width, k.height, 256, 256, cfg.network_resize);
    let mut small = RgbImage::new(256, 256);
    // The SIMD steps once per kernel set (`classify/scalar`, `classify/avx2`, ...).
    for ks in kernel_sets() {
        let isa = ks.isa();
        g.bench_function(format!("classify/{isa}"), |b| {
            b.iter(|| {
                classify(
                    ks,
                    black_box(&f.depth.data),
                    &rays,
                    Some(&plane_cam),
                    cp,
                    &mut col,
                    &mut labels,
                )
                .expect("classify")
            })
        });
        g.bench_function(format!("classify_masked/{isa}"), |b| {
            b.iter(|| {
                classify_masked(
                    ks,
                    black_box(&f.depth.data),
                    &f.color.data,
                    &rays,
                    Some(&plane_cam),
                    cp,
                    &mut col,
                    &mut labels,
                    &mut masked,
                )
                .expect("classify")
            })
        });
        g.bench_function(format!("mask/{isa}"), |b| {
            b.iter(|| mask_color(ks, black_box(&f.color.data), &labels, &mut masked))
        });
        g.bench_function(format!("resize/{isa}"), |b| {
            b.iter(|| resizer.run(ks, black_box(&masked), &mut small))
        });
    }
    let mut grid = OccupancyGrid::new(&cfg.grid);
    let mut gscratch = GridScratch::new(k.width as usize, cfg.grid.stride_px);
    for ks in kernel_sets() {
        g.bench_function(format!("grid/{}", ks.isa()), |b| {
            b.iter(|| {
                let gi = GridInput {
                    depth: &f.depth.data,
                    scale_m: f.depth.scale_m,
                    rays: &rays,
                    labels: &labels,
                    plane: &plane_cam,
                };
                update_grid(ks, &mut grid, &cfg.grid, black_box(&gi), &mut gscratch).expect("grid")
            })
        });
    }
    g.finish();
}

/// The shared data folder, as the tests find it.
fn shared_dir() -> Option<std::path::PathBuf> {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    [
        std::env::var_os("MOSTS_SHARED").map(std::path::PathBuf::from),
        Some(root.join("../shared")),
        Some(std::path::PathBuf::from("/work/shared")),
    ]
    .into_iter()
    .flatten()
    .find(|p| p.is_dir())
}

fn bench_real(c: &mut Criterion) {
    let Some(shared) = shared_dir() else {
        println!(
            "ground/real: SKIPPED, no shared data folder (set MOSTS_SHARED or place ../shared)"
        );
        return;
    };
    let dir = shared.join("rgbd/open3d");
    let (color, depth) = (dir.join("TUM_color.png"), dir.join("TUM_depth.png"));
    let frame = match mosts::ingest::rgbd::read_pair(
        &color,
        &depth,
        mosts::ingest::rgbd::DepthFormat::Tum,
        525.0,
        525.0,
        319.5,
        239.5,
    ) {
        Ok(f) => f,
        Err(e) => {
            println!("ground/real: SKIPPED, {e}");
            return;
        }
    };
    // The recorded frame is pitched about 29 degrees down; 15 more give the 44.
    let steep = offline_fit::repitch(&frame, 15.0);
    let mut g = c.benchmark_group("ground/real");
    g.throughput(Throughput::Elements(1));
    for (name, f) in [("tum-640x480", &frame), ("tum-640x480-pitch44", &steep)] {
        let legacy = GroundConfig {
            relevel_no_imu: false,
            point_refine: mosts::cloud::PointRefine::Off,
            ..GroundConfig::default()
        };
        for (suffix, cfg) in [("", GroundConfig::default()), ("/legacy", legacy)] {
            let k = f.intrinsics;
            let mut out = GroundOutput::new(&cfg, &k);
            let mut stage = GroundStage::new(cfg, AttitudeConfig::default(), k).expect("stage");
            stage.process(f, &mut out).expect("warm-up");
            println!(
                "{name}{suffix}: {} ({} deg from camera up)",
                out.status,
                out.plane.map_or(f32::NAN, |p| p
                    .normal
                    .angle_between(Vec3::NEG_Y)
                    .to_degrees())
            );
            g.bench_function(format!("{name}{suffix}"), |b| {
                b.iter(|| {
                    // Every run is a first frame: no prior, no IMU.
                    stage.reset();
                    stage.process(black_box(f), &mut out).expect("process");
                    black_box(out.counts.inliers)
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench_frame, bench_steps, bench_real);
criterion_main!(benches);
