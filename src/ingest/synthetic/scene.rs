//! The synthetic room: a box-shaped room (floor, four walls, ceiling) holding furniture (boxes,
//! upright cylinders, tables made of a top on four legs) and small low objects (flat boxes, cables
//! lying down, discs), each with its own material, optional flat floor patches (rugs, mats,
//! spills: zero height, another material), plus ray-primitive intersection.
//!
//! World frame: x and y horizontal, z up, metres; the floor is the plane z = 0 and the room spans
//! [0, size_x] x [0, size_y] x [0, height]. Every primitive is a box or a finite cylinder in its own
//! local frame (`local = local_from_world * (world - center)`; cylinders have their axis along local
//! z). Scenes are generated from a seed with [`crate::util::rng::Rng`] only.

use glam::{Mat3, Vec2, Vec3};

use super::texture::{Pattern, Texture};
use super::SyntheticConfig;
use crate::util::rng::Rng;

/// Per-pixel truth classes (values of the label image; see [`super::Truth`]).
pub mod class {
    /// Drivable floor.
    pub const FLOOR: u8 = 1;
    /// Small low object on the floor (under 5 cm tall).
    pub const SMALL_OBJECT: u8 = 2;
    /// Large obstacle (furniture, boxes, table tops and legs; 5 cm tall or more).
    pub const LARGE_OBSTACLE: u8 = 3;
    /// Walls, ceiling and anything else that is not floor or an obstacle on it.
    pub const WALL_OTHER: u8 = 4;
    /// A flat floor patch (rug, mat, spill; zero height) of another material than the floor:
    /// geometrically floor, but not the drivable floor texture.
    pub const FLOOR_PATCH: u8 = 5;
    /// Flag or-ed into the label where the depth image has no measurement.
    pub const NO_DEPTH_FLAG: u8 = 0x80;

    /// Whether a label (with or without [`NO_DEPTH_FLAG`]) is a point of the floor plane: open
    /// floor or a floor patch (what the ground stage should call ground).
    pub const fn is_floor_plane(label: u8) -> bool {
        let l = label & !NO_DEPTH_FLAG;
        l == FLOOR || l == FLOOR_PATCH
    }

    /// Whether a label (with or without [`NO_DEPTH_FLAG`]) is drivable: open floor of the floor
    /// texture only (a floor patch is not).
    pub const fn is_drivable(label: u8) -> bool {
        label & !NO_DEPTH_FLAG == FLOOR
    }
}

/// Primitive shape in its local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// Axis-aligned box with these half extents (metres) in the local frame.
    Box {
        /// Half extents.
        half: Vec3,
    },
    /// Finite cylinder around the local z axis.
    Cylinder {
        /// Radius, metres.
        radius: f32,
        /// Half the length along the axis, metres.
        half_len: f32,
    },
}

/// One primitive: a shape placed in the world with a material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Primitive {
    /// Centre in world coordinates, metres.
    pub center: Vec3,
    /// Rotation taking world directions into the local frame.
    pub local_from_world: Mat3,
    /// The shape.
    pub shape: Shape,
    /// Index into [`Scene::materials`].
    pub material: usize,
}

/// What kind of object a group of primitives is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectKind {
    /// A table: a top on four legs (the top must never be taken for the floor).
    Table,
    /// A furniture-sized box (cabinet, sofa block, crate).
    Cabinet,
    /// An upright cylinder (bin, pot, pillar).
    Pillar,
    /// A flat box lying on the floor (book, board, mat), 0.5-5 cm tall.
    FlatBox,
    /// A cylinder lying on the floor (cable, pen), 0.5-5 cm thick.
    Cable,
    /// A flat upright cylinder (coaster, lid, puck), 0.5-5 cm tall.
    Disc,
}

/// A scene object: one or more primitives with one truth class.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    /// What it is.
    pub kind: ObjectKind,
    /// [`class::SMALL_OBJECT`] or [`class::LARGE_OBSTACLE`].
    pub class: u8,
    /// Height of its highest point above the floor, metres.
    pub height_m: f32,
    /// Its primitives: indices `prims.start..prims.end` of [`Scene::prims`].
    pub prims: std::ops::Range<usize>,
    /// World-space bounding box, minimum corner.
    pub aabb_min: Vec3,
    /// World-space bounding box, maximum corner.
    pub aabb_max: Vec3,
}

/// Outline of a [`FloorPatch`] in its local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PatchShape {
    /// Rectangle with half extents `half` (a rug, a doormat, a carpet area).
    Rect,
    /// Ellipse with semi-axes `half` (a round rug).
    Ellipse,
    /// An irregular blob (a spill): the ellipse's radius times `1 + sum_k a_k cos(k theta +
    /// phi_k)` for k = 2, 3, 4, with `wobble = [a2, phi2, a3, phi3, a4, phi4]`.
    Blob {
        /// Harmonic amplitudes and phases.
        wobble: [f32; 6],
    },
}

