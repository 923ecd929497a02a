//! Scalar references of the ground-plane kernels (the loops the stage used before the AVX2
//! bodies). Arguments are validated by the `CloudKernels` methods.

use super::PlaneLabelParams;

/// Plane labels of one row; returns (on-plane, no-depth) counts.
pub fn plane_labels(
    depth: &[u16],
    col_term: &[f32],
    p: PlaneLabelParams,
    labels: &mut [u8],
) -> (usize, usize) {
    let mut on = 0usize;
    let mut no_depth = 0usize;
    for ((l, &raw), &c) in labels.iter_mut().zip(depth).zip(col_term) {
        let z = raw as f32 * p.scale_m;
        let h = z * (c + p.row_term) + p.d;
        let on_plane = h.abs() < p.threshold_m + p.threshold_per_m * z;
        let valid = raw != 0;
        // Branch-free select: 0 no depth, 1 on the plane, 2 off it.
        let lab = (valid as u8) * (2 - on_plane as u8);
        *l = lab;
        on += (lab == 1) as usize;
        no_depth += (!valid) as usize;
    }
    (on, no_depth)
}

/// RGB8 masking by label.
pub fn mask(color: &[u8], labels: &[u8], keep: u8, out: &mut [u8]) {
    for ((o, c), &l) in out
        .chunks_exact_mut(3)
        .zip(color.chunks_exact(3))
        .zip(labels)
    {
        let m = (l == keep) as u8 * 0xff;
        o[0] = c[0] & m;
        o[1] = c[1] & m;
        o[2] = c[2] & m;
    }
}

/// Weighted sum of u8 rows into f32, `cols` columns.
pub fn rows(src: &[u8], stride: usize, cols: usize, weights: &[f32], out: &mut [f32]) {
    let out = &mut out[..cols];
    out.fill(0.0);
    for (k, &w) in weights.iter().enumerate() {
        let s = &src[k * stride..k * stride + cols];
        for (a, &v) in out.iter_mut().zip(s) {
            *a += w * v as f32;
        }
    }
}

/// One output pixel of the horizontal pass.
#[inline]
pub fn resample_pixel(row: &[f32], src_w: usize, s: usize, w: &[f32]) -> [u8; 3] {
    let (mut r, mut g, mut b) = (0.5f32, 0.5f32, 0.5f32);
    for (k, &wk) in w.iter().enumerate() {
        if s + k >= src_w {
            break;
        }
        let p = &row[(s + k) * 3..(s + k) * 3 + 3];
        r += wk * p[0];
        g += wk * p[1];
        b += wk * p[2];
    }
    [
        r.clamp(0.0, 255.0) as u8,
        g.clamp(0.0, 255.0) as u8,
        b.clamp(0.0, 255.0) as u8,
    ]
}

/// Horizontal pass: RGB f32 row to RGB8 with per-output taps.
pub fn resample(
    row: &[f32],
    src_w: usize,
    start: &[u32],
    weights: &[f32],
    taps: usize,
    out: &mut [u8],
) {
    for (x, o) in out.chunks_exact_mut(3).enumerate().take(start.len()) {
        let w = &weights[x * taps..(x + 1) * taps];
        o.copy_from_slice(&resample_pixel(row, src_w, start[x] as usize, w));
    }
}
