//! Radius outlier removal on voxel centroids by a voxel-hash neighbour count.
//!
//! A voxel survives when at least `min_neighbors` other voxel centroids lie within `radius_m`. The
//! search visits every voxel cell that can hold a point within the radius (nearest cells first,
//! stopping at `min_neighbors`), so it is exact for the radius. It removes isolated returns (reflections, flying pixels at depth edges) and
//! thins vertical structures further: a wall voxel has neighbours along the wall only, a floor
//! voxel all around.

use glam::Vec3;

use super::deproject::Points;

/// Most voxels searched in each direction (a radius of more than 8 voxels is cut to 8).
const MAX_REACH: i32 = 8;

/// Slack for centroids that rounding puts a hair outside their voxel, metres (1 mm: far above
/// f32 rounding at room scale, far below a voxel).
const FACE_MARGIN_M: f32 = 1e-3;

/// Offset columns searched with early exit before the branch-free pass over the rest (the own
/// column and its four edge neighbours).
const FIRST_COLUMNS: usize = 5;
use super::voxel::{layer_range_mask, VoxelGrid};

/// Neighbour-count parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutlierParams {
    /// Neighbour radius, metres.
    pub radius_m: f32,
    /// Minimum neighbours to survive.
    pub min_neighbors: u32,
    /// Voxel size (x, y, z), metres.
    pub voxel_m: [f32; 3],
}

/// The radius outlier filter with its neighbour column offsets (sorted nearest first, so a dense
/// floor voxel reaches `min_neighbors` after a couple of columns and stops).
#[derive(Debug, Clone)]
pub struct OutlierFilter {
    params: OutlierParams,
    /// Horizontal (dx, dz) column offsets, the own column first.
    offsets: Vec<[i32; 2]>,
    /// Layers within reach vertically.
    reach_y: i32,
    /// Columns within reach along x and z.
    reach_xz: [i32; 2],
    /// `offsets` as steps in the column table of the last grid (`dz * columns + dx`).
    flat: Vec<isize>,
    /// Per voxel: a neighbour already found it (the relation is symmetric), one frame's worth.
    found: Vec<bool>,
}

impl OutlierFilter {
    /// Precompute the column offsets within reach of the radius; room for `max_voxels` voxels
    /// per frame without allocating (more are still handled, allocating once).
    pub fn with_capacity(params: OutlierParams, max_voxels: usize) -> Self {
        let mut f = Self::new(params);
        f.found.reserve(max_voxels);
        f
    }

    /// Precompute the column offsets within reach of the radius.
    pub fn new(params: OutlierParams) -> Self {
        let reach = |s: f32| (params.radius_m / s).ceil().clamp(0.0, MAX_REACH as f32) as i32;
        let (rx, rz) = (reach(params.voxel_m[0]), reach(params.voxel_m[2]));
        let v = params.voxel_m;
        // Squared distance from a cell to the nearest point of a cell at this offset.
        let gap = |o: &[i32; 2]| {
            let d = |a: i32, s: f32| ((a.abs() - 1).max(0) as f32 * s).powi(2);
            d(o[0], v[0]) + d(o[1], v[2])
        };
        let mut offsets = Vec::new();
        for dz in -rz..=rz {
            for dx in -rx..=rx {
                offsets.push([dx, dz]);
            }
        }
        let r2 = params.radius_m * params.radius_m;
        offsets.retain(|o| gap(o) <= r2);
        offsets.sort_by(|a, b| {
            gap(a)
                .total_cmp(&gap(b))
                .then((a[0].abs() + a[1].abs()).cmp(&(b[0].abs() + b[1].abs())))
        });
        let n_offsets = offsets.len();
        Self {
            params,
            offsets,
            reach_y: reach(params.voxel_m[1]),
            reach_xz: [rx, rz],
            flat: Vec::with_capacity(n_offsets),
            found: Vec::new(),
        }
    }

    /// Write the centroids of the surviving voxels of `grid` into `out`.
    pub fn run(&mut self, grid: &VoxelGrid, out: &mut Points) {
        self.run_below(grid, f32::NEG_INFINITY, out);
    }

    /// Like [`OutlierFilter::run`] for the voxels whose centroid has levelled `y >= min_y` only
    /// (at or below a height cut; y points down); the others are neither tested nor written.
    ///
    /// Two shortcuts, both exact: a column is walked only when its layer mask
    /// ([`VoxelGrid::column_layers`]) has a voxel within vertical reach; and a voxel that an
    /// earlier voxel found as its neighbour is known to have one (the relation is symmetric:
    /// same radius, mirrored offsets, same squared distance), so with `min_neighbors == 1` it
    /// survives without a search.
    pub fn run_below(&mut self, grid: &VoxelGrid, min_y: f32, out: &mut Points) {
        let c = &grid.centroids;
        self.run_where(grid, |v| c.y[v] >= min_y, out);
    }

