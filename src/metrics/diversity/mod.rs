//! Dataset diversity as the `diversity` package 0.3.1 computes it on the
//! item list (Shaib et al. 2024), plus distinct-n and near-duplicates.
//!
//! The package's measures depend on the order of the items (compression of
//! the joined text, n-grams that cross item boundaries), so the group keeps
//! each item's text under its position key and computes everything, in
//! corpus order, when the columns are asked for:
//!
//! * [`compression`]: `compression_ratio_gzip` / `_xz` — bytes of
//!   `' '.join(items)` over bytes of the file the package writes (gzip twice,
//!   level 9, inner header plain and outer header named `compressed`; xz
//!   preset 6 with CRC64);
//! * [`ngrams`]: `ngram_diversity_score` (tokens `' '.join(items).split(' ')`,
//!   n = 1..4 across items), `self_repetition_score` (sets of `split()`
//!   4-grams per item) and `distinct_1` … `distinct_4`;
//! * [`homogenization`]: `homogenization_score_rougel`, mean ROUGE-L F1 over
//!   ordered pairs with rouge_score's tokenizer, exact up to `--pairs-max`
//!   items and on a seeded sample of that many items above it
//!   (`homogenization_items` records how many);
//! * [`minhash`]: `near_duplicate_share`, items with another item of
//!   Jaccard ≥ 0.8 over word 5-gram shingles (MinHash LSH candidates,
//!   decided on their exact Jaccard), and `near_duplicate_miss_probability`,
//!   the probability that LSH misses a pair at the threshold (4.7·10⁻⁸).
//!
//! The package rounds compression ratios, n-gram diversity and
//! homogenization to 3 decimals (Python's `round`); so do these columns
//! ([`round3`]), so that they are the values the package returns.
//! `self_repetition_score` is not rounded (nor is it by the package).
//!
//! Undefined values (with the reason): every column of an empty corpus;
//! n-gram diversity with fewer than 4 tokens; homogenization with fewer
//! than 2 items (or `--pairs-max` below 2); `distinct_n` when no item has
//! n tokens.

pub mod compression;
pub mod homogenization;
pub mod minhash;
pub mod ngrams;

use std::collections::BTreeMap;

use super::extended::{Column, Val};
use super::Context;
use crate::doc::Doc;

/// The group's columns, in order.
pub const COLUMNS: &[&str] = &[
    "compression_ratio_gzip",
    "compression_ratio_xz",
    "ngram_diversity_score",
    "self_repetition_score",
    "homogenization_score_rougel",
    "homogenization_items",
    "distinct_1",
    "distinct_2",
    "distinct_3",
    "distinct_4",
    "near_duplicate_share",
    "near_duplicate_miss_probability",
];

/// Python's `round(v, 3)`, as the package rounds: the decimal nearest to
/// the binary value, ties to even, read back as the nearest double.
pub fn round3(v: Val) -> Val {
    match v {
        Val::Float(x) => Val::float(format!("{x:.3}").parse().unwrap_or(f64::NAN)),
        other => other,
    }
}

/// What the group keeps of a corpus: each item's text under its position
/// key (merging is a union of disjoint keys, so order-independent).
#[derive(Debug, Clone, Default)]
pub struct State {
    items: BTreeMap<u64, String>,
}

impl State {
    /// Add one document, at position `key` (keys sort in corpus order).
    pub fn add(&mut self, key: u64, doc: &Doc, _cx: &Context) {
        self.items.insert(key, doc.text.clone());
    }

    /// Merge another state into this one.
    pub fn merge(&mut self, other: State) {
        if self.items.is_empty() {
            self.items = other.items;
        } else {
            self.items.extend(other.items);
        }
    }

    /// The items, in corpus order.
    pub fn items(&self) -> Vec<&str> {
        self.items.values().map(String::as_str).collect()
    }

    /// The finished columns.
    pub fn columns(&self, cx: &Context) -> Vec<Column> {
        let o = cx.extended;
        compute(&self.items(), o.pairs_max, o.seed)
    }

    /// The pairwise F1 of the items homogenization uses (the seeded sample
    /// above `pairs_max`), for its value on resampled corpora.
    pub fn prepare(&self, pairs_max: usize, seed: u64) -> Prepared {
        let items = self.items();
        match homogenization::chosen(items.len(), pairs_max, seed) {
            Ok(pick) => {
                let sample: Vec<&str> = pick.iter().map(|&i| items[i]).collect();
                Prepared {
                    pairs: Some(homogenization::Pairs::new(&sample)),
                    pick,
                }
            }
            Err(_) => Prepared::default(),
        }
    }
}

/// A corpus's homogenization pairs, prepared once for its value on
/// multisets of the corpus's items (`compare`'s bootstrap).
#[derive(Debug, Clone, Default)]
pub struct Prepared {
    /// Indices (corpus order) of the items the pairs are of.
    pick: Vec<usize>,
    pairs: Option<homogenization::Pairs>,
}

