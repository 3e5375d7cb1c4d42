//! Every textstat 0.7.13 readability formula on the whole-text join `kincaid` uses.
//!
//! The peer is textstat 0.7.13 (`en_US`, no rounding) on the corpus joined
//! by newlines, each item given a final `.` when it lacks `.`, `!` or `?`
//! (as for [`super::readability`], whose scan this group shares: one pass
//! per item counts everything below). The counts, in textstat's terms:
//!
//! - `W` words (`list_words`: punctuation removed, contraction apostrophes
//!   kept), `S` sentences (`count_sentences`: regex pieces of more than two
//!   words, at least 1), `Y` syllables (CMU dictionary, else Pyphen);
//! - `C` characters that are not whitespace (the appended `.` included),
//!   `K` whitespace chunks (`text.split()`), `L` letters (`\w` characters);
//! - `P` words of 3 or more syllables; `LW` words of more than 6 and `MW`
//!   of at most 3 characters once apostrophes are removed;
//! - against the Dale–Chall easy-word list (textstat's own
//!   `resources/en/easy_words.txt`, embedded from
//!   `models/dale_chall_easy_words.txt`, matched lowercased): `DC` words not
//!   on it, `H2` and `H3` words not on it with at least 2 and 3 syllables,
//!   and `D` the distinct such words of at least 2 syllables, case kept
//!   (`difficult_words`, `unique=True`).
//!
//! The formulas, with textstat's order of operations and its `0.0` where a
//! denominator is zero:
//!
//! | column | value |
//! |---|---|
//! | `flesch_reading_ease` | 206.835 − 1.015·W/S − 84.6·Y/W |
//! | `smog_index` | 1.043·(30·P/S)^0.5 + 3.1291 |
//! | `coleman_liau_index` | 0.058·(100·L/W) − 0.296·(100·S/W) − 15.8 |
//! | `automated_readability_index` | 4.71·C/K + 0.5·W/S − 21.43 |
//! | `dale_chall_readability_score` | 0.1579·(100·DC/W) + 0.0496·W/S, + 3.6365 when 100·DC/W > 5 |
//! | `difficult_words` | D |
//! | `linsear_write_formula` | first 100 words: r = (easy + 3·hard)/sentences of their chunks; (r − 2)/2 when r ≤ 20, else r/2 |
//! | `gunning_fog` | 0.4·(W/S + 100·H3/W) |
//! | `text_standard` | most common of the rounded grades (floor, ceil, half-even round of FK, SMOG, CLI, ARI, DC, Linsear, Fog; FRE's band) |
//! | `spache_readability` | 0.141·W/S + 0.086·(100·H2/W) + 0.839 |
//! | `mcalpine_eflaw` | (W + MW)/S |
//! | `reading_time` | 14.69·C/1000 (seconds) |
//! | `lix` | W/S + 100·LW/W |
//! | `rix` | LW/S |
//!
//! Linsear Write depends on the order of the items (its first 100 words);
//! the state keeps the first items by position key until they hold 100
//! words. An empty corpus leaves every column undefined; a corpus without
//! words leaves all but `difficult_words` and `reading_time` undefined.

use std::collections::BTreeMap;
use std::sync::OnceLock;

use rustc_hash::FxHashSet;

use super::extended::{Column, Val};
use super::readability::{Counts, WordSink};
use super::Context;
use crate::doc::Doc;
use crate::text::syllables::Syllables;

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

/// Words Linsear Write reads from the start of the text.
const LINSEAR_WORDS: u32 = 100;

/// textstat's Dale–Chall easy words (one per line, stripped).
const EASY_WORDS: &str = include_str!("../../models/dale_chall_easy_words.txt");

/// The easy-word set, built on first use.
fn easy_words() -> &'static FxHashSet<&'static str> {
    static SET: OnceLock<FxHashSet<&'static str>> = OnceLock::new();
    SET.get_or_init(|| EASY_WORDS.lines().map(str::trim).collect())
}

