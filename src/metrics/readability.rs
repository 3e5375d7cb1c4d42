//! Flesch–Kincaid grade with textstat's counting conventions.
//!
//! The peer is textstat 0.7 (`flesch_kincaid_grade` over the whole corpus
//! joined by newlines, each item given a final `.` when it lacks `.`, `!`
//! or `?`). Its conventions, reproduced here on the [`Doc`]:
//! - **words**: whitespace-separated chunks of the text with punctuation removed, apostrophes kept
//!   only before `t s d ve ll re`; a chunk that becomes empty is no word;
//! - **syllables**: CMU dictionary of the lowercased word, else hyphenation;
//! - **sentences**: the pieces matched by `\b[^.!?]+[.!?]*`, less those with
//!   two words or fewer, at least one for the corpus.
//!
//! grade = 0.39 · words/sentences + 11.8 · syllables/words − 15.59

use serde::Serialize;

use crate::doc::{Chunk, Doc};
use crate::text::chars::{is_space, is_word_char};
use crate::text::syllables::{Counter, Syllables};

/// Additive readability counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// Pieces matched by textstat's sentence pattern.
    pub pieces: u64,
    /// Pieces with at most two words (textstat ignores them).
    pub short_pieces: u64,
    /// Words.
    pub words: u64,
    /// Syllables.
    pub syllables: u64,
}

/// textstat's `'(?=[tsd]|ve|ll|re)`: an apostrophe kept in a word.
#[inline]
fn contraction_apostrophe(rest: &str) -> bool {
    let b = rest.as_bytes();
    match b.first() {
        Some(b't' | b's' | b'd') => true,
        Some(b'v') => b.get(1) == Some(&b'e'),
        Some(b'l') => b.get(1) == Some(&b'l'),
        Some(b'r') => b.get(1) == Some(&b'e'),
        _ => false,
    }
}

#[inline]
fn is_ts_terminal(c: char) -> bool {
    matches!(c, '.' | '!' | '?')
}

/// State of the scan for `\b[^.!?]+[.!?]*` pieces.
#[derive(Default)]
struct PieceScan {
    in_piece: bool,
    in_terminals: bool,
    piece_words: u32,
    chunk_word: bool,
}

impl PieceScan {
    #[inline]
    fn finish(&mut self, s: &mut Counts) {
        s.pieces += 1;
        if self.piece_words + self.chunk_word as u32 <= 2 {
            s.short_pieces += 1;
        }
        self.in_piece = false;
    }

    #[inline]
    fn step(&mut self, c: char, kept_apostrophe: bool, s: &mut Counts) {
        if self.in_piece && self.in_terminals && !is_ts_terminal(c) {
            self.finish(s);
        }
        if !self.in_piece {
            if !is_word_char(c) {
                return;
            }
            *self = PieceScan {
                in_piece: true,
                ..Default::default()
            };
        }
        if is_ts_terminal(c) {
            self.in_terminals = true;
        } else if is_space(c) {
            self.piece_words += self.chunk_word as u32;
            self.chunk_word = false;
        } else if kept_apostrophe || is_word_char(c) {
            self.chunk_word = true;
        }
    }
}

/// What a scan reports besides the counts: each whitespace chunk, then each
/// word of it (see [`Counts::add_words`]).
pub trait WordSink {
    /// Whether [`WordSink::word`] needs the text of every word (when false,
    /// words with punctuation inside or non-ASCII letters come as `""`).
    const TEXT: bool;
    /// A whitespace-delimited chunk of the text (textstat's `text.split()`).
    fn chunk(&mut self, chunk: &str);
    /// A word of textstat's word list (punctuation removed, contraction
    /// apostrophes kept, case kept) and its syllables.
    fn word(&mut self, word: &str, syllables: u32);
}

/// The sink of a plain count.
impl WordSink for () {
    const TEXT: bool = false;
    #[inline]
    fn chunk(&mut self, _: &str) {}
    #[inline]
    fn word(&mut self, _: &str, _: u32) {}
}

