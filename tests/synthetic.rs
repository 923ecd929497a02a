//! The synthetic camera against its own ground truth: floor pixels lie on the true plane within the
//! noise model, small objects are 0.5-5 cm tall, the IMU agrees with the motion (gravity at rest,
//! body rates integrate to the pose change), frames are bit-identical per seed, the steady state
//! allocates nothing, and previews are written under `target/synthetic/` for a person to look at.

#[path = "common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::{allocs, CountingAlloc};

use glam::{Quat, Vec3};
use mosts::ingest::synthetic::{
    class, CameraPose, ObjectKind, SyntheticCamera, SyntheticConfig, Truth, TruthClass,
};
use mosts::ingest::{Frame, Next, Source};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

fn cfg(seed: u64) -> SyntheticConfig {
    SyntheticConfig {
        seed,
        paced: false,
        ..SyntheticConfig::default()
    }
}

/// Signed height above the true floor of pixel i (camera-frame deprojection), and the bound on
/// the error the noise model allows there.
fn height_and_bound(
    frame: &Frame,
    truth: &Truth,
    i: usize,
    rms_frac_4m: f32,
) -> Option<(f32, f32)> {
    let k = frame.intrinsics;
    let raw = frame.depth.data[i];
    if raw == 0 {
        return None;
    }
    let z = raw as f32 * frame.depth.scale_m;
    let (u, v) = ((i % k.width as usize) as f32, (i / k.width as usize) as f32);
    let dir = Vec3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
    let p = dir * z;
    let h = truth.floor_normal.dot(p) + truth.floor_d_m;
    // sigma of the true depth, which may exceed the measured one by the noise itself.
    let z_true = z * 1.1;
    let sigma = rms_frac_4m * 4.0 / 16.0 * z_true * z_true;
    // Irwin-Hall noise is bounded at 3.47 sigma; plus half a quantum, plus float slack.
    let bound = (3.47 * sigma + frame.depth.scale_m) * truth.floor_normal.dot(dir).abs() + 1e-4;
    Some((h, bound))
}

#[test]
fn floor_pixels_lie_on_the_true_plane_and_small_objects_are_low() {
    for seed in [1u64, 2, 3, 4] {
        let c = cfg(seed);
        let mut cam = SyntheticCamera::new(&c).expect("camera");
        let (mut frame, mut truth) = (Frame::default(), Truth::default());
        let mut floor_px = 0usize;
        for _ in 0..4 {
            cam.render_into(&mut frame, &mut truth).expect("render");
            frame.validate().expect("valid frame");
            assert!((truth.floor_normal.length() - 1.0).abs() < 1e-5);
            assert!(
                truth.floor_normal.dot(Vec3::new(0.0, -1.0, 0.0)) > 0.9,
                "normal points up"
            );
            assert!((0.15..=1.05).contains(&truth.height_m));
            assert!(truth.pitch_rad.abs() <= 20f32.to_radians() + 1e-4);
            assert!(truth.roll_rad.abs() <= 20f32.to_radians() + 1e-4);
            for i in 0..truth.labels.len() {
                let Some((h, bound)) = height_and_bound(&frame, &truth, i, c.depth_rms_frac_at_4m)
                else {
                    assert_eq!(truth.class_at(i), TruthClass::NoDepth, "pixel {i}");
                    continue;
                };
                match truth.class_at(i) {
                    TruthClass::Floor | TruthClass::FloorPatch => {
                        floor_px += 1;
                        assert!(
                            h.abs() <= bound,
                            "seed {seed} px {i}: floor off plane by {h} > {bound}"
                        );
                    }
                    TruthClass::SmallObject => {
                        assert!(h > -bound && h < 0.05 + bound, "small object at {h} m");
                    }
                    TruthClass::NoDepth => {
                        panic!("label says no depth but depth is {}", frame.depth.data[i])
                    }
                    _ => {}
                }
            }
        }
        assert!(
            floor_px > 10_000,
            "seed {seed}: only {floor_px} floor pixels"
        );
        for o in &cam.scene().objects {
            if o.class == class::SMALL_OBJECT {
                assert!(
                    (0.005 - 1e-6..0.05).contains(&o.height_m),
                    "{:?} {}",
                    o.kind,
                    o.height_m
                );
            } else {
                assert!(o.height_m >= 0.05);
            }
        }
        assert!(cam
            .scene()
            .objects
            .iter()
            .any(|o| o.kind == ObjectKind::Table));
    }
}

