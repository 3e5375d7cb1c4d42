//! Word tokenizer: whitespace chunks, then Unicode word bounds (UAX #29),
//! then English rules.
//!
//! Rules on top of UAX #29, close to spaCy's English tokenizer:
//! - web and e-mail addresses stay one token (trailing punctuation split off);
//! - clitics split: `don't` → `do n't`, `can't` → `ca n't`, `it's` → `it 's`,
//!   `we're` → `we 're` (also with `’`);
//! - abbreviations keep their period: `Dr.`, `e.g.`, `U.S.`, single initials;
//! - runs of the same punctuation stay together: `...`, `--`, `?!`;
//! - hyphens are tokens of their own (`well - known`); numbers like `3.5`
//!   and `1,000` stay whole; emoji sequences (ZWJ, modifiers) stay whole.

use unicode_segmentation::UnicodeSegmentation;

use crate::text::chars::{is_ascii_space_byte, is_pictograph, is_punct_char, is_space};
use crate::text::token::{Chunk, Gap, Token, TokenKind};

/// Abbreviations that keep their trailing period (lowercase, without it).
const ABBREVIATIONS: &[&str] = &[
    "mr", "mrs", "ms", "dr", "prof", "sr", "jr", "st", "mt", "vs", "etc", "inc", "ltd", "corp",
    "dept", "univ", "approx", "fig", "figs", "eq", "eqs", "vol", "vols", "pp", "eds", "capt", "lt",
    "sgt", "jan", "feb", "apr", "jun", "jul", "aug", "sep", "sept", "oct", "nov", "dec", "ave",
    "blvd", "cf", "viz", "resp", "e.g", "i.e", "a.m", "p.m",
];

/// Clitic endings split off a word (lowercase, after the apostrophe).
const CLITICS: &[&str] = &["s", "re", "ve", "ll", "d", "m"];

/// Tokenize `text` into byte spans. Every non-whitespace character belongs
/// to exactly one token.
pub fn tokenize(text: &str) -> Vec<Token> {
    let mut out = Vec::with_capacity(text.len() / 4 + 1);
    tokenize_into(text, &mut out);
    out
}

/// [`tokenize`] into a reused buffer (cleared first).
pub fn tokenize_into(text: &str, out: &mut Vec<Token>) {
    let mut chunks = Vec::new();
    chunks_into(text, &mut chunks);
    tokenize_chunks_into(text, &chunks, out);
}

/// The whitespace-delimited chunks of `text` (Python's `str.isspace`
/// whitespace), with their byte classes and the gap after each (cleared
/// first).
pub fn chunks_into(text: &str, out: &mut Vec<Chunk>) {
    out.clear();
    let b = text.as_bytes();
    let n = text.len();
    let mut pos = 0usize;
    // leading whitespace
    pos += space_run(text, pos).0;
    while pos < n {
        let start = pos;
        // AND and OR of the byte classes, and the AND before the last byte
        let (mut all, mut any, mut all_before) = (C_ALPHA | C_ALNUM, 0u8, C_ALPHA | C_ALNUM);
        while pos < n {
            let cl = BYTE_CLASS[b[pos] as usize];
            if cl & C_SPACE != 0 {
                break;
            }
            if cl & C_HIGH != 0 {
                let c = text[pos..].chars().next().expect("char boundary");
                if is_space(c) {
                    break;
                }
                (all, all_before, any) = (0, 0, any | C_HIGH);
                pos += c.len_utf8();
                continue;
            }
            all_before = all;
            all &= cl;
            any |= cl;
            pos += 1;
        }
        let end = pos;
        let (len, newlines) = space_run(text, pos);
        pos += len;
        let gap = match (len, newlines) {
            (0, _) => Gap::None,
            (_, 0) => Gap::Space,
            (_, 1) => Gap::Newline,
            _ => Gap::Paragraph,
        };
        let flag = |on: bool, f: u8| if on { f } else { 0 };
        let flags = flag(any & C_HIGH == 0, Chunk::ASCII)
            | flag(all & C_ALNUM != 0, Chunk::ALNUM)
            | flag(any & C_ALPHA != 0, Chunk::ANY_ALPHA)
            | flag(all & C_ALPHA != 0, Chunk::ALPHA)
            | flag(all_before & C_ALPHA != 0, Chunk::ALPHA_BUT_LAST);
        out.push(Chunk {
            start: start as u32,
            end: end as u32,
            flags,
            gap,
        });
    }
}