/// A flat floor patch: zero height (the floor plane itself), another material than the floor.
/// Rendered in place of the floor where its outline covers the floor, with truth
/// [`class::FLOOR_PATCH`]; it does not occlude anything and casts no shadow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorPatch {
    /// Outline.
    pub shape: PatchShape,
    /// Centre on the floor, world metres.
    pub center: Vec2,
    /// Half extents (rectangle) or semi-axes (ellipse, blob) along the local axes, metres.
    pub half: Vec2,
    /// Rotation about z: (cos yaw, sin yaw) of the local x axis in the world.
    pub axis: Vec2,
    /// Largest distance from the centre to the outline, metres.
    pub radius: f32,
    /// Index into [`Scene::materials`].
    pub material: usize,
}

impl FloorPatch {
    /// Whether the floor point (x, y) lies on the patch.
    #[inline]
    pub fn contains(&self, x: f32, y: f32) -> bool {
        let d = Vec2::new(x - self.center.x, y - self.center.y);
        if d.length_squared() > self.radius * self.radius {
            return false;
        }
        let l = Vec2::new(
            d.x * self.axis.x + d.y * self.axis.y,
            d.y * self.axis.x - d.x * self.axis.y,
        );
        match self.shape {
            PatchShape::Rect => l.x.abs() <= self.half.x && l.y.abs() <= self.half.y,
            PatchShape::Ellipse => (l / self.half).length_squared() <= 1.0,
            PatchShape::Blob { wobble } => {
                let q = l / self.half;
                let th = q.y.atan2(q.x);
                let r = 1.0
                    + wobble[0] * (2.0 * th + wobble[1]).cos()
                    + wobble[2] * (3.0 * th + wobble[3]).cos()
                    + wobble[4] * (4.0 * th + wobble[5]).cos();
                q.length_squared() <= r * r
            }
        }
    }
}

/// A generated room.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Room extent along x and y, metres.
    pub size: Vec2,
    /// Ceiling height, metres.
    pub height_m: f32,
    /// All primitives.
    pub prims: Vec<Primitive>,
    /// Objects (at most 64, so a tile's candidate set is one `u64`).
    pub objects: Vec<Object>,
    /// Baked textures; `floor`, `walls`, `ceiling` index into it, as do the primitives.
    pub materials: Vec<Texture>,
    /// Material of the floor.
    pub floor_material: usize,
    /// Material of the walls.
    pub wall_material: usize,
    /// Material of the ceiling.
    pub ceiling_material: usize,
    /// The procedural pattern of the floor (`None` for an image texture).
    pub floor_pattern: Option<Pattern>,
    /// Ambient-occlusion factor over the floor (1 = fully lit), `ao_n.x` x `ao_n.y` cells of
    /// `ao_cell_m`; darkens the floor under tables and next to furniture.
    ao: Vec<f32>,
    ao_n: (usize, usize),
    ao_cell_m: f32,
    /// The camera path: an ellipse kept free of furniture (centre, semi-axes), metres.
    pub path_center: Vec2,
    /// Semi-axes of the camera path ellipse, metres.
    pub path_radii: Vec2,
    /// Flat floor patches (none unless `floor_patches_per_room` > 0), drawn after everything
    /// else from their own random stream, so they change nothing else in the room.
    pub floor_patches: Vec<FloorPatch>,
}

/// A ray hit.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    /// Ray parameter (for camera rays with a unit-z camera direction, the depth z).
    pub t: f32,
    /// Unit surface normal in world coordinates (facing the ray origin for room surfaces).
    pub normal: Vec3,
}

const MAX_OBJECTS: usize = 64;

fn yaw_rot(yaw: f32) -> Mat3 {
    // local_from_world for a rotation by `yaw` about z: the transpose of Rz(yaw).
    Mat3::from_rotation_z(yaw).transpose()
}

/// Upper bound on the horizontal distance from a primitive's centre to its footprint edge.
fn footprint_radius(p: &Primitive) -> f32 {
    match p.shape {
        Shape::Box { half } => Vec2::new(half.x, half.y).length(),
        Shape::Cylinder { radius, half_len } => {
            let axis = p.local_from_world.row(2);
            (Vec2::new(axis.x, axis.y).length() * half_len) + radius
        }
    }
}

fn prim_aabb(p: &Primitive) -> (Vec3, Vec3) {
    let world_from_local = p.local_from_world.transpose();
    let ext = match p.shape {
        Shape::Box { half } => {
            let m = world_from_local;
            Vec3::new(
                m.x_axis.x.abs() * half.x + m.y_axis.x.abs() * half.y + m.z_axis.x.abs() * half.z,
                m.x_axis.y.abs() * half.x + m.y_axis.y.abs() * half.y + m.z_axis.y.abs() * half.z,
                m.x_axis.z.abs() * half.x + m.y_axis.z.abs() * half.y + m.z_axis.z.abs() * half.z,
            )
        }
        Shape::Cylinder { radius, half_len } => {
            let a = world_from_local.z_axis;
            let r = |c: f32| half_len * c.abs() + radius * (1.0 - c * c).max(0.0).sqrt();
            Vec3::new(r(a.x), r(a.y), r(a.z))
        }
    };
    (p.center - ext, p.center + ext)
}