#[test]
fn table_tops_are_obstacles_above_the_floor() {
    let mut cam = SyntheticCamera::new(&cfg(5)).expect("camera");
    let table = cam
        .scene()
        .objects
        .iter()
        .position(|o| o.kind == ObjectKind::Table)
        .expect("a table");
    let o = &cam.scene().objects[table];
    let centre = (o.aabb_min + o.aabb_max) * 0.5;
    // Look at the table from 2.2 m away, from above its top.
    let eye = Vec3::new(centre.x - 2.2, centre.y, o.height_m + 0.3);
    let eye = Vec3::new(eye.x.clamp(0.2, cam.scene().size.x - 0.2), eye.y, eye.z);
    let to = centre - eye;
    let pose = CameraPose {
        position: eye,
        yaw_rad: to.y.atan2(to.x),
        pitch_rad: 0.25,
        roll_rad: 0.0,
    };
    let (mut frame, mut truth) = (Frame::default(), Truth::default());
    cam.render_at(&pose, &mut frame, &mut truth);
    let c = cfg(5);
    let mut high = 0;
    for i in 0..truth.labels.len() {
        if truth.instance[i] as usize == table + 1 {
            assert_eq!(truth.labels[i] & 0x7F, class::LARGE_OBSTACLE);
            if let Some((h, _)) = height_and_bound(&frame, &truth, i, c.depth_rms_frac_at_4m) {
                if h > 0.4 {
                    high += 1;
                }
            }
        }
    }
    assert!(high > 500, "table top visible: {high} pixels above 0.4 m");
}

#[test]
fn imu_at_rest_reads_the_gravity_reaction() {
    let c = SyntheticConfig {
        speed_mps: 0.0,
        max_tilt_deg: 0.0,
        height_bob_m: 0.0,
        ..cfg(7)
    };
    let mut cam = SyntheticCamera::new(&c).expect("camera");
    let (mut frame, mut truth) = (Frame::default(), Truth::default());
    let (mut acc, mut gyr, mut n) = (Vec3::ZERO, Vec3::ZERO, 0);
    let mut last = 0u64;
    for _ in 0..30 {
        cam.render_into(&mut frame, &mut truth).expect("render");
        assert!(
            frame.imu.len() >= 6 && frame.imu.len() <= 7,
            "{}",
            frame.imu.len()
        );
        for s in &frame.imu {
            assert!(s.stamp_ns > last && s.stamp_ns <= frame.capture_ns);
            last = s.stamp_ns;
            acc += s.accel_mps2;
            gyr += s.gyro_radps;
            n += 1;
        }
    }
    let (acc, gyr) = (acc / n as f32, gyr / n as f32);
    let bias = c.accel_bias_mps2 * 1.8;
    assert!(
        (acc - Vec3::new(0.0, -9.80665, 0.0)).length() < bias,
        "mean accel {acc}"
    );
    assert!(
        gyr.length() < c.gyro_bias_radps * 1.8 + 1e-3,
        "mean gyro {gyr}"
    );
    assert!(truth.pitch_rad.abs() < 1e-6 && truth.roll_rad.abs() < 1e-6);
}

#[test]
fn gyro_integrates_to_the_pose_change_and_accel_points_up() {
    let c = SyntheticConfig {
        accel_noise_mps2: 0.0,
        gyro_noise_radps: 0.0,
        accel_bias_mps2: 0.0,
        gyro_bias_radps: 0.0,
        ..cfg(8)
    };
    let mut cam = SyntheticCamera::new(&c).expect("camera");
    let (mut frame, mut truth) = (Frame::default(), Truth::default());
    cam.render_into(&mut frame, &mut truth).expect("render");
    let mut q_prev = Quat::from_mat3(&truth.pose.expect("pose").world_from_camera());
    let mut stamp_prev = frame.capture_ns;
    for _ in 0..20 {
        cam.render_into(&mut frame, &mut truth).expect("render");
        // Integrate body rates over (prev capture, capture] (piecewise constant, right value).
        let mut q = q_prev;
        let mut t = stamp_prev;
        for s in &frame.imu {
            let dt = (s.stamp_ns - t) as f32 * 1e-9;
            q = (q * Quat::from_scaled_axis(s.gyro_radps * dt)).normalize();
            t = s.stamp_ns;
        }
        if let Some(s) = frame.imu.last() {
            let dt = (frame.capture_ns - t) as f32 * 1e-9;
            q = (q * Quat::from_scaled_axis(s.gyro_radps * dt)).normalize();
        }
        let q_true = Quat::from_mat3(&truth.pose.expect("pose").world_from_camera());
        let err = q.angle_between(q_true);
        assert!(
            err < 0.3f32.to_radians(),
            "gyro integration off by {} deg",
            err.to_degrees()
        );
        // Specific force is dominated by the gravity reaction: it points up, opposite gravity.
        for s in &frame.imu {
            let up = s.accel_mps2.normalize();
            assert!(
                up.dot(truth.floor_normal) > 0.97,
                "{up} vs {}",
                truth.floor_normal
            );
        }
        q_prev = q_true;
        stamp_prev = frame.capture_ns;
    }
}

