//! Traversability fusion: the ground stage's per-pixel labels (no depth / ground / obstacle) and
//! the network's texture probability become the four classes of the traversability image
//! (`layout::CLASS_*`):
//!
//! | ground label | texture probability p | class |
//! |---|---|---|
//! | no depth | - | unknown |
//! | ground | p >= threshold | drivable |
//! | ground | p < threshold | texture obstacle (floor geometry, wrong texture) |
//! | obstacle | - | geometric obstacle |
//!
//! The network sees the masked image resized (area) to its square input, so its probability map
//! covers the whole camera image: [`ProbUpsampler`] maps it back to camera pixels bilinearly
//! (align_corners = false, the convention of the network's own resizes), on the fly row by row.
//! Without a probability map (the network did not run) ground pixels are drivable.
//!
//! Inputs: labels at depth resolution (`cloud::Label` bytes), probabilities `net x net` row-major.
//! Output: class bytes written straight into the caller's buffer (the shared-memory loan).
//! [`ProbUpsampler::fuse_counted`] also counts, in the same pass, what the fail-safe
//! (`super::failsafe`) decides on: ground pixels near 0 / near 1 and vetoed ground pixels in a
//! front region ([`GroundCounts`]). Tables are built in `new`; `fuse` allocates nothing.

use crate::cloud::Label;
use crate::nn::ops::bilinear_taps;
use crate::publish::layout::{
    CLASS_DRIVABLE, CLASS_GEOMETRIC_OBSTACLE, CLASS_TEXTURE_OBSTACLE, CLASS_UNKNOWN,
};

/// The class of one pixel from its ground label and texture probability.
#[inline]
pub fn classify_pixel(label: u8, p: f32, threshold: f32) -> u8 {
    if label == Label::Ground as u8 {
        if p >= threshold {
            CLASS_DRIVABLE
        } else {
            CLASS_TEXTURE_OBSTACLE
        }
    } else if label == Label::Obstacle as u8 {
        CLASS_GEOMETRIC_OBSTACLE
    } else {
        CLASS_UNKNOWN
    }
}

/// Classes from labels and probabilities already at camera resolution (tests with a perfect
/// probability, reference for [`ProbUpsampler::fuse`]). All slices have one entry per pixel.
pub fn fuse_camera(labels: &[u8], prob: &[f32], threshold: f32, classes: &mut [u8]) {
    for ((c, &l), &p) in classes.iter_mut().zip(labels).zip(prob) {
        *c = classify_pixel(l, p, threshold);
    }
}

/// What [`ProbUpsampler::fuse_counted`] counts: a pixel box (the front region, camera pixels,
/// half-open) and the two probability levels of the degenerate test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CountSpec {
    /// First column of the box.
    pub x0: usize,
    /// One past its last column.
    pub x1: usize,
    /// First row of the box.
    pub y0: usize,
    /// One past its last row.
    pub y1: usize,
    /// Ground pixels with p below this are counted in [`GroundCounts::low`].
    pub low: f32,
    /// Ground pixels with p above this are counted in [`GroundCounts::high`].
    pub high: f32,
}

/// Ground-pixel counts of one fused frame (the probabilities are the upsampled ones the classes
/// were made from).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GroundCounts {
    /// Ground pixels in the image.
    pub ground: u32,
    /// Ground pixels with p < `CountSpec::low`.
    pub low: u32,
    /// Ground pixels with p > `CountSpec::high`.
    pub high: u32,
    /// Ground pixels in the box.
    pub front_ground: u32,
    /// Ground pixels in the box with p < threshold (texture obstacles; NaN counts as vetoed).
    pub front_vetoed: u32,
}

/// Counts of labels and probabilities already at camera resolution, `width` pixels per row
/// (reference for [`ProbUpsampler::fuse_counted`], tests).
pub fn count_camera(
    labels: &[u8],
    prob: &[f32],
    width: usize,
    threshold: f32,
    spec: &CountSpec,
) -> GroundCounts {
    let mut c = GroundCounts::default();
    for (i, (&l, &p)) in labels.iter().zip(prob).enumerate() {
        if l != Label::Ground as u8 {
            continue;
        }
        let (x, y) = (i % width.max(1), i / width.max(1));
        c.ground += 1;
        c.low += (p < spec.low) as u32;
        c.high += (p > spec.high) as u32;
        if (spec.x0..spec.x1).contains(&x) && (spec.y0..spec.y1).contains(&y) {
            c.front_ground += 1;
            c.front_vetoed += (classify_pixel(l, p, threshold) == CLASS_TEXTURE_OBSTACLE) as u32;
        }
    }
    c
}

