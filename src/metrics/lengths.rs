//! Words per sentence (sentence splitter's sentences, punctuation excluded),
//! as exact integer moments.

use crate::doc::Doc;

/// Count, sum and sum of squares of sentence lengths.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Lengths {
    /// Sentences.
    pub n: u64,
    /// Sum of words per sentence.
    pub sum: u64,
    /// Sum of squared words per sentence.
    pub sum_sq: u128,
    /// Tokens, punctuation included.
    pub tokens: u64,
}

impl Lengths {
    /// Add the sentences of a document.
    pub fn add(&mut self, doc: &Doc) {
        self.tokens += doc.tokens.len() as u64;
        for &(a, b) in &doc.sents {
            let w = doc.tokens[a as usize..b as usize]
                .iter()
                .filter(|t| !t.is_punct())
                .count() as u64;
            self.n += 1;
            self.sum += w;
            self.sum_sq += (w as u128) * (w as u128);
        }
    }

    /// Merge moments.
    pub fn merge(&mut self, o: &Lengths) {
        self.n += o.n;
        self.sum += o.sum;
        self.sum_sq += o.sum_sq;
        self.tokens += o.tokens;
    }

    /// Mean words per sentence.
    pub fn mean(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum as f64 / self.n as f64
        }
    }

    /// Population variance, computed from the integer moments.
    pub fn var_pop(&self) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let n = self.n as u128;
        let s = self.sum as u128;
        // (n·Σx² − (Σx)²) / n², exact in integers before the division
        let num = n * self.sum_sq - s * s;
        num as f64 / (n * n) as f64
    }
}
