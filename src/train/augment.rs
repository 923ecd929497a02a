//! Random square views of a texture image: the crop and light augmentation of one collage layer
//! or reference.
//!
//! A [`View`] maps an output pixel `(x, y)` of a `size x size` image to a source position: first the
//! dihedral transform (optional horizontal / vertical flip, then a rotation by `rot x 90` degrees
//! about the output centre), then the crop: source = `origin + (u + 0.5) * scale - 0.5` (bilinear,
//! so `scale = 1` with an integer origin copies pixels exactly), then a brightness gain.
//!
//! Native resolution: `scale` is drawn around 1 (source pixels per output pixel, `[scale_min,
//! scale_max]`), so textures keep their own grain instead of being stretched to the output size.
//! Images smaller than the crop: with [`SmallImage::MirrorTile`] (the default) the source is
//! extended by mirror tiling (`abc|cba|abc`), which keeps the texture's scale and has no seams of
//! colour; with [`SmallImage::Upscale`] the crop is shrunk to fit and stretched (the authors resize
//! every image to 256 x 256).
//!
//! Perspective (opt-in, [`AugmentConfig::perspective`]): with that probability a view shows the
//! texture as a floor seen from a robot's camera instead: rows near the top are farther away, so
//! one output pixel there covers `tilt` times more source pixels (horizontally and along the
//! floor) than at the bottom row, with `tilt` drawn in `[1.5, perspective_max_tilt]`. Output row
//! `y` (0 = top) at `t = y / (size - 1)` has the depth factor `d(t) = 1 / (1 - (1 - 1/tilt) (1 - t))`
//! (1 at the bottom, `tilt` at the top, the inverse-linear foreshortening of a plane); its source
//! row is the bottom-up running sum of `d` times the scale, its source columns are spread by `d`
//! about the crop's centre. Flips and rotations are not applied to perspective views (the horizon
//! stays at the top, as on a camera).
//!
//! Colour (opt-in, [`AugmentConfig::colour`]): with that probability a view's colours change, so
//! that a texture's identity cannot rest on its colour alone (a pattern class such as zebra print
//! or a carpet comes in many colours): a third of these views become grey (BT.601 luma), the
//! others get a random channel permutation and per-channel gains in `[1 - 0.3, 1 + 0.3]` on top
//! of the brightness gain. Each view draws its own, so a target layer and its reference usually
//! differ in colour.

use serde::{Deserialize, Serialize};

use super::dataset::RgbImage;
use crate::util::rng::Rng;

/// What to do when an image is smaller than the crop.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SmallImage {
    /// Extend the image by mirror tiling and keep the scale.
    #[default]
    MirrorTile,
    /// Shrink the crop to the image and stretch it to the output size.
    Upscale,
}

/// Augmentation ranges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AugmentConfig {
    /// Random horizontal and vertical flips.
    pub flips: bool,
    /// Random rotations by multiples of 90 degrees.
    pub rotate90: bool,
    /// Smallest scale (source pixels per output pixel).
    pub scale_min: f32,
    /// Largest scale.
    pub scale_max: f32,
    /// Brightness gain drawn uniformly from `[1 - brightness, 1 + brightness]`.
    pub brightness: f32,
    /// Images smaller than the crop.
    pub small_image: SmallImage,
    /// Probability that a view is a perspective (floor-from-a-robot) view; 0 = never (and no
    /// random number is drawn for it, so streams without it are unchanged).
    #[serde(default)]
    pub perspective: f32,
    /// Largest foreshortening of a perspective view (source scale at the top row over the
    /// bottom row's).
    #[serde(default = "default_max_tilt")]
    pub perspective_max_tilt: f32,
    /// Probability that a view's colours change (grey, or a channel permutation with per-channel
    /// gains); 0 = never (and no random number is drawn for it, so streams without it are
    /// unchanged).
    #[serde(default)]
    pub colour: f32,
}

/// Largest per-channel gain change of a colour-changed view.
pub const COLOUR_GAIN: f32 = 0.3;
/// Share of colour-changed views that become grey.
pub const COLOUR_GREY: f32 = 1.0 / 3.0;

fn default_max_tilt() -> f32 {
    4.0
}

