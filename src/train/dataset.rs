//! Texture datasets: a folder of class folders, decoded once into memory.
//!
//! Layout: `<root>/<class>/<file>` with JPEG or PNG files (`.jpg`, `.jpeg`, `.png`, any case), as in
//! `shared/textures/ambientcg/<Material>/<Material>_NNN.png`. A DTD root (`dtd/` holding `images/`,
//! `labels/`, ...) is accepted too: when `<root>/images` is a folder it is used. Classes are sorted
//! by name and files by name, so indices do not depend on the file system's listing order.
//! Files with other extensions and hidden entries are ignored; images that fail to decode are
//! reported with `log::warn!` (file and reason) and skipped. A missing folder, or one that yields
//! no image, is an error naming it.
//!
//! Two ways to group images into *texture identities* (what a reference must match):
//! [`LabelMode::Class`] (one identity per class folder: DTD's protocol) and
//! [`LabelMode::Identity`] (every image its own identity, for sets like ambientCG whose folders are
//! material families whose tiles may look nothing alike; the reference is then another crop and
//! augmentation of the same image).
//!
//! Pixels are RGB8; optionally images are downscaled on load so their longer side is at most
//! `max_side` (DTD's 5,640 images are about 3.8 GB as RGB8 at full size).

use std::path::{Path, PathBuf};

use super::TrainDataError;

/// DTD's held-out validation folds (DESIGN.md section 2; the authors' `valid_list`).
pub const DTD_FOLDS: [[&str; 5]; 4] = [
    ["banded", "blotchy", "braided", "bubbly", "bumpy"],
    [
        "chequered",
        "cobwebbed",
        "cracked",
        "crosshatched",
        "crystalline",
    ],
    ["dotted", "fibrous", "flecked", "freckled", "frilly"],
    ["gauzy", "grid", "grooved", "honeycombed", "interlaced"],
];

/// The classes of a named fold: `dtd0` .. `dtd3` (also accepted: `0` .. `3`).
pub fn fold_classes(name: &str) -> Result<Vec<String>, TrainDataError> {
    let idx = match name.trim().to_ascii_lowercase().as_str() {
        "dtd0" | "0" => 0,
        "dtd1" | "1" => 1,
        "dtd2" | "2" => 2,
        "dtd3" | "3" => 3,
        _ => {
            return Err(TrainDataError::UnknownFold {
                name: name.to_string(),
            })
        }
    };
    Ok(DTD_FOLDS[idx].iter().map(|s| s.to_string()).collect())
}

/// An RGB8 image in memory, row-major, top-left origin.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height * 3` bytes.
    pub data: Vec<u8>,
}

/// Which classes to load.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum ClassSelection {
    /// Every class folder.
    #[default]
    All,
    /// Every class except these (training with a held-out fold). Names absent from the dataset are
    /// logged and otherwise ignored.
    Exclude(Vec<String>),
    /// Only these classes (evaluating a fold); each must exist.
    Only(Vec<String>),
}

/// How images are grouped into texture identities.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum LabelMode {
    /// One identity per class folder; the reference is another image of the class.
    #[default]
    Class,
    /// Every image is its own identity; the reference is another crop of the same image.
    Identity,
}

/// Which files of the selected classes to load, by `class/file name` (e.g.
/// `carpet/validation_3.jpg`): a fixed held-out list is excluded from training and evaluated alone.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum FileSelection {
    /// Every image file.
    #[default]
    All,
    /// Every file except these.
    Exclude(Vec<String>),
    /// Only these files (those absent from the folder are logged).
    Only(Vec<String>),
}

impl FileSelection {
    /// Whether `class/name` is selected.
    pub fn keeps(&self, class: &str, name: &str) -> bool {
        let is = |k: &String| {
            k.len() == class.len() + 1 + name.len()
                && k.starts_with(class)
                && k.as_bytes()[class.len()] == b'/'
                && k.ends_with(name)
        };
        match self {
            Self::All => true,
            Self::Exclude(v) => !v.iter().any(is),
            Self::Only(v) => v.iter().any(is),
        }
    }
}

