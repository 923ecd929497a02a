//! Self-supervised training samples: a query collage of 2-5 textures, a reference image of the
//! target texture, and the target's mask as label.
//!
//! Masks ([`CollageKind`]):
//! * **Perlin** (the MOSTS paper's contribution): the target is the base layer; each non-target
//!   texture in turn gets a Perlin mask ([`crate::train::perlin`]) and covers what lies under it, so
//!   later textures cover earlier ones (the authors' `perlin_masks`). The label is what remains of
//!   the target. Regions are non-convex, often disconnected, unequal, with curved borders. Note that
//!   the target can occasionally be covered completely (an all-zero label), as in the authors' code.
//! * **Voronoi** (the earlier work's collages, the authors' `polygon_masks`): one random integer
//!   point per texture, every pixel goes to the nearest point (squared Euclidean distance, ties to
//!   the lower texture index). Convex cells, straight borders, balanced areas.
//!
//! Texture choice (per sample, [`CollageGenerator::draw_spec`]): the number of textures `k` is
//! uniform in `[min_textures, max_textures]` (default 2..=5, the authors' 1-4 others); the target
//! is a uniformly drawn identity; the `k - 1` others are distinct identities of other classes
//! (drawn with replacement only when there are too few); the target's layer and the reference come
//! from two *different* images of the target identity when it has two or more, else (identity
//! mode, or a one-image class) from two independent crops and augmentations of the same image.
//! Every layer and the reference get their own random [`View`] (crop at native resolution, scale,
//! flips, rotations, brightness).
//!
//! Determinism: everything is drawn from one [`Rng`]; [`CollageGenerator::sample`] uses
//! `Rng::fork(seed, index)`, so sample `i` of a seed is the same bit for bit whatever else was
//! generated before it, on any thread.
//!
//! Output: RGB8 `size x size` query and reference, a label of 0/1 bytes, and the owner map (which
//! layer each query pixel shows; 0 is the target).

use serde::{Deserialize, Serialize};

use super::augment::{AugmentConfig, SmallImage, View, ViewTables};
use super::dataset::TextureSet;
use super::perlin::{frequency_for, PerlinMasker};
use super::TrainDataError;
use crate::util::rng::Rng;

/// Most textures in one collage.
pub const MAX_TEXTURES: usize = 8;

/// How region masks are made.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CollageKind {
    /// Layered Perlin-noise masks (the paper).
    #[default]
    Perlin,
    /// Nearest of one random point per texture (earlier work; the authors' ablation loader).
    Voronoi,
    /// Each sample draws Perlin or Voronoi with equal probability (a drawn [`CollageSpec`]
    /// always holds one of the two; deterministic per seed and sample like the others).
    Mixed,
}

impl CollageKind {
    /// The mask generator of one sample: `self`, or for [`CollageKind::Mixed`] Perlin or Voronoi
    /// by one draw from `rng` (the other kinds draw nothing, so their streams are unchanged).
    pub fn resolve(self, rng: &mut Rng) -> Self {
        match self {
            Self::Mixed if rng.below(2) == 0 => Self::Perlin,
            Self::Mixed => Self::Voronoi,
            k => k,
        }
    }
}

impl std::str::FromStr for CollageKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "perlin" => Ok(Self::Perlin),
            "voronoi" => Ok(Self::Voronoi),
            "mixed" => Ok(Self::Mixed),
            _ => Err(format!(
                "unknown collage kind {s:?}: expected perlin, voronoi or mixed"
            )),
        }
    }
}

impl std::fmt::Display for CollageKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Perlin => "perlin",
            Self::Voronoi => "voronoi",
            Self::Mixed => "mixed",
        })
    }
}

