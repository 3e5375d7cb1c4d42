//! Word-use entropy within POS families: NN (NN NNS NNP NNPS), VB (VB VBD
//! VBG VBN VBP VBZ), AD (JJ JJR JJS RB RBR RBS). The key is the lowercased
//! word; p(w) = count(w) / tokens of the family (`--entropy-norm family`)
//! or / all tokens (`all`); log base 2 (default) or e.

use rustc_hash::FxHashMap;

use crate::doc::Doc;
use crate::syntax::Pipeline;

/// The three families, in column order.
pub const FAMILIES: [&str; 3] = ["NN", "VB", "AD"];

/// Family index of a PTB tag.
pub fn family(xpos: &str) -> Option<usize> {
    match xpos {
        "NN" | "NNS" | "NNP" | "NNPS" => Some(0),
        "VB" | "VBD" | "VBG" | "VBN" | "VBP" | "VBZ" => Some(1),
        "JJ" | "JJR" | "JJS" | "RB" | "RBR" | "RBS" => Some(2),
        _ => None,
    }
}

/// Logarithm base.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Base {
    /// Bits.
    #[default]
    Two,
    /// Nats.
    E,
}

crate::named::command_names!(Base, "entropy base", {
    Two => "2", "Bits",
    E => "e", "Nats",
});

/// What p(w) is normalized by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Norm {
    /// Tokens of the family.
    #[default]
    Family,
    /// All tokens, punctuation included.
    All,
}

crate::named::command_names!(Norm, "entropy normalization", {
    Family => "family", "Tokens of the family",
    All => "all", "All tokens, punctuation included",
});

/// A callback given the family index and the text of a family word.
pub type FamilyWord<'a> = dyn FnMut(usize, &str) + 'a;

/// Word counts per family and the token total.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Entropy {
    /// Lowercased word → count, per family.
    pub counts: [FxHashMap<String, u64>; 3],
    /// All tokens seen.
    pub tokens: u64,
}

impl Entropy {
    /// Add the tagged tokens of a document.
    pub fn add(&mut self, doc: &Doc, pipe: &Pipeline) {
        self.add_each(doc, pipe, None);
    }

    /// [`Entropy::add`], handing `each` (when given) the family and the
    /// word of every family token; returns the tokens added to the total.
    pub fn add_each(
        &mut self,
        doc: &Doc,
        pipe: &Pipeline,
        mut each: Option<&mut FamilyWord<'_>>,
    ) -> u64 {
        let Some(syn) = &doc.syntax else { return 0 };
        let tokens = doc.tokens.len() as u64;
        self.tokens += tokens;
        for (i, &t) in syn.tags.iter().enumerate() {
            if let Some(f) = family(pipe.xpos(t)) {
                let w = doc.token_text(i);
                let m = &mut self.counts[f];
                if let Some(c) = m.get_mut(w) {
                    *c += 1;
                } else {
                    *m.entry(w.to_lowercase()).or_default() += 1;
                }
                if let Some(e) = each.as_mut() {
                    e(f, w);
                }
            }
        }
        tokens
    }

    /// Merge counts.
    pub fn merge(&mut self, o: Entropy) {
        self.tokens += o.tokens;
        for (mine, theirs) in self.counts.iter_mut().zip(o.counts) {
            for (w, c) in theirs {
                *mine.entry(w).or_default() += c;
            }
        }
    }

    /// Entropy of one family.
    pub fn entropy(&self, fam: usize, base: Base, norm: Norm) -> f64 {
        entropy_of(
            self.counts[fam].values().copied().collect(),
            self.tokens,
            base,
            norm,
        )
    }
}

/// Entropy of one family from its word counts (any order) and the count of
/// all tokens (the denominator with [`Norm::All`]); 0 without tokens.
pub fn entropy_of(mut counts: Vec<u64>, all_tokens: u64, base: Base, norm: Norm) -> f64 {
    let total = match norm {
        Norm::Family => counts.iter().sum(),
        Norm::All => all_tokens,
    } as f64;
    if total <= 0.0 {
        return 0.0;
    }
    // sum in a fixed order so the result does not depend on hashing
    counts.sort_unstable();
    let h: f64 = counts
        .iter()
        .map(|&c| {
            let p = c as f64 / total;
            -p * p.ln()
        })
        .sum();
    // a single type gives -0.0; report 0
    let h = if h <= 0.0 { 0.0 } else { h };
    match base {
        Base::E => h,
        Base::Two => h / std::f64::consts::LN_2,
    }
}
