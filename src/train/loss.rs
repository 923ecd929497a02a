//! The MOSTS training loss on one sample's output (DESIGN.md, "Training"): Combo loss
//! `10 x class-balanced BCE + Dice` on the sigmoid probabilities `p = sigmoid(z)` of the 256 x 256
//! logits `z`.
//!
//! * Balanced BCE: `beta = 1 - mean(label)`; `-(1/N) sum [beta y log p + (1 - beta)(1 - y) log(1 - p)]`,
//!   logs clamped at -100 as PyTorch's `BCELoss` (computed from the logits as `-softplus`).
//! * Dice: `1 - (2 sum p y + 1) / (sum p + sum y + 1)` (smoothing 1).
//!
//! The gradient is taken with respect to the logits (the sigmoid folded in). A batch loss is the
//! mean of the samples' losses; pass `scale = 1 / batch` so the gradients match.

/// Weight of the balanced BCE in the Combo loss.
pub const BCE_WEIGHT: f64 = 10.0;
/// Dice smoothing term.
pub const DICE_SMOOTH: f64 = 1.0;
/// PyTorch's lower clamp of `log` in `BCELoss`.
const LOG_CLAMP: f64 = -100.0;

/// One sample's loss and its parts.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossParts {
    /// `BCE_WEIGHT * bce + dice`.
    pub total: f64,
    /// Class-balanced BCE.
    pub bce: f64,
    /// Dice loss.
    pub dice: f64,
}

fn softplus(x: f64) -> f64 {
    if x > 30.0 {
        x
    } else if x < -30.0 {
        x.exp()
    } else {
        x.exp().ln_1p()
    }
}

/// Weight of every pixel's BCE term in a sample whose label is empty, when the run trains on
/// negatives ([`combo_loss_with`]): the class-balanced BCE gives such a sample no BCE at all (its
/// `beta` is 1), and the Dice term's gradient, `1 / (sum p + 1)^2`, vanishes exactly when the
/// network accepts much of it. 0.5 weighs it as a sample with half its pixels on the target.
pub const EMPTY_LABEL_BCE_WEIGHT: f64 = 0.5;

/// Loss of logits `z` against `labels` (0 or 1, one byte per pixel); writes `dz = scale * dL/dz`.
pub fn combo_loss(z: &[f32], labels: &[u8], scale: f32, dz: &mut [f32]) -> LossParts {
    combo_loss_with(z, labels, scale, dz, None)
}

/// [`combo_loss`]; with `empty_weight`, a sample whose label is empty weighs its BCE by that
/// (the balanced `1 - beta` of its pixels) instead of 0.
pub fn combo_loss_with(
    z: &[f32],
    labels: &[u8],
    scale: f32,
    dz: &mut [f32],
    empty_weight: Option<f64>,
) -> LossParts {
    let n = z.len() as f64;
    let ysum: f64 = labels.iter().map(|&y| (y != 0) as u8 as f64).sum();
    let beta = match empty_weight {
        Some(w) if ysum == 0.0 => 1.0 - w,
        _ => 1.0 - ysum / n,
    };
    let (mut bce, mut psum, mut inter) = (0.0f64, 0.0f64, 0.0f64);
    for (&zi, &yi) in z.iter().zip(labels) {
        let zi = zi as f64;
        let p = 1.0 / (1.0 + (-zi).exp());
        psum += p;
        if yi != 0 {
            bce -= beta * (-softplus(-zi)).max(LOG_CLAMP);
            inter += p;
        } else {
            bce -= (1.0 - beta) * (-softplus(zi)).max(LOG_CLAMP);
        }
    }
    bce /= n;
    let den = psum + ysum + DICE_SMOOTH;
    let num = 2.0 * inter + DICE_SMOOTH;
    let dice = 1.0 - num / den;
    let s = scale as f64;
    for ((d, &zi), &yi) in dz.iter_mut().zip(z).zip(labels) {
        let p = 1.0 / (1.0 + (-(zi as f64)).exp());
        let y = (yi != 0) as u8 as f64;
        let dbce = -(beta * y * (1.0 - p) - (1.0 - beta) * (1.0 - y) * p) / n;
        let ddice_dp = -(2.0 * y * den - num) / (den * den);
        *d = (s * (BCE_WEIGHT * dbce + ddice_dp * p * (1.0 - p))) as f32;
    }
    LossParts {
        total: BCE_WEIGHT * bce + dice,
        bce,
        dice,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::grad::check::assert_grad;
    use crate::util::rng::Rng;

    #[test]
    fn gradient_matches_finite_differences() {
        let mut rng = Rng::new(51);
        let n = 200;
        let z: Vec<f32> = (0..n).map(|_| 2.0 * rng.normal()).collect();
        let y: Vec<u8> = (0..n).map(|i| (i % 3 == 0) as u8).collect();
        let mut dz = vec![0.0; n];
        combo_loss(&z, &y, 0.5, &mut dz);
        let f = |v: &[f32]| {
            let mut scratch = vec![0.0; n];
            0.5 * combo_loss(v, &y, 0.5, &mut scratch).total
        };
        assert_grad("combo loss", &z, &dz, f);
    }

    #[test]
    fn empty_label_weight() {
        // Without it an empty label has no BCE; with it, w * mean softplus(z), and its gradient.
        let mut rng = Rng::new(52);
        let n = 100;
        let z: Vec<f32> = (0..n).map(|_| rng.normal()).collect();
        let y = vec![0u8; n];
        let mut dz = vec![0.0; n];
        assert_eq!(combo_loss(&z, &y, 1.0, &mut dz).bce, 0.0);
        let l = combo_loss_with(&z, &y, 1.0, &mut dz, Some(EMPTY_LABEL_BCE_WEIGHT));
        let want: f64 = z.iter().map(|&v| softplus(v as f64)).sum::<f64>() / n as f64;
        assert!(
            (l.bce - EMPTY_LABEL_BCE_WEIGHT * want).abs() < 1e-9,
            "{l:?}"
        );
        let f = |v: &[f32]| {
            let mut scratch = vec![0.0; n];
            combo_loss_with(v, &y, 1.0, &mut scratch, Some(EMPTY_LABEL_BCE_WEIGHT)).total
        };
        assert_grad("combo loss, empty label", &z, &dz, f);
        // A label with a positive pixel is unchanged by the option.
        let mut y1 = y.clone();
        y1[3] = 1;
        let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
        let la = combo_loss(&z, &y1, 1.0, &mut a);
        let lb = combo_loss_with(&z, &y1, 1.0, &mut b, Some(EMPTY_LABEL_BCE_WEIGHT));
        assert_eq!((la, a), (lb, b));
    }

    #[test]
    fn known_values() {
        // p = 0.5 everywhere, half the labels on: beta = 0.5, bce = 0.5 ln 2, dice = 1 - (n/2 + 1)
        // / (n + 1).
        let z = vec![0.0f32; 4];
        let y = [1u8, 0, 1, 0];
        let mut dz = vec![0.0; 4];
        let l = combo_loss(&z, &y, 1.0, &mut dz);
        assert!((l.bce - 0.5 * 2f64.ln()).abs() < 1e-9);
        assert!((l.dice - (1.0 - 3.0 / 5.0)).abs() < 1e-9);
        // Perfect logits give a small loss.
        let z = [20.0f32, -20.0, 20.0, -20.0];
        let l = combo_loss(&z, &y, 1.0, &mut dz);
        assert!(l.total < 1e-6 + 1.0 - 5.0 / 5.0 + 1e-6, "{l:?}");
    }
}