/// Collage options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CollageConfig {
    /// Output side in pixels (query, reference and label are square).
    pub size: usize,
    /// Mask generator.
    pub kind: CollageKind,
    /// Fewest textures per collage (target included).
    pub min_textures: usize,
    /// Most textures per collage (target included).
    pub max_textures: usize,
    /// Augmentation of every layer and of the reference.
    pub augment: AugmentConfig,
    /// Probability that a training collage is a negative: the reference shows the target
    /// identity, but no layer of the query does, so the label is empty (a query in which nothing
    /// matches, as most of a whole room matches no floor). 0 draws nothing extra, so the sample
    /// streams of runs without negatives are unchanged.
    pub negatives: f32,
    /// Probability that a training sample is a frame of a synthetic room whose floor is the
    /// target texture ([`super::rooms`]); 0 draws nothing extra.
    pub rooms: f32,
    /// Probability that a room sample's camera is a high view (1-1.8 m, pitched from 10 degrees
    /// up to 20 down: more wall and ceiling in the frame, as a handheld or tall robot's camera
    /// sees it, [`super::rooms::room_config`]); 0 draws nothing extra.
    pub rooms_high: f32,
}

impl Default for CollageConfig {
    /// 256 px Perlin collages of 2-5 textures with light augmentation.
    fn default() -> Self {
        Self {
            size: 256,
            kind: CollageKind::Perlin,
            min_textures: 2,
            max_textures: 5,
            augment: AugmentConfig::default(),
            negatives: 0.0,
            rooms: 0.0,
            rooms_high: 0.0,
        }
    }
}

impl CollageConfig {
    /// Evaluation collages: `kind` at `size` px, 2-5 textures, no augmentation, images smaller
    /// than the crop handled by `small` (the protocol stretches them, as the authors resize
    /// every image to 256 x 256).
    pub fn evaluation(kind: CollageKind, size: usize, small: SmallImage) -> Self {
        Self {
            size,
            kind,
            augment: AugmentConfig {
                small_image: small,
                ..AugmentConfig::none()
            },
            ..Self::default()
        }
    }

    /// Check ranges.
    pub fn validate(&self) -> Result<(), TrainDataError> {
        if !(16..=4096).contains(&self.size) {
            return Err(TrainDataError::OutOfRange {
                field: "size",
                value: self.size.to_string(),
                expected: "between 16 and 4096",
            });
        }
        if self.min_textures < 2
            || self.max_textures < self.min_textures
            || self.max_textures > MAX_TEXTURES
        {
            return Err(TrainDataError::OutOfRange {
                field: "min_textures..max_textures",
                value: format!("{}..{}", self.min_textures, self.max_textures),
                expected: "2 <= min_textures <= max_textures <= 8",
            });
        }
        for (field, p) in [
            ("negatives", self.negatives),
            ("rooms", self.rooms),
            ("rooms_high", self.rooms_high),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(TrainDataError::OutOfRange {
                    field,
                    value: p.to_string(),
                    expected: "a probability in [0, 1]",
                });
            }
        }
        self.augment.validate()
    }
}

/// One layer of a collage: which image, seen how.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layer {
    /// Texture identity (index into [`TextureSet::identities`]).
    pub identity: usize,
    /// Image (index into [`TextureSet::images`]).
    pub image: usize,
    /// Crop and augmentation.
    pub view: View,
}

/// Everything that decides a collage except the mask noise.
#[derive(Debug, Clone, PartialEq)]
pub struct CollageSpec {
    /// Mask generator.
    pub kind: CollageKind,
    /// Layers; `layers[0]` is the target (unless `negative`).
    pub layers: Vec<Layer>,
    /// The reference: an image of the target identity and its view.
    pub reference: Layer,
    /// A negative: no layer shows the reference's identity and the label is empty.
    pub negative: bool,
}