impl Default for AugmentConfig {
    /// Light augmentation: flips, rotations, scale 0.8-1.25, brightness +-15 %.
    fn default() -> Self {
        Self {
            flips: true,
            rotate90: true,
            scale_min: 0.8,
            scale_max: 1.25,
            brightness: 0.15,
            small_image: SmallImage::MirrorTile,
            perspective: 0.0,
            perspective_max_tilt: default_max_tilt(),
            colour: 0.0,
        }
    }
}

impl AugmentConfig {
    /// No augmentation: a crop at scale 1, no flips, no rotation, gain 1.
    pub fn none() -> Self {
        Self {
            flips: false,
            rotate90: false,
            scale_min: 1.0,
            scale_max: 1.0,
            brightness: 0.0,
            small_image: SmallImage::MirrorTile,
            perspective: 0.0,
            perspective_max_tilt: default_max_tilt(),
            colour: 0.0,
        }
    }

    /// Check ranges.
    pub fn validate(&self) -> Result<(), super::TrainDataError> {
        let bad = |field: &'static str, value: f32, expected: &'static str| {
            super::TrainDataError::OutOfRange {
                field,
                value: value.to_string(),
                expected,
            }
        };
        if !(self.scale_min > 0.05 && self.scale_min <= 8.0) {
            return Err(bad("scale_min", self.scale_min, "in (0.05, 8]"));
        }
        if !(self.scale_max >= self.scale_min && self.scale_max <= 8.0) {
            return Err(bad("scale_max", self.scale_max, "in [scale_min, 8]"));
        }
        if !(0.0..=0.9).contains(&self.brightness) {
            return Err(bad("brightness", self.brightness, "in [0, 0.9]"));
        }
        if !(0.0..=1.0).contains(&self.perspective) {
            return Err(bad(
                "perspective",
                self.perspective,
                "a probability in [0, 1]",
            ));
        }
        if !(0.0..=1.0).contains(&self.colour) {
            return Err(bad("colour", self.colour, "a probability in [0, 1]"));
        }
        if !(1.5..=16.0).contains(&self.perspective_max_tilt) {
            return Err(bad(
                "perspective_max_tilt",
                self.perspective_max_tilt,
                "in [1.5, 16]",
            ));
        }
        Ok(())
    }
}

/// One random view (crop + augmentation) of an image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Source x of the crop's top-left corner (may exceed the image: mirror tiling).
    pub origin_x: f32,
    /// Source y of the crop's top-left corner.
    pub origin_y: f32,
    /// Source pixels per output pixel.
    pub scale: f32,
    /// Rotation by `rot * 90` degrees (0..4).
    pub rot: u8,
    /// Horizontal flip.
    pub flip_x: bool,
    /// Vertical flip.
    pub flip_y: bool,
    /// Brightness gain.
    pub gain: f32,
    /// Perspective foreshortening (top row's scale over the bottom row's); 0 = a flat view.
    pub tilt: f32,
    /// Colour change: output channel `c` shows source channel `perm[c]` (of the grey value when
    /// `grey`) times `channel_gain[c]` on top of `gain`. Neutral: `[0, 1, 2]`, `[1; 3]`, false.
    pub perm: [u8; 3],
    /// Per-channel gains of a colour change.
    pub channel_gain: [f32; 3],
    /// Grey view (every channel the luma).
    pub grey: bool,
}

/// The six permutations of three channels.
const PERMS: [[u8; 3]; 6] = [
    [0, 1, 2],
    [0, 2, 1],
    [1, 0, 2],
    [1, 2, 0],
    [2, 0, 1],
    [2, 1, 0],
];

