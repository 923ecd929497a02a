//! `mosts soup` averages committed model files of one lineage into a model the engine runs, with
//! no operating threshold (it is chosen again); it refuses another architecture naming the file,
//! and refuses to overwrite an input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mosts::nn::checkpoint::read_safetensors;
use mosts::nn::weights::THRESHOLD_KEY;

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/models")
}

fn soup(out: &Path, inputs: &[PathBuf]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mosts"))
        .arg("soup")
        .arg("--out")
        .arg(out)
        .args(inputs)
        .output()
        .expect("runs")
}

#[test]
fn averages_one_lineage_and_refuses_others() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (a, b) = (
        models().join("real-best.safetensors"),
        models().join("real-run.safetensors"),
    );
    let out = dir.path().join("soup.safetensors");
    let r = soup(&out, &[a.clone(), b.clone()]);
    let text = String::from_utf8_lossy(&r.stdout);
    assert!(
        r.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(text.contains("mean of 2 models"), "{text}");
    let (s, x, y) = (
        read_safetensors(&out).expect("soup"),
        read_safetensors(&a).expect("a"),
        read_safetensors(&b).expect("b"),
    );
    assert!(!s.metadata.contains_key(THRESHOLD_KEY));
    assert!(x.metadata.contains_key(THRESHOLD_KEY));
    // The frozen backbone is copied exactly; a head tensor is the mean.
    let name = "encode._blocks.0._depthwise_conv.weight";
    assert!(s.tensors[name].data == x.tensors[name].data);
    let name = "embedding.0.weight";
    let (m, u, v) = (
        s.tensors[name].to_f32().unwrap(),
        x.tensors[name].to_f32().unwrap(),
        y.tensors[name].to_f32().unwrap(),
    );
    assert!(u != v, "the two models' heads differ");
    for ((m, u), v) in m.iter().zip(&u).zip(&v) {
        assert_eq!(*m, ((f64::from(*u) + f64::from(*v)) / 2.0) as f32);
    }

    let other = models().join("mobilenetv2-v0.safetensors");
    let r = soup(&dir.path().join("bad.safetensors"), &[a.clone(), other]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    assert!(
        err.contains("mobilenetv2-v0.safetensors") && err.contains("mosts.backbone"),
        "{err}"
    );
    assert!(!dir.path().join("bad.safetensors").exists());

    let r = soup(&a, &[a.clone(), b]);
    assert!(!r.status.success());
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("is one of the inputs"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
}

/// The committed candidate `real-soup.safetensors` is a soup (its source says so) with the frozen
/// backbone of `real-best` byte for byte, a head that is neither ingredient's, and the operating
/// threshold chosen for it on DAS validation data (0.3, model card).
#[test]
fn committed_real_soup_is_a_soup_of_real_best_with_its_threshold() {
    let s = read_safetensors(&models().join("real-soup.safetensors")).expect("real-soup");
    let b = read_safetensors(&models().join("real-best.safetensors")).expect("real-best");
    assert!(
        s.metadata["mosts.source"].starts_with("mosts soup: mean of 2 models")
            && s.metadata["mosts.source"].contains("real-best.safetensors"),
        "{:?}",
        s.metadata
    );
    assert_eq!(s.metadata[THRESHOLD_KEY], "0.3");
    assert_eq!(
        s.tensors.keys().collect::<Vec<_>>(),
        b.tensors.keys().collect::<Vec<_>>()
    );
    for (name, t) in &s.tensors {
        if name.starts_with("encode.") {
            assert!(t.data == b.tensors[name].data, "{name}");
        }
    }
    assert!(s.tensors["embedding.0.weight"].data != b.tensors["embedding.0.weight"].data);
    mosts::nn::Engine::load(&models().join("real-soup.safetensors")).expect("loads");
}
