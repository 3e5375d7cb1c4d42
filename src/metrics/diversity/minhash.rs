//! `near_duplicate_share`: the share of items that have another item whose
//! Jaccard similarity is at least a threshold (0.8).
//!
//! Each item's tokens are `item.lower().split()`; its shingles are its
//! word 5-grams (an item shorter than 5 tokens is one shingle), each kept
//! as its 64-bit xxh3. Items with the same shingle set are near-duplicates
//! of each other (J = 1). Distinct sets are paired by MinHash LSH: `k` =
//! 128 seeded universal hashes `(a·x + b) mod (2^61 − 1)` of the shingles,
//! each slot the minimum, cut into 32 bands of 4 slots; two sets sharing a
//! band are a candidate pair, and every candidate pair is decided on its
//! exact Jaccard of the two shingle sets. So no pair below the threshold
//! is ever counted, and the only error is a pair at or above it that
//! shares no band: with probability (1 − J⁴)³², at most 4.7·10⁻⁸ per pair
//! (J = 0.8; [`Params::miss_probability`]). Deciding on the 128-slot estimate
//! instead (standard error √(J(1 − J)/128) = 0.035 at J = 0.8) counted
//! 0.626 of Language-Table play's items against an exact 0.548, as many
//! of its items have a nearest item just below 0.8.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use rustc_hash::FxHashMap;
use xxhash_rust::xxh3::{xxh3_128, xxh3_64};

use super::ngrams::py_split;
use crate::metrics::extended::Val;

const MERSENNE: u64 = (1 << 61) - 1;

/// `v mod (2^61 − 1)` for `v < 2^123`, without a division.
#[inline]
fn mod_mersenne(v: u128) -> u64 {
    let p = u128::from(MERSENNE);
    let s = (v & p) + (v >> 61); // < 2^62 + 2^61
    let s = ((s & p) + (s >> 61)) as u64;
    if s >= MERSENNE {
        s - MERSENNE
    } else {
        s
    }
}

/// MinHash and banding parameters.
#[derive(Debug, Clone)]
pub struct Params {
    /// Words per shingle.
    pub shingle: usize,
    /// Bands × rows = signature length.
    pub bands: usize,
    /// Slots per band.
    pub rows: usize,
    /// Estimated Jaccard at or above which two items are near-duplicates.
    pub threshold: f64,
    /// Hash coefficients (a, b), one pair per slot.
    coef: Vec<(u64, u64)>,
}

impl Params {
    /// 128 slots (32 bands of 4), word 5-grams, threshold 0.8, hashes drawn
    /// from `seed`.
    pub fn new(seed: u64) -> Params {
        Params::with(seed, 5, 32, 4, 0.8)
    }

    /// Custom parameters.
    pub fn with(seed: u64, shingle: usize, bands: usize, rows: usize, threshold: f64) -> Params {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6d69_6e68_6173_6821);
        let coef = (0..bands * rows)
            .map(|_| (rng.random_range(1..MERSENNE), rng.random_range(0..MERSENNE)))
            .collect();
        Params {
            shingle,
            bands,
            rows,
            threshold,
            coef,
        }
    }

    /// Signature length k.
    pub fn slots(&self) -> usize {
        self.coef.len()
    }

    /// The sorted, distinct shingle hashes of `text`; `None` without
    /// tokens.
    pub fn shingles(&self, text: &str) -> Option<Vec<u64>> {
        let lower = text.to_lowercase();
        let toks: Vec<&str> = py_split(&lower).collect();
        if toks.is_empty() {
            return None;
        }
        let w = self.shingle.min(toks.len());
        let mut buf = String::new();
        let mut out: Vec<u64> = toks
            .windows(w)
            .map(|sh| {
                buf.clear();
                for (i, t) in sh.iter().enumerate() {
                    if i > 0 {
                        buf.push(' ');
                    }
                    buf.push_str(t);
                }
                xxh3_64(buf.as_bytes())
            })
            .collect();
        out.sort_unstable();
        out.dedup();
        Some(out)
    }

    /// The MinHash signature of a shingle set.
    pub fn signature_of(&self, shingles: &[u64]) -> Vec<u64> {
        let mut sig = vec![u64::MAX; self.slots()];
        for &h in shingles {
            let x = h % MERSENNE;
            for (s, &(a, b)) in sig.iter_mut().zip(&self.coef) {
                *s = (*s).min(mod_mersenne(u128::from(a) * u128::from(x) + u128::from(b)));
            }
        }
        sig
    }

    /// The MinHash signature of `text`; `None` without tokens.
    pub fn signature(&self, text: &str) -> Option<Vec<u64>> {
        self.shingles(text).map(|s| self.signature_of(&s))
    }

    /// The probability that a pair of Jaccard `j` shares no band.
    pub fn miss_probability(&self, j: f64) -> f64 {
        pow(1.0 - pow(j, self.rows), self.bands)
    }
}

