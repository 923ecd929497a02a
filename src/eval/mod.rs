//! Evaluation: how well a segmenter finds the reference's texture.
//!
//! * [`textures`]: the authors' DTD protocol on any texture folder (collages whose textures all
//!   come from held-out classes, the reference another image of the target class, a fixed seed,
//!   threshold 0.5, per-class confusion over the whole set, background excluded, mIoU over the
//!   held-out classes), with [`AMBIENTCG_HOLDOUT`] as the project's standard hold-out list.
//! * [`baseline`]: the training-free baseline (cosine similarity of the query's backbone features
//!   with the reference's pooled features, thresholded) that every trained model must beat.
//! * [`real`]: the real held-out photo sets (fabric classes, floor photos) that training never
//!   sees, for every model and the baseline.
//! * [`das`]: drivable-area segmentation on a folder of (masked query, reference, label) triples
//!   laid out like the paper's ISOD set: mIoU over drivable and non-drivable, for the network
//!   behind the ground stage and for the ground plane alone.
//! * [`synthetic_das`]: such a folder made from the synthetic camera and the ground stage.
//!
//! What is evaluated is a [`Predictor`]: a MOSTS model, the baseline, or the trivial "every
//! pixel is the target" predictor. Images are RGB8 interleaved, row-major, top-left origin;
//! predictions are probabilities in [0, 1] at the label's size (a pixel is the target at
//! `p >= 0.5`, [`crate::train::metrics::THRESHOLD`]).
//!
//! This module sits on top, like the pipeline: it joins `train` (collages, metrics), `nn` (the
//! engine), `cloud` (the ground stage) and `ingest` (the synthetic camera), and none of them
//! knows it.

pub mod baseline;
pub mod das;
pub mod predictor;
pub mod real;
pub mod rgbd_das;
pub mod synthetic_das;
pub mod textures;

use std::path::{Path, PathBuf};

pub use baseline::{Baseline, BaselineConfig, BaselineFeatures, ThresholdRule};
pub use predictor::Predictor;

use crate::nn::{Engine, EngineOptions, NnError};
use crate::train::TrainDataError;

/// The project's standard held-out classes of `shared/textures/ambientcg/`: five visually
/// homogeneous material families that look unlike each other (grey asphalt, green grass, white
/// snow, speckled terrazzo, wood-grain floors; 157 tiles). Trainers must leave them out; texture
/// evaluations report mIoU over them. Folders such as Carpet, Tiles, Metal or Fabric were not
/// chosen: their tiles look nothing alike, so "another image of the class" is often no match.
pub use crate::train::realsets::AMBIENTCG_HOLDOUT;

/// Errors of the evaluation subsystem; each names the offending file or value.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// No model file was given and this build embeds none.
    #[error("no embedded default model in this build; pass --model")]
    NoDefaultModel,
    /// The network failed (loading, shapes).
    #[error(transparent)]
    Nn(#[from] NnError),
    /// Texture data or metric bookkeeping failed.
    #[error(transparent)]
    Data(#[from] TrainDataError),
    /// A file of a dataset is missing.
    #[error("{what} {path} is missing")]
    Missing {
        /// What the file is.
        what: &'static str,
        /// The file.
        path: PathBuf,
    },
    /// A file or folder could not be read.
    #[error("cannot read {path}: {message}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// Two images that must have the same size do not.
    #[error("{path} is {got_w}x{got_h}, expected {expected_w}x{expected_h} ({what})")]
    Size {
        /// The offending file.
        path: PathBuf,
        /// Why that size is expected.
        what: &'static str,
        /// Its width.
        got_w: usize,
        /// Its height.
        got_h: usize,
        /// Expected width.
        expected_w: usize,
        /// Expected height.
        expected_h: usize,
    },
    /// A file's content is malformed.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong (line, value).
        message: String,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// An option outside its range.
    #[error("{field} = {value} is out of range: {expected}")]
    OutOfRange {
        /// The option.
        field: &'static str,
        /// The value as given.
        value: String,
        /// What would be accepted.
        expected: &'static str,
    },
    /// The synthetic camera or the ground stage failed.
    #[error("{0}")]
    Stage(String),
}

/// The model to evaluate: the file at `path`, or the embedded default model when `path` is
/// `None` ([`crate::assets::load_engine`]); [`EvalError::NoDefaultModel`] when the build embeds none.
pub fn resolve_model(path: Option<&Path>, options: &EngineOptions) -> Result<Engine, EvalError> {
    use crate::assets::{load_engine, AssetError};
    match load_engine(path, options) {
        Ok(engine) => Ok(engine),
        Err(AssetError::Model(e)) => Err(e.into()),
        Err(_) => Err(EvalError::NoDefaultModel),
    }
}

/// Decode an image file to RGB8; errors name the file.
pub fn read_rgb8(path: &Path) -> Result<(Vec<u8>, usize, usize), EvalError> {
    if !path.is_file() {
        return Err(EvalError::Missing {
            what: "image",
            path: path.to_path_buf(),
        });
    }
    let img = crate::train::dataset::decode_rgb(path).map_err(|message| EvalError::Read {
        path: path.to_path_buf(),
        message,
    })?;
    Ok((img.data, img.width, img.height))
}

/// Decode an 8-bit single-channel image (a label or mask; colour images are converted to luma);
/// errors name the file.
pub fn read_gray8(path: &Path) -> Result<(Vec<u8>, usize, usize), EvalError> {
    if !path.is_file() {
        return Err(EvalError::Missing {
            what: "label",
            path: path.to_path_buf(),
        });
    }
    let img = crate::ingest::rgbd::open_limited(path)
        .map_err(|message| EvalError::Read {
            path: path.to_path_buf(),
            message,
        })?
        .to_luma8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok((img.into_raw(), w, h))
}

/// Write an 8-bit image (1 or 3 channels) as PNG; errors name the file.
pub fn write_png(
    path: &Path,
    data: &[u8],
    width: usize,
    height: usize,
    channels: usize,
) -> Result<(), EvalError> {
    let color = if channels == 3 {
        image::ExtendedColorType::Rgb8
    } else {
        image::ExtendedColorType::L8
    };
    image::save_buffer(path, data, width as u32, height as u32, color).map_err(|e| {
        EvalError::Write {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    })
}
