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
    // 2·(1 − Φ(|z|)) as erfc, so a far tail keeps its magnitude instead of
    // cancelling to 0
    let p = erfc(z.abs() / std::f64::consts::SQRT_2);
    MannWhitney {
        u,
        z,
        p: p.clamp(0.0, 1.0),
        effect_r: 2.0 * u / (n1 * n2) - 1.0,
    }
}

/// Standard normal CDF, from [`erfc`].
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// The complementary error function (Numerical Recipes' Chebyshev fit
/// `erfcc`): relative error below 1.2e-7 everywhere, so tail probabilities
/// are right to seven digits down to f64's smallest normal numbers (an
/// absolute approximation of the CDF would give 0 beyond |z| ≈ 5.5).
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -1.26551223
        + t * (1.00002368
            + t * (0.37409196
                + t * (0.09678418
                    + t * (-0.18628806
                        + t * (0.27886807
                            + t * (-1.13520398
                                + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    let r = t * (-z * z + poly).exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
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
    fn erfc_keeps_relative_precision_in_the_tail() {
        // reference values (mpmath)
        for (x, want) in [
            (0.0, 1.0),
            (0.5, 0.4795001221869535),
            (1.0, 0.15729920705028513),
            (3.0, 2.209049699858544e-05),
            (5.0, 1.537_459_794_428_035e-12),
            (10.0, 2.088487583762545e-45),
            (-1.0, 1.8427007929497148),
        ] {
            let got = erfc(x);
            assert!(
                ((got - want) / want).abs() < 2e-7,
                "erfc({x}) = {got}, want {want}"
            );
        }
        assert!((normal_cdf(-3.0) - 0.0013498980316301).abs() < 1e-9);
        // two samples far apart: p is tiny but a probability, not 0
        let a: BTreeMap<u32, u64> = [(2, 30), (3, 40), (4, 30)].into();
        let b: BTreeMap<u32, u64> = [(5, 30), (6, 40), (7, 30)].into();
        let m = mann_whitney(&a, &b);
        assert!(m.p > 0.0 && m.p < 1e-20, "{m:?}");
        assert_eq!(m.effect_r, -1.0);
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