/// `x^n` by `n` multiplications in order: the same double in every build
/// (`powi` is folded at compile time in some builds and not in others,
/// with a different last bit, which made the CLI and the Python module
/// disagree).
fn pow(x: f64, n: usize) -> f64 {
    (0..n).fold(1.0, |a, _| a * x)
}

/// Estimated Jaccard of two signatures: the share of equal slots.
pub fn estimate(a: &[u64], b: &[u64]) -> f64 {
    let eq = a.iter().zip(b).filter(|(x, y)| x == y).count();
    eq as f64 / a.len() as f64
}

/// Exact Jaccard of two sorted, distinct sets.
pub fn jaccard(a: &[u64], b: &[u64]) -> f64 {
    let (mut i, mut j, mut inter) = (0, 0, 0usize);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                inter += 1;
                i += 1;
                j += 1;
            }
        }
    }
    let union = a.len() + b.len() - inter;
    if union == 0 {
        1.0
    } else {
        inter as f64 / union as f64
    }
}

/// For each item, whether another item's Jaccard reaches the threshold
/// (see the module notes).
pub fn near_duplicates(items: &[&str], p: &Params) -> Vec<bool> {
    let sets: Vec<Option<Vec<u64>>> = items.par_iter().map(|s| p.shingles(s)).collect();
    // identical shingle sets, in order of their first item
    let mut groups: FxHashMap<&[u64], Vec<usize>> = FxHashMap::default();
    for (i, s) in sets.iter().enumerate() {
        if let Some(s) = s {
            groups.entry(s.as_slice()).or_default().push(i);
        }
    }
    let mut reps: Vec<(&[u64], Vec<usize>)> = groups.into_iter().collect();
    reps.sort_unstable_by_key(|g| g.1[0]);
    let mut marked: Vec<bool> = reps.iter().map(|g| g.1.len() > 1).collect();
    let sigs: Vec<Vec<u64>> = reps.par_iter().map(|g| p.signature_of(g.0)).collect();
    // banding over distinct sets; candidates decided exactly
    for band in 0..p.bands {
        let mut buckets: FxHashMap<u128, Vec<usize>> = FxHashMap::default();
        for (r, sig) in sigs.iter().enumerate() {
            let s = &sig[band * p.rows..(band + 1) * p.rows];
            let bytes: Vec<u8> = s.iter().flat_map(|v| v.to_le_bytes()).collect();
            buckets.entry(xxh3_128(&bytes)).or_default().push(r);
        }
        let mut buckets: Vec<Vec<usize>> = buckets.into_values().filter(|b| b.len() > 1).collect();
        buckets.sort_unstable_by_key(|b| b[0]);
        for b in buckets {
            for (x, &ra) in b.iter().enumerate() {
                for &rb in &b[x + 1..] {
                    if marked[ra] && marked[rb] {
                        continue;
                    }
                    if jaccard(reps[ra].0, reps[rb].0) >= p.threshold {
                        marked[ra] = true;
                        marked[rb] = true;
                    }
                }
            }
        }
    }
    let mut out = vec![false; items.len()];
    for (g, &m) in reps.iter().zip(&marked) {
        if m {
            for &i in &g.1 {
                out[i] = true;
            }
        }
    }
    out
}

