//! Word types: distinct non-punctuation tokens, raw case and lowercased.
//!
//! Only raw-case types are collected per token; the lowercased types are the
//! lowercased raw types, derived once at the end.

use rustc_hash::FxHashSet;

use crate::doc::Doc;

/// The set of raw-case word types seen.
#[derive(Debug, Clone, Default)]
pub struct Types {
    /// Raw-case types.
    pub raw: FxHashSet<String>,
}

impl Types {
    /// Add the non-punctuation tokens of a document.
    pub fn add(&mut self, doc: &Doc) {
        for (i, t) in doc.tokens.iter().enumerate() {
            if t.is_punct() {
                continue;
            }
            let s = doc.token_text(i);
            if !self.raw.contains(s) {
                self.raw.insert(s.to_string());
            }
        }
    }

    /// Union with another set of types.
    pub fn merge(&mut self, o: Types) {
        if self.raw.len() < o.raw.len() {
            let mine = std::mem::replace(self, o);
            self.raw.extend(mine.raw);
        } else {
            self.raw.extend(o.raw);
        }
    }

    /// The lowercased types.
    pub fn lower(&self) -> FxHashSet<String> {
        self.raw.iter().map(|s| s.to_lowercase()).collect()
    }
}
