//! Textures of the synthetic rooms: seeded procedural patterns (wood planks, carpet, tiles, concrete,
//! wall paint, and object patterns unlike any floor) and optional image tiles from a folder.
//!
//! Every texture is baked once, when the scene is built, into a square power-of-two RGB8 image that
//! tiles seamlessly (the noise lattice is periodic), plus a mip chain (2x2 box filter) so distant and
//! grazing surfaces do not alias. Rendering then costs one nearest-texel lookup per pixel. Texture
//! coordinates are metres in world (floor / wall / object) coordinates, so patterns stay fixed to the
//! surfaces while the camera moves. Colors are stored as display values (sRGB-like), 0..255.

use std::path::{Path, PathBuf};

use crate::util::rng::Rng;

/// One level of a mip chain.
#[derive(Debug, Clone)]
struct Level {
    /// Side length in texels (power of two, at least 4).
    size: u32,
    /// log2(size).
    shift: u32,
    /// `size * size` texels, RGB in the low three bytes (one aligned load per lookup), stored in
    /// 4 x 4 blocks of 64 bytes (one cache line) so that perspective-skewed walks over the floor
    /// touch few lines; see [`Level::index`].
    texels: Vec<u32>,
}

impl Level {
    /// Position of texel (x, y) in the blocked layout.
    #[inline(always)]
    fn index(&self, x: u32, y: u32) -> usize {
        let block = ((y >> 2) << (self.shift - 2)) | (x >> 2);
        ((block << 4) | ((y & 3) << 2) | (x & 3)) as usize
    }

    fn from_rows(size: u32, rows: &[u32]) -> Self {
        let mut l = Self {
            size,
            shift: size.trailing_zeros(),
            texels: vec![0; (size * size) as usize],
        };
        for y in 0..size {
            for x in 0..size {
                let i = l.index(x, y);
                l.texels[i] = rows[(y * size + x) as usize];
            }
        }
        l
    }

    fn at(&self, x: u32, y: u32) -> [u8; 4] {
        self.texels[self.index(x, y)].to_le_bytes()
    }
}

/// A baked, seamlessly tiling texture with its mip chain.
#[derive(Debug, Clone)]
pub struct Texture {
    levels: Vec<Level>,
    /// Texels per metre at each level.
    inv_texel: Vec<f32>,
    /// Mean luminance in [0, 1] (used by the depth dropout on dark surfaces).
    mean_luma: f32,
}

/// The procedural patterns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pattern {
    /// Wooden floor planks with grain and dark joints.
    WoodPlanks,
    /// Carpet: fine pile noise over a mottled base colour.
    Carpet,
    /// Square ceramic tiles with grout lines.
    Tiles,
    /// Concrete: low-frequency mottling, speckle and pores.
    Concrete,
    /// Matte wall paint with a faint roller texture.
    Paint,
    /// Saturated plastic with faint noise (toys, boxes).
    Plastic,
    /// Bold stripes of two colours (cables, socks).
    Stripes,
    /// A checkerboard of two contrasting colours.
    Checker,
    /// Woven fabric (sofas, clothes).
    Fabric,
    /// Near-black rubber (cables; the depth camera often misses it).
    DarkRubber,
}

/// floor(x) as an integer without a libm call (the target has no SSE4.1 `roundss`).
#[inline]
fn ifloor(x: f32) -> i32 {
    let i = x as i32;
    i - (x < i as f32) as i32
}

