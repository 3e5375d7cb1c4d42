//! Lexical diversity as lexicalrichness 0.5.1 computes it on the items
//! joined by newlines, plus the size-fair `types_at_n` (rarefaction).
//!
//! Tokens are lexicalrichness's default `preprocess` + `tokenize`
//! ([`tokenize`]): Python `str.lower()`, every ASCII digit deleted, `-`,
//! `–` (U+2013) and `—` (U+2014) deleted (`pick-up` → `pickup`), each of
//! the 32 ASCII punctuation characters replaced by a space (`don't` →
//! `don`, `t`), then Python's `str.split()` (Unicode whitespace plus the
//! separators U+001C–U+001F). None of these steps crosses the newline that
//! joins two items, so the tokens of the joined text are the items' tokens
//! one after the other.
//!
//! With W tokens and T distinct tokens (natural logs, as the package's
//! `math.log`): `ttr` = T/W, `rttr` = T/√W, `cttr` = T/√(2W), `herdan` =
//! ln T / ln W, `summer` = ln ln T / ln ln W, `dugast` = (ln W)² / (ln W −
//! ln T), `maas` = (ln W − ln T) / (ln W)²; `msttr` = mean TTR of the
//! consecutive 100-token segments, the last segment dropped even when
//! full; `mattr` = mean TTR of the W − 99 windows of 100 tokens; `mtld` =
//! mean of the forward and backward passes, a factor ending when the
//! running TTR falls to 0.72 or below, the remainder counting (1 − TTR) /
//! (1 − 0.72), MTLD = W / factors; `hdd` = Σ over types of P(a type is in
//! a draw of 42 tokens without replacement) / 42; `types_at_n` = the
//! expected number of types in N tokens drawn without replacement
//! ([`types_at_n`], N = `--types-at`, default 1,000).
//!
//! A measure the package raises on (no tokens, fewer tokens than the
//! window or the draws, W = T for Dugast, a logarithm of 0) is undefined
//! with the reason. Tokens are kept per item position key as 128-bit XXH3
//! keys of their text (as [`super::types`] keeps types), so the order
//! measures see the corpus order whatever thread read an item; resampled
//! corpora ([`Prepared::columns`]) reuse the interned ids.

use xxhash_rust::xxh3::xxh3_128;

use super::extended::{Column, Val};
use super::types::types_at_n;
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

/// The columns lexicalrichness computes (all but `types_at_n`).
pub const PEER_COLUMNS: &[&str] = COLUMNS.split_last().expect("columns").1;

/// Segment of `msttr`.
pub const MSTTR_SEGMENT: usize = 100;
/// Window of `mattr`.
pub const MATTR_WINDOW: usize = 100;
/// Factor threshold of `mtld`.
pub const MTLD_THRESHOLD: f64 = 0.72;
/// Draws of `hdd`.
pub const HDD_DRAWS: u64 = 42;

/// Whether `c` separates tokens for Python's `str.split()`:
/// `str.isspace`, which is Unicode White_Space plus U+001C–U+001F.
fn py_space(c: char) -> bool {
    c.is_whitespace() || ('\u{1c}'..='\u{1f}').contains(&c)
}

/// lexicalrichness's default tokens of `text` (see the module notes),
/// handed to `each` in order.
pub fn tokenize(text: &str, mut each: impl FnMut(&str)) {
    let mut buf = String::new();
    let mut flush = |buf: &mut String| {
        if !buf.is_empty() {
            each(buf);
            buf.clear();
        }
    };
    if text.is_ascii() {
        for b in text.bytes() {
            match b {
                b'0'..=b'9' | b'-' => {}
                b if b.is_ascii_punctuation()
                    || matches!(b, b'\t'..=b'\r' | 0x1c..=0x1f | b' ') =>
                {
                    flush(&mut buf)
                }
                b => buf.push(b.to_ascii_lowercase() as char),
            }
        }
    } else {
        // whole-text lowercasing: Σ's final form depends on its neighbours
        for c in text.to_lowercase().chars() {
            match c {
                '0'..='9' | '-' | '\u{2013}' | '\u{2014}' => {}
                c if c.is_ascii_punctuation() || py_space(c) => flush(&mut buf),
                c => buf.push(c),
            }
        }
    }
    flush(&mut buf);
}