/// Options of [`TextureSet::load`].
#[derive(Debug, Clone)]
pub struct LoadOptions {
    /// Which classes to load.
    pub select: ClassSelection,
    /// Which files of those classes.
    pub files: FileSelection,
    /// How images are grouped into identities.
    pub mode: LabelMode,
    /// Downscale (box filter) images whose longer side exceeds this; `None` keeps native size.
    pub max_side: Option<usize>,
    /// Cut blank white margins off the image edges (see [`trim_white_margins`]). About 90 of ambientCG's 1,494 tiles carry such a margin from
    /// the contact sheets they were cut from (up to half the tile), which would otherwise become
    /// flat white regions in collages. Images left smaller than 8 x 8 are skipped with a warning.
    pub trim_white_margins: bool,
}

impl Default for LoadOptions {
    /// All classes, class mode, native size, white margins trimmed.
    fn default() -> Self {
        Self {
            select: ClassSelection::All,
            files: FileSelection::All,
            mode: LabelMode::Class,
            max_side: None,
            trim_white_margins: true,
        }
    }
}

/// Smallest side an image may have after trimming.
const MIN_SIDE: usize = 8;

/// Channel value from which a pixel counts as margin white.
const MARGIN_WHITE: u8 = 235;
/// Lines next to a trimmed margin that are dropped too (the soft edge of the contact sheet).
const MARGIN_GUARD: usize = 2;

/// Remove blank white margins at the edges (see [`LoadOptions::trim_white_margins`]): from each
/// edge inwards, rows or columns in which at least 98 % of the pixels have every channel >=
/// `MARGIN_WHITE`, plus `MARGIN_GUARD` more lines of soft edge. When that would leave less than a
/// quarter of either side the image is a whitish texture (snow, paper) and is kept whole.
pub fn trim_white_margins(img: RgbImage) -> RgbImage {
    let (w, h) = (img.width, img.height);
    let white = |x: usize, y: usize| {
        let p = (y * w + x) * 3;
        img.data[p..p + 3].iter().all(|&c| c >= MARGIN_WHITE)
    };
    // A line is blank when at most 2 % of its pixels are not white.
    let row_blank = |y: usize, x0: usize, x1: usize| {
        (x0..x1).filter(|&x| !white(x, y)).count() * 50 <= (x1 - x0)
    };
    let col_blank = |x: usize, y0: usize, y1: usize| {
        (y0..y1).filter(|&y| !white(x, y)).count() * 50 <= (y1 - y0)
    };
    let (mut x0, mut x1, mut y0, mut y1) = (0, w, 0, h);
    while y0 < y1 && row_blank(y0, x0, x1) {
        y0 += 1;
    }
    while y1 > y0 && row_blank(y1 - 1, x0, x1) {
        y1 -= 1;
    }
    while x0 < x1 && y0 < y1 && col_blank(x0, y0, y1) {
        x0 += 1;
    }
    while x1 > x0 && y0 < y1 && col_blank(x1 - 1, y0, y1) {
        x1 -= 1;
    }
    if (x0, x1, y0, y1) == (0, w, 0, h) {
        return img;
    }
    let guard = |lo: usize, hi: usize, full: usize| {
        let lo = if lo > 0 { lo + MARGIN_GUARD } else { 0 };
        let hi = if hi < full {
            hi.saturating_sub(MARGIN_GUARD)
        } else {
            full
        };
        (lo, hi.max(lo))
    };
    let (x0, x1) = guard(x0, x1, w);
    let (y0, y1) = guard(y0, y1, h);
    let (nw, nh) = (x1 - x0, y1 - y0);
    if nw * 4 < w || nh * 4 < h {
        return img;
    }
    let mut data = Vec::with_capacity(nw * nh * 3);
    for y in y0..y1 {
        data.extend_from_slice(&img.data[(y * w + x0) * 3..(y * w + x1) * 3]);
    }
    RgbImage {
        width: nw,
        height: nh,
        data,
    }
}

