//! Integration tests of the training data: collage statistics (Perlin against Voronoi), determinism,
//! label consistency, texture-folder loading (corrupt files, folds) and the evaluation sampler.
//! Synthetic texture folders are made in temporary directories; one test reads
//! `shared/textures/ambientcg` when present and skips with a message otherwise.

use std::path::{Path, PathBuf};

use mosts::train::augment::AugmentConfig;
use mosts::train::collage::{Collage, CollageConfig, CollageGenerator, CollageKind};
use mosts::train::dataset::{
    fold_classes, ClassSelection, LabelMode, LoadOptions, RgbImage, TextureSet,
};
use mosts::train::metrics::{ConfusionMatrix, EvalSampler};
use mosts::train::TrainDataError;
use mosts::util::rng::Rng;

/// A noisy texture of a base colour (seeded), `w x h`.
fn noisy(w: usize, h: usize, base: [u8; 3], seed: u64) -> RgbImage {
    let mut rng = Rng::new(seed);
    let mut data = Vec::with_capacity(w * h * 3);
    for _ in 0..w * h {
        for c in base {
            let v = i32::from(c) + rng.below(41) as i32 - 20;
            data.push(v.clamp(0, 255) as u8);
        }
    }
    RgbImage {
        width: w,
        height: h,
        data,
    }
}

fn solid(w: usize, h: usize, rgb: [u8; 3]) -> RgbImage {
    RgbImage {
        width: w,
        height: h,
        data: rgb.iter().copied().cycle().take(w * h * 3).collect(),
    }
}

/// 8 classes x 3 images of 300 x 260 noisy textures.
fn synthetic_set(mode: LabelMode) -> TextureSet {
    let mut items = Vec::new();
    for c in 0..8u64 {
        for i in 0..3u64 {
            let base = [(30 * c) as u8, (255 - 25 * c) as u8, (60 + 20 * i) as u8];
            items.push((format!("class{c}"), noisy(300, 260, base, c * 10 + i)));
        }
    }
    TextureSet::from_images(items, mode).unwrap()
}

fn collage_cfg(kind: CollageKind) -> CollageConfig {
    CollageConfig {
        kind,
        ..CollageConfig::default()
    }
}

/// 8-connected components of each layer (a digitised convex cell is 8-connected; thin diagonal
/// slivers can break 4-connectivity) in the owner map: `counts[m]`, 0 for absent layers.
fn components(owner: &[u8], size: usize, layers: usize) -> Vec<usize> {
    let mut seen = vec![false; owner.len()];
    let mut counts = vec![0usize; layers];
    let mut stack = Vec::new();
    for start in 0..owner.len() {
        if seen[start] {
            continue;
        }
        let m = owner[start];
        counts[m as usize] += 1;
        seen[start] = true;
        stack.push(start);
        while let Some(p) = stack.pop() {
            let (x, y) = (p % size, p / size);
            for (dx, dy) in [
                (-1i64, -1i64),
                (0, -1),
                (1, -1),
                (-1, 0),
                (1, 0),
                (-1, 1),
                (0, 1),
                (1, 1),
            ] {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                if nx < 0 || ny < 0 || nx >= size as i64 || ny >= size as i64 {
                    continue;
                }
                let q = ny as usize * size + nx as usize;
                if !seen[q] && owner[q] == m {
                    seen[q] = true;
                    stack.push(q);
                }
            }
        }
    }
    counts
}

