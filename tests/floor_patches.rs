//! Flat floor patches of the synthetic rooms (`synthetic.floor_patches_per_room`): they render
//! with their own material and truth class [`class::FLOOR_PATCH`], the rest of the room is the
//! same as without them, the ground stage keeps them as floor (plane inliers), the DAS label marks
//! them not drivable, and a seed fixes them. (At the default of 0 patches every output is the one
//! of before: `tests/ground_digest.rs` and the other pinned tests prove that.)

use glam::Vec3;
use mosts::cloud::{GroundConfig, GroundOutput, GroundStage, Label};
use mosts::eval::synthetic_das::{drivable_label, make_synthetic_das, SyntheticDasOptions};
use mosts::ingest::attitude::AttitudeConfig;
use mosts::ingest::synthetic::{
    class, CameraPose, Scene, SyntheticCamera, SyntheticConfig, Truth, TruthClass,
};
use mosts::ingest::{Frame, Next};

/// A small camera, `patches` floor patches per room.
fn cfg(seed: u64, patches: usize) -> SyntheticConfig {
    SyntheticConfig {
        seed,
        width: 424,
        height: 240,
        floor_texture_size: 256,
        paced: false,
        floor_patches_per_room: patches,
        ..SyntheticConfig::default()
    }
}

#[test]
fn patches_are_drawn_as_configured_and_fixed_by_the_seed() {
    assert_eq!(SyntheticConfig::default().floor_patches_per_room, 0);
    let none = Scene::generate(&cfg(1, 0), 1, &[]);
    assert!(none.floor_patches.is_empty());
    for seed in [1u64, 2, 3, 4, 5] {
        let c = cfg(seed, 4);
        let a = Scene::generate(&c, seed, &[]);
        let b = Scene::generate(&c, seed, &[]);
        assert_eq!(a.floor_patches, b.floor_patches, "seed {seed}");
        assert!(
            (2..=4).contains(&a.floor_patches.len()),
            "seed {seed}: {} patches",
            a.floor_patches.len()
        );
        // Nothing else in the room changes: same size, objects, path, materials before theirs.
        let plain = Scene::generate(&cfg(seed, 0), seed, &[]);
        assert_eq!(a.size, plain.size);
        assert_eq!(a.objects, plain.objects);
        assert_eq!(a.prims, plain.prims);
        assert_eq!(
            (a.path_center, a.path_radii),
            (plain.path_center, plain.path_radii)
        );
        assert_eq!(
            a.materials.len(),
            plain.materials.len() + a.floor_patches.len()
        );
        for p in &a.floor_patches {
            assert!(p.material >= plain.materials.len(), "own material");
            let extent = 2.0 * p.half.x.max(p.half.y);
            assert!(
                extent <= c.floor_patch_max_m + 1e-4
                    && p.radius <= 0.5 * 2f32.sqrt() * c.floor_patch_max_m + 1e-4,
                "seed {seed}: {p:?}"
            );
            assert!(p.center.x - p.radius >= 0.0 && p.center.x + p.radius <= a.size.x);
            assert!(p.center.y - p.radius >= 0.0 && p.center.y + p.radius <= a.size.y);
            assert!(a.floor_patch_at(p.center.x, p.center.y) == Some(p.material));
        }
        let other = Scene::generate(&cfg(seed + 100, 4), seed + 100, &[]);
        assert_ne!(a.floor_patches, other.floor_patches);
    }
}

/// World point where pixel (u, v) of `pose` meets the floor plane z = 0.
fn floor_point(pose: &CameraPose, c: &SyntheticConfig, u: f32, v: f32) -> Option<Vec3> {
    let k = c.intrinsics();
    let d = pose.world_from_camera() * Vec3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
    (d.z < 0.0).then(|| pose.position + d * (-pose.position.z / d.z))
}

