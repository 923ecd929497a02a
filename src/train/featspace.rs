//! Feature-space collages: the warm start of `mosts train --feature-warmup N`.
//!
//! The image path makes every sample's collage in pixels and runs the frozen backbone over the
//! query and the reference (two backbone forwards per sample, most of a step's data cost). For the
//! first `N` steps the trainer instead blends precomputed backbone features:
//!
//! * **Bank** ([`FeatureBank`]): once, the backbone runs over two fixed views of every training
//!   texture identity (drawn from `Rng::fork(seed ^ BANK_STREAM, identity)` like a collage layer's
//!   view: image, crop, scale, flips, rotation, brightness). View 0 is what the query side uses:
//!   its four feature maps (strides 4, 8, 16, 32) are kept. View 1 is the reference: another
//!   image of the identity when it has two or more, else another crop and augmentation of the
//!   same image (as in the image path, the reference is not the same pixels as the query's
//!   target); only its stride-32 map is kept, the only reference feature the head reads. Plain
//!   `f32` vectors; the size is [`FeatureBank::bytes_for`] and the build refuses above a bound
//!   ([`feature_bank_limit`]) instead of swapping.
//! * **Sample** ([`blend_sample`]): the sample's `Rng::fork(seed, step * batch + i)` draws the
//!   same spec and the same Perlin / Voronoi owner map as the image path
//!   ([`super::collage::CollageGenerator::draw_spec`], then `draw_owner`), so the label is the
//!   image path's label bit for bit. Query level `l` is `sum_k m_k(l) * F_k(l)`, `m_k(l)` layer
//!   `k`'s share of each level-`l` cell's pixels (the owner map area-averaged down to that level's
//!   resolution, so the weights of a cell sum to 1) and `F_k(l)` the bank's view-0 features of
//!   layer `k`'s identity; the reference is the target identity's view-1 stride-32 map.
//!
//! Features are not linear in the image, so a blended map differs from the backbone's features of
//! the blended image near region borders (inside a region it is the identity's own features,
//! exactly). It is a warm start: from step `N` on the trainer returns to image-space collages.

use super::augment::{AugmentConfig, View};
use super::dataset::TextureSet;
use super::frozen::{SampleOut, Worker};
use super::trainer::TrainError;
use crate::nn::features::Shape;
use crate::nn::ops::Ctx;
use crate::util::rng::Rng;

/// Stream of the bank's views, mixed into the run's seed.
const BANK_STREAM: u64 = 0x6665_6174_5f62_616e;

/// Precomputed backbone features of every training identity (see the module docs).
#[derive(Debug, Clone)]
pub struct FeatureBank {
    /// Feature shapes of one image (strides 4, 8, 16, 32).
    pub shapes: [Shape; 4],
    /// Input side the features were made at.
    pub size: usize,
    /// Identities held.
    pub identities: usize,
    /// View-0 (query side) features, level `l`: `identities x shapes[l].len()`.
    query: [Vec<f32>; 4],
    /// View-1 (reference) stride-32 features: `identities x shapes[3].len()`.
    reference: Vec<f32>,
}

/// Pixels per feature cell along y and x for each level of a `size x size` input; an error when
/// a level's grid does not tile the input exactly.
pub fn level_strides(shapes: &[Shape; 4], size: usize) -> Result<[(usize, usize); 4], TrainError> {
    let mut out = [(0, 0); 4];
    for (o, s) in out.iter_mut().zip(shapes) {
        if s.h == 0 || s.w == 0 || !size.is_multiple_of(s.h) || !size.is_multiple_of(s.w) {
            return Err(TrainError::Config {
                field: "feature_warmup",
                value: format!("size {size}, feature grid {}x{}", s.h, s.w),
                expected: "feature grids that tile the input exactly (a size multiple of 32)",
            });
        }
        *o = (size / s.h, size / s.w);
    }
    Ok(out)
}

