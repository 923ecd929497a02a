//! Per-frame ray casting of a [`Scene`] from a [`CameraPose`]: colour, depth with the sensor model,
//! per-pixel truth labels and object ids, into caller-owned buffers (nothing is allocated per frame).
//!
//! Pixel (u, v) looks along the camera-frame direction `((u - cx) / fx, (v - cy) / fy, 1)` (pixel
//! centres at integer coordinates, the convention of OpenCV and librealsense deprojection), so the
//! ray parameter of a hit is the depth z in metres. Speed: the room (floor, walls, ceiling) is
//! intersected analytically for every pixel; objects are culled per 16 x 16 pixel tile by
//! projecting their world bounding boxes (clipped at a near plane) once per frame, so a pixel tests
//! only the few objects whose box covers its tile. Textures are pre-baked mip chains (one lookup).
//! Flat floor patches replace the floor's material (and its truth class) where they cover it.
//!
//! Depth model: 0 (no measurement) below `min_range_m`, beyond `max_range_m`, at incidence angles
//! beyond `grazing_angle_deg`, and with probability `dark_dropout` on surfaces darker than
//! `dark_luma`; otherwise z + N(0, sigma(z)) with sigma = k z^2 (k from the RMS fraction at 4 m),
//! quantised to the depth scale. The normal deviate is an Irwin-Hall sum of four 12-bit uniforms
//! from one 64-bit draw (bounded at +-3.46 sigma; cheap and seeded). Surfaces hidden from the
//! second imager of the stereo pair (`baseline_m` to the right) get no depth either: the invalid
//! band left of near objects that D400 cameras show.

use glam::{Mat3A, Vec3, Vec3A};

use super::motion::CameraPose;
use super::scene::{class, ray_cylinder_local, Scene, Shape};
use crate::ingest::Intrinsics;
use crate::util::rng::Rng;

/// Tile side, pixels.
const TILE: usize = 16;
/// Near plane for culling, metres.
const NEAR_M: f32 = 0.01;

/// Sensor-model parameters, derived from the configuration once.
#[derive(Debug, Clone, Copy)]
pub struct SensorModel {
    /// Minimum measurable depth, metres.
    pub min_range_m: f32,
    /// Maximum measurable depth, metres.
    pub max_range_m: f32,
    /// sigma(z) = `noise_k * z^2`, metres.
    pub noise_k: f32,
    /// Cosine of the largest incidence angle that still returns depth.
    pub cos_grazing: f32,
    /// Surfaces with a texel luminance (0..1) below this lose depth with probability `dark_dropout`.
    pub dark_luma: f32,
    /// Dropout probability on dark surfaces.
    pub dark_dropout: f32,
    /// Metres per depth unit.
    pub depth_scale_m: f32,
    /// Stereo baseline for the occlusion shadow, metres (0 = no shadow).
    pub baseline_m: f32,
}

impl SensorModel {
    /// The D455-like sensor model of a synthetic-camera configuration.
    pub fn from_config(cfg: &super::SyntheticConfig) -> Self {
        Self {
            min_range_m: cfg.min_range_m,
            max_range_m: cfg.max_range_m,
            // 2 % RMS at 4 m, growing with the square of the distance.
            noise_k: cfg.depth_rms_frac_at_4m * 4.0 / 16.0,
            cos_grazing: cfg.grazing_angle_deg.to_radians().cos(),
            dark_luma: cfg.dark_luma,
            dark_dropout: cfg.dark_dropout,
            depth_scale_m: cfg.depth_scale_m,
            baseline_m: cfg.stereo_baseline_m,
        }
    }
}

/// Output buffers of one render (all `width * height` long, colour 3 bytes a pixel).
pub struct Targets<'a> {
    /// RGB8 colour.
    pub color: &'a mut [u8],
    /// Depth in units of `depth_scale_m`.
    pub depth: &'a mut [u16],
    /// Truth labels (see [`class`]).
    pub labels: &'a mut [u8],
    /// 0 for the room, 1 + object index for objects.
    pub instance: &'a mut [u8],
}

/// A primitive prepared for one frame: the camera origin already in its local frame.
#[derive(Debug, Clone, Copy)]
struct PrimCache {
    rot: Mat3A,
    lo: Vec3A,
    half: Vec3A,
    radius: f32,
    half_len: f32,
    is_box: bool,
}

