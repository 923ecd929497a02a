//! Kernels of the ground-plane stage: per-pixel plane labelling of a u16 depth row (alone or
//! fused with the RGB8 masking by those labels), RGB8 masking by a label image, the two passes of
//! a separable RGB8 resize (vertical weighted sum of u8 rows into f32, horizontal taps of an f32
//! RGB row into u8), the deprojection of a depth row into levelled points with their voxel keys,
//! and the obstacle-grid cell codes of a depth row.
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

/// Constants of the deprojection of one strided depth row (see
/// [`CloudKernels::deproject_keys_u16`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeprojectRowParams {
    /// Metres per depth unit.
    pub scale_m: f32,
    /// Smallest raw depth kept (inclusive).
    pub lo: u32,
    /// Largest raw depth kept (inclusive, at most 65535).
    pub hi: u32,
    /// First column of `levelled_from_camera` (the factor of the pixel's `xn`).
    pub c0: [f32; 3],
    /// The row's ray term `yn * c1 + c2` (second and third columns of `levelled_from_camera`).
    pub base: [f32; 3],
    /// `1 / voxel size` per axis, 1/metres.
    pub inv_voxel: [f32; 3],
}

/// Outputs of [`CloudKernels::deproject_keys_u16`]: one entry per kept pixel, in pixel order.
#[derive(Debug)]
pub struct DeprojectRowOut<'a> {
    /// Levelled x, metres.
    pub x: &'a mut [f32],
    /// Levelled y, metres.
    pub y: &'a mut [f32],
    /// Levelled z, metres.
    pub z: &'a mut [f32],
    /// Voxel key along x: `floor(x * inv_voxel[0])` (i32::MIN where it does not fit an i32).
    pub ix: &'a mut [i32],
    /// Voxel key along y.
    pub iy: &'a mut [i32],
    /// Voxel key along z.
    pub iz: &'a mut [i32],
    /// Index of the pixel in the strided row.
    pub col: &'a mut [u32],
}

/// Constants of the obstacle-grid codes of one strided row (see [`CloudKernels::grid_codes_u16`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridCodeParams {
    /// Metres per depth unit.
    pub scale_m: f32,
    /// The row's terms of the floor frame's forward, left and up coordinates per metre of depth.
    pub row: [f32; 3],
    /// Grid origin (forward, left), metres.
    pub origin: [f32; 2],
    /// 1 / cell size, 1/metres.
    pub inv_res: f32,
    /// Plane offset `d`, metres.
    pub d: f32,
    /// Lowest obstacle height counted as a hit, metres.
    pub min_height_m: f32,
    /// Highest obstacle height counted as a hit, metres.
    pub max_height_m: f32,
    /// Grid cells along forward (columns).
    pub width: u32,
    /// Grid cells along left (rows).
    pub height: u32,
    /// Added to the cell of a hit (the floor observations use the cell itself).
    pub hit_offset: u32,
    /// The code of a pixel that counts nowhere.
    pub trash: u32,
}

// Internal signatures, identical in scalar.rs and avx2.rs; arguments validated by the methods.
/// (depth, col_term, params, labels) -> (on_plane, no_depth)
type PlaneLabelsFn = unsafe fn(&[u16], &[f32], PlaneLabelParams, &mut [u8]) -> (usize, usize);
/// (color, labels, keep, out)
type MaskFn = unsafe fn(&[u8], &[u8], u8, &mut [u8]);
/// (src, stride, cols, weights, out)
type RowsFn = unsafe fn(&[u8], usize, usize, &[f32], &mut [f32]);
/// (row, src_w, start, weights, taps, out)
type ResampleFn = unsafe fn(&[f32], usize, &[u32], &[f32], usize, &mut [u8]);
/// (depth, col_term, params, color, labels, out) -> (on_plane, no_depth)
type PlaneLabelsMaskFn =
    unsafe fn(&[u16], &[f32], PlaneLabelParams, &[u8], &mut [u8], &mut [u8]) -> (usize, usize);
