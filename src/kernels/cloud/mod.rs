//! Kernels of the ground-plane stage: per-pixel plane labelling of a u16 depth row, RGB8
//! masking by a label image, and the two passes of a separable RGB8 resize (vertical weighted
//! sum of u8 rows into f32, horizontal taps of an f32 RGB row into u8).
//!
//! Same layout as the network kernels: a scalar reference of each op (`scalar.rs`), AVX2 bodies
//! that do full vector blocks and hand the tail to the scalar code, one table of function
//! pointers per instruction set. [`best()`] follows the network kernels' choice
//! ([`super::best()`], so `MOSTS_KERNELS=scalar` forces the scalar path here too); [`for_isa`]
//! gives a named set for tests and benches. AVX-512 CPUs run the AVX2 bodies (these ops are
//! memory-bound at 256 bits; there is no AVX-512 body).
//!
//! # Numerics
//! Every SIMD body gives the same bits as the scalar reference: labels and counts are integers,
//! and the f32 sums use separate multiplies and adds (no FMA) in the scalar order.
//!
//! Every method checks its slice lengths and returns [`KernelError`] instead of panicking;
//! none allocates.

#[cfg(target_arch = "x86_64")]
mod avx2;
mod scalar;
#[cfg(test)]
mod tests;

use super::{Isa, KernelError};

/// Constants of the plane labelling of one depth row (see [`CloudKernels::plane_labels_u16`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneLabelParams {
    /// Metres per depth unit.
    pub scale_m: f32,
    /// The row's term of the plane height per metre of depth (`ny * yn[v] + nz`).
    pub row_term: f32,
    /// Plane offset `d`, metres (the camera's height above the plane).
    pub d: f32,
    /// On-plane threshold at zero range, metres.
    pub threshold_m: f32,
    /// Threshold growth per metre of depth.
    pub threshold_per_m: f32,
}

/// Label of a pixel without depth (`raw == 0`).
pub const LABEL_NO_DEPTH: u8 = 0;
/// Label of a pixel on the plane.
pub const LABEL_ON_PLANE: u8 = 1;
/// Label of a pixel off the plane.
pub const LABEL_OFF_PLANE: u8 = 2;

// Internal signatures, identical in scalar.rs and avx2.rs; arguments validated by the methods.
/// (depth, col_term, params, labels) -> (on_plane, no_depth)
type PlaneLabelsFn = unsafe fn(&[u16], &[f32], PlaneLabelParams, &mut [u8]) -> (usize, usize);
/// (color, labels, keep, out)
type MaskFn = unsafe fn(&[u8], &[u8], u8, &mut [u8]);
/// (src, stride, cols, weights, out)
type RowsFn = unsafe fn(&[u8], usize, usize, &[f32], &mut [f32]);
/// (row, src_w, start, weights, taps, out)
type ResampleFn = unsafe fn(&[f32], usize, &[u32], &[f32], usize, &mut [u8]);

/// A table of ground-plane kernels for one instruction set.
pub struct CloudKernels {
    isa: Isa,
    plane_labels: PlaneLabelsFn,
    mask: MaskFn,
    rows: RowsFn,
    resample: ResampleFn,
}

impl std::fmt::Debug for CloudKernels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CloudKernels")
            .field("isa", &self.isa)
            .finish()
    }
}

static SCALAR: CloudKernels = CloudKernels {
    isa: Isa::Scalar,
    plane_labels: scalar::plane_labels,
    mask: scalar::mask,
    rows: scalar::rows,
    resample: scalar::resample,
};

#[cfg(target_arch = "x86_64")]
static AVX2: CloudKernels = CloudKernels {
    isa: Isa::Avx2,
    plane_labels: avx2::plane_labels,
    mask: avx2::mask,
    rows: avx2::rows,
    resample: avx2::resample,
};

/// The table of `isa` (AVX-512 gives the AVX2 table), or `None` if this CPU cannot run it.
pub fn for_isa(isa: Isa) -> Option<&'static CloudKernels> {
    if !isa.is_available() {
        return None;
    }
    match isa {
        Isa::Scalar => Some(&SCALAR),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 => Some(&AVX2),
        #[cfg(not(target_arch = "x86_64"))]
        _ => None,
    }
}