/// For each adjacent pair of layers with at least `min_px` border pixels: the RMS distance of
/// the border pixels (pixels of the lower layer with a 4-neighbour of the higher) to their best
/// total-least-squares line, in pixels. Straight borders give about 0.3-0.5 px.
fn border_line_rms(owner: &[u8], size: usize, layers: usize, min_px: usize) -> Vec<f64> {
    let mut pts: Vec<Vec<(f64, f64)>> = vec![Vec::new(); layers * layers];
    for y in 0..size {
        for x in 0..size {
            let a = owner[y * size + x] as usize;
            let mut add = |b: usize| {
                if a < b {
                    pts[a * layers + b].push((x as f64, y as f64));
                }
            };
            if x + 1 < size {
                add(owner[y * size + x + 1] as usize);
            }
            if x > 0 {
                add(owner[y * size + x - 1] as usize);
            }
            if y + 1 < size {
                add(owner[(y + 1) * size + x] as usize);
            }
            if y > 0 {
                add(owner[(y - 1) * size + x] as usize);
            }
        }
    }
    let mut out = Vec::new();
    for mut p in pts.into_iter() {
        p.dedup();
        if p.len() < min_px {
            continue;
        }
        let n = p.len() as f64;
        let (mx, my) = (
            p.iter().map(|q| q.0).sum::<f64>() / n,
            p.iter().map(|q| q.1).sum::<f64>() / n,
        );
        let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
        for (x, y) in &p {
            sxx += (x - mx) * (x - mx);
            syy += (y - my) * (y - my);
            sxy += (x - mx) * (y - my);
        }
        let (sxx, syy, sxy) = (sxx / n, syy / n, sxy / n);
        // Smallest eigenvalue of the 2x2 covariance = mean squared distance to the best line.
        let tr = sxx + syy;
        let det = sxx * syy - sxy * sxy;
        let lmin = tr / 2.0 - ((tr * tr / 4.0 - det).max(0.0)).sqrt();
        out.push(lmin.max(0.0).sqrt());
    }
    out
}

struct Stats {
    area_std: f64,
    mean_components: f64,
    multi_component_share: f64,
    border_rms: Vec<f64>,
}

fn stats(kind: CollageKind, seeds: u64) -> Stats {
    let set = synthetic_set(LabelMode::Class);
    let mut gen = CollageGenerator::new(collage_cfg(kind)).unwrap();
    let (mut area_std, mut comp_sum, mut comp_n, mut multi) = (0.0, 0usize, 0usize, 0usize);
    let mut border_rms = Vec::new();
    for s in 0..seeds {
        let c = gen.sample(&set, 1000 + s, 0).unwrap();
        let k = c.spec.as_ref().unwrap().layers.len();
        let size = c.size;
        let mut area = vec![0usize; k];
        for &o in &c.owner {
            area[o as usize] += 1;
        }
        let fr: Vec<f64> = area
            .iter()
            .map(|&a| a as f64 / (size * size) as f64)
            .collect();
        let mean = 1.0 / k as f64;
        area_std += (fr.iter().map(|f| (f - mean) * (f - mean)).sum::<f64>() / k as f64).sqrt();
        for n in components(&c.owner, size, k).into_iter().filter(|&n| n > 0) {
            comp_sum += n;
            comp_n += 1;
            multi += usize::from(n > 1);
        }
        border_rms.extend(border_line_rms(&c.owner, size, k, 30));
    }
    border_rms.sort_by(|a, b| a.total_cmp(b));
    Stats {
        area_std: area_std / seeds as f64,
        mean_components: comp_sum as f64 / comp_n as f64,
        multi_component_share: multi as f64 / comp_n as f64,
        border_rms,
    }
}

#[test]
fn perlin_regions_are_unbalanced_disconnected_and_curved_voronoi_not() {
    let p = stats(CollageKind::Perlin, 150);
    let v = stats(CollageKind::Voronoi, 150);
    let median = |x: &[f64]| x[x.len() / 2];
    println!(
        "perlin: area std {:.3}, components {:.2} ({:.0}% multi), border rms median {:.2} px; \
         voronoi: area std {:.3}, components {:.2}, border rms median {:.2} max {:.2} px",
        p.area_std,
        p.mean_components,
        100.0 * p.multi_component_share,
        median(&p.border_rms),
        v.area_std,
        v.mean_components,
        median(&v.border_rms),
        v.border_rms.last().copied().unwrap_or(0.0)
    );
    // Area balance: Perlin layers (later ones cover earlier ones) are less balanced.
    assert!(
        p.area_std > 1.1 * v.area_std,
        "area std perlin {} voronoi {}",
        p.area_std,
        v.area_std
    );
    // Voronoi cells are convex: exactly one region each. Perlin layers are often disconnected.
    assert!(
        v.multi_component_share < 0.01,
        "voronoi multi-region share {}",
        v.multi_component_share
    );
    assert!(
        p.mean_components > 1.5,
        "perlin components {}",
        p.mean_components
    );
    assert!(p.multi_component_share > 0.3);
    // Borders: Voronoi borders lie on straight lines (RMS distance to a line under 1 px), Perlin
    // borders are curved (median several pixels).
    assert!(!v.border_rms.is_empty() && !p.border_rms.is_empty());
    assert!(
        v.border_rms.iter().all(|&r| r < 1.0),
        "voronoi border off its line by {:?}",
        v.border_rms.last()
    );
    assert!(
        median(&p.border_rms) > 4.0,
        "perlin median border rms {}",
        median(&p.border_rms)
    );
}