/// Distance from the ellipse (centre c, radii r) to point q, approximately (sampled).
fn dist_to_ellipse(c: Vec2, r: Vec2, q: Vec2) -> f32 {
    let mut best = f32::MAX;
    for i in 0..96 {
        let a = i as f32 * std::f32::consts::TAU / 96.0;
        let p = c + Vec2::new(r.x * a.cos(), r.y * a.sin());
        best = best.min(p.distance(q));
    }
    best
}

/// Stream of [`Rng::fork`] for the floor patches (their own, so they change nothing else).
const PATCH_RNG_STREAM: u64 = 0xF1A7_9A7C;

/// Procedural patterns of floor patches (the floor's own pattern is left out per room; no dark
/// rubber: a mat the depth camera cannot see is the ground stage's to reject, not the network's).
const PATCH_PATTERNS: [Pattern; 8] = [
    Pattern::Carpet,
    Pattern::Fabric,
    Pattern::Stripes,
    Pattern::Checker,
    Pattern::Tiles,
    Pattern::WoodPlanks,
    Pattern::Concrete,
    Pattern::Plastic,
];

/// Side of a procedural floor-patch texture, texels (3 mm each).
const PATCH_TEXTURE_SIZE: u32 = 256;

/// Where the camera starts: floor position and unit heading (see [`place_floor_patches`]).
struct StartView {
    position: Vec2,
    heading: Vec2,
}

/// The floor of a room, for choosing patch materials unlike it.
struct FloorKind {
    /// Procedural pattern of the floor, if procedural.
    pattern: Option<Pattern>,
    /// Image texture index of the floor, if an image.
    image: Option<usize>,
}

/// Draw `cfg.floor_patches_per_room` flat patches (fewer when they do not fit), appending their
/// materials to `materials`. A patch is a rectangle, an ellipse or a blob whose long side is drawn
/// in `[floor_patch_min_m, floor_patch_max_m]` (the short side 0.5-1 times it, at least the
/// minimum), inside the room and clear of the other patches. The first lies 1-2.5 m ahead of the
/// camera's starting pose (in its first view, which short sequences such as a DAS scene keep; it
/// falls back to the rule of the others where that does not fit); the others are centred on or
/// within 0.75 m of the camera's path ellipse (three in four) or anywhere in the room. The
/// material is an image texture of another group than the floor's (with
/// `image_texture_probability`, when there is one) or a procedural pattern other than the floor's.
#[allow(clippy::too_many_arguments)]
fn place_floor_patches(
    cfg: &SyntheticConfig,
    seed: u64,
    room: Vec2,
    path_center: Vec2,
    path_radii: Vec2,
    start: &StartView,
    floor: &FloorKind,
    textures: &[Texture],
    groups: &[usize],
    materials: &mut Vec<Texture>,
) -> Vec<FloorPatch> {
    let mut out: Vec<FloorPatch> = Vec::new();
    if cfg.floor_patches_per_room == 0 {
        return out;
    }
    let mut rng = Rng::fork(seed, PATCH_RNG_STREAM);
    let patterns: Vec<Pattern> = PATCH_PATTERNS
        .iter()
        .copied()
        .filter(|&p| Some(p) != floor.pattern)
        .collect();
    let group = |i: usize| groups.get(i).copied().unwrap_or(usize::MAX - i);
    let images: Vec<usize> = (0..textures.len())
        .filter(|&i| floor.image.is_none_or(|f| i != f && group(i) != group(f)))
        .collect();
    let (lo, hi) = (cfg.floor_patch_min_m, cfg.floor_patch_max_m);
    for j in 0..cfg.floor_patches_per_room {
        for attempt in 0..40 {
            // Later attempts try smaller patches, so a small room still gets some.
            let shrink = 1.0 - 0.015 * attempt as f32;
            let long = (rng.range_f32(lo, hi) * shrink).max(lo);
            let short = (long * rng.range_f32(0.5, 1.0)).max(lo.min(long));
            let yaw = rng.f32() * std::f32::consts::PI;
            let axis = Vec2::new(yaw.cos(), yaw.sin());
            let mut half = Vec2::new(long, short) * 0.5;
            let (shape, radius) = match rng.below(3) {
                0 => (PatchShape::Rect, half.length()),
                1 => (PatchShape::Ellipse, half.x),
                _ => {
                    let tau = std::f32::consts::TAU;
                    let wobble = [
                        rng.range_f32(0.0, 0.15),
                        rng.f32() * tau,
                        rng.range_f32(0.0, 0.12),
                        rng.f32() * tau,
                        rng.range_f32(0.0, 0.08),
                        rng.f32() * tau,
                    ];
                    // Scaled so the outline stays within the drawn extent.
                    let r = half.x;
                    half /= 1.0 + wobble[0] + wobble[2] + wobble[4];
                    (PatchShape::Blob { wobble }, r)
                }
            };
            let ahead = rng.range_f32(1.0, 2.5) * shrink;
            let aside = rng.range_f32(-0.5, 0.5);
            let center = if j == 0 && attempt < 20 {
                let side = Vec2::new(-start.heading.y, start.heading.x);
                start.position + start.heading * ahead + side * aside
            } else if rng.chance(0.25) {
                Vec2::new(rng.f32() * room.x, rng.f32() * room.y)
            } else {
                let a = rng.f32() * std::f32::consts::TAU;
                let on = path_center + Vec2::new(path_radii.x * a.cos(), path_radii.y * a.sin());
                let normal = Vec2::new(path_radii.y * a.cos(), path_radii.x * a.sin());
                on + normal.normalize_or_zero() * rng.range_f32(-0.75, 0.75)
            };
            let inside = center.x - radius >= 0.05
                && center.y - radius >= 0.05
                && center.x + radius <= room.x - 0.05
                && center.y + radius <= room.y - 0.05;
            let clear = out
                .iter()
                .all(|q| q.center.distance(center) > q.radius + radius + 0.05);
            if !(inside && clear) {
                continue;
            }
            let texture = if !images.is_empty() && rng.chance(cfg.image_texture_probability) {
                textures[images[rng.below(images.len())]].clone()
            } else {
                let p = patterns[rng.below(patterns.len())];
                let tile = PATCH_TEXTURE_SIZE as f32 * 0.003;
                Texture::procedural(p, PATCH_TEXTURE_SIZE, tile, &mut rng)
            };
            materials.push(texture);
            out.push(FloorPatch {
                shape,
                center,
                half,
                axis,
                radius,
                material: materials.len() - 1,
            });
            break;
        }
    }
    out
}

