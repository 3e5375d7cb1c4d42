//! Statistics for comparisons: seeded bootstrap percentile intervals and
//! the Mann–Whitney U test on histograms.

use std::collections::BTreeMap;

use rand::{RngExt, SeedableRng};

/// A 95% percentile bootstrap interval of `stat` over `n` items resampled
/// with replacement `b` times (seeded: the same seed gives the same
/// interval). `stat` gets the multiplicity of every item.
pub fn bootstrap_ci(
    n: usize,
    b: usize,
    seed: u64,
    mut stat: impl FnMut(&[u32]) -> f64,
) -> (f64, f64) {
    if n == 0 || b == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut counts = vec![0u32; n];
    let mut vals = Vec::with_capacity(b);
    for _ in 0..b {
        counts.iter_mut().for_each(|c| *c = 0);
        for _ in 0..n {
            counts[rng.random_range(0..n)] += 1;
        }
        vals.push(stat(&counts));
    }
    vals.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| vals[((q * (b - 1) as f64).round() as usize).min(b - 1)];
    (at(0.025), at(0.975))
}

/// Result of a Mann–Whitney U test.
#[derive(Debug, Clone, Copy, serde::Serialize, PartialEq)]
pub struct MannWhitney {
    /// U of the first sample.
    pub u: f64,
    /// Normal approximation with tie correction.
    pub z: f64,
    /// Two-sided p-value.
    pub p: f64,
    /// Rank-biserial correlation (−1..1; > 0: the first sample is larger).
    pub effect_r: f64,
}

/// Mann–Whitney U between two samples given as value → count histograms.
pub fn mann_whitney(a: &BTreeMap<u32, u64>, b: &BTreeMap<u32, u64>) -> MannWhitney {
    let n1: f64 = a.values().sum::<u64>() as f64;
    let n2: f64 = b.values().sum::<u64>() as f64;
    if n1 == 0.0 || n2 == 0.0 {
        return MannWhitney {
            u: f64::NAN,
            z: f64::NAN,
            p: f64::NAN,
            effect_r: f64::NAN,
        };
    }
    // U1 = sum over a of (#b below + half #b equal)
    let mut below = 0u64;
    let mut u = 0.0;
    let mut ties = 0.0;
    let keys: std::collections::BTreeSet<u32> = a.keys().chain(b.keys()).copied().collect();
    for k in keys {
        let ca = *a.get(&k).unwrap_or(&0) as f64;
        let cb = *b.get(&k).unwrap_or(&0);
        u += ca * (below as f64 + 0.5 * cb as f64);
        below += cb;
        let t = ca + cb as f64;
        ties += t * t * t - t;
    }
    let n = n1 + n2;
    let mu = n1 * n2 / 2.0;
    let sigma = (n1 * n2 / 12.0 * ((n + 1.0) - ties / (n * (n - 1.0)))).sqrt();
    let z = if sigma > 0.0 { (u - mu) / sigma } else { 0.0 };
    let p = 2.0 * (1.0 - normal_cdf(z.abs()));
    MannWhitney {
        u,
        z,
        p: p.clamp(0.0, 1.0),
        effect_r: 2.0 * u / (n1 * n2) - 1.0,
    }
}

/// Standard normal CDF (Abramowitz–Stegun 7.1.26 erf, |error| < 1.5e-7).
pub fn normal_cdf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.3275911 * x.abs() / std::f64::consts::SQRT_2);
    let y = 1.0
        - (((((1.061405429 * t - 1.453152027) * t) + 1.421413741) * t - 0.284496736) * t
            + 0.254829592)
            * t
            * (-(x * x) / 2.0).exp();
    if x >= 0.0 {
        0.5 * (1.0 + y)
    } else {
        0.5 * (1.0 - y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mann_whitney_known_values() {
        // a = {1,2,3}, b = {4,5,6}: U = 0, r = -1
        let a: BTreeMap<u32, u64> = [(1, 1), (2, 1), (3, 1)].into();
        let b: BTreeMap<u32, u64> = [(4, 1), (5, 1), (6, 1)].into();
        let m = mann_whitney(&a, &b);
        assert_eq!(m.u, 0.0);
        assert_eq!(m.effect_r, -1.0);
        assert!(m.p < 0.1);
        // identical samples: U = n1 n2 / 2, p = 1
        let m = mann_whitney(&a, &a);
        assert_eq!(m.u, 4.5);
        assert!((m.p - 1.0).abs() < 1e-6);
        assert!((normal_cdf(1.959964) - 0.975).abs() < 1e-4);
    }

    #[test]
    fn bootstrap_is_seeded() {
        let xs: Vec<f64> = (0..200).map(|i| (i % 17) as f64).collect();
        let mean = |c: &[u32]| {
            c.iter().zip(&xs).map(|(&k, &x)| k as f64 * x).sum::<f64>() / xs.len() as f64
        };
        let a = bootstrap_ci(xs.len(), 500, 7, mean);
        let b = bootstrap_ci(xs.len(), 500, 7, mean);
        assert_eq!(a, b);
        let m = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!(a.0 < m && m < a.1);
    }
}
