//! Every SIMD body of the ground-plane kernels against the scalar reference, bit for bit
//! (proptest over lengths that hit the vector bodies and the tails, fixed seeds).

use proptest::prelude::*;

use super::super::tests::config;
use super::*;

/// Deterministic bytes (splitmix64).
fn bytes(seed: u64, n: usize) -> Vec<u8> {
    let mut s = seed ^ 0x9E37_79B9_7F4A_7C15;
    (0..n)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            (z ^ (z >> 31)) as u8
        })
        .collect()
}

fn simd_sets() -> Vec<&'static CloudKernels> {
    [Isa::Avx2, Isa::Avx512]
        .iter()
        .filter_map(|&i| for_isa(i))
        .collect()
}

#[test]
fn scalar_labels_by_hand() {
    let k = for_isa(Isa::Scalar).expect("scalar");
    // Plane 1 m below a level camera looking along z: height = -z * yn-ish term + d.
    let p = PlaneLabelParams {
        scale_m: 0.001,
        row_term: -0.5,
        d: 1.0,
        threshold_m: 0.05,
        threshold_per_m: 0.0,
    };
    let depth = [0u16, 2000, 1000, 2100, 3000];
    let col = [0.0f32; 5];
    let mut labels = [9u8; 5];
    let (on, nd) = k
        .plane_labels_u16(&depth, &col, p, &mut labels)
        .expect("sizes");
    assert_eq!(labels, [0, 1, 2, 2, 2]);
    assert_eq!((on, nd), (1, 1));
    assert!(k
        .plane_labels_u16(&depth, &col[..4], p, &mut labels)
        .is_err());
}

