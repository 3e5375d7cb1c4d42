//! Profiles: a small JSON summary of a corpus from which every metric can be
//! recomputed — readability counts, sentence-length moments, the depth
//! histogram, word counts per POS family, type counts and the lowercased
//! vocabulary (for overlap). `compare` uses a profile when the raw corpus is
//! absent.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Location, Result};
use crate::metrics::entropy::{Base, Entropy, Norm};
use crate::metrics::readability::Counts;
use crate::metrics::{depth::Depth, lengths::Lengths, Accumulator, Summary};
use crate::syntax::tree::TreeStyle;

/// A corpus profile.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Profile {
    /// Corpus id.
    pub id: String,
    /// Table label.
    pub label: String,
    /// Group (LLM, robotics, COST, new).
    pub group: String,
    /// The spec it was made from (relative to the data root).
    pub spec: String,
    /// corplex version that made it.
    pub corplex: String,
    /// Tree style of the depth histogram.
    pub tree_style: String,
    /// Items.
    pub items: u64,
    /// Readability counts (textstat conventions).
    pub readability: ReadabilityCounts,
    /// Sentence-length moments.
    pub lengths: LengthMoments,
    /// Type counts.
    pub types: TypeCounts,
    /// Sentences per depth.
    pub depth_hist: BTreeMap<u32, u64>,
    /// Tokens (the `all` normalization of entropy).
    pub entropy_tokens: u64,
    /// Lowercased word counts of the NN, VB and AD families.
    pub family_counts: BTreeMap<String, BTreeMap<String, u64>>,
    /// Lowercased word types, sorted.
    pub vocabulary: Vec<String>,
}

/// Readability counts.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub struct ReadabilityCounts {
    /// Sentence pieces.
    pub pieces: u64,
    /// Pieces of two words or fewer.
    pub short_pieces: u64,
    /// Words.
    pub words: u64,
    /// Syllables.
    pub syllables: u64,
}

/// Sentence-length moments.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub struct LengthMoments {
    /// Sentences.
    pub n: u64,
    /// Sum of words per sentence.
    pub sum: u64,
    /// Sum of squares.
    pub sum_sq: u128,
    /// Tokens.
    pub tokens: u64,
}

/// Type counts.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub struct TypeCounts {
    /// Lowercased.
    pub lower: u64,
    /// Raw case.
    pub raw: u64,
}

const FAMILY_KEYS: [&str; 3] = ["NN", "VB", "AD"];

impl Profile {
    /// The profile of an accumulated corpus.
    pub fn from_accumulator(
        acc: &Accumulator,
        id: &str,
        label: &str,
        group: &str,
        spec: &str,
        style: TreeStyle,
    ) -> Profile {
        let r = &acc.readability;
        let l = &acc.lengths;
        let mut vocabulary: Vec<String> = acc.types.words.iter().cloned().collect();
        vocabulary.sort_unstable();
        let family_counts = FAMILY_KEYS
            .iter()
            .zip(&acc.entropy.counts)
            .map(|(k, m)| {
                (
                    k.to_string(),
                    m.iter().map(|(w, c)| (w.clone(), *c)).collect(),
                )
            })
            .collect();
        Profile {
            id: id.into(),
            label: label.into(),
            group: group.into(),
            spec: spec.into(),
            corplex: env!("CARGO_PKG_VERSION").into(),
            tree_style: format!("{style:?}").to_lowercase(),
            items: acc.items,
            readability: ReadabilityCounts {
                pieces: r.pieces,
                short_pieces: r.short_pieces,
                words: r.words,
                syllables: r.syllables,
            },
            lengths: LengthMoments {
                n: l.n,
                sum: l.sum,
                sum_sq: l.sum_sq,
                tokens: l.tokens,
            },
            types: TypeCounts {
                lower: acc.types.lower_len() as u64,
                raw: acc.types.raw_len() as u64,
            },
            depth_hist: acc.depth.hist.clone(),
            entropy_tokens: acc.entropy.tokens,
            family_counts,
            vocabulary,
        }
    }

    /// Every metric, recomputed from the profile.
    pub fn summary(&self, base: Base, norm: Norm) -> Summary {
        let r = Counts {
            pieces: self.readability.pieces,
            short_pieces: self.readability.short_pieces,
            words: self.readability.words,
            syllables: self.readability.syllables,
        };
        let l = Lengths {
            n: self.lengths.n,
            sum: self.lengths.sum,
            sum_sq: self.lengths.sum_sq,
            tokens: self.lengths.tokens,
        };
        let d = Depth {
            hist: self.depth_hist.clone(),
        };
        let mut e = Entropy {
            tokens: self.entropy_tokens,
            ..Default::default()
        };
        for (k, slot) in FAMILY_KEYS.iter().zip(e.counts.iter_mut()) {
            if let Some(m) = self.family_counts.get(*k) {
                slot.extend(m.iter().map(|(w, c)| (w.clone(), *c)));
            }
        }
        let (dm, dv) = d.mean_var();
        let has_syntax = !self.depth_hist.is_empty();
        Summary {
            corpus: self.id.clone(),
            items: self.items,
            sentences: Some(r.sentences()),
            words: Some(r.words),
            syllables: Some(r.syllables),
            kincaid: Some(r.kincaid()),
            types: Some(self.types.lower),
            types_raw: Some(self.types.raw),
            words_per_sentence: Some(l.mean()),
            words_per_sentence_var: Some(l.var_pop()),
            doc_sentences: Some(l.n),
            tokens: Some(l.tokens),
            depth_mean: has_syntax.then_some(dm),
            depth_var: has_syntax.then_some(dv),
            entropy_nn: has_syntax.then(|| e.entropy(0, base, norm)),
            entropy_vb: has_syntax.then(|| e.entropy(1, base, norm)),
            entropy_ad: has_syntax.then(|| e.entropy(2, base, norm)),
            depth_hist: has_syntax.then(|| self.depth_hist.clone()),
            // profiles do not record the pipeline
            syntax: None,
        }
    }

    /// Read a profile.
    pub fn load(path: &Path) -> Result<Profile> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        serde_json::from_str(&text).map_err(|e| {
            Error::input(
                Location::file(path).at_line(e.line() as u64),
                format!("not a corplex profile: {e}"),
            )
        })
    }

    /// The profile as pretty, deterministic JSON.
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("serializable");
        s.push('\n');
        s
    }
}
