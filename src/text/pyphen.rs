//! Hyphenation points as Pyphen 0.19 finds them with its `en_US`
//! dictionary: the syllable fallback of textstat for words outside the CMU
//! dictionary (`len(Pyphen(lang="en_US").positions(word)) + 1`).
//!
//! The patterns are LibreOffice's `hyph_en_US.dic` (the file Pyphen ships,
//! embedded unmodified from `models/hyph_en_US.dic`; BSD-style licence in
//! `models/HYPH_EN_US_LICENSE`). They are not the TeX `hyph-en-us` patterns
//! of the `hyphenation` crate: the file also holds the TUGboat exception
//! log turned into patterns, so the two disagree on some words
//! (`asymptotically`, `bootloader`, …).
//!
//! Pyphen's conventions, reproduced here:
//! - a pattern line is read as `(\d?)(\D?)` pairs: the letters, and the
//!   value before each letter and after the last one; a line of zeros only
//!   is dropped, a later line with the same letters replaces an earlier one;
//!   the header lines (`UTF-8`, `LEFTHYPHENMIN` …) are skipped;
//! - the word is lowercased and framed as `.word.`; every substring that is
//!   a pattern raises the values under it (maximum); an odd value before
//!   character `k` of the word is a break at `k`;
//! - breaks are kept when `2 <= k <= len - 2` (Pyphen's `left = right = 2`
//!   defaults, which textstat uses; the file's own `RIGHTHYPHENMIN 3` is
//!   ignored, as Pyphen does); lengths count characters, not bytes.

use std::sync::OnceLock;

use rustc_hash::FxHashMap;

/// The embedded dictionary.
const DIC: &str = include_str!("../../models/hyph_en_US.dic");

/// Pyphen's `ignored` prefixes of non-pattern lines.
const IGNORED: [&str; 6] = [
    "%",
    "#",
    "LEFTHYPHENMIN",
    "RIGHTHYPHENMIN",
    "COMPOUNDLEFTHYPHENMIN",
    "COMPOUNDRIGHTHYPHENMIN",
];

/// Parsed patterns: letters → (offset of the first non-zero value, values).
pub struct Patterns {
    map: FxHashMap<String, (usize, Vec<u8>)>,
    /// Longest pattern, in characters.
    maxlen: usize,
}

impl Patterns {
    /// Parse a `hyph_*.dic` text (its first line names the encoding; the
    /// text here is UTF-8 already).
    pub fn parse(dic: &str) -> Patterns {
        let mut map = FxHashMap::default();
        for line in dic.split('\n').skip(1) {
            let line = line.trim();
            if line.is_empty() || IGNORED.iter().any(|p| line.starts_with(p)) {
                continue;
            }
            let (letters, values) = parse_line(line);
            let Some(start) = values.iter().position(|&v| v != 0) else {
                continue;
            };
            let end = values
                .iter()
                .rposition(|&v| v != 0)
                .expect("a non-zero value")
                + 1;
            map.insert(letters, (start, values[start..end].to_vec()));
        }
        let maxlen = map.keys().map(|k| k.chars().count()).max().unwrap_or(0);
        Patterns { map, maxlen }
    }

    /// The patterns Pyphen uses for `en_US`, parsed on first use.
    pub fn en_us() -> &'static Patterns {
        static P: OnceLock<Patterns> = OnceLock::new();
        P.get_or_init(|| Patterns::parse(DIC))
    }

    /// Pyphen's `positions(word)` with `left = right = 2`: the character
    /// offsets where `word` may be hyphenated.
    pub fn positions(&self, word: &str) -> Vec<usize> {
        let lower = word.to_lowercase();
        let pointed = format!(".{lower}.");
        // byte offset of every character, and the end
        let bounds: Vec<usize> = pointed
            .char_indices()
            .map(|(i, _)| i)
            .chain(std::iter::once(pointed.len()))
            .collect();
        let n = bounds.len() - 1; // characters of `pointed`
        let mut refs = vec![0u8; n + 1];
        for i in 0..n.saturating_sub(1) {
            let stop = (i + self.maxlen).min(n);
            for j in i + 1..=stop {
                if let Some((offset, values)) = self.map.get(&pointed[bounds[i]..bounds[j]]) {
                    for (k, &v) in values.iter().enumerate() {
                        let r = &mut refs[i + offset + k];
                        *r = (*r).max(v);
                    }
                }
            }
        }
        // Pyphen measures the word it was given (before lowercasing)
        let len = word.chars().count();
        refs.iter()
            .enumerate()
            .filter(|&(i, &r)| r % 2 == 1 && i >= 1)
            .map(|(i, _)| i - 1)
            .filter(|&p| p >= 2 && p + 2 <= len)
            .collect()
    }
}

/// One pattern line as Pyphen's `re.findall(r'(\d?)(\D?)', line)` reads it:
/// the letters, and one value per match (the empty match at the end
/// included), a missing digit being 0.
fn parse_line(line: &str) -> (String, Vec<u8>) {
    let mut letters = String::new();
    let mut values = Vec::new();
    let mut chars = line.chars().peekable();
    loop {
        let mut value = 0u8;
        if let Some(d) = chars.peek().and_then(|c| c.to_digit(10)) {
            value = d as u8;
            chars.next();
        }
        values.push(value);
        match chars.peek() {
            Some(&c) if !c.is_ascii_digit() => {
                letters.push(c);
                chars.next();
            }
            Some(_) => {}
            None => break,
        }
    }
    (letters, values)
}

/// Syllables by Pyphen's rule, as textstat counts a word outside the CMU
/// dictionary: hyphenation points + 1.
pub fn syllables(word: &str) -> u32 {
    Patterns::en_us().positions(word).len() as u32 + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_lines_like_pyphen() {
        assert_eq!(
            parse_line(".a2ch4"),
            (".ach".to_string(), vec![0, 0, 2, 0, 4])
        );
        assert_eq!(parse_line("1bat"), ("bat".to_string(), vec![1, 0, 0, 0]));
        assert_eq!(parse_line("c4l4"), ("cl".to_string(), vec![0, 4, 4]));
    }

    #[test]
    fn matches_pyphen_en_us() {
        // (word, Pyphen 0.19 `Pyphen(lang="en_US").positions(word)`)
        let cases: [(&str, &[usize]); 10] = [
            ("hyphenation", &[2, 6]),
            ("asymptotically", &[5, 8, 9, 12]),
            ("bootloader", &[4, 8]),
            ("ab", &[]),
            ("corplexity", &[3, 7, 8]),
            ("Cryptanalysis", &[5, 9, 10]),
            ("\u{fb01}nancial", &[4]),
            ("naïve", &[]),
            ("cacheable", &[]),
            ("2sided", &[4]),
        ];
        let p = Patterns::en_us();
        for (w, want) in cases {
            assert_eq!(p.positions(w), want, "{w}");
        }
    }
}
