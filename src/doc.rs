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

/// A whitespace-delimited chunk of [`Doc::text`] (the pieces of Python's
/// `str.split()`): the tokenizer splits chunks into tokens, and textstat's
/// word count is over chunks, so both read the one scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Chunk {
    /// Byte offset of the first byte.
    pub start: u32,
    /// Byte offset one past the last byte.
    pub end: u32,
    /// What the chunk is made of: the `Chunk::` flag constants.
    pub flags: u8,
    /// The whitespace after it.
    pub gap: Gap,
}

impl Chunk {
    /// Every byte is ASCII.
    pub const ASCII: u8 = 1;
    /// Every byte is an ASCII letter or digit.
    pub const ALNUM: u8 = 2;
    /// Some byte is an ASCII letter.
    pub const ANY_ALPHA: u8 = 4;
    /// Every byte is an ASCII letter.
    pub const ALPHA: u8 = 8;
    /// Every byte but the last is an ASCII letter.
    pub const ALPHA_BUT_LAST: u8 = 16;

    /// Whether all of `flags` are set.
    #[inline]
    pub fn is(&self, flags: u8) -> bool {
        self.flags & flags == flags
    }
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
    /// Whitespace-delimited chunks in text order.
    pub chunks: Vec<Chunk>,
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
        let mut chunks = Vec::new();
        tokenize::chunks_into(&text, &mut chunks);
        let mut tokens = Vec::with_capacity(text.len() / 4 + 1);
        tokenize::tokenize_chunks_into(&text, &chunks, &mut tokens);
        let sents = sentences::split(&text, &tokens);
        Doc {
            text,
            chunks,
            tokens,
            sents,
            syntax: None,
        }
    }

    /// Refill this document with a new text, reusing its buffers.
    pub fn reset(&mut self, text: String) {
        self.text = text;
        self.retokenize();
    }

    /// Refill this document with a copy of `text`, reusing every buffer
    /// (the text's included).
    pub fn reset_from(&mut self, text: &str) {
        self.text.clear();
        self.text.push_str(text);
        self.retokenize();
    }

    fn retokenize(&mut self) {
        tokenize::chunks_into(&self.text, &mut self.chunks);
        tokenize::tokenize_chunks_into(&self.text, &self.chunks, &mut self.tokens);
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
