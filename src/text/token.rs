//! The token types the tokenizer produces and [`crate::doc::Doc`] holds:
//! byte spans of an item's text with the whitespace that follows each.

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

/// A whitespace-delimited chunk of the item text ([`crate::doc::Doc::text`]) (the pieces of Python's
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

/// One token: a byte span of the item text ([`crate::doc::Doc::text`]).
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