impl Scene {
    /// Generate a room from `cfg` and `seed`. `textures` are optional image tiles (may be empty),
    /// each its own group (see [`Self::generate_grouped`]).
    pub fn generate(cfg: &SyntheticConfig, seed: u64, textures: &[Texture]) -> Self {
        let groups: Vec<usize> = (0..textures.len()).collect();
        Self::generate_grouped(cfg, seed, textures, &groups)
    }

    /// [`Self::generate`] with a group per image tile (`groups[i]` for `textures[i]`, e.g. the
    /// texture folder's class): floor patches never take a tile of the floor's group. Tiles
    /// without an entry are each their own group.
    pub fn generate_grouped(
        cfg: &SyntheticConfig,
        seed: u64,
        textures: &[Texture],
        groups: &[usize],
    ) -> Self {
        Self::generate_impl(cfg, seed, textures, groups, None)
    }

    /// [`Self::generate_grouped`] with the floor given: `textures[floor]` covers it (an index out
    /// of range falls back to the drawn floor). Floor patches still take tiles of other groups.
    /// For training rooms ([`crate::train::rooms`]), whose floor is the sample's target texture.
    pub fn generate_on_floor(
        cfg: &SyntheticConfig,
        seed: u64,
        textures: &[Texture],
        groups: &[usize],
        floor: usize,
    ) -> Self {
        Self::generate_impl(cfg, seed, textures, groups, Some(floor))
    }

