//! Files embedded in the binary so that the one executable is the whole deployment: the default
//! MOSTS model and the default reference floor image.
//!
//! `build.rs` embeds `fixtures/models/default.safetensors` and `fixtures/references/default.png`
//! when they exist in the source tree; a build without them still works, and commands that need a
//! model or reference then ask for one on the command line or in the config.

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