proptest! {
    #![proptest_config(config(64))]

    #[test]
    fn plane_labels_match_scalar(n in 0usize..200, seed in 0u64..1000, rt in -1.0f32..1.0,
                                 d in 0.0f32..2.0, t0 in 0.0f32..0.1, t1 in 0.0f32..0.02) {
        let raw = bytes(seed, 2 * n);
        // Depths up to ~6.5 m with about one in eight missing.
        let depth: Vec<u16> = raw
            .chunks_exact(2)
            .map(|c| if c[0] < 32 { 0 } else { u16::from_le_bytes([c[0], c[1] & 0x1f]) })
            .collect();
        let col: Vec<f32> = bytes(seed + 1, n).iter().map(|&b| b as f32 / 128.0 - 1.0).collect();
        let p = PlaneLabelParams { scale_m: 0.001, row_term: rt, d, threshold_m: t0,
                                   threshold_per_m: t1 };
        let s = for_isa(Isa::Scalar).expect("scalar");
        let mut want = vec![7u8; n];
        let wc = s.plane_labels_u16(&depth, &col, p, &mut want).expect("sizes");
        for k in simd_sets() {
            let mut got = vec![7u8; n];
            let gc = k.plane_labels_u16(&depth, &col, p, &mut got).expect("sizes");
            prop_assert_eq!(&got, &want, "{}", k.isa());
            prop_assert_eq!(gc, wc);
        }
    }

    #[test]
    fn mask_matches_scalar(n in 0usize..200, seed in 0u64..1000) {
        let labels: Vec<u8> = bytes(seed, n).iter().map(|&b| b % 3).collect();
        let color = bytes(seed + 7, 3 * n);
        let s = for_isa(Isa::Scalar).expect("scalar");
        let mut want = vec![5u8; 3 * n];
        s.mask_rgb8(&color, &labels, 1, &mut want).expect("sizes");
        for k in simd_sets() {
            let mut got = vec![5u8; 3 * n];
            k.mask_rgb8(&color, &labels, 1, &mut got).expect("sizes");
            prop_assert_eq!(&got, &want, "{}", k.isa());
        }
    }

    #[test]
    fn weighted_rows_match_scalar(cols in 0usize..120, pad in 0usize..20, taps in 0usize..6,
                                  seed in 0u64..1000) {
        let stride = cols + pad;
        let src = bytes(seed, taps * stride + 3);
        let w: Vec<f32> = bytes(seed + 3, taps).iter().map(|&b| b as f32 / 300.0).collect();
        let s = for_isa(Isa::Scalar).expect("scalar");
        let mut want = vec![9.0f32; cols + 2];
        s.weighted_rows_u8_f32(&src, stride, cols, &w, &mut want).expect("sizes");
        for k in simd_sets() {
            let mut got = vec![9.0f32; cols + 2];
            k.weighted_rows_u8_f32(&src, stride, cols, &w, &mut got).expect("sizes");
            let (g, e): (Vec<u32>, Vec<u32>) =
                got.iter().zip(&want).map(|(a, b)| (a.to_bits(), b.to_bits())).unzip();
            prop_assert_eq!(g, e, "{}", k.isa());
        }
    }

    #[test]
    fn resample_matches_scalar(src_w in 1usize..80, dst_w in 1usize..40, taps in 1usize..6,
                               extra in 0usize..4, seed in 0u64..1000) {
        let row: Vec<f32> = bytes(seed, 3 * src_w + extra).iter().map(|&b| b as f32 * 1.01).collect();
        let starts: Vec<u32> = bytes(seed + 1, dst_w).iter()
            .map(|&b| (b as usize % (src_w + 2)) as u32).collect();
        let w: Vec<f32> = bytes(seed + 2, dst_w * taps).iter()
            .map(|&b| b as f32 / (255.0 * taps as f32)).collect();
        let s = for_isa(Isa::Scalar).expect("scalar");
        let mut want = vec![1u8; 3 * dst_w];
        s.resample_rgb_f32_u8(&row, src_w, &starts, &w, taps, &mut want).expect("sizes");
        for k in simd_sets() {
            let mut got = vec![1u8; 3 * dst_w];
            k.resample_rgb_f32_u8(&row, src_w, &starts, &w, taps, &mut got).expect("sizes");
            prop_assert_eq!(&got, &want, "{}", k.isa());
        }
    }

    #[test]
    fn plane_labels_mask_matches_scalar(n in 0usize..200, seed in 0u64..1000, rt in -1.0f32..1.0,
                                        d in 0.0f32..2.0, t0 in 0.0f32..0.1) {
        let depth = depths(seed, n);
        let col: Vec<f32> = bytes(seed + 1, n).iter().map(|&b| b as f32 / 128.0 - 1.0).collect();
        let color = bytes(seed + 2, 3 * n);
        let p = PlaneLabelParams { scale_m: 0.001, row_term: rt, d, threshold_m: t0,
                                   threshold_per_m: 0.0025 };
        let s = for_isa(Isa::Scalar).expect("scalar");
        // The fused scalar kernel equals the two separate ones.
        let mut want_l = vec![7u8; n];
        let wc = s.plane_labels_u16(&depth, &col, p, &mut want_l).expect("sizes");
        let mut want_m = vec![3u8; 3 * n];
        s.mask_rgb8(&color, &want_l, LABEL_ON_PLANE, &mut want_m).expect("sizes");
        for k in std::iter::once(s).chain(simd_sets()) {
            let mut got_l = vec![7u8; n];
            let mut got_m = vec![3u8; 3 * n];
            let gc = k.plane_labels_mask_u16(&depth, &col, p, &color, &mut got_l, &mut got_m)
                .expect("sizes");
            prop_assert_eq!(&got_l, &want_l, "{}", k.isa());
            prop_assert_eq!(&got_m, &want_m, "{}", k.isa());
            prop_assert_eq!(gc, wc);
        }
    }

    #[test]
    fn deproject_keys_match_scalar(n in 0usize..120, slack in 0usize..10, seed in 0u64..1000,
                                   pitch in -0.8f32..0.8, roll in -0.5f32..0.5,
                                   lo in 1u32..800, span in 0u32..9000) {
        let raw = depths(seed, n);
        let xn: Vec<f32> = bytes(seed + 1, n).iter().map(|&b| b as f32 / 200.0 - 0.6).collect();
        let m = glam::Mat3::from_rotation_x(pitch) * glam::Mat3::from_rotation_z(roll);
        let yn = 0.3f32;
        let base = yn * m.y_axis + m.z_axis;
        let p = DeprojectRowParams {
            scale_m: 0.001,
            lo,
            hi: lo + span,
            c0: m.x_axis.to_array(),
            base: base.to_array(),
            inv_voxel: [1.0 / 0.03, 1.0 / 0.2, 1.0 / 0.03],
        };
        let run = |k: &CloudKernels, cap: usize| {
            let (mut x, mut y, mut z) = (vec![0f32; cap], vec![0f32; cap], vec![0f32; cap]);
            let (mut ix, mut iy, mut iz) = (vec![0i32; cap], vec![0i32; cap], vec![0i32; cap]);
            let mut col = vec![0u32; cap];
            let mut o = DeprojectRowOut { x: &mut x, y: &mut y, z: &mut z, ix: &mut ix,
                                          iy: &mut iy, iz: &mut iz, col: &mut col };
            let w = k.deproject_keys_u16(&raw, &xn, p, &mut o).expect("sizes");
            let bits = |v: &[f32]| v[..w].iter().map(|f| f.to_bits()).collect::<Vec<u32>>();
            (bits(&x), bits(&y), bits(&z), ix[..w].to_vec(), iy[..w].to_vec(), iz[..w].to_vec(),
             col[..w].to_vec())
        };
        let s = for_isa(Isa::Scalar).expect("scalar");
        let want = run(s, n);
        // By hand: every kept pixel is in range, in order.
        let kept: Vec<u32> = (0..n as u32)
            .filter(|&j| (p.lo..=p.hi).contains(&(raw[j as usize] as u32))).collect();
        prop_assert_eq!(&want.6, &kept);
        for k in simd_sets() {
            // Exactly `n` outputs (the tail path) and 8 more (the vector body to the end).
            for cap in [n, n + slack, n + 8] {
                prop_assert_eq!(&run(k, cap), &want, "{} cap {}", k.isa(), cap);
            }
        }
    }

    #[test]
    fn grid_codes_match_scalar(n in 0usize..120, seed in 0u64..1000, a in -1.0f32..1.0,
                               b in -1.0f32..1.0, c in -1.0f32..1.0, big in 0u32..2) {
        let raw = depths(seed, n);
        let labels: Vec<u8> = bytes(seed + 1, n).iter().map(|&v| v % 3).collect();
        let tab: Vec<Vec<f32>> = (0..3)
            .map(|t| bytes(seed + 2 + t, n).iter().map(|&v| v as f32 / 128.0 - 1.0).collect())
            .collect();
        let cells = 40 + 160 * big;
        let p = GridCodeParams {
            scale_m: 0.001,
            row: [a, b, c],
            origin: [-5.0, -5.0],
            inv_res: cells as f32 / 10.0,
            d: 0.5,
            min_height_m: 0.05,
            max_height_m: 1.8,
            width: cells,
            height: cells,
            hit_offset: cells * cells,
            trash: 2 * cells * cells,
        };
        let t = [&tab[0][..], &tab[1][..], &tab[2][..]];
        let s = for_isa(Isa::Scalar).expect("scalar");
        let mut want = vec![1u32; n];
        s.grid_codes_u16(&raw, &labels, t, p, &mut want).expect("sizes");
        prop_assert!(want.iter().all(|&v| v <= p.trash));
        for k in simd_sets() {
            let mut got = vec![1u32; n];
            k.grid_codes_u16(&raw, &labels, t, p, &mut got).expect("sizes");
            prop_assert_eq!(&got, &want, "{}", k.isa());
        }
    }
}