#[test]
fn same_seed_same_frames_bit_for_bit() {
    let mut a = SyntheticCamera::new(&cfg(11)).expect("camera");
    let mut b = SyntheticCamera::new(&cfg(11)).expect("camera");
    let mut c = SyntheticCamera::new(&cfg(12)).expect("camera");
    let (mut fa, mut fb, mut fc) = (Frame::default(), Frame::default(), Frame::default());
    for _ in 0..3 {
        assert_eq!(a.next_into(&mut fa).expect("a"), Next::Frame);
        b.next_into(&mut fb).expect("b");
        c.next_into(&mut fc).expect("c");
        assert!(fa.depth.data == fb.depth.data && fa.color.data == fb.color.data);
        assert_eq!(fa, fb);
        assert_eq!(a.truth(), b.truth());
        assert_ne!(fa.depth.data, fc.depth.data);
    }
}

#[test]
fn frame_count_ends_the_stream_and_640_works() {
    let c = SyntheticConfig {
        frames: 2,
        width: 640,
        height: 480,
        ..cfg(3)
    };
    let mut cam = SyntheticCamera::new(&c).expect("camera");
    let mut f = Frame::default();
    assert_eq!(cam.info().intrinsics.width, 640);
    assert!(
        (2.0 * (cam.info().intrinsics.cx / cam.info().intrinsics.fx).atan()).to_degrees() - 87.0
            < 0.01
    );
    assert_eq!(cam.next_into(&mut f).expect("1"), Next::Frame);
    assert_eq!(cam.next_into(&mut f).expect("2"), Next::Frame);
    assert_eq!(cam.next_into(&mut f).expect("3"), Next::End);
    assert_eq!((f.color.width, f.depth.height, f.seq), (640, 480, 1));
}

#[test]
fn bad_config_is_an_error() {
    let c = SyntheticConfig {
        max_range_m: f32::NAN,
        ..cfg(1)
    };
    let err = SyntheticCamera::new(&c).err().expect("rejected");
    assert!(err.to_string().contains("synthetic.max_range_m"), "{err}");
}

#[test]
fn steady_state_allocates_nothing() {
    let mut cam = SyntheticCamera::new(&cfg(13)).expect("camera");
    let (mut frame, mut truth) = (Frame::default(), Truth::default());
    for _ in 0..2 {
        cam.render_into(&mut frame, &mut truth).expect("warm-up");
        cam.next_into(&mut frame).expect("warm-up");
    }
    frame.imu.reserve(16);
    let before = allocs();
    for _ in 0..5 {
        cam.render_into(&mut frame, &mut truth).expect("render");
        cam.next_into(&mut frame).expect("render");
    }
    assert_eq!(allocs() - before, 0, "allocations in the steady state");
}

/// Writes colour, depth (false colour) and truth previews under target/synthetic/.
#[test]
fn write_previews() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/synthetic");
    std::fs::create_dir_all(&dir).expect("mkdir");
    for seed in [1u64, 2, 3, 4] {
        let mut cam = SyntheticCamera::new(&cfg(seed)).expect("camera");
        let (mut frame, mut truth) = (Frame::default(), Truth::default());
        for _ in 0..30 {
            cam.render_into(&mut frame, &mut truth).expect("render");
        }
        let (w, h) = (frame.color.width, frame.color.height);
        let mut depth_rgb = vec![0u8; (w * h * 3) as usize];
        let mut label_rgb = vec![0u8; (w * h * 3) as usize];
        for i in 0..(w * h) as usize {
            let z = frame.depth.data[i] as f32 * frame.depth.scale_m;
            let t = (z / 6.0).clamp(0.0, 1.0);
            let c = if frame.depth.data[i] == 0 {
                [0, 0, 0]
            } else {
                [
                    (255.0 * (1.0 - t)) as u8,
                    (255.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8,
                    (255.0 * t) as u8,
                ]
            };
            depth_rgb[i * 3..i * 3 + 3].copy_from_slice(&c);
            let l = match truth.class_at(i) {
                TruthClass::Floor => [60, 90, 230],
                TruthClass::SmallObject => [250, 220, 0],
                TruthClass::LargeObstacle => [220, 40, 40],
                TruthClass::WallOther => [150, 150, 150],
                TruthClass::FloorPatch => [40, 200, 200],
                TruthClass::NoDepth => [0, 0, 0],
            };
            label_rgb[i * 3..i * 3 + 3].copy_from_slice(&l);
        }
        let save = |name: &str, data: &[u8]| {
            image::save_buffer(
                dir.join(format!("seed{seed}_{name}.png")),
                data,
                w,
                h,
                image::ExtendedColorType::Rgb8,
            )
            .expect("write preview");
        };
        save("color", &frame.color.data);
        save("depth", &depth_rgb);
        save("truth", &label_rgb);
    }
}

