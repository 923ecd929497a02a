//! The Perlin-noise texture mask of the MOSTS paper (Chen et al. 2023, section V-B; DESIGN.md
//! section 2 "Training"), rebuilt from the authors' released `perlin_masks`:
//!
//! 1. Perlin noise sampled on a grid of `size/8 x size/8` points spanning one unit of the noise
//!    domain, i.e. `freq` lattice cells per side (`freq` = 2 when the collage has more than 3
//!    textures, else 3). The authors call this number "octaves" because the `perlin_noise` package
//!    they use names its frequency parameter so; it is a single frequency, not a sum of octaves.
//!    As in that package, each lattice point carries a gradient whose two components are uniform in
//!    [-1, 1) (not normalised), corners are weighted by the quintic fade `6t^5 - 15t^4 + 10t^3` of
//!    `1 - |offset|` per axis, and the value is the sum over the 4 corners of weight x (gradient .
//!    offset). The gradients come from our [`Rng`], so the numbers differ from the package's
//!    (which seeds Python's `random` per lattice point) but the distribution is the same.
//! 2. Thresholded: `noise >= 0.1` gives 1, else 0.
//! 3. Resized to `size x size` with bilinear interpolation (OpenCV `INTER_LINEAR` geometry:
//!    half-pixel centres, edge-clamped). The authors resize a `uint8` 0/1 image, so OpenCV rounds
//!    the interpolated value back to 0 or 1: we threshold the interpolated value at 0.5.
//! 4. Gaussian-blurred with a 7x7 kernel on that binary mask of this one texture (before layering),
//!    borders reflected without repeating the edge (OpenCV `BORDER_REFLECT_101`). Interpretation:
//!    the authors' call is `cv2.GaussianBlur(temp, (7, 7), cv2.BORDER_DEFAULT)`, which passes
//!    `BORDER_DEFAULT` (= 4) positionally as `sigmaX`, so sigma is 4 px in both axes (an almost
//!    flat 7-tap kernel); and because the image is `uint8`, the blurred value is rounded back to 0
//!    or 1, i.e. re-thresholded at 0.5. The blur therefore rounds the staircase corners left by the
//!    8x upsampling and removes specks; it is not a soft alpha blend, and labels stay binary.
//!
//! The caller lays the masks over each other (later textures cover earlier ones; see
//! [`crate::train::collage`]). All buffers live in [`PerlinMasker`], sized once.

use crate::util::rng::Rng;

/// Threshold on the raw noise value (authors' `thres = 0.1`).
pub const NOISE_THRESHOLD: f32 = 0.1;
/// Side of the Gaussian kernel.
pub const BLUR_TAPS: usize = 7;
/// Sigma of the Gaussian kernel in pixels (the authors' effective value, see the module docs).
pub const BLUR_SIGMA_PX: f32 = 4.0;
/// The noise grid has `size / GRID_DIVISOR` points per side.
pub const GRID_DIVISOR: usize = 8;

/// Noise frequency (lattice cells per side) for a collage of `n_textures` textures: 2 when more
/// than 3 textures, else 3 (the authors' "octaves").
pub fn frequency_for(n_textures: usize) -> usize {
    if n_textures > 3 {
        2
    } else {
        3
    }
}

/// Quintic fade of the `perlin_noise` package.
#[inline]
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Perlin noise on a `grid x grid` sample lattice spanning `freq` cells; `out.len() == grid * grid`,
/// row-major (first coordinate = row, as in the authors' `noise([i / pix, j / pix])`).
pub fn noise_grid(rng: &mut Rng, freq: usize, grid: usize, out: &mut [f32]) {
    let n = freq + 1;
    // Gradients in lattice order (row-major over (i, j)); two components each, uniform in [-1, 1).
    let mut grads = [[0.0f32; 2]; 16];
    let mut heap;
    let g: &mut [[f32; 2]] = if n * n <= grads.len() {
        &mut grads[..n * n]
    } else {
        heap = vec![[0.0f32; 2]; n * n];
        &mut heap
    };
    for v in g.iter_mut() {
        v[0] = rng.range_f32(-1.0, 1.0);
        v[1] = rng.range_f32(-1.0, 1.0);
    }
    let step = freq as f32 / grid as f32;
    for i in 0..grid {
        let x = i as f32 * step;
        let x0 = (x.floor() as usize).min(freq - 1);
        for j in 0..grid {
            let y = j as f32 * step;
            let y0 = (y.floor() as usize).min(freq - 1);
            let mut v = 0.0f32;
            for (cx, cy) in [(x0, y0), (x0, y0 + 1), (x0 + 1, y0), (x0 + 1, y0 + 1)] {
                let dx = x - cx as f32;
                let dy = y - cy as f32;
                let w = fade(1.0 - dx.abs()) * fade(1.0 - dy.abs());
                let gr = g[cx * n + cy];
                v += w * (gr[0] * dx + gr[1] * dy);
            }
            out[i * grid + j] = v;
        }
    }
}

