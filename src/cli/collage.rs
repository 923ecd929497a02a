//! `mosts collage`: write query / reference / label PNG triples from a texture folder, so a person
//! can look at the training data and other trainers can use it.
//!
//! Output: `<out>/NNNNNN_query.png` (RGB8), `NNNNNN_reference.png` (RGB8), `NNNNNN_label.png`
//! (8-bit gray, 255 = target texture, 0 = other textures) and `index.csv` with one row per sample:
//! `index,kind,textures,target_class,target_file,reference_file,other_classes,target_fraction`
//! (`other_classes` separated by `;`).

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use mosts::train::augment::{AugmentConfig, SmallImage};
use mosts::train::collage::{Collage, CollageConfig, CollageGenerator, CollageKind};
use mosts::train::dataset::{fold_classes, ClassSelection, LabelMode, LoadOptions, TextureSet};

/// Arguments of `mosts collage`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder of class folders (`<class>/<image>`), or a DTD root holding `images/`.
    #[arg(long, value_name = "DIR")]
    pub textures: PathBuf,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Number of samples.
    #[arg(long, default_value_t = 16)]
    pub count: u64,
    /// Seed: sample i is the same for a seed whatever the count.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Region masks: perlin (the paper), voronoi (earlier work) or mixed (each sample one of the two).
    #[arg(long, default_value = "perlin")]
    pub kind: CollageKind,
    /// Side of the square outputs in pixels.
    #[arg(long, default_value_t = 256)]
    pub size: usize,
    /// Classes to leave out, comma-separated.
    #[arg(long, value_delimiter = ',', conflicts_with = "fold")]
    pub holdout: Vec<String>,
    /// Leave out one of DTD's validation folds: dtd0, dtd1, dtd2 or dtd3.
    #[arg(long)]
    pub fold: Option<String>,
    /// Treat every image as its own texture identity (reference = another crop of the same image).
    #[arg(long)]
    pub identity: bool,
    /// Stretch images smaller than the crop instead of mirror-tiling them.
    #[arg(long)]
    pub upscale_small: bool,
    /// No augmentation (crops at scale 1, no flips or rotations, no brightness change).
    #[arg(long)]
    pub no_augment: bool,
    /// Keep blank white margins at image edges (by default they are trimmed on load).
    #[arg(long)]
    pub keep_white_margins: bool,
    /// Generate the samples but write nothing (for timing); the generation time is printed.
    #[arg(long)]
    pub dry_run: bool,
    /// Downscale images on load so their longer side is at most this many pixels.
    #[arg(long)]
    pub max_side: Option<usize>,
    /// Probability that a layer or the reference is a perspective view (a floor seen from a
    /// robot's camera).
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub perspective: f32,
    /// Probability that a layer or the reference changes colour (grey, or permuted channels with
    /// per-channel gains).
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub colour: f32,
    /// Probability that a sample is a synthetic room frame whose floor is the target texture
    /// (`mosts train --rooms`); its index row has kind `room`.
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub rooms: f32,
    /// Probability that a room sample's camera is a high view (`mosts train --rooms-high`).
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub rooms_high: f32,
}

/// Run `mosts collage`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let holdout = match &args.fold {
        Some(f) => fold_classes(f)?,
        None => args.holdout.clone(),
    };
    let opts = LoadOptions {
        select: if holdout.is_empty() {
            ClassSelection::All
        } else {
            ClassSelection::Exclude(holdout)
        },
        mode: if args.identity {
            LabelMode::Identity
        } else {
            LabelMode::Class
        },
        max_side: args.max_side,
        trim_white_margins: !args.keep_white_margins,
        ..LoadOptions::default()
    };
    let set = TextureSet::load(&args.textures, &opts)
        .with_context(|| format!("loading textures from {}", args.textures.display()))?;
    log::info!(
        "loaded {} images in {} classes ({} identities, {:.1} MB) from {}; {} skipped",
        set.images.len(),
        set.classes.len(),
        set.identities.len(),
        set.pixel_bytes() as f64 / 1e6,
        set.root.display(),
        set.skipped.len()
    );
    let mut augment = if args.no_augment {
        AugmentConfig::none()
    } else {
        AugmentConfig::default()
    };
    if args.upscale_small {
        augment.small_image = SmallImage::Upscale;
    }
    augment.perspective = args.perspective;
    augment.colour = args.colour;
    let cfg = CollageConfig {
        size: args.size,
        kind: args.kind,
        augment,
        rooms: args.rooms,
        rooms_high: args.rooms_high,
        ..CollageConfig::default()
    };
    let mut gen = CollageGenerator::new(cfg)?;
    if args.dry_run {
        let mut c = Collage::default();
        let t0 = std::time::Instant::now();
        for i in 0..args.count {
            let mut rng = mosts::util::rng::Rng::fork(args.seed, i);
            gen.generate_into(&set, &mut rng, &mut c)?;
        }
        let ms = t0.elapsed().as_secs_f64() * 1e3 / args.count.max(1) as f64;
        println!(
            "generated {} {} samples of {}x{}: {ms:.3} ms per sample (wall clock)",
            args.count, args.kind, args.size, args.size
        );
        return Ok(());
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let index_path = args.out.join("index.csv");
    let mut index = std::io::BufWriter::new(
        std::fs::File::create(&index_path)
            .with_context(|| format!("creating {}", index_path.display()))?,
    );
    writeln!(
        index,
        "index,kind,textures,target_class,target_file,reference_file,other_classes,target_fraction"
    )?;
    let file_name = |i: usize| {
        set.images[i]
            .path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let mut label255 = Vec::new();
    for i in 0..args.count {
        let c: Collage = gen.sample(&set, args.seed, i)?;
        let stem = args.out.join(format!("{i:06}"));
        let s = c.size as u32;
        let save =
            |suffix: &str, data: &[u8], color: image::ExtendedColorType| -> anyhow::Result<()> {
                let p = PathBuf::from(format!("{}_{suffix}.png", stem.display()));
                image::save_buffer(&p, data, s, s, color)
                    .with_context(|| format!("writing {}", p.display()))
            };
        save("query", &c.query, image::ExtendedColorType::Rgb8)?;
        save("reference", &c.reference, image::ExtendedColorType::Rgb8)?;
        label255.clear();
        label255.extend(c.label.iter().map(|&v| v * 255));
        save("label", &label255, image::ExtendedColorType::L8)?;
        let class_of_image = |i: usize| set.classes[set.images[i].class].clone();
        if let Some((floor, patches)) = &c.room {
            let others: Vec<String> = patches.iter().map(|&p| class_of_image(p)).collect();
            writeln!(
                index,
                "{i},room,{},{},{},,{},{:.4}",
                1 + patches.len(),
                class_of_image(*floor),
                file_name(*floor),
                others.join(";"),
                c.target_fraction()
            )?;
            continue;
        }
        let spec = c.spec.as_ref().context("collage without spec")?;
        let class_of = |l: &mosts::train::collage::Layer| class_of_image(l.image);
        let others: Vec<String> = spec.layers[1..].iter().map(class_of).collect();
        writeln!(
            index,
            "{i},{},{},{},{},{},{},{:.4}",
            spec.kind,
            spec.layers.len(),
            class_of(&spec.layers[0]),
            file_name(spec.layers[0].image),
            file_name(spec.reference.image),
            others.join(";"),
            c.target_fraction()
        )?;
    }
    index.flush()?;
    println!("wrote {} samples to {}", args.count, args.out.display());
    Ok(())
}