/// Additive counts besides words, sentences and syllables.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Tally {
    /// Whitespace chunks (`text.split()`).
    chunks: u64,
    /// Characters that are not whitespace.
    chars: u64,
    /// `\w` characters.
    letters: u64,
    /// Words of at least 3 syllables.
    poly: u64,
    /// Words of more than 6 characters, apostrophes removed.
    long: u64,
    /// Words of at most 3 characters, apostrophes removed.
    mini: u64,
    /// Words not on the easy list.
    not_easy: u64,
    /// Words not on the easy list with at least 2 syllables.
    hard2: u64,
    /// Words not on the easy list with at least 3 syllables.
    hard3: u64,
}

impl Tally {
    fn merge(&mut self, o: &Tally) {
        self.add_times(o, 1);
    }

    /// Add `k` copies of `o`.
    fn add_times(&mut self, o: &Tally, k: u64) {
        self.chunks += o.chunks * k;
        self.chars += o.chars * k;
        self.letters += o.letters * k;
        self.poly += o.poly * k;
        self.long += o.long * k;
        self.mini += o.mini * k;
        self.not_easy += o.not_easy * k;
        self.hard2 += o.hard2 * k;
        self.hard3 += o.hard3 * k;
    }
}

/// One item's additive counts (its words, sentences, syllables and
/// `Tally`), for the group's values on resampled items (`compare`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ItemCounts {
    counts: Counts,
    tally: Tally,
}

/// The columns that are functions of additive per-item counts only, so
/// that their value on a multiset of items is the formula on the summed
/// counts (`compare` resamples them for an interval). The others stay
/// point values: `difficult_words` counts distinct words (a resample drawn
/// with replacement can only lose them, as with `types`), Linsear Write
/// reads the first 100 words of the text in its order, `text_standard` is
/// the mode of rounded grades (Linsear's among them), and `reading_time`
/// is a total that grows with the corpus.
pub const BOOTSTRAPPED: &[&str] = &[
    "flesch_reading_ease",
    "smog_index",
    "coleman_liau_index",
    "automated_readability_index",
    "dale_chall_readability_score",
    "gunning_fog",
    "spache_readability",
    "mcalpine_eflaw",
    "lix",
    "rix",
];

/// The [`BOOTSTRAPPED`] columns of the multiset where item i appears
/// `w[i]` times (undefined where the multiset has no words).
pub fn resampled(items: &[ItemCounts], w: &[u32]) -> Vec<Column> {
    let (mut c, mut t) = (Counts::default(), Tally::default());
    for (it, &k) in items.iter().zip(w) {
        if k > 0 {
            let k = k as u64;
            c.pieces += it.counts.pieces * k;
            c.short_pieces += it.counts.short_pieces * k;
            c.words += it.counts.words * k;
            c.syllables += it.counts.syllables * k;
            t.add_times(&it.tally, k);
        }
    }
    if c.words == 0 {
        return BOOTSTRAPPED
            .iter()
            .map(|n| Column::new(n, Val::Undefined("no words".into())))
            .collect();
    }
    let f = Formulas::new(&c, &t, 0.0);
    let values = [
        f.flesch_reading_ease(),
        f.smog(),
        f.coleman_liau(),
        f.ari(),
        f.dale_chall(),
        f.gunning_fog(),
        f.spache(),
        f.mcalpine_eflaw(),
        f.lix(),
        f.rix(),
    ];
    BOOTSTRAPPED
        .iter()
        .zip(values)
        .map(|(n, v)| Column::new(n, Val::float(v)))
        .collect()
}

/// The scan's sink: tallies each chunk and word.
struct Sink<'a> {
    tally: &'a mut Tally,
    difficult: &'a mut FxHashSet<String>,
    easy: &'static FxHashSet<&'static str>,
    lower: String,
    words: u32,
}