/// `near_duplicate_share`: items with a near-duplicate / items.
pub fn near_duplicate_share(items: &[&str], p: &Params) -> Val {
    if items.is_empty() {
        return Val::Undefined("empty corpus".into());
    }
    let dup = near_duplicates(items, p).iter().filter(|&&d| d).count();
    Val::float(dup as f64 / items.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shingles(s: &str) -> std::collections::BTreeSet<String> {
        let l = s.to_lowercase();
        let t: Vec<&str> = l.split_whitespace().collect();
        t.windows(5.min(t.len())).map(|w| w.join(" ")).collect()
    }

    fn jaccard(a: &str, b: &str) -> f64 {
        let (x, y) = (shingles(a), shingles(b));
        x.intersection(&y).count() as f64 / x.union(&y).count() as f64
    }

    /// An item of `len` words, the `changed` last of them replaced.
    fn item(base: usize, len: usize, changed: usize, tag: usize) -> String {
        (0..len)
            .map(|i| {
                if i >= len - changed {
                    format!("x{tag}_{i}")
                } else {
                    format!("w{base}_{i}")
                }
            })
            .collect::<Vec<_>>()
            .join(" ")
    }

    #[test]
    fn mersenne_reduction_equals_the_remainder() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..10_000 {
            let a = u128::from(rng.random_range(0..MERSENNE));
            let x = u128::from(rng.random_range(0..MERSENNE));
            let b = u128::from(rng.random_range(0..MERSENNE));
            let v = a * x + b;
            assert_eq!(u128::from(mod_mersenne(v)), v % u128::from(MERSENNE));
        }
        let top = u128::from(MERSENNE - 1);
        let v = top * top + top;
        assert_eq!(u128::from(mod_mersenne(v)), v % u128::from(MERSENNE));
    }

    #[test]
    fn estimates_stay_within_four_standard_errors_of_exact_jaccard() {
        let p = Params::new(3);
        let k = p.slots() as f64;
        for changed in [0usize, 2, 5, 10, 20, 40] {
            let a = item(0, 60, 0, 0);
            let b = item(0, 60, changed, 1);
            let j = jaccard(&a, &b);
            let e = estimate(&p.signature(&a).unwrap(), &p.signature(&b).unwrap());
            let se = (j * (1.0 - j) / k).sqrt();
            assert!(
                (e - j).abs() <= 4.0 * se + 1e-12,
                "changed {changed}: J {j} est {e} se {se}"
            );
        }
    }

    #[test]
    fn share_counts_items_with_a_near_duplicate() {
        // pairs far from the threshold on each side: J = 1, J ≈ 0.9, J ≈ 0.3, unrelated
        let mut items = vec![
            item(1, 100, 0, 0),
            item(1, 100, 0, 0), // exact copy
            item(2, 100, 0, 0),
            item(2, 100, 2, 1), // J = 90/100 + ... high
            item(3, 40, 0, 0),
            item(3, 40, 20, 1), // J ≈ 16/56 low
            "a completely different sentence here".to_string(),
        ];
        assert!(jaccard(&items[2], &items[3]) > 0.9);
        assert!(jaccard(&items[4], &items[5]) < 0.4);
        let refs: Vec<&str> = items.iter().map(String::as_str).collect();
        let p = Params::new(11);
        let dups = near_duplicates(&refs, &p);
        assert_eq!(dups, [true, true, true, true, false, false, false]);
        assert_eq!(near_duplicate_share(&refs, &p), Val::Float(4.0 / 7.0));
        items.clear();
        assert!(matches!(near_duplicate_share(&[], &p), Val::Undefined(_)));
    }
}