    fn generate_impl(
        cfg: &SyntheticConfig,
        seed: u64,
        textures: &[Texture],
        groups: &[usize],
        floor: Option<usize>,
    ) -> Self {
        let floor = floor.filter(|&i| i < textures.len());
        let mut rng = Rng::fork(seed, 0x5CE7E);
        let size = Vec2::new(
            rng.range_f32(cfg.room_size_min_m, cfg.room_size_max_m),
            rng.range_f32(cfg.room_size_min_m, cfg.room_size_max_m),
        );
        let height_m = cfg.room_height_m;
        let mut materials = Vec::new();
        let mut trng = Rng::fork(seed, 0x7E47);
        let floor_patterns = [
            Pattern::WoodPlanks,
            Pattern::Carpet,
            Pattern::Tiles,
            Pattern::Concrete,
        ];
        let use_image =
            floor.is_some() || (!textures.is_empty() && trng.chance(cfg.image_texture_probability));
        let mut floor_image = None;
        let floor_pattern = if use_image {
            let i = match floor {
                Some(i) => i,
                None => trng.below(textures.len()),
            };
            materials.push(textures[i].clone());
            floor_image = Some(i);
            None
        } else {
            let p = floor_patterns[trng.below(floor_patterns.len())];
            let size_t = cfg.floor_texture_size;
            materials.push(Texture::procedural(
                p,
                size_t,
                size_t as f32 * 0.003,
                &mut trng,
            ));
            Some(p)
        };
        let floor_material = 0;
        materials.push(Texture::procedural(Pattern::Paint, 256, 2.0, &mut trng));
        let wall_material = 1;
        materials.push(Texture::procedural(Pattern::Paint, 64, 2.0, &mut trng));
        let ceiling_material = 2;
        let furniture_mat = |trng: &mut Rng, materials: &mut Vec<Texture>| {
            let p = [
                Pattern::WoodPlanks,
                Pattern::Plastic,
                Pattern::Fabric,
                Pattern::Paint,
            ][trng.below(4)];
            materials.push(Texture::procedural(p, 256, 1.0, trng));
            materials.len() - 1
        };

        // Camera path: an ellipse around the room centre, at least 0.8 m from the walls.
        let path_center = size * 0.5;
        let path_radii = Vec2::new(
            (size.x * 0.5 - 1.0).max(0.3) * rng.range_f32(0.5, 0.9),
            (size.y * 0.5 - 1.0).max(0.3) * rng.range_f32(0.5, 0.9),
        );
        let clearance = cfg.path_clearance_m;

        let mut prims: Vec<Primitive> = Vec::new();
        let mut objects: Vec<Object> = Vec::new();
        let mut footprints: Vec<(Vec2, f32)> = Vec::new();
        let fits = |c: Vec2, r: f32, fp: &[(Vec2, f32)], near_path_ok: bool| {
            if c.x - r < 0.05
                || c.y - r < 0.05
                || c.x + r > size.x - 0.05
                || c.y + r > size.y - 0.05
            {
                return false;
            }
            if !near_path_ok && dist_to_ellipse(path_center, path_radii, c) < r + clearance {
                return false;
            }
            fp.iter().all(|&(q, rq)| q.distance(c) > r + rq + 0.05)
        };
        let push_object = |kind: ObjectKind,
                           class_v: u8,
                           parts: Vec<Primitive>,
                           prims: &mut Vec<Primitive>,
                           objects: &mut Vec<Object>| {
            let start = prims.len();
            let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
            for p in parts {
                let (a, b) = prim_aabb(&p);
                lo = lo.min(a);
                hi = hi.max(b);
                prims.push(p);
            }
            objects.push(Object {
                kind,
                class: class_v,
                height_m: hi.z,
                prims: start..prims.len(),
                aabb_min: lo,
                aabb_max: hi,
            });
        };

        // Tables first (at least one is placed when there is room), then other furniture.
        let n_large = cfg.table_count + cfg.furniture_count;
        for i in 0..n_large {
            let is_table = i < cfg.table_count;
            for attempt in 0..100 {
                // Later attempts try smaller pieces, so a small room still gets its tables.
                let shrink = 1.0 - 0.006 * attempt as f32;
                let c = Vec2::new(rng.f32() * size.x, rng.f32() * size.y);
                let yaw = rng.f32() * std::f32::consts::PI;
                let rot = yaw_rot(yaw);
                let mat = materials.len();
                let parts: Vec<Primitive>;
                let kind;
                if is_table {
                    kind = ObjectKind::Table;
                    let hx = rng.range_f32(0.35, 0.8) * shrink;
                    let hy = rng.range_f32(0.3, 0.5) * shrink;
                    let h = rng.range_f32(0.45, 0.8);
                    let top = 0.03;
                    let leg = rng.range_f32(0.02, 0.04);
                    let round_legs = rng.chance(0.5);
                    let mut v = vec![Primitive {
                        center: Vec3::new(c.x, c.y, h - top * 0.5),
                        local_from_world: rot,
                        shape: Shape::Box {
                            half: Vec3::new(hx, hy, top * 0.5),
                        },
                        material: mat,
                    }];
                    let world_from_local = rot.transpose();
                    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                        let off = world_from_local
                            * Vec3::new(sx * (hx - leg * 1.5), sy * (hy - leg * 1.5), 0.0);
                        let center = Vec3::new(c.x + off.x, c.y + off.y, (h - top) * 0.5);
                        let shape = if round_legs {
                            Shape::Cylinder {
                                radius: leg,
                                half_len: (h - top) * 0.5,
                            }
                        } else {
                            Shape::Box {
                                half: Vec3::new(leg, leg, (h - top) * 0.5),
                            }
                        };
                        v.push(Primitive {
                            center,
                            local_from_world: rot,
                            shape,
                            material: mat,
                        });
                    }
                    parts = v;
                } else if rng.chance(0.65) {
                    kind = ObjectKind::Cabinet;
                    let half = Vec3::new(
                        rng.range_f32(0.2, 0.7) * shrink,
                        rng.range_f32(0.2, 0.5) * shrink,
                        rng.range_f32(0.15, 0.6),
                    );
                    parts = vec![Primitive {
                        center: Vec3::new(c.x, c.y, half.z),
                        local_from_world: rot,
                        shape: Shape::Box { half },
                        material: mat,
                    }];
                } else {
                    kind = ObjectKind::Pillar;
                    let radius = rng.range_f32(0.1, 0.3);
                    let half_len = rng.range_f32(0.2, 0.5);
                    parts = vec![Primitive {
                        center: Vec3::new(c.x, c.y, half_len),
                        local_from_world: Mat3::IDENTITY,
                        shape: Shape::Cylinder { radius, half_len },
                        material: mat,
                    }];
                }
                let r = parts.iter().map(footprint_radius).fold(0.0, f32::max)
                    + parts[0].center.truncate().distance(c);
                if fits(c, r, &footprints, false) {
                    footprints.push((c, r));
                    furniture_mat(&mut trng, &mut materials);
                    push_object(kind, class::LARGE_OBSTACLE, parts, &mut prims, &mut objects);
                    break;
                }
            }
        }