#[test]
fn patches_render_with_their_own_material_and_class() {
    // An empty room (no shadows), looked at straight down from 0.6 m over each patch's centre.
    let c = SyntheticConfig {
        table_count: 0,
        furniture_count: 0,
        small_object_count: 0,
        ..cfg(3, 4)
    };
    let mut cam = SyntheticCamera::new(&c).expect("camera");
    let scene = cam.scene().clone();
    assert!(!scene.floor_patches.is_empty());
    let shade = 0.6 + 0.42 * Vec3::new(0.3, 0.2, 1.0).normalize().z;
    let (mut frame, mut truth) = (Frame::default(), Truth::default());
    let (w, h) = (c.width as usize, c.height as usize);
    for patch in &scene.floor_patches {
        let pose = CameraPose {
            position: patch.center.extend(0.6),
            yaw_rad: 0.3,
            pitch_rad: std::f32::consts::FRAC_PI_2,
            roll_rad: 0.0,
        };
        cam.render_at(&pose, &mut frame, &mut truth);
        let (mut on, mut agree, mut close, mut checked, mut mismatch) = (0, 0, 0, 0, 0);
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let Some(p) = floor_point(&pose, &c, u as f32, v as f32) else {
                    continue;
                };
                let label = truth.labels[i] & !class::NO_DEPTH_FLAG;
                let want = scene.floor_patch_at(p.x, p.y);
                assert!(label == class::FLOOR || label == class::FLOOR_PATCH);
                if (label == class::FLOOR_PATCH) != want.is_some() {
                    mismatch += 1; // a pixel centre on an outline, rounded the other way
                    continue;
                }
                let Some(m) = want else { continue };
                on += 1;
                assert_eq!(truth.instance[i], 0);
                // Central pixels sample the finest level: colour = texel x shade + noise (< 4).
                if (u as i64 - w as i64 / 2).abs() < 40 && (v as i64 - h as i64 / 2).abs() < 40 {
                    checked += 1;
                    let texel = scene.materials[m].sample(p.x, p.y, 0.0);
                    let floor = scene.materials[scene.floor_material].sample(p.x, p.y, 0.0);
                    let px = &frame.color.data[i * 3..i * 3 + 3];
                    let err = |t: [u8; 3]| {
                        (0..3)
                            .map(|k| (px[k] as f32 - t[k] as f32 * shade).abs())
                            .fold(0.0, f32::max)
                    };
                    agree += usize::from(err(texel) <= 5.0);
                    close += usize::from(err(texel) < err(floor));
                }
            }
        }
        assert!(on > 500, "{on} patch pixels under {patch:?}");
        assert!(
            mismatch * 100 < on,
            "{mismatch} of {on} outline pixels disagree"
        );
        assert!(checked > 100);
        // Texel-edge rounding between this ray and the renderer's costs a few pixels.
        assert!(
            agree * 100 >= checked * 90,
            "{agree} of {checked} match the patch texture"
        );
        assert!(
            close * 100 >= checked * 80,
            "{close} of {checked} closer to the patch"
        );
    }
}

#[test]
fn patches_only_relabel_floor_and_keep_depth_on_the_floor_plane() {
    for seed in [2u64, 5] {
        let mut with = SyntheticCamera::new(&cfg(seed, 4)).expect("camera");
        let mut without = SyntheticCamera::new(&cfg(seed, 0)).expect("camera");
        let (mut fa, mut ta) = (Frame::default(), Truth::default());
        let (mut fb, mut tb) = (Frame::default(), Truth::default());
        let mut patch_px = 0;
        for _ in 0..6 {
            with.render_into(&mut fa, &mut ta).expect("render");
            without.render_into(&mut fb, &mut tb).expect("render");
            assert_eq!(ta.pose, tb.pose);
            for (i, (&a, &b)) in ta.labels.iter().zip(&tb.labels).enumerate() {
                let (a, b) = (a & !class::NO_DEPTH_FLAG, b & !class::NO_DEPTH_FLAG);
                if a == class::FLOOR_PATCH {
                    assert_eq!(b, class::FLOOR, "seed {seed} pixel {i}");
                    assert!(ta.class_at(i) == TruthClass::FloorPatch || fa.depth.data[i] == 0);
                    patch_px += 1;
                    if fa.depth.data[i] != 0 && fb.depth.data[i] != 0 {
                        // Same surface: the depths differ by the noise alone.
                        let (za, zb) = (fa.depth.data[i] as f32, fb.depth.data[i] as f32);
                        let z = zb * fb.depth.scale_m;
                        let tol = 2.0 * 3.47 * 0.005 * z * z / fb.depth.scale_m + 2.0;
                        assert!(
                            (za - zb).abs() <= tol,
                            "seed {seed} pixel {i}: {za} vs {zb}"
                        );
                    }
                } else {
                    assert_eq!(a, b, "seed {seed} pixel {i}");
                }
            }
        }
        assert!(
            patch_px > 1000,
            "seed {seed}: {patch_px} patch pixels in view"
        );
    }
}