/// Refuse a bank of `bytes` above `limit` (the error names both, the identities and the size).
pub fn check_bank_size(
    bytes: u64,
    limit: u64,
    identities: usize,
    size: usize,
) -> Result<(), TrainError> {
    if bytes > limit {
        return Err(TrainError::FeatureBankTooLarge {
            bytes,
            limit,
            identities,
            size,
        });
    }
    Ok(())
}

/// The most bytes a feature bank may take: three quarters of the memory the kernel reports
/// available (`MemAvailable` of `/proc/meminfo`), or 8 GiB where that cannot be read.
pub fn feature_bank_limit() -> u64 {
    let avail = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| {
        t.lines()
            .find(|l| l.starts_with("MemAvailable:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|kb| kb.parse::<u64>().ok())
            .map(|kb| kb * 1024)
    });
    match avail {
        Some(b) => b / 4 * 3,
        None => 8 << 30,
    }
}

/// The two views of identity `id`: `[(image, view) for the query side, (image, view) for the
/// reference]`, drawn from `Rng::fork(seed ^ BANK_STREAM, id)`.
pub fn bank_views(
    set: &TextureSet,
    id: usize,
    size: usize,
    aug: &AugmentConfig,
    seed: u64,
) -> [(usize, View); 2] {
    let mut rng = Rng::fork(seed ^ BANK_STREAM, id as u64);
    let imgs = &set.identities[id].images;
    let ti = rng.below(imgs.len());
    let ri = if imgs.len() >= 2 {
        (ti + 1 + rng.below(imgs.len() - 1)) % imgs.len()
    } else {
        ti
    };
    let (qi, ri) = (imgs[ti], imgs[ri]);
    let qv = View::random(&set.images[qi].image, size, aug, &mut rng);
    let rv = View::random(&set.images[ri].image, size, aug, &mut rng);
    [(qi, qv), (ri, rv)]
}

impl FeatureBank {
    /// Floats kept per identity: the four query maps and the reference's stride-32 map.
    pub fn floats_per_identity(shapes: &[Shape; 4]) -> usize {
        shapes.iter().map(Shape::len).sum::<usize>() + shapes[3].len()
    }

    /// Bytes of a bank of `identities` at `shapes`.
    pub fn bytes_for(identities: usize, shapes: &[Shape; 4]) -> u64 {
        identities as u64 * Self::floats_per_identity(shapes) as u64 * 4
    }

    /// Bytes of this bank.
    pub fn bytes(&self) -> u64 {
        Self::bytes_for(self.identities, &self.shapes)
    }

    /// Run the backbone over the two views of every identity of `set` at `size`, identities split
    /// in contiguous ranges over `workers` (one thread each). The result does not depend on the
    /// number of workers. Refused before allocating when larger than `limit` bytes.
    pub fn build(
        workers: &mut [Worker],
        ctx: Ctx,
        set: &TextureSet,
        size: usize,
        aug: &AugmentConfig,
        seed: u64,
        limit: u64,
    ) -> Result<Self, TrainError> {
        let Some(first) = workers.first() else {
            return Err(TrainError::Config {
                field: "threads",
                value: "0".into(),
                expected: "at least one worker",
            });
        };
        let shapes = first.shapes();
        level_strides(&shapes, size)?;
        let n = set.identities.len();
        check_bank_size(Self::bytes_for(n, &shapes), limit, n, size)?;
        let lens = shapes.map(|s| s.len());
        let mut query = lens.map(|l| vec![0.0f32; n * l]);
        let mut reference = vec![0.0f32; n * lens[3]];
        let per = n.div_ceil(workers.len()).max(1);
        let results: Vec<Result<(), TrainError>> = std::thread::scope(|s| {
            let [q0, q1, q2, q3] = &mut query;
            let chunks = q0
                .chunks_mut(per * lens[0])
                .zip(q1.chunks_mut(per * lens[1]))
                .zip(q2.chunks_mut(per * lens[2]))
                .zip(q3.chunks_mut(per * lens[3]))
                .zip(reference.chunks_mut(per * lens[3]));
            let handles: Vec<_> = workers
                .iter_mut()
                .zip(chunks)
                .enumerate()
                .map(|(w, (worker, ((((a, b), c), d), r)))| {
                    s.spawn(move || -> Result<(), TrainError> {
                        let mut dst = [a, b, c, d];
                        for j in 0..r.len() / lens[3] {
                            let [(qi, qv), (ri, rv)] =
                                bank_views(set, w * per + j, size, aug, seed);
                            worker.forward_view(&ctx, &set.images[qi].image, &qv)?;
                            for (l, d) in dst.iter_mut().enumerate() {
                                d[j * lens[l]..(j + 1) * lens[l]]
                                    .copy_from_slice(worker.feature(l));
                            }
                            worker.forward_view(&ctx, &set.images[ri].image, &rv)?;
                            r[j * lens[3]..(j + 1) * lens[3]].copy_from_slice(worker.feature(3));
                        }
                        Ok(())
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .collect()
        });
        results.into_iter().collect::<Result<(), _>>()?;
        Ok(Self {
            shapes,
            size,
            identities: n,
            query,
            reference,
        })
    }

    /// View-0 features of identity `id` at level `level` (0..4: strides 4..32).
    pub fn query(&self, id: usize, level: usize) -> &[f32] {
        let l = self.shapes[level].len();
        &self.query[level][id * l..(id + 1) * l]
    }

    /// View-1 (reference) stride-32 features of identity `id`.
    pub fn reference(&self, id: usize) -> &[f32] {
        let l = self.shapes[3].len();
        &self.reference[id * l..(id + 1) * l]
    }
}

/// Each layer's share of every cell of an `h x w` grid over a `size x size` owner map (values
/// `< k`): `out[cell * k + m]` = pixels of the cell owned by layer `m` / pixels of the cell. The
/// shares of a cell sum to 1 (exactly when the cell area is a power of two, as the backbone's
/// strides are).
pub fn cell_weights(owner: &[u8], size: usize, k: usize, h: usize, w: usize, out: &mut Vec<f32>) {
    out.clear();
    out.resize(h * w * k, 0.0);
    if h == 0 || w == 0 || k == 0 {
        return;
    }
    let (sy, sx) = (size / h, size / w);
    for (y, row) in owner.chunks_exact(size).enumerate().take(h * sy) {
        let cy = y / sy;
        for (x, &o) in row.iter().enumerate().take(w * sx) {
            let m = (o as usize).min(k - 1);
            out[(cy * w + x / sx) * k + m] += 1.0;
        }
    }
    let inv = 1.0 / (sy * sx) as f32;
    out.iter_mut().for_each(|v| *v *= inv);
}

/// One blended level: `out[cell * c + ch] = sum_m weights[cell * k + m] * sources[m][cell * c +
/// ch]` over the layers with a non-zero share (so a cell owned by one layer is a copy of that
/// layer's features, bit for bit). `sources` are `[cells, c]` maps, one per layer.
pub fn blend_level(weights: &[f32], k: usize, c: usize, sources: &[&[f32]], out: &mut [f32]) {
    for (cell, o) in out.chunks_exact_mut(c).enumerate() {
        let ws = &weights[cell * k..(cell + 1) * k];
        let mut first = true;
        for (m, &wt) in ws.iter().enumerate() {
            if wt == 0.0 {
                continue;
            }
            let src = &sources[m][cell * c..(cell + 1) * c];
            if first {
                o.iter_mut().zip(src).for_each(|(d, s)| *d = wt * s);
                first = false;
            } else {
                o.iter_mut().zip(src).for_each(|(d, s)| *d += wt * s);
            }
        }
        if first {
            o.fill(0.0);
        }
    }
}

/// A feature-space sample: layers `ids` (`ids[0]` the target) over `owner` (`size x size`,
/// `bank.size`), blended into `out.query`, the reference features of identity `reference` (the
/// target's, `ids[0]`, unless the sample is a `negative`) into `out.reference`, and the label
/// (owner 0; empty for a negative) into `out.label`. `weights` is scratch.
pub fn blend_sample(
    bank: &FeatureBank,
    ids: &[usize],
    reference: usize,
    negative: bool,
    owner: &[u8],
    weights: &mut Vec<f32>,
    out: SampleOut<'_>,
) {
    let k = ids.len();
    for (l, dst) in out.query.into_iter().enumerate() {
        let s = bank.shapes[l];
        cell_weights(owner, bank.size, k, s.h, s.w, weights);
        let sources: Vec<&[f32]> = ids.iter().map(|&id| bank.query(id, l)).collect();
        blend_level(weights, k, s.c, &sources, dst);
    }
    out.reference.copy_from_slice(bank.reference(reference));
    out.label
        .iter_mut()
        .zip(owner)
        .for_each(|(d, &o)| *d = u8::from(o == 0 && !negative));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one_per_cell() {
        let size = 64;
        let mut rng = Rng::new(3);
        let owner: Vec<u8> = (0..size * size).map(|_| rng.below(4) as u8).collect();
        let mut w = Vec::new();
        for cells in [16, 8, 4, 2] {
            cell_weights(&owner, size, 4, cells, cells, &mut w);
            assert_eq!(w.len(), cells * cells * 4);
            for cell in w.chunks_exact(4) {
                assert_eq!(cell.iter().sum::<f32>(), 1.0, "{cell:?}");
                assert!(cell.iter().all(|&v| (0.0..=1.0).contains(&v)));
            }
        }
        // A hand-checked cell: 2x2 cells of a 4x4 map, the top-left cell 3/4 layer 1.
        #[rustfmt::skip]
        let owner = [
            1, 1, 0, 0,
            1, 0, 0, 0,
            2, 2, 2, 2,
            2, 2, 2, 2,
        ];
        cell_weights(&owner, 4, 3, 2, 2, &mut w);
        assert_eq!(&w[..3], &[0.25, 0.75, 0.0]);
        assert_eq!(&w[3..6], &[1.0, 0.0, 0.0]);
        assert_eq!(&w[6..], &[0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
    }

    #[test]
    fn one_layer_everywhere_copies_its_features_exactly() {
        let (size, cells, c, k) = (32, 8, 5, 3);
        let mut rng = Rng::new(5);
        let feats: Vec<Vec<f32>> = (0..k)
            .map(|_| (0..cells * cells * c).map(|_| rng.normal() * 3.0).collect())
            .collect();
        let sources: Vec<&[f32]> = feats.iter().map(Vec::as_slice).collect();
        let mut w = Vec::new();
        let mut out = vec![f32::NAN; cells * cells * c];
        for (m, want) in feats.iter().enumerate() {
            let owner = vec![m as u8; size * size];
            cell_weights(&owner, size, k, cells, cells, &mut w);
            blend_level(&w, k, c, &sources, &mut out);
            assert!(
                out.iter()
                    .zip(want)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "layer {m}"
            );
        }
        // Half and half: the mean of the two, cell by cell.
        let owner: Vec<u8> = (0..size * size).map(|p| ((p % size) % 2) as u8).collect();
        cell_weights(&owner, size, k, cells, cells, &mut w);
        blend_level(&w, k, c, &sources, &mut out);
        for (i, v) in out.iter().enumerate() {
            let want = 0.5 * feats[0][i] + 0.5 * feats[1][i];
            assert!(
                (v - want).abs() <= 1e-6 * want.abs().max(1.0),
                "{i}: {v} vs {want}"
            );
        }
    }

    #[test]
    fn oversized_bank_is_refused_naming_the_sizes() {
        assert!(check_bank_size(10, 10, 1, 64).is_ok());
        let e = check_bank_size(3 << 30, 1 << 30, 1000, 256).expect_err("too large");
        let msg = e.to_string();
        assert!(
            msg.contains("1000 identities") && msg.contains("256"),
            "{msg}"
        );
    }
}
