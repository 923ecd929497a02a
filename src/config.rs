//! The one TOML configuration file of the service.
//!
//! Each subsystem owns its section type (with `#[serde(deny_unknown_fields, default)]`, a documented
//! `Default` and a `validate()`); this module only aggregates them, parses the file and reports errors
//! that name the file, the key and what is wrong. `deploy/mosts.toml` is the documented default file:
//! a test asserts that it parses to exactly [`Config::default`], and `mosts config --print-default`
//! prints it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The documented default configuration file, embedded at build time.
pub const DEFAULT_CONFIG_TOML: &str = include_str!("../deploy/mosts.toml");

/// Errors from reading or checking a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML, has an unknown key or a value of the wrong type.
    #[error("config file {path}: {message}")]
    Parse {
        /// The file (or `<string>`).
        path: PathBuf,
        /// The parser's message, which names the key and the line.
        message: String,
    },
    /// A value is outside its allowed range.
    #[error("config value {field} = {value} is out of range: {expected}")]
    OutOfRange {
        /// Dotted key, e.g. `ground.voxel_size_m`.
        field: String,
        /// The offending value as written.
        value: String,
        /// What would be accepted.
        expected: String,
    },
}

/// Check that `value` lies in `[lo, hi]` and is finite; `field` is the dotted key for the message.
pub fn check_range<T>(field: &str, value: T, lo: T, hi: T) -> Result<(), ConfigError>
where
    T: PartialOrd + std::fmt::Display + Copy,
{
    // `!(a <= b)` also rejects NaN for floats.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(value >= lo && value <= hi) {
        return Err(ConfigError::OutOfRange {
            field: field.to_string(),
            value: value.to_string(),
            expected: format!("between {lo} and {hi}"),
        });
    }
    Ok(())
}

/// The whole service configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The synthetic RGB-D camera (the embedded default source).
    pub synthetic: crate::ingest::synthetic::SyntheticConfig,
    /// IMU attitude estimation (pitch and roll for levelling).
    pub attitude: crate::ingest::attitude::AttitudeConfig,
    /// The ground-plane stage.
    pub ground: crate::cloud::GroundConfig,
    /// The network engine.
    pub network: crate::nn::NetworkConfig,
    /// iceoryx2 services: prefix, root path, queue sizes.
    pub publish: crate::publish::PublishConfig,
    /// The threaded pipeline: drops or backpressure, status period, latency windows.
    pub pipeline: crate::pipeline::PipelineConfig,
}

impl Config {
    /// Parse a TOML string; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_path_buf(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Read, parse and validate a file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Check every section's ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.synthetic.validate()?;
        self.attitude.validate()?;
        self.ground.validate()?;
        self.network.validate()?;
        self.publish.validate()?;
        self.pipeline.validate()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn documented_defaults_equal_code_defaults() {
        let parsed = Config::from_toml_str(DEFAULT_CONFIG_TOML, Path::new("deploy/mosts.toml"))
            .expect("deploy/mosts.toml parses");
        assert_eq!(parsed, Config::default());
    }

    #[test]
    fn unknown_key_is_named() {
        let err = Config::from_toml_str("[ground]\nno_such_key = 1\n", Path::new("x.toml"))
            .expect_err("unknown key rejected");
        let msg = err.to_string();
        assert!(
            msg.contains("x.toml") && msg.contains("no_such_key"),
            "{msg}"
        );
    }

    #[test]
    fn unknown_section_is_named() {
        let err = Config::from_toml_str("[nope]\n", Path::new("x.toml")).expect_err("rejected");
        assert!(err.to_string().contains("nope"), "{err}");
    }

    #[test]
    fn range_check_rejects_nan_and_outside() {
        assert!(check_range("a", f32::NAN, 0.0, 1.0).is_err());
        assert!(check_range("a", 2.0f32, 0.0, 1.0).is_err());
        assert!(check_range("a", 0.5f32, 0.0, 1.0).is_ok());
    }
}