/// Byte classes for the chunk scan: ASCII whitespace, ASCII letter, ASCII
/// letter or digit, byte ≥ 0x80 (part of a multi-byte character).
const C_SPACE: u8 = 1;
const C_ALPHA: u8 = 2;
const C_ALNUM: u8 = 4;
const C_HIGH: u8 = 8;
static BYTE_CLASS: [u8; 256] = {
    let mut t = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let b = i as u8;
        t[i] = if b >= 0x80 {
            C_HIGH
        } else if is_ascii_space_byte(b) {
            C_SPACE
        } else if b.is_ascii_alphabetic() {
            C_ALPHA | C_ALNUM
        } else if b.is_ascii_digit() {
            C_ALNUM
        } else {
            0
        };
        i += 1;
    }
    t
};

/// The whitespace run at `pos`: its length in bytes and its line breaks.
#[inline]
fn space_run(text: &str, mut pos: usize) -> (usize, u32) {
    let (b, start) = (text.as_bytes(), pos);
    let mut newlines = 0;
    while pos < b.len() {
        let c = b[pos];
        if c < 0x80 {
            if !is_ascii_space_byte(c) {
                break;
            }
            newlines += (c == b'\n') as u32;
            pos += 1;
        } else {
            let c = text[pos..].chars().next().expect("char boundary");
            if !is_space(c) {
                break;
            }
            newlines += matches!(c, '\u{2028}' | '\u{2029}' | '\u{85}') as u32;
            pos += c.len_utf8();
        }
    }
    (pos - start, newlines)
}

/// Tokens of `text` from its [`chunks_into`] chunks (cleared first).
pub fn tokenize_chunks_into(text: &str, chunks: &[Chunk], out: &mut Vec<Token>) {
    out.clear();
    for c in chunks {
        let (start, end) = (c.start as usize, c.end as usize);
        if c.is(Chunk::ALNUM) {
            // fast path: a plain ASCII word or number is one token
            let kind = if c.is(Chunk::ANY_ALPHA) {
                TokenKind::Word
            } else {
                TokenKind::Number
            };
            push(out, start, end, kind);
        } else {
            tokenize_chunk(text, start, end, out);
        }
        if c.gap != Gap::None {
            if let Some(last) = out.last_mut() {
                last.gap = c.gap;
            }
        }
    }
}

fn push(out: &mut Vec<Token>, start: usize, end: usize, kind: TokenKind) {
    if let Some(last) = out.last_mut() {
        if last.end as usize == start {
            last.gap = Gap::None;
        }
    }
    out.push(Token {
        start: start as u32,
        end: end as u32,
        kind,
        gap: Gap::None,
    });
}

/// Start of a URL in a chunk, if any (`scheme://` or `www.`).
fn find_url(chunk: &str) -> Option<usize> {
    let b = chunk.as_bytes();
    if b.len() < 5 {
        return None;
    }
    // scheme://: letters right before "://"
    let mut from = 0;
    while let Some(p) = b[from..].iter().position(|&c| c == b':').map(|p| p + from) {
        if b[p + 1..].starts_with(b"//") {
            let start = b[..p]
                .iter()
                .rposition(|c| !c.is_ascii_alphabetic())
                .map_or(0, |q| q + 1);
            let scheme = &chunk[start..p];
            if ["http", "https", "ftp"]
                .iter()
                .any(|s| s.eq_ignore_ascii_case(scheme))
            {
                return Some(start);
            }
        }
        from = p + 1;
    }
    // www. at the start of the address (not inside a word)
    let p = b.windows(4).position(|w| w.eq_ignore_ascii_case(b"www."))?;
    (p == 0 || !b[p - 1].is_ascii_alphanumeric()).then_some(p)
}

