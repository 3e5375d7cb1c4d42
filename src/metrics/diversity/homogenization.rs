//! `homogenization_score(items, 'rougel')` of the `diversity` package: the
//! mean over ordered pairs (i ≠ j) of rouge_score's ROUGE-L F1
//! (`RougeScorer(['rougeL'], use_stemmer=False)`), summed per item in the
//! package's order; a sum of exactly 0 gives 1.0.
//!
//! rouge_score's tokenizer: Python `lower()`, every character outside
//! `[a-z0-9]` a separator. ROUGE-L F1 is symmetric bit for bit, so each
//! unordered pair is scored once. The LCS is bit-parallel (Allison–Dix /
//! Hyyrö 2004) on token ids: one pass over the second item with 64 cells of
//! the first per word operation; rows run in parallel.
//!
//! The measure is quadratic: above `pairs_max` items it runs on a sample
//! of `pairs_max` items drawn without replacement with the seed (kept in
//! corpus order), and reports how many items it used.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use rustc_hash::FxHashMap;

/// The largest `--pairs-max`: 5,000 items, 12.5 million pairs whose F1
/// (100 MB) are held while the score is summed in the package's order.
pub const PAIRS_MAX_LIMIT: usize = 5000;

/// The score and the number of items it was computed on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Homogenization {
    /// Mean ROUGE-L F1 over ordered pairs, unrounded.
    pub score: f64,
    /// Items the pairs were drawn from (all, or the sample).
    pub items: usize,
}

