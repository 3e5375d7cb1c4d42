//! The text layer: word tokens, sentence bounds and syllable counts.
//!
//! Stages, in order:
//! 1. [`tokenize`]: whitespace chunks, then Unicode word bounds (UAX #29) with
//!    English rules (clitics, abbreviations, URLs, punctuation runs);
//! 2. [`sentences`]: sentence bounds over the tokens;
//! 3. [`syllables`]: syllables per word (CMU dictionary, then Pyphen's
//!    hyphenation, [`pyphen`]).
//!
//! [`token`] holds the token types; [`chars`] holds the character classes (Python's `\w` and `isspace`) that
//! keep corplex's counts identical to the peer tools'.

pub mod chars;
pub mod pyphen;
pub mod sentences;
pub mod syllables;
pub mod token;
pub mod tokenize;
