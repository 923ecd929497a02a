//! Matrix products of the trainer: `C (+)= A B` on faer views (any strides, so transposed
//! operands cost nothing), with the rows of `C` split over scoped threads.
//!
//! Training needs the three products of every linear layer: `Y = X W^T` (forward), `dX = dY W`
//! and `dW += dY^T X`. The kernels' packed GEMM takes a row-major `A` and pre-packed weights, which
//! fits the forward of a fixed network but not products whose left operand is a transposed
//! activation; faer's matmul (runtime-dispatched AVX2 / AVX-512 micro-kernels, the same ones the
//! kernel set calls through `private-gemm-x86`) takes every operand as a strided view, so one
//! helper serves all three.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// Smallest product (multiply-accumulates) split over threads.
const PAR_MIN_MACS: usize = 1 << 20;

/// A row-major `rows x cols` view of `data`.
pub fn view(data: &[f32], rows: usize, cols: usize) -> MatRef<'_, f32> {
    MatRef::from_row_major_slice(&data[..rows * cols], rows, cols)
}

/// A mutable row-major `rows x cols` view of `data`.
pub fn view_mut(data: &mut [f32], rows: usize, cols: usize) -> MatMut<'_, f32> {
    MatMut::from_row_major_slice_mut(&mut data[..rows * cols], rows, cols)
}

/// `c = a b` (or `c += a b` when `accumulate`), the rows of `c` (and `a`) split over up to
/// `threads` threads. Each row's arithmetic does not depend on the split.
pub fn gemm(
    threads: usize,
    c: MatMut<'_, f32>,
    a: MatRef<'_, f32>,
    b: MatRef<'_, f32>,
    accumulate: bool,
) {
    let (m, n, k) = (c.nrows(), c.ncols(), a.ncols());
    if m == 0 || n == 0 {
        return;
    }
    let accum = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    let t = threads.clamp(1, m);
    if t == 1 || m * n * k < PAR_MIN_MACS {
        matmul(c, accum, a, b, 1.0f32, Par::Seq);
        return;
    }
    let per = m.div_ceil(t);
    std::thread::scope(|s| {
        let mut rest = c;
        let mut r0 = 0;
        let mut parts = Vec::with_capacity(t);
        while r0 < m {
            let len = per.min(m - r0);
            let (top, bottom) = rest.split_at_row_mut(len);
            parts.push((top, a.subrows(r0, len)));
            rest = bottom;
            r0 += len;
        }
        let mut it = parts.into_iter();
        let first = it.next();
        for (cp, ap) in it {
            s.spawn(move || matmul(cp, accum, ap, b, 1.0f32, Par::Seq));
        }
        if let Some((cp, ap)) = first {
            matmul(cp, accum, ap, b, 1.0f32, Par::Seq);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    #[test]
    fn transposed_products_match_naive_loops() {
        let mut rng = Rng::new(3);
        let (m, k, n) = (37, 129, 19);
        let a: Vec<f32> = (0..m * k).map(|_| rng.normal()).collect();
        let bt: Vec<f32> = (0..n * k).map(|_| rng.normal()).collect();
        let mut c = vec![1.0f32; m * n];
        // c += a * bt^T, split over 3 threads.
        gemm(
            3,
            view_mut(&mut c, m, n),
            view(&a, m, k),
            view(&bt, n, k).transpose(),
            true,
        );
        for i in 0..m {
            for j in 0..n {
                let want: f64 = 1.0
                    + (0..k)
                        .map(|q| a[i * k + q] as f64 * bt[j * k + q] as f64)
                        .sum::<f64>();
                assert!((c[i * n + j] as f64 - want).abs() < 1e-3, "{i} {j}");
            }
        }
    }
}
