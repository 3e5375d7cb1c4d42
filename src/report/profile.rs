//! Profiles: a small JSON summary of a corpus from which every metric can be
//! recomputed — readability counts, sentence-length moments, the depth
//! histogram, word counts per POS family, type counts and the vocabularies,
//! lowercased (for overlap) and raw case. `compare` uses a profile when the
//! raw corpus is absent.
//!
//! Profiles of the shards of one corpus ([`crate::analyze::shard`]) merge
//! exactly ([`Profile::merge`]): every field is an integer count, a
//! histogram, a word-count map or a sorted set, so the merge of all `N`
//! shards is the profile of one run over the whole corpus, field for field
//! (its JSON is byte-identical), and so is every metric recomputed from it.
//!
//! Format 2 added `format`, `metrics`, `tagger`, `reader`, `shards`,
//! `skipped`, `skipped_at` and `vocabulary_raw`; a format-1 profile (no
//! `format` field) still loads, with the defaults of `corplex report`, but
//! does not merge (it has no raw-case vocabulary).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::analyze::shard::Shard;
use crate::corpus::ReadOptions;
use crate::error::{Error, Location, Result};
use crate::metrics::entropy::{Base, Entropy, Norm};
use crate::metrics::readability::Counts;
use crate::metrics::{depth::Depth, lengths::Lengths, Accumulator, Groups, Summary};
use crate::syntax::tree::TreeStyle;
use crate::syntax::PipelineChoice;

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
    /// Profile format ([`PROFILE_FORMAT`] for new profiles; 1 when absent).
    #[serde(default = "format_one")]
    pub format: u32,
    /// Metric groups computed (`readability`, `types`, `lengths`, `syntax`,
    /// `entropy`); the others' fields are zero or empty.
    #[serde(default = "all_groups")]
    pub metrics: Vec<String>,
    /// The POS tagger behind depth and entropy (`perceptron` or `bert:DIR`).
    #[serde(default = "perceptron")]
    pub tagger: String,
    /// The reader options the corpus was read with ([`reader_key`]).
    #[serde(default = "default_reader")]
    pub reader: String,
    /// The shards of the corpus this profile holds; absent for the whole
    /// corpus.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shards: Option<Shards>,
    /// Malformed records skipped while reading (`--skip-bad`); every shard
    /// reads, and skips, the same records.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub skipped: u64,
    /// Where the first skipped records were.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub skipped_at: Vec<String>,
    /// Raw-case word types, sorted.
    #[serde(default)]
    pub vocabulary_raw: Vec<String>,
}

/// The profile format written by this version.
pub const PROFILE_FORMAT: u32 = 2;

fn format_one() -> u32 {
    1
}

fn perceptron() -> String {
    "perceptron".into()
}

fn default_reader() -> String {
    reader_key(&ReadOptions::default())
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// The names of the metric groups, in [`Groups`]' field order.
const GROUP_NAMES: [&str; 5] = ["readability", "types", "lengths", "syntax", "entropy"];

fn all_groups() -> Vec<String> {
    GROUP_NAMES.iter().map(|g| g.to_string()).collect()
}

/// The names of the groups `g` computes.
pub fn group_names(g: &Groups) -> Vec<String> {
    let on = [g.readability, g.types, g.lengths, g.syntax, g.entropy];
    GROUP_NAMES
        .iter()
        .zip(on)
        .filter(|(_, on)| *on)
        .map(|(n, _)| n.to_string())
        .collect()
}

/// The reader options that decide which items a corpus yields, as one
/// line (`format=auto role=all steps_text=plain per=episode skip_bad=false
/// max_record_bytes=16777216`): shards merge only when read alike.
pub fn reader_key(o: &ReadOptions) -> String {
    let format = o
        .format
        .map(|f| format!("{f:?}").to_lowercase())
        .unwrap_or_else(|| "auto".into());
    format!(
        "format={format} role={} steps_text={} per={} skip_bad={} max_record_bytes={}",
        o.role, o.steps_text, o.per, o.skip_bad, o.max_record_bytes
    )
}

/// The `--tagger` text of a pipeline choice (`perceptron`, `bert:DIR`).
pub fn tagger_key(p: &PipelineChoice) -> String {
    match p {
        PipelineChoice::Perceptron => perceptron(),
        PipelineChoice::Bert(dir) => format!("bert:{}", dir.display()),
        PipelineChoice::Accurate(dir) => format!("accurate:{}", dir.display()),
    }
}

/// The shards of one corpus a profile holds.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct Shards {
    /// Number of shards the corpus was split into.
    pub count: u32,
    /// The shards held, sorted, each below `count`.
    pub indices: Vec<u32>,
}

