//! Per-pixel classification of the whole, unfiltered depth image into ground / obstacle /
//! no-depth with the fitted plane.
//!
//! Input: u16 depth, the ray tables, the plane in the camera frame (normal up, `d` = camera height).
//! Output: one label byte per pixel. A pixel is ground when its point lies within
//! `t0 + t1 * z` of the plane (the threshold grows with range because depth noise does).
//!
//! The height of pixel (u, v) is `z * (nx * xn[u] + ny * yn[v] + nz) + d`: one multiply-add per
//! pixel after a per-column table; the row loop is the kernel
//! [`crate::kernels::cloud::CloudKernels::plane_labels_u16`] (AVX2 body, same labels as scalar).

use super::deproject::RayTables;
use super::plane::Plane;
use crate::kernels::cloud::{
    CloudKernels, PlaneLabelParams, LABEL_NO_DEPTH, LABEL_OFF_PLANE, LABEL_ON_PLANE,
};
use crate::kernels::KernelError;

/// Label of a pixel.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Label {
    /// No depth measurement.
    NoDepth = LABEL_NO_DEPTH,
    /// On the floor plane.
    Ground = LABEL_ON_PLANE,
    /// Off the plane (above it, or below it by more than the threshold), or any measured pixel
    /// when no plane was found.
    Obstacle = LABEL_OFF_PLANE,
}

/// Label counts of one image.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LabelCounts {
    /// Ground pixels.
    pub ground: usize,
    /// Obstacle pixels.
    pub obstacle: usize,
    /// Pixels without depth.
    pub no_depth: usize,
}

/// Threshold of the classification.
#[derive(Debug, Clone, Copy)]
pub struct ClassifyParams {
    /// Metres per depth unit.
    pub scale_m: f32,
    /// Threshold at zero range, metres.
    pub threshold_m: f32,
    /// Threshold growth per metre of depth.
    pub threshold_per_m: f32,
}

/// Label every pixel with the kernels `k` (the per-row loop is
/// [`CloudKernels::plane_labels_u16`]). `col_term` is scratch of the image width. With
/// `plane = None` every measured pixel is an obstacle (nothing is known to be drivable).
pub fn classify(
    k: &CloudKernels,
    depth: &[u16],
    rays: &RayTables,
    plane: Option<&Plane>,
    params: ClassifyParams,
    col_term: &mut [f32],
    labels: &mut [u8],
) -> Result<LabelCounts, KernelError> {
    let w = rays.xn.len();
    let Some(p) = plane else {
        let mut counts = LabelCounts::default();
        for (l, &raw) in labels.iter_mut().zip(depth) {
            *l = if raw == 0 {
                Label::NoDepth as u8
            } else {
                Label::Obstacle as u8
            };
            counts.no_depth += (raw == 0) as usize;
        }
        counts.obstacle = depth.len() - counts.no_depth;
        return Ok(counts);
    };
    for (c, &xn) in col_term.iter_mut().zip(&rays.xn) {
        *c = p.normal.x * xn;
    }
    let mut ground = 0usize;
    let mut no_depth = 0usize;
    for ((&yn, drow), lrow) in rays
        .yn
        .iter()
        .zip(depth.chunks_exact(w))
        .zip(labels.chunks_exact_mut(w))
    {
        let lp = PlaneLabelParams {
            scale_m: params.scale_m,
            row_term: p.normal.y * yn + p.normal.z,
            d: p.d,
            threshold_m: params.threshold_m,
            threshold_per_m: params.threshold_per_m,
        };
        let (g, n) = k.plane_labels_u16(drow, &col_term[..w], lp, lrow)?;
        ground += g;
        no_depth += n;
    }
    Ok(LabelCounts {
        ground,
        obstacle: depth.len() - ground - no_depth,
        no_depth,
    })
}