/// rouge_score's tokens of `text`: lowercase, runs of characters outside
/// `[a-z0-9]` separate tokens.
pub fn rouge_tokens(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    for c in text.chars() {
        for l in c.to_lowercase() {
            if l.is_ascii_lowercase() || l.is_ascii_digit() {
                cur.push(l);
            } else if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Match masks of one sequence: for each of its distinct tokens, the bit
/// set of its positions (`words` u64 per token).
struct Peq {
    words: usize,
    len: usize,
    /// Distinct token id → its row in `masks`.
    rows: FxHashMap<u32, usize>,
    masks: Vec<u64>,
}

impl Peq {
    fn new(a: &[u32]) -> Peq {
        let words = a.len().div_ceil(64);
        let mut rows: FxHashMap<u32, usize> = FxHashMap::default();
        let mut masks = Vec::new();
        for (pos, &t) in a.iter().enumerate() {
            let next = rows.len();
            let r = *rows.entry(t).or_insert(next);
            if r == next {
                masks.resize(masks.len() + words, 0);
            }
            masks[r * words + pos / 64] |= 1u64 << (pos % 64);
        }
        Peq {
            words,
            len: a.len(),
            rows,
            masks,
        }
    }
}

/// LCS length of the sequence behind `peq` and `b`. `row_of` maps a token
/// id to its row in `peq` (`u32::MAX` when absent); `v` is scratch.
fn lcs(peq: &Peq, row_of: &[u32], b: &[u32], v: &mut Vec<u64>) -> usize {
    let w = peq.words;
    v.clear();
    v.resize(w, !0u64);
    for &t in b {
        let r = row_of[t as usize];
        if r == u32::MAX {
            continue;
        }
        let m = &peq.masks[r as usize * w..(r as usize + 1) * w];
        let mut carry = 0u64;
        for (vk, &mk) in v.iter_mut().zip(m) {
            let u = *vk & mk;
            let (s1, c1) = vk.overflowing_add(u);
            let (s2, c2) = s1.overflowing_add(carry);
            carry = u64::from(c1 | c2);
            *vk = s2 | (*vk & !mk);
        }
    }
    let mut zeros = 0usize;
    for (k, &vk) in v.iter().enumerate() {
        let bits = if k + 1 == w && !peq.len.is_multiple_of(64) {
            peq.len % 64
        } else {
            64
        };
        let mask = if bits == 64 {
            !0u64
        } else {
            (1u64 << bits) - 1
        };
        zeros += (!vk & mask).count_ones() as usize;
    }
    zeros
}

/// LCS length of two token-id sequences (for tests and single pairs).
pub fn lcs_len(a: &[u32], b: &[u32]) -> usize {
    if a.is_empty() || b.is_empty() {
        return 0;
    }
    let peq = Peq::new(a);
    let max = a.iter().chain(b).copied().max().unwrap_or(0) as usize;
    let mut row_of = vec![u32::MAX; max + 1];
    for (&t, &r) in &peq.rows {
        row_of[t as usize] = r as u32;
    }
    lcs(&peq, &row_of, b, &mut Vec::new())
}

/// rouge_score's F1 from an LCS length and the two lengths (prediction,
/// target); 0 when either is empty.
#[inline]
fn f1(lcs: usize, pred: usize, target: usize) -> f64 {
    if pred == 0 || target == 0 {
        return 0.0;
    }
    let p = lcs as f64 / pred as f64;
    let r = lcs as f64 / target as f64;
    if p + r > 0.0 {
        2.0 * p * r / (p + r)
    } else {
        0.0
    }
}

/// ROUGE-L F1 of every pair of a list of items, computed once: the
/// package's score, and its value on any multiset of the items
/// ([`Pairs::resampled`], `compare`'s bootstrap).
#[derive(Debug, Clone, Default)]
pub struct Pairs {
    n: usize,
    /// F1(i, j) for i < j, row after row (row i holds j = i+1 .. n).
    tri: Vec<f64>,
    /// F1 of an item with itself: 1, or 0 for an item without tokens.
    own: Vec<f64>,
}

impl Pairs {
    /// The pairs of `items` (rows in parallel; the result does not depend
    /// on the thread count).
    pub fn new(items: &[&str]) -> Pairs {
        let n = items.len();
        let toks: Vec<Vec<String>> = items.par_iter().map(|s| rouge_tokens(s)).collect();
        let mut ids: FxHashMap<&str, u32> = FxHashMap::default();
        let seqs: Vec<Vec<u32>> = toks
            .iter()
            .map(|t| {
                t.iter()
                    .map(|s| {
                        let next = ids.len() as u32;
                        *ids.entry(s.as_str()).or_insert(next)
                    })
                    .collect()
            })
            .collect();
        let vocab = ids.len();
        let rows: Vec<Vec<f64>> = (0..n)
            .into_par_iter()
            .with_max_len(1)
            .map_init(
                || (vec![u32::MAX; vocab], Vec::new()),
                |(row_of, v), i| {
                    let a = &seqs[i];
                    if a.is_empty() {
                        return vec![0.0; n - i - 1];
                    }
                    let peq = Peq::new(a);
                    for (&t, &r) in &peq.rows {
                        row_of[t as usize] = r as u32;
                    }
                    let row = seqs[i + 1..]
                        .iter()
                        .map(|b| {
                            if b.is_empty() {
                                0.0
                            } else {
                                f1(lcs(&peq, row_of, b, v), a.len(), b.len())
                            }
                        })
                        .collect();
                    for &t in peq.rows.keys() {
                        row_of[t as usize] = u32::MAX;
                    }
                    row
                },
            )
            .collect();
        Pairs {
            n,
            tri: rows.concat(),
            own: seqs
                .iter()
                .map(|s| if s.is_empty() { 0.0 } else { 1.0 })
                .collect(),
        }
    }

    /// Items held.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether no item is held.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    #[inline]
    fn at(&self, i: usize, j: usize) -> f64 {
        let (a, b) = if i < j { (i, j) } else { (j, i) };
        // rows 0..a hold n-1, n-2, .. n-a entries
        self.tri[a * (2 * self.n - a - 1) / 2 + (b - a - 1)]
    }

    /// The package's score (at least 2 items): per item the sum of its F1
    /// with every other item in order, over n − 1; their mean; a sum of
    /// exactly 0 gives 1.0.
    pub fn score(&self) -> f64 {
        let n = self.n;
        let mut corpus = 0.0;
        for i in 0..n {
            let mut doc = 0.0;
            for j in (0..n).filter(|&j| j != i) {
                doc += self.at(i, j);
            }
            corpus += doc / (n - 1) as f64;
        }
        if corpus == 0.0 {
            corpus += n as f64;
        }
        corpus / n as f64
    }

    /// The score of the multiset where item i appears `w[i]` times, each
    /// copy in its item's place (two copies of one item are a pair with
    /// the item's own F1); `None` with fewer than 2 items in all.
    pub fn resampled(&self, w: &[u32]) -> Option<f64> {
        let total: u64 = w.iter().map(|&k| u64::from(k)).sum();
        if total < 2 {
            return None;
        }
        let mut sum = 0.0;
        for i in 0..self.n {
            let wi = f64::from(w[i]);
            if wi == 0.0 {
                continue;
            }
            let mut row = 0.0;
            for (j, &wj) in w.iter().enumerate().take(self.n).skip(i + 1) {
                if wj != 0 {
                    row += f64::from(wj) * self.at(i, j);
                }
            }
            sum += 2.0 * wi * row + wi * (wi - 1.0) * self.own[i];
        }
        let pairs = (total * (total - 1)) as f64;
        Some(if sum == 0.0 { 1.0 } else { sum / pairs })
    }
}

/// The items the score is computed on: all of them up to `pairs_max`,
/// else a sample of `pairs_max` drawn without replacement with `seed`
/// (indices in corpus order). An error (the reason) when there are fewer
/// than 2.
pub fn chosen(n: usize, pairs_max: usize, seed: u64) -> Result<Vec<usize>, String> {
    if n < 2 {
        return Err(format!("{n} item(s): pairs need at least 2"));
    }
    if pairs_max < 2 {
        return Err(format!(
            "--pairs-max {pairs_max}: pairs need at least 2 items"
        ));
    }
    if n <= pairs_max {
        return Ok((0..n).collect());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pick = rand::seq::index::sample(&mut rng, n, pairs_max).into_vec();
    pick.sort_unstable();
    Ok(pick)
}

/// `homogenization_score(items, 'rougel')`, unrounded: exact up to
/// `pairs_max` items, above it on a seeded sample of `pairs_max` items.
/// An error (the reason) with fewer than 2 items.
pub fn homogenization(
    items: &[&str],
    pairs_max: usize,
    seed: u64,
) -> Result<Homogenization, String> {
    let pick = chosen(items.len(), pairs_max, seed)?;
    let sample: Vec<&str> = pick.iter().map(|&i| items[i]).collect();
    Ok(Homogenization {
        score: Pairs::new(&sample).score(),
        items: sample.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcs_dp(a: &[u32], b: &[u32]) -> usize {
        let mut t = vec![vec![0usize; b.len() + 1]; a.len() + 1];
        for i in 1..=a.len() {
            for j in 1..=b.len() {
                t[i][j] = if a[i - 1] == b[j - 1] {
                    t[i - 1][j - 1] + 1
                } else {
                    t[i - 1][j].max(t[i][j - 1])
                };
            }
        }
        t[a.len()][b.len()]
    }

    #[test]
    fn bit_parallel_lcs_equals_the_table_across_word_boundaries() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        use rand::RngExt;
        for len_a in [1usize, 5, 63, 64, 65, 130, 200] {
            for len_b in [1usize, 3, 64, 100, 257] {
                let a: Vec<u32> = (0..len_a).map(|_| rng.random_range(0..6)).collect();
                let b: Vec<u32> = (0..len_b).map(|_| rng.random_range(0..8)).collect();
                assert_eq!(lcs_len(&a, &b), lcs_dp(&a, &b), "{len_a}x{len_b}");
            }
        }
    }

    #[test]
    fn rouge_tokens_follow_rouge_score() {
        assert_eq!(
            rouge_tokens("Put the RED-block, on Café's 2nd shelf!"),
            ["put", "the", "red", "block", "on", "caf", "s", "2nd", "shelf"]
        );
        // U+0130 lowercases to "i" + combining dot, U+212A (Kelvin) to "k"
        assert_eq!(rouge_tokens("\u{130}x \u{212a}m"), ["i", "x", "km"]);
        assert!(rouge_tokens("... ---").is_empty());
    }

    #[test]
    fn identical_or_disjoint_items_follow_the_package() {
        // all identical: F1 = 1 everywhere
        let h = homogenization(&["a b", "a b", "a b"], 500, 1).unwrap();
        assert_eq!(h.score, 1.0);
        // no token shared: the sum is 0, the package returns 1.0
        let h = homogenization(&["a", "b", "c"], 500, 1).unwrap();
        assert_eq!(h.score, 1.0);
        assert!(homogenization(&["a"], 500, 1).is_err());
        // sampling: 3 of 5 items, same seed same result
        let items = ["a b c", "a b d", "x y", "a c", "b c d"];
        let h1 = homogenization(&items, 3, 9).unwrap();
        assert_eq!(h1.items, 3);
        assert_eq!(h1, homogenization(&items, 3, 9).unwrap());
    }

    #[test]
    fn resampled_scores_equal_the_score_of_the_repeated_items() {
        let items = ["a b c", "a b d", "x y", "a c", "b c d", "..."];
        let p = Pairs::new(&items);
        assert!((p.resampled(&[1; 6]).unwrap() - p.score()).abs() < 1e-12);
        for w in [
            [2u32, 0, 1, 3, 0, 1],
            [0, 1, 0, 0, 4, 0],
            [1, 1, 0, 0, 0, 2],
        ] {
            let rep: Vec<&str> = items
                .iter()
                .zip(w)
                .flat_map(|(s, k)| std::iter::repeat_n(*s, k as usize))
                .collect();
            let want = Pairs::new(&rep).score();
            let got = p.resampled(&w).unwrap();
            assert!((got - want).abs() < 1e-12, "{w:?}: {got} vs {want}");
        }
        assert_eq!(p.resampled(&[0, 0, 1, 0, 0, 0]), None);
    }
}