/// Normalised 1-D Gaussian taps.
fn gaussian_taps() -> [f32; BLUR_TAPS] {
    let mut k = [0.0f32; BLUR_TAPS];
    let r = (BLUR_TAPS / 2) as i32;
    let mut sum = 0.0;
    for (t, kv) in k.iter_mut().enumerate() {
        let d = t as i32 - r;
        *kv = (-((d * d) as f32) / (2.0 * BLUR_SIGMA_PX * BLUR_SIGMA_PX)).exp();
        sum += *kv;
    }
    for kv in &mut k {
        *kv /= sum;
    }
    k
}

/// OpenCV `BORDER_REFLECT_101` index (`gfedcb|abcdefgh|gfedcba`), for `n >= 2`.
#[inline]
fn reflect101(i: isize, n: usize) -> usize {
    let n = n as isize;
    let mut i = i;
    if i < 0 {
        i = -i;
    }
    if i >= n {
        i = 2 * n - 2 - i;
    }
    i.clamp(0, n - 1) as usize
}

/// Bilinear source index and weight of destination index `d` for an upsampling from `src` to `dst`
/// samples (OpenCV `INTER_LINEAR`: half-pixel centres, clamped at both ends).
#[inline]
fn linear_tap(d: usize, src: usize, dst: usize) -> (usize, usize, f32) {
    let f = (d as f32 + 0.5) * (src as f32 / dst as f32) - 0.5;
    if f <= 0.0 {
        return (0, 0, 0.0);
    }
    let i0 = f.floor() as usize;
    if i0 + 1 >= src {
        return (src - 1, src - 1, 0.0);
    }
    (i0, i0 + 1, f - i0 as f32)
}

/// Makes Perlin masks of one output size, owning its scratch buffers.
#[derive(Debug, Clone)]
pub struct PerlinMasker {
    size: usize,
    grid: usize,
    noise: Vec<f32>,
    bits: Vec<f32>,
    up: Vec<f32>,
    tmp: Vec<f32>,
    taps: [f32; BLUR_TAPS],
    xtap: Vec<(usize, usize, f32)>,
}

impl PerlinMasker {
    /// Buffers for `size x size` masks (`size >= 16`, so the noise grid has at least 2 points).
    pub fn new(size: usize) -> Self {
        let grid = (size / GRID_DIVISOR).max(2);
        Self {
            size,
            grid,
            noise: vec![0.0; grid * grid],
            bits: vec![0.0; grid * grid],
            up: vec![0.0; size * size],
            tmp: vec![0.0; size * size],
            taps: gaussian_taps(),
            xtap: (0..size).map(|d| linear_tap(d, grid, size)).collect(),
        }
    }

    /// Output side in pixels.
    pub fn size(&self) -> usize {
        self.size
    }

