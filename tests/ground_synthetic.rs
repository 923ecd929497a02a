//! The ground-plane stage on analytic scenes with known truth: floor plane accuracy, floor IoU,
//! detection of every obstacle >= 5 cm, walls and table tops never taken for the floor, the prior,
//! the IMU and no-IMU paths. Thresholds are asserted.

mod common;

use common::scene::*;
use glam::Vec3;
use mosts::cloud::{GroundConfig, GroundOutput, GroundStage, GroundStatus, Label};
use mosts::ingest::attitude::AttitudeConfig;

fn stage(k: mosts::ingest::Intrinsics) -> (GroundStage, GroundOutput) {
    let cfg = GroundConfig::default();
    let out = GroundOutput::new(&cfg, &k);
    let st = GroundStage::new(cfg, AttitudeConfig::default(), k).expect("stage");
    (st, out)
}

fn floor_iou(truth: &[u8], labels: &[u8]) -> f64 {
    let (mut inter, mut uni) = (0usize, 0usize);
    for (&t, &l) in truth.iter().zip(labels) {
        let a = t == T_FLOOR;
        let b = l == Label::Ground as u8;
        inter += (a && b) as usize;
        uni += (a || b) as usize;
    }
    inter as f64 / uni.max(1) as f64
}

fn fraction_labelled(truth: &[u8], labels: &[u8], class: u8, as_label: Label) -> (usize, f64) {
    let n = truth.iter().filter(|&&t| t == class).count();
    let k = truth
        .iter()
        .zip(labels)
        .filter(|(&t, &l)| t == class && l == as_label as u8)
        .count();
    (n, k as f64 / n.max(1) as f64)
}

/// Fraction of the pixels whose true height above the floor exceeds 8 cm (walls, boxes, table
/// tops) that are labelled ground.
fn high_ground(r: &Rendered, labels: &[u8]) -> f64 {
    let (mut n, mut g) = (0usize, 0usize);
    for (&h, &l) in r.truth_height.iter().zip(labels) {
        if h > 0.08 {
            n += 1;
            g += (l == Label::Ground as u8) as usize;
        }
    }
    g as f64 / n.max(1) as f64
}

/// Check one rendered scene; returns (normal error deg, IoU).
fn check_scene(scene: &Scene, use_gravity: bool, what: &str) -> (f32, f64) {
    let r = scene.render();
    let (mut st, mut out) = stage(scene.intrinsics);
    let g = use_gravity.then_some(r.gravity);
    st.process_with_gravity(&r.frame, g, &mut out)
        .expect("process");
    let plane = out
        .plane
        .unwrap_or_else(|| panic!("{what}: no plane, status {}", out.status));
    let truth_n = scene.floor_normal_camera();
    let err = plane.normal.angle_between(truth_n).to_degrees();
    assert!(err < 1.0, "{what}: normal error {err} deg");
    assert!(
        (plane.d - scene.camera_height_m).abs() < 0.03,
        "{what}: height {} vs {}",
        plane.d,
        scene.camera_height_m
    );
    let iou = floor_iou(&r.truth, &out.labels);
    assert!(iou > 0.93, "{what}: floor IoU {iou}");
    let high = high_ground(&r, &out.labels);
    assert!(
        high < 1e-3,
        "{what}: {high} of points 8 cm above the floor labelled ground"
    );
    for (i, b) in scene.boxes.iter().enumerate() {
        let (n, obst) = fraction_labelled(&r.truth, &out.labels, T_BOX0 + i as u8, Label::Obstacle);
        let height = b.max.y - b.min.y;
        if n < 20 {
            continue; // out of view
        }
        // Every pixel of the box clearly above the ground threshold is an obstacle, and the box
        // as a whole shows up (at least 20 obstacle pixels).
        let (mut above, mut above_obst) = (0usize, 0usize);
        for ((&t, &th), &l) in r.truth.iter().zip(&r.truth_height).zip(&out.labels) {
            if t == T_BOX0 + i as u8 && th > 0.045 + 0.0025 * 6.0 {
                above += 1;
                above_obst += (l == Label::Obstacle as u8) as usize;
            }
        }
        let obst_px = (obst * n as f64).round() as usize;
        assert!(
            obst_px >= 20 && above_obst as f64 >= 0.95 * above as f64,
            "{what}: box {i} ({height} m tall, {n} px): {obst_px} obstacle px, {above_obst} of {above} high px"
        );
        // Boxes clearly above the grid's 5 cm band show up as occupied cells near their footprint.
        if height >= 0.08 {
            let c = (b.min + b.max) * 0.5;
            let found = (-3..=3).any(|dx| {
                (-3..=3).any(|dz| {
                    // World (levelled) x right, z forward -> floor frame x forward, y left; the
                    // floor frame has the camera's yaw, which the world frame shares here.
                    let fx = c.z + dz as f32 * 0.05;
                    let fy = -(c.x + dx as f32 * 0.05);
                    out.grid.value_at(fx, fy) == mosts::cloud::grid::OCCUPIED
                })
            });
            assert!(found, "{what}: box {i} ({height} m) not in the grid");
        }
    }
    (err, iou)
}

