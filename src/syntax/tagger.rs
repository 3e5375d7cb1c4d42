//! Greedy averaged-perceptron POS tagger predicting XPOS and UPOS jointly.
//!
//! Classes are the (XPOS, UPOS) pairs seen in training. Features: the word,
//! affixes, shape, neighbouring words and their affixes and shapes, the two
//! previous predicted tags and their combinations with the word, and the
//! coarse and fine word classes ([`super::clusters`]) of the word and its
//! neighbours when the tagger was trained with clusters. Frequent
//! unambiguous words are tagged from a tag dictionary, and backticks as
//! the opening quote (see `is_backticks`).

use std::time::Instant;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};

use crate::syntax::clusters::Clusters;
use crate::syntax::conllu::Sentence;
use crate::syntax::perceptron::{argmax, argmax_fixed, feat, hash_str, mix, Model, Trainer};
use crate::syntax::xpos;

/// A trained tagger.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Tagger {
    /// (XPOS, UPOS) per class.
    pub classes: Vec<(String, String)>,
    tagdict: FxHashMap<String, u16>,
    /// Hash of each class's XPOS (the previous-tag features).
    class_hash: Vec<u64>,
    model: Model,
    /// Word classes of the cluster features (empty: none).
    clusters: Clusters,
    /// `tagdict` and `clusters` keyed by hash, built on first use.
    #[serde(skip)]
    lookup: std::sync::OnceLock<Lookup>,
}

/// The tag dictionary and the word classes keyed by the hashes the
/// features use (the form's and the normal form's), so that tagging looks
/// a word up without hashing or comparing its string again. Two words
/// with one 64-bit hash would share an entry, as they would share every
/// feature.
#[derive(Debug, Clone, Default)]
struct Lookup {
    tagdict: FxHashMap<u64, u16>,
    classes: FxHashMap<u64, (u16, u16)>,
}

impl Lookup {
    fn new(tagdict: &FxHashMap<String, u16>, clusters: &Clusters) -> Lookup {
        Lookup {
            tagdict: tagdict.iter().map(|(w, &c)| (hash_str(w), c)).collect(),
            classes: clusters
                .map
                .iter()
                .map(|(w, &c)| (hash_str(w), c))
                .collect(),
        }
    }
}

/// Per-token hashed strings the features use.
#[derive(Clone, Copy)]
struct Tok {
    raw: u64,
    norm: u64,
    shape: u64,
    suf: [u64; 4],
    pre: [u64; 3],
    /// Coarse and fine word class (a fixed "none" hash without one).
    cl: [u64; 2],
}

/// The tagger's normal form of a word: lowercased, digits as `0`, long
/// numbers as `!DIGITS` (the key of the word features and the clusters).
pub fn norm(w: &str) -> String {
    if w.chars().next().is_some_and(|c| c.is_ascii_digit()) {
        let s: String = w
            .chars()
            .map(|c| if c.is_ascii_digit() { '0' } else { c })
            .collect();
        return if s.len() > 6 { "!DIGITS".into() } else { s };
    }
    w.to_lowercase()
}

/// Word shape: X x d for upper, lower, digit, other characters kept; runs
/// collapsed.
pub fn shape(w: &str) -> String {
    let mut out = String::new();
    let mut last = '\0';
    for c in w.chars() {
        let s = if c.is_uppercase() {
            'X'
        } else if c.is_lowercase() {
            'x'
        } else if c.is_numeric() {
            'd'
        } else {
            c
        };
        if s != last {
            out.push(s);
            last = s;
        }
    }
    out
}

fn suffix(s: &str, n: usize) -> &str {
    let start = s.char_indices().rev().nth(n - 1).map_or(0, |(i, _)| i);
    &s[start..]
}

fn prefix(s: &str, n: usize) -> &str {
    let end = s.char_indices().nth(n).map_or(s.len(), |(i, _)| i);
    &s[..end]
}

fn edge(name: &str) -> Tok {
    let h = hash_str(name);
    Tok {
        raw: h,
        norm: h,
        shape: h,
        suf: [h; 4],
        pre: [h; 3],
        cl: [h; 2],
    }
}

/// The sentence-edge tokens `-START-` and `-END-`.
fn edges() -> &'static (Tok, Tok) {
    static EDGES: std::sync::OnceLock<(Tok, Tok)> = std::sync::OnceLock::new();
    EDGES.get_or_init(|| (edge("-START-"), edge("-END-")))
}

