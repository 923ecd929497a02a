//! Convolutions of the head with their backward passes, on batched NHWC activations stored as
//! row-major `[rows = batch * h * w, channels]` matrices, weights in PyTorch layout
//! (`[cout, cin, k, k]`, row-major), so the trainer's parameters are the checkpoint's tensors.
//!
//! * 1x1: `Y = X W^T`; `dX = dY W`; `dW += dY^T X` (three GEMMs on strided views).
//! * dense 3x3, pad 1, stride 1: im2col in PyTorch's `(ci, ky, kx)` order so the weight is the
//!   `[cout, cin * 9]` matrix as stored; backward = two GEMMs and col2im.
//! * depthwise 3x3, pad 1, stride 1: direct loops over channels (weights re-laid `[9][c]` per
//!   call so the channel loop is contiguous).

use super::gemm::{gemm, view, view_mut};

/// `y[m x cout] = x[m x cin] w^T` (`w` = `[cout, cin]`), or `+=` when `accumulate`.
#[allow(clippy::too_many_arguments)]
pub fn conv1x1_forward(
    threads: usize,
    x: &[f32],
    m: usize,
    cin: usize,
    w: &[f32],
    cout: usize,
    y: &mut [f32],
    accumulate: bool,
) {
    gemm(
        threads,
        view_mut(y, m, cout),
        view(x, m, cin),
        view(w, cout, cin).transpose(),
        accumulate,
    );
}

/// Backward of [`conv1x1_forward`]: `dw += dy^T x`; `dx = dy w` when `dx` is given.
#[allow(clippy::too_many_arguments)]
pub fn conv1x1_backward(
    threads: usize,
    x: &[f32],
    m: usize,
    cin: usize,
    w: &[f32],
    cout: usize,
    dy: &[f32],
    dw: &mut [f32],
    dx: Option<&mut [f32]>,
) {
    gemm(
        threads,
        view_mut(dw, cout, cin),
        view(dy, m, cout).transpose(),
        view(x, m, cin),
        true,
    );
    if let Some(dx) = dx {
        gemm(
            threads,
            view_mut(dx, m, cin),
            view(dy, m, cout),
            view(w, cout, cin),
            false,
        );
    }
}

/// im2col of a 3x3 pad-1 convolution over `batch` images of `h x w x c`: row `p` holds
/// `cols[p, ci * 9 + ky * 3 + kx] = x(py + ky - 1, px + kx - 1, ci)` (zero outside).
pub fn im2col3(x: &[f32], batch: usize, h: usize, w: usize, c: usize, cols: &mut [f32]) {
    let kk = 9 * c;
    for b in 0..batch {
        let xb = &x[b * h * w * c..(b + 1) * h * w * c];
        for py in 0..h {
            for px in 0..w {
                let row = &mut cols[((b * h + py) * w + px) * kk..][..kk];
                for ky in 0..3 {
                    let iy = py as isize + ky as isize - 1;
                    for kx in 0..3 {
                        let ix = px as isize + kx as isize - 1;
                        let t = ky * 3 + kx;
                        if iy < 0 || iy >= h as isize || ix < 0 || ix >= w as isize {
                            for ci in 0..c {
                                row[ci * 9 + t] = 0.0;
                            }
                        } else {
                            let src = &xb[(iy as usize * w + ix as usize) * c..][..c];
                            for (ci, v) in src.iter().enumerate() {
                                row[ci * 9 + t] = *v;
                            }
                        }
                    }
                }
            }
        }
    }
}

/// Adjoint of [`im2col3`]: `dx += col2im(dcols)`.
pub fn col2im3(dcols: &[f32], batch: usize, h: usize, w: usize, c: usize, dx: &mut [f32]) {
    let kk = 9 * c;
    for b in 0..batch {
        let dxb = &mut dx[b * h * w * c..(b + 1) * h * w * c];
        for py in 0..h {
            for px in 0..w {
                let row = &dcols[((b * h + py) * w + px) * kk..][..kk];
                for ky in 0..3 {
                    let iy = py as isize + ky as isize - 1;
                    for kx in 0..3 {
                        let ix = px as isize + kx as isize - 1;
                        if iy < 0 || iy >= h as isize || ix < 0 || ix >= w as isize {
                            continue;
                        }
                        let t = ky * 3 + kx;
                        let dst = &mut dxb[(iy as usize * w + ix as usize) * c..][..c];
                        for (ci, d) in dst.iter_mut().enumerate() {
                            *d += row[ci * 9 + t];
                        }
                    }
                }
            }
        }
    }
}

