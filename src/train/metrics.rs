//! The evaluation of the DTD protocol: mIoU as the authors compute it, and the evaluation sampler.
//!
//! Metric (the authors' `Evaluator`): a `(C + 1) x (C + 1)` confusion matrix over the whole
//! evaluation set, rows = ground truth, columns = prediction, where class 0 is background and a
//! sample whose reference belongs to held-out class `c` (1-based) writes its label-1 pixels as `c`
//! and its predicted pixels (probability `>= 0.5`) as `c`. Per-class IoU = diagonal /
//! (row sum + column sum - diagonal), i.e. TP / (TP + FP + FN) accumulated over the samples of that
//! class; mIoU = the mean over classes 1..=C (background excluded), skipping classes whose union is
//! empty (NumPy's `nanmean`). FB-IoU (mean of foreground and background IoU) is provided too.
//!
//! Sampler (the authors' `ablation_data_loader`, split `test`): as many samples as there are images
//! in the held-out classes (600 per DTD fold); sample `i` targets class `i mod C`; the target image
//! and a different reference image of that class, the number of other textures (1-4) and the
//! others themselves all come from the held-out classes; everything from a fixed seed. The
//! authors draw Voronoi collages here (`perlin_p = 0`) and resize whole images to 256 x 256 without
//! augmentation; our sampler takes the collage kind and augmentation from its [`CollageConfig`]
//! (use [`AugmentConfig::none`] for the protocol, as [`EvalSampler::protocol_config`] does).
//! Two deliberate differences from the authors' loader: the reference is always a *different*
//! image of the target class (theirs draws the two indices independently, so about 1 in 120 DTD
//! samples uses the query's own image), and the other textures are distinct classes when there
//! are enough (theirs draws them with replacement); images are cropped at native resolution
//! instead of being stretched to 256 x 256 (pass a [`TextureSet`] loaded with `max_side` to shrink
//! large images first).

use super::collage::{Collage, CollageConfig, CollageGenerator, CollageSpec};
use super::dataset::{LabelMode, TextureSet};
use super::TrainDataError;
use crate::util::rng::Rng;

/// Decision threshold on the predicted probability (`seg >= 0.5` is the target).
pub const THRESHOLD: f32 = 0.5;

/// Confusion matrix of the DTD protocol over `classes` foreground classes plus background.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfusionMatrix {
    n: usize,
    counts: Vec<u64>,
}

impl ConfusionMatrix {
    /// Empty matrix for `classes` evaluated classes.
    pub fn new(classes: usize) -> Self {
        let n = classes + 1;
        Self {
            n,
            counts: vec![0; n * n],
        }
    }

    /// Number of foreground classes.
    pub fn classes(&self) -> usize {
        self.n - 1
    }

    /// Count `[ground truth][prediction]`, 0 = background.
    pub fn count(&self, truth: usize, pred: usize) -> u64 {
        self.counts[truth * self.n + pred]
    }

    /// Add one sample whose reference belongs to class `class` (0-based among the evaluated
    /// classes): `label` holds 0/1 (any non-zero counts as 1), `prob` the predicted probabilities.
    /// Mismatched lengths or an out-of-range class are errors.
    pub fn add(&mut self, class: usize, label: &[u8], prob: &[f32]) -> Result<(), TrainDataError> {
        if class + 1 >= self.n {
            return Err(TrainDataError::OutOfRange {
                field: "class",
                value: class.to_string(),
                expected: "below the number of evaluated classes",
            });
        }
        if label.len() != prob.len() {
            return Err(TrainDataError::OutOfRange {
                field: "prediction length",
                value: format!("{} (label has {})", prob.len(), label.len()),
                expected: "the label's length",
            });
        }
        let c = class + 1;
        let (mut tp, mut fp, mut fn_, mut tn) = (0u64, 0u64, 0u64, 0u64);
        for (&l, &p) in label.iter().zip(prob) {
            match (l != 0, p >= THRESHOLD) {
                (true, true) => tp += 1,
                (false, true) => fp += 1,
                (true, false) => fn_ += 1,
                (false, false) => tn += 1,
            }
        }
        let n = self.n;
        self.counts[c * n + c] += tp;
        self.counts[c] += fp; // truth 0, predicted c
        self.counts[c * n] += fn_; // truth c, predicted 0
        self.counts[0] += tn;
        Ok(())
    }

    /// Add a whole matrix (e.g. from another thread).
    pub fn merge(&mut self, other: &ConfusionMatrix) {
        if other.n == self.n {
            for (a, b) in self.counts.iter_mut().zip(&other.counts) {
                *a += b;
            }
        }
    }