/// One decoded image and where it came from.
#[derive(Debug, Clone)]
pub struct TextureImage {
    /// Pixels.
    pub image: RgbImage,
    /// Index into [`TextureSet::classes`].
    pub class: usize,
    /// The file it was decoded from.
    pub path: PathBuf,
}

/// A texture identity: the images a reference may be drawn from.
#[derive(Debug, Clone)]
pub struct Identity {
    /// Class of its images.
    pub class: usize,
    /// Indices into [`TextureSet::images`] (at least one).
    pub images: Vec<usize>,
}

/// A loaded texture dataset.
#[derive(Debug, Clone)]
pub struct TextureSet {
    /// The folder the classes were read from.
    pub root: PathBuf,
    /// Class names (folder names), sorted; only classes with at least one readable image.
    pub classes: Vec<String>,
    /// All readable images.
    pub images: Vec<TextureImage>,
    /// Texture identities according to the [`LabelMode`].
    pub identities: Vec<Identity>,
    /// The grouping used.
    pub mode: LabelMode,
    /// Files that failed to decode (also logged).
    pub skipped: Vec<(PathBuf, String)>,
}

fn is_image_file(p: &Path) -> bool {
    match p.extension().and_then(|e| e.to_str()) {
        Some(e) => matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"),
        None => false,
    }
}

/// The entries of `dir` (hidden ones skipped), sorted by path.
pub(crate) fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>, TrainDataError> {
    let rd = std::fs::read_dir(dir).map_err(|source| TrainDataError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| !n.starts_with('.'))
        })
        .collect();
    v.sort();
    Ok(v)
}

/// Decode one file to RGB8 (any PNG/JPEG colour type is converted), within the size limits of the
/// camera shim's decoder ([`crate::ingest::rgbd::decode_limits`]).
pub fn decode_rgb(path: &Path) -> Result<RgbImage, String> {
    let img = crate::ingest::rgbd::open_limited(path)?.to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Err("image has zero size".into());
    }
    Ok(RgbImage {
        width: w,
        height: h,
        data: img.into_raw(),
    })
}

/// Box-filter downscale by an integer factor so the longer side is at most `max_side`.
fn shrink(img: RgbImage, max_side: usize) -> RgbImage {
    let long = img.width.max(img.height);
    if max_side == 0 || long <= max_side {
        return img;
    }
    let f = long.div_ceil(max_side);
    let (w, h) = ((img.width / f).max(1), (img.height / f).max(1));
    let mut data = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut acc = 0u32;
                let mut n = 0u32;
                for sy in y * f..((y + 1) * f).min(img.height) {
                    for sx in x * f..((x + 1) * f).min(img.width) {
                        acc += u32::from(img.data[(sy * img.width + sx) * 3 + c]);
                        n += 1;
                    }
                }
                data[(y * w + x) * 3 + c] = ((acc + n / 2) / n.max(1)) as u8;
            }
        }
    }
    RgbImage {
        width: w,
        height: h,
        data,
    }
}

