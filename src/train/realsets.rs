//! The real photographs of `shared/textures/`: which of them training may use, and the fixed
//! real held-out sets every model (and the training-free baseline) is validated on.
//!
//! Layout of the root (`../shared/textures/`, see its README): `ambientcg/<Material>/*.png`
//! (128 px tiles), `indoor-floors/<carpet|tiles|wood>/<split>_<n>.jpg` (real floor photos from
//! robot height, mostly 288 x 384), `fabric-patterns/<class>/<n>.jpg` (real fabric photos, 10
//! classes, at most 320 px).
//!
//! Held out, never trained on:
//! * ambientCG: [`AMBIENTCG_HOLDOUT`] (five material families);
//! * fabric patterns: the whole classes [`FABRIC_HOLDOUT`];
//! * indoor floors: the 208 files listed in `fixtures/holdout/indoor-floors.txt` (the source's own
//!   `validation_` files; embedded at build time, [`floor_holdout_files`]).
//!
//! Real validation sets ([`load_real_validation`]), each a fixed [`EvalSampler`] from one seed:
//! * `fabric3`: the DTD protocol over the three held-out fabric classes (Voronoi collages of
//!   held-out fabric only, the reference another photo of the target class, one sample per image);
//! * `floors3`: the same protocol over the held-out floor photos by class (carpet, tiles, wood:
//!   the reference is another floor of the class);
//! * `floor-same`: the robot's case. The target is one held-out floor photo, its reference the
//!   *other half* of the same photo (disjoint pixels, [`TextureSet::split_halves`]), the other 1-4
//!   regions other held-out real photos: other floors (any class, so carpet beside another carpet,
//!   the flat-obstacle case) and held-out fabric. Perlin collages (curved borders, like rugs and
//!   spills), no augmentation, small halves mirror-tiled at native scale. mIoU over the target's
//!   floor class.
//!
//! Floor photos lose their top [`FLOOR_TOP_DROP`] of rows first (some show a wall or furniture
//! there); the halves of a photo are a texture identity only if each keeps [`SPLIT_MIN_SIDE`] px.

use std::path::{Path, PathBuf};

use super::augment::SmallImage;
use super::collage::{CollageConfig, CollageKind};
use super::dataset::{ClassSelection, FileSelection, Identity, LabelMode, LoadOptions, TextureSet};
use super::metrics::EvalSampler;
use super::TrainDataError;

/// The project's standard held-out classes of `ambientcg/` (see `eval::AMBIENTCG_HOLDOUT`).
pub const AMBIENTCG_HOLDOUT: [&str; 5] = ["Asphalt", "Grass", "Snow", "Terrazzo", "WoodFloor"];

/// Fabric-pattern classes held out whole (504 photos): a two-colour check, a dense curved motif
/// and bold stripes, unlike one another and unlike the seven training classes' own motifs.
pub const FABRIC_HOLDOUT: [&str; 3] = ["houndstooth", "paisley", "zebra"];

/// Folder of the real floor photos under the textures root.
pub const FLOORS_DIR: &str = "indoor-floors";
/// Folder of the real fabric photos under the textures root.
pub const FABRIC_DIR: &str = "fabric-patterns";
/// Folder of the ambientCG tiles under the textures root.
pub const AMBIENTCG_DIR: &str = "ambientcg";

/// Fraction of a floor photo's rows dropped at the top before use.
pub const FLOOR_TOP_DROP: f32 = 0.25;

/// Shorter side each half must keep for a photo to be split into two halves.
pub const SPLIT_MIN_SIDE: usize = 96;

/// The held-out floor list (`class/file`, one a line), as committed.
const FLOOR_HOLDOUT_LIST: &str = include_str!("../../fixtures/holdout/indoor-floors.txt");

/// The held-out floor photos as `class/file` names (208).
pub fn floor_holdout_files() -> Vec<String> {
    FLOOR_HOLDOUT_LIST
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(String::from)
        .collect()
}