impl WordSink for Sink<'_> {
    const TEXT: bool = true;

    fn chunk(&mut self, chunk: &str) {
        self.tally.chunks += 1;
        self.tally.chars += if chunk.is_ascii() {
            chunk.len()
        } else {
            chunk.chars().count()
        } as u64;
    }

    fn word(&mut self, word: &str, syllables: u32) {
        let t = &mut *self.tally;
        self.words += 1;
        let letters = if word.is_ascii() {
            word.bytes().filter(|&b| b != b'\'').count()
        } else {
            word.chars().filter(|&c| c != '\'').count()
        } as u64;
        t.letters += letters;
        t.long += (letters > 6) as u64;
        t.mini += (letters <= 3) as u64;
        t.poly += (syllables >= 3) as u64;
        self.lower.clear();
        if word.is_ascii() {
            self.lower
                .extend(word.bytes().map(|b| b.to_ascii_lowercase() as char));
        } else {
            self.lower.extend(word.chars().flat_map(char::to_lowercase));
        }
        if !self.easy.contains(self.lower.as_str()) {
            t.not_easy += 1;
            if syllables >= 2 {
                t.hard2 += 1;
                if !self.difficult.contains(word) {
                    self.difficult.insert(word.to_owned());
                }
            }
            t.hard3 += (syllables >= 3) as u64;
        }
    }
}

/// Linsear Write's view of the first words: easy and hard words among the
/// first 100, and the chunks up to the last of them.
#[derive(Default)]
struct Linsear {
    chunks: usize,
    taken: u32,
    easy: u32,
    hard: u32,
    /// Chunks up to and including the one of the last word taken.
    upto: usize,
}

impl WordSink for Linsear {
    const TEXT: bool = false;

    fn chunk(&mut self, _: &str) {
        self.chunks += 1;
    }

    fn word(&mut self, _: &str, syllables: u32) {
        if self.taken < LINSEAR_WORDS {
            self.taken += 1;
            if syllables >= 3 {
                self.hard += 1;
            } else if syllables > 0 {
                self.easy += 1;
            }
            self.upto = self.chunks;
        }
    }
}

/// What the group keeps of a corpus (mergeable; order-dependent parts
/// are kept per item position key).
#[derive(Debug, Clone, Default)]
pub struct State {
    items: u64,
    counts: Counts,
    tally: Tally,
    /// Distinct difficult words (case kept).
    difficult: FxHashSet<String>,
    /// The first items with words, by position key, until they hold 100 words.
    prefix: BTreeMap<u64, (String, u32)>,
    /// Whether `prefix` holds 100 words already.
    prefix_full: bool,
}

impl State {
    /// Add one document, at position `key` (keys sort in corpus order).
    pub fn add(&mut self, key: u64, doc: &Doc, cx: &Context) {
        self.add_item(key, doc, cx);
    }

    /// [`State::add`], also returning the document's own additive counts.
    pub fn add_item(&mut self, key: u64, doc: &Doc, cx: &Context) -> ItemCounts {
        self.items += 1;
        let mut item = ItemCounts::default();
        let mut sink = Sink {
            tally: &mut item.tally,
            difficult: &mut self.difficult,
            easy: easy_words(),
            lower: String::new(),
            words: 0,
        };
        item.counts.add_words(doc, cx.syllables, &mut sink);
        let words = sink.words;
        let text = doc.text.as_str();
        if !text.ends_with(['.', '!', '?']) {
            // the `.` the join appends (a chunk of its own in an empty item)
            item.tally.chars += 1;
            item.tally.chunks += text.is_empty() as u64;
        }
        self.counts.merge(&item.counts);
        self.tally.merge(&item.tally);
        let beyond = self.prefix_full
            && self
                .prefix
                .last_key_value()
                .is_some_and(|(&last, _)| key > last);
        if words > 0 && !beyond {
            self.prefix.insert(key, (text.to_owned(), words));
            self.prune();
        }
        item
    }

    /// Drop the items after the one that completes the first 100 words.
    fn prune(&mut self) {
        let mut total = 0;
        let mut cut = None;
        for (&k, &(_, w)) in &self.prefix {
            total += w;
            if total >= LINSEAR_WORDS {
                cut = Some(k);
                break;
            }
        }
        if let Some(k) = cut {
            self.prefix.split_off(&(k + 1));
            self.prefix_full = true;
        }
    }

