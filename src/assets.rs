//! Files embedded in the binary so that the one executable is the whole deployment: the default
//! MOSTS model and the default reference floor image.
//!
//! `build.rs` embeds `fixtures/models/default.safetensors` and `fixtures/references/default.png`
//! when they exist in the source tree; a build without them still works, and commands that need a
//! model or reference then ask for one on the command line or in the config.

use std::path::{Path, PathBuf};

use crate::nn::weights::WeightStore;
use crate::nn::{Engine, EngineOptions, NnError};

/// The default MOSTS model (safetensors bytes), when this build embeds one.
pub fn default_model() -> Option<&'static [u8]> {
    #[cfg(mosts_default_model)]
    {
        Some(include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/fixtures/models/default.safetensors"
        )))
    }
    #[cfg(not(mosts_default_model))]
    {
        None
    }
}

/// The default reference floor image (PNG bytes), when this build embeds one.
pub fn default_reference_png() -> Option<&'static [u8]> {
    #[cfg(mosts_default_reference)]
    {
        Some(include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/fixtures/references/default.png"
        )))
    }
    #[cfg(not(mosts_default_reference))]
    {
        None
    }
}

/// The name under which the embedded model is reported in logs and errors.
pub const DEFAULT_MODEL_NAME: &str = "<embedded fixtures/models/default.safetensors>";
/// The name under which the embedded reference is reported in logs and errors.
pub const DEFAULT_REFERENCE_NAME: &str = "<embedded fixtures/references/default.png>";

/// Why a model or reference could not be had.
#[derive(Debug, thiserror::Error)]
pub enum AssetError {
    /// No file was given and this build embeds no default model.
    #[error(
        "no model given and this build embeds no default model \
         (fixtures/models/default.safetensors was absent at build time): pass --model FILE"
    )]
    NoModel,
    /// No file was given and this build embeds no default reference.
    #[error(
        "no reference image given and this build embeds no default reference \
         (fixtures/references/default.png was absent at build time): pass --reference FILE"
    )]
    NoReference,
    /// The model file (or the embedded model) is unusable.
    #[error(transparent)]
    Model(#[from] NnError),
    /// The reference image could not be read or decoded.
    #[error("reference image {path}: {message}")]
    Reference {
        /// The file (or the embedded name).
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Load the model at `path`, or the embedded default when `path` is `None`.
pub fn load_engine(path: Option<&Path>, options: &EngineOptions) -> Result<Engine, AssetError> {
    match path {
        Some(p) => Ok(Engine::load_with(p, options)?),
        None => {
            let bytes = default_model().ok_or(AssetError::NoModel)?;
            let store = WeightStore::from_bytes(bytes, Path::new(DEFAULT_MODEL_NAME))?;
            Ok(Engine::from_store(store, options)?)
        }
    }
}

/// The name a model source is reported under: the path, or [`DEFAULT_MODEL_NAME`].
pub fn model_name(path: Option<&Path>) -> String {
    path.map_or_else(
        || DEFAULT_MODEL_NAME.to_string(),
        |p| p.display().to_string(),
    )
}

/// Read the reference image at `path` as RGB8, or the embedded default when `path` is `None`.
pub fn load_reference(path: Option<&Path>) -> Result<image::RgbImage, AssetError> {
    let (img, name) = match path {
        Some(p) => (image::open(p), p.to_path_buf()),
        None => {
            let bytes = default_reference_png().ok_or(AssetError::NoReference)?;
            (
                image::load_from_memory_with_format(bytes, image::ImageFormat::Png),
                PathBuf::from(DEFAULT_REFERENCE_NAME),
            )
        }
    };
    img.map(|i| i.to_rgb8()).map_err(|e| AssetError::Reference {
        path: name,
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_reference_file_names_the_file() {
        let err = load_reference(Some(Path::new("/nonexistent/ref.png"))).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/ref.png"), "{err}");
    }

    #[test]
    fn embedded_defaults_are_reported_honestly() {
        match default_model() {
            Some(b) => assert!(!b.is_empty()),
            None => assert!(matches!(
                load_engine(None, &EngineOptions::default()),
                Err(AssetError::NoModel)
            )),
        }
        match default_reference_png() {
            Some(_) => assert!(load_reference(None).is_ok()),
            None => assert!(matches!(load_reference(None), Err(AssetError::NoReference))),
        }
    }
}