/// Whether `path` (best canonicalised, so links into `shared/textures/` count) is one of the real
/// held-out photos: a listed floor file under `indoor-floors/`, a held-out class of
/// `fabric-patterns/` or of `ambientcg/`. Tools that take any image folder (calibration of the
/// int8 path) skip these so no choice is made on the validation photos.
pub fn is_real_holdout(path: &Path) -> bool {
    let parts: Vec<String> = path
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    for (i, part) in parts.iter().enumerate() {
        let class = parts.get(i + 1);
        match (part.as_str(), class) {
            (FLOORS_DIR, Some(class)) => {
                if let Some(file) = parts.get(i + 2) {
                    let name = format!("{class}/{file}");
                    if FLOOR_HOLDOUT_LIST.lines().any(|l| l.trim() == name) {
                        return true;
                    }
                }
            }
            (FABRIC_DIR, Some(class)) if FABRIC_HOLDOUT.contains(&class.as_str()) => return true,
            (AMBIENTCG_DIR, Some(class)) if AMBIENTCG_HOLDOUT.contains(&class.as_str()) => {
                return true
            }
            _ => {}
        }
    }
    false
}

fn load(
    root: &Path,
    select: ClassSelection,
    files: FileSelection,
    mode: LabelMode,
    max_side: Option<usize>,
) -> Result<TextureSet, TrainDataError> {
    let set = TextureSet::load(
        root,
        &LoadOptions {
            select,
            files,
            mode,
            max_side,
            ..LoadOptions::default()
        },
    )?;
    for (path, why) in &set.skipped {
        log::warn!("skipped {}: {why}", path.display());
    }
    Ok(set)
}

/// Make every identity its own class, named `<class>/<file>` (floor photos: the others of a
/// collage may then be any other floor, carpet beside carpet included, while the other sets keep
/// drawing their others from other classes).
pub fn class_per_identity(set: TextureSet) -> TextureSet {
    let mut classes = Vec::with_capacity(set.identities.len());
    let mut images = set.images;
    let identities: Vec<Identity> = set
        .identities
        .into_iter()
        .enumerate()
        .map(|(c, id)| {
            let first = &images[id.images[0]];
            let file = first
                .path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            classes.push(format!("{}/{file}", set.classes[first.class]));
            for &i in &id.images {
                images[i].class = c;
            }
            Identity {
                class: c,
                images: id.images,
            }
        })
        .collect();
    TextureSet {
        root: set.root,
        classes,
        images,
        identities,
        mode: set.mode,
        skipped: set.skipped,
    }
}

/// One real validation set: its name, images and fixed samples.
#[derive(Debug, Clone)]
pub struct RealSet {
    /// `fabric3`, `floors3` or `floor-same`.
    pub name: &'static str,
    /// The images the samples are drawn from.
    pub set: TextureSet,
    /// The fixed evaluation samples.
    pub sampler: EvalSampler,
}

/// Options of the real sets.
#[derive(Debug, Clone, Copy)]
pub struct RealValOptions {
    /// Collage side in pixels.
    pub size: usize,
    /// Samples per set; `None`: the protocol's one per held-out image (504, 208, 208).
    pub samples: Option<usize>,
    /// Seed of the evaluation samples.
    pub seed: u64,
    /// Collage masks of every set; `None`: the protocol's (Voronoi for `fabric3` and `floors3`,
    /// Perlin for `floor-same`). A check that a gain is not the mask shape's alone.
    pub kind: Option<CollageKind>,
}

impl Default for RealValOptions {
    /// 256 px, one sample per image, seed 7, the protocol's masks.
    fn default() -> Self {
        Self {
            size: 256,
            samples: None,
            seed: 7,
            kind: None,
        }
    }
}

