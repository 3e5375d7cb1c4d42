//! Dataset diversity as the `diversity` package 0.3.1 computes it on the item list, plus distinct-n and near-duplicates.
//!
//! SKELETON: being implemented (the columns are undefined until then).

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
    "distinct_1",
    "distinct_2",
    "distinct_3",
    "distinct_4",
    "near_duplicate_share",
];

/// What the group keeps of a corpus (mergeable; order-dependent parts
/// are kept per item position key).
#[derive(Debug, Clone, Default)]
pub struct State {}

impl State {
    /// Add one document, at position `key` (keys sort in corpus order).
    pub fn add(&mut self, _key: u64, _doc: &Doc, _cx: &Context) {}

    /// Merge another state into this one.
    pub fn merge(&mut self, _other: State) {}

    /// The finished columns.
    pub fn columns(&self, _cx: &Context) -> Vec<Column> {
        COLUMNS
            .iter()
            .map(|n| Column::new(n, Val::Undefined("not implemented yet".into())))
            .collect()
    }
}
