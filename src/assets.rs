//! Files embedded in the binary so that the one executable is the whole deployment: the default
//! MOSTS model and the default reference floor image.
//!
//! `build.rs` embeds `fixtures/models/default.safetensors` and `fixtures/references/default.png`
//! when they exist in the source tree; a build without them still works, and commands that need a
//! model or reference then ask for one on the command line or in the config.
//!
//! The default reference is made by our own code, [`render_synthetic_reference`] (`mosts reference
//! --synthetic`): the floor of the default synthetic room, rendered by the synthetic camera's
//! renderer looking straight down, at the network's input size. `tests/assets_reference.rs` checks
//! that the committed PNG is exactly what the code renders, so the two cannot drift apart.

use std::path::{Path, PathBuf};

use glam::Vec3;

use crate::ingest::synthetic::render::{Renderer, SensorModel, Targets};
use crate::ingest::synthetic::{class, CameraPose, Scene, SyntheticCamera, SyntheticConfig};
use crate::ingest::{IngestError, Intrinsics};
use crate::nn::weights::WeightStore;
use crate::nn::{Engine, EngineOptions, NnError};
use crate::util::rng::Rng;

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
    /// The synthetic camera could not be built (invalid `[synthetic]` configuration).
    #[error("synthetic reference: {0}")]
    Synthetic(#[from] IngestError),
    /// A reference view parameter is out of range.
    #[error("synthetic reference: {what} = {value} is out of range: {expected}")]
    ReferenceView {
        /// The parameter (`size`, `distance`).
        what: &'static str,
        /// Its value.
        value: String,
        /// What would be accepted.
        expected: &'static str,
    },
    /// No patch of the room's floor that large is free of walls and furniture shadows.
    #[error(
        "synthetic reference: no floor patch of {width_m:.2} x {height_m:.2} m free of walls and \
         furniture in the room of seed {seed}; use a smaller --distance-m"
    )]
    NoCleanFloor {
        /// The room's seed.
        seed: u64,
        /// Patch extent along world x, metres.
        width_m: f32,
        /// Patch extent along world y, metres.
        height_m: f32,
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
        Some(p) => (crate::ingest::rgbd::open_limited(p), p.to_path_buf()),
        None => {
            let bytes = default_reference_png().ok_or(AssetError::NoReference)?;
            (
                image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
                    .map_err(|e| e.to_string()),
                PathBuf::from(DEFAULT_REFERENCE_NAME),
            )
        }
    };
    img.map(|i| i.to_rgb8())
        .map_err(|message| AssetError::Reference {
            path: name,
            message,
        })
}

/// Side of the default reference image, pixels: the network's input size.
pub const REFERENCE_SIZE_PX: u32 = 256;

/// Distance from the virtual camera to the floor for the default reference, metres: about the
/// median depth of the floor in the synthetic camera's view at its mean height (0.6 m, rows from
/// 1.1 m to the 6 m range limit), so the texture has the scale the network sees in the query.
pub const REFERENCE_VIEW_DISTANCE_M: f32 = 1.5;

/// Stream of [`Rng::fork`] for the reference render's sensor noise (any fixed value).
const REFERENCE_RNG_STREAM: u64 = 0x2EFE_2E4C;

/// Render the floor of the synthetic room of `cfg` (its seed, textures and camera) as the camera
/// would see it from `distance_m` straight above, at `size_px` x `size_px`: the reference image of
/// the floor texture for that room.
///
/// The view uses the configured camera's field of view mapped onto the square image, as the
/// network sees a camera frame after the resize to its input (anisotropic for 848x480), and the
/// synthetic camera's own renderer (texture filtering, shading, sensor noise), in the same room
/// with the furniture and small objects taken out, over the patch nearest the room's centre that
/// shows no wall. The same configuration gives the same pixels.
pub fn render_synthetic_reference(
    cfg: &SyntheticConfig,
    size_px: u32,
    distance_m: f32,
) -> Result<image::RgbImage, AssetError> {
    if !(16..=2048).contains(&size_px) {
        return Err(AssetError::ReferenceView {
            what: "size",
            value: size_px.to_string(),
            expected: "16 to 2048 pixels",
        });
    }
    if !(distance_m.is_finite() && (0.1..=5.0).contains(&distance_m)) {
        return Err(AssetError::ReferenceView {
            what: "distance",
            value: distance_m.to_string(),
            expected: "0.1 to 5 metres",
        });
    }
    // The same room without furniture, objects and floor patches: the room's size and its floor
    // and wall textures are drawn before any object (patches from a stream of their own), so
    // only the objects (and their shadows) and the patches go.
    let camera = SyntheticCamera::new(&empty_room(cfg))?;
    let scene = camera.scene();
    let base = cfg.intrinsics();
    let side = size_px as f32;
    let k = Intrinsics {
        fx: base.fx * side / base.width as f32,
        fy: base.fy * side / base.height as f32,
        cx: side * 0.5,
        cy: side * 0.5,
        width: size_px,
        height: size_px,
    };
    // Looking straight down with yaw 0, image right is world -y and image down is world -x.
    let half_x = distance_m * (k.cy + 1.0) / k.fy;
    let half_y = distance_m * (k.cx + 1.0) / k.fx;
    let centre = clean_floor_patch(scene, half_x, half_y).ok_or(AssetError::NoCleanFloor {
        seed: cfg.seed,
        width_m: 2.0 * half_x,
        height_m: 2.0 * half_y,
    })?;
    let pose = CameraPose {
        position: Vec3::new(centre.0, centre.1, distance_m),
        yaw_rad: 0.0,
        pitch_rad: std::f32::consts::FRAC_PI_2,
        roll_rad: 0.0,
    };
    // Looking straight down there is no stereo occlusion shadow to model.
    let sensor = SensorModel {
        baseline_m: 0.0,
        ..SensorModel::from_config(cfg)
    };
    let n = (size_px * size_px) as usize;
    let mut color = vec![0u8; n * 3];
    let (mut depth, mut labels, mut instance) = (vec![0u16; n], vec![0u8; n], vec![0u8; n]);
    let mut rng = Rng::fork(cfg.seed, REFERENCE_RNG_STREAM);
    Renderer::new(size_px, size_px).render(
        scene,
        &pose,
        &k,
        &sensor,
        &mut rng,
        Targets {
            color: &mut color,
            depth: &mut depth,
            labels: &mut labels,
            instance: &mut instance,
        },
    );
    // The patch search keeps walls out of view; check it, so a wrong image is never returned.
    if let Some(i) = labels
        .iter()
        .position(|&l| l & !class::NO_DEPTH_FLAG != class::FLOOR)
    {
        return Err(AssetError::Reference {
            path: PathBuf::from("<synthetic>"),
            message: format!("pixel {i} of the rendered reference is not floor (internal error)"),
        });
    }
    image::RgbImage::from_raw(size_px, size_px, color).ok_or_else(|| AssetError::Reference {
        path: PathBuf::from("<synthetic>"),
        message: "render buffer size".into(),
    })
}