impl Shards {
    /// The set holding one shard; `None` for `0/1` (the whole corpus).
    pub fn of(shard: Shard) -> Option<Shards> {
        (shard.count > 1).then(|| Shards {
            count: shard.count,
            indices: vec![shard.index],
        })
    }

    /// The shards of `0..count` not held, in order.
    pub fn missing(&self) -> Vec<u32> {
        (0..self.count)
            .filter(|i| self.indices.binary_search(i).is_err())
            .collect()
    }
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
    /// The profile of an accumulated corpus, with `corplex report`'s
    /// settings (every group, the perceptron tagger, default reader
    /// options, the whole corpus); set the fields that differ.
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
        let mut vocabulary_raw: Vec<String> = acc.types.raw_words.iter().cloned().collect();
        vocabulary_raw.sort_unstable();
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
            format: PROFILE_FORMAT,
            metrics: all_groups(),
            tagger: perceptron(),
            reader: default_reader(),
            shards: None,
            skipped: 0,
            skipped_at: Vec::new(),
            vocabulary_raw,
        }
    }

    /// The metric groups the profile holds (every group if its `metrics`
    /// names are unknown; [`Profile::load`] rejects those).
    pub fn groups(&self) -> Groups {
        self.metrics.join(",").parse().unwrap_or_default()
    }

    /// Whether the profile covers the whole corpus (not some shards of it).
    pub fn is_complete(&self) -> bool {
        self.shards.is_none()
    }

    /// Merge the profile of other shards of the same corpus into this one,
    /// exactly: counts and histograms add, vocabularies unite, shard sets
    /// unite. The result does not depend on the order or grouping of the
    /// merges; once every shard is in, it equals the profile of one run
    /// over the whole corpus (`shards` becomes absent).
    ///
    /// A usage error (and `self` unchanged) when the two are not disjoint
    /// shards of one corpus read and measured alike: a format other than
    /// [`PROFILE_FORMAT`] or another corplex version, a different `id`,
    /// `label`, `group`, `spec`, `tree_style`, `metrics`, `tagger`,
    /// `reader` or skipped records, a different shard count, a shard in
    /// both, a whole-corpus profile, vocabularies that do not match their
    /// counts, or a count that would overflow.
    pub fn merge(&mut self, other: &Profile) -> Result<()> {
        let fail = |field: &str, msg: String| {
            Error::Usage(format!("cannot merge profiles: field `{field}`: {msg}"))
        };
        for p in [&*self, other] {
            if p.format != PROFILE_FORMAT {
                return Err(fail(
                    "format",
                    format!(
                        "profile `{}` is format {}, this corplex merges format {PROFILE_FORMAT} (make it again)",
                        p.id, p.format
                    ),
                ));
            }
            if let Err((field, msg)) = p.check() {
                return Err(fail(field, msg));
            }
            let g = p.groups();
            if g.types
                && (p.vocabulary.len() as u64 != p.types.lower
                    || p.vocabulary_raw.len() as u64 != p.types.raw)
            {
                return Err(fail(
                    "vocabulary",
                    format!(
                        "profile `{}` holds type counts without their vocabularies",
                        p.id
                    ),
                ));
            }
        }
        let same = |field: &str, a: &dyn std::fmt::Debug, b: &dyn std::fmt::Debug| {
            let (a, b) = (format!("{a:?}"), format!("{b:?}"));
            if a == b {
                Ok(())
            } else {
                Err(fail(
                    field,
                    format!("{b} differs from {a} (not shards of one corpus read alike)"),
                ))
            }
        };
        same("id", &self.id, &other.id)?;
        same("label", &self.label, &other.label)?;
        same("group", &self.group, &other.group)?;
        same("spec", &self.spec, &other.spec)?;
        same("corplex", &self.corplex, &other.corplex)?;
        same("tree_style", &self.tree_style, &other.tree_style)?;
        same("metrics", &self.metrics, &other.metrics)?;
        same("tagger", &self.tagger, &other.tagger)?;
        same("reader", &self.reader, &other.reader)?;
        same("skipped", &self.skipped, &other.skipped)?;
        same("skipped_at", &self.skipped_at, &other.skipped_at)?;
        let (Some(a), Some(b)) = (&self.shards, &other.shards) else {
            return Err(fail(
                "shards",
                format!(
                    "a profile of the whole corpus `{}` merges with nothing (its shards are all in)",
                    self.id
                ),
            ));
        };
        if a.count != b.count {
            return Err(fail(
                "shards",
                format!("shards of {} and shards of {} do not mix", a.count, b.count),
            ));
        }
        if let Some(i) = a
            .indices
            .iter()
            .find(|i| b.indices.binary_search(i).is_ok())
        {
            return Err(fail(
                "shards",
                format!("shard {i}/{} is in both profiles", a.count),
            ));
        }
        let overflow = |field: &str| fail(field, "the sum overflows".into());
        let add = |x: u64, y: u64, field: &str| x.checked_add(y).ok_or_else(|| overflow(field));
        let mut m = self.clone();
        m.items = add(m.items, other.items, "items")?;
        let (r, o) = (&mut m.readability, &other.readability);
        r.pieces = add(r.pieces, o.pieces, "readability.pieces")?;
        r.short_pieces = add(r.short_pieces, o.short_pieces, "readability.short_pieces")?;
        r.words = add(r.words, o.words, "readability.words")?;
        r.syllables = add(r.syllables, o.syllables, "readability.syllables")?;
        let (l, o) = (&mut m.lengths, &other.lengths);
        l.n = add(l.n, o.n, "lengths.n")?;
        l.sum = add(l.sum, o.sum, "lengths.sum")?;
        l.tokens = add(l.tokens, o.tokens, "lengths.tokens")?;
        l.sum_sq = l
            .sum_sq
            .checked_add(o.sum_sq)
            .ok_or_else(|| overflow("lengths.sum_sq"))?;
        for (d, n) in &other.depth_hist {
            let slot = m.depth_hist.entry(*d).or_default();
            *slot = add(*slot, *n, "depth_hist")?;
        }
        m.entropy_tokens = add(m.entropy_tokens, other.entropy_tokens, "entropy_tokens")?;
        for (fam, words) in &other.family_counts {
            let mine = m.family_counts.entry(fam.clone()).or_default();
            for (w, c) in words {
                let slot = mine.entry(w.clone()).or_default();
                *slot = add(*slot, *c, "family_counts")?;
            }
        }
        m.vocabulary = union_sorted(&m.vocabulary, &other.vocabulary);
        m.vocabulary_raw = union_sorted(&m.vocabulary_raw, &other.vocabulary_raw);
        m.types = TypeCounts {
            lower: m.vocabulary.len() as u64,
            raw: m.vocabulary_raw.len() as u64,
        };
        let indices = union_sorted(&a.indices, &b.indices);
        m.shards = (indices.len() < a.count as usize).then_some(Shards {
            count: a.count,
            indices,
        });
        *self = m;
        Ok(())
    }

    /// The shape a loaded profile must have: known metric names and family
    /// keys, strictly sorted vocabularies whose sizes are the type counts
    /// (or empty), a shard set of sorted distinct indices below its count.
    /// The error names the field.
    fn check(&self) -> std::result::Result<(), (&'static str, String)> {
        if self.format > PROFILE_FORMAT {
            return Err((
                "format",
                format!(
                    "format {} is newer than this corplex reads ({PROFILE_FORMAT})",
                    self.format
                ),
            ));
        }
        if let Some(m) = self
            .metrics
            .iter()
            .find(|m| !GROUP_NAMES.contains(&m.as_str()))
        {
            return Err((
                "metrics",
                format!(
                    "unknown metric group `{m}` (known: {})",
                    GROUP_NAMES.join(", ")
                ),
            ));
        }
        if let Some(k) = self
            .family_counts
            .keys()
            .find(|k| !FAMILY_KEYS.contains(&k.as_str()))
        {
            return Err((
                "family_counts",
                format!("unknown family `{k}` (known: NN, VB, AD)"),
            ));
        }
        let sorted = |v: &[String]| v.windows(2).all(|w| w[0] < w[1]);
        for (field, v, n) in [
            ("vocabulary", &self.vocabulary, self.types.lower),
            ("vocabulary_raw", &self.vocabulary_raw, self.types.raw),
        ] {
            if !sorted(v) {
                return Err((field, "not sorted, or a type repeats".into()));
            }
            if self.format >= 2 && !v.is_empty() && v.len() as u64 != n {
                return Err((field, format!("{} types, but the count says {n}", v.len())));
            }
        }
        if let Some(s) = &self.shards {
            if s.count == 0 || s.indices.is_empty() {
                return Err((
                    "shards",
                    "no shard: count and indices must be at least 1".into(),
                ));
            }
            if !s.indices.windows(2).all(|w| w[0] < w[1]) {
                return Err(("shards", "indices not sorted, or one repeats".into()));
            }
            if let Some(i) = s.indices.iter().find(|&&i| i >= s.count) {
                return Err((
                    "shards",
                    format!("shard {i} of {} (must be below {})", s.count, s.count),
                ));
            }
        }
        Ok(())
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
        // the groups of the profile, as `Accumulator::summary` has them; a
        // format-1 profile names no groups: depth and entropy when it has
        // a depth histogram
        let g = self.groups();
        let (syntax, entropy) = if self.format >= 2 {
            (g.syntax, g.entropy)
        } else {
            let has = !self.depth_hist.is_empty();
            (has, has)
        };
        Summary {
            corpus: self.id.clone(),
            items: self.items,
            sentences: g.readability.then(|| r.sentences()),
            words: g.readability.then_some(r.words),
            syllables: g.readability.then_some(r.syllables),
            kincaid: g.readability.then(|| r.kincaid()),
            types: g.types.then_some(self.types.lower),
            types_raw: g.types.then_some(self.types.raw),
            words_per_sentence: g.lengths.then(|| l.mean()),
            words_per_sentence_var: g.lengths.then(|| l.var_pop()),
            doc_sentences: g.lengths.then_some(l.n),
            tokens: g.lengths.then_some(l.tokens),
            depth_mean: syntax.then_some(dm),
            depth_var: syntax.then_some(dv),
            entropy_nn: entropy.then(|| e.entropy(0, base, norm)),
            entropy_vb: entropy.then(|| e.entropy(1, base, norm)),
            entropy_ad: entropy.then(|| e.entropy(2, base, norm)),
            depth_hist: syntax.then(|| self.depth_hist.clone()),
            extended: Default::default(),
            // the pipeline, from the profile's tagger key
            syntax: (syntax || entropy).then(|| {
                if self.tagger.starts_with("accurate:") {
                    "accurate".to_string()
                } else {
                    "fast".to_string()
                }
            }),
        }
    }

    /// Read a profile: an input error naming the file and the line (JSON
    /// syntax, a missing or mistyped field) or the field (a malformed
    /// vocabulary, metric group or shard set).
    pub fn load(path: &Path) -> Result<Profile> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Profile::parse(&text, path)
    }

    /// A profile from its JSON text (what [`Profile::to_json`] writes),
    /// checked as [`Profile::load`] checks a file; errors name `<profile>`
    /// as the file.
    pub fn from_json(text: &str) -> Result<Profile> {
        Profile::parse(text, Path::new("<profile>"))
    }

    fn parse(text: &str, path: &Path) -> Result<Profile> {
        let p: Profile = serde_json::from_str(text).map_err(|e| {
            Error::input(
                Location::file(path).at_line(e.line() as u64),
                format!("not a corplex profile: {e}"),
            )
        })?;
        p.check().map_err(|(field, msg)| {
            Error::input(Location::file(path).with_field(Some(field)), msg)
        })?;
        Ok(p)
    }

    /// The profile as pretty, deterministic JSON.
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("serializable");
        s.push('\n');
        s
    }
}

/// The sorted union of two strictly sorted lists.
fn union_sorted<T: Ord + Clone>(a: &[T], b: &[T]) -> Vec<T> {
    let mut out = Vec::with_capacity(a.len().max(b.len()));
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => {
                out.push(a[i].clone());
                i += 1;
            }
            std::cmp::Ordering::Greater => {
                out.push(b[j].clone());
                j += 1;
            }
            std::cmp::Ordering::Equal => {
                out.push(a[i].clone());
                i += 1;
                j += 1;
            }
        }
    }
    out.extend_from_slice(&a[i..]);
    out.extend_from_slice(&b[j..]);
    out
}