        // Small low objects: anywhere on the floor, including on the camera's path.
        let obj_patterns = [
            Pattern::Plastic,
            Pattern::Stripes,
            Pattern::Checker,
            Pattern::Fabric,
            Pattern::DarkRubber,
        ];
        for _ in 0..cfg.small_object_count {
            if objects.len() >= MAX_OBJECTS {
                break;
            }
            for _attempt in 0..40 {
                let c = Vec2::new(rng.f32() * size.x, rng.f32() * size.y);
                let yaw = rng.f32() * std::f32::consts::PI;
                let h_total = rng.range_f32(cfg.small_object_min_m, cfg.small_object_max_m);
                let choice = rng.below(3);
                let pattern = if choice == 1 && rng.chance(0.4) {
                    Pattern::DarkRubber
                } else {
                    obj_patterns[rng.below(obj_patterns.len() - 1)]
                };
                let (kind, prim) = match choice {
                    0 => {
                        let half = Vec3::new(
                            rng.range_f32(0.04, 0.2),
                            rng.range_f32(0.03, 0.15),
                            h_total * 0.5,
                        );
                        let p = Primitive {
                            center: Vec3::new(c.x, c.y, half.z),
                            local_from_world: yaw_rot(yaw),
                            shape: Shape::Box { half },
                            material: 0,
                        };
                        (ObjectKind::FlatBox, p)
                    }
                    1 => {
                        // Lying cylinder: axis horizontal; local z along the cable.
                        let radius = h_total * 0.5;
                        let half_len = rng.range_f32(0.15, 0.6);
                        let axis = Vec3::new(yaw.cos(), yaw.sin(), 0.0);
                        let side = Vec3::new(-yaw.sin(), yaw.cos(), 0.0);
                        let world_from_local = Mat3::from_cols(side, Vec3::Z, axis);
                        let p = Primitive {
                            center: Vec3::new(c.x, c.y, radius),
                            local_from_world: world_from_local.transpose(),
                            shape: Shape::Cylinder { radius, half_len },
                            material: 0,
                        };
                        (ObjectKind::Cable, p)
                    }
                    _ => {
                        let radius = rng.range_f32(0.03, 0.15);
                        let p = Primitive {
                            center: Vec3::new(c.x, c.y, h_total * 0.5),
                            local_from_world: Mat3::IDENTITY,
                            shape: Shape::Cylinder {
                                radius,
                                half_len: h_total * 0.5,
                            },
                            material: 0,
                        };
                        (ObjectKind::Disc, p)
                    }
                };
                let r = footprint_radius(&prim);
                if fits(c, r, &footprints, true) {
                    footprints.push((c, r));
                    let tile = if pattern == Pattern::Stripes {
                        0.1
                    } else {
                        0.5
                    };
                    materials.push(Texture::procedural(pattern, 64, tile, &mut trng));
                    let prim = Primitive {
                        material: materials.len() - 1,
                        ..prim
                    };
                    push_object(
                        kind,
                        class::SMALL_OBJECT,
                        vec![prim],
                        &mut prims,
                        &mut objects,
                    );
                    break;
                }
            }
        }