#[test]
fn collage_is_deterministic_for_a_seed() {
    let set = synthetic_set(LabelMode::Class);
    for kind in [
        CollageKind::Perlin,
        CollageKind::Voronoi,
        CollageKind::Mixed,
    ] {
        let mut g1 = CollageGenerator::new(collage_cfg(kind)).unwrap();
        let mut g2 = CollageGenerator::new(collage_cfg(kind)).unwrap();
        // g2 first makes other samples: sample (seed, index) must not depend on history.
        for i in 0..3 {
            g2.sample(&set, 9, i).unwrap();
        }
        let a = g1.sample(&set, 42, 7).unwrap();
        let b = g2.sample(&set, 42, 7).unwrap();
        assert_eq!(a.query, b.query);
        assert_eq!(a.reference, b.reference);
        assert_eq!(a.label, b.label);
        assert_eq!(a.spec, b.spec);
        let c = g1.sample(&set, 43, 7).unwrap();
        assert_ne!(a.query, c.query);
        // generate_into with reused buffers gives the same as a fresh collage.
        let mut reused = c.clone();
        let mut rng = Rng::fork(42, 7);
        g1.generate_into(&set, &mut rng, &mut reused).unwrap();
        assert_eq!(reused.query, a.query);
        assert_eq!(reused.label, a.label);
    }
}

#[test]
fn mixed_collages_are_perlin_or_voronoi_per_sample() {
    let set = synthetic_set(LabelMode::Class);
    let mut g = CollageGenerator::new(collage_cfg(CollageKind::Mixed)).unwrap();
    let (mut perlin, mut voronoi) = (0, 0);
    for i in 0..60 {
        let c = g.sample(&set, 5, i).unwrap();
        let spec = c.spec.as_ref().unwrap();
        let k = spec.layers.len();
        let parts = components(&c.owner, c.size, k);
        match spec.kind {
            CollageKind::Voronoi => {
                voronoi += 1;
                // Convex cells: each present layer is one piece.
                assert!(
                    parts.iter().all(|&n| n <= 1),
                    "voronoi sample {i}: {parts:?}"
                );
            }
            CollageKind::Perlin => perlin += 1,
            CollageKind::Mixed => panic!("sample {i}: a drawn spec holds mixed"),
        }
    }
    assert!(
        perlin >= 15 && voronoi >= 15,
        "{perlin} perlin, {voronoi} voronoi of 60"
    );
    // The other kinds keep their streams: resolving them draws nothing.
    for kind in [CollageKind::Perlin, CollageKind::Voronoi] {
        let mut a = Rng::new(11);
        let mut b = a.clone();
        assert_eq!(kind.resolve(&mut a), kind);
        assert_eq!(a.next_u64(), b.next_u64(), "{kind} drew from the stream");
    }
}

