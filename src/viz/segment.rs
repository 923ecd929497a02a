//! Segmentation overlay: the query image with drivable pixels (probability >= threshold) tinted
//! blue and the rest tinted red. The probability map (model resolution, row-major) is sampled
//! bilinearly at every pixel of the image, so the overlay keeps the image's own size.

/// Tint strength: the output is `(1 - ALPHA) * pixel + ALPHA * tint`.
const ALPHA: f32 = 0.45;
const BLUE: [f32; 3] = [40.0, 90.0, 255.0];
const RED: [f32; 3] = [255.0, 40.0, 40.0];

fn sample(prob: &[f32], side: usize, u: f32, v: f32) -> f32 {
    let x = (u * side as f32 - 0.5).clamp(0.0, (side - 1) as f32);
    let y = (v * side as f32 - 0.5).clamp(0.0, (side - 1) as f32);
    let (x0, y0) = (x as usize, y as usize);
    let (x1, y1) = ((x0 + 1).min(side - 1), (y0 + 1).min(side - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let at = |yy: usize, xx: usize| prob[yy * side + xx];
    (1.0 - fy) * ((1.0 - fx) * at(y0, x0) + fx * at(y0, x1))
        + fy * ((1.0 - fx) * at(y1, x0) + fx * at(y1, x1))
}

/// Tint `rgb` (interleaved 8-bit, `width x height`) in place from the `side x side` probability
/// map `prob`. Does nothing when the sizes do not match the slices.
pub fn overlay_rgb8(
    rgb: &mut [u8],
    width: usize,
    height: usize,
    prob: &[f32],
    side: usize,
    threshold: f32,
) {
    if rgb.len() != width * height * 3 || prob.len() != side * side || side == 0 {
        return;
    }
    for y in 0..height {
        for x in 0..width {
            let p = sample(
                prob,
                side,
                (x as f32 + 0.5) / width as f32,
                (y as f32 + 0.5) / height as f32,
            );
            let tint = if p >= threshold { BLUE } else { RED };
            let px = &mut rgb[(y * width + x) * 3..(y * width + x) * 3 + 3];
            for c in 0..3 {
                px[c] = ((1.0 - ALPHA) * px[c] as f32 + ALPHA * tint[c])
                    .round()
                    .clamp(0.0, 255.0) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drivable_is_blue_rest_red() {
        // Left half drivable.
        let side = 4;
        let prob: Vec<f32> = (0..16).map(|i| if i % 4 < 2 { 0.9 } else { 0.1 }).collect();
        let mut rgb = vec![128u8; 8 * 2 * 3];
        overlay_rgb8(&mut rgb, 8, 2, &prob, side, 0.5);
        let left = &rgb[0..3];
        let right = &rgb[7 * 3..8 * 3];
        assert!(left[2] > left[0], "left tinted blue: {left:?}");
        assert!(right[0] > right[2], "right tinted red: {right:?}");
    }
}