/// Periodic value noise on an integer lattice of `period` cells.
#[inline]
fn lattice(ix: i32, iy: i32, period: i32, seed: u32) -> f32 {
    let x = ix.rem_euclid(period) as u32;
    let y = iy.rem_euclid(period) as u32;
    let mut h = x
        .wrapping_mul(0x8DA6_B343)
        .wrapping_add(y.wrapping_mul(0xD816_3841))
        .wrapping_add(seed.wrapping_mul(0xCB1A_B31F));
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297A_2D39);
    h ^= h >> 15;
    (h >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// Smooth value noise in [0, 1) at (x, y) in lattice units, periodic with `period` cells.
fn value_noise(x: f32, y: f32, period: i32, seed: u32) -> f32 {
    let (ix, iy) = (ifloor(x), ifloor(y));
    let (tx, ty) = (x - ix as f32, y - iy as f32);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let a = lattice(ix, iy, period, seed);
    let b = lattice(ix + 1, iy, period, seed);
    let c = lattice(ix, iy + 1, period, seed);
    let d = lattice(ix + 1, iy + 1, period, seed);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// Fractal Brownian motion of `octaves` value-noise layers; (u, v) in [0, 1) of the tile, base
/// frequency `cells` lattice cells per tile; result in [0, 1).
fn fbm(u: f32, v: f32, cells: i32, octaves: u32, seed: u32) -> f32 {
    let (mut sum, mut amp, mut norm) = (0.0, 1.0, 0.0);
    let mut period = cells;
    for o in 0..octaves {
        let p = period as f32;
        sum += amp * value_noise(u * p, v * p, period, seed.wrapping_add(o * 7919));
        norm += amp;
        amp *= 0.5;
        period *= 2;
    }
    sum / norm
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn scale(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// A random colour: hue anywhere, saturation and value in the given ranges (HSV to RGB, 0..1).
fn random_color(rng: &mut Rng, sat: (f32, f32), val: (f32, f32)) -> [f32; 3] {
    let h = rng.f32() * 6.0;
    let s = rng.range_f32(sat.0, sat.1);
    let v = rng.range_f32(val.0, val.1);
    let i = h.floor();
    let f = h - i;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    match i as i32 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

/// A per-texel colour function on the unit tile (u, v in [0, 1)), for one pattern and seed.
struct Painter {
    pattern: Pattern,
    seed: u32,
    c0: [f32; 3],
    c1: [f32; 3],
    /// Pattern-specific counts: plank rows / tiles per side / stripes per tile.
    n: i32,
    /// Per-row plank offsets for wood (fractions of a plank length), plank segments per row.
    segs: i32,
}

impl Painter {
    fn new(pattern: Pattern, tile_m: f32, rng: &mut Rng) -> Self {
        let seed = rng.next_u64() as u32;
        let (c0, c1, n, segs) = match pattern {
            Pattern::WoodPlanks => {
                let base = [
                    rng.range_f32(0.45, 0.75),
                    rng.range_f32(0.28, 0.45),
                    rng.range_f32(0.12, 0.25),
                ];
                let rows = (tile_m / rng.range_f32(0.12, 0.22)).round().max(2.0) as i32;
                let segs = (tile_m / rng.range_f32(0.7, 1.4)).round().max(1.0) as i32;
                (base, scale(base, 0.7), rows, segs)
            }
            Pattern::Carpet => {
                let base = random_color(rng, (0.15, 0.55), (0.3, 0.65));
                (base, scale(base, 0.75), 0, 0)
            }
            Pattern::Tiles => {
                let v = rng.range_f32(0.6, 0.9);
                let base = mix([v, v, v], random_color(rng, (0.1, 0.3), (0.6, 0.9)), 0.5);
                let n = (tile_m / rng.range_f32(0.3, 0.6)).round().max(1.0) as i32;
                (base, [0.78, 0.78, 0.74], n, 0)
            }
            Pattern::Concrete => {
                let v = rng.range_f32(0.45, 0.65);
                (
                    [v, v * 0.98, v * 0.95],
                    [v * 0.75, v * 0.74, v * 0.72],
                    0,
                    0,
                )
            }
            Pattern::Paint => {
                let base = random_color(rng, (0.02, 0.2), (0.7, 0.92));
                (base, scale(base, 0.94), 0, 0)
            }
            Pattern::Plastic => {
                let base = random_color(rng, (0.7, 1.0), (0.55, 0.95));
                (base, scale(base, 0.85), 0, 0)
            }
            Pattern::Stripes | Pattern::Checker => {
                let a = random_color(rng, (0.6, 1.0), (0.6, 1.0));
                let b = random_color(rng, (0.0, 0.4), (0.05, 0.35));
                (a, b, rng.range_f32(4.0, 12.0) as i32, 0)
            }
            Pattern::Fabric => {
                let base = random_color(rng, (0.3, 0.8), (0.25, 0.7));
                (base, scale(base, 0.6), 0, 0)
            }
            Pattern::DarkRubber => {
                let v = rng.range_f32(0.02, 0.06);
                ([v, v, v * 1.1], [v * 0.5, v * 0.5, v * 0.5], 0, 0)
            }
        };
        Self {
            pattern,
            seed,
            c0,
            c1,
            n,
            segs,
        }
    }

    /// Colour at (u, v) of the unit tile; `res` texels per side (for per-texel grain).
    fn paint(&self, u: f32, v: f32, res: i32) -> [f32; 3] {
        let s = self.seed;
        match self.pattern {
            Pattern::WoodPlanks => {
                let rows = self.n as f32;
                let row = ifloor(v * rows) as f32;
                let fv = v * rows - row;
                let row_i = row as i32;
                let offset = lattice(row_i, 0, self.n, s ^ 0x55);
                let seg_f = u * self.segs as f32 + offset;
                let seg = ifloor(seg_f);
                let fu = seg_f - seg as f32;
                let plank_id = lattice(row_i, seg, 1 << 16, s ^ 0x77);
                let tint = 0.8 + 0.4 * plank_id;
                // Grain: noise stretched along the plank, then rings.
                let g = fbm(u, v, 8, 4, s ^ 0x13);
                let rings =
                    (0.5 + 0.5 * ((fv * 9.0 + g * 6.0 + plank_id * 20.0) * 3.1).sin()).powi(3);
                let fine = value_noise(u * res as f32 * 0.25, v * res as f32 * 2.0, res / 4 * 8, s);
                let mut c = mix(self.c0, self.c1, 0.6 * rings + 0.25 * fine);
                c = scale(c, tint);
                // Dark joints between planks and between plank ends.
                let edge_v = fv.min(1.0 - fv) * rows.recip().max(1e-6);
                let edge_u = fu.min(1.0 - fu) / self.segs as f32;
                if edge_v < 0.004 / rows || edge_u < 0.0015 {
                    c = scale(c, 0.45);
                }
                c
            }
            Pattern::Carpet => {
                let mottle = fbm(u, v, 6, 4, s);
                let pile = lattice((u * res as f32) as i32, (v * res as f32) as i32, res, s ^ 9);
                let c = mix(self.c0, self.c1, mottle);
                scale(c, 0.8 + 0.35 * pile)
            }
            Pattern::Tiles => {
                let n = self.n as f32;
                let (tu, tv) = (u * n, v * n);
                let (fu, fv) = (tu - ifloor(tu) as f32, tv - ifloor(tv) as f32);
                let grout = 0.006 * n;
                if fu < grout || fv < grout {
                    return self.c1;
                }
                let id = lattice(tu as i32, tv as i32, self.n.max(1), s);
                let marble = fbm(u, v, 5, 5, s ^ 3);
                scale(self.c0, 0.9 + 0.12 * id + 0.15 * (marble - 0.5))
            }
            Pattern::Concrete => {
                let m = fbm(u, v, 4, 6, s);
                let speck = lattice((u * res as f32) as i32, (v * res as f32) as i32, res, s ^ 5);
                let mut c = mix(self.c0, self.c1, m);
                c = scale(c, 0.92 + 0.16 * speck);
                if speck > 0.995 {
                    c = scale(c, 0.5);
                }
                c
            }
            Pattern::Paint => {
                let m = fbm(u, v, 16, 3, s);
                mix(self.c0, self.c1, m)
            }
            Pattern::Plastic => {
                let m = fbm(u, v, 8, 2, s);
                mix(self.c0, self.c1, m * 0.5)
            }
            Pattern::Stripes => {
                let k = ((u + v * 0.3) * self.n as f32).fract();
                if k < 0.5 {
                    self.c0
                } else {
                    self.c1
                }
            }
            Pattern::Checker => {
                let n = self.n as f32;
                let odd = ((u * n) as i32 + (v * n) as i32) & 1 == 1;
                if odd {
                    self.c0
                } else {
                    self.c1
                }
            }
            Pattern::Fabric => {
                let x = (u * res as f32) as i32;
                let y = (v * res as f32) as i32;
                let weave = if ((x >> 1) + (y >> 1)) & 1 == 0 {
                    1.0
                } else {
                    0.8
                };
                let m = fbm(u, v, 8, 3, s);
                scale(mix(self.c0, self.c1, m * 0.6), weave)
            }
            Pattern::DarkRubber => {
                let m = fbm(u, v, 16, 2, s);
                mix(self.c0, self.c1, m)
            }
        }
    }
}

fn to_u8(c: [f32; 3]) -> [u8; 3] {
    let q = |x: f32| (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
    [q(c[0]), q(c[1]), q(c[2])]
}

fn luma(t: [u8; 3]) -> f32 {
    (0.299 * t[0] as f32 + 0.587 * t[1] as f32 + 0.114 * t[2] as f32) / 255.0
}

impl Texture {
    /// Bake a procedural `pattern` into a `size` x `size` tile (`size` a power of two, at least 4)
    /// covering `tile_m` metres; colours and layout are drawn from `rng`.
    pub fn procedural(pattern: Pattern, size: u32, tile_m: f32, rng: &mut Rng) -> Self {
        let size = size.next_power_of_two().max(4);
        let painter = Painter::new(pattern, tile_m, rng);
        let inv = 1.0 / size as f32;
        let mut texels = Vec::with_capacity((size * size) as usize);
        for y in 0..size {
            for x in 0..size {
                let c = painter.paint((x as f32 + 0.5) * inv, (y as f32 + 0.5) * inv, size as i32);
                texels.push(to_u8(c));
            }
        }
        Self::from_level0(size, texels, tile_m / size as f32)
    }

    /// A texture from an RGB8 image (`width` x `height`, `data` 3 bytes a pixel) that covers
    /// `tile_m` metres; it is resampled (nearest) to the next power-of-two square. Pixels missing
    /// from a too-short `data` read as black.
    pub fn from_rgb8(width: u32, height: u32, data: &[u8], tile_m: f32) -> Self {
        let (width, height) = (width.max(1), height.max(1));
        let size = width.max(height).next_power_of_two().clamp(4, 2048);
        let mut texels = Vec::with_capacity((size * size) as usize);
        for y in 0..size {
            let sy = (y as u64 * height as u64 / size as u64) as usize;
            for x in 0..size {
                let sx = (x as u64 * width as u64 / size as u64) as usize;
                let i = (sy * width as usize + sx) * 3;
                let px = data.get(i..i + 3).unwrap_or(&[0, 0, 0]);
                texels.push([px[0], px[1], px[2]]);
            }
        }
        Self::from_level0(size, texels, tile_m / size as f32)
    }

    fn from_level0(size: u32, texels: Vec<[u8; 3]>, texel_m: f32) -> Self {
        let mean_luma = texels.iter().map(|&t| luma(t)).sum::<f32>() / texels.len().max(1) as f32;
        let pack = |t: [u8; 3]| u32::from_le_bytes([t[0], t[1], t[2], 0]);
        let rows: Vec<u32> = texels.iter().map(|&t| pack(t)).collect();
        let mut levels = vec![Level::from_rows(size, &rows)];
        // Mip levels down to 4 x 4 (the block size).
        while let Some(prev) = levels.last() {
            if prev.size <= 4 {
                break;
            }
            let s = prev.size / 2;
            let mut t = Vec::with_capacity((s * s) as usize);
            for y in 0..s {
                for x in 0..s {
                    let mut acc = [0u32; 3];
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let p = prev.at(2 * x + dx, 2 * y + dy);
                        for c in 0..3 {
                            acc[c] += p[c] as u32;
                        }
                    }
                    t.push(pack([
                        ((acc[0] + 2) / 4) as u8,
                        ((acc[1] + 2) / 4) as u8,
                        ((acc[2] + 2) / 4) as u8,
                    ]));
                }
            }
            levels.push(Level::from_rows(s, &t));
        }
        let inv_texel = (0..levels.len())
            .map(|l| 1.0 / ((1u32 << l) as f32 * texel_m))
            .collect();
        Self {
            levels,
            inv_texel,
            mean_luma,
        }
    }

    /// Mean luminance of the texture in [0, 1].
    pub fn mean_luma(&self) -> f32 {
        self.mean_luma
    }

    /// Texel at world coordinates (s, t) metres for a pixel footprint of `footprint_m` metres.
    #[inline]
    pub fn sample(&self, s: f32, t: f32, footprint_m: f32) -> [u8; 3] {
        let r = footprint_m * self.inv_texel[0];
        self.sample_sq(s, t, r * r)
    }

    /// Like [`Self::sample`] with the squared footprint already in level-0 texels
    /// (`footprint_texels_sq`), which saves the caller a square root.
    #[inline]
    pub fn sample_sq(&self, s: f32, t: f32, footprint_texels_sq: f32) -> [u8; 3] {
        // floor(log2(ratio)) = floor(log2(ratio^2) / 2) from the float's exponent; below 1: level 0.
        let lvl = if footprint_texels_sq > 1.0 {
            ((((footprint_texels_sq.to_bits() >> 23) as i32 - 127) >> 1).max(0) as usize)
                .min(self.levels.len() - 1)
        } else {
            0
        };
        let level = &self.levels[lvl];
        let inv = self.inv_texel[lvl];
        let mask = level.size - 1;
        // Truncation equals floor for the non-negative coordinates inside the room; outside it
        // the pattern is merely mirrored, the index stays in range either way.
        let x = (s * inv) as i32 as u32 & mask;
        let y = (t * inv) as i32 as u32 & mask;
        let [r, g, b, _] = level.at(x, y);
        [r, g, b]
    }

    /// Texels per metre at level 0.
    #[inline]
    pub fn texels_per_m(&self) -> f32 {
        self.inv_texel[0]
    }
}

/// Image files found under a texture folder.
#[derive(Debug, Clone, Default)]
pub struct ImageTextures {
    /// Decoded tiles (RGB8), with the file each came from.
    pub tiles: Vec<(PathBuf, u32, u32, Vec<u8>)>,
    /// Files that could not be read, with the reason (reported, then skipped).
    pub skipped: Vec<(PathBuf, String)>,
}

/// Collect PNG and JPEG files in `dir` and its direct subfolders (`dir/<Class>/*.png`), sorted by path so
/// that a seed picks the same files on every machine. Unreadable files are listed in `skipped`.
pub fn load_image_textures(dir: &Path) -> ImageTextures {
    let mut files = Vec::new();
    let mut out = ImageTextures::default();
    let visit = |d: &Path, depth: u32, files: &mut Vec<PathBuf>, out: &mut ImageTextures| {
        let rd = match std::fs::read_dir(d) {
            Ok(rd) => rd,
            Err(e) => {
                out.skipped.push((d.to_path_buf(), e.to_string()));
                return Vec::new();
            }
        };
        let mut sub = Vec::new();
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() && depth == 0 {
                sub.push(p);
            } else if p.extension().is_some_and(|x| {
                ["png", "jpg", "jpeg"]
                    .iter()
                    .any(|e| x.eq_ignore_ascii_case(e))
            }) {
                files.push(p);
            }
        }
        sub
    };
    let subs = visit(dir, 0, &mut files, &mut out);
    for s in subs {
        visit(&s, 1, &mut files, &mut out);
    }
    files.sort();
    for f in files {
        match crate::ingest::rgbd::open_limited(&f) {
            Ok(img) => {
                let rgb = img.to_rgb8();
                let (w, h) = rgb.dimensions();
                if w == 0 || h == 0 {
                    out.skipped.push((f, "empty image".into()));
                } else {
                    out.tiles.push((f, w, h, rgb.into_raw()));
                }
            }
            Err(e) => out.skipped.push((f, e)),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_periodic_and_in_range() {
        for i in 0..50 {
            let x = i as f32 * 0.37;
            let a = value_noise(x, 1.3, 8, 4);
            let b = value_noise(x + 8.0, 1.3 + 8.0, 8, 4);
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
            assert!((0.0..1.0).contains(&a));
        }
    }

    #[test]
    fn textures_are_deterministic_and_tile() {
        let a = Texture::procedural(Pattern::WoodPlanks, 64, 1.0, &mut Rng::new(3));
        let b = Texture::procedural(Pattern::WoodPlanks, 64, 1.0, &mut Rng::new(3));
        assert_eq!(a.levels[0].texels, b.levels[0].texels);
        assert_eq!(a.levels.last().map(|l| l.size), Some(4));
        // Sampling one tile period apart gives the same texel.
        assert_eq!(a.sample(0.3, 0.7, 0.0), a.sample(1.3, 2.7, 0.0));
    }
}