        let mut scene = Self {
            size,
            height_m,
            prims,
            objects,
            materials,
            floor_material,
            wall_material,
            ceiling_material,
            floor_pattern,
            ao: Vec::new(),
            ao_n: (0, 0),
            ao_cell_m: 0.05,
            path_center,
            path_radii,
            floor_patches: Vec::new(),
        };
        scene.bake_ao();
        if cfg.floor_patches_per_room > 0 {
            // The trajectory depends on the room only through its path ellipse.
            let pose = super::motion::Trajectory::new(cfg, &scene, seed).pose(0.0);
            let start = StartView {
                position: pose.position.truncate(),
                heading: Vec2::new(pose.yaw_rad.cos(), pose.yaw_rad.sin()),
            };
            scene.floor_patches = place_floor_patches(
                cfg,
                seed,
                size,
                path_center,
                path_radii,
                &start,
                &FloorKind {
                    pattern: floor_pattern,
                    image: floor_image,
                },
                textures,
                groups,
                &mut scene.materials,
            );
        }
        scene
    }

    /// Floor darkening: under table tops and within 20 cm of large objects.
    fn bake_ao(&mut self) {
        let cell = self.ao_cell_m;
        let nx = (self.size.x / cell).ceil() as usize + 1;
        let ny = (self.size.y / cell).ceil() as usize + 1;
        let mut ao = vec![1.0f32; nx * ny];
        for o in self
            .objects
            .iter()
            .filter(|o| o.class == class::LARGE_OBSTACLE)
        {
            let reach = 0.2
                + if o.kind == ObjectKind::Table {
                    0.2
                } else {
                    0.0
                };
            let (x0, x1) = (
                ((o.aabb_min.x - reach) / cell).floor().max(0.0) as usize,
                ((o.aabb_max.x + reach) / cell).ceil() as usize,
            );
            let (y0, y1) = (
                ((o.aabb_min.y - reach) / cell).floor().max(0.0) as usize,
                ((o.aabb_max.y + reach) / cell).ceil() as usize,
            );
            let p0 = &self.prims[o.prims.start];
            for iy in y0..y1.min(ny) {
                for ix in x0..x1.min(nx) {
                    let q = Vec3::new(ix as f32 * cell, iy as f32 * cell, p0.center.z);
                    let local = p0.local_from_world * (q - p0.center);
                    // Signed distance to the first primitive's footprint (table top / body).
                    let dist = match p0.shape {
                        Shape::Box { half } => {
                            let d = Vec2::new(local.x.abs() - half.x, local.y.abs() - half.y);
                            d.max(Vec2::ZERO).length() + d.x.max(d.y).min(0.0)
                        }
                        Shape::Cylinder { radius, .. } => {
                            Vec2::new(local.x, local.y).length() - radius
                        }
                    };
                    let f = if dist <= 0.0 {
                        if o.kind == ObjectKind::Table {
                            0.6
                        } else {
                            0.5
                        }
                    } else {
                        1.0 - 0.4 * (1.0 - dist / reach).max(0.0).powi(2)
                    };
                    let a = &mut ao[iy * nx + ix];
                    *a = a.min(f);
                }
            }
        }
        self.ao = ao;
        self.ao_n = (nx, ny);
    }

    /// Floor ambient-occlusion factor at world (x, y).
    #[inline]
    pub fn floor_ao(&self, x: f32, y: f32) -> f32 {
        let inv = 1.0 / self.ao_cell_m;
        let ix = ((x * inv + 0.5) as usize).min(self.ao_n.0 - 1);
        let iy = ((y * inv + 0.5) as usize).min(self.ao_n.1 - 1);
        self.ao[iy * self.ao_n.0 + ix]
    }

    /// Material of the floor patch at floor point (x, y), if one covers it (the first listed).
    #[inline]
    pub fn floor_patch_at(&self, x: f32, y: f32) -> Option<usize> {
        self.floor_patches
            .iter()
            .find(|p| p.contains(x, y))
            .map(|p| p.material)
    }

    /// Whether `p` (world) lies inside the room and outside every object (the camera must).
    pub fn is_free(&self, p: Vec3, margin: f32) -> bool {
        if p.x < margin || p.y < margin || p.x > self.size.x - margin || p.y > self.size.y - margin
        {
            return false;
        }
        self.objects
            .iter()
            .all(|o| (p.cmplt(o.aabb_min - margin) | p.cmpgt(o.aabb_max + margin)).any())
    }

    /// Intersect a ray with the room's inner surfaces (the origin must be inside the room).
    /// Returns the hit and which surface: 0 floor, 1 ceiling, 2 wall.
    #[inline]
    pub fn hit_room(&self, o: Vec3, d: Vec3) -> (Hit, u8) {
        let mut best = Hit {
            t: f32::MAX,
            normal: Vec3::Z,
        };
        let mut which = 0u8;
        if d.z < 0.0 {
            best.t = -o.z / d.z;
        } else if d.z > 0.0 {
            best.t = (self.height_m - o.z) / d.z;
            best.normal = -Vec3::Z;
            which = 1;
        }
        if d.x != 0.0 {
            let (t, n) = if d.x < 0.0 {
                (-o.x / d.x, Vec3::X)
            } else {
                ((self.size.x - o.x) / d.x, -Vec3::X)
            };
            if t < best.t {
                best = Hit { t, normal: n };
                which = 2;
            }
        }
        if d.y != 0.0 {
            let (t, n) = if d.y < 0.0 {
                (-o.y / d.y, Vec3::Y)
            } else {
                ((self.size.y - o.y) / d.y, -Vec3::Y)
            };
            if t < best.t {
                best = Hit { t, normal: n };
                which = 2;
            }
        }
        (best, which)
    }
}