/// The real held-out validation sets under `root` (`../shared/textures`); an error names the
/// folder that is missing or empty.
pub fn load_real_validation(
    root: &Path,
    opts: RealValOptions,
) -> Result<Vec<RealSet>, TrainDataError> {
    let fabric_only = ClassSelection::Only(FABRIC_HOLDOUT.map(String::from).to_vec());
    let floor_files = FileSelection::Only(floor_holdout_files());
    let fabric_dir = root.join(FABRIC_DIR);
    let floors_dir = root.join(FLOORS_DIR);

    let fabric = load(
        &fabric_dir,
        fabric_only.clone(),
        FileSelection::All,
        LabelMode::Class,
        None,
    )?;
    let fabric_s = EvalSampler::new(
        &fabric,
        CollageConfig::evaluation(
            opts.kind.unwrap_or(CollageKind::Voronoi),
            opts.size,
            SmallImage::Upscale,
        ),
        opts.samples,
        opts.seed,
    )?;

    let mut floors = load(
        &floors_dir,
        ClassSelection::All,
        floor_files.clone(),
        LabelMode::Class,
        None,
    )?;
    floors.drop_top(FLOOR_TOP_DROP);
    let floors_s = EvalSampler::new(
        &floors,
        CollageConfig::evaluation(
            opts.kind.unwrap_or(CollageKind::Voronoi),
            opts.size,
            SmallImage::Upscale,
        ),
        opts.samples,
        opts.seed,
    )?;

    // floor-same: held-out floors (halves, one class per photo) + held-out fabric (halves).
    let mut same_floors = load(
        &floors_dir,
        ClassSelection::All,
        floor_files,
        LabelMode::Identity,
        None,
    )?;
    same_floors.drop_top(FLOOR_TOP_DROP);
    let floor_classes = same_floors.classes.clone();
    let same_floors = same_floors.split_halves(SPLIT_MIN_SIDE);
    let targets: Vec<(usize, usize)> = same_floors
        .identities
        .iter()
        .enumerate()
        .filter(|(_, id)| id.images.len() == 2)
        .map(|(i, id)| (i, id.class))
        .collect();
    let same_floors = class_per_identity(same_floors);
    let same_fabric = load(
        &fabric_dir,
        fabric_only,
        FileSelection::All,
        LabelMode::Identity,
        None,
    )?
    .split_halves(SPLIT_MIN_SIDE);
    let same = TextureSet::merge(vec![same_floors, same_fabric])?;
    let same_s = EvalSampler::for_targets(
        &same,
        CollageConfig::evaluation(
            opts.kind.unwrap_or(CollageKind::Perlin),
            opts.size,
            SmallImage::MirrorTile,
        ),
        &targets,
        floor_classes,
        opts.samples,
        opts.seed,
    )?;

    Ok(vec![
        RealSet {
            name: "fabric3",
            set: fabric,
            sampler: fabric_s,
        },
        RealSet {
            name: "floors3",
            set: floors,
            sampler: floors_s,
        },
        RealSet {
            name: "floor-same",
            set: same,
            sampler: same_s,
        },
    ])
}

/// What of the real photos training uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealTrainOptions {
    /// Split photos into two disjoint halves forming one identity (target and reference never
    /// share pixels); off: every photo is one image (crops of it overlap).
    pub split_halves: bool,
    /// Downscale images whose longer side exceeds this (`None`: native size).
    pub max_side: Option<usize>,
    /// Fabric photos match their whole class ([`class_identities`]: the reference is
    /// another photo of the pattern class, as in the DTD protocol); off: each photo is its own
    /// identity.
    pub fabric_by_class: bool,
    /// Floor photos match their whole floor class (carpet, tiles, wood: the reference is another
    /// floor of the class, as in `floors3`, and the other regions are never floors of the
    /// target's class); off: each photo is its own identity and class, so another carpet can be
    /// the target's "not this floor".
    pub floor_by_class: bool,
}

/// Regroup a set so that every identity becomes its whole class: one entry per identity of
/// `set` (per photo, also when the photo was split into two halves: so a class is drawn as target
/// as often as before), each holding all images of its class (so the reference is usually another
/// image of the class). The label mode stays as it was; only the grouping changes.
pub fn class_identities(mut set: TextureSet) -> TextureSet {
    let by_class: Vec<Vec<usize>> = (0..set.classes.len())
        .map(|c| {
            (0..set.images.len())
                .filter(|&i| set.images[i].class == c)
                .collect()
        })
        .collect();
    for id in &mut set.identities {
        id.images = by_class[id.class].clone();
    }
    set
}

