//! Room samples: training samples that look like what the robot sees (`mosts train --rooms P`).
//!
//! A Perlin or Voronoi collage is a flat patchwork of textures at one scale; a robot's frame is a
//! floor in perspective below walls and furniture, with the reference cut from the floor just
//! ahead. The network scored far below the training-free baseline on real RGB-D frames taken
//! whole (`mosts make-das --rgbd --full-frame`), and the collages never show it such a view. With
//! probability `rooms` a training sample is instead one frame of a synthetic room
//! ([`crate::ingest::synthetic`]'s ray caster) whose floor is a training image:
//!
//! * **Room**: seed drawn from the sample's stream; the floor is an image of the sample's target
//!   identity tiled every `0.25-1 m`; 0-2 flat floor patches (rugs, mats) take images of other
//!   identities (other classes first, as the collages' other layers); walls, furniture, tables
//!   and small objects keep the renderer's procedural materials. Rooms of 3-8 m.
//! * **Camera**: 640 x 480 (4:3, like the Kinect and Xtion frames) or 848 x 480 (16:9, like a
//!   D455), so the reference square has the pixels of a real one; horizontal field of view 55-90
//!   degrees, height 0.2-1.3 m, mount pitch 0-30 degrees down plus the synthetic camera's
//!   oscillation, at a random time of its path. With probability `rooms_high` a high view
//!   instead: 1-1.8 m, pitched from 10 degrees up to 20 down (more wall and ceiling).
//! * **Query**: the frame resized (bilinear) to the training side, as the engine resizes a whole
//!   frame. **Label**: 1 on open floor (the target texture), 0 on patches, objects, walls; the
//!   truth resized by nearest neighbour.
//! * **Reference**: the square the robot would cut ([`find_floor_crop`] on the open-floor truth,
//!   bottom centre first), resized to the training side. A frame without such a square (looking
//!   at a wall) is redrawn, at most [`MAX_POSE_TRIES`] times, then the sample falls back to a
//!   collage.
//!
//! Room samples are image-space only: the feature-space warm-up (`--feature-warmup`) blends
//! collages and never draws a room. Deterministic: everything comes from the sample's stream.

use super::collage::{Collage, CollageGenerator};
use super::dataset::TextureSet;
use crate::cloud::Label;
use crate::ingest::synthetic::render::{Renderer, SensorModel, Targets};
use crate::ingest::synthetic::texture::Texture;
use crate::ingest::synthetic::{class, Scene, SyntheticConfig, Trajectory};
use crate::pipeline::floor_reference::find_floor_crop;
use crate::util::rng::Rng;

/// Poses tried for a frame with a floor square before the sample becomes a collage.
pub const MAX_POSE_TRIES: usize = 4;
/// Stream of a room sample's draws, mixed into a value drawn from the sample's stream.
const ROOM_STREAM: u64 = 0x726f_6f6d_5f73_6d70;

/// Scratch of the room renderer (one per worker; nothing shared).
#[derive(Debug, Clone, Default)]
pub struct RoomScratch {
    renderer: Renderer,
    color: Vec<u8>,
    depth: Vec<u16>,
    labels: Vec<u8>,
    instance: Vec<u8>,
    floor: Vec<u8>,
}

/// The synthetic-camera settings of one room sample, drawn from `rng`.
///
/// With probability `high` (drawn only when `high > 0`, so the streams of runs without it are
/// unchanged) the camera is a high view: 1-1.8 m above the floor and pitched from 10 degrees up
/// to 20 down, so walls and the ceiling fill more of the frame.
pub fn room_config(rng: &mut Rng, seed: u64, high: f32) -> SyntheticConfig {
    let high = high > 0.0 && rng.chance(high);
    let wide = rng.chance(0.5);
    let (width, height) = if wide { (848, 480) } else { (640, 480) };
    let hfov = rng.range_f32(55.0, 90.0);
    let aspect = width as f32 / height as f32;
    let vfov = (2.0 * ((0.5 * hfov).to_radians().tan() / aspect).atan()).to_degrees();
    let (heights, pitches) = if high {
        ((1.0, 1.8), (-10.0, 20.0))
    } else {
        ((0.2, 1.3), (0.0, 30.0))
    };
    let height_m = rng.range_f32(heights.0, heights.1);
    SyntheticConfig {
        seed,
        width,
        height,
        hfov_deg: hfov,
        vfov_deg: vfov,
        paced: false,
        room_size_min_m: 3.0,
        room_size_max_m: 8.0,
        camera_height_min_m: height_m,
        camera_height_max_m: height_m,
        max_tilt_deg: 8.0,
        mount_pitch_deg: rng.range_f32(pitches.0, pitches.1),
        image_texture_probability: 1.0,
        image_texture_tile_m: rng.range_f32(0.25, 1.0),
        floor_patches_per_room: rng.below(3),
        floor_patch_min_m: 0.4,
        floor_patch_max_m: 1.8,
        ..SyntheticConfig::default()
    }
}