#[test]
fn ground_stage_labels_patches_floor_and_the_das_label_not_drivable() {
    let (mut patch, mut patch_ground, mut floor, mut floor_ground) = (0usize, 0, 0usize, 0);
    for seed in [1u64, 2, 3] {
        let c = cfg(seed, 4);
        let mut cam = SyntheticCamera::new(&c).expect("camera");
        let k = c.intrinsics();
        let gcfg = GroundConfig::default();
        let mut out = GroundOutput::new(&gcfg, &k);
        let mut stage = GroundStage::new(gcfg, AttitudeConfig::default(), k).expect("stage");
        let (mut frame, mut truth) = (Frame::default(), Truth::default());
        let mut label = Vec::new();
        for f in 0..10 {
            if cam.render_into(&mut frame, &mut truth).expect("render") == Next::End {
                break;
            }
            stage.process(&frame, &mut out).expect("process");
            drivable_label(&truth, &mut label);
            for (i, &t) in truth.labels.iter().enumerate() {
                assert_eq!(label[i] == 255, class::is_drivable(t));
                if t & class::NO_DEPTH_FLAG != 0 {
                    continue;
                }
                if t == class::FLOOR_PATCH {
                    assert_eq!(label[i], 0, "a floor patch is not drivable");
                    assert!(class::is_floor_plane(t));
                }
                if f < 3 {
                    continue; // let the attitude filter settle
                }
                let g = usize::from(out.labels[i] == Label::Ground as u8);
                match t {
                    class::FLOOR_PATCH => (patch, patch_ground) = (patch + 1, patch_ground + g),
                    class::FLOOR => (floor, floor_ground) = (floor + 1, floor_ground + g),
                    _ => {}
                }
            }
        }
    }
    let (pr, fr) = (
        patch_ground as f64 / patch.max(1) as f64,
        floor_ground as f64 / floor.max(1) as f64,
    );
    println!("ground: {pr:.4} of {patch} patch pixels, {fr:.4} of {floor} open-floor pixels");
    assert!(patch > 5000, "{patch} patch pixels with depth");
    // Plane inliers as the open floor is (within a point: the far, noisy rows are lost alike).
    assert!(pr > 0.9 && pr > fr - 0.01, "patches {pr} vs floor {fr}");
}

#[test]
fn das_folder_with_patches_labels_them_not_drivable() {
    let opts = SyntheticDasOptions {
        synthetic: SyntheticConfig {
            width: 212,
            height: 120,
            floor_texture_size: 256,
            floor_patches_per_room: 4,
            ..SyntheticConfig::default()
        },
        scenes: 1,
        frames: 3,
        seed: 2,
        reference_px: 64,
        ..SyntheticDasOptions::default()
    };
    let tmp = tempfile::tempdir().expect("tempdir");
    let s = make_synthetic_das(&opts, tmp.path()).expect("make-das");
    assert!(
        s.floor_patch_fraction > 0.01 && s.floor_patch_fraction < 0.9,
        "{}",
        s.floor_patch_fraction
    );
    // The same camera again: each written label is the truth's drivable label.
    let mut cam = SyntheticCamera::new(&SyntheticConfig {
        seed: 2,
        frames: 3,
        paced: false,
        ..opts.synthetic.clone()
    })
    .expect("camera");
    let (mut frame, mut truth) = (Frame::default(), Truth::default());
    let (mut label, mut seen) = (Vec::new(), 0);
    while cam.render_into(&mut frame, &mut truth).expect("render") == Next::Frame {
        let path = tmp
            .path()
            .join(format!("synthetic_0002/label/{:06}.png", frame.seq));
        let written = image::open(&path).expect("label png").to_luma8().into_raw();
        drivable_label(&truth, &mut label);
        assert_eq!(written, label, "{}", path.display());
        for (&t, &l) in truth.labels.iter().zip(&written) {
            if t & !class::NO_DEPTH_FLAG == class::FLOOR_PATCH {
                assert_eq!(l, 0);
                seen += 1;
            }
        }
    }
    assert!(seen > 0);
}
