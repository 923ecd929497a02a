//! Tiny synthetic texture sets for the trainer's tests: class folders of procedural patterns
//! (each class its own colour pair, stripe orientation and period; every image a noisy variant).

#![allow(dead_code)]

use std::path::Path;

use mosts::util::rng::Rng;

/// Write `classes` class folders (`c0`, `c1`, ...) of `images` PNGs of `side x side` under `dir`.
pub fn make_textures(dir: &Path, classes: usize, images: usize, side: u32, seed: u64) {
    make_textures_with(dir, classes, images, side, seed, 1.0);
}

/// [`make_textures`] with the stripes' contrast scaled by `contrast` (0 = flat colour + noise).
pub fn make_textures_with(
    dir: &Path,
    classes: usize,
    images: usize,
    side: u32,
    seed: u64,
    contrast: f32,
) {
    let mut rng = Rng::new(seed);
    for c in 0..classes {
        let folder = dir.join(format!("c{c}"));
        std::fs::create_dir_all(&folder).expect("class folder");
        let hue = |k: usize| -> [f32; 3] {
            let t = k as f32 * 2.399;
            [
                0.5 + 0.45 * t.cos(),
                0.5 + 0.45 * (t + 2.1).cos(),
                0.5 + 0.45 * (t + 4.2).cos(),
            ]
        };
        let (a, b) = (hue(2 * c), hue(2 * c + 1));
        let angle = c as f32 * 0.7;
        let period = 4.0 + (c % 4) as f32 * 3.0;
        for i in 0..images {
            let phase = rng.range_f32(0.0, std::f32::consts::TAU);
            let img = image::RgbImage::from_fn(side, side, |x, y| {
                let u = x as f32 * angle.cos() + y as f32 * angle.sin();
                let s = 0.5 + 0.5 * contrast * (u * std::f32::consts::TAU / period + phase).sin();
                let n = 0.08 * rng.normal();
                let px =
                    |k: usize| ((a[k] * s + b[k] * (1.0 - s) + n).clamp(0.0, 1.0) * 255.0) as u8;
                image::Rgb([px(0), px(1), px(2)])
            });
            img.save(folder.join(format!("{i}.png"))).expect("png");
        }
    }
}