/// Render one room sample of `set` into `out` (see the module docs); `false` when no pose of the
/// room showed a floor square (`out` is then unspecified and the caller draws a collage).
pub fn render_room(
    generator: &CollageGenerator,
    set: &TextureSet,
    rng: &mut Rng,
    scratch: &mut RoomScratch,
    out: &mut Collage,
) -> bool {
    let n_id = set.identities.len();
    if n_id < 2 {
        return false;
    }
    let mut rng = Rng::fork(rng.next_u64(), ROOM_STREAM);
    let target = rng.below(n_id);
    let seed = rng.next_u64();
    let cfg = room_config(&mut rng, seed, generator.config().rooms_high);
    let others = generator.draw_others(set, target, cfg.floor_patches_per_room, None, &mut rng);
    let mut textures = Vec::with_capacity(1 + others.len());
    let mut groups = Vec::with_capacity(1 + others.len());
    let mut files = Vec::with_capacity(1 + others.len());
    for (g, &id) in std::iter::once(&target).chain(&others).enumerate() {
        let imgs = &set.identities[id].images;
        let file = imgs[rng.below(imgs.len())];
        files.push(file);
        let img = &set.images[file].image;
        textures.push(Texture::from_rgb8(
            img.width as u32,
            img.height as u32,
            &img.data,
            cfg.image_texture_tile_m,
        ));
        groups.push(g);
    }
    let scene = Scene::generate_on_floor(&cfg, seed, &textures, &groups, 0);
    let trajectory = Trajectory::new(&cfg, &scene, seed);
    let sensor = SensorModel::from_config(&cfg);
    let k = cfg.intrinsics();
    let (w, h) = (k.width as usize, k.height as usize);
    let s = scratch;
    s.color.resize(w * h * 3, 0);
    s.depth.resize(w * h, 0);
    s.labels.resize(w * h, 0);
    s.instance.resize(w * h, 0);
    for _ in 0..MAX_POSE_TRIES {
        let pose = trajectory.pose(rng.f64() * 60.0);
        s.renderer.render(
            &scene,
            &pose,
            &k,
            &sensor,
            &mut rng,
            Targets {
                color: &mut s.color,
                depth: &mut s.depth,
                labels: &mut s.labels,
                instance: &mut s.instance,
            },
        );
        s.floor.clear();
        s.floor.extend(s.labels.iter().map(|&l| {
            if class::is_drivable(l) {
                Label::Ground as u8
            } else {
                Label::Obstacle as u8
            }
        }));
        let Some(crop) = find_floor_crop(&s.floor, w as u32, h as u32) else {
            continue;
        };
        let size = generator.config().size;
        out.size = size;
        out.query.resize(size * size * 3, 0);
        out.reference.resize(size * size * 3, 0);
        out.label.resize(size * size, 0);
        out.owner.resize(size * size, 0);
        resize_rgb8(&s.color, w, (0, 0, w, h), &mut out.query, size);
        let c = (
            crop.x as usize,
            crop.y as usize,
            crop.side as usize,
            crop.side as usize,
        );
        resize_rgb8(&s.color, w, c, &mut out.reference, size);
        for y in 0..size {
            let sy = ((y * 2 + 1) * h / (2 * size)).min(h - 1);
            for x in 0..size {
                let sx = ((x * 2 + 1) * w / (2 * size)).min(w - 1);
                let floor = u8::from(class::is_drivable(s.labels[sy * w + sx]));
                out.label[y * size + x] = floor;
                out.owner[y * size + x] = 1 - floor;
            }
        }
        out.spec = None;
        out.room = Some((files[0], files[1..].to_vec()));
        return true;
    }
    false
}

