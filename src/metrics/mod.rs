//! Corpus metrics as mergeable accumulators.
//!
//! Every group adds one [`Doc`] at a time and merges with another
//! accumulator exactly (integer counts, sets, moments as integer sums), so
//! parallel chunks, profiles and sharded runs give the same numbers whatever
//! the thread count.
//!
//! Groups: [`readability`] (Flesch–Kincaid with textstat's conventions),
//! [`types`] (word types), [`lengths`] (words per sentence), [`depth`]
//! (dependency tree depth) and [`entropy`] (word-use entropy per POS family).
//! [`items`] keeps each item's own contribution, for metrics recomputed on
//! resamples by the same formulas.
//!
//! Appended groups, opt-in by name (not part of `all`), their columns after
//! the study's: [`readability_all`] (every textstat formula), [`lexdiv`]
//! (lexicalrichness measures and size-fair `types_at_n`) and [`diversity`]
//! (compression ratios, n-gram diversity, self-repetition, homogenization,
//! distinct-n, near-duplicates); [`extended`] holds their common pieces.

pub mod depth;
pub mod diversity;
pub mod entropy;
pub mod extended;
pub mod items;
pub mod lengths;
pub mod lexdiv;
pub mod readability;
pub mod readability_all;
pub mod types;

use std::str::FromStr;

use serde::Serialize;

use crate::doc::Doc;
use crate::error::Error;
use crate::syntax::tree::TreeStyle;
use crate::syntax::Pipeline;
use crate::text::syllables::Syllables;

/// What the accumulators need besides the document.
#[derive(Clone, Copy)]
pub struct Context<'a> {
    /// Groups to compute.
    pub groups: Groups,
    /// Syllable counter.
    pub syllables: &'a Syllables,
    /// Tagger and parser, when syntax or entropy is asked for.
    pub pipeline: Option<&'a Pipeline>,
    /// Tree style for depth.
    pub tree_style: TreeStyle,
    /// Entropy log base.
    pub entropy_base: entropy::Base,
    /// Entropy normalization.
    pub entropy_norm: entropy::Norm,
    /// Keep the lowercased vocabulary (for profiles), not only type counts.
    pub vocabulary: bool,
    /// Options of the appended groups.
    pub extended: extended::ExtOptions,
}

/// Which metric groups to compute.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Groups {
    /// Flesch–Kincaid grade and its counts.
    pub readability: bool,
    /// Word types (lowercased and raw case).
    pub types: bool,
    /// Words per sentence.
    pub lengths: bool,
    /// Tree depth (needs the parser).
    pub syntax: bool,
    /// POS-family entropy (needs the tagger).
    pub entropy: bool,
    /// Every textstat readability formula (appended group).
    pub readability_all: bool,
    /// Lexical diversity (appended group).
    pub lexdiv: bool,
    /// Dataset diversity (appended group).
    pub diversity: bool,
}

impl Default for Groups {
    fn default() -> Self {
        Groups {
            readability: true,
            types: true,
            lengths: true,
            syntax: true,
            entropy: true,
            readability_all: false,
            lexdiv: false,
            diversity: false,
        }
    }
}

impl Groups {
    /// Whether the tagger and parser must run.
    pub fn needs_syntax(&self) -> bool {
        self.syntax || self.entropy
    }
}

