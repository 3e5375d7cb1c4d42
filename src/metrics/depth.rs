//! Syntactic tree depth per sentence: an exact histogram, so mean and
//! population variance merge exactly. One item's depths (or a resample's)
//! are also kept as integer [`Moments`], which give the same mean and
//! variance by the same formula ([`mean_var`]).

use std::collections::BTreeMap;

use crate::doc::Doc;
use crate::syntax::tree::{tree_depth, TreeStyle};
use crate::syntax::Pipeline;

/// Histogram of sentence depths (nodes on the longest root-to-leaf path).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Depth {
    /// depth → sentences.
    pub hist: BTreeMap<u32, u64>,
}

impl Depth {
    /// Add the sentences of a parsed document.
    pub fn add(&mut self, doc: &Doc, pipe: &Pipeline, style: TreeStyle) {
        self.add_each(doc, pipe, style, |_| {});
    }

    /// [`Depth::add`], handing `each` the depth of every sentence added.
    pub fn add_each(
        &mut self,
        doc: &Doc,
        pipe: &Pipeline,
        style: TreeStyle,
        mut each: impl FnMut(u32),
    ) {
        if doc.syntax.is_none() {
            return;
        }
        for &(a, b) in &doc.sents {
            let heads = pipe.sentence_heads(doc, a as usize, b as usize, style);
            let d = tree_depth(&heads);
            *self.hist.entry(d).or_default() += 1;
            each(d);
        }
    }

    /// Merge histograms.
    pub fn merge(&mut self, o: &Depth) {
        for (&d, &n) in &o.hist {
            *self.hist.entry(d).or_default() += n;
        }
    }

    /// The histogram's moments.
    pub fn moments(&self) -> Moments {
        let mut m = Moments::default();
        for (&d, &c) in &self.hist {
            let d = d as u128;
            m.n += c as u128;
            m.sum += d * c as u128;
            m.sum_sq += d * d * c as u128;
        }
        m
    }

    /// (mean, population variance).
    pub fn mean_var(&self) -> (f64, f64) {
        mean_var(&self.moments())
    }
}

/// Count, sum and sum of squares of sentence depths: one item's, a
/// corpus's, or a weighted sum of items' (a bootstrap resample).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Moments {
    /// Sentences.
    pub n: u128,
    /// Σ depth.
    pub sum: u128,
    /// Σ depth².
    pub sum_sq: u128,
}

impl Moments {
    /// Add one sentence's depth.
    pub fn add(&mut self, d: u32) {
        let d = d as u128;
        self.n += 1;
        self.sum += d;
        self.sum_sq += d * d;
    }

    /// Add `w` copies of `o`.
    pub fn add_times(&mut self, o: &Moments, w: u32) {
        let w = w as u128;
        self.n += o.n * w;
        self.sum += o.sum * w;
        self.sum_sq += o.sum_sq * w;
    }
}

/// (mean, population variance) of depths with moments `m` (0, 0 without
/// sentences); the variance is exact in integers before the division.
pub fn mean_var(m: &Moments) -> (f64, f64) {
    let Moments {
        n,
        sum: s,
        sum_sq: s2,
    } = *m;
    if n == 0 {
        return (0.0, 0.0);
    }
    (
        (s as f64) / n as f64,
        (n * s2 - s * s) as f64 / (n * n) as f64,
    )
}