    /// Like [`OutlierFilter::run`] for the voxels `v` with `keep(v)` only; the others are neither
    /// tested nor written (they still count as neighbours). The test is the same whatever frame
    /// `keep` was decided in: a radius count does not change under rotation, so the ground stage's
    /// re-levelling picks its candidates by heights in the new frame from this grid.
    pub fn run_where(&mut self, grid: &VoxelGrid, keep: impl Fn(usize) -> bool, out: &mut Points) {
        out.clear();
        let c = &grid.centroids;
        let need = self.params.min_neighbors;
        if need == 0 {
            for v in 0..grid.len() {
                if keep(v) {
                    out.push(c.get(v));
                }
            }
            return;
        }
        let mark = need == 1;
        self.found.clear();
        if mark {
            self.found.resize(grid.len(), false);
        }
        let r2 = self.params.radius_m * self.params.radius_m;
        let reach = self.reach_y;
        let (rx, rz) = (self.reach_xz[0], self.reach_xz[1]);
        let [sx, _, sz] = self.params.voxel_m;
        let cols = grid.columns();
        self.flat.clear();
        self.flat
            .extend(self.offsets.iter().map(|o| (o[1] * cols + o[0]) as isize));
        let table = grid.table();
        let nodes = &grid.nodes;
        for (v, nv) in nodes.iter().enumerate() {
            if !keep(v) {
                continue;
            }
            let p = nv.pos;
            if mark && self.found[v] {
                out.push(Vec3::from_array(p));
                continue;
            }
            if mark {
                // Voxels made one after the other mostly come from neighbouring pixels: test
                // those two first (sequential reads, no column walk). Exact: a neighbour found
                // here is one the search below would find (same distance test).
                let near = |w: usize| {
                    let q = &nodes[w].pos;
                    let (ex, ey, ez) = (q[0] - p[0], q[1] - p[1], q[2] - p[2]);
                    ex * ex + ey * ey + ez * ez <= r2
                };
                if v + 1 < nodes.len() && near(v + 1) {
                    self.found[v + 1] = true;
                    out.push(Vec3::from_array(p));
                    continue;
                }
                if v > 0 && near(v - 1) {
                    out.push(Vec3::from_array(p));
                    continue;
                }
            }
            let (ix, iy, iz) = (grid.ix[v], nv.iy, grid.iz[v]);
            let want = layer_range_mask(iy - reach, iy + reach);
            // Squared distance from `p` to the nearest point of column ix + dx (and iz + dz),
            // less a margin for the rounding of centroids near a voxel face: a column whose bound
            // exceeds the radius holds no neighbour.
            let mut gx = [0f32; 2 * MAX_REACH as usize + 1];
            let mut gz = gx;
            let gap = |d: i32, i: i32, s: f32, q: f32| -> f32 {
                let g = match d.cmp(&0) {
                    std::cmp::Ordering::Equal => 0.0,
                    std::cmp::Ordering::Greater => (i + d) as f32 * s - q,
                    std::cmp::Ordering::Less => q - (i + d + 1) as f32 * s,
                };
                let g = (g - FACE_MARGIN_M).max(0.0);
                g * g
            };
            // Filled only when needed: most voxels stop in their first columns.
            let fill = |gx: &mut [f32], gz: &mut [f32]| {
                for d in -rx..=rx {
                    gx[(d + rx) as usize] = gap(d, ix, sx, p[0]);
                }
                for d in -rz..=rz {
                    gz[(d + rz) as usize] = gap(d, iz, sz, p[2]);
                }
            };
            // Away from the table's edge every offset column exists: index by flat offsets.
            let base = grid.column(ix, iz);
            let inside = base.is_some()
                && grid.column(ix - rx, iz - rz).is_some()
                && grid.column(ix + rx, iz + rz).is_some();
            let base = base.unwrap_or(0) as isize;
            // Points in the same voxel as `p` do not count: they are one centroid.
            let mut n = 0u32;
            // Visit one column: count its voxels within the radius; true once `need` is reached.
            let visit = |head: u32, n: &mut u32, found: &mut [bool]| -> bool {
                let mut w = head;
                while w != u32::MAX {
                    let q = &nodes[w as usize];
                    let dy = q.iy - iy;
                    if dy < -reach {
                        break; // sorted by descending layer: the rest is higher up
                    }
                    if w as usize != v && dy <= reach {
                        // The order of glam's `(a - b).length_squared()`.
                        let (ex, ey, ez) = (q.pos[0] - p[0], q.pos[1] - p[1], q.pos[2] - p[2]);
                        if ex * ex + ey * ey + ez * ez <= r2 {
                            *n += 1;
                            if mark {
                                found[w as usize] = true;
                            }
                            if *n >= need {
                                return true;
                            }
                        }
                    }
                    w = q.next;
                }
                false
            };
            if inside && self.offsets.len() <= 32 {
                // Branch-free pre-pass: one bit per offset column that is near enough and holds
                // a voxel in the wanted layers, then visit the set bits nearest first (the same
                // order as the plain loop below, without a mispredicted branch per column).
                // Dense voxels (most of the floor) find a neighbour in the first few columns:
                // those go through the plain branchy loop first.
                let first = self.offsets.len().min(FIRST_COLUMNS);
                let mut done = false;
                for &f in &self.flat[..first] {
                    let entry = table[(base + f) as usize];
                    if entry[1] & want != 0 && visit(entry[0], &mut n, &mut self.found) {
                        done = true;
                        break;
                    }
                }
                let mut todo = 0u32;
                if !done {
                    fill(&mut gx, &mut gz);
                    for (j, (o, &f)) in self.offsets.iter().zip(&self.flat).enumerate().skip(first)
                    {
                        let near = gx[(o[0] + rx) as usize] + gz[(o[1] + rz) as usize] <= r2;
                        let has = table[(base + f) as usize][1] & want != 0;
                        todo |= ((near & has) as u32) << j;
                    }
                }
                while todo != 0 {
                    let j = todo.trailing_zeros() as usize;
                    todo &= todo - 1;
                    let head = table[(base + self.flat[j]) as usize][0];
                    if visit(head, &mut n, &mut self.found) {
                        break;
                    }
                }
            } else {
                fill(&mut gx, &mut gz);
                for o in &self.offsets {
                    if gx[(o[0] + rx) as usize] + gz[(o[1] + rz) as usize] > r2 {
                        continue;
                    }
                    let Some(ci) = grid.column(ix + o[0], iz + o[1]) else {
                        continue;
                    };
                    let entry = table[ci];
                    if entry[1] & want != 0 && visit(entry[0], &mut n, &mut self.found) {
                        break;
                    }
                }
            }
            if n >= need {
                out.push(Vec3::from_array(p));
            }
        }
    }
}

