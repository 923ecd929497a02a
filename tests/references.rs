//! Several cached references: one reference equals the Siamese run; two identical references equal
//! one; adding a reference never lowers the similarity, and the two-reference output matches the
//! documented rule (per-pixel maximum of the similarity maps) computed by hand through
//! `set_reference_embeddings`. Seeded random model, no shared data needed.

use mosts::nn::model::random_store;
use mosts::nn::weights::ModelMeta;
use mosts::nn::{Engine, EngineOptions, NnError};

fn engine() -> Engine {
    let meta = ModelMeta {
        input_size: 64,
        ..ModelMeta::default()
    };
    let options = EngineOptions {
        max_references: 3,
        ..EngineOptions::default()
    };
    Engine::from_store(random_store(&meta, 11), &options).expect("random model")
}

fn image(seed: usize, n: usize) -> Vec<f32> {
    (0..n * n * 3)
        .map(|i| ((i * (seed + 3) + seed * 7) % 251) as f32 / 251.0)
        .collect()
}

#[test]
fn one_reference_equals_siamese_and_duplicates_change_nothing() {
    let mut e = engine();
    let n = e.input_size();
    let (q, r) = (image(1, n), image(2, n));
    let siamese = e.forward(&q, &r).expect("siamese").to_vec();
    e.set_reference(&r).expect("set");
    let cached = e.forward_query(&q).expect("cached").to_vec();
    assert_eq!(siamese, cached);
    e.set_references(&[&r, &r]).expect("two equal");
    let dup = e.forward_query(&q).expect("dup").to_vec();
    assert_eq!(siamese, dup);
}

#[test]
fn two_references_use_the_max_similarity() {
    let mut e = engine();
    let n = e.input_size();
    let (q, r1, r2) = (image(1, n), image(2, n), image(3, n));
    let mut e1 = vec![0.0; 1024];
    let mut e2 = vec![0.0; 1024];
    e.reference_embedding(&r1, &mut e1).expect("e1");
    e.reference_embedding(&r2, &mut e2).expect("e2");
    e.set_references(&[&r1, &r2]).expect("two");
    let both = e.forward_query(&q).expect("both").to_vec();
    // Same through precomputed embeddings, in the other order (max is symmetric).
    e.set_reference_embeddings(&[&e2, &e1]).expect("embeddings");
    let swapped = e.forward_query(&q).expect("swapped").to_vec();
    assert_eq!(both, swapped);
    let sim_both = e.similarity().to_vec();
    e.set_reference_embeddings(&[&e1]).expect("one");
    e.forward_query(&q).expect("only1");
    let sim1 = e.similarity().to_vec();
    e.set_reference_embeddings(&[&e2]).expect("two");
    e.forward_query(&q).expect("only2");
    let sim2 = e.similarity().to_vec();
    assert_eq!(sim_both.len(), 4); // 64 / 32 = 2x2 grid
    for i in 0..sim_both.len() {
        assert_eq!(sim_both[i], sim1[i].max(sim2[i]), "pixel {i}");
    }
    assert!(both
        .iter()
        .all(|p| p.is_finite() && (0.0..=1.0).contains(p)));
}

#[test]
fn errors_name_the_problem() {
    let mut e = engine();
    let n = e.input_size();
    assert!(matches!(
        e.forward_query(&image(1, n)),
        Err(NnError::NoReference)
    ));
    let err = e.forward_query(&[0.0; 5]).expect_err("bad size");
    assert!(err.to_string().contains("[64, 64, 3]"), "{err}");
    let r = image(2, n);
    assert!(
        e.set_references(&[&r, &r, &r, &r]).is_err(),
        "over capacity"
    );
}

#[test]
fn two_threads_siamese_matches_one_thread() {
    let meta = ModelMeta {
        input_size: 64,
        ..ModelMeta::default()
    };
    let run = |threads| {
        let options = EngineOptions {
            threads,
            ..EngineOptions::default()
        };
        let mut e = Engine::from_store(random_store(&meta, 11), &options).expect("random model");
        let n = e.input_size();
        let p = e
            .forward(&image(1, n), &image(2, n))
            .expect("siamese")
            .to_vec();
        let r = e.reference_embeddings().next().expect("ref").to_vec();
        let c = e.forward_query(&image(1, n)).expect("cached").to_vec();
        (p, r, c)
    };
    let (p1, r1, c1) = run(1);
    let (p2, r2, c2) = run(2);
    let max = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    };
    assert!(max(&p1, &p2) <= 1e-5 && max(&r1, &r2) <= 1e-5 && max(&c1, &c2) <= 1e-5);
    assert!(
        max(&p2, &c2) <= 1e-6,
        "siamese and cached agree with 2 threads"
    );
}
