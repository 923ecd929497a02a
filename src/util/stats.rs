//! Timing statistics for reports and the `--repeat` / `bench` commands: median and percentiles of
//! a set of samples. Called outside hot paths (it sorts a copy).

/// Percentile `p` in [0, 100] of `samples` by nearest rank on a sorted copy; `NaN` when empty.
pub fn percentile(samples: &[f64], p: f64) -> f64 {
    if samples.is_empty() {
        return f64::NAN;
    }
    let mut v = samples.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    let rank = ((p / 100.0) * (v.len() - 1) as f64).round() as usize;
    v[rank.min(v.len() - 1)]
}

/// Median of `samples`; `NaN` when empty.
pub fn median(samples: &[f64]) -> f64 {
    percentile(samples, 50.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_p90() {
        let s: Vec<f64> = (1..=11).map(f64::from).collect();
        assert_eq!(median(&s), 6.0);
        assert_eq!(percentile(&s, 90.0), 10.0);
        assert!(median(&[]).is_nan());
    }
}
