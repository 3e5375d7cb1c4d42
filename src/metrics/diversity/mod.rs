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
//!   estimated Jaccard ≥ 0.8 over word 5-gram shingles.
//!
//! The package rounds compression ratios, n-gram diversity and
//! homogenization to 3 decimals; the columns are the same computations
//! unrounded.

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
];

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

    /// The finished columns.
    pub fn columns(&self, cx: &Context) -> Vec<Column> {
        let items: Vec<&str> = self.items.values().map(String::as_str).collect();
        let o = cx.extended;
        compute(&items, o.pairs_max, o.seed)
    }
}

/// The group's columns for `items` in corpus order; pairwise measures on
/// at most `pairs_max` items (a sample drawn with `seed` above it).
pub fn compute(items: &[&str], pairs_max: usize, seed: u64) -> Vec<Column> {
    let ((gz, xz), ((ngram, selfrep, distinct), (homog, near))) = rayon::join(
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
                || {
                    rayon::join(
                        || homogenization::homogenization(items, pairs_max, seed),
                        || minhash::near_duplicate_share(items, &minhash::Params::new(seed)),
                    )
                },
            )
        },
    );
    let (homog_val, homog_items) = match homog {
        Ok(h) => (Val::float(h.score), Val::Int(h.items as u64)),
        Err(why) => (Val::Undefined(why.clone()), Val::Undefined(why)),
    };
    let mut cols = vec![
        Column::new(COLUMNS[0], gz),
        Column::new(COLUMNS[1], xz),
        Column::new(COLUMNS[2], ngram),
        Column::new(COLUMNS[3], selfrep),
        Column::new(COLUMNS[4], homog_val),
        Column::new(COLUMNS[5], homog_items),
    ];
    for (name, v) in COLUMNS[6..10].iter().zip(distinct) {
        cols.push(Column::new(name, v));
    }
    cols.push(Column::new(COLUMNS[10], near));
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
        close("ngram_diversity_score", 2.831918081918082);
        close("self_repetition_score", 0.7324081924454066);
        close("homogenization_score_rougel", 0.2777777777777778);
        assert_eq!(get("homogenization_items"), Val::Int(3));
    }
}
