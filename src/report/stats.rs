//! Statistics for comparisons: seeded bootstrap replicates with
//! bias-corrected percentile intervals, and the Mann–Whitney U test on
//! histograms (its p-value also kept as log₁₀ p, which does not
//! underflow).

use std::collections::BTreeMap;

use rand::{RngExt, SeedableRng};

/// `b` seeded bootstrap replicates of `stat` over `n` items resampled with
/// replacement (the same seed gives the same replicates). `stat` gets the
/// multiplicity of every item. Empty when `n` or `b` is 0.
pub fn bootstrap_replicates(
    n: usize,
    b: usize,
    seed: u64,
    mut stat: impl FnMut(&[u32]) -> f64,
) -> Vec<f64> {
    if n == 0 || b == 0 {
        return Vec::new();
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
    vals
}

/// A bias-corrected (BC) percentile interval at level `level` (0.95: 95%)
/// of the estimate `est` from its bootstrap replicates (Efron 1981):
/// z₀ = Φ⁻¹(share of replicates below `est`, ties counted half), and the
/// interval is the replicates' quantiles at Φ(2z₀ ± z_{1−α/2}). A plain
/// percentile interval of a biased statistic (a type count, a plug-in
/// entropy, which resamples push low) can exclude its own estimate; the
/// correction shifts the quantiles by the bias. `None` — no interval —
/// when there are no finite replicates, `est` is not finite, or `est`
/// still falls outside (which happens when |z₀| ≳ z_{1−α/2}: fewer than
/// about α/2 of the replicates on one side of it, e.g. a type count that
/// no resample reaches): a bare value rather than a broken interval. Quantiles are nearest-rank
/// (`vals[round(q (b − 1))]`).
pub fn bc_interval(est: f64, replicates: &[f64], level: f64) -> Option<(f64, f64)> {
    let mut vals: Vec<f64> = replicates
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    if vals.is_empty() || !est.is_finite() {
        return None;
    }
    vals.sort_by(|a, b| a.total_cmp(b));
    let b = vals.len();
    let below = vals.iter().filter(|&&v| v < est).count() as f64;
    let equal = vals.iter().filter(|&&v| v == est).count() as f64;
    let share = (below + 0.5 * equal) / b as f64;
    if share <= 0.0 || share >= 1.0 {
        return None;
    }
    let z0 = normal_quantile(share);
    let z = normal_quantile(0.5 + level / 2.0);
    let at = |q: f64| vals[((q * (b - 1) as f64).round() as usize).min(b - 1)];
    let (lo, hi) = (at(normal_cdf(2.0 * z0 - z)), at(normal_cdf(2.0 * z0 + z)));
    (lo <= est && est <= hi).then_some((lo, hi))
}

/// The standard normal quantile Φ⁻¹(p) for 0 < p < 1 (Acklam's rational
/// approximation, relative error below 1.2e-9); ±∞ at 0 and 1, NaN
/// outside.
pub fn normal_quantile(p: f64) -> f64 {
    if !(0.0..=1.0).contains(&p) || p.is_nan() {
        return f64::NAN;
    }
    if p == 0.0 {
        return f64::NEG_INFINITY;
    }
    if p == 1.0 {
        return f64::INFINITY;
    }
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383_577_518_672_69e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Result of a Mann–Whitney U test.
#[derive(Debug, Clone, Copy, serde::Serialize, PartialEq)]
pub struct MannWhitney {
    /// U of the first sample.
    pub u: f64,
    /// Normal approximation with tie correction.
    pub z: f64,
    /// Two-sided p-value (0 when it underflows f64: see `log10_p`).
    pub p: f64,
    /// log₁₀ of the two-sided p-value, finite however far the tail (the
    /// normal approximation's tail, from [`ln_erfc`]).
    pub log10_p: f64,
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
            log10_p: f64::NAN,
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
    // cancelling to 0; its log, so it keeps it beyond f64's range too
    let ln_p = ln_erfc(z.abs() / std::f64::consts::SQRT_2).min(0.0);
    MannWhitney {
        u,
        z,
        p: ln_p.exp(),
        log10_p: ln_p / std::f64::consts::LN_10,
        effect_r: 2.0 * u / (n1 * n2) - 1.0,
    }
}

impl MannWhitney {
    /// The p-value as printed: `< 1e-300` when it is below 1e-300 (or
    /// underflows f64), else three significant digits; never `0`.
    pub fn p_text(&self) -> String {
        format_p(self.log10_p)
    }
}

/// A p-value given as log₁₀ p, as text: `< 1e-300` below 1e-300, `n/a`
/// when undefined, else `{:.2e}`.
pub fn format_p(log10_p: f64) -> String {
    if log10_p.is_nan() {
        "n/a".into()
    } else if log10_p < -300.0 {
        "< 1e-300".into()
    } else {
        format!("{:.2e}", 10f64.powf(log10_p).min(1.0))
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
    if x >= 0.0 {
        ln_erfc(x).exp()
    } else {
        2.0 - ln_erfc(-x).exp()
    }
}

/// ln erfc(x) for x ≥ 0 (the fit of [`erfc`] in log form: finite for any
/// finite x, where erfc itself underflows beyond x ≈ 27); for x < 0,
/// ln of [`erfc`].
pub fn ln_erfc(x: f64) -> f64 {
    if x < 0.0 {
        return erfc(x).ln();
    }
    let z = x;
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -1.26551223
        + t * (1.00002368
            + t * (0.37409196
                + t * (0.09678418
                    + t * (-0.18628806
                        + t * (0.27886807
                            + t * (-1.13520398
                                + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    t.ln() - z * z + poly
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
    fn p_values_never_print_as_zero() {
        // far apart and large: p underflows f64, log10 p does not
        let a: BTreeMap<u32, u64> = [(1, 400_000), (2, 600_000)].into();
        let b: BTreeMap<u32, u64> = [(5, 500_000), (6, 500_000)].into();
        let m = mann_whitney(&a, &b);
        assert_eq!(m.p, 0.0, "{m:?}");
        assert!(m.log10_p.is_finite() && m.log10_p < -300.0, "{m:?}");
        assert_eq!(m.p_text(), "< 1e-300");
        assert_eq!(m.effect_r, -1.0);
        assert!(m.z < -1000.0);
        // ln erfc matches the reference far beyond f64's range:
        // ln erfc(30) = −903.974117... (mpmath)
        assert!((ln_erfc(30.0) - -903.974_117_110_643_9).abs() < 1e-6);
        assert!((ln_erfc(10.0) - 2.088487583762545e-45f64.ln()).abs() < 2e-7);
        // where p is representable, log10 p is its log and the text its value
        let a: BTreeMap<u32, u64> = [(2, 30), (3, 40), (4, 30)].into();
        let b: BTreeMap<u32, u64> = [(5, 30), (6, 40), (7, 30)].into();
        let m = mann_whitney(&a, &b);
        assert!((m.log10_p - m.p.log10()).abs() < 1e-9, "{m:?}");
        assert_eq!(m.p_text(), format!("{:.2e}", m.p));
        assert_ne!(m.p_text(), "0.00e0");
        assert_eq!(format_p(-300.5), "< 1e-300");
        assert_eq!(format_p(-299.5), "3.16e-300");
        assert_eq!(format_p(0.0), "1.00e0");
        assert_eq!(format_p(f64::NAN), "n/a");
    }

    #[test]
    fn normal_quantile_inverts_the_cdf() {
        for p in [1e-12, 0.001, 0.025, 0.2, 0.5, 0.8, 0.975, 0.999] {
            let z = normal_quantile(p);
            assert!((normal_cdf(z) - p).abs() < 1e-6 * p.max(1e-6), "{p}: {z}");
        }
        assert!((normal_quantile(0.975) - 1.959963984540054).abs() < 1e-8);
        assert_eq!(normal_quantile(0.5), 0.0);
    }

    #[test]
    fn bootstrap_is_seeded() {
        let xs: Vec<f64> = (0..200).map(|i| (i % 17) as f64).collect();
        let mean = |c: &[u32]| {
            c.iter().zip(&xs).map(|(&k, &x)| k as f64 * x).sum::<f64>() / xs.len() as f64
        };
        let a = bootstrap_replicates(xs.len(), 500, 7, mean);
        let b = bootstrap_replicates(xs.len(), 500, 7, mean);
        assert_eq!(a, b);
        assert_ne!(a, bootstrap_replicates(xs.len(), 500, 8, mean));
        let m = xs.iter().sum::<f64>() / xs.len() as f64;
        let (lo, hi) = bc_interval(m, &a, 0.95).unwrap();
        assert!(lo < m && m < hi);
        // an unbiased mean: BC is close to the plain percentile interval
        let mut s = a.clone();
        s.sort_by(f64::total_cmp);
        assert!(
            (lo - s[12]).abs() < 0.1 && (hi - s[487]).abs() < 0.1,
            "{lo} {hi}"
        );
        assert!(bootstrap_replicates(0, 10, 1, mean).is_empty());
        assert_eq!(bc_interval(m, &[], 0.95), None);
    }

    #[test]
    fn bc_intervals_contain_their_estimate() {
        // several samples and statistics, biased ones included: the number
        // of distinct values (resamples lose rare values: the plain
        // percentile interval lies below the estimate) and the plug-in
        // entropy
        let samples: Vec<Vec<u32>> = vec![
            (0..423).map(|i| (i * i % 97) as u32).collect(),
            (0..300).map(|i| ((i as f64).sqrt() as u32) % 40).collect(),
            (0..150).map(|i| (i % 7 + i / 50) as u32).collect(),
        ];
        type Stat = fn(&[u32], &[u32]) -> f64;
        let distinct: Stat = |xs, c| {
            let s: std::collections::BTreeSet<u32> = xs
                .iter()
                .zip(c)
                .filter(|(_, &k)| k > 0)
                .map(|(&x, _)| x)
                .collect();
            s.len() as f64
        };
        let mean: Stat = |xs, c| {
            let n: u32 = c.iter().sum();
            xs.iter().zip(c).map(|(&x, &k)| (x * k) as f64).sum::<f64>() / n as f64
        };
        let entropy: Stat = |xs, c| {
            let mut m: BTreeMap<u32, f64> = BTreeMap::new();
            for (&x, &k) in xs.iter().zip(c) {
                *m.entry(x).or_default() += k as f64;
            }
            let n: f64 = m.values().sum();
            -m.values().map(|&v| v / n * (v / n).log2()).sum::<f64>()
        };
        let mut percentile_missed = 0;
        for (si, xs) in samples.iter().enumerate() {
            let ones = vec![1u32; xs.len()];
            for (name, f) in [("distinct", distinct), ("mean", mean), ("entropy", entropy)] {
                let est = f(xs, &ones);
                let reps = bootstrap_replicates(xs.len(), 400, si as u64, |c| f(xs, c));
                let mut sorted = reps.clone();
                sorted.sort_by(f64::total_cmp);
                if !(sorted[10] <= est && est <= sorted[390]) {
                    percentile_missed += 1;
                }
                if let Some((lo, hi)) = bc_interval(est, &reps, 0.95) {
                    assert!(lo <= est && est <= hi, "{si} {name}: {est} [{lo}, {hi}]");
                } else {
                    // dropped only when nearly all replicates lie on one
                    // side (|z₀| ≥ z_{0.975}: the corrected quantile passes
                    // the estimate)
                    let below = reps.iter().filter(|&&r| r < est).count() as f64;
                    let share = below / reps.len() as f64;
                    assert!(!(0.03..=0.97).contains(&share), "{si} {name}: {share}");
                }
            }
        }
        // the case the correction exists for: a plain percentile interval
        // excludes its estimate here
        assert!(percentile_missed > 0);
        // all replicates below the estimate: no interval
        assert_eq!(bc_interval(10.0, &[1.0, 2.0, 3.0], 0.95), None);
        assert_eq!(bc_interval(f64::NAN, &[1.0, 2.0], 0.95), None);
    }
}