/// CPU time of this thread in seconds (utime + stime from /proc; Linux only, 10 ms ticks).
fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Prints the CPU time per rendered frame (not an assertion: speed lives in the bench). Run with
/// `cargo test --release --test synthetic -- --ignored --nocapture cpu_time`.
#[test]
#[ignore]
fn cpu_time_per_frame() {
    for (w, h, objects) in [(848u32, 480u32, true), (640, 480, true), (848, 480, false)] {
        let mut c = SyntheticConfig {
            width: w,
            height: h,
            ..cfg(1)
        };
        if !objects {
            (c.table_count, c.furniture_count, c.small_object_count) = (0, 0, 0);
        }
        let mut cam = SyntheticCamera::new(&c).expect("camera");
        let (mut frame, mut truth) = (Frame::default(), Truth::default());
        cam.render_into(&mut frame, &mut truth).expect("warm-up");
        let n = 90;
        let t0 = thread_cpu_s().unwrap_or(0.0);
        for _ in 0..n {
            cam.render_into(&mut frame, &mut truth).expect("render");
        }
        let t1 = thread_cpu_s().unwrap_or(0.0);
        println!(
            "{w}x{h}{}: {:.2} ms CPU per frame over {n} frames",
            if objects { "" } else { " (empty room)" },
            (t1 - t0) * 1e3 / n as f64
        );
    }
}

/// `$MOSTS_SHARED`, then `<crate>/../shared`, then `/work/shared`.
fn shared_dir() -> Option<std::path::PathBuf> {
    let crate_dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    std::env::var_os("MOSTS_SHARED")
        .map(std::path::PathBuf::from)
        .into_iter()
        .chain([crate_dir.join("../shared"), "/work/shared".into()])
        .find(|p| p.is_dir())
}

#[test]
fn image_textures_are_used_and_bad_files_skipped() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let class_dir = tmp.path().join("Checker");
    std::fs::create_dir_all(&class_dir).expect("mkdir");
    let mut px = vec![0u8; 32 * 32 * 3];
    for (i, p) in px.chunks_exact_mut(3).enumerate() {
        let on = ((i % 32) / 4 + (i / 32) / 4) % 2 == 0;
        p.copy_from_slice(if on { &[250, 250, 250] } else { &[120, 40, 40] });
    }
    image::save_buffer(
        class_dir.join("a.png"),
        &px,
        32,
        32,
        image::ExtendedColorType::Rgb8,
    )
    .expect("png");
    std::fs::write(class_dir.join("broken.png"), b"not a png").expect("write");
    let c = SyntheticConfig {
        texture_dir: tmp.path().display().to_string(),
        image_texture_probability: 1.0,
        ..cfg(2)
    };
    let cam = SyntheticCamera::new(&c).expect("camera");
    assert!(
        cam.scene().floor_pattern.is_none(),
        "floor uses the image texture"
    );
    let skipped = cam.skipped_textures();
    assert_eq!(skipped.len(), 1, "{skipped:?}");
    assert!(skipped[0].0.ends_with("broken.png"));
}

/// With the shared texture photos present, render a room with a photographed floor and save it.
#[test]
fn shared_photo_floor_preview() {
    let Some(shared) = shared_dir() else {
        println!("skipping: no shared/ folder (set MOSTS_SHARED)");
        return;
    };
    let dir = shared.join("textures/ambientcg/WoodFloor");
    if !dir.is_dir() {
        println!("skipping: {} absent", dir.display());
        return;
    }
    let c = SyntheticConfig {
        texture_dir: dir.display().to_string(),
        image_texture_probability: 1.0,
        ..cfg(3)
    };
    let mut cam = SyntheticCamera::new(&c).expect("camera");
    assert!(cam.scene().floor_pattern.is_none());
    let (mut frame, mut truth) = (Frame::default(), Truth::default());
    cam.render_into(&mut frame, &mut truth).expect("render");
    let out = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/synthetic");
    std::fs::create_dir_all(&out).expect("mkdir");
    image::save_buffer(
        out.join("photo_floor_color.png"),
        &frame.color.data,
        frame.color.width,
        frame.color.height,
        image::ExtendedColorType::Rgb8,
    )
    .expect("write preview");
}

#[test]
fn paced_stream_delivers_in_order() {
    let c = SyntheticConfig {
        paced: true,
        fps: 200.0,
        frames: 3,
        width: 64,
        height: 48,
        ..cfg(6)
    };
    let mut cam = SyntheticCamera::new(&c).expect("camera");
    let mut f = Frame::default();
    let mut stamps = Vec::new();
    while cam.next_into(&mut f).expect("frame") == Next::Frame {
        stamps.push(f.capture_ns);
        assert_eq!(cam.truth().seq, f.seq);
    }
    assert_eq!(stamps, vec![1_000_000_000, 1_005_000_000, 1_010_000_000]);
}