    /// IoU of every class including background at index 0; `None` where the union is empty.
    pub fn iou_all(&self) -> Vec<Option<f64>> {
        let n = self.n;
        (0..n)
            .map(|c| {
                let diag = self.counts[c * n + c];
                let row: u64 = (0..n).map(|j| self.counts[c * n + j]).sum();
                let col: u64 = (0..n).map(|i| self.counts[i * n + c]).sum();
                let union = row + col - diag;
                (union > 0).then(|| diag as f64 / union as f64)
            })
            .collect()
    }

    /// IoU of the evaluated classes (0-based), background excluded.
    pub fn per_class_iou(&self) -> Vec<Option<f64>> {
        self.iou_all().into_iter().skip(1).collect()
    }

    /// Mean IoU over the evaluated classes with a non-empty union; `None` when there is none.
    pub fn miou(&self) -> Option<f64> {
        mean_some(&self.per_class_iou())
    }

    /// Foreground/background IoU: mean of the IoU of "any class" and of background.
    pub fn fb_iou(&self) -> Option<f64> {
        let n = self.n;
        let bb = self.counts[0];
        let bf: u64 = (1..n).map(|j| self.counts[j]).sum();
        let fb: u64 = (1..n).map(|i| self.counts[i * n]).sum();
        let ff: u64 = (1..n)
            .flat_map(|i| (1..n).map(move |j| (i, j)))
            .map(|(i, j)| self.counts[i * n + j])
            .sum();
        let bg = (bb + bf + fb > 0).then(|| bb as f64 / (bb + bf + fb) as f64);
        let fg = (ff + bf + fb > 0).then(|| ff as f64 / (ff + bf + fb) as f64);
        mean_some(&[bg, fg])
    }
}

fn mean_some(v: &[Option<f64>]) -> Option<f64> {
    let vals: Vec<f64> = v.iter().flatten().copied().collect();
    (!vals.is_empty()).then(|| vals.iter().sum::<f64>() / vals.len() as f64)
}

/// One evaluation sample's bookkeeping.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalItem {
    /// Class of the target (index into the set's classes: the confusion-matrix class).
    pub class: usize,
    /// What to render.
    pub spec: CollageSpec,
    /// Seed of the mask noise for this sample.
    pub mask_seed: u64,
}

/// `count` samples from `seed`: sample `i` targets identity `targets[i mod n].0`, counted in
/// confusion class `targets[i mod n].1`; its 1-4 others are drawn from the whole set, other
/// classes first.
fn plan(
    generator: &CollageGenerator,
    set: &TextureSet,
    targets: &[(usize, usize)],
    count: usize,
    seed: u64,
) -> Vec<EvalItem> {
    let mut rng = Rng::new(seed);
    let c = generator.config();
    let span = c.max_textures - c.min_textures + 1;
    (0..count)
        .map(|i| {
            let (target, class) = targets[i % targets.len()];
            let k = c.min_textures + rng.below(span);
            let others = generator.draw_others(set, target, k - 1, None, &mut rng);
            let spec = generator.spec_for(set, target, &others, &mut rng);
            EvalItem {
                class,
                spec,
                mask_seed: rng.next_u64(),
            }
        })
        .collect()
}

/// The fixed evaluation set of the DTD protocol over a set of held-out classes.
#[derive(Debug, Clone)]
pub struct EvalSampler {
    items: Vec<EvalItem>,
    generator: CollageGenerator,
    class_names: Vec<String>,
}

impl EvalSampler {
    /// Plan `samples` samples (default: one per image of `set`, the protocol's count) over `set`,
    /// which must be loaded in [`LabelMode::Class`] with only the held-out classes. Deterministic
    /// for `seed`.
    pub fn new(
        set: &TextureSet,
        cfg: CollageConfig,
        samples: Option<usize>,
        seed: u64,
    ) -> Result<Self, TrainDataError> {
        if set.mode != LabelMode::Class {
            return Err(TrainDataError::OutOfRange {
                field: "label mode",
                value: "identity".into(),
                expected: "class mode for the DTD protocol",
            });
        }
        let generator = CollageGenerator::new(cfg)?;
        let n_classes = set.identities.len();
        if n_classes < 2 {
            return Err(TrainDataError::TooFewTextures { found: n_classes });
        }
        // In class mode identity i is class i: sample i targets class i mod C.
        let targets: Vec<(usize, usize)> = (0..n_classes)
            .map(|i| (i, set.identities[i].class))
            .collect();
        let count = samples.unwrap_or(set.images.len());
        Ok(Self {
            items: plan(&generator, set, &targets, count, seed),
            generator,
            class_names: set.classes.clone(),
        })
    }

