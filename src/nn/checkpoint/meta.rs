//! The `mosts.*` safetensors metadata contract, and guessing kind and backbone from tensor names.
//!
//! Keys (all values are strings, as safetensors requires):
//! * `mosts.kind`: `model` (a whole MOSTS network) or `backbone` (an ImageNet feature extractor).
//! * `mosts.backbone`: `mobilenetv3-large`, `mobilenetv2` or `efficientnet-lite0`.
//! * `mosts.input_size`: square input side in pixels (`256`).
//! * `mosts.mean`, `mosts.std`: `r,g,b` applied after dividing by 255; both absent means RGB/255
//!   with no normalisation (the MOSTS authors' convention).
//! * `mosts.source`: file name the tensors came from.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

/// What a file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A whole MOSTS network (backbone + head).
    Model,
    /// A backbone alone (feature extractor, typically ImageNet-pretrained).
    Backbone,
}

impl Kind {
    /// The metadata spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Model => "model",
            Kind::Backbone => "backbone",
        }
    }
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Kind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "model" => Ok(Kind::Model),
            "backbone" => Ok(Kind::Backbone),
            other => Err(format!("unknown kind `{other}` (model, backbone)")),
        }
    }
}

/// The backbone families the engine knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backbone {
    /// MobileNetV3-Large (the authors' choice).
    MobileNetV3Large,
    /// torchvision MobileNetV2.
    MobileNetV2,
    /// EfficientNet-Lite0.
    EfficientNetLite0,
}

impl Backbone {
    /// The metadata spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Backbone::MobileNetV3Large => "mobilenetv3-large",
            Backbone::MobileNetV2 => "mobilenetv2",
            Backbone::EfficientNetLite0 => "efficientnet-lite0",
        }
    }
}

impl fmt::Display for Backbone {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Backbone {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "mobilenetv3-large" => Ok(Backbone::MobileNetV3Large),
            "mobilenetv2" => Ok(Backbone::MobileNetV2),
            "efficientnet-lite0" => Ok(Backbone::EfficientNetLite0),
            other => Err(format!(
                "unknown backbone `{other}` (mobilenetv3-large, mobilenetv2, efficientnet-lite0)"
            )),
        }
    }
}

/// Guess kind and backbone from tensor names (either may be `None` when the names do not say).
///
/// * MOSTS (authors' layout): `encode.mbnet_layer*` -> MobileNetV3-Large; head tensors
///   (`encode_texture*`, `embedding*`, `decode*`, `ca.*`) make it a model, else a backbone.
/// * torchvision: `features.N.conv.*` -> MobileNetV2, `features.N.block.*` up to `features.16`
///   -> MobileNetV3-Large (Small, which stops at `features.12`, is not recognised).
/// * `_conv_stem.*` and `_blocks.*` -> EfficientNet-Lite0.
pub fn detect<'a>(
    names: impl IntoIterator<Item = &'a str> + Clone,
) -> (Option<Kind>, Option<Backbone>) {
    let any = |f: &dyn Fn(&str) -> bool| names.clone().into_iter().any(f);
    let head = any(&|n| {
        n.starts_with("encode_texture")
            || n.starts_with("embedding")
            || n.starts_with("decode")
            || n.starts_with("ca.")
    });
    let backbone = if any(&|n| n.starts_with("encode.mbnet_layer")) {
        Some(Backbone::MobileNetV3Large)
    } else if any(&|n| n.starts_with("_conv_stem.")) && any(&|n| n.starts_with("_blocks.")) {
        Some(Backbone::EfficientNetLite0)
    } else if any(&|n| n.starts_with("features.") && n.contains(".block.")) {
        // torchvision MobileNetV3: Large has features.0..16, Small only features.0..12.
        any(&|n| n.starts_with("features.16.")).then_some(Backbone::MobileNetV3Large)
    } else if any(&|n| n.starts_with("features.") && n.contains(".conv.")) {
        Some(Backbone::MobileNetV2)
    } else {
        None
    };
    let kind = if head {
        Some(Kind::Model)
    } else if backbone.is_some() {
        Some(Kind::Backbone)
    } else {
        None
    };
    (kind, backbone)
}

/// The `mosts.*` metadata of a converted or trained file.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelMeta {
    /// Model or backbone.
    pub kind: Kind,
    /// Backbone family.
    pub backbone: Backbone,
    /// Square input side in pixels.
    pub input_size: u32,
    /// Per-channel mean (after /255), `None` = no normalisation.
    pub mean: Option<[f32; 3]>,
    /// Per-channel std (after /255), `None` = no normalisation.
    pub std: Option<[f32; 3]>,
    /// Name of the file the tensors came from.
    pub source: String,
}