fn features(toks: &[Tok], i: usize, p1: u64, p2: u64, with_clusters: bool, out: &mut Vec<u64>) {
    out.clear();
    let &(start, end) = edges();
    let get = |j: isize| -> Tok {
        if j < 0 {
            start
        } else if j as usize >= toks.len() {
            end
        } else {
            toks[j as usize]
        }
    };
    let w = toks[i];
    let i = i as isize;
    let (m1, m2, n1, n2) = (get(i - 1), get(i - 2), get(i + 1), get(i + 2));
    let first = if i == 0 { 1 } else { 2 };
    out.extend_from_slice(&[
        feat(0, &[]),
        feat(1, &[w.norm]),
        feat(2, &[w.suf[0]]),
        feat(3, &[w.suf[1]]),
        feat(4, &[w.suf[2]]),
        feat(5, &[w.suf[3]]),
        feat(6, &[w.pre[0]]),
        feat(7, &[w.pre[1]]),
        feat(8, &[w.pre[2]]),
        feat(9, &[w.shape]),
        feat(10, &[w.raw]),
        feat(11, &[p1]),
        feat(12, &[p2]),
        feat(13, &[p1, p2]),
        feat(14, &[p1, w.norm]),
        feat(15, &[m1.norm]),
        feat(16, &[m1.suf[2]]),
        feat(17, &[m2.norm]),
        feat(18, &[n1.norm]),
        feat(19, &[n1.suf[2]]),
        feat(20, &[n2.norm]),
        feat(21, &[m1.norm, w.norm]),
        feat(22, &[w.norm, n1.norm]),
        feat(23, &[m1.shape, w.shape, n1.shape]),
        feat(24, &[p1, n1.norm]),
        feat(25, &[n1.shape]),
        feat(26, &[n1.suf[1]]),
        feat(27, &[first, w.shape]),
        feat(28, &[n2.suf[2]]),
        feat(29, &[p1, w.suf[2]]),
    ]);
    if with_clusters {
        out.extend_from_slice(&[
            feat(30, &[w.cl[0]]),
            feat(31, &[w.cl[1]]),
            feat(32, &[m1.cl[1]]),
            feat(33, &[n1.cl[1]]),
            feat(34, &[n2.cl[0]]),
            feat(35, &[p1, w.cl[1]]),
            feat(36, &[w.cl[1], n1.cl[1]]),
            feat(37, &[m1.cl[0], w.cl[0], n1.cl[0]]),
            feat(38, &[w.cl[1], w.suf[2]]),
        ]);
    }
}

/// Class hash of a word without a class (and of every word without clusters).
const NO_CLASS: [u64; 2] = [0x6e6f_636c_6173_7301, 0x6e6f_636c_6173_7302];

fn prepare(words: &[&str], classes: &FxHashMap<u64, (u16, u16)>) -> Vec<Tok> {
    words
        .iter()
        .map(|w| {
            let n = norm(w);
            let norm = hash_str(&n);
            // No lookup on the hot path of a tagger trained without clusters.
            let class = if classes.is_empty() {
                None
            } else {
                classes.get(&norm)
            };
            let cl = class.map_or(NO_CLASS, |&(a, b)| {
                [mix(a as u64 + 0x51), mix((b as u64) << 20 ^ 0x5e)]
            });
            Tok {
                raw: hash_str(w),
                norm,
                shape: hash_str(&shape(w)),
                suf: [1, 2, 3, 4].map(|k| hash_str(suffix(&n, k))),
                pre: [1, 2, 3].map(|k| hash_str(prefix(&n, k))),
                cl,
            }
        })
        .collect()
}

/// Per-epoch report of training.
#[derive(Debug, Clone, Serialize)]
pub struct EpochScore {
    /// Epoch (1-based).
    pub epoch: usize,
    /// Training accuracy (joint tag) during the epoch.
    pub train_acc: f64,
    /// Dev UPOS accuracy.
    pub dev_upos: f64,
    /// Dev XPOS accuracy.
    pub dev_xpos: f64,
}

