//! Word types: distinct non-punctuation tokens, raw case and lowercased.
//!
//! A type is held as the 128-bit XXH3 hash of its text, not the text: sets
//! of fixed-size keys are cheap to fill, to merge across chunks and to
//! drop, and the count is the number of distinct keys. With 128 bits the
//! chance that any two of a billion distinct types collide is below
//! 10⁻²⁰, so the counts are exact for any corpus a machine can hold.
//! Lowercased keys are made only when a raw type is new to the set; the
//! strings themselves (a profile's vocabularies, lowercased and raw case)
//! are kept only when asked for.

use rustc_hash::FxHashSet;
use xxhash_rust::xxh3::xxh3_128;

use crate::doc::Doc;

/// Word types seen: raw case and lowercased, as 128-bit keys.
#[derive(Debug, Clone, Default)]
pub struct Types {
    /// Raw-case types.
    pub raw: FxHashSet<u128>,
    /// Lowercased types.
    pub lower: FxHashSet<u128>,
    /// The lowercased types' text, when kept (see [`Types::add`]).
    pub words: FxHashSet<String>,
    /// The raw-case types' text, when kept (see [`Types::add`]).
    pub raw_words: FxHashSet<String>,
}

/// The key of a type's text.
#[inline]
fn key(s: &str) -> u128 {
    xxh3_128(s.as_bytes())
}

/// The key of a type's lowercased text (no allocation for short ASCII):
/// the key of `s.to_lowercase()`, so a lowercased word (a profile's
/// vocabulary) has the key of every case variant it came from.
pub fn lower_key(s: &str) -> u128 {
    let b = s.as_bytes();
    if !s.is_ascii() {
        return key(&s.to_lowercase());
    }
    if !b.iter().any(u8::is_ascii_uppercase) {
        return key(s);
    }
    if b.len() <= 64 {
        let mut buf = [0u8; 64];
        for (d, c) in buf.iter_mut().zip(b) {
            *d = c.to_ascii_lowercase();
        }
        return xxh3_128(&buf[..b.len()]);
    }
    xxh3_128(&b.to_ascii_lowercase())
}

impl Types {
    /// Add the non-punctuation tokens of a document; with `keep_words`,
    /// also collect the text of each new type, lowercased and raw case.
    pub fn add(&mut self, doc: &Doc, keep_words: bool) {
        self.add_each(doc, keep_words, None);
    }

    /// [`Types::add`], handing `each` (when given) the lowercased key of
    /// every non-punctuation token, repeats included: the item's types and
    /// their token counts.
    pub fn add_each(
        &mut self,
        doc: &Doc,
        keep_words: bool,
        mut each: Option<&mut dyn FnMut(u128)>,
    ) {
        for (i, t) in doc.tokens.iter().enumerate() {
            if t.is_punct() {
                continue;
            }
            let s = doc.token_text(i);
            let new = self.raw.insert(key(s));
            if new || each.is_some() {
                let lower = lower_key(s);
                if new {
                    self.lower.insert(lower);
                    if keep_words {
                        self.words.insert(s.to_lowercase());
                        self.raw_words.insert(s.to_string());
                    }
                }
                if let Some(f) = each.as_mut() {
                    f(lower);
                }
            }
        }
    }

    /// Union with another set of types.
    pub fn merge(&mut self, mut o: Types) {
        if self.raw.len() < o.raw.len() {
            std::mem::swap(self, &mut o);
        }
        self.raw.extend(o.raw);
        self.lower.extend(o.lower);
        self.words.extend(o.words);
        self.raw_words.extend(o.raw_words);
    }

    /// Number of raw-case types.
    pub fn raw_len(&self) -> usize {
        self.raw.len()
    }

    /// Number of lowercased types.
    pub fn lower_len(&self) -> usize {
        self.lower.len()
    }
}

