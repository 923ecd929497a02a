//! Texture evaluation by the authors' DTD protocol, on any texture folder.
//!
//! Input: a [`TextureSet`] holding only the held-out classes, loaded in [`LabelMode::Class`]
//! (the reference is another image of the target class); a [`Predictor`]. The evaluation set is
//! [`EvalSampler`]'s (sample `i` targets class `i mod C`, the other 1-4 textures come from the
//! held-out classes too, everything from one seed; default count: one sample per image). Each
//! sample's reference is set, its query predicted at the collage size and added to a per-class
//! confusion matrix at threshold 0.5 ([`ConfusionMatrix`]); the report gives per-class IoU
//! (TP / (TP + FP + FN) over all samples of the class) and mIoU over the classes, background
//! excluded.
//!
//! Collages for evaluation ([`protocol_collage_config`]): no augmentation, and images smaller than
//! the collage stretched to fit ([`SmallImage::Upscale`]): a 128 px ambientCG tile becomes the
//! whole 256 px layer, as the authors resize every image to 256 x 256. Voronoi collages are the
//! authors' evaluation collages; Perlin ones are available too.
//!
//! Samples are split over `threads` workers, each with its own copy of the predictor and the
//! sampler; the confusion matrices are summed, so the result does not depend on the thread count.

use super::predictor::Predictor;
use super::EvalError;
use crate::train::augment::SmallImage;
use crate::train::collage::{Collage, CollageConfig, CollageKind};
use crate::train::dataset::{LabelMode, TextureSet};
use crate::train::metrics::{ConfusionMatrix, EvalSampler};

/// The evaluation collages: `kind` at `size` px, 2-5 textures, no augmentation, small images
/// stretched to the collage.
pub fn protocol_collage_config(kind: CollageKind, size: usize) -> CollageConfig {
    CollageConfig::evaluation(kind, size, SmallImage::Upscale)
}

/// Options of [`evaluate_textures`].
#[derive(Debug, Clone)]
pub struct TextureEvalOptions {
    /// How collages are made ([`protocol_collage_config`] for the protocol).
    pub collage: CollageConfig,
    /// Number of samples; `None`: one per image of the set (the protocol's count).
    pub samples: Option<usize>,
    /// Seed of the evaluation set.
    pub seed: u64,
    /// Worker threads (each runs one sample at a time).
    pub threads: usize,
}

/// Result of a texture evaluation.
#[derive(Debug, Clone)]
pub struct TextureReport {
    /// The evaluated classes, in confusion-matrix order.
    pub classes: Vec<String>,
    /// IoU of each class; `None` when its union is empty.
    pub per_class: Vec<Option<f64>>,
    /// Mean IoU over the classes with a non-empty union.
    pub miou: Option<f64>,
    /// Mean of foreground and background IoU.
    pub fb_iou: Option<f64>,
    /// Samples evaluated.
    pub samples: usize,
    /// Mean fraction of query pixels that show the target.
    pub mean_target_fraction: f64,
    /// The accumulated confusion matrix.
    pub confusion: ConfusionMatrix,
}

impl TextureReport {
    /// The JSON report: `{"miou", "per_class": {class: iou}, "samples", "model", "kind", ...}`.
    pub fn to_json(
        &self,
        model: &str,
        method: &str,
        kind: CollageKind,
        seed: u64,
    ) -> serde_json::Value {
        let per_class: serde_json::Map<String, serde_json::Value> = self
            .classes
            .iter()
            .zip(&self.per_class)
            .map(|(c, v)| (c.clone(), serde_json::json!(v)))
            .collect();
        serde_json::json!({
            "miou": self.miou,
            "per_class": per_class,
            "samples": self.samples,
            "model": model,
            "method": method,
            "kind": kind.to_string(),
            "seed": seed,
            "fb_iou": self.fb_iou,
            "mean_target_fraction": self.mean_target_fraction,
        })
    }
}

/// Run the protocol on `set` (held-out classes only, class mode) with `predictor`.
pub fn evaluate_textures(
    set: &TextureSet,
    opts: &TextureEvalOptions,
    predictor: &Predictor,
) -> Result<TextureReport, EvalError> {
    if set.mode != LabelMode::Class {
        return Err(EvalError::OutOfRange {
            field: "label mode",
            value: "identity".into(),
            expected: "class mode: the reference is another image of the target class",
        });
    }
    let sampler = EvalSampler::new(set, opts.collage.clone(), opts.samples, opts.seed)?;
    evaluate_sampler(set, &sampler, opts.threads, predictor)
}

/// Run a planned evaluation set ([`EvalSampler`], any label mode) with `predictor` on `threads`
/// workers; classes are the sampler's.
pub fn evaluate_sampler(
    set: &TextureSet,
    sampler: &EvalSampler,
    threads: usize,
    predictor: &Predictor,
) -> Result<TextureReport, EvalError> {
    let n = sampler.len();
    let threads = threads.clamp(1, 64).min(n.max(1));
    let classes = sampler.class_names().len();
    let results: Vec<Result<(ConfusionMatrix, f64), EvalError>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let mut sampler = sampler.clone();
                let mut predictor = predictor.clone();
                s.spawn(move || {
                    let mut cm = ConfusionMatrix::new(classes);
                    let mut collage = Collage::default();
                    let mut prob = Vec::new();
                    let mut fraction = 0.0f64;
                    for i in (t..n).step_by(threads) {
                        let Some(class) = sampler.render(set, i, &mut collage) else {
                            continue;
                        };
                        let side = collage.size;
                        prob.resize(side * side, 0.0);
                        predictor.set_reference(&collage.reference, side, side)?;
                        predictor.predict(&collage.query, side, side, side, side, &mut prob)?;
                        cm.add(class, &collage.label, &prob)?;
                        fraction += collage.target_fraction() as f64;
                    }
                    Ok((cm, fraction))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    let mut confusion = ConfusionMatrix::new(classes);
    let mut fraction = 0.0;
    for r in results {
        let (cm, f) = r?;
        confusion.merge(&cm);
        fraction += f;
    }
    Ok(TextureReport {
        classes: sampler.class_names().to_vec(),
        per_class: confusion.per_class_iou(),
        miou: confusion.miou(),
        fb_iou: confusion.fb_iou(),
        samples: n,
        mean_target_fraction: fraction / n.max(1) as f64,
        confusion,
    })
}