impl FromStr for Groups {
    type Err = Error;
    /// A comma list: `readability`, `types`, `lengths`, `syntax`, `entropy`,
    /// `all` (those five), `readability_all`, `lexdiv`, `diversity`,
    /// `extended` (those three).
    fn from_str(s: &str) -> Result<Self, Error> {
        let mut g = Groups {
            readability: false,
            types: false,
            lengths: false,
            syntax: false,
            entropy: false,
            readability_all: false,
            lexdiv: false,
            diversity: false,
        };
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            match part {
                "all" => {
                    let d = Groups::default();
                    g.readability = true;
                    g.types = true;
                    g.lengths = true;
                    g.syntax = d.syntax;
                    g.entropy = d.entropy;
                }
                "readability_all" => g.readability_all = true,
                "lexdiv" => g.lexdiv = true,
                "diversity" => g.diversity = true,
                "extended" => {
                    g.readability_all = true;
                    g.lexdiv = true;
                    g.diversity = true;
                }
                "readability" => g.readability = true,
                "types" => g.types = true,
                "lengths" => g.lengths = true,
                "syntax" | "depth" => g.syntax = true,
                "entropy" => g.entropy = true,
                other => {
                    return Err(Error::Usage(format!(
                        "unknown metric group `{other}` (known: readability, types, lengths, syntax, entropy, all, readability_all, lexdiv, diversity, extended)"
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
    /// Tree depths.
    pub depth: depth::Depth,
    /// POS-family word counts.
    pub entropy: entropy::Entropy,
    /// Position key of the next item added (see [`extended`]); the
    /// analysis sets it per chunk so that keys sort in corpus order.
    pub key: u64,
    /// Every readability formula.
    pub readability_all: readability_all::State,
    /// Lexical diversity.
    pub lexdiv: lexdiv::State,
    /// Dataset diversity.
    pub diversity: diversity::State,
}

impl Accumulator {
    /// Add one document (tagged and parsed when the context has a pipeline).
    pub fn add(&mut self, doc: &Doc, cx: &Context) {
        self.add_inner(doc, cx, None);
    }

    /// [`Accumulator::add`], also returning the document's own contribution
    /// to each group (zero for groups not computed), for resampling.
    pub fn add_item(&mut self, doc: &Doc, cx: &Context) -> items::ItemStats {
        let mut item = items::ItemStats::default();
        self.add_inner(doc, cx, Some(&mut item));
        item
    }

    fn add_inner(&mut self, doc: &Doc, cx: &Context, mut item: Option<&mut items::ItemStats>) {
        let groups = cx.groups;
        self.items += 1;
        let key = self.key;
        self.key += 1;
        if groups.readability_all {
            match item.as_deref_mut() {
                Some(it) => it.readability_all = Some(self.readability_all.add_item(key, doc, cx)),
                None => self.readability_all.add(key, doc, cx),
            }
        }
        if groups.lexdiv {
            self.lexdiv.add(key, doc, cx);
        }
        if groups.diversity {
            self.diversity.add(key, doc, cx);
        }
        if groups.readability {
            match item.as_deref_mut() {
                Some(it) => {
                    it.readability.add(doc, cx.syllables);
                    self.readability.merge(&it.readability);
                }
                None => self.readability.add(doc, cx.syllables),
            }
        }
        if groups.types {
            match item.as_deref_mut() {
                Some(it) => {
                    let mut each = |k: u128| it.types.push(k);
                    self.types.add_each(doc, cx.vocabulary, Some(&mut each));
                }
                None => self.types.add(doc, cx.vocabulary),
            }
        }
        if groups.lengths {
            self.lengths.add(doc);
        }
        if let Some(p) = cx.pipeline {
            if groups.syntax {
                match item.as_deref_mut() {
                    Some(it) => self
                        .depth
                        .add_each(doc, p, cx.tree_style, |d| it.depth.add(d)),
                    None => self.depth.add(doc, p, cx.tree_style),
                }
            }
            if groups.entropy {
                match item {
                    Some(it) => {
                        let fams = &mut it.families;
                        let mut each = |f: usize, w: &str| fams[f].push(types::lower_key(w));
                        it.tokens = self.entropy.add_each(doc, p, Some(&mut each));
                    }
                    None => {
                        self.entropy.add(doc, p);
                    }
                }
            }
        }
    }

    /// Merge another accumulator into this one (exact, order-independent).
    pub fn merge(&mut self, other: Accumulator) {
        self.items += other.items;
        self.readability.merge(&other.readability);
        self.types.merge(other.types);
        self.lengths.merge(&other.lengths);
        self.depth.merge(&other.depth);
        self.entropy.merge(other.entropy);
        self.readability_all.merge(other.readability_all);
        self.lexdiv.merge(other.lexdiv);
        self.diversity.merge(other.diversity);
    }

    /// The finished metrics.
    pub fn summary(&self, corpus: &str, cx: &Context) -> Summary {
        let groups = cx.groups;
        let r = &self.readability;
        let opt = |on: bool, v: f64| if on { Some(v) } else { None };
        let (dm, dv) = self.depth.mean_var();
        let ent = |f: usize| {
            opt(
                groups.entropy,
                self.entropy.entropy(f, cx.entropy_base, cx.entropy_norm),
            )
        };
        Summary {
            corpus: corpus.to_string(),
            items: self.items,
            sentences: groups.readability.then(|| r.sentences()),
            words: groups.readability.then_some(r.words),
            syllables: groups.readability.then_some(r.syllables),
            kincaid: opt(groups.readability, r.kincaid()),
            types: groups.types.then(|| self.types.lower_len() as u64),
            types_raw: groups.types.then_some(self.types.raw_len() as u64),
            words_per_sentence: opt(groups.lengths, self.lengths.mean()),
            words_per_sentence_var: opt(groups.lengths, self.lengths.var_pop()),
            doc_sentences: groups.lengths.then_some(self.lengths.n),
            tokens: groups.lengths.then_some(self.lengths.tokens),
            depth_mean: opt(groups.syntax, dm),
            depth_var: opt(groups.syntax, dv),
            entropy_nn: ent(0),
            entropy_vb: ent(1),
            entropy_ad: ent(2),
            depth_hist: groups.syntax.then(|| self.depth.hist.clone()),
            syntax: cx.pipeline.map(|p| p.syntax_name().to_string()),
            extended: self.extended(cx),
        }
    }

    /// The appended groups' columns, in group order.
    pub fn extended(&self, cx: &Context) -> extended::Extended {
        let g = cx.groups;
        let mut columns = Vec::new();
        if g.readability_all {
            columns.extend(self.readability_all.columns(cx));
        }
        if g.lexdiv {
            columns.extend(self.lexdiv.columns(cx));
        }
        if g.diversity {
            columns.extend(self.diversity.columns(cx));
        }
        extended::Extended { columns }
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
    /// Mean tree depth per sentence (nodes on the longest root-to-leaf path).
    pub depth_mean: Option<f64>,
    /// Population variance of tree depth.
    pub depth_var: Option<f64>,
    /// Entropy of nouns.
    pub entropy_nn: Option<f64>,
    /// Entropy of verbs.
    pub entropy_vb: Option<f64>,
    /// Entropy of adjectives and adverbs.
    pub entropy_ad: Option<f64>,
    /// Sentences per depth.
    pub depth_hist: Option<std::collections::BTreeMap<u32, u64>>,
    /// The syntax pipeline that tagged and parsed (`--syntax`: `fast` or
    /// `accurate`); none when no group needed it.
    pub syntax: Option<String>,
    /// The appended groups' columns (after the fixed ones).
    #[serde(flatten)]
    pub extended: extended::Extended,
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
        "depth_mean",
        "depth_var",
        "entropy_nn",
        "entropy_vb",
        "entropy_ad",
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
            f(self.depth_mean),
            f(self.depth_var),
            f(self.entropy_nn),
            f(self.entropy_vb),
            f(self.entropy_ad),
        ]
    }
}