impl Counts {
    /// Add one document: one pass over its text counts words, syllables and
    /// sentence pieces together.
    pub fn add(&mut self, doc: &Doc, syl: &Syllables) {
        syl.with_counter(|syl| self.add_with(doc, syl, &mut ()));
    }

    /// [`Counts::add`], reporting every chunk and word to `sink` on the way.
    pub fn add_words<S: WordSink>(&mut self, doc: &Doc, syl: &Syllables, sink: &mut S) {
        syl.with_counter(|syl| self.add_with(doc, syl, sink));
    }

    fn add_with<S: WordSink>(&mut self, doc: &Doc, syl: &mut Counter, sink: &mut S) {
        let text = doc.text.as_str();
        let mut scan = PieceScan::default();
        let mut word = String::new();
        let mut orig = String::new();
        let flush_word = |word: &mut String,
                          orig: &mut String,
                          s: &mut Counts,
                          syl: &mut Counter,
                          sink: &mut S| {
            if !word.is_empty() {
                let n = syl.count(word);
                s.words += 1;
                s.syllables += n as u64;
                sink.word(orig, n);
                word.clear();
                orig.clear();
            }
        };
        let b = text.as_bytes();
        let n = b.len();
        let mut own = Vec::new();
        let chunks = if doc.chunks.is_empty() && !text.is_empty() {
            // a Doc built by hand, without its chunks
            crate::text::tokenize::chunks_into(text, &mut own);
            &own
        } else {
            &doc.chunks
        };
        for ch in chunks {
            // one whitespace-delimited chunk at a time
            let (start, i) = (ch.start as usize, ch.end as usize);
            let (ascii, alpha, alpha_but_last) = (
                ch.is(Chunk::ASCII),
                ch.is(Chunk::ALPHA),
                ch.is(Chunk::ALPHA_BUT_LAST),
            );
            let chunk = &text[start..i];
            sink.chunk(chunk);
            let cb = chunk.as_bytes();
            // fast path: ASCII letters, then at most one punctuation mark
            let (body, tail) = if alpha {
                (cb, None)
            } else {
                match cb.last() {
                    Some(&c)
                        if alpha_but_last
                            && cb.len() > 1
                            && matches!(c, b'.' | b',' | b'!' | b'?' | b';' | b':') =>
                    {
                        (&cb[..cb.len() - 1], Some(c))
                    }
                    _ => (&cb[..0], None),
                }
            };
            if !body.is_empty() {
                let n = syl.count_ascii_letters(&b[start..], body.len());
                self.words += 1;
                self.syllables += n as u64;
                sink.word(&chunk[..body.len()], n);
                scan.step(body[0] as char, false, self);
                if let Some(t) = tail {
                    scan.step(t as char, false, self);
                }
            } else if ascii {
                for (k, &c) in cb.iter().enumerate() {
                    let kept = c == b'\'' && contraction_apostrophe(&text[start + k + 1..]);
                    if c.is_ascii_alphanumeric() || c == b'_' || kept {
                        word.push(c.to_ascii_lowercase() as char);
                        if S::TEXT {
                            orig.push(c as char);
                        }
                    }
                    scan.step(c as char, kept, self);
                }
                flush_word(&mut word, &mut orig, self, syl, sink);
            } else {
                for (k, c) in chunk.char_indices() {
                    let kept = c == '\'' && contraction_apostrophe(&text[start + k + 1..]);
                    if is_word_char(c) || kept {
                        word.extend(c.to_lowercase());
                        if S::TEXT {
                            orig.push(c);
                        }
                    }
                    scan.step(c, kept, self);
                }
                flush_word(&mut word, &mut orig, self, syl, sink);
            }
            // the whitespace run after the chunk acts once
            if i < n {
                let c = text[i..].chars().next().expect("in bounds");
                scan.step(c, false, self);
            }
        }
        flush_word(&mut word, &mut orig, self, syl, sink);
        if !text.ends_with(is_ts_terminal) {
            scan.step('.', false, self);
        }
        if scan.in_piece {
            scan.finish(self);
        }
    }

