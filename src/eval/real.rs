//! Evaluation on the real held-out photos ([`crate::train::realsets`]): `fabric3` (three
//! held-out fabric classes, DTD protocol), `floors3` (held-out floor photos by class, DTD
//! protocol) and `floor-same` (a held-out floor photo as target, the other half of the same photo
//! as reference, other real photos around it). None of these files is ever trained on.

use std::path::Path;

use super::predictor::Predictor;
use super::textures::{evaluate_sampler, TextureReport};
use super::EvalError;
use crate::train::collage::CollageKind;
use crate::train::realsets::{load_real_validation, RealValOptions};

/// One real set's result.
#[derive(Debug, Clone)]
pub struct RealReport {
    /// Set name.
    pub name: &'static str,
    /// Its collage kind.
    pub kind: CollageKind,
    /// Its report (per-class IoU, mIoU).
    pub report: TextureReport,
}

/// Evaluate `predictor` on every real held-out set under `root` (`../shared/textures`).
pub fn evaluate_real(
    root: &Path,
    opts: RealValOptions,
    threads: usize,
    predictor: &Predictor,
) -> Result<Vec<RealReport>, EvalError> {
    let sets = load_real_validation(root, opts)?;
    sets.iter()
        .map(|r| {
            Ok(RealReport {
                name: r.name,
                kind: r.sampler.kind(),
                report: evaluate_sampler(&r.set, &r.sampler, threads, predictor)?,
            })
        })
        .collect()
}
