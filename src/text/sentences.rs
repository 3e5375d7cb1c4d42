//! Sentence splitter over tokens.
//!
//! A sentence ends
//! - at a blank line (paragraph break), and at a single line break unless the
//!   next line runs on in lowercase (a wrapped sentence);
//! - after terminal punctuation (`.`, `!`, `?`, `...`, `…`) and any closing
//!   quotes or brackets glued to it, when whitespace follows and the next
//!   token does not start with a lowercase letter;
//! - at the end of the item (an item without terminal punctuation is one
//!   sentence).
//!
//! Abbreviations (`Dr.`, `e.g.`) and decimals (`3.5`) are single tokens, so
//! their periods never end a sentence.

use crate::text::chars::{is_closer, is_terminal};
use crate::text::token::{Gap, Token, TokenKind};

/// Sentence bounds of `tokens` (from [`crate::text::tokenize::tokenize`] over
/// `text`) as token ranges `[start, end)`.
pub fn split(text: &str, tokens: &[Token]) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    split_into(text, tokens, &mut out);
    out
}

/// [`split`] into a reused buffer (cleared first).
pub fn split_into(text: &str, tokens: &[Token], out: &mut Vec<(u32, u32)>) {
    out.clear();
    let n = tokens.len();
    let tok = |i: usize| &text[tokens[i].start as usize..tokens[i].end as usize];
    let mut start = 0usize;
    let mut i = 0usize;
    while i < n {
        let line_break = match tokens[i].gap {
            Gap::Paragraph => true,
            // a single line break ends a sentence unless the text runs on in lowercase
            Gap::Newline => i + 1 < n && !tok(i + 1).starts_with(|c: char| c.is_lowercase()),
            _ => false,
        };
        let mut end_here = line_break || i + 1 == n;
        let mut last = i;
        // "1." opening a numbered item is a list marker, not a sentence
        let list_marker =
            i == start + 1 && tokens[start].kind == TokenKind::Number && tok(i) == ".";
        if !end_here
            && !list_marker
            && tokens[i].kind == TokenKind::Punct
            && tok(i).chars().any(is_terminal)
        {
            // glue closing quotes and brackets
            while last + 1 < n
                && tokens[last].gap == Gap::None
                && tok(last + 1).chars().all(is_closer)
            {
                last += 1;
            }
            if last + 1 == n || tokens[last].gap >= Gap::Newline {
                // terminal punctuation at the end of a line
                end_here = true;
            } else if tokens[last].gap == Gap::Space {
                let next = tok(last + 1).chars().next().unwrap_or(' ');
                end_here = !next.is_lowercase();
            }
        }
        if end_here {
            out.push((start as u32, last as u32 + 1));
            start = last + 1;
        }
        i = last + 1;
    }
}

#[cfg(test)]
mod tests {
    use crate::doc::Doc;

    fn sents(s: &str) -> Vec<String> {
        let d = Doc::new(s);
        d.sents
            .iter()
            .map(|&(a, b)| {
                let st = d.tokens[a as usize].start as usize;
                let en = d.tokens[b as usize - 1].end as usize;
                d.text[st..en].to_string()
            })
            .collect()
    }

    #[test]
    fn splits() {
        assert_eq!(
            sents("Hi there. How are you?"),
            ["Hi there.", "How are you?"]
        );
        assert_eq!(
            sents("Dr. Smith paid 3.5 dollars. Then left"),
            ["Dr. Smith paid 3.5 dollars.", "Then left"]
        );
        assert_eq!(
            sents("He said \"stop.\" She did."),
            ["He said \"stop.\"", "She did."]
        );
        assert_eq!(sents("Wait... what? yes"), ["Wait... what? yes"]);
        assert_eq!(sents("pick the can"), ["pick the can"]);
        assert_eq!(
            sents("Steps:\n\n1. Open it.\n2. Close it."),
            ["Steps:", "1. Open it.", "2. Close it."]
        );
        assert_eq!(sents("a list\nwith lines"), ["a list\nwith lines"]);
        assert_eq!(
            sents("e.g. this one. And i.e. that."),
            ["e.g. this one.", "And i.e. that."]
        );
    }
}