/// What the group keeps of a corpus: every item's token keys, with the
/// item's position key (items arrive and merge in any order).
#[derive(Debug, Clone, Default)]
pub struct State {
    /// Token keys of the items, item after item in the order added.
    tokens: Vec<u128>,
    /// (position key, start in `tokens`, token count) per item.
    items: Vec<(u64, usize, usize)>,
}

impl State {
    /// Add one document, at position `key` (keys sort in corpus order).
    pub fn add(&mut self, key: u64, doc: &Doc, _cx: &Context) {
        let start = self.tokens.len();
        tokenize(&doc.text, |t| self.tokens.push(xxh3_128(t.as_bytes())));
        self.items.push((key, start, self.tokens.len() - start));
    }

    /// Merge another state into this one.
    pub fn merge(&mut self, mut other: State) {
        if self.tokens.len() < other.tokens.len() {
            std::mem::swap(self, &mut other);
        }
        let off = self.tokens.len();
        self.tokens.extend_from_slice(&other.tokens);
        self.items
            .extend(other.items.into_iter().map(|(k, s, n)| (k, s + off, n)));
    }

    /// Items held.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether no item is held.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Tokens held (lexicalrichness tokens, all items).
    pub fn tokens(&self) -> usize {
        self.tokens.len()
    }

    /// `types_at_n` at `n` tokens alone (the report's common sample size).
    pub fn types_at(&self, n: u64) -> Val {
        let mut counts: rustc_hash::FxHashMap<u128, u64> = Default::default();
        for k in &self.tokens {
            *counts.entry(*k).or_default() += 1;
        }
        let mut counts: Vec<u64> = counts.into_values().collect();
        // the sum's order fixed, so the value is the same on every run
        counts.sort_unstable();
        rarefied(counts, self.tokens.len(), n)
    }

    /// The tokens as dense ids, item by item in corpus order.
    pub fn prepare(&self) -> Prepared {
        let mut order: Vec<&(u64, usize, usize)> = self.items.iter().collect();
        order.sort_unstable_by_key(|it| it.0);
        let mut index: rustc_hash::FxHashMap<u128, u32> = Default::default();
        let mut ids = Vec::with_capacity(self.tokens.len());
        let mut ends = Vec::with_capacity(order.len());
        for &&(_, start, n) in &order {
            for k in &self.tokens[start..start + n] {
                let next = index.len() as u32;
                ids.push(*index.entry(*k).or_insert(next));
            }
            ends.push(ids.len());
        }
        Prepared {
            ids,
            ends,
            vocabulary: index.len(),
        }
    }

    /// The finished columns.
    pub fn columns(&self, cx: &Context) -> Vec<Column> {
        self.prepare().columns(None, cx.extended.types_at)
    }
}

/// A corpus's tokens as dense type ids in corpus order, item by item: the
/// group's columns of the corpus or of any multiset of its items.
#[derive(Debug, Clone, Default)]
pub struct Prepared {
    ids: Vec<u32>,
    /// End of item i's ids in `ids`.
    ends: Vec<usize>,
    vocabulary: usize,
}

impl Prepared {
    /// Items held.
    pub fn len(&self) -> usize {
        self.ends.len()
    }

    /// Whether no item is held.
    pub fn is_empty(&self) -> bool {
        self.ends.is_empty()
    }

    fn item(&self, i: usize) -> &[u32] {
        let start = if i == 0 { 0 } else { self.ends[i - 1] };
        &self.ids[start..self.ends[i]]
    }