    /// A fixed evaluation set over chosen target identities of any set (either label mode):
    /// sample `i` targets `targets[i mod n].0` and is counted in confusion class
    /// `targets[i mod n].1` (an index into `class_names`); the other 1-4 textures are drawn
    /// from the whole set, identities of other classes first ([`CollageGenerator::draw_others`]).
    /// Default count: one sample per target. Used for real floor photos, whose reference is a
    /// disjoint half of the same photo ([`TextureSet::split_halves`]) and whose other regions are
    /// other real photos, other floors included.
    pub fn for_targets(
        set: &TextureSet,
        cfg: CollageConfig,
        targets: &[(usize, usize)],
        class_names: Vec<String>,
        samples: Option<usize>,
        seed: u64,
    ) -> Result<Self, TrainDataError> {
        let generator = CollageGenerator::new(cfg)?;
        if set.identities.len() < 2 || targets.is_empty() {
            return Err(TrainDataError::TooFewTextures {
                found: set.identities.len().min(targets.len()),
            });
        }
        if let Some(&(t, c)) = targets
            .iter()
            .find(|&&(t, c)| t >= set.identities.len() || c >= class_names.len())
        {
            return Err(TrainDataError::OutOfRange {
                field: "evaluation target",
                value: format!("identity {t}, class {c}"),
                expected: "an identity of the set and a class index below class_names.len()",
            });
        }
        let count = samples.unwrap_or(targets.len());
        Ok(Self {
            items: plan(&generator, set, targets, count, seed),
            generator,
            class_names,
        })
    }

    /// The collage kind of the samples.
    pub fn kind(&self) -> super::collage::CollageKind {
        self.generator.config().kind
    }

    /// Names of the confusion-matrix classes, in order.
    pub fn class_names(&self) -> &[String] {
        &self.class_names
    }

    /// The protocol's collage options: Voronoi (as the authors' released loader), no augmentation.
    pub fn protocol_config(size: usize) -> CollageConfig {
        CollageConfig::evaluation(
            super::collage::CollageKind::Voronoi,
            size,
            super::augment::SmallImage::MirrorTile,
        )
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The planned samples.
    pub fn items(&self) -> &[EvalItem] {
        &self.items
    }

    /// Render sample `i` into `out` (same result on every call); returns its class.
    pub fn render(&mut self, set: &TextureSet, i: usize, out: &mut Collage) -> Option<usize> {
        let item = self.items.get(i)?.clone();
        let mut rng = Rng::new(item.mask_seed);
        self.generator.render(set, item.spec, &mut rng, out);
        Some(item.class)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_made_iou() {
        // Class 0: label 4 px on, prediction hits 2 of them and adds 2 false positives.
        let mut cm = ConfusionMatrix::new(2);
        let label = [1u8, 1, 1, 1, 0, 0, 0, 0];
        let pred = [0.9f32, 0.5, 0.4, 0.0, 0.7, 0.6, 0.1, 0.0];
        cm.add(0, &label, &pred).unwrap();
        // TP 2, FN 2, FP 2 -> 2 / 6.
        let iou = cm.per_class_iou();
        assert!((iou[0].unwrap() - 2.0 / 6.0).abs() < 1e-12);
        assert_eq!(iou[1], None);
        // Class 1: perfect on 3 pixels, in two samples accumulated (not averaged per sample).
        cm.add(1, &[1, 1, 0], &[1.0, 1.0, 0.0]).unwrap();
        cm.add(1, &[1, 0, 0], &[0.2, 0.0, 0.0]).unwrap();
        // TP 2, FN 1, FP 0 -> 2 / 3 (per-sample mean would be (1 + 0) / 2).
        let iou = cm.per_class_iou();
        assert!((iou[1].unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert!((cm.miou().unwrap() - (2.0 / 6.0 + 2.0 / 3.0) / 2.0).abs() < 1e-12);
        // Background row/column: TN = 2 + 1 + 2 = 5, FP into bg column... bg IoU = 5 / (5 + 2 + 3).
        let bg = cm.iou_all()[0].unwrap();
        assert!((bg - 5.0 / 10.0).abs() < 1e-12);
    }

    #[test]
    fn threshold_is_inclusive_and_errors_are_reported() {
        let mut cm = ConfusionMatrix::new(1);
        cm.add(0, &[1], &[0.5]).unwrap();
        assert_eq!(cm.count(1, 1), 1);
        assert!(cm.add(1, &[1], &[0.5]).is_err());
        assert!(cm.add(0, &[1, 0], &[0.5]).is_err());
    }

    #[test]
    fn all_target_prediction_scores_the_target_fraction() {
        // Predicting "all target" gives IoU = label fraction for that class.
        let mut cm = ConfusionMatrix::new(1);
        let label: Vec<u8> = (0..100).map(|i| u8::from(i < 30)).collect();
        cm.add(0, &label, &[1.0; 100]).unwrap();
        assert!((cm.miou().unwrap() - 0.3).abs() < 1e-12);
        let mut merged = ConfusionMatrix::new(1);
        merged.merge(&cm);
        assert_eq!(merged, cm);
        assert!(cm.fb_iou().is_some());
    }
}