impl View {
    /// Draw a view of `img` for a `size x size` output. Always draws the same count of numbers.
    pub fn random(img: &RgbImage, size: usize, cfg: &AugmentConfig, rng: &mut Rng) -> Self {
        let s_draw = rng.f32();
        let ox_draw = rng.f32();
        let oy_draw = rng.f32();
        let flips = rng.next_u64();
        let g_draw = rng.f32();
        let mut scale = cfg.scale_min + (cfg.scale_max - cfg.scale_min) * s_draw;
        let side = size as f32 * scale;
        let (w, h) = (img.width as f32, img.height as f32);
        if cfg.small_image == SmallImage::Upscale && (side > w || side > h) {
            scale = scale.min(w / size as f32).min(h / size as f32);
        }
        let side = size as f32 * scale;
        // Integer origins at scale 1 keep pixels exact; otherwise any position.
        let pick = |extent: f32, draw: f32| {
            let room = extent - side;
            let o = if room >= 0.0 {
                draw * (room + 1.0)
            } else {
                draw * 2.0 * extent
            };
            o.floor()
        };
        let origin_x = pick(w, ox_draw);
        let origin_y = pick(h, oy_draw);
        let tilt = if cfg.perspective > 0.0 {
            let (on, t) = (rng.f32(), rng.f32());
            if on < cfg.perspective {
                1.5 + (cfg.perspective_max_tilt - 1.5) * t
            } else {
                0.0
            }
        } else {
            0.0
        };
        let (mut perm, mut channel_gain, mut grey) = ([0, 1, 2], [1.0; 3], false);
        if cfg.colour > 0.0 {
            let (on, kind, p) = (rng.f32(), rng.f32(), rng.below(PERMS.len()));
            let g = [rng.f32(), rng.f32(), rng.f32()];
            if on < cfg.colour {
                if kind < COLOUR_GREY {
                    grey = true;
                } else {
                    perm = PERMS[p];
                    channel_gain = g.map(|d| 1.0 + COLOUR_GAIN * (2.0 * d - 1.0));
                }
            }
        }
        Self {
            perm,
            channel_gain,
            grey,
            tilt,
            origin_x,
            origin_y,
            scale,
            rot: if cfg.rotate90 { (flips & 3) as u8 } else { 0 },
            flip_x: cfg.flips && (flips >> 2) & 1 == 1,
            flip_y: cfg.flips && (flips >> 3) & 1 == 1,
            gain: 1.0 + cfg.brightness * (2.0 * g_draw - 1.0),
        }
    }

    /// The view with no augmentation at the origin.
    pub fn identity() -> Self {
        Self {
            origin_x: 0.0,
            origin_y: 0.0,
            scale: 1.0,
            rot: 0,
            flip_x: false,
            flip_y: false,
            gain: 1.0,
            tilt: 0.0,
            perm: [0, 1, 2],
            channel_gain: [1.0; 3],
            grey: false,
        }
    }
}

/// Mirror-tiled index (`abc|cba|abc`, period `2n`), valid for any `i`.
#[inline]
fn mirror(i: i64, n: usize) -> usize {
    let n = n as i64;
    let m = i.rem_euclid(2 * n);
    (if m >= n { 2 * n - 1 - m } else { m }) as usize
}

/// Fixed-point bits of the bilinear weights (weights are multiples of 1/256).
const WEIGHT_BITS: u32 = 8;
const WEIGHT_ONE: u32 = 1 << WEIGHT_BITS;

/// A bilinear tap along one source axis: byte offsets of the two samples and the fixed-point
/// weight of the second (0..=256).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Tap {
    o0: u32,
    o1: u32,
    w: u32,
}

/// Sampling tables of one view for a `size x size` output: because flips and 90-degree rotations
/// map output rows and columns to source rows or columns, every output pixel's two bilinear taps
/// come from one per-column and one per-row table (no per-pixel division or branching on the
/// transform). Reused between samples: [`ViewTables::prepare`] does not allocate.
#[derive(Debug, Clone)]
pub struct ViewTables {
    size: usize,
    col: Vec<Tap>,
    row: Vec<Tap>,
    tu: Vec<Tap>,
    tv: Vec<Tap>,
    swap: bool,
    /// Brightness gain (times the channel's colour gain) of each output channel in 1/256 units.
    gain: [u32; 3],
    /// Source channel of each output channel.
    perm: [usize; 3],
    /// Grey view.
    grey: bool,
    /// Perspective view: per output row the source row tap, the source x of column 0 and the
    /// source pixels per output column (sized in `new`, filled only for perspective views).
    persp: Persp,
    /// Whether the prepared view is a perspective one (`persp` is in use).
    perspective: bool,
    /// Source width (for the per-pixel column taps of perspective views).
    src_w: usize,
}

/// Per-row tables of a perspective view.
#[derive(Debug, Clone)]
struct Persp {
    row: Vec<Tap>,
    x0: Vec<f32>,
    dx: Vec<f32>,
}

/// Bilinear tap at source coordinate `f` along an axis of `extent` samples `stride` bytes apart.
#[inline]
fn tap_at(f: f32, extent: usize, stride: usize) -> Tap {
    let i0 = f.floor();
    let a = ((f - i0) * WEIGHT_ONE as f32).round() as u32;
    let i0 = i0 as i64;
    Tap {
        o0: (mirror(i0, extent) * stride) as u32,
        o1: (mirror(i0 + 1, extent) * stride) as u32,
        w: a.min(WEIGHT_ONE),
    }
}