/// Classes without a texture map: ground is drivable.
pub fn fuse_geometry_only(labels: &[u8], classes: &mut [u8]) {
    for (c, &l) in classes.iter_mut().zip(labels) {
        *c = classify_pixel(l, 1.0, 0.0);
    }
}

/// Write probabilities as bytes (`round(p * 255)`, clamped), the published probability plane.
pub fn quantize_probabilities(prob: &[f32], out: &mut [u8]) {
    for (o, &p) in out.iter_mut().zip(prob) {
        *o = (p.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
    }
}

/// Bilinear map from the network's `net x net` probability grid to `width x height` camera
/// pixels, fused with the labels.
#[derive(Debug, Clone)]
pub struct ProbUpsampler {
    width: usize,
    height: usize,
    net: usize,
    x_taps: Vec<(u32, u32, f32, f32)>,
    y_taps: Vec<(u32, u32, f32, f32)>,
    line: Vec<f32>,
}

impl ProbUpsampler {
    /// Tables for camera `width x height` and network side `net` (allocates; call at start).
    pub fn new(width: u32, height: u32, net: u32) -> Self {
        let (w, h, n) = (width as usize, height as usize, net.max(1) as usize);
        let taps = |out: usize| {
            (0..out)
                .map(|o| {
                    let (a, b, wa, wb) = bilinear_taps(n, out, o);
                    (a as u32, b as u32, wa, wb)
                })
                .collect::<Vec<_>>()
        };
        Self {
            width: w,
            height: h,
            net: n,
            x_taps: taps(w),
            y_taps: taps(h),
            line: vec![0.0; n],
        }
    }

    /// Camera size this upsampler was built for.
    pub fn size(&self) -> (u32, u32) {
        (self.width as u32, self.height as u32)
    }

    /// Network side.
    pub fn net(&self) -> u32 {
        self.net as u32
    }

    /// The probability at camera pixel (x, y) (slow path, for tests and tools).
    pub fn sample(&self, prob: &[f32], x: usize, y: usize) -> f32 {
        let (y0, y1, wy0, wy1) = self.y_taps[y];
        let (x0, x1, wx0, wx1) = self.x_taps[x];
        let n = self.net;
        let p = |yy: u32, xx: u32| prob[yy as usize * n + xx as usize];
        wy0 * (wx0 * p(y0, x0) + wx1 * p(y0, x1)) + wy1 * (wx0 * p(y1, x0) + wx1 * p(y1, x1))
    }

    /// Fuse `labels` (camera pixels) with `prob` (`net x net`) into `classes` (camera pixels).
    /// Sizes must match the tables: the pipeline checks them at start.
    pub fn fuse(&mut self, labels: &[u8], prob: &[f32], threshold: f32, classes: &mut [u8]) {
        self.fuse_impl::<false>(labels, prob, threshold, None, classes);
    }

    /// [`fuse`](Self::fuse), counting the ground pixels `spec` asks for in the same pass.
    pub fn fuse_counted(
        &mut self,
        labels: &[u8],
        prob: &[f32],
        threshold: f32,
        spec: &CountSpec,
        classes: &mut [u8],
    ) -> GroundCounts {
        self.fuse_impl::<true>(labels, prob, threshold, Some(spec), classes)
    }

    /// The one fusion loop; `COUNT` compiles the counting in or out (the plain `fuse` pays
    /// nothing for it).
    fn fuse_impl<const COUNT: bool>(
        &mut self,
        labels: &[u8],
        prob: &[f32],
        threshold: f32,
        spec: Option<&CountSpec>,
        classes: &mut [u8],
    ) -> GroundCounts {
        let (w, n) = (self.width, self.net);
        debug_assert_eq!(labels.len(), w * self.height);
        debug_assert_eq!(prob.len(), n * n);
        let mut counts = GroundCounts::default();
        // An empty box and levels no probability passes when nothing is asked for.
        let spec = spec.copied().unwrap_or(CountSpec {
            x0: 0,
            x1: 0,
            y0: 0,
            y1: 0,
            low: f32::NEG_INFINITY,
            high: f32::INFINITY,
        });
        for (y, &(y0, y1, wy0, wy1)) in self.y_taps.iter().enumerate() {
            let r0 = &prob[y0 as usize * n..(y0 as usize + 1) * n];
            let r1 = &prob[y1 as usize * n..(y1 as usize + 1) * n];
            for ((l, &a), &b) in self.line.iter_mut().zip(r0).zip(r1) {
                *l = wy0 * a + wy1 * b;
            }
            let front_row = (spec.y0..spec.y1).contains(&y);
            let lrow = &labels[y * w..(y + 1) * w];
            let crow = &mut classes[y * w..(y + 1) * w];
            for (x, ((c, &lab), &(x0, x1, wx0, wx1))) in
                crow.iter_mut().zip(lrow).zip(&self.x_taps).enumerate()
            {
                *c = if lab == Label::Ground as u8 {
                    let p = wx0 * self.line[x0 as usize] + wx1 * self.line[x1 as usize];
                    // NaN is vetoed, as in `classify_pixel`.
                    let drivable = p >= threshold;
                    let vetoed = !drivable;
                    if COUNT {
                        counts.ground += 1;
                        counts.low += (p < spec.low) as u32;
                        counts.high += (p > spec.high) as u32;
                        if front_row && x >= spec.x0 && x < spec.x1 {
                            counts.front_ground += 1;
                            counts.front_vetoed += vetoed as u32;
                        }
                    }
                    if vetoed {
                        CLASS_TEXTURE_OBSTACLE
                    } else {
                        CLASS_DRIVABLE
                    }
                } else if lab == Label::Obstacle as u8 {
                    CLASS_GEOMETRIC_OBSTACLE
                } else {
                    CLASS_UNKNOWN
                };
            }
        }
        counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_table() {
        let g = Label::Ground as u8;
        assert_eq!(classify_pixel(g, 0.7, 0.5), CLASS_DRIVABLE);
        assert_eq!(classify_pixel(g, 0.5, 0.5), CLASS_DRIVABLE);
        assert_eq!(classify_pixel(g, 0.49, 0.5), CLASS_TEXTURE_OBSTACLE);
        assert_eq!(
            classify_pixel(Label::Obstacle as u8, 1.0, 0.5),
            CLASS_GEOMETRIC_OBSTACLE
        );
        assert_eq!(
            classify_pixel(Label::NoDepth as u8, 1.0, 0.5),
            CLASS_UNKNOWN
        );
    }

    #[test]
    fn upsampled_fusion_equals_the_per_pixel_bilinear_sample() {
        let (w, h, n) = (37u32, 23u32, 8u32);
        let mut rng = crate::util::rng::Rng::new(5);
        let prob: Vec<f32> = (0..n * n).map(|_| rng.range_f32(0.0, 1.0)).collect();
        let labels: Vec<u8> = (0..w * h).map(|i| (i % 3) as u8).collect();
        let mut up = ProbUpsampler::new(w, h, n);
        let mut fast = vec![0u8; (w * h) as usize];
        up.fuse(&labels, &prob, 0.5, &mut fast);
        let mut cam = vec![0f32; (w * h) as usize];
        for y in 0..h as usize {
            for x in 0..w as usize {
                cam[y * w as usize + x] = up.sample(&prob, x, y);
            }
        }
        let mut slow = vec![0u8; (w * h) as usize];
        fuse_camera(&labels, &cam, 0.5, &mut slow);
        assert_eq!(fast, slow);
    }

    #[test]
    fn counted_fusion_equals_the_per_pixel_count_and_the_plain_fusion() {
        let (w, h, n) = (37u32, 23u32, 8u32);
        let mut rng = crate::util::rng::Rng::new(9);
        let prob: Vec<f32> = (0..n * n).map(|_| rng.range_f32(0.0, 1.0)).collect();
        let labels: Vec<u8> = (0..w * h).map(|i| ((i * 7) % 3) as u8).collect();
        let mut up = ProbUpsampler::new(w, h, n);
        let spec = CountSpec {
            x0: 9,
            x1: 28,
            y0: 17,
            y1: 23,
            low: 0.2,
            high: 0.8,
        };
        let mut counted = vec![0u8; (w * h) as usize];
        let got = up.fuse_counted(&labels, &prob, 0.5, &spec, &mut counted);
        let mut plain = vec![0u8; (w * h) as usize];
        up.fuse(&labels, &prob, 0.5, &mut plain);
        assert_eq!(counted, plain);
        let mut cam = vec![0f32; (w * h) as usize];
        for y in 0..h as usize {
            for x in 0..w as usize {
                cam[y * w as usize + x] = up.sample(&prob, x, y);
            }
        }
        let want = count_camera(&labels, &cam, w as usize, 0.5, &spec);
        assert_eq!(got, want);
        // Every kind of pixel is there, so the check means something.
        assert!(want.low > 0 && want.high > 0 && want.front_vetoed > 0);
        assert!(want.front_vetoed < want.front_ground && want.front_ground < want.ground);
    }

    #[test]
    fn constant_map_upsamples_to_itself() {
        let up = ProbUpsampler::new(848, 480, 256);
        let prob = vec![0.25f32; 256 * 256];
        for (x, y) in [(0, 0), (847, 479), (400, 13)] {
            assert!((up.sample(&prob, x, y) - 0.25).abs() < 1e-6);
        }
        let mut q = vec![0u8; 3];
        quantize_probabilities(&[0.0, 1.0, 0.5], &mut q);
        assert_eq!(q, vec![0, 255, 128]);
    }
}
