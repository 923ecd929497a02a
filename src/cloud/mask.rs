//! The masked image (every non-ground pixel black) at camera resolution, and its copy at the
//! network's input size (area or bilinear resize with precomputed taps).
//!
//! Input: RGB8 color registered to depth, the label image. Output: RGB8 images owned by the caller.

use super::config::ResizeFilter;
use super::segment::Label;
use crate::ingest::RgbImage;
use crate::kernels::cloud::CloudKernels;
use crate::kernels::KernelError;

/// Copy `color` into `out` with every pixel whose label is not ground set to black (the kernel
/// [`CloudKernels::mask_rgb8`]).
pub fn mask_color(
    k: &CloudKernels,
    color: &[u8],
    labels: &[u8],
    out: &mut [u8],
) -> Result<(), KernelError> {
    k.mask_rgb8(color, labels, Label::Ground as u8, out)
}

/// Taps of a 1D resampling: output `i` reads `len[i]` source samples from `start[i]` with weights
/// `weights[i * max_taps ..]`.
#[derive(Debug, Clone)]
struct Taps {
    start: Vec<u32>,
    len: Vec<u32>,
    weights: Vec<f32>,
    max_taps: usize,
}

impl Taps {
    fn new(src: usize, dst: usize, filter: ResizeFilter) -> Self {
        let scale = src as f64 / dst as f64;
        let max_taps = match filter {
            ResizeFilter::Area => scale.ceil() as usize + 1,
            ResizeFilter::Bilinear => 2,
        };
        let mut t = Self {
            start: vec![0; dst],
            len: vec![0; dst],
            weights: vec![0.0; dst * max_taps],
            max_taps,
        };
        for i in 0..dst {
            let w = &mut t.weights[i * max_taps..(i + 1) * max_taps];
            match filter {
                ResizeFilter::Area if scale >= 1.0 => {
                    let (a, b) = (i as f64 * scale, (i + 1) as f64 * scale);
                    let first = a.floor() as usize;
                    let last = (b.ceil() as usize).min(src).max(first + 1);
                    t.start[i] = first as u32;
                    t.len[i] = (last - first) as u32;
                    for (k, s) in (first..last).enumerate() {
                        let overlap = (b.min(s as f64 + 1.0) - a.max(s as f64)).max(0.0);
                        w[k] = (overlap / scale) as f32;
                    }
                }
                _ => {
                    // Bilinear, align_corners = false (also used by Area when enlarging).
                    let x = ((i as f64 + 0.5) * scale - 0.5).max(0.0);
                    let x0 = (x.floor() as usize).min(src - 1);
                    let x1 = (x0 + 1).min(src - 1);
                    let f = (x - x0 as f64) as f32;
                    t.start[i] = x0 as u32;
                    t.len[i] = if x1 > x0 { 2 } else { 1 };
                    w[0] = if x1 > x0 { 1.0 - f } else { 1.0 };
                    if x1 > x0 {
                        w[1] = f;
                    }
                }
            }
        }
        t
    }
}

/// A preallocated resampler from one RGB8 size to another.
#[derive(Debug, Clone)]
pub struct Resizer {
    src_w: usize,
    src_h: usize,
    dst_w: usize,
    dst_h: usize,
    tx: Taps,
    ty: Taps,
    /// One vertically blended source row, f32, `src_w * 3` plus zero padding (the horizontal
    /// kernel's 4-float loads read one float past a pixel).
    tmp: Vec<f32>,
}

impl Resizer {
    /// A resampler from `src_w x src_h` to `dst_w x dst_h`.
    pub fn new(src_w: u32, src_h: u32, dst_w: u32, dst_h: u32, filter: ResizeFilter) -> Self {
        let (sw, sh, dw, dh) = (
            src_w.max(1) as usize,
            src_h.max(1) as usize,
            dst_w.max(1) as usize,
            dst_h.max(1) as usize,
        );
        Self {
            src_w: sw,
            src_h: sh,
            dst_w: dw,
            dst_h: dh,
            tx: Taps::new(sw, dw, filter),
            ty: Taps::new(sh, dh, filter),
            tmp: vec![0.0; sw * 3 + 4],
        }
    }

    /// Resample `src` (RGB8, the source size) into `dst` (RGB8, the destination size) with the
    /// kernels `k`.
    ///
    /// Vertical pass first, one destination row at a time: the source rows it covers are blended
    /// into one f32 row ([`CloudKernels::weighted_rows_u8_f32`]: contiguous, stays in L1), then
    /// the horizontal taps run on that row only ([`CloudKernels::resample_rgb_f32_u8`]). Tap
    /// work is `dst_h` rows instead of `src_h`.
    /// A `src` shorter than the source size leaves `dst` black (the stage checks sizes first).
    pub fn run(
        &mut self,
        k: &CloudKernels,
        src: &[u8],
        dst: &mut RgbImage,
    ) -> Result<(), KernelError> {
        let (sw, dw) = (self.src_w, self.dst_w);
        dst.reshape(self.dst_w as u32, self.dst_h as u32);
        if src.len() < sw * self.src_h * 3 {
            dst.data.fill(0);
            return Ok(());
        }
        let src_len = sw * 3;
        let (mtx, mty) = (self.tx.max_taps, self.ty.max_taps);
        for (y, drow) in dst
            .data
            .chunks_exact_mut(dw * 3)
            .enumerate()
            .take(self.dst_h)
        {
            let s0 = self.ty.start[y] as usize;
            let n = self.ty.len[y] as usize;
            let wy = &self.ty.weights[y * mty..y * mty + n];
            k.weighted_rows_u8_f32(&src[s0 * src_len..], src_len, src_len, wy, &mut self.tmp)?;
            k.resample_rgb_f32_u8(&self.tmp, sw, &self.tx.start, &self.tx.weights, mtx, drow)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mask_keeps_only_ground() {
        let color = [10u8, 20, 30, 40, 50, 60, 70, 80, 90];
        let labels = [1u8, 2, 0];
        let mut out = [7u8; 9];
        let k = crate::kernels::cloud::best();
        mask_color(k, &color, &labels, &mut out).expect("sizes");
        assert_eq!(out, [10, 20, 30, 0, 0, 0, 0, 0, 0]);
    }

    #[test]
    fn area_resize_averages_and_keeps_constants() {
        // 4x2 -> 2x1: each output is the mean of a 2x2 block.
        let mut src = vec![0u8; 4 * 2 * 3];
        for (i, v) in [0u8, 100, 200, 50, 0, 100, 200, 50].iter().enumerate() {
            src[i * 3] = *v;
            src[i * 3 + 1] = 77;
            src[i * 3 + 2] = 77;
        }
        let k = crate::kernels::cloud::best();
        let mut r = Resizer::new(4, 2, 2, 1, ResizeFilter::Area);
        let mut dst = RgbImage::new(2, 1);
        r.run(k, &src, &mut dst).expect("sizes");
        assert_eq!(dst.data, vec![50, 77, 77, 125, 77, 77]);
        // Non-integer ratio: a constant image stays constant.
        let src = vec![123u8; 848 * 480 * 3];
        let mut r = Resizer::new(848, 480, 256, 256, ResizeFilter::Area);
        let mut dst = RgbImage::new(256, 256);
        r.run(k, &src, &mut dst).expect("sizes");
        assert!(dst.data.iter().all(|&v| v == 123));
        let mut r = Resizer::new(848, 480, 256, 256, ResizeFilter::Bilinear);
        r.run(k, &src, &mut dst).expect("sizes");
        assert!(dst.data.iter().all(|&v| v == 123));
    }
}