impl ViewTables {
    /// Tables for `size x size` outputs.
    pub fn new(size: usize) -> Self {
        let z = vec![Tap::default(); size];
        Self {
            size,
            col: z.clone(),
            row: z.clone(),
            tu: z.clone(),
            tv: z.clone(),
            swap: false,
            gain: [WEIGHT_ONE; 3],
            perm: [0, 1, 2],
            grey: false,
            persp: Persp {
                row: z.clone(),
                x0: vec![0.0; size],
                dx: vec![0.0; size],
            },
            perspective: false,
            src_w: 0,
        }
    }

    /// Fill the tables for `view` over `img`.
    pub fn prepare(&mut self, img: &RgbImage, view: &View) {
        let (w, h, n) = (img.width, img.height, self.size);
        let last = n - 1;
        self.src_w = w;
        for c in 0..3 {
            let g = view.gain * view.channel_gain[c];
            self.gain[c] = (g.max(0.0) * WEIGHT_ONE as f32).round() as u32;
            self.perm[c] = usize::from(view.perm[c].min(2));
        }
        self.grey = view.grey;
        self.perspective = view.tilt > 0.0;
        if self.perspective {
            self.prepare_perspective(h, view);
            return;
        }
        let axis = |origin: f32, t: usize, extent: usize, stride: usize| {
            tap_at(origin + (t as f32 + 0.5) * view.scale - 0.5, extent, stride)
        };
        for t in 0..n {
            self.tu[t] = axis(view.origin_x, t, w, 3);
            self.tv[t] = axis(view.origin_y, t, h, w * 3);
        }
        let fx = |x: usize| if view.flip_x { last - x } else { x };
        let fy = |y: usize| if view.flip_y { last - y } else { y };
        let rot = view.rot & 3;
        self.swap = rot == 1 || rot == 3;
        for t in 0..n {
            let (c, r) = match rot {
                0 => (self.tu[fx(t)], self.tv[fy(t)]),
                1 => (self.tv[last - fx(t)], self.tu[fy(t)]),
                2 => (self.tu[last - fx(t)], self.tv[last - fy(t)]),
                _ => (self.tv[fx(t)], self.tu[last - fy(t)]),
            };
            self.col[t] = c;
            self.row[t] = r;
        }
    }

    /// The per-row tables of a perspective view (see the module doc).
    fn prepare_perspective(&mut self, h: usize, view: &View) {
        let n = self.size;
        let w = self.src_w;
        let p = &mut self.persp;
        let k = 1.0 - 1.0 / view.tilt;
        let depth = |y: usize| {
            let t = if n > 1 {
                y as f32 / (n - 1) as f32
            } else {
                1.0
            };
            1.0 / (1.0 - k * (1.0 - t))
        };
        // Source rows from the bottom up: the bottom row sits at the crop's bottom, each row above
        // advances by its own depth factor.
        let centre_x = view.origin_x + 0.5 * n as f32 * view.scale;
        let mut v = view.origin_y + n as f32 * view.scale;
        for y in (0..n).rev() {
            let d = depth(y) * view.scale;
            v -= d;
            p.row[y] = tap_at(v + 0.5 * d - 0.5, h, w * 3);
            p.dx[y] = d;
            p.x0[y] = centre_x - 0.5 * n as f32 * d;
        }
    }