    /// One texture's mask: `mask[p]` is 1 where the texture covers pixel `p`, else 0
    /// (`mask.len() == size * size`). Draws `2 * (freq + 1)^2` numbers from `rng`.
    pub fn mask(&mut self, rng: &mut Rng, freq: usize, mask: &mut [u8]) {
        let (s, g) = (self.size, self.grid);
        noise_grid(rng, freq.max(1), g, &mut self.noise);
        for (b, &v) in self.bits.iter_mut().zip(&self.noise) {
            *b = if v >= NOISE_THRESHOLD { 1.0 } else { 0.0 };
        }
        // Bilinear resize, then back to 0/1 as the uint8 arithmetic of the authors does.
        for y in 0..s {
            let (r0, r1, wy) = self.xtap[y];
            let row0 = &self.bits[r0 * g..(r0 + 1) * g];
            let row1 = &self.bits[r1 * g..(r1 + 1) * g];
            let out = &mut self.up[y * s..(y + 1) * s];
            for (x, o) in out.iter_mut().enumerate() {
                let (c0, c1, wx) = self.xtap[x];
                let top = row0[c0] + (row0[c1] - row0[c0]) * wx;
                let bot = row1[c0] + (row1[c1] - row1[c0]) * wx;
                let v = top + (bot - top) * wy;
                *o = if v >= 0.5 { 1.0 } else { 0.0 };
            }
        }
        // Separable 7x7 Gaussian, reflect-101 borders; horizontal pass into `tmp`, written as one
        // loop per tap over whole rows so it vectorises.
        let r = BLUR_TAPS / 2;
        let k = self.taps;
        for y in 0..s {
            let src = &self.up[y * s..(y + 1) * s];
            let dst = &mut self.tmp[y * s..(y + 1) * s];
            dst.fill(0.0);
            for (t, &w) in k.iter().enumerate() {
                // Interior: dst[x] += w * src[x + t - r] for x in r..s-r.
                let d = &mut dst[r..s - r];
                let sv = &src[t..t + s - 2 * r];
                for (a, v) in d.iter_mut().zip(sv) {
                    *a += w * v;
                }
            }
            for x in (0..r).chain(s - r..s) {
                let mut acc = 0.0;
                for (t, &w) in k.iter().enumerate() {
                    acc += w * src[reflect101(x as isize + t as isize - r as isize, s)];
                }
                dst[x] = acc;
            }
        }
        // Vertical pass, row by row so the inner loop runs along contiguous memory.
        let acc = &mut self.up;
        for y in 0..s {
            let a = &mut acc[y * s..(y + 1) * s];
            a.fill(0.0);
            for (t, &w) in k.iter().enumerate() {
                let sy = reflect101(y as isize + t as isize - r as isize, s);
                let src = &self.tmp[sy * s..(sy + 1) * s];
                for (o, v) in a.iter_mut().zip(src) {
                    *o += w * v;
                }
            }
            for (o, v) in mask[y * s..(y + 1) * s].iter_mut().zip(a.iter()) {
                *o = u8::from(*v >= 0.5);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frequency_rule() {
        assert_eq!(frequency_for(2), 3);
        assert_eq!(frequency_for(3), 3);
        assert_eq!(frequency_for(4), 2);
        assert_eq!(frequency_for(5), 2);
    }

    #[test]
    fn noise_is_zero_on_lattice_and_bounded() {
        let mut rng = Rng::new(3);
        let mut out = vec![0.0; 32 * 32];
        noise_grid(&mut rng, 2, 32, &mut out);
        // Sample (0, 0) and (16, 16) sit on lattice points, where Perlin noise is 0.
        assert!(out[0].abs() < 1e-6);
        assert!(out[16 * 32 + 16].abs() < 1e-6);
        assert!(out.iter().all(|v| v.abs() < 1.5));
        assert!(out.iter().any(|v| v.abs() > 0.02));
    }

    #[test]
    fn taps_sum_to_one_and_are_nearly_flat() {
        let k = gaussian_taps();
        assert!((k.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(k[0] > 0.7 * k[3]);
    }

    #[test]
    fn reflect101_matches_opencv() {
        assert_eq!(reflect101(-1, 8), 1);
        assert_eq!(reflect101(-3, 8), 3);
        assert_eq!(reflect101(8, 8), 6);
        assert_eq!(reflect101(10, 8), 4);
        assert_eq!(reflect101(3, 8), 3);
    }

    #[test]
    fn linear_tap_geometry() {
        // 32 -> 256: destination 0..3 clamp to source 0; destination 4 starts interpolating.
        assert_eq!(linear_tap(0, 32, 256), (0, 0, 0.0));
        let (a, b, w) = linear_tap(4, 32, 256);
        assert_eq!((a, b), (0, 1));
        assert!((w - 1.0 / 16.0).abs() < 1e-6);
        assert_eq!(linear_tap(255, 32, 256).0, 31);
    }

    #[test]
    fn mask_is_binary_and_seeded() {
        let mut m = PerlinMasker::new(64);
        let mut a = vec![0u8; 64 * 64];
        let mut b = vec![0u8; 64 * 64];
        m.mask(&mut Rng::new(5), 3, &mut a);
        m.mask(&mut Rng::new(5), 3, &mut b);
        assert_eq!(a, b);
        assert!(a.iter().all(|&v| v <= 1));
    }
}