fn is_email(chunk: &str) -> bool {
    let Some(at) = chunk.find('@') else {
        return false;
    };
    let (user, domain) = (&chunk[..at], &chunk[at + 1..]);
    !user.is_empty()
        && user
            .chars()
            .all(|c| c.is_alphanumeric() || "._%+-".contains(c))
        && domain.contains('.')
        && !domain.ends_with('.')
        && domain
            .chars()
            .all(|c| c.is_alphanumeric() || ".-".contains(c))
}

/// Tokens of one chunk that is not plain ASCII letters and digits.
fn tokenize_chunk(text: &str, start: usize, end: usize, out: &mut Vec<Token>) {
    let chunk = &text[start..end];
    // fast path: an ASCII word and one trailing mark ("block," "it.")
    let b = chunk.as_bytes();
    if b.len() > 1
        && matches!(b[b.len() - 1], b'.' | b',' | b'!' | b'?' | b';' | b':')
        && b[..b.len() - 1].iter().all(u8::is_ascii_alphabetic)
    {
        let body = &chunk[..chunk.len() - 1];
        if b[b.len() - 1] == b'.' && is_abbreviation(body) {
            push(out, start, end, TokenKind::Word);
        } else {
            push(out, start, end - 1, TokenKind::Word);
            push(out, end - 1, end, TokenKind::Punct);
        }
        return;
    }
    if let Some(p) = find_url(chunk) {
        let url_start = start + p;
        let mut url_end = end;
        let opens = chunk[p..].matches('(').count();
        let mut closes = chunk[p..].matches(')').count();
        while url_end > url_start {
            let c = text[url_start..url_end].chars().next_back().unwrap();
            let strip = matches!(
                c,
                '.' | ',' | ';' | ':' | '!' | '?' | '"' | '\'' | ']' | '}' | '>'
            ) || (c == ')' && closes > opens);
            if !strip {
                break;
            }
            if c == ')' {
                closes -= 1;
            }
            url_end -= c.len_utf8();
        }
        if url_end > url_start {
            words(text, start, url_start, out);
            push(out, url_start, url_end, TokenKind::Url);
            words(text, url_end, end, out);
            return;
        }
    }
    let trimmed = chunk.trim_end_matches(['.', ',', ';', ':', '!', '?', ')', '"', '\'']);
    let lead = trimmed.len() - trimmed.trim_start_matches(['(', '"', '\'', '<']).len();
    if chunk.as_bytes().contains(&b'@') && is_email(&trimmed[lead..]) {
        words(text, start, start + lead, out);
        push(out, start + lead, start + trimmed.len(), TokenKind::Url);
        words(text, start + trimmed.len(), end, out);
        return;
    }
    words(text, start, end, out);
}

fn classify(s: &str) -> TokenKind {
    let mut has_digit = false;
    let mut all_punct = true;
    let mut pict = false;
    for c in s.chars() {
        if c.is_alphabetic() {
            return TokenKind::Word;
        }
        if c.is_numeric() {
            has_digit = true;
        }
        if !is_punct_char(c) {
            all_punct = false;
        }
        if is_pictograph(c) {
            pict = true;
        }
    }
    if has_digit {
        TokenKind::Number
    } else if all_punct {
        TokenKind::Punct
    } else if pict {
        TokenKind::Emoji
    } else {
        TokenKind::Symbol
    }
}

/// UAX #29 segments of `text[start..end]` (no whitespace inside), with the
/// English rules applied.
fn words(text: &str, start: usize, end: usize, out: &mut Vec<Token>) {
    if start >= end {
        return;
    }
    let segs: Vec<(usize, &str)> = text[start..end].split_word_bound_indices().collect();
    let mut i = 0;
    while i < segs.len() {
        let (off, seg) = segs[i];
        let s = start + off;
        let mut e = s + seg.len();
        let kind = classify(seg);
        match kind {
            TokenKind::Word => {
                // abbreviation: keep the period that follows directly
                if i + 1 < segs.len() && segs[i + 1].1 == "." && is_abbreviation(seg) {
                    e += 1;
                    i += 1;
                    push(out, s, e, TokenKind::Word);
                } else {
                    split_clitic(text, s, e, out);
                }
            }
            TokenKind::Punct => {
                // runs: "...", "--", "?!", "!!!"
                let first = seg.chars().next().unwrap();
                while i + 1 < segs.len() {
                    let next = segs[i + 1].1;
                    let nc = next.chars().next().unwrap();
                    let same_run = next.chars().count() == 1
                        && seg.chars().count() == 1
                        && (nc == first || (matches!(first, '!' | '?') && matches!(nc, '!' | '?')));
                    if !same_run {
                        break;
                    }
                    e += next.len();
                    i += 1;
                }
                push(out, s, e, TokenKind::Punct);
            }
            _ => push(out, s, e, kind),
        }
        i += 1;
    }
}