#[test]
fn floor_found_across_seeds_heights_and_tilts() {
    let mut worst_err = 0.0f32;
    let mut worst_iou = 1.0f64;
    let mut seed = 10;
    for &h in &[0.3f32, 0.6, 1.0] {
        for &pitch in &[0.0f32, 10.0, 20.0] {
            for &roll in &[-10.0f32, 0.0, 8.0] {
                seed += 1;
                let k = if seed % 2 == 0 {
                    d455_848()
                } else {
                    d455_640()
                };
                let s = cluttered(k, h, pitch, roll, seed);
                for use_gravity in [true, false] {
                    let what = format!(
                        "h={h} pitch={pitch} roll={roll} seed={seed} gravity={use_gravity}"
                    );
                    let (e, iou) = check_scene(&s, use_gravity, &what);
                    worst_err = worst_err.max(e);
                    worst_iou = worst_iou.min(iou);
                }
            }
        }
    }
    println!("worst normal error {worst_err:.3} deg, worst floor IoU {worst_iou:.4}");
}

#[test]
fn table_top_with_more_points_than_the_floor_is_not_the_floor() {
    for (seed, pitch, use_gravity) in [(1u64, 35.0f32, true), (2, 35.0, false), (3, 25.0, false)] {
        let mut s = Scene::new(d455_848(), 1.2, pitch, 3.0);
        s.seed = seed;
        s.noise_per_m2 = 0.005;
        s.boxes.push(Aabb::slab(1.2, 0.0, 1.5, 2.4, 2.2, 0.72));
        s.wall_z_m = Some(3.5);
        let r = s.render();
        let table = r.truth.iter().filter(|&&t| t == T_BOX0).count();
        let floor = r.truth.iter().filter(|&&t| t == T_FLOOR).count();
        assert!(
            table > floor,
            "scene must show more table ({table}) than floor ({floor})"
        );
        let (mut st, mut out) = stage(s.intrinsics);
        st.process_with_gravity(&r.frame, use_gravity.then_some(r.gravity), &mut out)
            .expect("process");
        let p = out.plane.expect("plane");
        assert!(
            (p.d - 1.2).abs() < 0.03,
            "seed {seed}: chose {p:?} (table top would be d = 0.48), status {}, truth n {}, {:?}",
            out.status,
            s.floor_normal_camera(),
            out.counts
        );
        let (_, tg) = fraction_labelled(&r.truth, &out.labels, T_BOX0, Label::Ground);
        assert!(tg < 0.01, "{tg} of the table top labelled ground");
    }
}

#[test]
fn wall_with_more_points_than_the_floor_is_not_the_floor() {
    for (seed, pitch, use_gravity, front) in [
        (1u64, 0.0f32, true, true),
        (2, 5.0, false, true),
        (3, 10.0, false, false),
    ] {
        let mut s = Scene::new(d455_848(), 0.5, pitch, 0.0);
        s.seed = seed;
        s.noise_per_m2 = 0.005;
        if front {
            s.wall_z_m = Some(1.5);
        } else {
            s.wall_x_m = Some(0.5);
            s.wall_z_m = Some(2.5);
        }
        let r = s.render();
        let wall = r.truth.iter().filter(|&&t| t == T_WALL).count();
        let floor = r.truth.iter().filter(|&&t| t == T_FLOOR).count();
        assert!(
            wall > floor,
            "scene must show more wall ({wall}) than floor ({floor})"
        );
        let (mut st, mut out) = stage(s.intrinsics);
        st.process_with_gravity(&r.frame, use_gravity.then_some(r.gravity), &mut out)
            .expect("process");
        let p = out.plane.expect("plane");
        let err = p.normal.angle_between(s.floor_normal_camera()).to_degrees();
        assert!(err < 1.5 && (p.d - 0.5).abs() < 0.03, "seed {seed}: {p:?}");
        let wg = high_ground(&r, &out.labels);
        assert!(wg < 1e-3, "seed {seed}: {wg} of the wall labelled ground");
    }
}

#[test]
fn prior_keeps_the_floor_when_only_a_table_is_seen() {
    let k = d455_848();
    let (mut st, mut out) = stage(k);
    let s1 = cluttered(k, 1.2, 30.0, 0.0, 7);
    let r1 = s1.render();
    st.process(&r1.frame, &mut out).expect("frame 1");
    assert!((out.plane.expect("plane").d - 1.2).abs() < 0.03);
    // Frame 2: the camera looks at a table that fills the view; no floor visible. Alone this would
    // be a plausible floor 0.48 m below the camera.
    let mut s2 = Scene::new(k, 1.2, 30.0, 0.0);
    s2.seed = 8;
    s2.boxes.push(Aabb::slab(1.2, 0.0, 1.5, 6.0, 4.0, 0.72));
    let mut r2 = s2.render();
    assert_eq!(r2.truth.iter().filter(|&&t| t == T_FLOOR).count(), 0);
    r2.frame.seq = 2;
    st.process(&r2.frame, &mut out).expect("frame 2");
    assert!(
        out.status.contains(GroundStatus::PRIOR_USED),
        "{}",
        out.status
    );
    let p = out.plane.expect("prior plane");
    assert!((p.d - 1.2).abs() < 0.03, "{p:?}");
    assert_eq!(out.label_counts.ground, 0, "no table pixel may be ground");
    // Without the prior the table would have been taken: that is what the prior is for.
    let (mut fresh, mut out2) = stage(k);
    fresh.process(&r2.frame, &mut out2).expect("fresh");
    assert!(out2.plane.is_some_and(|p| (p.d - 0.48).abs() < 0.05));
}