/// Whether `w` is one or more backticks: PTB's opening quote (`` ` ``,
/// ` `` `), and Markdown's code delimiter. The treebanks have 3 of them
/// (EWT), so a learned tagger guesses their tag; the few in training are
/// all `PUNCT`/` `` `, and so is every one here.
fn is_backticks(w: &str) -> bool {
    !w.is_empty() && w.bytes().all(|b| b == b'`')
}

impl Tagger {
    /// The class of PTB's opening quote (` `` `, `PUNCT`), if trained.
    fn opening_quote(&self) -> Option<u16> {
        self.classes
            .iter()
            .position(|(x, u)| x == "``" && u == "PUNCT")
            .map(|c| c as u16)
    }

    /// Tag a sentence: class indices.
    pub fn tag(&self, words: &[&str]) -> Vec<u16> {
        let lookup = self
            .lookup
            .get_or_init(|| Lookup::new(&self.tagdict, &self.clusters));
        let toks = prepare(words, &lookup.classes);
        let with_clusters = !self.clusters.map.is_empty();
        // the previous tags before the first word: the start token's hash
        let start = edges().0.raw;
        let mut out: Vec<u16> = Vec::with_capacity(words.len());
        let mut feats = Vec::with_capacity(32);
        let mut scores = Vec::with_capacity(self.classes.len());
        for i in 0..toks.len() {
            if let Some(&c) = lookup.tagdict.get(&toks[i].raw) {
                out.push(c);
                continue;
            }
            if let Some(c) = is_backticks(words[i])
                .then(|| self.opening_quote())
                .flatten()
            {
                out.push(c);
                continue;
            }
            let p1 = if i >= 1 {
                self.class_hash[out[i - 1] as usize]
            } else {
                start
            };
            let p2 = if i >= 2 {
                self.class_hash[out[i - 2] as usize]
            } else {
                start
            };
            features(&toks, i, p1, p2, with_clusters, &mut feats);
            self.model.scores_fixed(&feats, &mut scores);
            out.push(argmax_fixed(&scores, |_| true).unwrap_or(0) as u16);
        }
        out
    }

    /// XPOS of a class.
    pub fn xpos(&self, c: u16) -> &str {
        &self.classes[c as usize].0
    }

    /// UPOS of a class.
    pub fn upos(&self, c: u16) -> &str {
        &self.classes[c as usize].1
    }

    /// Number of weighted features.
    pub fn n_features(&self) -> usize {
        self.model.n_features()
    }

