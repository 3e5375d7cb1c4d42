//! Per-item statistics, for metrics recomputed on resamples of a corpus
//! (`corplex compare`'s bootstrap).
//!
//! [`Accumulator::add_item`](super::Accumulator::add_item) adds a document
//! to the accumulators and hands back the document's own contribution to
//! each, an [`ItemStats`]: its readability [`Counts`], the [`Moments`] of
//! its sentence depths, and the lowercased keys of its words (types) and
//! of its family words (entropy), the same keys and counts the
//! accumulators take in. An [`ItemTable`] holds them compactly (words
//! interned as `u32` ids, counted per item) and computes each metric of a
//! multiset of items — every item with a multiplicity — by the formulas of
//! the accumulators: [`Counts::kincaid`], [`depth::mean_var`], the number
//! of distinct types, [`entropy::entropy_of`]. With every multiplicity 1
//! the values are the corpus's own.

use rustc_hash::{FxHashMap, FxHashSet};

use super::depth::{self, Moments};
use super::entropy::{self, Base, Norm};
use super::extended::{Column, ExtOptions};
use super::readability::Counts;
use super::{diversity, lexdiv, readability_all, Accumulator, Groups};

/// One item's contribution to each accumulator.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ItemStats {
    /// Readability counts of the item.
    pub readability: Counts,
    /// Moments of its sentence depths.
    pub depth: Moments,
    /// Its tokens, punctuation included, as the entropy total counts them.
    pub tokens: u64,
    /// Lowercased keys ([`super::types::lower_key`]) of its non-punctuation
    /// tokens, repeats included.
    pub types: Vec<u128>,
    /// Lowercased keys of its words in each POS family, repeats included.
    pub families: [Vec<u128>; 3],
    /// Its `readability_all` counts, when that group is computed.
    pub readability_all: Option<readability_all::ItemCounts>,
}

/// Runs of `(word id, count)` per item, one flat buffer.
#[derive(Debug, Clone, Default)]
struct Runs {
    pairs: Vec<(u32, u32)>,
    /// End of item i's pairs in `pairs`.
    ends: Vec<usize>,
}

impl Runs {
    fn item(&self, i: usize) -> &[(u32, u32)] {
        let start = if i == 0 { 0 } else { self.ends[i - 1] };
        &self.pairs[start..self.ends[i]]
    }
}

/// The per-item statistics of a corpus, in corpus order.
#[derive(Debug, Clone, Default)]
pub struct ItemTable {
    ids: FxHashMap<u128, u32>,
    /// Word id → key.
    keys: Vec<u128>,
    readability: Vec<Counts>,
    depth: Vec<Moments>,
    tokens: Vec<u64>,
    types: Runs,
    families: [Runs; 3],
    /// `readability_all` counts of the items (empty when not computed).
    readability_all: Vec<readability_all::ItemCounts>,
}

impl ItemTable {
    /// Append one item (items are resampled by their position).
    pub fn push(&mut self, item: ItemStats) {
        let ItemStats {
            readability,
            depth,
            tokens,
            types,
            families,
            readability_all,
        } = item;
        self.readability_all.extend(readability_all);
        self.readability.push(readability);
        self.depth.push(depth);
        self.tokens.push(tokens);
        self.intern(types, Slot::Types);
        for (f, keys) in families.into_iter().enumerate() {
            self.intern(keys, Slot::Family(f));
        }
    }

    fn intern(&mut self, mut keys: Vec<u128>, slot: Slot) {
        keys.sort_unstable();
        let runs = match slot {
            Slot::Types => &mut self.types,
            Slot::Family(f) => &mut self.families[f],
        };
        let mut k = 0;
        while k < keys.len() {
            let key = keys[k];
            let run = keys[k..].iter().take_while(|&&x| x == key).count();
            let next = self.keys.len() as u32;
            let id = *self.ids.entry(key).or_insert_with(|| {
                self.keys.push(key);
                next
            });
            runs.pairs.push((id, run as u32));
            k += run;
        }
        runs.ends.push(runs.pairs.len());
    }

    /// Items held.
    pub fn len(&self) -> usize {
        self.readability.len()
    }

    /// Whether no item is held.
    pub fn is_empty(&self) -> bool {
        self.readability.is_empty()
    }

    /// Readability counts of the multiset where item i appears `w[i]` times.
    pub fn readability(&self, w: &[u32]) -> Counts {
        let mut c = Counts::default();
        for (r, &k) in self.readability.iter().zip(w) {
            let k = k as u64;
            c.pieces += r.pieces * k;
            c.short_pieces += r.short_pieces * k;
            c.words += r.words * k;
            c.syllables += r.syllables * k;
        }
        c
    }

    /// Flesch–Kincaid grade of the multiset `w` ([`Counts::kincaid`]).
    pub fn kincaid(&self, w: &[u32]) -> f64 {
        self.readability(w).kincaid()
    }