/// Bilinear resize (align_corners = false, as the engine's) of the `(x, y, w, h)` window of an
/// RGB8 image `stride` pixels wide into a `size x size` RGB8 `out`.
pub fn resize_rgb8(
    src: &[u8],
    stride: usize,
    window: (usize, usize, usize, usize),
    out: &mut [u8],
    size: usize,
) {
    let (x0, y0, w, h) = window;
    let taps = |n_in: usize, o: usize| crate::nn::ops::bilinear_taps(n_in, size, o);
    for oy in 0..size {
        let (ya, yb, wya, wyb) = taps(h, oy);
        for ox in 0..size {
            let (xa, xb, wxa, wxb) = taps(w, ox);
            let at =
                |x: usize, y: usize, c: usize| src[((y0 + y) * stride + x0 + x) * 3 + c] as f32;
            for c in 0..3 {
                let v = wya * (wxa * at(xa, ya, c) + wxb * at(xb, ya, c))
                    + wyb * (wxa * at(xa, yb, c) + wxb * at(xb, yb, c));
                out[(oy * size + ox) * 3 + c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The naive definition: each output pixel from its four source taps.
    fn naive(src: &[u8], stride: usize, win: (usize, usize, usize, usize), size: usize) -> Vec<u8> {
        let (x0, y0, w, h) = win;
        let mut out = vec![0u8; size * size * 3];
        for oy in 0..size {
            let fy = ((oy as f32 + 0.5) * h as f32 / size as f32 - 0.5).max(0.0);
            let ya = (fy.floor() as usize).min(h - 1);
            let yb = (ya + 1).min(h - 1);
            let ly = fy - ya as f32;
            for ox in 0..size {
                let fx = ((ox as f32 + 0.5) * w as f32 / size as f32 - 0.5).max(0.0);
                let xa = (fx.floor() as usize).min(w - 1);
                let xb = (xa + 1).min(w - 1);
                let lx = fx - xa as f32;
                for c in 0..3 {
                    let p = |x: usize, y: usize| src[((y0 + y) * stride + x0 + x) * 3 + c] as f32;
                    let v = (1.0 - ly) * ((1.0 - lx) * p(xa, ya) + lx * p(xb, ya))
                        + ly * ((1.0 - lx) * p(xa, yb) + lx * p(xb, yb));
                    out[(oy * size + ox) * 3 + c] = v.round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        out
    }

    #[test]
    fn resize_matches_the_naive_bilinear_and_copies_at_equal_size() {
        let (w, h) = (37, 23);
        let mut rng = Rng::new(4);
        let src: Vec<u8> = (0..w * h * 3).map(|_| rng.below(256) as u8).collect();
        for (win, size) in [
            ((0, 0, w, h), 16),
            ((3, 2, 17, 17), 40),
            ((5, 1, 20, 20), 20),
        ] {
            let mut out = vec![0u8; size * size * 3];
            resize_rgb8(&src, w, win, &mut out, size);
            let want = naive(&src, w, win, size);
            let worst = out
                .iter()
                .zip(&want)
                .map(|(&a, &b)| (a as i32 - b as i32).abs())
                .max()
                .unwrap_or(0);
            assert!(worst <= 1, "window {win:?} to {size}: off by {worst}");
            if win.2 == size && win.3 == size {
                for y in 0..size {
                    for x in 0..size {
                        let s = ((win.1 + y) * w + win.0 + x) * 3;
                        assert_eq!(&out[(y * size + x) * 3..][..3], &src[s..s + 3]);
                    }
                }
            }
        }
    }

    #[test]
    fn room_cameras_are_robot_cameras() {
        for s in 0..200 {
            let mut rng = Rng::new(s);
            let c = room_config(&mut rng, s, 0.0);
            c.validate().expect("a valid synthetic config");
            assert!((0.2..=1.3).contains(&c.camera_height_min_m));
            assert!((0.0..=30.0).contains(&c.mount_pitch_deg));
            assert_eq!(c.camera_height_min_m, c.camera_height_max_m);
            let aspect = c.width as f32 / c.height as f32;
            let k = c.intrinsics();
            // Square pixels: the vertical field follows the horizontal one and the aspect.
            assert!((k.fx - k.fy).abs() < 1e-3 * k.fx, "fx {} fy {}", k.fx, k.fy);
            assert!(aspect > 1.3 && aspect < 1.8);
        }
    }

    #[test]
    fn high_views_are_tall_cameras_and_zero_draws_nothing() {
        let mut highs = 0;
        for s in 0..400 {
            let mut rng = Rng::new(s);
            let c = room_config(&mut rng, s, 0.5);
            c.validate().expect("a valid synthetic config");
            if c.camera_height_min_m >= 1.0 && c.mount_pitch_deg < 0.0 {
                highs += 1;
            }
            if c.camera_height_min_m > 1.3 || c.mount_pitch_deg < 0.0 {
                assert!((1.0..=1.8).contains(&c.camera_height_min_m));
                assert!((-10.0..=20.0).contains(&c.mount_pitch_deg));
            }
            // Without high views a room draws six values (aspect, field of view, height, pitch,
            // tile, patches), as before the option existed: old runs' streams are unchanged.
            let (mut a, mut b) = (Rng::new(s), Rng::new(s));
            room_config(&mut a, s, 0.0);
            for _ in 0..6 {
                b.next_u64();
            }
            assert_eq!(a.next_u64(), b.next_u64());
        }
        // Half the rooms are high and a third of those pitch up: about 67 of 400.
        assert!((35..=100).contains(&highs), "{highs} high views pitched up");
    }
}
