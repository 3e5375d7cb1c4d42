//! Corpus metrics as mergeable accumulators.
//!
//! Every group adds one [`Doc`] at a time and merges with another
//! accumulator exactly (integer counts, sets, moments as integer sums), so
//! parallel chunks, profiles and sharded runs give the same numbers whatever
//! the thread count.
//!
//! Groups: [`readability`] (Flesch–Kincaid with textstat's conventions),
//! [`types`] (word types), [`lengths`] (words per sentence).

pub mod lengths;
pub mod readability;
pub mod types;

use std::str::FromStr;

use serde::Serialize;

use crate::doc::Doc;
use crate::error::Error;
use crate::text::syllables::Syllables;

/// Which metric groups to compute.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Groups {
    /// Flesch–Kincaid grade and its counts.
    pub readability: bool,
    /// Word types (lowercased and raw case).
    pub types: bool,
    /// Words per sentence.
    pub lengths: bool,
}

impl Default for Groups {
    fn default() -> Self {
        Groups {
            readability: true,
            types: true,
            lengths: true,
        }
    }
}

impl FromStr for Groups {
    type Err = Error;
    /// A comma list: `readability`, `types`, `lengths`, or `all`.
    fn from_str(s: &str) -> Result<Self, Error> {
        let mut g = Groups {
            readability: false,
            types: false,
            lengths: false,
        };
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            match part {
                "all" => g = Groups::default(),
                "readability" => g.readability = true,
                "types" => g.types = true,
                "lengths" => g.lengths = true,
                other => {
                    return Err(Error::Usage(format!(
                        "unknown metric group `{other}` (known: readability, types, lengths, all)"
                    )))
                }
            }
        }
        Ok(g)
    }
}

/// All metric accumulators of one corpus.
#[derive(Debug, Clone, Default)]
pub struct Accumulator {
    /// Items seen.
    pub items: u64,
    /// Readability counts.
    pub readability: readability::Counts,
    /// Word types.
    pub types: types::Types,
    /// Sentence lengths.
    pub lengths: lengths::Lengths,
}

impl Accumulator {
    /// Add one document.
    pub fn add(&mut self, doc: &Doc, groups: Groups, syl: &Syllables) {
        self.items += 1;
        if groups.readability {
            self.readability.add(doc, syl);
        }
        if groups.types {
            self.types.add(doc);
        }
        if groups.lengths {
            self.lengths.add(doc);
        }
    }

    /// Merge another accumulator into this one (exact, order-independent).
    pub fn merge(&mut self, other: Accumulator) {
        self.items += other.items;
        self.readability.merge(&other.readability);
        self.types.merge(other.types);
        self.lengths.merge(&other.lengths);
    }

    /// The finished metrics.
    pub fn summary(&self, corpus: &str, groups: Groups) -> Summary {
        let r = &self.readability;
        let opt = |on: bool, v: f64| if on { Some(v) } else { None };
        Summary {
            corpus: corpus.to_string(),
            items: self.items,
            sentences: groups.readability.then(|| r.sentences()),
            words: groups.readability.then_some(r.words),
            syllables: groups.readability.then_some(r.syllables),
            kincaid: opt(groups.readability, r.kincaid()),
            types: groups.types.then(|| self.types.lower().len() as u64),
            types_raw: groups.types.then_some(self.types.raw.len() as u64),
            words_per_sentence: opt(groups.lengths, self.lengths.mean()),
            words_per_sentence_var: opt(groups.lengths, self.lengths.var_pop()),
            doc_sentences: groups.lengths.then_some(self.lengths.n),
            tokens: groups.lengths.then_some(self.lengths.tokens),
        }
    }
}

/// The finished metrics of one corpus; the column names are fixed.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    /// Corpus name.
    pub corpus: String,
    /// Non-empty items.
    pub items: u64,
    /// Sentences as textstat counts them (items without terminal punctuation are sentences).
    pub sentences: Option<u64>,
    /// Words as textstat counts them.
    pub words: Option<u64>,
    /// Syllables of those words.
    pub syllables: Option<u64>,
    /// Flesch–Kincaid grade of the whole corpus.
    pub kincaid: Option<f64>,
    /// Word types, lowercased, punctuation excluded.
    pub types: Option<u64>,
    /// Word types, raw case, punctuation excluded.
    pub types_raw: Option<u64>,
    /// Mean words (non-punctuation tokens) per sentence of the sentence splitter.
    pub words_per_sentence: Option<f64>,
    /// Population variance of words per sentence.
    pub words_per_sentence_var: Option<f64>,
    /// Sentences of the sentence splitter.
    pub doc_sentences: Option<u64>,
    /// Tokens, punctuation included.
    pub tokens: Option<u64>,
}

impl Summary {
    /// The fixed table columns, in order.
    pub const COLUMNS: &'static [&'static str] = &[
        "corpus",
        "items",
        "sentences",
        "words",
        "syllables",
        "kincaid",
        "types",
        "types_raw",
        "words_per_sentence",
    ];

    /// The values of [`Summary::COLUMNS`] as text (`""` for groups not computed).
    pub fn row(&self) -> Vec<String> {
        let u = |v: Option<u64>| v.map(|v| v.to_string()).unwrap_or_default();
        let f = |v: Option<f64>| v.map(|v| format!("{v:.4}")).unwrap_or_default();
        vec![
            self.corpus.clone(),
            self.items.to_string(),
            u(self.sentences),
            u(self.words),
            u(self.syllables),
            f(self.kincaid),
            u(self.types),
            u(self.types_raw),
            f(self.words_per_sentence),
        ]
    }
}