/// (raw, xn, params, out) -> written
type DeprojectFn = unsafe fn(&[u16], &[f32], DeprojectRowParams, &mut DeprojectRowOut<'_>) -> usize;
/// (raw, labels, tables, params, out)
type GridCodesFn = unsafe fn(&[u16], &[u8], [&[f32]; 3], GridCodeParams, &mut [u32]);

/// A table of ground-plane kernels for one instruction set.
pub struct CloudKernels {
    isa: Isa,
    plane_labels: PlaneLabelsFn,
    mask: MaskFn,
    rows: RowsFn,
    resample: ResampleFn,
    plane_labels_mask: PlaneLabelsMaskFn,
    deproject: DeprojectFn,
    grid_codes: GridCodesFn,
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
    plane_labels_mask: scalar::plane_labels_mask,
    deproject: scalar::deproject_keys,
    grid_codes: scalar::grid_codes,
};

#[cfg(target_arch = "x86_64")]
static AVX2: CloudKernels = CloudKernels {
    isa: Isa::Avx2,
    plane_labels: avx2::plane_labels,
    mask: avx2::mask,
    rows: avx2::rows,
    resample: avx2::resample,
    plane_labels_mask: avx2::plane_labels_mask,
    deproject: avx2::deproject_keys,
    grid_codes: avx2::grid_codes,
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

    /// [`CloudKernels::plane_labels_u16`] and [`CloudKernels::mask_rgb8`] with `keep =`
    /// [`LABEL_ON_PLANE`] in one pass over the row: `labels` gets the labels, `out` the color of
    /// the on-plane pixels (others black). `col_term` and `labels` need `depth.len()` entries,
    /// `color` and `out` `3 * depth.len()` bytes. Returns (on-plane, no-depth) counts.
    pub fn plane_labels_mask_u16(
        &self,
        depth: &[u16],
        col_term: &[f32],
        params: PlaneLabelParams,
        color: &[u8],
        labels: &mut [u8],
        out: &mut [u8],
    ) -> Result<(usize, usize), KernelError> {
        let n = depth.len();
        too_small("col_term", col_term.len(), n)?;
        too_small("labels", labels.len(), n)?;
        too_small("color", color.len(), 3 * n)?;
        too_small("out", out.len(), 3 * n)?;
        // SAFETY: lengths checked above; the bodies touch only the first `n` (3 `n`) entries.
        Ok(unsafe {
            (self.plane_labels_mask)(
                depth,
                &col_term[..n],
                params,
                &color[..3 * n],
                &mut labels[..n],
                &mut out[..3 * n],
            )
        })
    }

    /// Deproject one strided depth row into the levelled frame with voxel keys. For pixel `j`
    /// with raw depth `r` in `lo..=hi`: `z = r * scale_m`, ray `xn[j] * c0 + base` (per axis,
    /// multiply then add), point `z * ray`, keys `floor(point * inv_voxel)` per axis
    /// (`i32::MIN` for values that do not fit an i32, and NaN). Kept pixels are written to the
    /// front of each output slice in pixel order, `col` = `j`. `xn` needs `raw.len()` entries,
    /// every output slice `raw.len()` entries (the SIMD body stores 8 at a time: give it 8 more
    /// and it runs to the end of the row). Returns the number of points written.
    pub fn deproject_keys_u16(
        &self,
        raw: &[u16],
        xn: &[f32],
        params: DeprojectRowParams,
        out: &mut DeprojectRowOut<'_>,
    ) -> Result<usize, KernelError> {
        let n = raw.len();
        too_small("xn", xn.len(), n)?;
        for (what, len) in [
            ("x", out.x.len()),
            ("y", out.y.len()),
            ("z", out.z.len()),
            ("ix", out.ix.len()),
            ("iy", out.iy.len()),
            ("iz", out.iz.len()),
            ("col", out.col.len()),
        ] {
            too_small(what, len, n)?;
        }
        let params = DeprojectRowParams {
            hi: params.hi.min(u16::MAX as u32),
            ..params
        };
        // SAFETY: lengths checked above; the bodies bound every store by the output lengths.
        Ok(unsafe { (self.deproject)(raw, &xn[..n], params, out) })
    }

    /// Obstacle-grid codes of one strided row. For pixel `j` with a label other than
    /// [`LABEL_NO_DEPTH`]: `z = raw[j] * scale_m`, cell column `floor((z * (tab[0][j] + row[0])
    /// - origin[0]) * inv_res)`, cell row likewise with `tab[1]`, `row[1]`, `origin[1]`; inside the
    /// grid, an on-plane pixel's code is its cell `row * width + column`, an off-plane pixel's is
    /// `hit_offset + cell` when its height `z * (tab[2][j] + row[2]) + d` lies in
    /// `[min_height_m, max_height_m]`. Every other pixel (no depth, outside the grid, NaN, an
    /// obstacle out of the height band) gets `trash`. Cell arithmetic wraps in i32/u32 (callers
    /// keep `width * height + hit_offset` below 2^31). `labels`, each table and `out` need
    /// `raw.len()` entries.
    pub fn grid_codes_u16(
        &self,
        raw: &[u16],
        labels: &[u8],
        tab: [&[f32]; 3],
        params: GridCodeParams,
        out: &mut [u32],
    ) -> Result<(), KernelError> {
        let n = raw.len();
        too_small("labels", labels.len(), n)?;
        too_small("tab[0]", tab[0].len(), n)?;
        too_small("tab[1]", tab[1].len(), n)?;
        too_small("tab[2]", tab[2].len(), n)?;
        too_small("out", out.len(), n)?;
        let tab = [&tab[0][..n], &tab[1][..n], &tab[2][..n]];
        // Above i32::MAX the scalar and SIMD range tests would disagree; no grid is that big.
        let params = GridCodeParams {
            width: params.width.min(i32::MAX as u32),
            height: params.height.min(i32::MAX as u32),
            ..params
        };
        // SAFETY: lengths checked above.
        unsafe { (self.grid_codes)(raw, &labels[..n], tab, params, &mut out[..n]) };
        Ok(())
    }
}