fn is_abbreviation(seg: &str) -> bool {
    if ABBREVIATIONS.iter().any(|a| a.eq_ignore_ascii_case(seg)) {
        return true;
    }
    let mut chars = seg.chars();
    // single initials: "J." (uppercase letter only)
    if let (Some(c), None) = (chars.next(), chars.next()) {
        return c.is_uppercase();
    }
    // dotted letters: "U.S", "e.g", "a.m"
    seg.contains('.')
        && seg
            .split('.')
            .all(|p| p.chars().count() == 1 && p.chars().all(char::is_alphabetic))
}

/// Push a word segment, splitting an English clitic off its end.
fn split_clitic(text: &str, s: usize, e: usize, out: &mut Vec<Token>) {
    let w = &text[s..e];
    if w.contains(['\'', '’']) {
        let lower = w.to_lowercase();
        if lower.len() == w.len() {
            for apos in ["'", "’"] {
                let nt = format!("n{apos}t");
                if lower.ends_with(&nt) && lower.len() > nt.len() {
                    let cut = e - nt.len();
                    push(out, s, cut, TokenKind::Word);
                    push(out, cut, e, TokenKind::Word);
                    return;
                }
                if let Some(p) = lower.rfind(apos) {
                    if p > 0 && CLITICS.contains(&&lower[p + apos.len()..]) {
                        push(out, s, s + p, TokenKind::Word);
                        push(out, s + p, e, TokenKind::Word);
                        return;
                    }
                }
            }
        }
    }
    push(out, s, e, TokenKind::Word);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toks(s: &str) -> Vec<String> {
        tokenize(s)
            .iter()
            .map(|t| s[t.start as usize..t.end as usize].to_string())
            .collect()
    }

    #[test]
    fn english_rules() {
        assert_eq!(toks("I don't know."), ["I", "do", "n't", "know", "."]);
        assert_eq!(
            toks("We can't, it's ok"),
            ["We", "ca", "n't", ",", "it", "'s", "ok"]
        );
        assert_eq!(
            toks("a well-known fact"),
            ["a", "well", "-", "known", "fact"]
        );
        assert_eq!(
            toks("Pi is 3.14, not 1,000."),
            ["Pi", "is", "3.14", ",", "not", "1,000", "."]
        );
        assert_eq!(
            toks("Dr. Smith, e.g. the U.S. team..."),
            ["Dr.", "Smith", ",", "e.g.", "the", "U.S.", "team", "..."]
        );
        assert_eq!(
            toks("see (https://example.com/a?b=1)."),
            ["see", "(", "https://example.com/a?b=1", ")", "."]
        );
        assert_eq!(
            toks("mail me@example.org!"),
            ["mail", "me@example.org", "!"]
        );
        assert_eq!(toks("ok 👍🏽 👩‍💻"), ["ok", "👍🏽", "👩‍💻"]);
        assert_eq!(toks("What?! No"), ["What", "?!", "No"]);
        assert_eq!(toks("we’re here"), ["we", "’re", "here"]);
    }

    #[test]
    fn gaps_and_cover() {
        let s = "a b\nc\n\nd.";
        let t = tokenize(s);
        let gaps: Vec<Gap> = t.iter().map(|t| t.gap).collect();
        assert_eq!(
            gaps,
            [
                Gap::Space,
                Gap::Newline,
                Gap::Paragraph,
                Gap::None,
                Gap::None
            ]
        );
        let kinds: Vec<TokenKind> = tokenize("a $ 5 .").iter().map(|t| t.kind).collect();
        assert_eq!(
            kinds,
            [
                TokenKind::Word,
                TokenKind::Symbol,
                TokenKind::Number,
                TokenKind::Punct
            ]
        );
    }
}