    /// The columns of the corpus (`w` = `None`) or of the multiset where
    /// item i appears `w[i]` times, its copies in place (item order kept),
    /// with `types_at_n` at `types_at` tokens.
    pub fn columns(&self, w: Option<&[u32]>, types_at: u64) -> Vec<Column> {
        let joined;
        let ids: &[u32] = match w {
            None => &self.ids,
            Some(w) => {
                let mut v = Vec::with_capacity(self.ids.len());
                for (i, &k) in w.iter().enumerate().take(self.len()) {
                    for _ in 0..k {
                        v.extend_from_slice(self.item(i));
                    }
                }
                joined = v;
                &joined
            }
        };
        measures(ids, self.vocabulary, types_at)
    }
}

/// TTR of a run of ids, counting with `seen` (all zero, left all zero).
fn run_ttr(run: &[u32], seen: &mut [u32]) -> f64 {
    let mut distinct = 0usize;
    for &t in run {
        let s = &mut seen[t as usize];
        distinct += usize::from(*s == 0);
        *s += 1;
    }
    for &t in run {
        seen[t as usize] = 0;
    }
    distinct as f64 / run.len() as f64
}

/// One pass of MTLD over `ids` (forward, or backward with `rev`), as
/// lexicalrichness's `sub_mtld`; `stamp` is a scratch array of the
/// vocabulary's size, all zero.
fn mtld_pass(ids: &[u32], rev: bool, terms: usize, stamp: &mut [u32]) -> f64 {
    let words = ids.len();
    let mut generation = 1u32;
    let (mut distinct, mut counter) = (0usize, 0usize);
    let mut factors = 0.0f64;
    let mut ttr = 0.0f64;
    let mut step = |t: u32| {
        counter += 1;
        let s = &mut stamp[t as usize];
        if *s != generation {
            *s = generation;
            distinct += 1;
        }
        ttr = distinct as f64 / counter as f64;
        if ttr <= MTLD_THRESHOLD {
            counter = 0;
            distinct = 0;
            generation += 1;
            factors += 1.0;
        }
    };
    if rev {
        ids.iter().rev().for_each(|&t| step(t));
    } else {
        ids.iter().for_each(|&t| step(t));
    }
    if counter > 0 {
        factors += (1.0 - ttr) / (1.0 - MTLD_THRESHOLD);
    }
    if factors == 0.0 {
        let all = terms as f64 / words as f64;
        factors += if all == 1.0 {
            1.0
        } else {
            (1.0 - all) / (1.0 - MTLD_THRESHOLD)
        };
    }
    stamp.iter_mut().for_each(|s| *s = 0);
    words as f64 / factors
}

/// `types_at_n` of a corpus of `words` tokens whose types have the token
/// counts `counts`: undefined below `n` tokens.
fn rarefied(counts: impl IntoIterator<Item = u64>, words: usize, n: u64) -> Val {
    if (words as u64) < n {
        Val::Undefined(format!(
            "{words} tokens, fewer than the types_at_n sample of {n}"
        ))
    } else {
        Val::float(types_at_n(counts, n))
    }
}