impl TextureSet {
    /// Load every selected class folder under `root` (or `root/images` when that exists).
    pub fn load(root: &Path, opts: &LoadOptions) -> Result<Self, TrainDataError> {
        if !root.is_dir() {
            return Err(TrainDataError::MissingFolder {
                path: root.to_path_buf(),
            });
        }
        let base = if root.join("images").is_dir() {
            root.join("images")
        } else {
            root.to_path_buf()
        };
        let class_dirs: Vec<PathBuf> = sorted_entries(&base)?
            .into_iter()
            .filter(|p| p.is_dir())
            .collect();
        let name_of = |p: &Path| {
            p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        };
        let all_names: Vec<String> = class_dirs.iter().map(|p| name_of(p)).collect();
        match &opts.select {
            ClassSelection::Only(want) => {
                for w in want {
                    if !all_names.contains(w) {
                        return Err(TrainDataError::UnknownClass {
                            name: w.clone(),
                            path: base.clone(),
                            found: all_names
                                .iter()
                                .take(12)
                                .cloned()
                                .collect::<Vec<_>>()
                                .join(", "),
                        });
                    }
                }
            }
            ClassSelection::Exclude(ex) => {
                for e in ex.iter().filter(|e| !all_names.contains(e)) {
                    log::info!(
                        "held-out class {e:?} is not in {} (nothing to exclude)",
                        base.display()
                    );
                }
            }
            ClassSelection::All => {}
        }
        let keep = |name: &str| match &opts.select {
            ClassSelection::All => true,
            ClassSelection::Exclude(ex) => !ex.iter().any(|e| e == name),
            ClassSelection::Only(only) => only.iter().any(|o| o == name),
        };
        let mut classes = Vec::new();
        let mut images = Vec::new();
        let mut skipped = Vec::new();
        for dir in &class_dirs {
            let name = name_of(dir);
            if !keep(&name) {
                continue;
            }
            let class = classes.len();
            let mut n_ok = 0usize;
            for file in sorted_entries(dir)?.into_iter().filter(|p| {
                p.is_file()
                    && is_image_file(p)
                    && opts
                        .files
                        .keeps(&name, &p.file_name().unwrap_or_default().to_string_lossy())
            }) {
                match decode_rgb(&file) {
                    Ok(img) => {
                        let img = if opts.trim_white_margins {
                            trim_white_margins(img)
                        } else {
                            img
                        };
                        if img.width < MIN_SIDE || img.height < MIN_SIDE {
                            let reason = format!(
                                "only {}x{} px left after trimming white margins",
                                img.width, img.height
                            );
                            log::warn!("skipping texture {}: {reason}", file.display());
                            skipped.push((file, reason));
                            continue;
                        }
                        let image = match opts.max_side {
                            Some(m) => shrink(img, m),
                            None => img,
                        };
                        images.push(TextureImage {
                            image,
                            class,
                            path: file,
                        });
                        n_ok += 1;
                    }
                    Err(reason) => {
                        log::warn!("skipping unreadable texture {}: {reason}", file.display());
                        skipped.push((file, reason));
                    }
                }
            }
            if n_ok > 0 {
                classes.push(name);
            } else {
                log::warn!(
                    "class folder {} has no readable image; ignored",
                    dir.display()
                );
            }
        }
        if images.is_empty() {
            return Err(TrainDataError::Empty {
                path: base,
                detail: format!(
                    "{} class folders found, {} selected files unreadable",
                    class_dirs.len(),
                    skipped.len()
                ),
            });
        }
        let identities = match opts.mode {
            LabelMode::Class => (0..classes.len())
                .map(|c| Identity {
                    class: c,
                    images: (0..images.len())
                        .filter(|&i| images[i].class == c)
                        .collect(),
                })
                .collect(),
            LabelMode::Identity => (0..images.len())
                .map(|i| Identity {
                    class: images[i].class,
                    images: vec![i],
                })
                .collect(),
        };
        Ok(Self {
            root: base,
            classes,
            images,
            identities,
            mode: opts.mode,
            skipped,
        })
    }