    /// Merge another state into this one.
    pub fn merge(&mut self, other: State) {
        self.items += other.items;
        self.counts.merge(&other.counts);
        self.tally.merge(&other.tally);
        if self.difficult.len() < other.difficult.len() {
            let mine = std::mem::replace(&mut self.difficult, other.difficult);
            self.difficult.extend(mine);
        } else {
            self.difficult.extend(other.difficult);
        }
        self.prefix.extend(other.prefix);
        self.prune();
    }

    /// Linsear Write on the first 100 words (textstat's `strict_upper`).
    fn linsear(&self, syl: &Syllables) -> f64 {
        let mut text = String::new();
        for (t, _) in self.prefix.values() {
            if !text.is_empty() {
                text.push('\n');
            }
            text.push_str(t);
            if !t.ends_with(['.', '!', '?']) {
                text.push('.');
            }
        }
        let doc = Doc::new(text);
        let mut lw = Linsear::default();
        Counts::default().add_words(&doc, syl, &mut lw);
        if lw.upto == 0 {
            return 0.0;
        }
        let end = doc.chunks[lw.upto - 1].end as usize;
        let mut head = Counts::default();
        head.add(&Doc::new(&doc.text[..end]), syl);
        let mut r = (lw.easy as f64 + 3.0 * lw.hard as f64) / head.sentences() as f64;
        if r <= 20.0 {
            r -= 2.0;
        }
        r / 2.0
    }

    /// The finished columns.
    pub fn columns(&self, cx: &Context) -> Vec<Column> {
        if self.items == 0 {
            return COLUMNS
                .iter()
                .map(|n| Column::new(n, Val::Undefined("empty corpus".into())))
                .collect();
        }
        let t = &self.tally;
        let reading_time = Val::float(14.69 * t.chars as f64 / 1000.0);
        let difficult = Val::Int(self.difficult.len() as u64);
        if self.counts.words == 0 {
            return COLUMNS
                .iter()
                .map(|&n| {
                    let v = match n {
                        "difficult_words" => difficult.clone(),
                        "reading_time" => reading_time.clone(),
                        _ => Val::Undefined("no words".into()),
                    };
                    Column::new(n, v)
                })
                .collect();
        }
        let f = Formulas::new(&self.counts, t, self.linsear(cx.syllables));
        let values = [
            Val::float(f.flesch_reading_ease()),
            Val::float(f.smog()),
            Val::float(f.coleman_liau()),
            Val::float(f.ari()),
            Val::float(f.dale_chall()),
            difficult,
            Val::float(f.linsear),
            Val::float(f.gunning_fog()),
            Val::float(f.text_standard()),
            Val::float(f.spache()),
            Val::float(f.mcalpine_eflaw()),
            reading_time,
            Val::float(f.lix()),
            Val::float(f.rix()),
        ];
        COLUMNS
            .iter()
            .zip(values)
            .map(|(n, v)| Column::new(n, v))
            .collect()
    }
}

/// textstat's formulas over finished counts (words ≥ 1, sentences ≥ 1).
struct Formulas {
    w: f64,
    s: f64,
    y: f64,
    t: Tally,
    kincaid: f64,
    linsear: f64,
}

/// `100 * a / b` as Python computes it for integers.
fn pct(a: u64, b: f64) -> f64 {
    (100 * a) as f64 / b
}

impl Formulas {
    fn new(c: &Counts, t: &Tally, linsear: f64) -> Formulas {
        Formulas {
            w: c.words as f64,
            s: c.sentences() as f64,
            y: c.syllables as f64,
            t: *t,
            kincaid: c.kincaid(),
            linsear,
        }
    }

    fn wps(&self) -> f64 {
        self.w / self.s
    }

    fn flesch_reading_ease(&self) -> f64 {
        let (wps, spw) = (self.wps(), self.y / self.w);
        if wps == 0.0 || spw == 0.0 {
            return 0.0;
        }
        206.835 - 1.015 * wps - 84.6 * spw
    }

    fn smog(&self) -> f64 {
        1.043 * (30.0 * (self.t.poly as f64 / self.s)).powf(0.5) + 3.1291
    }

    fn coleman_liau(&self) -> f64 {
        let letters = self.t.letters as f64 / self.w * 100.0;
        let sentences = self.s / self.w * 100.0;
        if letters == 0.0 || sentences == 0.0 {
            return 0.0;
        }
        0.058 * letters - 0.296 * sentences - 15.8
    }