    /// RGB of output pixel `(x, y)` from `img` (the image the tables were prepared for).
    #[inline]
    pub fn pixel(&self, img: &RgbImage, x: usize, y: usize) -> [u8; 3] {
        let (sx, sy) = if self.perspective {
            let p = &self.persp;
            (
                tap_at(p.x0[y] + (x as f32 + 0.5) * p.dx[y] - 0.5, self.src_w, 3),
                p.row[y],
            )
        } else if self.swap {
            (self.row[y], self.col[x])
        } else {
            (self.col[x], self.row[y])
        };
        let d = &img.data;
        let (p00, p01) = ((sy.o0 + sx.o0) as usize, (sy.o0 + sx.o1) as usize);
        let (p10, p11) = ((sy.o1 + sx.o0) as usize, (sy.o1 + sx.o1) as usize);
        let (a00, a01) = (
            (WEIGHT_ONE - sx.w) * (WEIGHT_ONE - sy.w),
            sx.w * (WEIGHT_ONE - sy.w),
        );
        let (a10, a11) = ((WEIGHT_ONE - sx.w) * sy.w, sx.w * sy.w);
        // Integer bilinear (weights sum to 2^16) times the gain (2^8), rounded: at weight 0 and
        // gain 1 the source byte comes back exactly.
        let (Some(q00), Some(q01), Some(q10), Some(q11)) = (
            d.get(p00..p00 + 3),
            d.get(p01..p01 + 3),
            d.get(p10..p10 + 3),
            d.get(p11..p11 + 3),
        ) else {
            return [0; 3];
        };
        let mut src = [0u32; 3];
        for (c, s) in src.iter_mut().enumerate() {
            *s = u32::from(q00[c]) * a00
                + u32::from(q01[c]) * a01
                + u32::from(q10[c]) * a10
                + u32::from(q11[c]) * a11;
        }
        if self.grey {
            // BT.601 luma in 1/256 units (77 + 150 + 29 = 256), still 2^16-scaled.
            let y = (u64::from(src[0]) * 77 + u64::from(src[1]) * 150 + u64::from(src[2]) * 29)
                >> WEIGHT_BITS;
            src = [y as u32; 3];
        }
        let mut out = [0u8; 3];
        for c in 0..3 {
            let v = src[self.perm[c]];
            let v = (u64::from(v) * u64::from(self.gain[c]) + (1 << 23)) >> 24;
            out[c] = v.min(255) as u8;
        }
        out
    }