/// Dense 3x3 pad-1 convolution: `y = im2col(x) w^T` (`w` = `[cout, cin, 3, 3]`); `cols` holds
/// `batch * h * w * 9 * cin` floats and keeps the im2col for the backward pass.
#[allow(clippy::too_many_arguments)]
pub fn conv3x3_forward(
    threads: usize,
    x: &[f32],
    batch: usize,
    h: usize,
    wd: usize,
    cin: usize,
    w: &[f32],
    cout: usize,
    cols: &mut [f32],
    y: &mut [f32],
) {
    im2col3(x, batch, h, wd, cin, cols);
    conv1x1_forward(threads, cols, batch * h * wd, 9 * cin, w, cout, y, false);
}

/// Backward of [`conv3x3_forward`] from its saved `cols`: `dw += dy^T cols`; `dx = col2im(dy w)`
/// when `dx` is given (`dcols` is scratch of the size of `cols`).
#[allow(clippy::too_many_arguments)]
pub fn conv3x3_backward(
    threads: usize,
    cols: &[f32],
    batch: usize,
    h: usize,
    wd: usize,
    cin: usize,
    w: &[f32],
    cout: usize,
    dy: &[f32],
    dw: &mut [f32],
    dcols: &mut [f32],
    dx: Option<&mut [f32]>,
) {
    let m = batch * h * wd;
    match dx {
        Some(dx) => {
            conv1x1_backward(threads, cols, m, 9 * cin, w, cout, dy, dw, Some(dcols));
            dx[..m * cin].fill(0.0);
            col2im3(dcols, batch, h, wd, cin, dx);
        }
        None => conv1x1_backward(threads, cols, m, 9 * cin, w, cout, dy, dw, None),
    }
}

/// Re-lay a PyTorch depthwise weight `[c, 1, 3, 3]` as `[9][c]`.
fn taps_by_channel(w: &[f32], c: usize) -> Vec<f32> {
    let mut t = vec![0.0; 9 * c];
    for ch in 0..c {
        for k in 0..9 {
            t[k * c + ch] = w[ch * 9 + k];
        }
    }
    t
}

/// Visit every (output pixel, tap, input pixel) triple of a 3x3 pad-1 stride-1 convolution over
/// one `h x w` image.
fn for_taps(h: usize, w: usize, mut f: impl FnMut(usize, usize, usize)) {
    for py in 0..h {
        for px in 0..w {
            let p = py * w + px;
            for ky in 0..3 {
                let iy = py as isize + ky as isize - 1;
                if iy < 0 || iy >= h as isize {
                    continue;
                }
                for kx in 0..3 {
                    let ix = px as isize + kx as isize - 1;
                    if ix < 0 || ix >= w as isize {
                        continue;
                    }
                    f(p, ky * 3 + kx, iy as usize * w + ix as usize);
                }
            }
        }
    }
}

/// Depthwise 3x3 pad-1 convolution without bias over `batch` images of `h x w x c`
/// (`w` = `[c, 1, 3, 3]`).
pub fn depthwise3x3_forward(
    x: &[f32],
    batch: usize,
    h: usize,
    wd: usize,
    c: usize,
    w: &[f32],
    y: &mut [f32],
) {
    let t = taps_by_channel(w, c);
    let n = h * wd;
    for b in 0..batch {
        let xb = &x[b * n * c..(b + 1) * n * c];
        let yb = &mut y[b * n * c..(b + 1) * n * c];
        yb.fill(0.0);
        for_taps(h, wd, |p, k, q| {
            let (dst, src, tk) = (&mut yb[p * c..][..c], &xb[q * c..][..c], &t[k * c..][..c]);
            for ((d, s), wv) in dst.iter_mut().zip(src).zip(tk) {
                *d += s * wv;
            }
        });
    }
}

