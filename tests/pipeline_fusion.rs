//! Fusion and the bird's-eye grid against synthetic truth. The texture probability is a perfect
//! stub made from the truth labels (1 on true floor, 0 elsewhere), so what is checked is geometry
//! and bookkeeping, not the network:
//! * classes: every ground-stage ground pixel on a true small object becomes a texture obstacle,
//!   true floor labelled ground becomes drivable, no-depth is unknown;
//! * bird's-eye grid: small objects the depth could not separate land, as occupied cells, within
//!   one cell of where the truth plane puts them; true floor cells are observed (free, or occupied
//!   next to an object) and mostly free; the grid has the obstacle grid's geometry.

#![allow(clippy::needless_range_loop)] // pixel indices address several parallel images

use mosts::cloud::grid::floor_axes;
use mosts::cloud::{GroundConfig, GroundOutput, GroundStage, Label, OccupancyGrid, Plane};
use mosts::ingest::attitude::AttitudeConfig;
use mosts::ingest::synthetic::{SyntheticCamera, SyntheticConfig, Truth, TruthClass};
use mosts::ingest::Frame;
use mosts::pipeline::birdseye::{grid_geometry, BirdsEye};
use mosts::pipeline::fusion::fuse_camera;
use mosts::publish::layout::*;

#[test]
fn classes_and_birdseye_match_truth() {
    let mut small_cells_checked = 0usize;
    let mut small_cells_hit = 0usize;
    let (mut floor_cells, mut floor_observed, mut floor_free) = (0usize, 0usize, 0usize);
    for seed in [2u64, 5, 9] {
        let scfg = SyntheticConfig {
            seed,
            paced: false,
            small_object_count: 24,
            ..SyntheticConfig::default()
        };
        let mut cam = SyntheticCamera::new(&scfg).expect("camera");
        let k = scfg.intrinsics();
        let gcfg = GroundConfig::default();
        let mut stage =
            GroundStage::new(gcfg.clone(), AttitudeConfig::default(), k).expect("stage");
        let mut out = GroundOutput::new(&gcfg, &k);
        let mut be = BirdsEye::new(&k, &gcfg.grid);
        assert_eq!(*be.geometry(), grid_geometry(&out.grid));
        let (mut frame, mut truth) = (Frame::default(), Truth::default());
        let n = (k.width * k.height) as usize;
        let (mut prob, mut classes) = (vec![0f32; n], vec![0u8; n]);
        let mut cells = vec![0i8; be.cells()];
        for i in 0..8 {
            cam.render_into(&mut frame, &mut truth).expect("render");
            stage.process(&frame, &mut out).expect("process");
            if i < 3 {
                continue; // let the attitude filter settle
            }
            for (p, j) in prob.iter_mut().zip(0..n) {
                *p = if truth.class_at(j) == TruthClass::Floor {
                    1.0
                } else {
                    0.0
                };
            }
            fuse_camera(&out.labels, &prob, 0.5, &mut classes);
            for j in 0..n {
                let (l, c, t) = (out.labels[j], classes[j], truth.class_at(j));
                match t {
                    TruthClass::NoDepth => assert_eq!(c, CLASS_UNKNOWN),
                    TruthClass::SmallObject if l == Label::Ground as u8 => {
                        assert_eq!(c, CLASS_TEXTURE_OBSTACLE)
                    }
                    TruthClass::Floor if l == Label::Ground as u8 => assert_eq!(c, CLASS_DRIVABLE),
                    _ if l == Label::Obstacle as u8 => assert_eq!(c, CLASS_GEOMETRIC_OBSTACLE),
                    _ => {}
                }
            }
            let Some(plane) = out.plane else { continue };
            be.project(
                &classes,
                &frame.depth.data,
                frame.depth.scale_m,
                Some(&plane),
                &mut cells,
            );
            // Where the truth plane puts each sampled pixel.
            let truth_plane = Plane {
                normal: truth.floor_normal,
                d: truth.floor_d_m,
            };
            let (fwd, left, _) = floor_axes(&truth_plane);
            let grid = OccupancyGrid::new(&gcfg.grid);
            let stride = gcfg.grid.stride_px as usize;
            let mut texture_hits = vec![0u16; cells.len()];
            let mut floor_seen = vec![false; cells.len()];
            let mut other = vec![false; cells.len()];
            for v in (0..k.height as usize).step_by(stride) {
                for u in (0..k.width as usize).step_by(stride) {
                    let j = v * k.width as usize + u;
                    let raw = frame.depth.data[j];
                    if raw == 0 {
                        continue;
                    }
                    let z = raw as f32 * frame.depth.scale_m;
                    let p = glam::Vec3::new(
                        (u as f32 - k.cx) / k.fx * z,
                        (v as f32 - k.cy) / k.fy * z,
                        z,
                    );
                    let Some(cell) = grid.cell_of(p.dot(fwd), p.dot(left)) else {
                        continue;
                    };
                    match (classes[j], truth.class_at(j)) {
                        (CLASS_TEXTURE_OBSTACLE, TruthClass::SmallObject) => {
                            texture_hits[cell] += 1
                        }
                        (CLASS_DRIVABLE, TruthClass::Floor) => floor_seen[cell] = true,
                        _ => other[cell] = true,
                    }
                }
            }
            let w = grid.width as usize;
            let near = |cell: usize, want: i8| {
                let (r, c) = ((cell / w) as i64, (cell % w) as i64);
                (-1..=1).any(|dr| {
                    (-1..=1).any(|dc| {
                        let (rr, cc) = (r + dr, c + dc);
                        rr >= 0
                            && cc >= 0
                            && (rr as usize) < grid.height as usize
                            && (cc as usize) < w
                            && cells[rr as usize * w + cc as usize] == want
                    })
                })
            };
            for cell in 0..cells.len() {
                if texture_hits[cell] >= 3 {
                    small_cells_checked += 1;
                    small_cells_hit += near(cell, CELL_OCCUPIED) as usize;
                }
                if floor_seen[cell] && !other[cell] && texture_hits[cell] == 0 {
                    floor_cells += 1;
                    floor_observed +=
                        (cells[cell] != CELL_UNKNOWN || near(cell, CELL_FREE)) as usize;
                    floor_free += (cells[cell] == CELL_FREE) as usize;
                }
            }
        }
    }
    println!(
        "small-object cells {small_cells_hit}/{small_cells_checked} occupied within 1 cell; \
         floor cells {floor_observed}/{floor_cells} observed, {floor_free} free"
    );
    assert!(
        small_cells_checked >= 20,
        "too few small-object cells: {small_cells_checked}"
    );
    assert!(
        small_cells_hit as f32 >= 0.95 * small_cells_checked as f32,
        "{small_cells_hit}/{small_cells_checked} small-object cells occupied"
    );
    assert!(floor_cells >= 500, "{floor_cells}");
    assert!(
        floor_observed as f32 >= 0.98 * floor_cells as f32,
        "{floor_observed}/{floor_cells}"
    );
    assert!(
        floor_free as f32 >= 0.9 * floor_cells as f32,
        "{floor_free}/{floor_cells}"
    );
}