    fn ari(&self) -> f64 {
        let a = if self.t.chunks == 0 {
            0.0
        } else {
            self.t.chars as f64 / self.t.chunks as f64
        };
        let b = self.wps();
        if a == 0.0 || b == 0.0 {
            return 0.0;
        }
        4.71 * a + 0.5 * b - 21.43
    }

    fn dale_chall(&self) -> f64 {
        let per = pct(self.t.not_easy, self.w);
        let mut score = 0.1579 * per + 0.0496 * self.wps();
        if per > 5.0 {
            score += 3.6365;
        }
        score
    }

    fn gunning_fog(&self) -> f64 {
        0.4 * (self.wps() + pct(self.t.hard3, self.w))
    }

    fn spache(&self) -> f64 {
        0.141 * self.wps() + 0.086 * pct(self.t.hard2, self.w) + 0.839
    }

    fn mcalpine_eflaw(&self) -> f64 {
        (self.w + self.t.mini as f64) / self.s
    }

    fn lix(&self) -> f64 {
        self.wps() + pct(self.t.long, self.w)
    }

    fn rix(&self) -> f64 {
        self.t.long as f64 / self.s
    }

    /// textstat's consensus grade: the most common of the rounded grades
    /// (the first one listed among equals, as `Counter.most_common`).
    fn text_standard(&self) -> f64 {
        let mut grades: Vec<i64> = Vec::with_capacity(22);
        let three = |g: &mut Vec<i64>, x: f64| {
            g.extend([
                x.floor() as i64,
                x.ceil() as i64,
                x.round_ties_even() as i64,
            ]);
        };
        three(&mut grades, self.kincaid);
        let fre = self.flesch_reading_ease();
        match fre {
            x if (90.0..100.0).contains(&x) => grades.push(5),
            x if (80.0..90.0).contains(&x) => grades.push(6),
            x if (70.0..80.0).contains(&x) => grades.push(7),
            x if (60.0..70.0).contains(&x) => grades.extend([8, 9]),
            x if (50.0..60.0).contains(&x) => grades.push(10),
            x if (40.0..50.0).contains(&x) => grades.push(11),
            x if (30.0..40.0).contains(&x) => grades.push(12),
            _ => grades.push(13),
        }
        for x in [
            self.smog(),
            self.coleman_liau(),
            self.ari(),
            self.dale_chall(),
            self.linsear,
            self.gunning_fog(),
        ] {
            three(&mut grades, x);
        }
        let mut tally: Vec<(i64, usize)> = Vec::new();
        for g in grades {
            match tally.iter_mut().find(|(v, _)| *v == g) {
                Some((_, n)) => *n += 1,
                None => tally.push((g, 1)),
            }
        }
        let mut best = tally[0];
        for &(g, n) in &tally[1..] {
            if n > best.1 {
                best = (g, n);
            }
        }
        best.0 as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::Groups;

    /// A context with no pipeline (the group needs none).
    fn cx() -> Context<'static> {
        Context {
            groups: Groups::default(),
            syllables: Syllables::global(),
            pipeline: None,
            tree_style: Default::default(),
            entropy_base: Default::default(),
            entropy_norm: Default::default(),
            vocabulary: false,
            extended: Default::default(),
        }
    }

    fn columns(items: &[&str], order: &[usize]) -> Vec<Column> {
        let cx = cx();
        // two states fed in the given order, merged
        let (mut a, mut b) = (State::default(), State::default());
        for (n, &i) in order.iter().enumerate() {
            let s = if n % 2 == 0 { &mut a } else { &mut b };
            s.add(i as u64, &Doc::new(items[i]), &cx);
        }
        b.merge(a);
        b.columns(&cx)
    }

    fn get(cols: &[Column], name: &str) -> Val {
        cols.iter().find(|c| c.name == name).unwrap().value.clone()
    }