    /// Build a set from images already in memory (tests, generated textures): `(class name, image)`.
    /// Classes are numbered in order of first appearance.
    pub fn from_images(
        items: Vec<(String, RgbImage)>,
        mode: LabelMode,
    ) -> Result<Self, TrainDataError> {
        let mut classes: Vec<String> = Vec::new();
        let mut images = Vec::new();
        for (i, (name, image)) in items.into_iter().enumerate() {
            if image.width == 0
                || image.height == 0
                || image.data.len() != image.width * image.height * 3
            {
                return Err(TrainDataError::OutOfRange {
                    field: "image",
                    value: format!(
                        "#{i}: {}x{} with {} bytes",
                        image.width,
                        image.height,
                        image.data.len()
                    ),
                    expected: "non-empty RGB8 with width * height * 3 bytes",
                });
            }
            let class = match classes.iter().position(|c| *c == name) {
                Some(c) => c,
                None => {
                    classes.push(name);
                    classes.len() - 1
                }
            };
            images.push(TextureImage {
                image,
                class,
                path: PathBuf::from(format!("<memory #{i}>")),
            });
        }
        if images.is_empty() {
            return Err(TrainDataError::Empty {
                path: PathBuf::from("<memory>"),
                detail: "no images given".into(),
            });
        }
        let identities = match mode {
            LabelMode::Class => (0..classes.len())
                .map(|c| Identity {
                    class: c,
                    images: (0..images.len())
                        .filter(|&i| images[i].class == c)
                        .collect(),
                })
                .collect(),
            LabelMode::Identity => (0..images.len())
                .map(|i| Identity {
                    class: images[i].class,
                    images: vec![i],
                })
                .collect(),
        };
        Ok(Self {
            root: PathBuf::from("<memory>"),
            classes,
            images,
            identities,
            mode,
            skipped: Vec::new(),
        })
    }

    /// Bytes of pixel data held.
    pub fn pixel_bytes(&self) -> usize {
        self.images.iter().map(|i| i.image.data.len()).sum()
    }

    /// Index of a class by name.
    pub fn class_index(&self, name: &str) -> Option<usize> {
        self.classes.iter().position(|c| c == name)
    }

    /// Cut the top `fraction` of every image's rows off (floor photos taken from robot height show
    /// a wall, furniture or a door at the top of some frames; the lower part is floor). Images keep
    /// at least [`MIN_SIDE`] rows.
    pub fn drop_top(&mut self, fraction: f32) {
        let fraction = fraction.clamp(0.0, 0.9);
        for t in &mut self.images {
            let img = &mut t.image;
            let cut = ((img.height as f32 * fraction) as usize)
                .min(img.height - MIN_SIDE.min(img.height));
            if cut > 0 {
                img.data.drain(..cut * img.width * 3);
                img.height -= cut;
            }
        }
    }

    /// Split every image whose halves keep a shorter side of at least `min_side` px into two
    /// disjoint halves across its longer side (left / right of a wide image, top / bottom of a
    /// tall one). In [`LabelMode::Identity`] the two halves form one identity, so a collage's target
    /// layer and its reference come from *different pixels* of the same photo (spec_for draws two
    /// different images of an identity when it has two): the network cannot match pixels and must
    /// match texture. Images too small to split stay whole, one image per identity. In
    /// [`LabelMode::Class`] the halves simply join their class.
    pub fn split_halves(self, min_side: usize) -> Self {
        let mut images = Vec::with_capacity(self.images.len() * 2);
        let mut groups: Vec<Vec<usize>> = Vec::with_capacity(self.images.len());
        for t in self.images {
            let (w, h) = (t.image.width, t.image.height);
            let halves = if w >= h {
                (w / 2 >= min_side && h >= min_side).then(|| {
                    let hw = w / 2;
                    let mut a = Vec::with_capacity(hw * h * 3);
                    let mut b = Vec::with_capacity((w - hw) * h * 3);
                    for row in t.image.data.chunks_exact(w * 3) {
                        a.extend_from_slice(&row[..hw * 3]);
                        b.extend_from_slice(&row[hw * 3..]);
                    }
                    (
                        RgbImage {
                            width: hw,
                            height: h,
                            data: a,
                        },
                        RgbImage {
                            width: w - hw,
                            height: h,
                            data: b,
                        },
                    )
                })
            } else {
                (h / 2 >= min_side && w >= min_side).then(|| {
                    let hh = h / 2;
                    let (a, b) = t.image.data.split_at(hh * w * 3);
                    (
                        RgbImage {
                            width: w,
                            height: hh,
                            data: a.to_vec(),
                        },
                        RgbImage {
                            width: w,
                            height: h - hh,
                            data: b.to_vec(),
                        },
                    )
                })
            };
            match halves {
                Some((a, b)) => {
                    groups.push(vec![images.len(), images.len() + 1]);
                    for image in [a, b] {
                        images.push(TextureImage {
                            image,
                            class: t.class,
                            path: t.path.clone(),
                        });
                    }
                }
                None => {
                    groups.push(vec![images.len()]);
                    images.push(t);
                }
            }
        }
        let identities = match self.mode {
            LabelMode::Class => (0..self.classes.len())
                .map(|c| Identity {
                    class: c,
                    images: (0..images.len())
                        .filter(|&i| images[i].class == c)
                        .collect(),
                })
                .collect(),
            LabelMode::Identity => groups
                .into_iter()
                .map(|g| Identity {
                    class: images[g[0]].class,
                    images: g,
                })
                .collect(),
        };
        Self {
            images,
            identities,
            ..self
        }
    }

