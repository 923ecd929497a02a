//! Self-supervised training data: texture datasets, Perlin-noise and Voronoi collages, light
//! augmentation, and the evaluation metric of the DTD protocol.
//!
//! * [`dataset`]: folders of class folders (`images/<class>/<file>` as in DTD, or
//!   `shared/textures/ambientcg/<Material>/*.png`), decoded once into memory as RGB8; named DTD folds;
//!   class mode or identity mode (each image its own texture).
//! * [`perlin`]: the Perlin-noise mask of the MOSTS paper (noise grid, threshold, resize, 7x7 blur).
//! * [`augment`]: random square views of a texture (crop at native resolution, scale, flips,
//!   90-degree rotations, brightness), sampled straight into the output buffer.
//! * [`collage`]: query / reference / label triples from 2-5 textures, seeded and reproducible bit
//!   for bit for a seed (only [`crate::util::rng::Rng`] is used).
//! * [`metrics`]: the authors' confusion-matrix mIoU (threshold 0.5, background excluded) and the
//!   evaluation sampler of the DTD protocol.
//!
//! Images are row-major, top-left origin, RGB8 interleaved; labels are one byte per pixel, 1 for the
//! target texture and 0 elsewhere (PNG files written by `mosts collage` store 0/255).

pub mod augment;
pub mod checkpoint;
pub mod collage;
pub mod committed;
pub mod dataset;
pub mod featspace;
pub mod frozen;
pub mod grad;
pub mod head;
#[cfg(test)]
mod head_tests;
pub mod log;
pub mod loss;
pub mod metrics;
pub mod optim;
pub mod params;
pub mod perlin;
pub mod realsets;
pub mod rooms;
pub mod run;
pub mod trainer;

use std::path::PathBuf;

/// Errors of the training-data subsystem.
#[derive(Debug, thiserror::Error)]
pub enum TrainDataError {
    /// The texture folder does not exist or is not a directory.
    #[error("texture folder {path} does not exist or is not a directory")]
    MissingFolder {
        /// The folder.
        path: PathBuf,
    },
    /// A folder could not be listed.
    #[error("cannot list folder {path}: {source}")]
    Io {
        /// The folder.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// No readable image was found (after the class selection).
    #[error("no readable texture images under {path} ({detail})")]
    Empty {
        /// The folder.
        path: PathBuf,
        /// What was selected or skipped.
        detail: String,
    },
    /// A class named in a selection is not in the dataset.
    #[error("class {name:?} is not among the classes of {path} (found: {found})")]
    UnknownClass {
        /// The requested class.
        name: String,
        /// The dataset folder.
        path: PathBuf,
        /// Some of the classes that are there.
        found: String,
    },
    /// A fold name that is not one of the built-in folds.
    #[error("unknown fold {name:?}: expected dtd0, dtd1, dtd2 or dtd3")]
    UnknownFold {
        /// The name as given.
        name: String,
    },
    /// A configuration value outside its range.
    #[error("collage option {field} = {value} is out of range: {expected}")]
    OutOfRange {
        /// The option.
        field: &'static str,
        /// The offending value.
        value: String,
        /// What would be accepted.
        expected: &'static str,
    },
    /// Too few textures to make a collage.
    #[error("a collage needs at least 2 texture identities, the dataset has {found}")]
    TooFewTextures {
        /// Identities available.
        found: usize,
    },
    /// Writing an output file failed.
    #[error("cannot write {path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}