    /// (UPOS, XPOS) accuracy on gold-tokenized sentences; XPOS over the
    /// words that have one.
    pub fn evaluate(&self, sents: &[Sentence]) -> (f64, f64) {
        use rayon::prelude::*;
        let (n, u, x, nx) = sents
            .par_iter()
            .map(|s| {
                let words: Vec<&str> = s.words.iter().map(|w| w.form.as_str()).collect();
                let tags = self.tag(&words);
                let (mut u, mut x, mut nx) = (0, 0, 0);
                for (w, &t) in s.words.iter().zip(&tags) {
                    u += (self.upos(t) == w.upos) as usize;
                    if !xpos::unknown(&w.xpos) {
                        nx += 1;
                        x += (self.xpos(t) == w.xpos) as usize;
                    }
                }
                (s.words.len(), u, x, nx)
            })
            .reduce(
                || (0, 0, 0, 0),
                |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2, a.3 + b.3),
            );
        (
            100.0 * u as f64 / n.max(1) as f64,
            100.0 * x as f64 / nx.max(1) as f64,
        )
    }

    /// Word classes the tagger uses (empty without clusters).
    pub fn clusters(&self) -> &Clusters {
        &self.clusters
    }

    /// Train on `train`, scoring `dev` after each epoch; the epoch with the
    /// best dev XPOS+UPOS is kept. A word whose XPOS is unknown (`_`, see
    /// [`crate::syntax::xpos`]) adds no class and no tag-dictionary count,
    /// and its target is the best-scoring class of its gold UPOS, so only
    /// its UPOS is learned from it. With non-empty `clusters` the cluster
    /// features are used, and the classes are stored in the model.
    /// `epochs` of 0 is a usage error.
    #[allow(clippy::too_many_arguments)]
    pub fn train(
        train: &[Sentence],
        dev: &[Sentence],
        clusters: &Clusters,
        epochs: usize,
        seed: u64,
        prune: f32,
        mut on_epoch: impl FnMut(&EpochScore, f64),
    ) -> crate::error::Result<(Tagger, Vec<EpochScore>)> {
        if epochs == 0 {
            return Err(crate::error::Error::Usage(
                "--epochs must be at least 1".into(),
            ));
        }
        // classes and tag dictionary
        let mut class_of: FxHashMap<(String, String), u16> = FxHashMap::default();
        let mut classes = Vec::new();
        let mut counts: FxHashMap<&str, FxHashMap<u16, u32>> = FxHashMap::default();
        for s in train {
            for w in s.words.iter().filter(|w| !xpos::unknown(&w.xpos)) {
                let key = (w.xpos.clone(), w.upos.clone());
                let c = *class_of.entry(key.clone()).or_insert_with(|| {
                    classes.push(key);
                    (classes.len() - 1) as u16
                });
                *counts
                    .entry(w.form.as_str())
                    .or_default()
                    .entry(c)
                    .or_default() += 1;
            }
        }
        let mut tagdict = FxHashMap::default();
        for (w, cs) in &counts {
            let total: u32 = cs.values().sum();
            let (&best, &n) = cs
                .iter()
                .max_by_key(|(c, n)| (**n, std::cmp::Reverse(**c)))
                .unwrap();
            if total >= 20 && n as f64 / total as f64 >= 0.995 {
                tagdict.insert(w.to_string(), best);
            }
        }
        let class_hash: Vec<u64> = classes.iter().map(|(x, _)| hash_str(x)).collect();
        // the previous tags before the first word: the start token's hash
        let start = edges().0.raw;
        let mut trainer = Trainer::new(classes.len());
        let with_clusters = !clusters.map.is_empty();
        // training looks words up as tagging does
        let lookup = Lookup::new(&tagdict, clusters);
        let mut order: Vec<usize> = (0..train.len()).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut feats = Vec::with_capacity(32);
        let mut scores = Vec::new();
        let mut history = Vec::new();
        let mut best: Option<(f64, Tagger)> = None;
        for epoch in 1..=epochs {
            let t0 = Instant::now();
            order.shuffle(&mut rng);
            let (mut correct, mut total) = (0usize, 0usize);
            for &si in &order {
                let s = &train[si];
                let words: Vec<&str> = s.words.iter().map(|w| w.form.as_str()).collect();
                let toks = prepare(&words, &lookup.classes);
                let mut prev: Vec<u16> = Vec::with_capacity(words.len());
                for (i, w) in s.words.iter().enumerate() {
                    let known = class_of.get(&(w.xpos.clone(), w.upos.clone())).copied();
                    if let Some(&c) = lookup.tagdict.get(&toks[i].raw) {
                        prev.push(c);
                        continue;
                    }
                    let p1 = if i >= 1 {
                        class_hash[prev[i - 1] as usize]
                    } else {
                        start
                    };
                    let p2 = if i >= 2 {
                        class_hash[prev[i - 2] as usize]
                    } else {
                        start
                    };
                    features(&toks, i, p1, p2, with_clusters, &mut feats);
                    trainer.scores(&feats, &mut scores);
                    let guess = argmax(&scores, |_| true).unwrap_or(0);
                    // XPOS unknown: the best class of the gold UPOS is the target
                    let gold = match known {
                        Some(c) => c as usize,
                        None => argmax(&scores, |c| classes[c].1 == w.upos).unwrap_or(guess),
                    };
                    trainer.tick();
                    trainer.update(gold, guess, &feats);
                    correct += (guess == gold) as usize;
                    total += 1;
                    prev.push(guess as u16);
                }
            }
            let tagger = Tagger {
                classes: classes.clone(),
                tagdict: tagdict.clone(),
                class_hash: class_hash.clone(),
                model: trainer.finish(prune),
                clusters: clusters.clone(),
                lookup: lookup.clone().into(),
            };
            let (du, dx) = tagger.evaluate(dev);
            let score = EpochScore {
                epoch,
                train_acc: 100.0 * correct as f64 / total.max(1) as f64,
                dev_upos: du,
                dev_xpos: dx,
            };
            on_epoch(&score, t0.elapsed().as_secs_f64());
            // without dev data the last epoch is kept
            if dev.is_empty() || best.as_ref().is_none_or(|(b, _)| du + dx > *b) {
                best = Some((du + dx, tagger));
            }
            history.push(score);
        }
        Ok((best.expect("at least one epoch").1, history))
    }
}