/// The real training photos under `root`: `indoor-floors` without the held-out files (top rows
/// dropped, one class per photo) and `fabric-patterns` without the held-out classes, identity
/// mode, merged into one set whose classes are named `<folder>/<class>`. The held-out files are
/// excluded here and nowhere else, so every trainer that uses this function leaves them out.
pub fn load_real_training(
    root: &Path,
    opts: RealTrainOptions,
) -> Result<TextureSet, TrainDataError> {
    let split = |s: TextureSet| {
        if opts.split_halves {
            s.split_halves(SPLIT_MIN_SIDE)
        } else {
            s
        }
    };
    let floors_dir: PathBuf = root.join(FLOORS_DIR);
    let fabric_dir: PathBuf = root.join(FABRIC_DIR);
    let mut floors = load(
        &floors_dir,
        ClassSelection::All,
        FileSelection::Exclude(floor_holdout_files()),
        LabelMode::Identity,
        opts.max_side,
    )?;
    floors.drop_top(FLOOR_TOP_DROP);
    let mut floors = if opts.floor_by_class {
        class_identities(split(floors))
    } else {
        class_per_identity(split(floors))
    };
    let mut fabric = split(load(
        &fabric_dir,
        ClassSelection::Exclude(FABRIC_HOLDOUT.map(String::from).to_vec()),
        FileSelection::All,
        LabelMode::Identity,
        opts.max_side,
    )?);
    if opts.fabric_by_class {
        fabric = class_identities(fabric);
    }
    floors.prefix_classes(FLOORS_DIR);
    fabric.prefix_classes(FABRIC_DIR);
    TextureSet::merge(vec![floors, fabric])
}

#[cfg(test)]
mod tests {

    #[test]
    fn held_out_paths_are_recognised() {
        let t = |p: &str| is_real_holdout(Path::new(p));
        assert!(t(
            "../shared/textures/indoor-floors/carpet/validation_1.jpg"
        ));
        assert!(!t("../shared/textures/indoor-floors/carpet/train_1.jpg"));
        assert!(t("/x/fabric-patterns/zebra/12.jpg"));
        assert!(!t("/x/fabric-patterns/plaid/12.jpg"));
        assert!(t("/x/ambientcg/Grass/Grass001.png"));
        assert!(!t("/x/ambientcg/Bricks/Bricks001.png"));
        assert!(!t("carpet/validation_1.jpg"));
    }
    use super::*;
    use crate::train::dataset::RgbImage;

    fn img(w: usize, h: usize, v: u8) -> RgbImage {
        RgbImage {
            width: w,
            height: h,
            data: (0..w * h * 3)
                .map(|i| v.wrapping_add((i / 3) as u8))
                .collect(),
        }
    }