/// Nearest hit in (0, t_max) of the ray `lo + t ld` with a capped cylinder around the local z axis
/// (`radius`, z in [-half_len, half_len]), both in the cylinder's local frame. Shared by the
/// per-primitive reference path and the renderer's per-frame cache so they cannot disagree.
#[inline(always)]
pub(crate) fn ray_cylinder_local(
    lo: Vec3,
    ld: Vec3,
    radius: f32,
    half_len: f32,
    t_max: f32,
) -> Option<f32> {
    let mut best = t_max;
    let a = ld.x * ld.x + ld.y * ld.y;
    if a > 1e-12 {
        let b = lo.x * ld.x + lo.y * ld.y;
        let c = lo.x * lo.x + lo.y * lo.y - radius * radius;
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / a;
            if t > 0.0 && t < best && (lo.z + t * ld.z).abs() <= half_len {
                best = t;
            }
        }
    }
    if ld.z != 0.0 {
        let cap = if ld.z < 0.0 { half_len } else { -half_len };
        let t = (cap - lo.z) / ld.z;
        if t > 0.0 && t < best {
            let (x, y) = (lo.x + t * ld.x, lo.y + t * ld.y);
            if x * x + y * y <= radius * radius {
                best = t;
            }
        }
    }
    (best < t_max).then_some(best)
}

impl Primitive {
    /// Ray parameter of the nearest hit in (0, t_max), if any.
    #[inline]
    pub fn intersect(&self, o: Vec3, d: Vec3, t_max: f32) -> Option<f32> {
        let lo = self.local_from_world * (o - self.center);
        let ld = self.local_from_world * d;
        match self.shape {
            Shape::Box { half } => {
                let inv = ld.recip();
                let t0 = (-half - lo) * inv;
                let t1 = (half - lo) * inv;
                let tn = t0.min(t1).max_element();
                let tf = t0.max(t1).min_element();
                (tn <= tf && tn > 0.0 && tn < t_max).then_some(tn)
            }
            Shape::Cylinder { radius, half_len } => {
                ray_cylinder_local(lo, ld, radius, half_len, t_max)
            }
        }
    }

    /// Unit world normal at world point `p` on the surface.
    #[inline]
    pub fn normal_at(&self, p: Vec3) -> Vec3 {
        let l = self.local_from_world * (p - self.center);
        let ln = match self.shape {
            Shape::Box { half } => {
                let q = (l / half).abs();
                if q.x >= q.y && q.x >= q.z {
                    Vec3::new(l.x.signum(), 0.0, 0.0)
                } else if q.y >= q.z {
                    Vec3::new(0.0, l.y.signum(), 0.0)
                } else {
                    Vec3::new(0.0, 0.0, l.z.signum())
                }
            }
            Shape::Cylinder { radius, half_len } => {
                let radial = Vec2::new(l.x, l.y);
                if l.z.abs() / half_len > radial.length() / radius {
                    Vec3::new(0.0, 0.0, l.z.signum())
                } else {
                    radial.normalize_or_zero().extend(0.0)
                }
            }
        };
        self.local_from_world.transpose() * ln
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_patches_take_images_of_another_group_than_the_floor() {
        // Four flat-colour tiles, groups [0, 0, 1, 1]: a patch never shows the floor's group.
        let colours = [[200u8, 0, 0], [190, 0, 0], [0, 0, 200], [0, 0, 190]];
        let tiles: Vec<Texture> = colours
            .iter()
            .map(|c| Texture::from_rgb8(4, 4, &c.repeat(16), 0.6))
            .collect();
        let groups = [0, 0, 1, 1];
        for seed in 1..=8u64 {
            let cfg = SyntheticConfig {
                floor_texture_size: 64,
                image_texture_probability: 1.0,
                floor_patches_per_room: 3,
                ..SyntheticConfig::default()
            };
            let scene = Scene::generate_grouped(&cfg, seed, &tiles, &groups);
            let colour_of = |m: usize| scene.materials[m].sample(0.1, 0.1, 0.0);
            let group_of = |c: [u8; 3]| {
                let i = colours.iter().position(|&k| k == c).expect("an image tile");
                groups[i]
            };
            let floor = group_of(colour_of(scene.floor_material));
            assert!(!scene.floor_patches.is_empty());
            for p in &scene.floor_patches {
                assert_ne!(group_of(colour_of(p.material)), floor, "seed {seed}");
            }
        }
    }

    #[test]
    fn box_and_cylinder_hits() {
        let b = Primitive {
            center: Vec3::new(0.0, 0.0, 0.5),
            local_from_world: Mat3::IDENTITY,
            shape: Shape::Box {
                half: Vec3::splat(0.5),
            },
            material: 0,
        };
        let t = b.intersect(Vec3::new(-2.0, 0.0, 0.5), Vec3::X, 10.0);
        assert!((t.unwrap_or(0.0) - 1.5).abs() < 1e-6);
        assert_eq!(b.normal_at(Vec3::new(-0.5, 0.0, 0.5)), -Vec3::X);
        let c = Primitive {
            shape: Shape::Cylinder {
                radius: 0.5,
                half_len: 0.5,
            },
            ..b
        };
        let t = c.intersect(Vec3::new(0.0, 0.0, 3.0), -Vec3::Z, 10.0);
        assert!((t.unwrap_or(0.0) - 2.0).abs() < 1e-6);
        assert!(c
            .intersect(Vec3::new(0.0, 0.6, 3.0), -Vec3::Z, 10.0)
            .is_none());
    }
}