/// [`classify`] and the masked color (every non-ground pixel black) in one pass per row
/// ([`CloudKernels::plane_labels_mask_u16`]). `color` and `masked` are RGB8 of the depth size.
/// Same labels, counts and mask as [`classify`] followed by [`super::mask::mask_color`].
#[allow(clippy::too_many_arguments)]
pub fn classify_masked(
    k: &CloudKernels,
    depth: &[u16],
    color: &[u8],
    rays: &RayTables,
    plane: Option<&Plane>,
    params: ClassifyParams,
    col_term: &mut [f32],
    labels: &mut [u8],
    masked: &mut [u8],
) -> Result<LabelCounts, KernelError> {
    let w = rays.xn.len();
    let n = depth.len();
    if color.len() < 3 * n || masked.len() < 3 * n {
        return Err(KernelError::BufferTooSmall {
            what: "color / masked",
            len: color.len().min(masked.len()),
            needed: 3 * n,
        });
    }
    let Some(p) = plane else {
        // Nothing is ground: the mask is all black.
        masked[..3 * n].fill(0);
        return classify(k, depth, rays, None, params, col_term, labels);
    };
    for (c, &xn) in col_term.iter_mut().zip(&rays.xn) {
        *c = p.normal.x * xn;
    }
    let mut ground = 0usize;
    let mut no_depth = 0usize;
    for ((((&yn, drow), lrow), crow), mrow) in rays
        .yn
        .iter()
        .zip(depth.chunks_exact(w))
        .zip(labels.chunks_exact_mut(w))
        .zip(color.chunks_exact(3 * w))
        .zip(masked.chunks_exact_mut(3 * w))
    {
        let lp = PlaneLabelParams {
            scale_m: params.scale_m,
            row_term: p.normal.y * yn + p.normal.z,
            d: p.d,
            threshold_m: params.threshold_m,
            threshold_per_m: params.threshold_per_m,
        };
        let (g, nd) = k.plane_labels_mask_u16(drow, &col_term[..w], lp, crow, lrow, mrow)?;
        ground += g;
        no_depth += nd;
    }
    Ok(LabelCounts {
        ground,
        obstacle: depth.len() - ground - no_depth,
        no_depth,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ingest::Intrinsics;
    use glam::Vec3;

    #[test]
    fn floor_row_is_ground_box_is_obstacle() {
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 1.5,
            cy: 0.0,
            width: 4,
            height: 2,
        };
        let rays = RayTables::new(&k);
        // Row 1 looks down at yn = 0.01: a floor 0.02 m below would be hit at z = 2 m.
        let plane = Plane {
            normal: Vec3::new(0.0, -1.0, 0.0),
            d: 0.02,
        };
        let depth = [0u16, 1000, 2000, 3000, 2000, 2000, 0, 1000];
        let mut labels;
        let mut col = [0f32; 4];
        let p = ClassifyParams {
            scale_m: 0.001,
            threshold_m: 0.005,
            threshold_per_m: 0.0,
        };
        for isa in crate::kernels::Isa::ALL {
            let Some(k) = crate::kernels::cloud::for_isa(isa) else {
                continue;
            };
            labels = [9u8; 8];
            let c =
                classify(k, &depth, &rays, Some(&plane), p, &mut col, &mut labels).expect("sizes");
            // Row 0 has yn = 0: points at height d = 0.02 > 0.005 above the floor: obstacles.
            assert_eq!(&labels[..4], &[0, 2, 2, 2]);
            // Row 1: z = 2 m is on the floor, z = 1 m is 0.01 m above it.
            assert_eq!(&labels[4..], &[1, 1, 0, 2]);
            assert_eq!((c.ground, c.obstacle, c.no_depth), (2, 4, 2));
            // The fused form: same labels and counts, the color of the ground pixels only.
            let color: Vec<u8> = (1..=24).collect();
            let mut masked = [9u8; 24];
            let mut l2 = [9u8; 8];
            let c2 = classify_masked(
                k,
                &depth,
                &color,
                &rays,
                Some(&plane),
                p,
                &mut col,
                &mut l2,
                &mut masked,
            )
            .expect("sizes");
            assert_eq!((l2, c2), (labels, c));
            let mut want = [0u8; 24];
            want[12..18].copy_from_slice(&color[12..18]);
            assert_eq!(masked, want);
            classify_masked(
                k,
                &depth,
                &color,
                &rays,
                None,
                p,
                &mut col,
                &mut l2,
                &mut masked,
            )
            .expect("sizes");
            assert_eq!(masked, [0u8; 24]);
        }
    }
}