/// `cfg` with no tables, furniture, small objects or floor patches.
fn empty_room(cfg: &SyntheticConfig) -> SyntheticConfig {
    SyntheticConfig {
        table_count: 0,
        furniture_count: 0,
        small_object_count: 0,
        floor_patches_per_room: 0,
        ..cfg.clone()
    }
}

/// Centre (world x, y) of a floor patch of half extents `half_x` x `half_y` metres that lies
/// inside the room (5 cm from the walls) with no furniture shadow on it (none in an empty room;
/// checked all the same): the candidate on a 5 cm grid nearest the room's centre.
fn clean_floor_patch(scene: &Scene, half_x: f32, half_y: f32) -> Option<(f32, f32)> {
    const STEP_M: f32 = 0.05;
    const MARGIN_M: f32 = 0.05;
    const PROBE_M: f32 = 0.025;
    let (lo_x, hi_x) = (half_x + MARGIN_M, scene.size.x - half_x - MARGIN_M);
    let (lo_y, hi_y) = (half_y + MARGIN_M, scene.size.y - half_y - MARGIN_M);
    if lo_x > hi_x || lo_y > hi_y {
        return None;
    }
    let (nx, ny) = (
        ((hi_x - lo_x) / STEP_M) as usize + 1,
        ((hi_y - lo_y) / STEP_M) as usize + 1,
    );
    let mut candidates: Vec<(f32, f32)> = (0..ny)
        .flat_map(|iy| (0..nx).map(move |ix| (ix, iy)))
        .map(|(ix, iy)| (lo_x + ix as f32 * STEP_M, lo_y + iy as f32 * STEP_M))
        .collect();
    let mid = (scene.size.x * 0.5, scene.size.y * 0.5);
    let d2 = |c: &(f32, f32)| (c.0 - mid.0).powi(2) + (c.1 - mid.1).powi(2);
    candidates.sort_by(|a, b| d2(a).total_cmp(&d2(b)));
    let (px, py) = (
        (2.0 * half_x / PROBE_M) as usize + 1,
        (2.0 * half_y / PROBE_M) as usize + 1,
    );
    candidates.into_iter().find(|&(cx, cy)| {
        (0..=py).all(|j| {
            let y = cy - half_y + 2.0 * half_y * j as f32 / py as f32;
            (0..=px).all(|i| {
                let x = cx - half_x + 2.0 * half_x * i as f32 / px as f32;
                scene.floor_ao(x, y) >= 1.0
            })
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_room_keeps_the_floor_and_walls() {
        for seed in [1, 2, 3, 7] {
            let cfg = SyntheticConfig {
                seed,
                floor_texture_size: 256,
                floor_patches_per_room: 3,
                ..SyntheticConfig::default()
            };
            let full = Scene::generate(&cfg, seed, &[]);
            let empty = Scene::generate(&empty_room(&cfg), seed, &[]);
            assert!(!full.objects.is_empty() && empty.objects.is_empty());
            assert!(!full.floor_patches.is_empty() && empty.floor_patches.is_empty());
            assert_eq!(full.size, empty.size);
            assert_eq!(full.floor_pattern, empty.floor_pattern);
            let mut rng = Rng::new(seed);
            for _ in 0..500 {
                let (x, y) = (rng.range_f32(0.0, 4.0), rng.range_f32(0.0, 4.0));
                for m in [full.floor_material, full.wall_material] {
                    assert_eq!(
                        full.materials[m].sample(x, y, 0.0),
                        empty.materials[m].sample(x, y, 0.0),
                        "seed {seed} material {m} at ({x}, {y})"
                    );
                }
            }
        }
    }

    #[test]
    fn reference_view_is_checked() {
        let cfg = SyntheticConfig::default();
        assert!(matches!(
            render_synthetic_reference(&cfg, 8, 1.0),
            Err(AssetError::ReferenceView { what: "size", .. })
        ));
        assert!(matches!(
            render_synthetic_reference(&cfg, 64, f32::NAN),
            Err(AssetError::ReferenceView {
                what: "distance",
                ..
            })
        ));
    }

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
