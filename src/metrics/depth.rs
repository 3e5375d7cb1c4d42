//! Syntactic tree depth per sentence: an exact histogram, so mean and
//! population variance merge exactly.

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
        if doc.syntax.is_none() {
            return;
        }
        for &(a, b) in &doc.sents {
            let heads = pipe.sentence_heads(doc, a as usize, b as usize, style);
            *self.hist.entry(tree_depth(&heads)).or_default() += 1;
        }
    }

    /// Merge histograms.
    pub fn merge(&mut self, o: &Depth) {
        for (&d, &n) in &o.hist {
            *self.hist.entry(d).or_default() += n;
        }
    }

    /// (mean, population variance).
    pub fn mean_var(&self) -> (f64, f64) {
        let n: u64 = self.hist.values().sum();
        if n == 0 {
            return (0.0, 0.0);
        }
        let s: u128 = self.hist.iter().map(|(&d, &c)| d as u128 * c as u128).sum();
        let s2: u128 = self
            .hist
            .iter()
            .map(|(&d, &c)| (d as u128) * (d as u128) * c as u128)
            .sum();
        let n = n as u128;
        (
            (s as f64) / n as f64,
            (n * s2 - s * s) as f64 / (n * n) as f64,
        )
    }
}
