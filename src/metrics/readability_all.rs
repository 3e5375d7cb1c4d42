//! Every textstat 0.7.13 readability formula on the whole-text join `kincaid` uses.
//!
//! SKELETON: being implemented (the columns are undefined until then).

use super::extended::{Column, Val};
use super::Context;
use crate::doc::Doc;

/// The group's columns, in order.
pub const COLUMNS: &[&str] = &[
    "flesch_reading_ease",
    "smog_index",
    "coleman_liau_index",
    "automated_readability_index",
    "dale_chall_readability_score",
    "difficult_words",
    "linsear_write_formula",
    "gunning_fog",
    "text_standard",
    "spache_readability",
    "mcalpine_eflaw",
    "reading_time",
    "lix",
    "rix",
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