/// Backward of [`depthwise3x3_forward`]: `dw += sum dy * x`, `dx = conv^T(dy)`.
#[allow(clippy::too_many_arguments)]
pub fn depthwise3x3_backward(
    x: &[f32],
    batch: usize,
    h: usize,
    wd: usize,
    c: usize,
    w: &[f32],
    dy: &[f32],
    dw: &mut [f32],
    dx: &mut [f32],
) {
    let t = taps_by_channel(w, c);
    let mut dt = vec![0.0f32; 9 * c];
    let n = h * wd;
    for b in 0..batch {
        let xb = &x[b * n * c..(b + 1) * n * c];
        let dyb = &dy[b * n * c..(b + 1) * n * c];
        let dxb = &mut dx[b * n * c..(b + 1) * n * c];
        dxb.fill(0.0);
        for_taps(h, wd, |p, k, q| {
            let g = &dyb[p * c..][..c];
            let (src, tk) = (&xb[q * c..][..c], &t[k * c..][..c]);
            for ((a, gv), s) in dt[k * c..][..c].iter_mut().zip(g).zip(src) {
                *a += gv * s;
            }
            for ((d, gv), wv) in dxb[q * c..][..c].iter_mut().zip(g).zip(tk) {
                *d += gv * wv;
            }
        });
    }
    for ch in 0..c {
        for k in 0..9 {
            dw[ch * 9 + k] += dt[k * c + ch];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::check::{assert_grad, probe_loss};
    use super::*;
    use crate::util::rng::Rng;

    fn randn(rng: &mut Rng, n: usize) -> Vec<f32> {
        (0..n).map(|_| rng.normal()).collect()
    }

    #[test]
    fn conv1x1_gradients() {
        let mut rng = Rng::new(11);
        let (m, cin, cout) = (23, 17, 9);
        let x = randn(&mut rng, m * cin);
        let w = randn(&mut rng, cout * cin);
        let probe = randn(&mut rng, m * cout);
        let f = |x: &[f32], w: &[f32]| {
            let mut y = vec![0.0; m * cout];
            conv1x1_forward(2, x, m, cin, w, cout, &mut y, false);
            probe_loss(&y, &probe)
        };
        let (mut dw, mut dx) = (vec![0.0; w.len()], vec![0.0; x.len()]);
        conv1x1_backward(2, &x, m, cin, &w, cout, &probe, &mut dw, Some(&mut dx));
        assert_grad("conv1x1 dx", &x, &dx, |v| f(v, &w));
        assert_grad("conv1x1 dw", &w, &dw, |v| f(&x, v));
    }

    #[test]
    fn conv3x3_gradients() {
        let mut rng = Rng::new(12);
        let (b, h, wd, cin, cout) = (2, 4, 5, 3, 4);
        let m = b * h * wd;
        let x = randn(&mut rng, m * cin);
        let w = randn(&mut rng, cout * cin * 9);
        let probe = randn(&mut rng, m * cout);
        let f = |x: &[f32], w: &[f32]| {
            let (mut y, mut cols) = (vec![0.0; m * cout], vec![0.0; m * 9 * cin]);
            conv3x3_forward(1, x, b, h, wd, cin, w, cout, &mut cols, &mut y);
            probe_loss(&y, &probe)
        };
        let mut cols = vec![0.0; m * 9 * cin];
        let mut y = vec![0.0; m * cout];
        conv3x3_forward(1, &x, b, h, wd, cin, &w, cout, &mut cols, &mut y);
        let (mut dw, mut dx, mut dcols) = (
            vec![0.0; w.len()],
            vec![0.0; x.len()],
            vec![0.0; cols.len()],
        );
        conv3x3_backward(
            1,
            &cols,
            b,
            h,
            wd,
            cin,
            &w,
            cout,
            &probe,
            &mut dw,
            &mut dcols,
            Some(&mut dx),
        );
        assert_grad("conv3x3 dx", &x, &dx, |v| f(v, &w));
        assert_grad("conv3x3 dw", &w, &dw, |v| f(&x, v));
    }

    #[test]
    fn conv3x3_matches_direct_loop() {
        let mut rng = Rng::new(13);
        let (h, wd, cin, cout) = (3, 4, 2, 3);
        let x = randn(&mut rng, h * wd * cin);
        let w = randn(&mut rng, cout * cin * 9);
        let mut y = vec![0.0; h * wd * cout];
        let mut cols = vec![0.0; h * wd * 9 * cin];
        conv3x3_forward(1, &x, 1, h, wd, cin, &w, cout, &mut cols, &mut y);
        for py in 0..h {
            for px in 0..wd {
                for o in 0..cout {
                    let mut acc = 0.0f64;
                    for ci in 0..cin {
                        for ky in 0..3 {
                            for kx in 0..3 {
                                let (iy, ix) = (py as isize + ky - 1, px as isize + kx - 1);
                                if iy < 0 || ix < 0 || iy >= h as isize || ix >= wd as isize {
                                    continue;
                                }
                                let xv = x[(iy as usize * wd + ix as usize) * cin + ci];
                                let wv = w[((o * cin + ci) * 3 + ky as usize) * 3 + kx as usize];
                                acc += (xv * wv) as f64;
                            }
                        }
                    }
                    let got = y[(py * wd + px) * cout + o] as f64;
                    assert!((got - acc).abs() < 1e-4, "{py} {px} {o}: {got} vs {acc}");
                }
            }
        }
    }

    #[test]
    fn depthwise_gradients() {
        let mut rng = Rng::new(14);
        let (b, h, wd, c) = (2, 4, 3, 5);
        let m = b * h * wd;
        let x = randn(&mut rng, m * c);
        let w = randn(&mut rng, c * 9);
        let probe = randn(&mut rng, m * c);
        let f = |x: &[f32], w: &[f32]| {
            let mut y = vec![0.0; m * c];
            depthwise3x3_forward(x, b, h, wd, c, w, &mut y);
            probe_loss(&y, &probe)
        };
        let (mut dw, mut dx) = (vec![0.0; w.len()], vec![0.0; x.len()]);
        depthwise3x3_backward(&x, b, h, wd, c, &w, &probe, &mut dw, &mut dx);
        assert_grad("depthwise dx", &x, &dx, |v| f(v, &w));
        assert_grad("depthwise dw", &w, &dw, |v| f(&x, v));
    }
}