    #[test]
    fn holdout_list_is_fixed_and_well_formed() {
        let files = floor_holdout_files();
        assert_eq!(files.len(), 208);
        for f in &files {
            let (class, name) = f.split_once('/').expect("class/file");
            assert!(["carpet", "tiles", "wood"].contains(&class), "{f}");
            assert!(
                name.starts_with("validation_") && name.ends_with(".jpg"),
                "{f}"
            );
        }
        let mut sorted = files.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), files.len(), "duplicates in the list");
    }

    #[test]
    fn halves_are_disjoint_and_form_one_identity() {
        let set = TextureSet::from_images(
            vec![
                ("a".into(), img(300, 200, 0)),
                ("a".into(), img(100, 250, 7)),
                ("b".into(), img(64, 64, 9)),
            ],
            LabelMode::Identity,
        )
        .unwrap();
        let original = set.images[0].image.clone();
        let s = set.split_halves(96);
        // 300x200 -> two 150x200 halves; 100x250 -> 100x125 twice; 64x64 stays whole.
        assert_eq!(s.images.len(), 5);
        assert_eq!(s.identities.len(), 3);
        assert_eq!(s.identities[0].images, vec![0, 1]);
        assert_eq!(s.identities[1].images, vec![2, 3]);
        assert_eq!(s.identities[2].images, vec![4]);
        let (l, r) = (&s.images[0].image, &s.images[1].image);
        assert_eq!((l.width, l.height, r.width, r.height), (150, 200, 150, 200));
        for y in [0usize, 57, 199] {
            let row = &original.data[y * 900..(y + 1) * 900];
            assert_eq!(&l.data[y * 450..(y + 1) * 450], &row[..450]);
            assert_eq!(&r.data[y * 450..(y + 1) * 450], &row[450..]);
        }
        assert_eq!(
            (s.images[2].image.width, s.images[2].image.height),
            (100, 125)
        );
        let per = class_per_identity(s);
        assert_eq!(per.classes.len(), 3);
        assert_eq!(per.images[3].class, 1);
        assert!(per.classes[0].starts_with("a/"));
    }

    #[test]
    fn class_identities_keep_one_entry_per_image() {
        let set = TextureSet::from_images(
            vec![
                ("a".into(), img(8, 8, 0)),
                ("b".into(), img(8, 8, 1)),
                ("a".into(), img(8, 8, 2)),
            ],
            LabelMode::Identity,
        )
        .unwrap();
        let g = class_identities(set);
        assert_eq!(g.identities.len(), 3);
        assert_eq!(g.identities[0].images, vec![0, 2]);
        assert_eq!(g.identities[1].images, vec![1]);
        assert_eq!(g.identities[2].images, vec![0, 2]);
        assert_eq!(g.mode, LabelMode::Identity);
    }

    #[test]
    fn drop_top_keeps_the_lower_rows() {
        let mut set =
            TextureSet::from_images(vec![("a".into(), img(10, 100, 3))], LabelMode::Class).unwrap();
        let before = set.images[0].image.clone();
        set.drop_top(0.25);
        let after = &set.images[0].image;
        assert_eq!(after.height, 75);
        assert_eq!(after.data[..], before.data[25 * 30..]);
    }

    /// `shared/textures/` when it holds the real floor and fabric photos (`None`, said on
    /// stderr, where the shared data is absent).
    fn shared_photos() -> Option<&'static Path> {
        let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/textures"));
        if root.join(FLOORS_DIR).is_dir() && root.join(FABRIC_DIR).is_dir() {
            return Some(root);
        }
        eprintln!(
            "skipping: {} has no {FLOORS_DIR}/ and {FABRIC_DIR}/ (shared data absent)",
            root.display()
        );
        None
    }

    #[test]
    fn real_sets_never_share_a_file_with_training() {
        let Some(root) = shared_photos() else {
            return;
        };
        let train = load_real_training(
            root,
            RealTrainOptions {
                split_halves: true,
                max_side: None,
                fabric_by_class: false,
                floor_by_class: false,
            },
        )
        .unwrap();
        let val = load_real_validation(root, RealValOptions::default()).unwrap();
        let train_files: std::collections::HashSet<&Path> =
            train.images.iter().map(|t| t.path.as_path()).collect();
        for v in &val {
            for t in &v.set.images {
                assert!(
                    !train_files.contains(t.path.as_path()),
                    "{} is in {} and in training",
                    t.path.display(),
                    v.name
                );
            }
        }
        assert_eq!(val[0].sampler.len(), 504);
        assert_eq!(val[1].sampler.len(), 208);
        assert_eq!(val[2].sampler.len(), 208);
        assert_eq!(val[2].sampler.class_names(), ["carpet", "tiles", "wood"]);
        // Training holds every other floor photo (1,762 - 208) and the seven fabric classes.
        let floors = train
            .identities
            .iter()
            .filter(|id| train.classes[id.class].starts_with(FLOORS_DIR))
            .count();
        assert_eq!(floors, 1762 - 208);
    }

    #[test]
    fn floor_classes_group_the_training_floors_by_class() {
        let Some(root) = shared_photos() else {
            return;
        };
        let opts = RealTrainOptions {
            split_halves: false,
            max_side: Some(64),
            fabric_by_class: false,
            floor_by_class: true,
        };
        let train = load_real_training(root, opts).unwrap();
        let floor_classes: Vec<&str> = train
            .classes
            .iter()
            .map(String::as_str)
            .filter(|c| c.starts_with(FLOORS_DIR))
            .collect();
        assert_eq!(floor_classes.len(), 3, "{floor_classes:?}");
        let mut floors = 0;
        for id in &train.identities {
            if !train.classes[id.class].starts_with(FLOORS_DIR) {
                // Fabric stays one identity per photo.
                assert_eq!(id.images.len(), 1);
                continue;
            }
            floors += 1;
            // Every floor of the class, and only those.
            let of_class = train.images.iter().filter(|t| t.class == id.class).count();
            assert_eq!(id.images.len(), of_class);
            assert!(id.images.iter().all(|&i| train.images[i].class == id.class));
        }
        // Still one entry per photo, so each photo is drawn as target as often as before.
        assert_eq!(floors, 1762 - 208);
        // Also when the photos are split into halves.
        let split = load_real_training(
            root,
            RealTrainOptions {
                split_halves: true,
                ..opts
            },
        )
        .unwrap();
        let floors = split
            .identities
            .iter()
            .filter(|id| split.classes[id.class].starts_with(FLOORS_DIR))
            .count();
        assert_eq!(floors, 1762 - 208);
    }
}