    /// Merge counts.
    pub fn merge(&mut self, o: &Counts) {
        self.pieces += o.pieces;
        self.short_pieces += o.short_pieces;
        self.words += o.words;
        self.syllables += o.syllables;
    }

    /// Sentences as textstat counts them: at least 1 (items are never empty).
    pub fn sentences(&self) -> u64 {
        (self.pieces - self.short_pieces).max(1)
    }

    /// The Flesch–Kincaid grade (0 when there are no words).
    pub fn kincaid(&self) -> f64 {
        let (w, s, y) = (
            self.words as f64,
            self.sentences() as f64,
            self.syllables as f64,
        );
        if w == 0.0 || s == 0.0 || y == 0.0 {
            return 0.0;
        }
        0.39 * (w / s) + 11.8 * (y / w) - 15.59
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn counts(items: &[&str]) -> Counts {
        let mut c = Counts::default();
        for it in items {
            c.add(&Doc::new(*it), Syllables::global());
        }
        c
    }

    #[test]
    fn textstat_conventions() {
        // "pick up the can" gets a final '.', one piece of 4 words
        let c = counts(&["pick up the can"]);
        assert_eq!((c.pieces, c.short_pieces, c.words), (1, 0, 4));
        // pieces of <= 2 words are ignored: "Dr." and "Yes!" do not count
        let c = counts(&["Dr. Smith went home. Yes!"]);
        assert_eq!((c.pieces, c.short_pieces, c.sentences()), (3, 2, 1));
        // decimals split pieces the way the regex does: "It costs 3." + "5 dollars today."
        let c = counts(&["It costs 3.5 dollars today."]);
        assert_eq!((c.pieces, c.short_pieces), (2, 0));
        // contractions keep their apostrophe, other quotes go; hyphens join
        let c = counts(&["'Don't' stop the well-known band's 'song'"]);
        assert_eq!(c.words, 6);
        // chunks that are only punctuation are no words
        assert_eq!(counts(&["a - b -- c ."]).words, 3);
    }

    #[test]
    fn matches_textstat_on_tricky_text() {
        // (sentences, words, syllables) from textstat 0.7.13 on the same strings
        let cases = [
            (
                "Hello, world. It's 3.5 p.m. (e.g. now)! Don't stop; U.S.A. rocks?! Yes.",
                (1, 12, 16),
            ),
            (
                "pick the red block... and put it DOWN: then say 'ok'",
                (2, 11, 12),
            ),
            (
                "A b. C d e. F g h i. well-known  co-operation\tend",
                (3, 12, 17),
            ),
        ];
        for (text, want) in cases {
            let c = counts(&[text]);
            assert_eq!((c.sentences(), c.words, c.syllables), want, "{text}");
        }
    }

    #[test]
    fn a_doc_without_chunks_counts_the_same() {
        let text = "  Dr. Smith's well-known café: 3.5 p.m.! Then\t\nwe left… (quietly)";
        let mut bare = Doc::new(text);
        bare.chunks.clear();
        let (mut a, mut b) = (Counts::default(), Counts::default());
        a.add(&Doc::new(text), Syllables::global());
        b.add(&bare, Syllables::global());
        assert_eq!(a, b);
        assert!(a.words > 0);
    }

    #[test]
    fn grade_formula() {
        let c = Counts {
            pieces: 2,
            short_pieces: 0,
            words: 10,
            syllables: 15,
        };
        assert!((c.kincaid() - (0.39 * 5.0 + 11.8 * 1.5 - 15.59)).abs() < 1e-12);
        assert_eq!(Counts::default().kincaid(), 0.0);
    }
}