    /// Fill a whole `size x size x 3` buffer.
    pub fn fill(&self, img: &RgbImage, out: &mut [u8]) {
        for y in 0..self.size {
            for x in 0..self.size {
                let p = (y * self.size + x) * 3;
                out[p..p + 3].copy_from_slice(&self.pixel(img, x, y));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> RgbImage {
        let mut data = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                data.extend_from_slice(&[x as u8, y as u8, 7]);
            }
        }
        RgbImage {
            width: w,
            height: h,
            data,
        }
    }

    #[test]
    fn identity_view_copies_exactly() {
        let img = ramp(40, 30);
        let mut t = ViewTables::new(16);
        t.prepare(&img, &View::identity());
        assert_eq!(t.pixel(&img, 5, 9), [5, 9, 7]);
    }

    #[test]
    fn mirror_tiling_of_small_images() {
        assert_eq!(mirror(-1, 4), 0);
        assert_eq!(mirror(4, 4), 3);
        assert_eq!(mirror(7, 4), 0);
        assert_eq!(mirror(8, 4), 0);
        let img = ramp(4, 4);
        let mut t = ViewTables::new(8);
        t.prepare(&img, &View::identity());
        assert_eq!(t.pixel(&img, 5, 0), [2, 0, 7]);
    }

    #[test]
    fn rotation_by_90_moves_corners() {
        let img = ramp(8, 8);
        let mut t = ViewTables::new(8);
        // Output (x, y) reads crop (y, 7 - x) for rot 1; (7 - x, 7 - y) for rot 2;
        // (7 - y, x) for rot 3; flips mirror the output first.
        for (rot, flip_x, x, y, want) in [
            (1u8, false, 0, 0, [0u8, 7, 7]),
            (1, false, 2, 5, [5, 5, 7]),
            (2, false, 2, 5, [5, 2, 7]),
            (3, false, 2, 5, [2, 2, 7]),
            (0, true, 2, 5, [5, 5, 7]),
            (1, true, 2, 5, [5, 2, 7]),
        ] {
            let v = View {
                rot,
                flip_x,
                ..View::identity()
            };
            t.prepare(&img, &v);
            assert_eq!(
                t.pixel(&img, x, y),
                want,
                "rot {rot} flip {flip_x} at ({x}, {y})"
            );
        }
    }

    #[test]
    fn upscale_fits_the_crop() {
        let img = ramp(64, 64);
        let cfg = AugmentConfig {
            small_image: SmallImage::Upscale,
            ..AugmentConfig::none()
        };
        let v = View::random(&img, 128, &cfg, &mut Rng::new(1));
        assert!((v.scale - 0.5).abs() < 1e-6);
    }

    #[test]
    fn perspective_view_foreshortens_towards_the_top() {
        let img = ramp(200, 200);
        let flat = View {
            origin_x: 40.0,
            origin_y: 30.0,
            ..View::identity()
        };
        let persp = View { tilt: 3.0, ..flat };
        let (mut a, mut b) = (ViewTables::new(64), ViewTables::new(64));
        a.prepare(&img, &flat);
        b.prepare(&img, &persp);
        // The bottom row is the flat view's bottom row.
        for x in [0usize, 17, 31, 63] {
            assert_eq!(a.pixel(&img, x, 63), b.pixel(&img, x, 63), "x {x}");
        }
        // Towards the top one output pixel spans `tilt` source pixels: the ramp's x steps by ~3.
        let top = |x| b.pixel(&img, x, 0)[0] as i32;
        let step = (top(40) - top(20)) as f32 / 20.0;
        assert!((step - 3.0).abs() < 0.2, "x step {step}");
        // Rows advance faster near the top than near the bottom.
        let row = |y| b.pixel(&img, 32, y)[1] as i32;
        assert!(
            row(62) - row(63) < row(0) - row(1),
            "{} {}",
            row(62),
            row(0)
        );
        // Default and none() configs never draw perspective (and draw no extra numbers).
        let mut r1 = Rng::new(5);
        let mut r2 = Rng::new(5);
        let v = View::random(&img, 64, &AugmentConfig::default(), &mut r1);
        assert_eq!(v.tilt, 0.0);
        let on = AugmentConfig {
            perspective: 1.0,
            ..AugmentConfig::default()
        };
        let w = View::random(&img, 64, &on, &mut r2);
        assert!((1.5..=4.0).contains(&w.tilt));
        assert_eq!((v.origin_x, v.scale), (w.origin_x, w.scale));
        assert!(on.validate().is_ok());
        assert!(AugmentConfig {
            perspective: 1.5,
            ..on.clone()
        }
        .validate()
        .is_err());
    }

    #[test]
    fn colour_views_permute_scale_and_grey_the_channels() {
        let img = RgbImage {
            width: 2,
            height: 1,
            data: vec![200, 100, 40, 10, 20, 30],
        };
        let mut t = ViewTables::new(1);
        // Neutral colour fields copy exactly.
        t.prepare(&img, &View::identity());
        assert_eq!(t.pixel(&img, 0, 0), [200, 100, 40]);
        // A permutation moves channels; gains scale the moved channel.
        let v = View {
            perm: [2, 0, 1],
            channel_gain: [1.0, 0.5, 1.25],
            ..View::identity()
        };
        t.prepare(&img, &v);
        assert_eq!(t.pixel(&img, 0, 0), [40, 100, 125]);
        // Grey: every channel the BT.601 luma (77 R + 150 G + 29 B) / 256.
        let g = View {
            grey: true,
            ..View::identity()
        };
        t.prepare(&img, &g);
        let y = ((200 * 77 + 100 * 150 + 40 * 29) as f32 / 256.0).round() as u8;
        let p = t.pixel(&img, 0, 0);
        assert!(p.iter().all(|&c| c.abs_diff(y) <= 1), "{p:?} vs {y}");
        // Without colour no numbers are drawn for it; with it every view is changed.
        let big = ramp(64, 64);
        let (mut r1, mut r2) = (Rng::new(9), Rng::new(9));
        let plain = View::random(&big, 32, &AugmentConfig::default(), &mut r1);
        assert_eq!(
            (plain.perm, plain.channel_gain, plain.grey),
            ([0, 1, 2], [1.0; 3], false)
        );
        let on = AugmentConfig {
            colour: 1.0,
            ..AugmentConfig::default()
        };
        let mut greys = 0;
        for i in 0..300 {
            let c = View::random(&big, 32, &on, &mut r2);
            if i == 0 {
                assert_eq!((plain.origin_x, plain.scale), (c.origin_x, c.scale));
            }
            assert!(c.grey || c.perm != [0, 1, 2] || c.channel_gain != [1.0; 3]);
            assert!(c
                .channel_gain
                .iter()
                .all(|g| (1.0 - COLOUR_GAIN..=1.0 + COLOUR_GAIN).contains(g)));
            greys += usize::from(c.grey);
        }
        assert!((70..130).contains(&greys), "{greys} grey of 300");
        assert!(on.validate().is_ok());
        assert!(AugmentConfig { colour: -0.1, ..on }.validate().is_err());
    }
}