/// A generated sample. Buffers are reused by [`CollageGenerator::generate_into`].
#[derive(Debug, Clone, Default)]
pub struct Collage {
    /// Side in pixels.
    pub size: usize,
    /// Query RGB8, `size * size * 3`.
    pub query: Vec<u8>,
    /// Reference RGB8, `size * size * 3`.
    pub reference: Vec<u8>,
    /// Label, `size * size`: 1 where the query shows the target texture, else 0.
    pub label: Vec<u8>,
    /// Layer shown at each query pixel (0 = target), `size * size`.
    pub owner: Vec<u8>,
    /// What was drawn (`None` for a room sample).
    pub spec: Option<CollageSpec>,
    /// For a room sample ([`super::rooms`]): the floor's image (index into
    /// [`TextureSet::images`]) and the patches' images.
    pub room: Option<(usize, Vec<usize>)>,
}

impl Collage {
    /// Fraction of query pixels that show the target.
    pub fn target_fraction(&self) -> f32 {
        if self.label.is_empty() {
            return 0.0;
        }
        self.label.iter().map(|&v| v as u32).sum::<u32>() as f32 / self.label.len() as f32
    }
}

/// Makes collages of one size, owning its scratch buffers (per sample only the small spec vectors
/// are allocated; the image buffers of a reused [`Collage`] keep their size).
#[derive(Debug, Clone)]
pub struct CollageGenerator {
    cfg: CollageConfig,
    perlin: PerlinMasker,
    layer_mask: Vec<u8>,
    /// Sampling tables: one per layer, the last for the reference.
    tables: Vec<ViewTables>,
    /// Room renderer scratch ([`super::rooms`]).
    room: super::rooms::RoomScratch,
}

