//! Character classes shared by the tokenizer and the readability counter.
//!
//! They follow Python 3's definitions, since the peer tools (textstat,
//! spaCy) are written against them: `\w` is a letter (L*), a number (N*) or
//! `_`; whitespace is Rust's `White_Space` plus U+001C..U+001F, as in
//! `str.isspace`.

use unicode_general_category::{get_general_category, GeneralCategory as G};

/// Python's `str.isspace` for one character.
#[inline]
pub fn is_space(c: char) -> bool {
    c.is_whitespace() || ('\u{1c}'..='\u{1f}').contains(&c)
}

/// [`is_space`] for an ASCII byte (`\t \n \x0b \x0c \r`, U+001C..U+001F,
/// space); false for every byte ≥ 0x80.
#[inline]
pub const fn is_ascii_space_byte(b: u8) -> bool {
    matches!(b, b'\t'..=b'\r' | 0x1c..=0x1f | b' ')
}

/// Python's `re` `\w` for one character (str patterns, Unicode).
#[inline]
pub fn is_word_char(c: char) -> bool {
    if c.is_ascii() {
        return c.is_ascii_alphanumeric() || c == '_';
    }
    matches!(
        get_general_category(c),
        G::UppercaseLetter
            | G::LowercaseLetter
            | G::TitlecaseLetter
            | G::ModifierLetter
            | G::OtherLetter
            | G::DecimalNumber
            | G::LetterNumber
            | G::OtherNumber
    )
}

/// A Unicode punctuation character (general category P*).
#[inline]
pub fn is_punct_char(c: char) -> bool {
    if c.is_ascii() {
        // ASCII punctuation that Unicode classes as P* (symbols like $ + < = > ^ ` | ~ are S*).
        return matches!(
            c,
            '!' | '"'
                | '#'
                | '%'
                | '&'
                | '\''
                | '('
                | ')'
                | '*'
                | ','
                | '-'
                | '.'
                | '/'
                | ':'
                | ';'
                | '?'
                | '@'
                | '['
                | '\\'
                | ']'
                | '_'
                | '{'
                | '}'
        );
    }
    matches!(
        get_general_category(c),
        G::ConnectorPunctuation
            | G::DashPunctuation
            | G::OpenPunctuation
            | G::ClosePunctuation
            | G::InitialPunctuation
            | G::FinalPunctuation
            | G::OtherPunctuation
    )
}

/// An emoji-like pictograph (the common emoji blocks).
#[inline]
pub fn is_pictograph(c: char) -> bool {
    matches!(c as u32, 0x1F000..=0x1FAFF | 0x2600..=0x27BF | 0x2B00..=0x2BFF)
}

/// Sentence-final punctuation for the sentence splitter.
#[inline]
pub fn is_terminal(c: char) -> bool {
    matches!(
        c,
        '.' | '!' | '?' | '…' | '‼' | '⁇' | '⁈' | '⁉' | '。' | '！' | '？'
    )
}

/// Closing quotes and brackets that stay with the sentence before them.
#[inline]
pub fn is_closer(c: char) -> bool {
    matches!(c, '"' | '\'' | ')' | ']' | '}' | '”' | '’' | '»' | '›')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn python_classes() {
        assert!(is_word_char('a') && is_word_char('_') && is_word_char('é') && is_word_char('²'));
        assert!(!is_word_char('\'') && !is_word_char('-') && !is_word_char('\u{301}'));
        assert!(is_space('\u{1f}') && is_space('\u{a0}') && !is_space('\u{200b}'));
        for b in 0u8..=255 {
            assert_eq!(
                is_ascii_space_byte(b),
                b < 0x80 && is_space(b as char),
                "{b}"
            );
        }
        assert!(
            is_punct_char('.') && is_punct_char('“') && !is_punct_char('$') && !is_punct_char('+')
        );
    }
}