#[test]
fn label_is_one_exactly_where_the_target_texture_shows() {
    // Solid colours, no augmentation: a pixel shows the target iff it has the target's colour.
    let colours = [
        [200u8, 30, 30],
        [30, 200, 30],
        [30, 30, 200],
        [200, 200, 30],
        [30, 200, 200],
        [90, 90, 90],
    ];
    let mut items = Vec::new();
    for (c, rgb) in colours.iter().enumerate() {
        for _ in 0..2 {
            items.push((format!("c{c}"), solid(64, 64, *rgb)));
        }
    }
    let set = TextureSet::from_images(items, LabelMode::Class).unwrap();
    for kind in [CollageKind::Perlin, CollageKind::Voronoi] {
        let cfg = CollageConfig {
            size: 128,
            kind,
            augment: AugmentConfig::none(),
            ..CollageConfig::default()
        };
        let mut gen = CollageGenerator::new(cfg).unwrap();
        let mut ks = [0usize; 6];
        for s in 0..60 {
            let c: Collage = gen.sample(&set, s, 0).unwrap();
            let spec = c.spec.as_ref().unwrap();
            ks[spec.layers.len()] += 1;
            let target_rgb = colours[set.images[spec.layers[0].image].class];
            for p in 0..c.label.len() {
                let q = &c.query[p * 3..p * 3 + 3];
                assert_eq!(
                    c.label[p] == 1,
                    q == target_rgb,
                    "{kind} seed {s} pixel {p}"
                );
                assert_eq!(c.label[p] == 1, c.owner[p] == 0);
            }
            assert!(c.label.iter().all(|&v| v <= 1));
            // The reference is a different image of the target class; others are other classes.
            assert_ne!(spec.reference.image, spec.layers[0].image);
            assert_eq!(
                set.images[spec.reference.image].class,
                set.images[spec.layers[0].image].class
            );
            assert!(c.reference.chunks(3).all(|p| p == target_rgb));
            for l in &spec.layers[1..] {
                assert_ne!(
                    set.images[l.image].class,
                    set.images[spec.layers[0].image].class
                );
            }
        }
        // 2 to 5 textures, each count drawn.
        assert_eq!(ks[0] + ks[1], 0);
        assert!(ks[2..].iter().all(|&n| n > 0), "texture counts {ks:?}");
    }
}

#[test]
fn identity_mode_takes_the_reference_from_another_view_of_the_same_image() {
    let set = synthetic_set(LabelMode::Identity);
    assert_eq!(set.identities.len(), 24);
    let mut gen = CollageGenerator::new(collage_cfg(CollageKind::Perlin)).unwrap();
    for s in 0..20 {
        let c = gen.sample(&set, s, 1).unwrap();
        let spec = c.spec.unwrap();
        assert_eq!(spec.reference.image, spec.layers[0].image);
        assert_ne!(spec.reference.view, spec.layers[0].view);
    }
}

fn write_png(path: &Path, img: &RgbImage) {
    image::save_buffer(
        path,
        &img.data,
        img.width as u32,
        img.height as u32,
        image::ExtendedColorType::Rgb8,
    )
    .unwrap();
}

#[test]
fn loading_skips_corrupt_files_and_names_missing_folders() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("images");
    for (c, rgb) in [("bricks", [150u8, 60, 40]), ("carpet", [60, 60, 150])] {
        std::fs::create_dir_all(root.join(c)).unwrap();
        write_png(&root.join(c).join("a.png"), &noisy(40, 30, rgb, 1));
        write_png(&root.join(c).join("b.PNG"), &noisy(40, 30, rgb, 2));
    }
    // A JPEG, a corrupt PNG, a file that is not an image at all, and a text file (ignored).
    image::save_buffer(
        root.join("carpet").join("c.jpg"),
        &noisy(32, 32, [60, 60, 150], 3).data,
        32,
        32,
        image::ExtendedColorType::Rgb8,
    )
    .unwrap();
    std::fs::write(
        root.join("bricks").join("broken.png"),
        b"\x89PNG\r\n\x1a\nnot really",
    )
    .unwrap();
    std::fs::write(root.join("bricks").join("empty.jpg"), b"").unwrap();
    std::fs::write(root.join("bricks").join("notes.txt"), b"hello").unwrap();
    // DTD layout: the root holding images/ is accepted.
    let set = TextureSet::load(dir.path(), &LoadOptions::default()).unwrap();
    assert_eq!(set.classes, vec!["bricks", "carpet"]);
    assert_eq!(set.images.len(), 5);
    assert_eq!(set.skipped.len(), 2);
    assert!(set.skipped.iter().any(|(p, _)| p.ends_with("broken.png")));
    assert_eq!(set.identities.len(), 2);
    assert_eq!(
        (set.images[4].image.width, set.images[4].image.height),
        (32, 32)
    );

    let missing = dir.path().join("nope");
    let err = TextureSet::load(&missing, &LoadOptions::default()).unwrap_err();
    assert!(matches!(err, TrainDataError::MissingFolder { .. }));
    assert!(err.to_string().contains("nope"));
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(empty.join("someclass")).unwrap();
    let err = TextureSet::load(&empty, &LoadOptions::default()).unwrap_err();
    assert!(matches!(err, TrainDataError::Empty { .. }), "{err}");
    assert!(err.to_string().contains("empty"));
}

