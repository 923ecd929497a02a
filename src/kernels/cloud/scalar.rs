//! Scalar references of the ground-plane kernels (the loops the stage used before the AVX2
//! bodies). Arguments are validated by the `CloudKernels` methods.

use super::{DeprojectRowOut, DeprojectRowParams, GridCodeParams, PlaneLabelParams};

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

/// Plane labels of one row and the RGB8 mask by those labels (on-plane pixels kept) in one
/// pass; returns (on-plane, no-depth) counts.
pub fn plane_labels_mask(
    depth: &[u16],
    col_term: &[f32],
    p: PlaneLabelParams,
    color: &[u8],
    labels: &mut [u8],
    out: &mut [u8],
) -> (usize, usize) {
    let counts = plane_labels(depth, col_term, p, labels);
    mask(color, labels, super::LABEL_ON_PLANE, out);
    counts
}

/// `floor(t)` as i32 where it fits (`-2^31 <= t < 2^31`), else (and for NaN) `i32::MIN`.
#[inline(always)]
pub fn floor_key(t: f32) -> i32 {
    if (-2_147_483_648.0..2_147_483_648.0).contains(&t) {
        let i = t as i32;
        i - (t < i as f32) as i32
    } else {
        i32::MIN
    }
}

/// Deprojection of one (already strided) depth row with voxel keys; returns the points written.
pub fn deproject_keys(
    raw: &[u16],
    xn: &[f32],
    p: DeprojectRowParams,
    out: &mut DeprojectRowOut<'_>,
) -> usize {
    let mut n = 0;
    for (j, (&r, &x)) in raw.iter().zip(xn).enumerate() {
        let r = r as u32;
        if r < p.lo || r > p.hi {
            continue;
        }
        let z = r as f32 * p.scale_m;
        let ray = [
            x * p.c0[0] + p.base[0],
            x * p.c0[1] + p.base[1],
            x * p.c0[2] + p.base[2],
        ];
        let q = [z * ray[0], z * ray[1], z * ray[2]];
        out.x[n] = q[0];
        out.y[n] = q[1];
        out.z[n] = q[2];
        out.ix[n] = floor_key(q[0] * p.inv_voxel[0]);
        out.iy[n] = floor_key(q[1] * p.inv_voxel[1]);
        out.iz[n] = floor_key(q[2] * p.inv_voxel[2]);
        out.col[n] = j as u32;
        n += 1;
    }
    n
}

/// Grid codes of one (already strided) row: see `CloudKernels::grid_codes_u16`.
pub fn grid_codes(
    raw: &[u16],
    labels: &[u8],
    tab: [&[f32]; 3],
    p: GridCodeParams,
    out: &mut [u32],
) {
    for (j, ((&r, &lab), o)) in raw.iter().zip(labels).zip(out.iter_mut()).enumerate() {
        *o = p.trash;
        if lab == super::LABEL_NO_DEPTH {
            continue;
        }
        let z = r as f32 * p.scale_m;
        let c = floor_key((z * (tab[0][j] + p.row[0]) - p.origin[0]) * p.inv_res);
        let rr = floor_key((z * (tab[1][j] + p.row[1]) - p.origin[1]) * p.inv_res);
        // `floor_key` gives i32::MIN for NaN and out-of-range values: outside as well.
        if c < 0 || rr < 0 || c >= p.width as i32 || rr >= p.height as i32 {
            continue;
        }
        let cell = rr.wrapping_mul(p.width as i32).wrapping_add(c) as u32;
        if lab == super::LABEL_ON_PLANE {
            *o = cell;
        } else {
            let h = z * (tab[2][j] + p.row[2]) + p.d;
            if h >= p.min_height_m && h <= p.max_height_m {
                *o = p.hit_offset.wrapping_add(cell);
            }
        }
    }
}