/// Depths up to ~8 m with about one in eight missing.
fn depths(seed: u64, n: usize) -> Vec<u16> {
    bytes(seed, 2 * n)
        .chunks_exact(2)
        .map(|c| {
            if c[0] < 32 {
                0
            } else {
                u16::from_le_bytes([c[0], c[1] & 0x1f])
            }
        })
        .collect()
}

#[test]
fn scalar_grid_codes_by_hand() {
    let k = for_isa(Isa::Scalar).expect("scalar");
    // Level floor frame: forward = z, left = -x, up = -y in camera terms, folded into the tables.
    let p = GridCodeParams {
        scale_m: 0.001,
        row: [1.0, 0.0, 0.0],
        origin: [-1.0, -1.0],
        inv_res: 1.0,
        d: 0.0,
        min_height_m: 0.05,
        max_height_m: 1.0,
        width: 2,
        height: 2,
        hit_offset: 4,
        trash: 8,
    };
    let raw = [500u16, 500, 500, 500, 3000];
    let labels = [
        LABEL_ON_PLANE,
        LABEL_OFF_PLANE,
        LABEL_OFF_PLANE,
        LABEL_NO_DEPTH,
        1,
    ];
    let zero = [0.0f32; 5];
    let up = [0.0f32, 0.2, 4.0, 0.2, 0.0];
    let mut out = [0u32; 5];
    k.grid_codes_u16(&raw, &labels, [&zero, &zero, &up], p, &mut out)
        .expect("sizes");
    // Forward 0.5 m, left 0: cell (row 1, col 1) = 3; the hit 0.1 m up: 4 + 3; the obstacle 2 m
    // up is above the band, no depth, and forward 3 m is outside the grid: trash.
    assert_eq!(out, [3, 7, 8, 8, 8]);
}