/// Rarefied type count: the expected number of distinct types in a sample
/// of `n` tokens drawn without replacement from a corpus whose types have
/// the token counts `counts` (Hurlbert's rarefaction, the exact
/// hypergeometric formula E = Σᵢ 1 − C(T − nᵢ, n) / C(T, n), T = Σ nᵢ).
///
/// Corpora of different sizes are compared at the same `n`: a plain type
/// count grows with corpus size. Each ratio is computed as the stable
/// product Π_{j<k} (T − m − j) / (T − j), k = min(nᵢ, n), m = max(nᵢ, n)
/// (the two forms are equal), which is exactly 0 when the type cannot be
/// missed; types of equal count are computed once. `n ≥ T` gives the
/// plain type count; `n = 0` gives 0.
pub fn types_at_n(counts: impl IntoIterator<Item = u64>, n: u64) -> f64 {
    let mut by_count: std::collections::BTreeMap<u64, u64> = Default::default();
    for c in counts.into_iter().filter(|&c| c > 0) {
        *by_count.entry(c).or_default() += 1;
    }
    let total: u64 = by_count.iter().map(|(c, k)| c * k).sum();
    let n = n.min(total);
    if n == 0 {
        return 0.0;
    }
    let t = total as f64;
    by_count
        .iter()
        .map(|(&c, &types)| {
            let (k, m) = (c.min(n), c.max(n));
            let mut absent = 1.0f64;
            for j in 0..k {
                if total < m + j + 1 {
                    // T − m − j ≤ 0: every sample holds this type
                    absent = 0.0;
                    break;
                }
                absent *= (t - (m + j) as f64) / (t - j as f64);
                if absent < 1e-300 {
                    absent = 0.0;
                    break;
                }
            }
            types as f64 * (1.0 - absent)
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn types(items: &[&str]) -> Types {
        let mut t = Types::default();
        for it in items {
            t.add(&Doc::new(*it), true);
        }
        t
    }

    #[test]
    fn raw_and_lower_counts() {
        let t = types(&["The cat saw the Cat.", "THE dog; Éclair éclair ÉCLAIR"]);
        // raw: The cat saw the Cat THE dog Éclair éclair ÉCLAIR
        assert_eq!(t.raw_len(), 10);
        // lower: the cat saw dog éclair
        assert_eq!(t.lower_len(), 5);
        assert_eq!(t.words.len(), 5);
        assert!(t.words.contains("éclair"));
        assert_eq!(t.raw_words.len(), 10);
        assert!(t.raw_words.contains("ÉCLAIR"));
    }

    #[test]
    fn merge_is_a_union_in_any_order() {
        let (a, b) = (types(&["a b C d"]), types(&["c D e", "F"]));
        let mut ab = a.clone();
        ab.merge(b.clone());
        let mut ba = b;
        ba.merge(a);
        assert_eq!((ab.raw_len(), ab.lower_len()), (8, 6));
        assert_eq!((ba.raw_len(), ba.lower_len()), (8, 6));
        assert_eq!(ab.raw, ba.raw);
        assert_eq!(ab.lower, ba.lower);
    }

    /// Brute force: the mean number of distinct types over every
    /// `n`-subset of the token positions.
    fn brute(tokens: &[u32], n: usize) -> f64 {
        let t = tokens.len();
        let (mut sum, mut subsets) = (0.0, 0u64);
        for mask in 0u32..(1 << t) {
            if mask.count_ones() as usize != n {
                continue;
            }
            let seen: std::collections::BTreeSet<u32> = (0..t)
                .filter(|i| mask & (1 << i) != 0)
                .map(|i| tokens[i])
                .collect();
            sum += seen.len() as f64;
            subsets += 1;
        }
        sum / subsets as f64
    }

    #[test]
    fn types_at_n_is_rarefaction() {
        // 12 tokens of 5 types: counts 5, 3, 2, 1, 1
        let tokens = [0, 0, 0, 0, 0, 1, 1, 1, 2, 2, 3, 4];
        let counts = [5u64, 3, 2, 1, 1];
        for n in 0..=tokens.len() {
            let got = types_at_n(counts, n as u64);
            let want = brute(&tokens, n);
            assert!((got - want).abs() < 1e-12, "n = {n}: {got} vs {want}");
            assert!(got <= counts.len() as f64);
        }
        // n = T (or more): the plain type count, exactly
        assert_eq!(types_at_n(counts, 12), 5.0);
        assert_eq!(types_at_n(counts, 1000), 5.0);
        // one token: one type
        assert!((types_at_n(counts, 1) - 1.0).abs() < 1e-12);
        // large counts stay finite and bounded
        let big = types_at_n([1_000_000u64, 3, 1], 1000);
        assert!(big > 1.0 && big < 3.0, "{big}");
    }
}