/// One-shot form of [`OutlierFilter::run`] (allocates the offsets; tests and tools).
pub fn remove_outliers(grid: &VoxelGrid, params: OutlierParams, out: &mut Points) {
    OutlierFilter::new(params).run(grid, out);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isolated_voxel_removed_floor_kept() {
        let size = Vec3::new(0.03, 0.2, 0.03);
        let mut pts = Points::with_capacity(1000);
        for i in 0..10 {
            for j in 0..10 {
                pts.push(Vec3::new(
                    i as f32 * 0.03 + 0.015,
                    1.0,
                    1.0 + j as f32 * 0.03 + 0.015,
                ));
            }
        }
        pts.push(Vec3::new(2.0, 0.0, 3.0)); // a lone reflection
        let mut g = VoxelGrid::new(1000, size, 5.0, 1);
        g.build(&pts);
        let mut out = Points::with_capacity(1000);
        let params = OutlierParams {
            radius_m: 0.05,
            min_neighbors: 3,
            voxel_m: [0.03, 0.2, 0.03],
        };
        remove_outliers(&g, params, &mut out);
        assert_eq!(out.len(), 100);
        assert!(out.y.iter().all(|&y| (y - 1.0).abs() < 1e-6));
    }

    #[test]
    fn matches_brute_force_radius_count() {
        let mut rng = crate::util::rng::Rng::new(11);
        let voxel_m = [0.03, 0.2, 0.03];
        let size = Vec3::from_array(voxel_m);
        let mut pts = Points::with_capacity(4000);
        for _ in 0..4000 {
            // A dense patch, a sparse far field and a few vertical structures.
            let p = match rng.below(3) {
                0 => Vec3::new(
                    rng.range_f32(-0.5, 0.5),
                    1.0 + 0.01 * rng.normal(),
                    rng.range_f32(1.0, 2.0),
                ),
                1 => Vec3::new(
                    rng.range_f32(-3.0, 3.0),
                    rng.range_f32(-1.0, 1.5),
                    rng.range_f32(0.5, 5.0),
                ),
                _ => Vec3::new(
                    rng.range_f32(-0.1, 0.1),
                    rng.range_f32(-1.0, 1.0),
                    3.0 + 0.02 * rng.normal(),
                ),
            };
            pts.push(p);
        }
        let mut g = VoxelGrid::new(4000, size, 6.0, 1);
        g.build(&pts);
        let c = &g.centroids;
        for need in [1u32, 2, 4] {
            for radius_m in [0.05f32, 0.08] {
                let params = OutlierParams {
                    radius_m,
                    min_neighbors: need,
                    voxel_m,
                };
                let mut f = OutlierFilter::with_capacity(params, 4000);
                for min_y in [f32::NEG_INFINITY, 0.5] {
                    let mut out = Points::with_capacity(4000);
                    f.run_below(&g, min_y, &mut out);
                    let mut want = Vec::new();
                    for v in 0..g.len() {
                        if c.y[v] < min_y {
                            continue;
                        }
                        let p = c.get(v);
                        let n = (0..g.len())
                            .filter(|&w| {
                                w != v && (c.get(w) - p).length_squared() <= radius_m * radius_m
                            })
                            .count();
                        if n >= need as usize {
                            want.push(p);
                        }
                    }
                    let got: Vec<Vec3> = (0..out.len()).map(|i| out.get(i)).collect();
                    assert_eq!(got, want, "need {need} radius {radius_m} cut {min_y}");
                }
            }
        }
    }
}