    /// Depth moments of the multiset `w`.
    pub fn depth(&self, w: &[u32]) -> Moments {
        let mut m = Moments::default();
        for (d, &k) in self.depth.iter().zip(w) {
            m.add_times(d, k);
        }
        m
    }

    /// (mean, population variance) of depth in the multiset `w`
    /// ([`depth::mean_var`]).
    pub fn depth_mean_var(&self, w: &[u32]) -> (f64, f64) {
        depth::mean_var(&self.depth(w))
    }

    /// Lowercased word types of the items present in `w` (`scratch` is a
    /// reusable buffer).
    pub fn types(&self, w: &[u32], scratch: &mut Vec<u64>) -> u64 {
        self.word_counts(&self.types, w, scratch);
        scratch.iter().filter(|&&c| c > 0).count() as u64
    }

    /// Entropy of family `fam` in the multiset `w`
    /// ([`entropy::entropy_of`]; `scratch` is a reusable buffer).
    pub fn entropy(
        &self,
        fam: usize,
        w: &[u32],
        base: Base,
        norm: Norm,
        scratch: &mut Vec<u64>,
    ) -> f64 {
        self.word_counts(&self.families[fam], w, scratch);
        let counts: Vec<u64> = scratch.iter().copied().filter(|&c| c > 0).collect();
        let tokens: u64 = self.tokens.iter().zip(w).map(|(&t, &k)| t * k as u64).sum();
        entropy::entropy_of(counts, tokens, base, norm)
    }

    /// Token count per word id in the multiset `w`, into `scratch`.
    fn word_counts(&self, runs: &Runs, w: &[u32], scratch: &mut Vec<u64>) {
        scratch.clear();
        scratch.resize(self.keys.len(), 0);
        for (i, &k) in w.iter().enumerate().take(self.len()) {
            if k > 0 {
                for &(id, c) in runs.item(i) {
                    scratch[id as usize] += c as u64 * k as u64;
                }
            }
        }
    }

    /// Tokens of every lowercased type key (non-punctuation tokens) over
    /// all items.
    pub fn type_counts(&self) -> FxHashMap<u128, u64> {
        let mut m = FxHashMap::default();
        for &(id, c) in &self.types.pairs {
            *m.entry(self.keys[id as usize]).or_default() += c as u64;
        }
        m
    }

    /// The lowercased type keys of all items.
    pub fn type_keys(&self) -> FxHashSet<u128> {
        self.types
            .pairs
            .iter()
            .map(|&(id, _)| self.keys[id as usize])
            .collect()
    }
}

/// The appended groups of a corpus ([`super::extended`]), prepared once
/// for their values on multisets of its items (`compare`'s bootstrap):
/// each group recomputes its columns from the resampled items, every copy
/// of an item in the item's place, by the same code as the corpus's own.
///
/// Bootstrapped columns ([`Appended::bootstrapped`]) are those whose
/// sampling variability resampling items estimates:
///
/// - readability_all's ten formulas of additive counts
///   ([`readability_all::BOOTSTRAPPED`]), on the summed counts of the
///   resampled items, as `kincaid`; `difficult_words` (distinct words),
///   Linsear Write (the first 100 words), `text_standard` (a mode of
///   rounded grades) and `reading_time` (a total) stay point values.
/// - lexdiv's window and draw averages `msttr`, `mattr`, `mtld` and
///   `hdd`. Type-count ratios (`ttr`, `rttr`, `cttr`, `herdan`, `summer`,
///   `dugast`, `maas`) and `types_at_n` are size- and type-count-dependent,
///   and a resample can only lose types (as with `types`), so they stay
///   point values.
/// - of the diversity group, `homogenization_score_rougel`: a mean over
///   pairs of items (a U-statistic), recomputed on the resampled copies of
///   the items it uses (all, or its seeded sample). The others measure
///   repetition itself — compression ratios, n-gram diversity,
///   self-repetition, distinct-n, near-duplicates — and a resample drawn
///   with replacement repeats about a third of the items, so their
///   resampled values would measure the resampling: they stay point
///   values.
#[derive(Debug, Clone, Default)]
pub struct Appended {
    readability_all: Option<Vec<readability_all::ItemCounts>>,
    lexdiv: Option<lexdiv::Prepared>,
    diversity: Option<diversity::Prepared>,
    types_at: u64,
}

impl Appended {
    /// The appended groups of `acc` that `groups` computes; `items` is the
    /// table the same analysis filled (for `readability_all`'s counts).
    pub fn new(
        acc: &Accumulator,
        items: &ItemTable,
        groups: Groups,
        opts: &ExtOptions,
    ) -> Appended {
        Appended {
            readability_all: groups
                .readability_all
                .then(|| items.readability_all.clone()),
            lexdiv: groups.lexdiv.then(|| acc.lexdiv.prepare()),
            diversity: groups
                .diversity
                .then(|| acc.diversity.prepare(opts.pairs_max, opts.seed)),
            types_at: opts.types_at,
        }
    }

