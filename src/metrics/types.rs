//! Word types: distinct non-punctuation tokens, lowercased and raw case.

use std::collections::HashSet;

use crate::doc::Doc;

/// The sets of word types seen.
#[derive(Debug, Clone, Default)]
pub struct Types {
    /// Lowercased types.
    pub lower: HashSet<String>,
    /// Raw-case types.
    pub raw: HashSet<String>,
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
            let lower = s.to_lowercase();
            if !self.lower.contains(&lower) {
                self.lower.insert(lower);
            }
        }
    }

    /// Union with another set of types.
    pub fn merge(&mut self, o: Types) {
        if self.lower.len() < o.lower.len() {
            let mine = std::mem::replace(self, o);
            self.lower.extend(mine.lower);
            self.raw.extend(mine.raw);
        } else {
            self.lower.extend(o.lower);
            self.raw.extend(o.raw);
        }
    }
}