impl PrimCache {
    /// Ray parameter of the nearest hit in (0, t_max) for world direction `d`, if any.
    #[inline(always)]
    fn intersect(&self, d: Vec3A, t_max: f32) -> Option<f32> {
        let ld = self.rot * d;
        let lo = self.lo;
        if self.is_box {
            let inv = ld.recip();
            let t0 = (-self.half - lo) * inv;
            let t1 = (self.half - lo) * inv;
            let tn = t0.min(t1).max_element();
            let tf = t0.max(t1).min_element();
            return (tn <= tf && tn > 0.0 && tn < t_max).then_some(tn);
        }
        ray_cylinder_local(lo.into(), ld.into(), self.radius, self.half_len, t_max)
    }
}

/// The renderer's per-frame working memory (tile candidate masks, prepared primitives), sized
/// once: after the first frame nothing is allocated.
#[derive(Debug, Clone, Default)]
pub struct Renderer {
    masks: Vec<u64>,
    tiles_x: usize,
    tiles_y: usize,
    prims: Vec<PrimCache>,
    /// Noise-free depth of the current row (0 = no measurement), for the stereo shadow.
    row_z: Vec<f32>,
}

impl Renderer {
    /// A renderer for images of `width` x `height`.
    pub fn new(width: u32, height: u32) -> Self {
        let tiles_x = (width as usize).div_ceil(TILE);
        let tiles_y = (height as usize).div_ceil(TILE);
        Self {
            masks: vec![0; tiles_x * tiles_y],
            tiles_x,
            tiles_y,
            prims: Vec::new(),
            row_z: vec![0.0; width as usize],
        }
    }