/// The process-wide table: the instruction set [`super::best()`] chose (probed and logged once).
pub fn best() -> &'static CloudKernels {
    for_isa(super::best().isa()).unwrap_or(&SCALAR)
}

fn too_small(what: &'static str, len: usize, needed: usize) -> Result<(), KernelError> {
    if len < needed {
        return Err(KernelError::BufferTooSmall { what, len, needed });
    }
    Ok(())
}

impl CloudKernels {
    /// The instruction set of this table.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Label one row of depth against a plane. For pixel `i` with raw depth `r`:
    /// `z = r * scale_m`, height `h = z * (col_term[i] + row_term) + d`; the label is
    /// [`LABEL_NO_DEPTH`] when `r == 0`, else [`LABEL_ON_PLANE`] when
    /// `|h| < threshold_m + threshold_per_m * z`, else [`LABEL_OFF_PLANE`].
    /// `labels` and `col_term` need `depth.len()` entries. Returns (on-plane, no-depth) counts.
    pub fn plane_labels_u16(
        &self,
        depth: &[u16],
        col_term: &[f32],
        params: PlaneLabelParams,
        labels: &mut [u8],
    ) -> Result<(usize, usize), KernelError> {
        let n = depth.len();
        too_small("col_term", col_term.len(), n)?;
        too_small("labels", labels.len(), n)?;
        // SAFETY: lengths checked above; the bodies read/write only the first `n` entries.
        Ok(unsafe { (self.plane_labels)(depth, &col_term[..n], params, &mut labels[..n]) })
    }

    /// RGB8 masking: pixel `i` of `out` is pixel `i` of `color` where `labels[i] == keep`, else
    /// black. One pixel per label; `color` and `out` need `3 * labels.len()` bytes.
    pub fn mask_rgb8(
        &self,
        color: &[u8],
        labels: &[u8],
        keep: u8,
        out: &mut [u8],
    ) -> Result<(), KernelError> {
        let n = labels.len();
        too_small("color", color.len(), 3 * n)?;
        too_small("out", out.len(), 3 * n)?;
        // SAFETY: lengths checked above.
        unsafe { (self.mask)(&color[..3 * n], labels, keep, &mut out[..3 * n]) };
        Ok(())
    }

    /// Vertical pass of a separable resize: `out[i] = sum_k weights[k] * src[k * stride + i]`
    /// for `i < cols`, summed in order of `k` from `0.0`. `src` starts at the first row.
    pub fn weighted_rows_u8_f32(
        &self,
        src: &[u8],
        stride: usize,
        cols: usize,
        weights: &[f32],
        out: &mut [f32],
    ) -> Result<(), KernelError> {
        if stride < cols {
            return Err(KernelError::StrideTooSmall {
                what: "src",
                ld: stride,
                width: cols,
            });
        }
        if !weights.is_empty() {
            too_small("src", src.len(), (weights.len() - 1) * stride + cols)?;
        }
        too_small("out", out.len(), cols)?;
        // SAFETY: lengths and stride checked above.
        unsafe { (self.rows)(src, stride, cols, weights, &mut out[..cols]) };
        Ok(())
    }

    /// Horizontal pass of a separable resize on an RGB row of `src_w` f32 pixels: output pixel
    /// `x < start.len()` is `0.5 + sum_k weights[x * taps + k] * row[start[x] + k]` per channel
    /// (taps in order, those past the row skipped), clamped to `[0, 255]` and truncated to u8.
    /// Weights must be finite. `out` needs `3 * start.len()` bytes.
    pub fn resample_rgb_f32_u8(
        &self,
        row: &[f32],
        src_w: usize,
        start: &[u32],
        weights: &[f32],
        taps: usize,
        out: &mut [u8],
    ) -> Result<(), KernelError> {
        let n = start.len();
        too_small("row", row.len(), 3 * src_w)?;
        too_small("weights", weights.len(), n * taps)?;
        too_small("out", out.len(), 3 * n)?;
        // SAFETY: lengths checked above; the bodies bound every read by `src_w` and `row.len()`.
        unsafe { (self.resample)(row, src_w, start, weights, taps, &mut out[..3 * n]) };
        Ok(())
    }
}
