//! The document type that flows through every stage.
//!
//! A [`Doc`] holds one corpus item's text, its tokens (byte spans with the
//! whitespace that follows each), its sentence bounds and, once the syntax
//! stages have run, tags and heads. Metrics read a `Doc`; they never
//! tokenize again.

use crate::text::{sentences, tokenize};

/// What a token is made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TokenKind {
    /// Contains a letter (words, clitics like `n't`, abbreviations like `Dr.`).
    Word,
    /// Digits with their separators (`3.5`, `1,000`).
    Number,
    /// Only Unicode punctuation (`.`, `...`, `"`, `-`).
    Punct,
    /// Symbols and anything else (`$`, `+`, `|`).
    Symbol,
    /// Emoji and pictographs (ZWJ sequences stay whole).
    Emoji,
    /// A web address or e-mail address.
    Url,
}

/// The whitespace that follows a token.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Gap {
    /// The next token follows at once (or the text ends).
    None,
    /// Spaces or tabs.
    Space,
    /// One line break.
    Newline,
    /// A blank line (two or more line breaks).
    Paragraph,
}

/// One token: a byte span of [`Doc::text`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Token {
    /// Byte offset of the first byte.
    pub start: u32,
    /// Byte offset one past the last byte.
    pub end: u32,
    /// What the token is made of.
    pub kind: TokenKind,
    /// The whitespace after it.
    pub gap: Gap,
}

impl Token {
    /// Punctuation tokens are left out of word counts and types.
    pub fn is_punct(&self) -> bool {
        self.kind == TokenKind::Punct
    }
}

/// A tokenized, sentence-split item.
#[derive(Debug, Clone, Default)]
pub struct Doc {
    /// The item's text (trimmed).
    pub text: String,
    /// Tokens in text order; together with whitespace they cover the text.
    pub tokens: Vec<Token>,
    /// Sentence bounds as token index ranges `[start, end)`, in order.
    pub sents: Vec<(u32, u32)>,
    /// Tags and dependency heads, once the syntax stages have run.
    pub syntax: Option<Syntax>,
}

/// The syntax layer of a [`Doc`]: one entry per token.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Syntax {
    /// Tag class of the tagger (XPOS and UPOS).
    pub tags: Vec<u16>,
    /// Head token index (in the whole document); a sentence root is its own head.
    pub heads: Vec<u32>,
    /// Dependency label index of the parser.
    pub labels: Vec<u16>,
}

impl Doc {
    /// Tokenize and sentence-split `text`.
    pub fn new(text: impl Into<String>) -> Doc {
        let text = text.into();
        let tokens = tokenize::tokenize(&text);
        let sents = sentences::split(&text, &tokens);
        Doc {
            text,
            tokens,
            sents,
            syntax: None,
        }
    }

    /// Refill this document with a new text, reusing its buffers.
    pub fn reset(&mut self, text: String) {
        self.text = text;
        tokenize::tokenize_into(&self.text, &mut self.tokens);
        sentences::split_into(&self.text, &self.tokens, &mut self.sents);
        self.syntax = None;
    }

    /// The text of token `i`.
    #[inline]
    pub fn token_text(&self, i: usize) -> &str {
        let t = &self.tokens[i];
        &self.text[t.start as usize..t.end as usize]
    }
}