fn rgb_string(v: [f32; 3]) -> String {
    format!("{},{},{}", v[0], v[1], v[2])
}

/// Parse `r,g,b` (three finite numbers), as in `mosts.mean` and `--mean`.
pub fn parse_rgb(s: &str) -> Result<[f32; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!("`{s}` is not three comma-separated numbers"));
    }
    let mut out = [0f32; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse::<f32>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("`{p}` in `{s}` is not a finite number"))?;
    }
    Ok(out)
}

impl ModelMeta {
    /// Check ranges: input size 32..=4096, mean and std given together, std > 0.
    pub fn validate(&self) -> Result<(), String> {
        if !(32..=4096).contains(&self.input_size) {
            return Err(format!("input size {} outside 32..=4096", self.input_size));
        }
        match (self.mean, self.std) {
            (None, None) => Ok(()),
            (Some(_), Some(s)) if s.iter().all(|&x| x > 0.0) => Ok(()),
            (Some(_), Some(s)) => Err(format!("std {s:?} must be positive")),
            _ => Err("mean and std must be given together".into()),
        }
    }

    /// As safetensors metadata.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert("mosts.kind".into(), self.kind.to_string());
        m.insert("mosts.backbone".into(), self.backbone.to_string());
        m.insert("mosts.input_size".into(), self.input_size.to_string());
        if let (Some(mean), Some(std)) = (self.mean, self.std) {
            m.insert("mosts.mean".into(), rgb_string(mean));
            m.insert("mosts.std".into(), rgb_string(std));
        }
        m.insert("mosts.source".into(), self.source.clone());
        m
    }

    /// From safetensors metadata (`mosts.kind`, `mosts.backbone` and `mosts.input_size` required).
    pub fn from_map(m: &BTreeMap<String, String>) -> Result<ModelMeta, String> {
        let get = |k: &str| {
            m.get(k)
                .ok_or_else(|| format!("metadata key `{k}` missing"))
        };
        let input_size = get("mosts.input_size")?;
        let meta = ModelMeta {
            kind: get("mosts.kind")?.parse()?,
            backbone: get("mosts.backbone")?.parse()?,
            input_size: input_size
                .parse()
                .map_err(|_| format!("mosts.input_size `{input_size}` is not an integer"))?,
            mean: m.get("mosts.mean").map(|s| parse_rgb(s)).transpose()?,
            std: m.get("mosts.std").map(|s| parse_rgb(s)).transpose()?,
            source: m.get("mosts.source").cloned().unwrap_or_default(),
        };
        meta.validate()?;
        Ok(meta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detection() {
        assert_eq!(
            detect(["encode.mbnet_layer1.0.0.weight", "decode2.0.weight"]),
            (Some(Kind::Model), Some(Backbone::MobileNetV3Large))
        );
        assert_eq!(
            detect(["encode.mbnet_layer1.0.0.weight"]),
            (Some(Kind::Backbone), Some(Backbone::MobileNetV3Large))
        );
        assert_eq!(
            detect([
                "features.0.0.weight",
                "features.1.conv.0.0.weight",
                "classifier.1.weight"
            ]),
            (Some(Kind::Backbone), Some(Backbone::MobileNetV2))
        );
        assert_eq!(
            detect(["features.1.block.0.0.weight", "features.16.0.weight"]),
            (Some(Kind::Backbone), Some(Backbone::MobileNetV3Large))
        );
        assert_eq!(
            detect(["_conv_stem.weight", "_blocks.0._bn1.weight"]),
            (Some(Kind::Backbone), Some(Backbone::EfficientNetLite0))
        );
        assert_eq!(detect(["fc.weight"]), (None, None));
        assert_eq!(
            detect(["features.1.block.0.0.weight", "features.12.0.weight"]),
            (None, None)
        );
    }

    #[test]
    fn metadata_round_trip() {
        let m = ModelMeta {
            kind: Kind::Backbone,
            backbone: Backbone::MobileNetV2,
            input_size: 256,
            mean: Some([0.485, 0.456, 0.406]),
            std: Some([0.229, 0.224, 0.225]),
            source: "x.pth".into(),
        };
        let map = m.to_map();
        assert_eq!(map["mosts.mean"], "0.485,0.456,0.406");
        assert_eq!(ModelMeta::from_map(&map), Ok(m));
        assert!(parse_rgb("1,2").is_err());
        assert!(parse_rgb("1,nan,2").is_err());
        let bad = ModelMeta {
            kind: Kind::Model,
            backbone: Backbone::MobileNetV2,
            input_size: 256,
            mean: Some([0.0; 3]),
            std: None,
            source: String::new(),
        };
        assert!(bad.validate().is_err());
    }
}
