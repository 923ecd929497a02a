//! Test support: central finite differences against analytic gradients.

/// `sum(y * probe)` in f64: a scalar loss whose gradient with respect to `y` is `probe`.
pub fn probe_loss(y: &[f32], probe: &[f32]) -> f64 {
    y.iter()
        .zip(probe)
        .map(|(a, b)| *a as f64 * *b as f64)
        .sum()
}

/// Step of the central differences.
const EPS: f32 = 1e-3;
/// Coordinates checked per tensor (spread over the tensor).
const SAMPLES: usize = 40;

/// Check `analytic` (the gradient of `f` at `x`) against central differences on up to
/// [`SAMPLES`] coordinates: the relative error of the whole checked vector must stay under 1e-2.
pub fn assert_grad(name: &str, x: &[f32], analytic: &[f32], f: impl Fn(&[f32]) -> f64) {
    assert_grad_tol(name, x, analytic, f, 1e-2);
}

/// [`assert_grad`] with a given relative tolerance.
pub fn assert_grad_tol(
    name: &str,
    x: &[f32],
    analytic: &[f32],
    f: impl Fn(&[f32]) -> f64,
    tol: f64,
) {
    assert_eq!(x.len(), analytic.len(), "{name}: gradient length");
    let step = (x.len() / SAMPLES).max(1);
    let mut v = x.to_vec();
    let (mut num, mut den_a, mut den_f) = (0.0f64, 0.0f64, 0.0f64);
    let mut worst = (0usize, 0.0f64, 0.0f64);
    for i in (0..x.len()).step_by(step) {
        v[i] = x[i] + EPS;
        let up = f(&v);
        v[i] = x[i] - EPS;
        let down = f(&v);
        v[i] = x[i];
        let fd = (up - down) / (2.0 * (EPS as f64));
        let an = analytic[i] as f64;
        let d = (fd - an).abs();
        if d > (worst.1 - worst.2).abs() {
            worst = (i, fd, an);
        }
        num += (fd - an) * (fd - an);
        den_a += an * an;
        den_f += fd * fd;
    }
    let rel = num.sqrt() / den_a.sqrt().max(den_f.sqrt()).max(1e-9);
    assert!(
        rel < tol,
        "{name}: relative error {rel:.3e} (worst at {}: finite difference {:.6}, analytic {:.6})",
        worst.0,
        worst.1,
        worst.2
    );
    assert!(
        den_f.sqrt() > 1e-6,
        "{name}: gradient is zero everywhere, the check proves nothing"
    );
}