    /// Name every class `<prefix>/<class>` (before [`TextureSet::merge`], so classes of
    /// different folders stay apart by name).
    pub fn prefix_classes(&mut self, prefix: &str) {
        for c in &mut self.classes {
            *c = format!("{prefix}/{c}");
        }
    }

    /// One set from several (training on ambientCG plus real photo folders), concatenated:
    /// class, image and identity indices renumbered, names kept ([`TextureSet::prefix_classes`]
    /// tells folders apart); all sets must share one [`LabelMode`]. The root is the first set's.
    pub fn merge(sets: Vec<TextureSet>) -> Result<Self, TrainDataError> {
        let mut it = sets.into_iter();
        let Some(mut out) = it.next() else {
            return Err(TrainDataError::Empty {
                path: PathBuf::from("<merge>"),
                detail: "no sets given".into(),
            });
        };
        for s in it {
            if s.mode != out.mode {
                return Err(TrainDataError::OutOfRange {
                    field: "label mode",
                    value: format!("{:?} and {:?}", out.mode, s.mode),
                    expected: "one label mode for all merged sets",
                });
            }
            let c0 = out.classes.len();
            let i0 = out.images.len();
            out.classes.extend(s.classes);
            out.images.extend(s.images.into_iter().map(|mut t| {
                t.class += c0;
                t
            }));
            out.identities
                .extend(s.identities.into_iter().map(|id| Identity {
                    class: id.class + c0,
                    images: id.images.iter().map(|i| i + i0).collect(),
                }));
            out.skipped.extend(s.skipped);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folds_are_built_in() {
        assert_eq!(fold_classes("dtd2").unwrap()[0], "dotted");
        assert_eq!(fold_classes("3").unwrap()[4], "interlaced");
        assert!(fold_classes("dtd4").is_err());
    }

    #[test]
    fn white_margins_are_trimmed() {
        let (w, h) = (20, 24);
        let mut data = vec![245u8; w * h * 3];
        for y in 0..12 {
            for x in 0..w {
                data[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&[90, 80, 70]);
            }
        }
        let t = trim_white_margins(RgbImage {
            width: w,
            height: h,
            data,
        });
        // 12 content rows, minus the 2-line guard next to the margin.
        assert_eq!((t.width, t.height), (20, 10));
        assert!(t.data.chunks(3).all(|p| p == [90, 80, 70]));
        let plain = RgbImage {
            width: 4,
            height: 4,
            data: vec![10; 48],
        };
        assert_eq!(trim_white_margins(plain.clone()), plain);
    }

    #[test]
    fn shrink_keeps_aspect() {
        let img = RgbImage {
            width: 640,
            height: 480,
            data: vec![100; 640 * 480 * 3],
        };
        let s = shrink(img, 320);
        assert_eq!((s.width, s.height), (320, 240));
        assert!(s.data.iter().all(|&v| v == 100));
    }
}
