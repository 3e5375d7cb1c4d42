//! The n-gram measures: the `diversity` package's `ngram_diversity_score`
//! and `self_repetition_score`, and corplex's `distinct_n`.
//!
//! N-grams (n ≤ 4) are kept exactly, as the interned ids of their tokens
//! packed into a `u128`.

use rustc_hash::{FxHashMap, FxHashSet};

use crate::metrics::extended::Val;
use crate::text::chars::is_space;

/// Interns token strings as dense ids.
#[derive(Default)]
struct Interner<'a> {
    ids: FxHashMap<&'a str, u32>,
}

impl<'a> Interner<'a> {
    fn id(&mut self, tok: &'a str) -> u32 {
        let next = self.ids.len() as u32;
        *self.ids.entry(tok).or_insert(next)
    }
}

/// The n-gram of `ids` (at most 4) as one exact key.
#[inline]
fn key(ids: &[u32]) -> u128 {
    ids.iter().fold(0u128, |k, &id| (k << 32) | u128::from(id))
}

/// Python's `str.split()`: runs of `str.isspace` characters separate
/// tokens, none empty.
pub fn py_split(s: &str) -> impl Iterator<Item = &str> {
    s.split(is_space).filter(|t| !t.is_empty())
}

/// `ngram_diversity_score(items, num_n)`, unrounded: tokens are
/// `' '.join(items).split(' ')` (case kept, single spaces only), n-grams
/// cross items, and the score is the sum over n = 1..num_n of distinct
/// n-grams / n-grams. Undefined when there are fewer tokens than `num_n`
/// (the package divides by zero).
pub fn ngram_diversity(items: &[&str], num_n: usize) -> Val {
    assert!((1..=4).contains(&num_n), "n-grams are packed up to n = 4");
    if items.is_empty() {
        return Val::Undefined("empty corpus".into());
    }
    let mut interner = Interner::default();
    let mut ids = Vec::new();
    // ' '.join(items).split(' ') is each item's split(' '), concatenated
    for item in items {
        ids.extend(item.split(' ').map(|t| interner.id(t)));
    }
    if ids.len() < num_n {
        return Val::Undefined(format!(
            "{} tokens, fewer than n = {num_n} (no {num_n}-grams)",
            ids.len()
        ));
    }
    let ratios: Vec<f64> = {
        use rayon::prelude::*;
        (1..=num_n)
            .into_par_iter()
            .map(|n| {
                let total = ids.len() + 1 - n;
                let mut set: FxHashSet<u128> =
                    FxHashSet::with_capacity_and_hasher(total.min(1 << 22), Default::default());
                set.extend(ids.windows(n).map(key));
                set.len() as f64 / total as f64
            })
            .collect()
    };
    let mut score = 0.0;
    for r in ratios {
        score += r;
    }
    Val::float(score)
}

/// `self_repetition_score(items, n)`: per item the set of its `split()`
/// n-grams; c(g) = items containing g; the mean over items of
/// ln(1 + Σ_{g in item} (c(g) − 1)). Undefined for an empty corpus.
pub fn self_repetition(items: &[&str], n: usize) -> Val {
    assert!((1..=4).contains(&n), "n-grams are packed up to n = 4");
    if items.is_empty() {
        return Val::Undefined("empty corpus".into());
    }
    let mut interner = Interner::default();
    let mut toks = Vec::new();
    let mut sets: Vec<Vec<u128>> = Vec::with_capacity(items.len());
    let mut counts: FxHashMap<u128, u32> = FxHashMap::default();
    for item in items {
        toks.clear();
        toks.extend(py_split(item).map(|t| interner.id(t)));
        let mut set: Vec<u128> = toks.windows(n).map(key).collect();
        set.sort_unstable();
        set.dedup();
        for g in &set {
            *counts.entry(*g).or_insert(0) += 1;
        }
        sets.push(set);
    }
    let mut total = 0.0;
    for set in &sets {
        let others: u64 = set.iter().map(|g| u64::from(counts[g]) - 1).sum();
        total += ((others + 1) as f64).ln();
    }
    Val::float(total / items.len() as f64)
}

/// `distinct_1` … `distinct_max`: tokens = `item.lower().split()`, n-grams
/// within items only; distinct n-grams over the corpus / n-gram
/// occurrences. Undefined for an n with no n-gram.
pub fn distinct_n(items: &[&str], max: usize) -> Vec<Val> {
    assert!((1..=4).contains(&max), "n-grams are packed up to n = 4");
    let lowered: Vec<String> = items.iter().map(|s| s.to_lowercase()).collect();
    let mut interner = Interner::default();
    let docs: Vec<Vec<u32>> = lowered
        .iter()
        .map(|s| py_split(s).map(|t| interner.id(t)).collect())
        .collect();
    (1..=max)
        .map(|n| {
            let mut set: FxHashSet<u128> = FxHashSet::default();
            let mut total = 0u64;
            for d in &docs {
                for w in d.windows(n) {
                    set.insert(key(w));
                    total += 1;
                }
            }
            if total == 0 {
                Val::Undefined(format!("no item has {n} tokens"))
            } else {
                Val::float(set.len() as f64 / total as f64)
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(v: &Val) -> f64 {
        v.as_f64().unwrap()
    }

    #[test]
    fn ngram_diversity_counts_across_items_with_single_spaces() {
        // tokens: "a", "b", "", "a", "b" -> 1-grams 3/5, 2-grams {ab, b'', ''a} 3/4
        let v = ngram_diversity(&["a b ", "a b"], 2);
        assert!((f(&v) - (3.0 / 5.0 + 3.0 / 4.0)).abs() < 1e-15, "{v:?}");
        assert!(matches!(ngram_diversity(&["one"], 4), Val::Undefined(_)));
        assert!(matches!(ngram_diversity(&[], 4), Val::Undefined(_)));
    }

    #[test]
    fn self_repetition_counts_other_items_once_per_set() {
        // item 1 has "a b c d" twice (one set entry), item 2 once, item 3 none
        let items = ["a b c d a b c d", "x a b c d", "short"];
        // item1 set: abcd, bcda, cdab, dabc -> abcd in 2 items: sum 1
        // item2 set: xabc, abcd -> 1 ; item3: 0
        let expect = (2f64.ln() + 2f64.ln() + 0.0) / 3.0;
        assert!((f(&self_repetition(&items, 4)) - expect).abs() < 1e-15);
    }

    #[test]
    fn distinct_n_lowercases_and_stays_within_items() {
        let d = distinct_n(&["The cat", "the CAT sat"], 3);
        assert!((f(&d[0]) - 3.0 / 5.0).abs() < 1e-15);
        assert!((f(&d[1]) - 2.0 / 3.0).abs() < 1e-15);
        assert!((f(&d[2]) - 1.0).abs() < 1e-15);
        assert!(matches!(distinct_n(&["a b"], 3)[2], Val::Undefined(_)));
    }
}