    /// Whether appended column `col` gets a bootstrap interval.
    pub fn bootstrapped(col: &str) -> bool {
        readability_all::BOOTSTRAPPED.contains(&col)
            || matches!(
                col,
                "msttr" | "mattr" | "mtld" | "hdd" | "homogenization_score_rougel"
            )
    }

    /// Whether any group is held.
    pub fn is_empty(&self) -> bool {
        self.readability_all.is_none() && self.lexdiv.is_none() && self.diversity.is_none()
    }

    /// The bootstrapped columns of the multiset where item i appears
    /// `w[i]` times.
    pub fn resampled(&self, w: &[u32]) -> Vec<Column> {
        let mut out = Vec::new();
        if let Some(items) = &self.readability_all {
            out.extend(readability_all::resampled(items, w));
        }
        if let Some(p) = &self.lexdiv {
            out.extend(
                p.columns(Some(w), self.types_at)
                    .into_iter()
                    .filter(|c| Self::bootstrapped(c.name)),
            );
        }
        if let Some(p) = &self.diversity {
            out.extend(p.columns(w));
        }
        out
    }
}

#[derive(Clone, Copy)]
enum Slot {
    Types,
    Family(usize),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::doc::Doc;
    use crate::metrics::{Accumulator, Context};

    const TEXTS: [&str; 5] = [
        "Pick up the red block and put it in the blue bowl.",
        "The quick brown fox jumps over the lazy dog. Then it sleeps quietly!",
        "Move the Block to the left corner, slowly",
        "Dr. Smith's well-known café opened at 3.5 p.m. yesterday; people came early.",
        "ok",
    ];

    fn cx() -> Context<'static> {
        crate::analyze::Settings::default()
            .context()
            .expect("syntax models")
    }

    fn doc(text: &str, cx: &Context) -> Doc {
        let mut d = Doc::new(text);
        cx.pipeline
            .expect("pipeline")
            .annotate(&mut d)
            .expect("annotated");
        d
    }

    /// The accumulator of the multiset where text i appears `w[i]` times.
    fn accumulate(w: &[u32], cx: &Context) -> Accumulator {
        let mut acc = Accumulator::default();
        for (t, &k) in TEXTS.iter().zip(w) {
            for _ in 0..k {
                acc.add(&doc(t, cx), cx);
            }
        }
        acc
    }

    fn table(cx: &Context) -> (ItemTable, Accumulator) {
        let mut acc = Accumulator::default();
        let mut t = ItemTable::default();
        for text in TEXTS {
            t.push(acc.add_item(&doc(text, cx), cx));
        }
        (t, acc)
    }

    fn check(t: &ItemTable, w: &[u32], acc: &Accumulator) {
        let mut scratch = Vec::new();
        assert_eq!(t.readability(w), acc.readability, "{w:?}");
        assert_eq!(t.kincaid(w), acc.readability.kincaid(), "{w:?}");
        assert_eq!(t.depth(w), acc.depth.moments(), "{w:?}");
        assert_eq!(t.depth_mean_var(w), acc.depth.mean_var(), "{w:?}");
        assert_eq!(
            t.types(w, &mut scratch),
            acc.types.lower_len() as u64,
            "{w:?}"
        );
        for f in 0..3 {
            for (base, norm) in [(Base::Two, Norm::Family), (Base::E, Norm::All)] {
                assert_eq!(
                    t.entropy(f, w, base, norm, &mut scratch),
                    acc.entropy.entropy(f, base, norm),
                    "family {f} {w:?}"
                );
            }
        }
    }

    #[test]
    fn all_ones_give_the_accumulators_values() {
        let cx = cx();
        let (t, acc) = table(&cx);
        assert_eq!(t.len(), TEXTS.len());
        // adding items one by one with add_item fills the same accumulator as add
        let plain = accumulate(&[1; 5], &cx);
        assert_eq!(acc.readability, plain.readability);
        assert_eq!(acc.depth, plain.depth);
        assert_eq!(acc.entropy, plain.entropy);
        assert_eq!(acc.types.lower, plain.types.lower);
        assert!(acc.depth.moments().n > 5 && acc.types.lower_len() > 20);
        check(&t, &[1; 5], &acc);
    }

    #[test]
    fn multiplicities_are_repeated_and_dropped_items() {
        let cx = cx();
        let (t, _) = table(&cx);
        for w in [[2, 0, 1, 3, 0], [0, 1, 0, 0, 4], [0, 0, 5, 0, 0]] {
            check(&t, &w, &accumulate(&w, &cx));
        }
        // an empty multiset gives the values of an empty accumulator
        check(&t, &[0; 5], &Accumulator::default());
    }

    #[test]
    fn type_counts_and_keys() {
        let cx = cx();
        let (t, acc) = table(&cx);
        let counts = t.type_counts();
        assert_eq!(counts.len(), acc.types.lower_len());
        assert_eq!(counts[&crate::metrics::types::lower_key("the")], 6);
        assert_eq!(counts[&crate::metrics::types::lower_key("Block")], 2);
        assert_eq!(t.type_keys(), counts.keys().copied().collect());
    }
}
