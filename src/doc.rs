//! The document type that flows through every stage.
//!
//! A [`Doc`] holds one corpus item's text, its tokens (byte spans with the
//! whitespace that follows each), its sentence bounds and, once the syntax
//! stages have run, tags and heads. Metrics read a `Doc`; they never
//! tokenize again.

pub use crate::text::token::{Chunk, Gap, Token, TokenKind};
use crate::text::{sentences, tokenize};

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