    /// Mark, per tile, the objects whose bounding box may cover it.
    fn cull(&mut self, scene: &Scene, pose: &CameraPose, k: &Intrinsics) {
        self.masks.iter_mut().for_each(|m| *m = 0);
        let camera_from_world = pose.world_from_camera().transpose();
        let (w, h) = (k.width as f32, k.height as f32);
        for (oi, o) in scene.objects.iter().enumerate().take(64) {
            let mut pc = [Vec3::ZERO; 8];
            for (i, c) in pc.iter_mut().enumerate() {
                let p = Vec3::new(
                    if i & 1 == 0 {
                        o.aabb_min.x
                    } else {
                        o.aabb_max.x
                    },
                    if i & 2 == 0 {
                        o.aabb_min.y
                    } else {
                        o.aabb_max.y
                    },
                    if i & 4 == 0 {
                        o.aabb_min.z
                    } else {
                        o.aabb_max.z
                    },
                );
                *c = camera_from_world * (p - pose.position);
            }
            let (mut u0, mut u1, mut v0, mut v1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
            let mut add = |q: Vec3| {
                let u = k.fx * q.x / q.z + k.cx;
                let v = k.fy * q.y / q.z + k.cy;
                u0 = u0.min(u);
                u1 = u1.max(u);
                v0 = v0.min(v);
                v1 = v1.max(v);
            };
            for c in pc.iter().filter(|c| c.z >= NEAR_M) {
                add(*c);
            }
            // Edges crossing the near plane contribute their crossing point.
            for i in 0..8 {
                for b in [1usize, 2, 4] {
                    if i & b != 0 {
                        continue;
                    }
                    let (a, c) = (pc[i], pc[i | b]);
                    if (a.z < NEAR_M) != (c.z < NEAR_M) {
                        let s = (NEAR_M - a.z) / (c.z - a.z);
                        add(a + (c - a) * s);
                    }
                }
            }
            if u0 > u1 || u1 < -1.0 || v1 < -1.0 || u0 > w || v0 > h {
                continue;
            }
            let tx0 = ((u0 - 1.0).max(0.0) as usize / TILE).min(self.tiles_x - 1);
            let tx1 = ((u1 + 1.0).clamp(0.0, w - 1.0) as usize / TILE).min(self.tiles_x - 1);
            let ty0 = ((v0 - 1.0).max(0.0) as usize / TILE).min(self.tiles_y - 1);
            let ty1 = ((v1 + 1.0).clamp(0.0, h - 1.0) as usize / TILE).min(self.tiles_y - 1);
            for ty in ty0..=ty1 {
                for m in &mut self.masks[ty * self.tiles_x + tx0..=ty * self.tiles_x + tx1] {
                    *m |= 1u64 << oi;
                }
            }
        }
    }

    /// Render `scene` from `pose` with intrinsics `k`; `rng` drives the depth noise and dropout.
    /// The renderer adapts its working memory to `k`'s size (allocating only when it changes);
    /// targets shorter than `k.width * k.height` pixels leave the call without rendering.
    pub fn render(
        &mut self,
        scene: &Scene,
        pose: &CameraPose,
        k: &Intrinsics,
        sensor: &SensorModel,
        rng: &mut Rng,
        mut out: Targets<'_>,
    ) {
        let n = k.width as usize * k.height as usize;
        if out.color.len() < n * 3
            || out.depth.len() < n
            || out.labels.len() < n
            || out.instance.len() < n
        {
            return;
        }
        if self.row_z.len() != k.width as usize
            || self.tiles_y != (k.height as usize).div_ceil(TILE)
        {
            *self = Self::new(k.width, k.height);
        }
        self.cull(scene, pose, k);
        let o3 = pose.position;
        self.prims.clear();
        self.prims.extend(scene.prims.iter().map(|p| {
            let (is_box, half, radius, half_len) = match p.shape {
                Shape::Box { half } => (true, half, 0.0, 0.0),
                Shape::Cylinder { radius, half_len } => (false, Vec3::ZERO, radius, half_len),
            };
            PrimCache {
                rot: Mat3A::from(p.local_from_world),
                lo: Vec3A::from(p.local_from_world * (o3 - p.center)),
                half: half.into(),
                radius,
                half_len,
                is_box,
            }
        }));
        let rot = Mat3A::from(pose.world_from_camera());
        let o = Vec3A::from(o3);
        let step = rot.x_axis / k.fx;
        let inv_fx = 1.0 / k.fx;
        let light = Vec3::new(0.3, 0.2, 1.0).normalize();
        let (width, height) = (k.width as usize, k.height as usize);
        let inv_scale = 1.0 / sensor.depth_scale_m;
        let dark_luma_fx = (sensor.dark_luma * 255.0 * 256.0) as u32;
        let (room_x, room_y, room_z) = (scene.size.x, scene.size.y, scene.height_m);
        for v in 0..height {
            let ty = v / TILE;
            let d_row = rot * Vec3A::new(-k.cx / k.fx, (v as f32 - k.cy) / k.fy, 1.0);
            for tx in 0..self.tiles_x {
                let mask = self.masks[ty * self.tiles_x + tx];
                for u in tx * TILE..((tx + 1) * TILE).min(width) {
                    let d = d_row + step * u as f32;
                    // Room: floor, ceiling and the four walls, by the exit distance per axis.
                    let inv = d.recip();
                    let (mut t, mut which, mut normal) = if d.z < 0.0 {
                        (-o.z * inv.z, 0u8, Vec3A::Z)
                    } else {
                        ((room_z - o.z) * inv.z, 1u8, Vec3A::NEG_Z)
                    };
                    let (tx_w, nx) = if d.x < 0.0 {
                        (-o.x * inv.x, Vec3A::X)
                    } else {
                        ((room_x - o.x) * inv.x, Vec3A::NEG_X)
                    };
                    if tx_w < t {
                        (t, which, normal) = (tx_w, 2, nx);
                    }
                    let (ty_w, ny) = if d.y < 0.0 {
                        (-o.y * inv.y, Vec3A::Y)
                    } else {
                        ((room_y - o.y) * inv.y, Vec3A::NEG_Y)
                    };
                    if ty_w < t {
                        (t, which, normal) = (ty_w, 2, ny);
                    }
                    let mut hit_prim = usize::MAX;
                    let mut hit_obj = usize::MAX;
                    let mut m = mask;
                    while m != 0 {
                        let oi = m.trailing_zeros() as usize;
                        m &= m - 1;
                        for pi in scene.objects[oi].prims.clone() {
                            if let Some(th) = self.prims[pi].intersect(d, t) {
                                t = th;
                                hit_prim = pi;
                                hit_obj = oi;
                            }
                        }
                    }
                    let hit = super::scene::Hit {
                        t,
                        normal: normal.into(),
                    };
                    let d = Vec3::from(d);
                    let o = o3;
                    let p = o + d * hit.t;
                    let mut ao = 1.0;
                    let (normal, material, label, inst, s, t) = if hit_prim != usize::MAX {
                        let prim = &scene.prims[hit_prim];
                        let n = prim.normal_at(p);
                        let a = n.abs();
                        let (s, t) = if a.z >= a.x && a.z >= a.y {
                            (p.x, p.y)
                        } else if a.x >= a.y {
                            (p.y, p.z)
                        } else {
                            (p.x, p.z)
                        };
                        let obj = &scene.objects[hit_obj];
                        (n, prim.material, obj.class, hit_obj as u8 + 1, s, t)
                    } else {
                        match which {
                            0 => {
                                ao = scene.floor_ao(p.x, p.y);
                                let (material, label) = match scene.floor_patch_at(p.x, p.y) {
                                    Some(m) => (m, class::FLOOR_PATCH),
                                    None => (scene.floor_material, class::FLOOR),
                                };
                                (hit.normal, material, label, 0, p.x, p.y)
                            }
                            1 => (
                                hit.normal,
                                scene.ceiling_material,
                                class::WALL_OTHER,
                                0,
                                p.x,
                                p.y,
                            ),
                            _ => {
                                let s = if hit.normal.x != 0.0 { p.y } else { p.x };
                                (
                                    hit.normal,
                                    scene.wall_material,
                                    class::WALL_OTHER,
                                    0,
                                    s,
                                    p.z,
                                )
                            }
                        }
                    };
                    let dlen2 = d.length_squared();
                    let dlen = dlen2.sqrt();
                    let cos_i = (normal.dot(d) / dlen).abs();
                    // Squared pixel footprint on the surface (geometric mean of the two axes).
                    let tex_m = &scene.materials[material];
                    let fp = hit.t * inv_fx * tex_m.texels_per_m();
                    let tex = tex_m.sample_sq(s, t, fp * fp * dlen2 / cos_i.max(0.02));
                    let shade = (0.6 + 0.42 * normal.dot(light).max(0.0)) * ao;
                    let r = rng.next_u64();
                    // Colour: albedo * shading (8.8 fixed point) + up to 2 levels of sensor noise.
                    let shade_fx = (shade * 256.0) as u32;
                    let noise = ((r >> 48) & 0x7) as u32 * 128;
                    let i3 = (v * width + u) * 3;
                    for (dst, &src) in out.color[i3..i3 + 3].iter_mut().zip(&tex) {
                        *dst = ((src as u32 * shade_fx + noise) >> 8).min(255) as u8;
                    }
                    // Depth.
                    let z = hit.t;
                    let mut valid = z >= sensor.min_range_m
                        && z <= sensor.max_range_m
                        && cos_i >= sensor.cos_grazing;
                    if valid {
                        // Luminance x 256 x 255 (Rec. 601 weights in 8-bit fixed point).
                        let luma = 77 * tex[0] as u32 + 150 * tex[1] as u32 + 29 * tex[2] as u32;
                        if luma < dark_luma_fx {
                            valid = !rng.chance(sensor.dark_dropout);
                        }
                    }
                    let i = v * width + u;
                    if valid {
                        let sum = (r & 0xFFF)
                            + ((r >> 12) & 0xFFF)
                            + ((r >> 24) & 0xFFF)
                            + ((r >> 36) & 0xFFF);
                        let n = (sum as f32 * (1.0 / 4096.0) - 2.0) * 1.732_050_8;
                        let zn = z + sensor.noise_k * z * z * n;
                        out.depth[i] = (zn * inv_scale + 0.5).clamp(1.0, 65535.0) as u16;
                        out.labels[i] = label;
                    } else {
                        out.depth[i] = 0;
                        out.labels[i] = label | class::NO_DEPTH_FLAG;
                    }
                    out.instance[i] = inst;
                    self.row_z[u] = if valid { z } else { 0.0 };
                }
            }
            if sensor.baseline_m > 0.0 {
                self.stereo_shadow(v, width, k.fx * sensor.baseline_m, &mut out);
            }
        }
    }

    /// Stereo occlusion ("depth shadow"): a point that the second imager, `baseline_m` to the
    /// right, cannot see because a nearer surface covers it gets no depth. Pixel u lands at
    /// u - f B / z in the second image; scanning right to left, a pixel whose landing spot lies
    /// more than a pixel right of the leftmost landing spot of the pixels to its right is hidden.
    /// Uses the noise-free depth of the row, so flat surfaces never shadow themselves.
    fn stereo_shadow(&mut self, v: usize, width: usize, f_b: f32, out: &mut Targets<'_>) {
        let mut min_x = f32::MAX;
        for u in (0..width).rev() {
            let z = self.row_z[u];
            if z <= 0.0 {
                continue;
            }
            let x = u as f32 - f_b / z;
            if x > min_x + 1.0 {
                let i = v * width + u;
                out.depth[i] = 0;
                out.labels[i] |= class::NO_DEPTH_FLAG;
            } else {
                min_x = min_x.min(x);
            }
        }
    }
}