#[test]
fn imu_samples_level_the_cloud() {
    let k = d455_848();
    let s = cluttered(k, 0.6, 18.0, -6.0, 21);
    let mut r = s.render();
    r.frame.imu = imu_at_rest(r.gravity, r.frame.capture_ns, 40);
    let (mut st, mut out) = stage(k);
    st.process(&r.frame, &mut out).expect("process");
    assert!(
        !out.status.contains(GroundStatus::IMU_MISSING),
        "{}",
        out.status
    );
    let lev = out.plane_levelled.expect("plane");
    assert!(
        lev.normal
            .angle_between(Vec3::new(0.0, -1.0, 0.0))
            .to_degrees()
            < 1.0
    );
    let err = out
        .plane
        .expect("plane")
        .normal
        .angle_between(s.floor_normal_camera())
        .to_degrees();
    assert!(err < 1.0, "{err}");
    // Next frame without samples, 0.5 s later: stale IMU, flagged, the prior levels instead.
    r.frame.imu.clear();
    r.frame.capture_ns += 500_000_000;
    r.frame.seq += 1;
    st.process(&r.frame, &mut out).expect("process");
    assert!(
        out.status.contains(GroundStatus::IMU_STALE),
        "{}",
        out.status
    );
    assert!(out.status.contains(GroundStatus::PRIOR_LEVELLING));
    assert!(out.plane.is_some());
}

#[test]
fn no_imu_first_frame_is_flagged_level_fallback() {
    let k = d455_640();
    let s = cluttered(k, 0.8, 25.0, 5.0, 3);
    let r = s.render();
    let (mut st, mut out) = stage(k);
    st.process(&r.frame, &mut out).expect("process");
    assert!(out
        .status
        .contains(GroundStatus::IMU_MISSING | GroundStatus::LEVEL_FALLBACK));
    let err = out
        .plane
        .expect("plane")
        .normal
        .angle_between(s.floor_normal_camera())
        .to_degrees();
    assert!(err < 1.0, "{err}");
}

#[test]
fn all_zero_depth_is_a_status_not_an_error() {
    let k = d455_848();
    let mut r = cluttered(k, 0.6, 10.0, 0.0, 1).render();
    r.frame.depth.data.fill(0);
    let (mut st, mut out) = stage(k);
    st.process(&r.frame, &mut out).expect("process");
    for f in [
        GroundStatus::NO_DEPTH,
        GroundStatus::NO_PLANE,
        GroundStatus::TOO_FEW_POINTS,
    ] {
        assert!(out.status.contains(f), "{}", out.status);
    }
    assert_eq!(out.label_counts.no_depth, out.labels.len());
    assert!(out.masked.data.iter().all(|&v| v == 0));
    assert_eq!(out.grid.census().1 + out.grid.census().2, 0);
}

#[test]
fn mismatched_frame_is_an_error_naming_sizes() {
    let k = d455_848();
    let mut r = cluttered(k, 0.6, 10.0, 0.0, 1).render();
    r.frame.color.reshape(640, 480);
    let (mut st, mut out) = stage(k);
    let e = st.process(&r.frame, &mut out).expect_err("mismatch");
    let msg = e.to_string();
    assert!(msg.contains("640x480") && msg.contains("848x480"), "{msg}");
}

#[test]
fn fusion_accumulates_and_keeps_obstacles() {
    let k = d455_848();
    let s = cluttered(k, 0.5, 15.0, 0.0, 5);
    let r = s.render();
    let mut cfg = GroundConfig::default();
    cfg.grid.fusion = true;
    let mut out = GroundOutput::new(&cfg, &k);
    let mut st = GroundStage::new(cfg, AttitudeConfig::default(), k).expect("stage");
    st.process(&r.frame, &mut out).expect("process");
    let (_, free1, occ1) = out.grid.census();
    st.process(&r.frame, &mut out).expect("process");
    let (_, free2, occ2) = out.grid.census();
    assert!(occ1 > 0 && free1 > 100);
    // The second pass uses the prior (a slightly different plane): a few border cells may flip.
    assert!(
        occ2 * 10 >= occ1 * 9 && free2 >= free1,
        "{occ1}->{occ2}, {free1}->{free2}"
    );
}