impl CollageGenerator {
    /// A generator for `cfg` (validated).
    pub fn new(cfg: CollageConfig) -> Result<Self, TrainDataError> {
        cfg.validate()?;
        Ok(Self {
            perlin: PerlinMasker::new(cfg.size),
            layer_mask: vec![0; cfg.size * cfg.size],
            tables: (0..=MAX_TEXTURES)
                .map(|_| ViewTables::new(cfg.size))
                .collect(),
            room: super::rooms::RoomScratch::default(),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &CollageConfig {
        &self.cfg
    }

    /// Draw which textures, images and views make the next sample.
    pub fn draw_spec(
        &self,
        set: &TextureSet,
        rng: &mut Rng,
    ) -> Result<CollageSpec, TrainDataError> {
        let n_id = set.identities.len();
        if n_id < 2 {
            return Err(TrainDataError::TooFewTextures { found: n_id });
        }
        let span = self.cfg.max_textures - self.cfg.min_textures + 1;
        let k = self.cfg.min_textures + rng.below(span);
        let target = rng.below(n_id);
        if self.cfg.negatives > 0.0 && rng.chance(self.cfg.negatives) {
            // Every layer another identity (other classes first); the reference the target's.
            let others = self.draw_others(set, target, k, None, rng);
            if let Some((&first, rest)) = others.split_first() {
                let mut spec = self.spec_for(set, first, rest, rng);
                let imgs = &set.identities[target].images;
                let image = imgs[rng.below(imgs.len())];
                let view = View::random(
                    &set.images[image].image,
                    self.cfg.size,
                    &self.cfg.augment,
                    rng,
                );
                spec.reference = Layer {
                    identity: target,
                    image,
                    view,
                };
                spec.negative = true;
                return Ok(spec);
            }
        }
        let others = self.draw_others(set, target, k - 1, None, rng);
        Ok(self.spec_for(set, target, &others, rng))
    }

    /// Pick `count` identities other than `target`, preferring other classes, distinct when
    /// possible; `pool` restricts the candidates (evaluation: held-out classes only).
    pub fn draw_others(
        &self,
        set: &TextureSet,
        target: usize,
        count: usize,
        pool: Option<&[usize]>,
        rng: &mut Rng,
    ) -> Vec<usize> {
        let tclass = set.identities[target].class;
        let all: Vec<usize> = match pool {
            Some(p) => p.to_vec(),
            None => (0..set.identities.len()).collect(),
        };
        let mut cand: Vec<usize> = all
            .iter()
            .copied()
            .filter(|&i| set.identities[i].class != tclass)
            .collect();
        if cand.is_empty() {
            cand = all.iter().copied().filter(|&i| i != target).collect();
        }
        let mut out = Vec::with_capacity(count);
        if cand.is_empty() {
            return out;
        }
        for _ in 0..count {
            if cand.len() > out.len() {
                // Distinct: partial Fisher-Yates over the candidate list.
                let j = out.len() + rng.below(cand.len() - out.len());
                cand.swap(out.len(), j);
                out.push(cand[out.len()]);
            } else {
                out.push(cand[rng.below(cand.len())]);
            }
        }
        out
    }

    /// Images and views for a chosen target and others.
    pub fn spec_for(
        &self,
        set: &TextureSet,
        target: usize,
        others: &[usize],
        rng: &mut Rng,
    ) -> CollageSpec {
        let aug = &self.cfg.augment;
        let size = self.cfg.size;
        let imgs = &set.identities[target].images;
        let ti = rng.below(imgs.len());
        let ri = if imgs.len() >= 2 {
            (ti + 1 + rng.below(imgs.len() - 1)) % imgs.len()
        } else {
            ti
        };
        let mk = |identity: usize, image: usize, rng: &mut Rng| Layer {
            identity,
            image,
            view: View::random(&set.images[image].image, size, aug, rng),
        };
        let mut layers = Vec::with_capacity(others.len() + 1);
        layers.push(mk(target, imgs[ti], rng));
        for &o in others {
            let oi = &set.identities[o].images;
            let img = oi[rng.below(oi.len())];
            layers.push(mk(o, img, rng));
        }
        let reference = mk(target, imgs[ri], rng);
        CollageSpec {
            kind: self.cfg.kind.resolve(rng),
            layers,
            reference,
            negative: false,
        }
    }

    /// Sample `index` of `seed`: `Rng::fork(seed, index)` drives everything.
    pub fn sample(
        &mut self,
        set: &TextureSet,
        seed: u64,
        index: u64,
    ) -> Result<Collage, TrainDataError> {
        let mut out = Collage::default();
        let mut rng = Rng::fork(seed, index);
        self.generate_into(set, &mut rng, &mut out)?;
        Ok(out)
    }

    /// Draw and render the next sample from `rng` into `out` (buffers reused): a room frame with
    /// probability `rooms` ([`super::rooms`]; `out.spec` is then `None`), else a collage.
    pub fn generate_into(
        &mut self,
        set: &TextureSet,
        rng: &mut Rng,
        out: &mut Collage,
    ) -> Result<(), TrainDataError> {
        if self.cfg.rooms > 0.0 && rng.chance(self.cfg.rooms) {
            let mut scratch = std::mem::take(&mut self.room);
            let ok = super::rooms::render_room(self, set, rng, &mut scratch, out);
            self.room = scratch;
            if ok {
                return Ok(());
            }
        }
        let spec = self.draw_spec(set, rng)?;
        self.render(set, spec, rng, out);
        Ok(())
    }

    /// Render a spec: masks (drawn from `rng`), then the query, label and reference.
    pub fn render(
        &mut self,
        set: &TextureSet,
        spec: CollageSpec,
        rng: &mut Rng,
        out: &mut Collage,
    ) {
        let size = self.cfg.size;
        let n = size * size;
        out.size = size;
        out.query.resize(n * 3, 0);
        out.reference.resize(n * 3, 0);
        out.label.resize(n, 0);
        out.owner.resize(n, 0);
        let k = spec.layers.len().min(MAX_TEXTURES);
        self.draw_owner(spec.kind, k, rng, &mut out.owner);
        for (t, l) in self.tables.iter_mut().zip(&spec.layers[..k]) {
            t.prepare(&set.images[l.image].image, &l.view);
        }
        for y in 0..size {
            for x in 0..size {
                let p = y * size + x;
                let o = out.owner[p] as usize;
                let img = &set.images[spec.layers[o].image].image;
                out.query[p * 3..p * 3 + 3].copy_from_slice(&self.tables[o].pixel(img, x, y));
                out.label[p] = u8::from(o == 0 && !spec.negative);
            }
        }
        let r = spec.reference;
        let rt = &mut self.tables[MAX_TEXTURES];
        rt.prepare(&set.images[r.image].image, &r.view);
        rt.fill(&set.images[r.image].image, &mut out.reference);
        out.spec = Some(spec);
        out.room = None;
    }

    /// The owner map of a `k`-layer collage (`size * size`, layer shown at each pixel, 0 = the
    /// target), drawn from `rng`: the mask step of [`CollageGenerator::render`], which draws nothing
    /// else from `rng` after it. After [`CollageGenerator::draw_spec`] on the same `rng` this is
    /// the mask of the image-space sample (used by the feature-space collages of
    /// [`super::featspace`]).
    pub fn draw_owner(&mut self, kind: CollageKind, k: usize, rng: &mut Rng, owner: &mut [u8]) {
        // A drawn spec holds Perlin or Voronoi (`spec_for` resolves `Mixed`); a `Mixed` given
        // here directly draws Perlin, so the mask step never draws more than its mask.
        match kind {
            CollageKind::Voronoi => voronoi_owner(self.cfg.size, k, rng, owner),
            CollageKind::Perlin | CollageKind::Mixed => self.perlin_owner(k, rng, owner),
        }
    }

    /// Perlin layering: owner 0 everywhere, then each layer 1..k covers where its mask is 1.
    fn perlin_owner(&mut self, k: usize, rng: &mut Rng, owner: &mut [u8]) {
        owner.fill(0);
        let freq = frequency_for(k);
        for m in 1..k {
            self.perlin.mask(rng, freq, &mut self.layer_mask);
            for (o, &b) in owner.iter_mut().zip(&self.layer_mask) {
                if b != 0 {
                    *o = m as u8;
                }
            }
        }
    }
}

/// Voronoi owner map: `k` integer points uniform in `[0, size)^2`, nearest point wins (ties to the
/// lower index, as `argmin` does).
pub fn voronoi_owner(size: usize, k: usize, rng: &mut Rng, owner: &mut [u8]) {
    let mut pts = [(0i64, 0i64); MAX_TEXTURES];
    for p in pts.iter_mut().take(k) {
        *p = (rng.below(size) as i64, rng.below(size) as i64);
    }
    for y in 0..size {
        let yi = y as i64;
        for x in 0..size {
            let xi = x as i64;
            let mut best = 0usize;
            let mut bd = i64::MAX;
            for (m, &(px, py)) in pts.iter().take(k).enumerate() {
                let d = (xi - px) * (xi - px) + (yi - py) * (yi - py);
                if d < bd {
                    bd = d;
                    best = m;
                }
            }
            owner[y * size + x] = best as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kind_parses() {
        assert_eq!(
            "Perlin".parse::<CollageKind>().unwrap(),
            CollageKind::Perlin
        );
        assert_eq!(
            "voronoi".parse::<CollageKind>().unwrap(),
            CollageKind::Voronoi
        );
        assert_eq!("mixed".parse::<CollageKind>().unwrap(), CollageKind::Mixed);
        assert!("grid".parse::<CollageKind>().is_err());
    }

    #[test]
    fn config_ranges() {
        assert!(CollageConfig::default().validate().is_ok());
        let bad = CollageConfig {
            min_textures: 1,
            ..CollageConfig::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn voronoi_gives_each_point_its_cell() {
        let mut owner = vec![0u8; 64 * 64];
        voronoi_owner(64, 4, &mut Rng::new(9), &mut owner);
        assert!(owner.iter().all(|&o| o < 4));
    }
}
