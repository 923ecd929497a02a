//! Exact k-th smallest of f32 values in linear time by radix selection on their total-order bit
//! keys (three histogram passes of 11, 11 and 10 bits, each over the survivors of the last).
//!
//! Replaces `select_nth_unstable_by(total_cmp)` in the seed cuts: same value (the order is
//! `f32::total_cmp`'s), a few times faster on the stage's 5-20 k voxel heights because a pass is
//! one branch-free histogram update per value instead of data-dependent partition branches.

/// The total-order key of `x`: unsigned order of keys equals `f32::total_cmp` order of values.
#[inline(always)]
fn key(x: f32) -> u32 {
    let b = x.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

#[inline(always)]
fn value(k: u32) -> f32 {
    f32::from_bits(if k & 0x8000_0000 != 0 {
        k & 0x7fff_ffff
    } else {
        !k
    })
}

/// The `k`-th smallest (0-based, `f32::total_cmp` order) of `values`; `None` when
/// `k >= values.len()`. `scratch` holds the keys (reserve `values.len()` to stay
/// allocation-free).
pub fn kth_smallest(
    values: impl ExactSizeIterator<Item = f32>,
    k: usize,
    scratch: &mut Vec<u32>,
) -> Option<f32> {
    if k >= values.len() {
        return None;
    }
    scratch.clear();
    scratch.extend(values.map(key));
    let mut rank = k;
    let mut prefix = 0u32;
    // (shift, bits) of each pass, most significant first.
    for (shift, bits) in [(21u32, 11u32), (10, 11), (0, 10)] {
        let mut hist = [0u32; 2048];
        let mask = (1u32 << bits) - 1;
        for &x in scratch.iter() {
            hist[((x >> shift) & mask) as usize] += 1;
        }
        let mut bucket = 0usize;
        for (b, &h) in hist.iter().enumerate() {
            if rank < h as usize {
                bucket = b;
                break;
            }
            rank -= h as usize;
        }
        prefix |= (bucket as u32) << shift;
        if shift == 0 {
            break;
        }
        // Keep only the keys of the chosen bucket (their higher bits already match).
        let b = bucket as u32;
        scratch.retain(|&x| (x >> shift) & mask == b);
    }
    Some(value(prefix))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    #[test]
    fn matches_select_nth() {
        let mut rng = Rng::new(3);
        let mut scratch = Vec::new();
        for n in [1usize, 2, 3, 10, 100, 1000, 5000] {
            let mut v: Vec<f32> = (0..n)
                .map(|i| match i % 7 {
                    0 => 1.25, // ties
                    1 => -0.0,
                    2 => 0.0,
                    _ => (rng.below(20000) as f32 - 10000.0) * 1e-3,
                })
                .collect();
            for k in [0, n / 3, n / 2, n - 1] {
                let got = kth_smallest(v.iter().copied(), k, &mut scratch).expect("k < n");
                let (_, want, _) = v.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
                assert_eq!(got.to_bits(), want.to_bits(), "n {n} k {k}");
            }
        }
        assert_eq!(kth_smallest([1.0f32].into_iter(), 1, &mut scratch), None);
    }
}