impl Prepared {
    /// The columns resampling estimates, on the multiset where corpus item
    /// i appears `w[i]` times: `homogenization_score_rougel` (rounded as
    /// the package rounds) on the copies of the items it uses.
    pub fn columns(&self, w: &[u32]) -> Vec<Column> {
        let v = match &self.pairs {
            Some(p) => {
                let sub: Vec<u32> = self.pick.iter().map(|&i| w[i]).collect();
                match p.resampled(&sub) {
                    Some(h) => round3(Val::float(h)),
                    None => Val::Undefined("fewer than 2 items drawn".into()),
                }
            }
            None => Val::Undefined("no pairs".into()),
        };
        vec![Column::new(COLUMNS[4], v)]
    }
}

/// The group's columns for `items` in corpus order; pairwise measures on
/// at most `pairs_max` items (a sample drawn with `seed` above it).
pub fn compute(items: &[&str], pairs_max: usize, seed: u64) -> Vec<Column> {
    // homogenization beside the others: xz, single-threaded, bounds the rest
    let (mut cols, homog) = rayon::join(
        || base_columns(items, seed),
        || homogenization::homogenization(items, pairs_max, seed),
    );
    let (homog_val, homog_items) = match homog {
        Ok(h) => (round3(Val::float(h.score)), Val::Int(h.items as u64)),
        Err(why) => (Val::Undefined(why.clone()), Val::Undefined(why)),
    };
    cols.insert(4, Column::new(COLUMNS[4], homog_val));
    cols.insert(5, Column::new(COLUMNS[5], homog_items));
    cols
}

/// Every column but the two of homogenization, in order (the measures in
/// parallel).
pub fn base_columns(items: &[&str], seed: u64) -> Vec<Column> {
    let ((gz, xz), ((ngram, selfrep, distinct), near)) = rayon::join(
        || {
            rayon::join(
                || compression::gzip_ratio(items),
                || compression::xz_ratio(items),
            )
        },
        || {
            rayon::join(
                || {
                    (
                        ngrams::ngram_diversity(items, 4),
                        ngrams::self_repetition(items, 4),
                        ngrams::distinct_n(items, 4),
                    )
                },
                || minhash::near_duplicate_share(items, &minhash::Params::new(seed)),
            )
        },
    );
    let p = minhash::Params::new(seed);
    let miss = if items.is_empty() {
        Val::Undefined("empty corpus".into())
    } else {
        Val::float(p.miss_probability(p.threshold))
    };
    let mut cols = vec![
        Column::new(COLUMNS[0], round3(gz)),
        Column::new(COLUMNS[1], round3(xz)),
        Column::new(COLUMNS[2], round3(ngram)),
        Column::new(COLUMNS[3], selfrep),
    ];
    for (name, v) in COLUMNS[6..10].iter().zip(distinct) {
        cols.push(Column::new(name, v));
    }
    cols.push(Column::new(COLUMNS[10], near));
    cols.push(Column::new(COLUMNS[11], miss));
    cols
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_corpus_is_undefined_everywhere() {
        let cols = compute(&[], 500, 42);
        assert_eq!(cols.len(), COLUMNS.len());
        for (c, name) in cols.iter().zip(COLUMNS) {
            assert_eq!(c.name, *name);
            assert!(
                matches!(c.value, Val::Undefined(_)),
                "{name}: {:?}",
                c.value
            );
        }
    }

    #[test]
    fn columns_follow_the_package_on_a_small_list() {
        let items = ["the cat sat on the mat", "the cat sat on the hat", "a dog"];
        let cols = compute(&items, 500, 42);
        let get = |n: &str| cols.iter().find(|c| c.name == n).unwrap().value.clone();
        // the values of diversity 0.3.1 (and rouge_score 0.1.2) on these items
        let close = |n: &str, want: f64| {
            let v = get(n).as_f64().unwrap();
            assert!((v - want).abs() < 1e-12, "{n}: {v} vs {want}");
        };
        // (the package rounds n-gram diversity and homogenization to 3 places)
        close("ngram_diversity_score", 2.832);
        close("self_repetition_score", 0.7324081924454066);
        close("homogenization_score_rougel", 0.278);
        assert_eq!(get("homogenization_items"), Val::Int(3));
        let miss = get("near_duplicate_miss_probability").as_f64().unwrap();
        assert!((4.6e-8..4.8e-8).contains(&miss), "{miss}");
    }

    #[test]
    fn rounding_is_pythons_round_to_three_places() {
        // Python: 1.0005 -> 1.0 and 1.2345 -> 1.234 (stored below the tie),
        // 2.0015 -> 2.002 and 0.0005 -> 0.001 (stored above it)
        for (x, want) in [
            (1.0005, 1.0),
            (1.2345, 1.234),
            (2.0015, 2.002),
            (0.0005, 0.001),
            (6.403414195867026, 6.403),
        ] {
            assert_eq!(round3(Val::Float(x)), Val::Float(want), "{x}");
        }
        assert_eq!(round3(Val::Int(3)), Val::Int(3));
    }
}