    #[test]
    fn matches_textstat_on_small_texts() {
        // textstat 0.7.13 (en_US, no rounding) on "\n".join of the items
        // with a '.' appended where missing
        let items = [
            "The quick brown fox jumps over the lazy dog",
            "Dr. Smith's well-known café opened at 3.5 p.m.! Wasn't it extraordinary?",
            "Pick up the red block, then put it down near the helicopter",
        ];
        let cols = columns(&items, &[0, 1, 2]);
        let want = [
            ("flesch_reading_ease", 77.1025),
            ("smog_index", 7.168621630094336),
            ("coleman_liau_index", 4.96875),
            ("automated_readability_index", 4.2065625),
            ("dale_chall_readability_score", 8.967675),
            ("linsear_write_formula", 3.5),
            ("gunning_fog", 5.7),
            ("text_standard", 4.0),
            ("spache_readability", 3.31075),
            ("mcalpine_eflaw", 11.75),
            ("reading_time", 2.15943),
            ("lix", 17.375),
            ("rix", 0.75),
        ];
        for (name, v) in want {
            let got = get(&cols, name).as_f64().unwrap();
            assert!((got - v).abs() < 1e-9, "{name}: {got} vs textstat {v}");
        }
        assert_eq!(get(&cols, "difficult_words"), Val::Int(5));
    }

    #[test]
    fn order_and_threads_do_not_change_values() {
        let items: Vec<String> = (0..60)
            .map(|i| format!("Item {i} moves the extraordinary block. Then it waits"))
            .collect();
        let refs: Vec<&str> = items.iter().map(String::as_str).collect();
        let fwd: Vec<usize> = (0..60).collect();
        let rev: Vec<usize> = (0..60).rev().collect();
        let cols = columns(&refs, &fwd);
        assert_eq!(cols, columns(&refs, &rev));
        // textstat: Linsear Write on the first 100 words only
        let lw = get(&cols, "linsear_write_formula").as_f64().unwrap();
        assert!((lw - 1.772727272727273).abs() < 1e-12, "{lw}");
        assert_eq!(get(&cols, "text_standard"), Val::Float(6.0));
    }

    #[test]
    fn resampled_columns_are_the_formulas_of_the_multiset() {
        let items = [
            "The quick brown fox jumps over the lazy dog",
            "Dr. Smith's well-known café opened at 3.5 p.m.! Wasn't it extraordinary?",
            "Pick up the red block, then put it down near the helicopter",
            "-- ...",
        ];
        let cx = cx();
        let mut s = State::default();
        let each: Vec<ItemCounts> = items
            .iter()
            .enumerate()
            .map(|(i, t)| s.add_item(i as u64, &Doc::new(*t), &cx))
            .collect();
        for w in [[1, 1, 1, 1], [2, 0, 1, 3], [0, 3, 0, 1], [0, 0, 1, 0]] {
            let order: Vec<usize> = (0..4)
                .flat_map(|i| std::iter::repeat_n(i, w[i] as usize))
                .collect();
            let want = columns(&items, &order);
            let got = resampled(&each, &w);
            assert_eq!(got.len(), BOOTSTRAPPED.len());
            for c in &got {
                assert_eq!(c.value, get(&want, c.name), "{} {w:?}", c.name);
            }
        }
        // no words in the multiset: undefined
        let none = resampled(&each, &[0, 0, 0, 2]);
        assert!(none.iter().all(|c| c.value.as_f64().is_none()));
    }

    #[test]
    fn undefined_without_items_or_words() {
        let cols = columns(&[], &[]);
        assert!(cols.iter().all(|c| c.value.as_f64().is_none()));
        assert_eq!(cols.len(), COLUMNS.len());
        let cols = columns(&["-- ..."], &[0]);
        assert_eq!(get(&cols, "difficult_words"), Val::Int(0));
        assert!(get(&cols, "reading_time").as_f64().unwrap() > 0.0);
        assert_eq!(get(&cols, "lix"), Val::Undefined("no words".into()));
    }

    #[test]
    fn easy_list_is_textstats() {
        let e = easy_words();
        assert_eq!(e.len(), 2941);
        assert!(e.contains("because") && e.contains("you've"));
        assert!(!e.contains("extraordinary"));
    }
}
