//! Lexical diversity as lexicalrichness 0.5.1 computes it on the items joined by newlines, plus size-fair `types_at_n` (rarefaction).
//!
//! SKELETON: being implemented (the columns are undefined until then).

use super::extended::{Column, Val};
use super::Context;
use crate::doc::Doc;

/// The group's columns, in order.
pub const COLUMNS: &[&str] = &[
    "ttr",
    "rttr",
    "cttr",
    "herdan",
    "summer",
    "dugast",
    "maas",
    "msttr",
    "mattr",
    "mtld",
    "hdd",
    "types_at_n",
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