#[test]
fn fold_holdout_excludes_its_classes() {
    let dir = tempfile::tempdir().unwrap();
    let names = [
        "banded",
        "blotchy",
        "braided",
        "bubbly",
        "bumpy",
        "dotted",
        "grid",
        "zigzagged",
    ];
    for (i, n) in names.iter().enumerate() {
        std::fs::create_dir_all(dir.path().join(n)).unwrap();
        for j in 0..2 {
            write_png(
                &dir.path().join(n).join(format!("{n}_{j}.png")),
                &noisy(24, 24, [20 * i as u8, 100, 50], j),
            );
        }
    }
    let fold0 = fold_classes("dtd0").unwrap();
    let train = TextureSet::load(
        dir.path(),
        &LoadOptions {
            select: ClassSelection::Exclude(fold0.clone()),
            ..LoadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(train.classes, vec!["dotted", "grid", "zigzagged"]);
    assert!(train.images.iter().all(|i| !fold0
        .iter()
        .any(|f| i.path.to_string_lossy().contains(f.as_str()))));
    let eval = TextureSet::load(
        dir.path(),
        &LoadOptions {
            select: ClassSelection::Only(fold0.clone()),
            ..LoadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(eval.classes, fold0);
    let err = TextureSet::load(
        dir.path(),
        &LoadOptions {
            select: ClassSelection::Only(fold_classes("dtd1").unwrap()),
            ..LoadOptions::default()
        },
    )
    .unwrap_err();
    assert!(matches!(err, TrainDataError::UnknownClass { .. }));

    // The evaluation sampler of the protocol: one sample per image, target class i mod C,
    // everything from the held-out classes, fixed by the seed.
    let cfg = EvalSampler::protocol_config(64);
    let mut s1 = EvalSampler::new(&eval, cfg.clone(), None, 1).unwrap();
    let s2 = EvalSampler::new(&eval, cfg, None, 1).unwrap();
    assert_eq!(s1.len(), 10);
    assert_eq!(s1.items(), s2.items());
    for (i, item) in s1.items().iter().enumerate() {
        assert_eq!(item.class, i % 5);
        assert!((2..=5).contains(&item.spec.layers.len()));
        assert_ne!(item.spec.reference.image, item.spec.layers[0].image);
        for l in &item.spec.layers {
            assert!(l.image < eval.images.len());
        }
    }
    let mut a = Collage::default();
    let mut b = Collage::default();
    let ca = s1.render(&eval, 3, &mut a).unwrap();
    let cb = s1.render(&eval, 3, &mut b).unwrap();
    assert_eq!((ca, &a.label), (cb, &b.label));
    // Ground truth as prediction scores mIoU 1.
    let mut cm = ConfusionMatrix::new(eval.classes.len());
    for i in 0..s1.len() {
        let class = s1.render(&eval, i, &mut a).unwrap();
        let prob: Vec<f32> = a.label.iter().map(|&v| f32::from(v)).collect();
        cm.add(class, &a.label, &prob).unwrap();
    }
    assert!((cm.miou().unwrap() - 1.0).abs() < 1e-12);
}

fn shared_dir() -> Option<PathBuf> {
    let mut cands = Vec::new();
    if let Ok(p) = std::env::var("MOSTS_SHARED") {
        cands.push(PathBuf::from(p));
    }
    cands.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared"));
    cands.push(PathBuf::from("/work/shared"));
    cands
        .into_iter()
        .find(|p| p.join("textures/ambientcg").is_dir())
}

#[test]
fn ambientcg_tiles_make_collages() {
    let Some(shared) = shared_dir() else {
        println!("skipping: shared/textures/ambientcg not found (set MOSTS_SHARED)");
        return;
    };
    let root = shared.join("textures/ambientcg");
    let opts = LoadOptions {
        mode: LabelMode::Identity,
        ..LoadOptions::default()
    };
    let set = TextureSet::load(&root, &opts).unwrap();
    println!(
        "ambientCG: {} images, {} classes, {:.1} MB, {} skipped",
        set.images.len(),
        set.classes.len(),
        set.pixel_bytes() as f64 / 1e6,
        set.skipped.len()
    );
    assert!(set.images.len() >= 1400);
    assert!(set.classes.len() >= 50);
    assert_eq!(set.identities.len(), set.images.len());
    // Contact-sheet margins are trimmed: about 90 raw tiles end in a blank white row or column;
    // after loading only whitish textures kept whole may (none at the time of writing).
    let blank = |px: &mut dyn Iterator<Item = &[u8]>, n: usize| {
        px.filter(|p| p.iter().all(|&c| c >= 235)).count() * 50 >= n * 49
    };
    let with_margin = set
        .images
        .iter()
        .filter(|t| {
            let i = &t.image;
            let last_row = &i.data[(i.height - 1) * i.width * 3..];
            let mut row = last_row.chunks(3);
            let mut col = (0..i.height)
                .map(|y| &i.data[(y * i.width + i.width - 1) * 3..(y * i.width + i.width) * 3]);
            blank(&mut row, i.width) || blank(&mut col, i.height)
        })
        .count();
    println!("tiles still ending in a blank white line: {with_margin}");
    assert!(with_margin < 10);
    for kind in [CollageKind::Perlin, CollageKind::Voronoi] {
        let mut gen = CollageGenerator::new(collage_cfg(kind)).unwrap();
        let mut frac = 0.0;
        for i in 0..20 {
            let c = gen.sample(&set, 5, i).unwrap();
            assert_eq!(c.query.len(), 256 * 256 * 3);
            assert!(c
                .label
                .iter()
                .zip(&c.owner)
                .all(|(&l, &o)| (l == 1) == (o == 0)));
            frac += c.target_fraction() / 20.0;
        }
        assert!(
            frac > 0.1 && frac < 0.9,
            "{kind}: mean target fraction {frac}"
        );
    }
}

/// Our Perlin masks against the statistics of the authors' own code (perlin_noise + OpenCV), from
/// `fixtures/collage/authors_perlin_stats.json` (made by the script beside it).
#[test]
fn perlin_statistics_match_the_authors_generator() {
    let text = include_str!("../fixtures/collage/authors_perlin_stats.json");
    let v: serde_json::Value = serde_json::from_str(text).unwrap();
    let set = synthetic_set(LabelMode::Class);
    for k in 2..=5usize {
        let want = &v[k.to_string()];
        let cfg = CollageConfig {
            min_textures: k,
            max_textures: k,
            ..collage_cfg(CollageKind::Perlin)
        };
        let mut gen = CollageGenerator::new(cfg).unwrap();
        let trials = 150;
        let (mut frac, mut regions) = (0.0, 0.0);
        for s in 0..trials {
            let c = gen.sample(&set, 77, s).unwrap();
            frac += c.target_fraction() as f64 / trials as f64;
            regions += components(&c.owner, c.size, k)[0] as f64 / trials as f64;
        }
        let mut masker = mosts::train::perlin::PerlinMasker::new(256);
        let mut mask = vec![0u8; 256 * 256];
        let mut rng = Rng::new(k as u64);
        let mut cover = 0.0;
        for _ in 0..trials {
            masker.mask(&mut rng, mosts::train::perlin::frequency_for(k), &mut mask);
            cover += mask.iter().map(|&m| m as f64).sum::<f64>() / (256.0 * 256.0 * trials as f64);
        }
        let (wf, wc, wr) = (
            want["target_fraction_mean"].as_f64().unwrap(),
            want["layer_coverage_mean"].as_f64().unwrap(),
            want["target_regions_mean"].as_f64().unwrap(),
        );
        println!(
            "k={k}: target fraction {frac:.3} (authors {wf:.3}), layer coverage {cover:.3} ({wc:.3}), \
             target regions {regions:.2} ({wr:.2})"
        );
        assert!(
            (frac - wf).abs() < 0.06,
            "k={k} target fraction {frac} vs {wf}"
        );
        assert!((cover - wc).abs() < 0.04, "k={k} coverage {cover} vs {wc}");
        assert!(
            (regions - wr).abs() < 0.35 * wr,
            "k={k} regions {regions} vs {wr}"
        );
    }
}

#[test]
fn collage_command_writes_triples_and_an_index() {
    let dir = tempfile::tempdir().unwrap();
    let tex = dir.path().join("tex");
    for (c, rgb) in [
        ("wood", [120u8, 80, 40]),
        ("tiles", [200, 200, 210]),
        ("carpet", [40, 40, 120]),
    ] {
        std::fs::create_dir_all(tex.join(c)).unwrap();
        for j in 0..2 {
            write_png(
                &tex.join(c).join(format!("{j}.png")),
                &noisy(80, 70, rgb, j),
            );
        }
    }
    let out = dir.path().join("out");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["collage", "--textures"])
        .arg(&tex)
        .arg("--out")
        .arg(&out)
        .args([
            "--count",
            "3",
            "--seed",
            "5",
            "--kind",
            "voronoi",
            "--size",
            "64",
            "--holdout",
            "carpet",
        ])
        .status()
        .unwrap();
    assert!(status.success());
    for i in 0..3 {
        for s in ["query", "reference", "label"] {
            let p = out.join(format!("{i:06}_{s}.png"));
            let img = image::open(&p).unwrap();
            assert_eq!((img.width(), img.height()), (64, 64), "{}", p.display());
        }
        let label = image::open(out.join(format!("{i:06}_label.png")))
            .unwrap()
            .to_luma8();
        assert!(label.pixels().all(|p| p.0[0] == 0 || p.0[0] == 255));
    }
    let index = std::fs::read_to_string(out.join("index.csv")).unwrap();
    let lines: Vec<&str> = index.lines().collect();
    assert_eq!(lines.len(), 4);
    assert!(lines[0].starts_with("index,kind,textures,target_class"));
    assert!(lines[1..]
        .iter()
        .all(|l| l.contains(",voronoi,") && !l.contains("carpet")));
    // A missing folder is an error that names it.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args(["collage", "--textures", "/nonexistent/textures", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/textures"));
}

#[test]
fn negative_collages_show_no_layer_of_the_reference_identity() {
    let set = synthetic_set(LabelMode::Class);
    let cfg = CollageConfig {
        negatives: 1.0,
        ..collage_cfg(CollageKind::Mixed)
    };
    let mut g = CollageGenerator::new(cfg.clone()).unwrap();
    for i in 0..30 {
        let c = g.sample(&set, 5, i).unwrap();
        let spec = c.spec.as_ref().unwrap();
        assert!(spec.negative, "sample {i}");
        assert!(
            c.label.iter().all(|&v| v == 0),
            "sample {i}: label not empty"
        );
        let r = spec.reference.identity;
        assert!(
            spec.layers.iter().all(|l| l.identity != r),
            "sample {i}: a layer shows the reference's identity {r}"
        );
        assert!(spec.layers.len() >= cfg.min_textures, "sample {i}");
    }
    // Half of them at 0.5; the positives are as before (the target shows, layer 0).
    let mut g = CollageGenerator::new(CollageConfig {
        negatives: 0.5,
        ..cfg.clone()
    })
    .unwrap();
    let mut neg = 0;
    for i in 0..80 {
        let c = g.sample(&set, 9, i).unwrap();
        let spec = c.spec.as_ref().unwrap();
        if spec.negative {
            neg += 1;
        } else {
            assert_eq!(spec.layers[0].identity, spec.reference.identity);
            assert!(c.label.iter().any(|&v| v != 0), "positive sample {i}");
        }
    }
    assert!((20..=60).contains(&neg), "{neg} negatives of 80");
    // Out of range is refused.
    for bad in [-0.1f32, 1.5, f32::NAN] {
        let e = CollageGenerator::new(CollageConfig {
            negatives: bad,
            ..cfg.clone()
        });
        assert!(e.is_err(), "negatives {bad}");
    }
}

/// Chromaticity (r, g) / (r + g + b) of a pixel, or `None` when too dark to tell.
fn chroma(px: &[u8]) -> Option<(f32, f32)> {
    let s = px.iter().map(|&v| f32::from(v)).sum::<f32>();
    (s > 60.0).then(|| (f32::from(px[0]) / s, f32::from(px[1]) / s))
}

#[test]
fn room_samples_label_the_target_floor_and_cut_the_reference_from_it() {
    // Eight classes of flat, saturated colours: shading scales a pixel, its chromaticity stays.
    let palette: [[u8; 3]; 8] = [
        [220, 40, 40],
        [40, 200, 40],
        [40, 40, 220],
        [220, 220, 40],
        [220, 40, 220],
        [40, 220, 220],
        [160, 80, 20],
        [20, 80, 160],
    ];
    let items = palette
        .iter()
        .enumerate()
        .map(|(c, &rgb)| (format!("class{c}"), solid(96, 96, rgb)))
        .collect();
    let set = TextureSet::from_images(items, LabelMode::Class).unwrap();
    let cfg = CollageConfig {
        rooms: 1.0,
        ..collage_cfg(CollageKind::Mixed)
    };
    // Low robot cameras, then high views (--rooms-high: more wall and ceiling in the frame).
    for high in [0.0f32, 1.0] {
        let mut g = CollageGenerator::new(CollageConfig {
            rooms_high: high,
            ..cfg.clone()
        })
        .unwrap();
        let near = |px: &[u8], rgb: [u8; 3]| match (chroma(px), chroma(&rgb)) {
            (Some(a), Some(b)) => (a.0 - b.0).abs() < 0.04 && (a.1 - b.1).abs() < 0.04,
            _ => false,
        };
        let mut rooms = 0;
        for i in 0..12 {
            let c = g.sample(&set, 3, i).unwrap();
            assert_eq!(c.size, 256);
            assert_eq!(c.query.len(), 256 * 256 * 3);
            let Some((floor, patches)) = c.room.clone() else {
                // No floor square in any pose: a collage instead.
                assert!(c.spec.is_some(), "sample {i}: neither room nor collage");
                continue;
            };
            rooms += 1;
            assert!(c.spec.is_none());
            let fc = set.images[floor].class;
            assert!(
                patches.iter().all(|&p| set.images[p].class != fc),
                "sample {i}: a patch of the floor's class"
            );
            let rgb = palette[fc];
            let floor_px: Vec<usize> = (0..c.label.len()).filter(|&p| c.label[p] != 0).collect();
            assert!(
                floor_px.len() > 256 * 256 / 50,
                "high {high}, sample {i}: {} floor pixels",
                floor_px.len()
            );
            let on = floor_px
                .iter()
                .filter(|&&p| near(&c.query[p * 3..p * 3 + 3], rgb))
                .count();
            assert!(
                on as f64 >= 0.9 * floor_px.len() as f64,
                "sample {i}: {on} of {} labelled pixels show the floor colour",
                floor_px.len()
            );
            let ref_on = c
                .reference
                .chunks_exact(3)
                .filter(|px| near(px, rgb))
                .count();
            assert!(
                ref_on as f64 >= 0.9 * (256 * 256) as f64,
                "sample {i}: {ref_on} reference pixels show the floor colour"
            );
            let off = (0..c.label.len())
                .filter(|&p| c.label[p] == 0 && near(&c.query[p * 3..p * 3 + 3], rgb))
                .count();
            let unlabelled = c.label.len() - floor_px.len();
            assert!(
                (off as f64) < 0.1 * unlabelled.max(1) as f64,
                "sample {i}: {off} of {unlabelled} pixels outside the label show the floor colour"
            );
            // Deterministic: the same index gives the same bytes.
            let again = g.sample(&set, 3, i).unwrap();
            assert_eq!(
                (again.query, again.label),
                (c.query.clone(), c.label.clone())
            );
            assert_eq!(again.reference, c.reference);
        }
        assert!(
            rooms >= 8,
            "high {high}: only {rooms} of 12 samples were rooms"
        );
    }
    // At 0.5 about half; out of range is refused.
    let mut half = CollageGenerator::new(CollageConfig {
        rooms: 0.5,
        ..cfg.clone()
    })
    .unwrap();
    let n = (0..40)
        .filter(|&i| half.sample(&set, 11, i).unwrap().room.is_some())
        .count();
    assert!((8..=32).contains(&n), "{n} rooms of 40");
    for bad in [-0.1f32, 1.5, f32::NAN] {
        let e = CollageGenerator::new(CollageConfig {
            rooms: bad,
            ..cfg.clone()
        });
        assert!(e.is_err(), "rooms {bad}");
        let e = CollageGenerator::new(CollageConfig {
            rooms_high: bad,
            ..cfg.clone()
        });
        assert!(e.is_err(), "rooms_high {bad}");
    }
}