/// Every column of the token sequence `ids` (ids below `vocabulary`).
fn measures(ids: &[u32], vocabulary: usize, types_at: u64) -> Vec<Column> {
    let mut counts = vec![0u64; vocabulary];
    for &t in ids {
        counts[t as usize] += 1;
    }
    let words = ids.len();
    let terms = counts.iter().filter(|&&c| c > 0).count();
    let (w, t) = (words as f64, terms as f64);
    let undefined = |why: String| Val::Undefined(why);
    let none = || undefined("no tokens".into());
    let when = |ok: bool, v: f64, why: &str| {
        if ok {
            Val::float(v)
        } else {
            undefined(format!("{why} ({words} tokens, {terms} types)"))
        }
    };
    if words == 0 {
        return COLUMNS.iter().map(|n| Column::new(n, none())).collect();
    }
    let (lw, lt) = (w.ln(), t.ln());
    let mut scratch = vec![0u32; vocabulary];
    let msttr = if MSTTR_SEGMENT >= words {
        undefined(format!(
            "{words} tokens, not more than the msttr segment of {MSTTR_SEGMENT}"
        ))
    } else {
        let mut sum = 0.0;
        let mut n = 0usize;
        // the last segment is dropped, full or not
        let segments = words.div_ceil(MSTTR_SEGMENT) - 1;
        for seg in ids.chunks(MSTTR_SEGMENT).take(segments) {
            sum += run_ttr(seg, &mut scratch);
            n += 1;
        }
        Val::float(sum / n as f64)
    };
    let mattr = if MATTR_WINDOW > words {
        undefined(format!(
            "{words} tokens, fewer than the mattr window of {MATTR_WINDOW}"
        ))
    } else {
        let mut distinct = 0usize;
        for &t in &ids[..MATTR_WINDOW] {
            distinct += usize::from(scratch[t as usize] == 0);
            scratch[t as usize] += 1;
        }
        let mut sum = distinct as f64 / MATTR_WINDOW as f64;
        for i in MATTR_WINDOW..words {
            let (out, inn) = (ids[i - MATTR_WINDOW] as usize, ids[i] as usize);
            scratch[out] -= 1;
            distinct -= usize::from(scratch[out] == 0);
            distinct += usize::from(scratch[inn] == 0);
            scratch[inn] += 1;
            sum += distinct as f64 / MATTR_WINDOW as f64;
        }
        scratch.iter_mut().for_each(|s| *s = 0);
        Val::float(sum / (words - MATTR_WINDOW + 1) as f64)
    };
    let fwd = mtld_pass(ids, false, terms, &mut scratch);
    let back = mtld_pass(ids, true, terms, &mut scratch);
    let present = || counts.iter().copied().filter(|&c| c > 0);
    let hdd = if (words as u64) < HDD_DRAWS {
        undefined(format!(
            "{words} tokens, fewer than the hdd draws of {HDD_DRAWS}"
        ))
    } else {
        Val::float(types_at_n(present(), HDD_DRAWS) / HDD_DRAWS as f64)
    };
    let rarefied = rarefied(present(), words, types_at);
    let values = [
        Val::float(t / w),
        Val::float(t / w.sqrt()),
        Val::float(t / (2.0 * w).sqrt()),
        when(words > 1, lt / lw, "log of 1 token is 0"),
        when(
            terms > 1 && words > 1,
            lt.ln() / lw.ln(),
            "log of log of 1 is undefined",
        ),
        when(
            words != terms,
            lw * lw / (lw - lt),
            "as many types as tokens",
        ),
        when(words > 1, (lw - lt) / (lw * lw), "log of 1 token is 0"),
        msttr,
        mattr,
        Val::float((fwd + back) / 2.0),
        hdd,
        rarefied,
    ];
    COLUMNS
        .iter()
        .zip(values)
        .map(|(n, v)| Column::new(n, v))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toks(s: &str) -> Vec<String> {
        let mut v = Vec::new();
        tokenize(s, |t| v.push(t.to_string()));
        v
    }

    fn cols(text: &[&str], types_at: u64) -> Vec<Column> {
        let mut st = State::default();
        // keys out of order, merged from two states
        let mut other = State::default();
        for (i, t) in text.iter().enumerate().rev() {
            let target = if i % 2 == 0 { &mut st } else { &mut other };
            let start = target.tokens.len();
            tokenize(t, |x| target.tokens.push(xxh3_128(x.as_bytes())));
            let n = target.tokens.len() - start;
            target.items.push((i as u64, start, n));
        }
        st.merge(other);
        st.prepare().columns(None, types_at)
    }

    fn get(c: &[Column], name: &str) -> Val {
        c.iter().find(|c| c.name == name).unwrap().value.clone()
    }

    #[test]
    fn tokenizer_is_lexicalrichness() {
        assert_eq!(
            toks("Pick-up the 3 Red blocks!"),
            ["pickup", "the", "red", "blocks"]
        );
        assert_eq!(toks("don't stop—now  x2y"), ["don", "t", "stopnow", "xy"]);
        assert_eq!(
            toks("Café “Quoted” ΟΔΟΣ\u{1c}b"),
            ["café", "“quoted”", "οδος", "b"]
        );
        assert_eq!(toks("a_b\u{a0}c"), ["a", "b", "c"]);
        assert!(toks("123 -- ...").is_empty());
    }

    #[test]
    fn small_text_by_hand() {
        // a b a c | b a: 6 tokens, 3 types, counts a 3, b 2, c 1
        let c = cols(&["a b a c", "b a"], 5);
        let f = |n: &str| get(&c, n).as_f64().unwrap();
        assert_eq!(f("ttr"), 0.5);
        assert!((f("rttr") - 3.0 / 6f64.sqrt()).abs() < 1e-15);
        assert!((f("herdan") - 3f64.ln() / 6f64.ln()).abs() < 1e-15);
        assert!((f("maas") - (6f64.ln() - 3f64.ln()) / 6f64.ln().powi(2)).abs() < 1e-15);
        // MTLD forward: a(1) b(1) a(.667 ≤ .72: factor) | c(1) b(1) a(1): partial 0
        // → 1 factor, 6/1; backward: a b a(factor) | c a b: 6/1
        assert_eq!(f("mtld"), 6.0);
        // too short for the windows and the draws
        for n in ["msttr", "mattr", "hdd"] {
            assert!(matches!(get(&c, n), Val::Undefined(_)), "{n}");
        }
        // rarefaction: 5 of 6 tokens, c missed with probability 1/6, b never
        assert!((f("types_at_n") - (3.0 - 1.0 / 6.0)).abs() < 1e-12);
        assert!(matches!(
            get(&cols(&["a b"], 5), "types_at_n"),
            Val::Undefined(_)
        ));
    }

    #[test]
    fn windows_and_undefined() {
        // 250 tokens cycling over 50 types: every window of 100 holds 50
        let words: Vec<String> = (0..250u8)
            .map(|i| {
                let t = i % 50;
                format!("{}{}", (b'a' + t / 26) as char, (b'a' + t % 26) as char)
            })
            .collect();
        let joined = words.join(" ");
        let c = cols(&[&joined], 1000);
        let f = |n: &str| get(&c, n).as_f64().unwrap();
        assert_eq!(f("mattr"), 0.5);
        // segments 100, 100, 50: the last dropped
        assert_eq!(f("msttr"), 0.5);
        assert!(f("hdd") > 0.0 && f("hdd") < 1.0);
        assert!(matches!(get(&c, "types_at_n"), Val::Undefined(_)));
        // one token: herdan, summer, dugast, maas undefined, never NaN
        let one = cols(&["x"], 1);
        for n in ["herdan", "summer", "dugast", "maas"] {
            assert!(matches!(get(&one, n), Val::Undefined(_)), "{n}");
        }
        assert_eq!(get(&one, "ttr"), Val::Float(1.0));
        assert_eq!(get(&one, "mtld"), Val::Float(1.0));
        let empty = cols(&["123 ---"], 1);
        assert!(empty.iter().all(|c| matches!(c.value, Val::Undefined(_))));
    }

    #[test]
    fn resampling_repeats_items_in_place() {
        let mut st = State::default();
        for (i, t) in ["a b c", "d e", "f"].iter().enumerate() {
            let start = st.tokens.len();
            tokenize(t, |x| st.tokens.push(xxh3_128(x.as_bytes())));
            st.items.push((i as u64, start, st.tokens.len() - start));
        }
        let p = st.prepare();
        assert_eq!(p.columns(Some(&[1, 1, 1]), 2), p.columns(None, 2));
        let twice = cols(&["a b c", "a b c", "f"], 2);
        assert_eq!(p.columns(Some(&[2, 0, 1]), 2), twice);
        // the report's types_at_n alone: the same value
        assert_eq!(st.tokens(), 6);
        let all = p.columns(None, 4);
        assert_eq!(
            Some(&st.types_at(4)),
            all.iter()
                .find(|c| c.name == "types_at_n")
                .map(|c| &c.value)
        );
        assert!(matches!(st.types_at(7), Val::Undefined(_)));
    }
}
