//! Transition-based dependency parser: arc-hybrid, greedy, averaged
//! perceptron, trained with a dynamic oracle (Goldberg & Nivre 2013) so it
//! learns to recover from its own mistakes.
//!
//! The configuration is a stack, a buffer and a ROOT token after the last
//! word. Transitions: SHIFT; LEFT-l (s0 ← b0 with label l); RIGHT-l
//! (s1 → s0). Non-projective gold trees are projectivized (arcs lifted to
//! the head's head) for training. Features follow Zhang & Nivre (2011):
//! words, tags, children, labels, distance and valency around s0, s1, s2,
//! b0, b1, b2; with word classes ([`super::clusters`]), also the classes
//! of s0, s1, b0, b1 and their pairs with tags and words (Koo, Carreras &
//! Collins 2008).

use std::time::Instant;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};

use crate::syntax::clusters::Clusters;
use crate::syntax::conllu::Sentence;
use crate::syntax::perceptron::{argmax, argmax_fixed, feat, hash_str, mix, Model, Trainer};

const NONE: usize = usize::MAX;

/// A trained parser.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Parser {
    /// Dependency labels; index 0 is `root`.
    pub labels: Vec<String>,
    model: Model,
    /// Word classes of the cluster features (empty: none).
    clusters: Clusters,
}

/// One parse: head index per word (the root points at itself) and label.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Parse {
    /// Head of each word (0-based; a root is its own head).
    pub heads: Vec<usize>,
    /// Label index of each word.
    pub labels: Vec<u16>,
}

struct State {
    n: usize,
    stack: Vec<usize>,
    b: usize,
    heads: Vec<usize>,
    labels: Vec<u16>,
    /// Left dependents of each word, the latest (leftmost) first.
    lefts: Vec<Kids>,
    /// Right dependents of each word, the latest (rightmost) first.
    rights: Vec<Kids>,
}

/// The two most recent dependents on one side of a word, and how many it
/// has (the features read no more than that).
#[derive(Debug, Clone, Copy)]
struct Kids {
    last: [usize; 2],
    len: usize,
}

impl Kids {
    const NONE: Kids = Kids {
        last: [NONE; 2],
        len: 0,
    };
    fn push(&mut self, d: usize) {
        self.last = [d, self.last[0]];
        self.len += 1;
    }
}

#[inline]
fn move_of(c: usize) -> (usize, usize) {
    if c == 0 {
        (0, 0)
    } else {
        (2 - (c % 2), (c - 1) / 2)
    }
}

impl State {
    fn new(n: usize) -> State {
        State {
            n,
            stack: Vec::with_capacity(n),
            b: 0,
            heads: vec![NONE; n + 1],
            labels: vec![0; n + 1],
            lefts: vec![Kids::NONE; n + 1],
            rights: vec![Kids::NONE; n + 1],
        }
    }
    fn done(&self) -> bool {
        self.stack.is_empty() && self.b >= self.n
    }
    fn s(&self, k: usize) -> usize {
        if self.stack.len() > k {
            self.stack[self.stack.len() - 1 - k]
        } else {
            NONE
        }
    }
    fn add_arc(&mut self, h: usize, d: usize, l: u16) {
        self.heads[d] = h;
        self.labels[d] = l;
        // left dependents arrive right to left, right dependents left to
        // right: the latest on each side is the outermost so far
        if d < h {
            debug_assert!(self.lefts[h].len == 0 || self.lefts[h].last[0] > d);
            self.lefts[h].push(d);
        } else {
            debug_assert!(self.rights[h].len == 0 || self.rights[h].last[0] < d);
            self.rights[h].push(d);
        }
    }
    /// (shift, left, right) validity.
    fn valid(&self) -> (bool, bool, bool) {
        (
            self.b < self.n,
            !self.stack.is_empty(),
            self.stack.len() >= 2,
        )
    }
    /// The move when it is the only valid one (then nothing needs
    /// scoring): SHIFT on an empty stack, LEFT-root when only the last
    /// word is left.
    fn only_move(&self) -> Option<usize> {
        if self.stack.is_empty() {
            Some(0)
        } else if self.b == self.n && self.stack.len() == 1 {
            Some(1)
        } else {
            None
        }
    }
    fn apply(&mut self, c: usize) {
        let (m, l) = move_of(c);
        match m {
            0 => {
                self.stack.push(self.b);
                self.b += 1;
            }
            1 => {
                let s0 = self.stack.pop().unwrap();
                self.add_arc(self.b, s0, l as u16);
            }
            _ => {
                let s0 = self.stack.pop().unwrap();
                let s1 = *self.stack.last().unwrap();
                self.add_arc(s1, s0, l as u16);
            }
        }
    }
}

/// Lift non-projective arcs to the head's head until the tree is
/// projective. `heads` uses `n` for the root.
pub fn projectivize(heads: &mut [usize]) {
    let n = heads.len();
    let dominates = |heads: &[usize], h: usize, mut d: usize| {
        let mut steps = 0;
        while d != n && steps <= n {
            if d == h {
                return true;
            }
            d = heads[d];
            steps += 1;
        }
        h == n
    };
    loop {
        let mut changed = false;
        // the shortest non-projective arc first
        let mut worst: Option<(usize, usize)> = None;
        for d in 0..n {
            let h = heads[d];
            if h == n {
                continue;
            }
            let (a, b) = if h < d { (h, d) } else { (d, h) };
            if (a + 1..b).any(|k| !dominates(heads, h, k)) {
                let len = b - a;
                if worst.is_none_or(|(_, l)| len < l) {
                    worst = Some((d, len));
                }
            }
        }
        if let Some((d, _)) = worst {
            heads[d] = heads[heads[d]];
            changed = true;
        }
        if !changed {
            break;
        }
    }
}

/// Hashed words and tags of one sentence (index `n` is ROOT).
struct Ctx {
    words: Vec<u64>,
    tags: Vec<u64>,
    /// Fine and coarse class hashes per word (`None` without clusters).
    cls: Option<Vec<[u64; 2]>>,
}

const H_NONE: u64 = 0x6e6f6e65;
const H_ROOT: u64 = 0x726f6f74;
const H_NOCLASS: u64 = 0x6e6f636c;

impl Ctx {
    fn new(words: &[&str], tags: &[&str], clusters: &Clusters) -> Ctx {
        let cls = (!clusters.map.is_empty()).then(|| {
            words
                .iter()
                .map(|w| match clusters.get(&crate::syntax::tagger::norm(w)) {
                    Some((c, f)) => [mix(f as u64 + 0xc1), mix((c as u64 + 0xc2) << 20)],
                    None => [H_NOCLASS, H_NOCLASS],
                })
                .collect()
        });
        Ctx {
            words: words.iter().map(|w| hash_norm_word(w)).collect(),
            tags: tags.iter().map(|t| hash_str(t)).collect(),
            cls,
        }
    }
    /// Fine (`k = 0`) or coarse (`k = 1`) class of position `i`.
    #[inline]
    fn c(&self, i: usize, n: usize, k: usize) -> u64 {
        match &self.cls {
            None => H_NONE,
            Some(_) if i == NONE => H_NONE,
            Some(_) if i == n => H_ROOT,
            Some(c) => c[i][k],
        }
    }
    #[inline]
    fn w(&self, i: usize, n: usize) -> u64 {
        if i == NONE {
            H_NONE
        } else if i == n {
            H_ROOT
        } else {
            self.words[i]
        }
    }
    #[inline]
    fn t(&self, i: usize, n: usize) -> u64 {
        if i == NONE {
            H_NONE
        } else if i == n {
            H_ROOT
        } else {
            self.tags[i]
        }
    }
}

fn features(st: &State, cx: &Ctx, out: &mut Vec<u64>) {
    out.clear();
    let n = st.n;
    let s0 = st.s(0);
    let s1 = st.s(1);
    let s2 = st.s(2);
    let b0 = if st.b <= n { st.b } else { NONE };
    let b1 = if st.b < n { st.b + 1 } else { NONE };
    let b2 = if st.b + 1 < n { st.b + 2 } else { NONE };
    // the k-th latest dependent: leftmost (lefts) or rightmost (rights)
    let child = |h: usize, leftside: bool, k: usize| -> usize {
        if h == NONE {
            NONE
        } else if leftside {
            st.lefts[h].last[k]
        } else {
            st.rights[h].last[k]
        }
    };
    let s0l = child(s0, true, 0);
    let s0l2 = child(s0, true, 1);
    let s0r = child(s0, false, 0);
    let s0r2 = child(s0, false, 1);
    let b0l = child(b0, true, 0);
    let b0l2 = child(b0, true, 1);
    let s1r = child(s1, false, 0);
    let lab = |i: usize| -> u64 {
        if i == NONE || st.heads[i] == NONE {
            H_NONE
        } else {
            1000 + st.labels[i] as u64
        }
    };
    let (w, t) = (|i| cx.w(i, n), |i| cx.t(i, n));
    let d = if s0 != NONE && b0 != NONE {
        (b0 - s0).min(5) as u64
    } else {
        0
    };
    let vl = |h: usize| -> u64 {
        if h == NONE {
            0
        } else {
            st.lefts[h].len.min(3) as u64
        }
    };
    let vr = |h: usize| -> u64 {
        if h == NONE {
            0
        } else {
            st.rights[h].len.min(3) as u64
        }
    };
    let (ws0, ts0, wb0, tb0) = (w(s0), t(s0), w(b0), t(b0));
    let (ws1, ts1, wb1, tb1) = (w(s1), t(s1), w(b1), t(b1));
    let (tb2, ts2) = (t(b2), t(s2));
    out.extend_from_slice(&[
        feat(0, &[]),
        // unigrams
        feat(1, &[ws0, ts0]),
        feat(2, &[ws0]),
        feat(3, &[ts0]),
        feat(4, &[wb0, tb0]),
        feat(5, &[wb0]),
        feat(6, &[tb0]),
        feat(7, &[wb1, tb1]),
        feat(8, &[wb1]),
        feat(9, &[tb1]),
        feat(10, &[w(b2), tb2]),
        feat(11, &[tb2]),
        feat(12, &[ws1, ts1]),
        feat(13, &[ws1]),
        feat(14, &[ts1]),
        feat(15, &[ts2]),
        // pairs
        feat(20, &[ws0, ts0, wb0, tb0]),
        feat(21, &[ws0, ts0, wb0]),
        feat(22, &[ws0, wb0, tb0]),
        feat(23, &[ws0, ts0, tb0]),
        feat(24, &[ts0, wb0, tb0]),
        feat(25, &[ws0, wb0]),
        feat(26, &[ts0, tb0]),
        feat(27, &[tb0, tb1]),
        feat(28, &[ts1, ts0]),
        feat(29, &[ws1, ws0]),
        feat(30, &[ts1, ws0]),
        // triples of tags
        feat(40, &[tb0, tb1, tb2]),
        feat(41, &[ts0, tb0, tb1]),
        feat(42, &[ts1, ts0, tb0]),
        feat(43, &[ts0, t(s0l), tb0]),
        feat(44, &[ts0, t(s0r), tb0]),
        feat(45, &[ts0, tb0, t(b0l)]),
        feat(46, &[ts1, t(s1r), ts0]),
        feat(47, &[ts2, ts1, ts0]),
        // distance
        feat(50, &[ws0, d]),
        feat(51, &[ts0, d]),
        feat(52, &[wb0, d]),
        feat(53, &[tb0, d]),
        feat(54, &[ws0, wb0, d]),
        feat(55, &[ts0, tb0, d]),
        // valency
        feat(60, &[ws0, vr(s0)]),
        feat(61, &[ts0, vr(s0)]),
        feat(62, &[ws0, vl(s0)]),
        feat(63, &[ts0, vl(s0)]),
        feat(64, &[wb0, vl(b0)]),
        feat(65, &[tb0, vl(b0)]),
        // children: words, tags, labels
        feat(70, &[w(s0l)]),
        feat(71, &[t(s0l)]),
        feat(72, &[lab(s0l)]),
        feat(73, &[w(s0r)]),
        feat(74, &[t(s0r)]),
        feat(75, &[lab(s0r)]),
        feat(76, &[w(b0l)]),
        feat(77, &[t(b0l)]),
        feat(78, &[lab(b0l)]),
        feat(79, &[lab(s1r)]),
        // second-order children
        feat(80, &[ts0, lab(s0l), lab(s0l2)]),
        feat(81, &[ts0, lab(s0r), lab(s0r2)]),
        feat(82, &[tb0, lab(b0l), lab(b0l2)]),
        feat(83, &[ts0, t(s0l), t(s0l2)]),
        feat(84, &[ts0, t(s0r), t(s0r2)]),
        feat(85, &[tb0, t(b0l), t(b0l2)]),
        feat(86, &[ws0, lab(s0l), lab(s0r)]),
        feat(87, &[ts0, lab(s0l), lab(s0r)]),
    ]);
    if cx.cls.is_some() {
        let c = |i, k| cx.c(i, n, k);
        let (cs0, cb0, cs1, cb1) = (c(s0, 0), c(b0, 0), c(s1, 0), c(b1, 0));
        out.extend_from_slice(&[
            feat(100, &[cs0]),
            feat(101, &[cb0]),
            feat(102, &[cs1]),
            feat(103, &[cb1]),
            feat(104, &[c(s0, 1), c(b0, 1)]),
            feat(105, &[cs0, cb0]),
            feat(106, &[cs0, tb0]),
            feat(107, &[ts0, cb0]),
            feat(108, &[cs0, wb0]),
            feat(109, &[ws0, cb0]),
            feat(110, &[cs1, cs0]),
            feat(111, &[cb0, cb1]),
            feat(112, &[cs0, cb0, d]),
            feat(113, &[c(s0, 1), c(s0l, 1), c(b0, 1)]),
            feat(114, &[c(s0, 1), c(s0r, 1), c(b0, 1)]),
        ]);
    }
}

/// Zero-cost transitions (as a predicate over classes) in the arc-hybrid
/// system, given projective gold heads (`n` = ROOT).
fn zero_cost(st: &State, gold: &[usize], gold_lab: &[u16]) -> impl Fn(usize) -> bool {
    let (vs, vl, vr) = st.valid();
    let n = st.n;
    let mut shift = vs;
    let mut leftok = vl;
    let mut rightok = vr;
    let mut left_lab: Option<u16> = None;
    let mut right_lab: Option<u16> = None;
    let s0 = st.s(0);
    let s1 = st.s(1);
    let b = st.b;
    if s0 == NONE || (vs && gold[b] == s0) {
        leftok = false;
        rightok = false;
    } else if gold[s0] == b {
        shift = false;
        rightok = false;
        left_lab = Some(gold_lab[s0]);
    } else {
        if s1 != NONE && gold[s0] == s1 {
            leftok = false;
            right_lab = Some(gold_lab[s0]);
        }
        if shift
            && st
                .stack
                .iter()
                .any(|&s| gold[s] == b || (b < n && gold[b] == s))
        {
            shift = false;
        }
        if (b + 1..n).any(|k| gold[k] == s0 || gold[s0] == k) {
            leftok = false;
            rightok = false;
        }
    }
    let at_root = b == n;
    move |c: usize| {
        let (m, l) = move_of(c);
        match m {
            0 => shift,
            1 => leftok && left_lab.is_none_or(|g| g as usize == l) && ((l == 0) == at_root),
            _ => rightok && right_lab.is_none_or(|g| g as usize == l) && l != 0,
        }
    }
}

fn valid_pred(st: &State) -> impl Fn(usize) -> bool {
    let (vs, vl, vr) = st.valid();
    let at_root = st.b == st.n;
    move |c: usize| {
        let (m, l) = move_of(c);
        match m {
            0 => vs,
            1 => vl && ((l == 0) == at_root),
            _ => vr && l != 0,
        }
    }
}

/// Per-epoch training report.
#[derive(Debug, Clone, Serialize)]
pub struct EpochScore {
    /// Epoch (1-based).
    pub epoch: usize,
    /// Dev UAS (punctuation included).
    pub dev_uas: f64,
    /// Dev LAS (punctuation included).
    pub dev_las: f64,
}

/// `hash_str(&norm_word(w))`, without building the string for short
/// ASCII words.
fn hash_norm_word(w: &str) -> u64 {
    let b = w.as_bytes();
    if b.len() > 32 || !b.is_ascii() || b.first().is_some_and(u8::is_ascii_digit) {
        return hash_str(&norm_word(w));
    }
    let mut buf = [0u8; 32];
    buf[..b.len()].copy_from_slice(b);
    buf[..b.len()].make_ascii_lowercase();
    hash_str(std::str::from_utf8(&buf[..b.len()]).expect("ASCII"))
}

/// A training or parsing input: normalized words and tags.
pub fn norm_word(w: &str) -> String {
    if w.chars().next().is_some_and(|c| c.is_ascii_digit()) {
        return "!NUM".into();
    }
    w.to_lowercase()
}

impl Parser {
    /// Parse one sentence from its words and XPOS tags.
    pub fn parse(&self, words: &[&str], tags: &[&str]) -> Parse {
        let n = words.len();
        let cx = Ctx::new(words, tags, &self.clusters);
        let mut st = State::new(n);
        let mut feats = Vec::with_capacity(80);
        let mut scores = Vec::new();
        while !st.done() {
            let c = st.only_move().unwrap_or_else(|| {
                features(&st, &cx, &mut feats);
                self.model.scores_fixed(&feats, &mut scores);
                argmax_fixed(&scores, valid_pred(&st))
                    .expect("a valid transition exists until done")
            });
            st.apply(c);
        }
        let heads = (0..n)
            .map(|i| {
                if st.heads[i] == n || st.heads[i] == NONE {
                    i
                } else {
                    st.heads[i]
                }
            })
            .collect();
        Parse {
            heads,
            labels: st.labels[..n].to_vec(),
        }
    }

    /// Number of weighted features.
    pub fn n_features(&self) -> usize {
        self.model.n_features()
    }

    /// Word classes the parser uses (empty without clusters).
    pub fn clusters(&self) -> &Clusters {
        &self.clusters
    }

    /// Train on sentences whose XPOS column holds the tags to parse from;
    /// with non-empty `clusters` the cluster features are used, and the
    /// classes are stored in the model. `epochs` of 0 is a usage error.
    #[allow(clippy::too_many_arguments)]
    pub fn train(
        train: &[Sentence],
        dev: &[Sentence],
        clusters: &Clusters,
        epochs: usize,
        seed: u64,
        prune: f32,
        mut on_epoch: impl FnMut(&EpochScore, f64),
    ) -> crate::error::Result<(Parser, Vec<EpochScore>)> {
        if epochs == 0 {
            return Err(crate::error::Error::Usage(
                "--epochs must be at least 1".into(),
            ));
        }
        let mut labels = vec!["root".to_string()];
        let mut label_of: FxHashMap<String, u16> = FxHashMap::default();
        label_of.insert("root".into(), 0);
        for s in train {
            for w in &s.words {
                if !label_of.contains_key(&w.deprel) {
                    label_of.insert(w.deprel.clone(), labels.len() as u16);
                    labels.push(w.deprel.clone());
                }
            }
        }
        // gold: projectivized heads (n = ROOT) and labels
        let golds: Vec<(Vec<usize>, Vec<u16>)> = train
            .iter()
            .map(|s| {
                let n = s.words.len();
                let mut heads: Vec<usize> = s
                    .words
                    .iter()
                    .map(|w| if w.head == 0 { n } else { w.head - 1 })
                    .collect();
                projectivize(&mut heads);
                let mut labs: Vec<u16> = s.words.iter().map(|w| label_of[&w.deprel]).collect();
                for (i, l) in labs.iter_mut().enumerate() {
                    if heads[i] == n {
                        *l = 0;
                    }
                }
                heads.push(NONE);
                labs.push(0);
                (heads, labs)
            })
            .collect();
        let n_classes = 1 + 2 * labels.len();
        let mut trainer = Trainer::new(n_classes);
        let mut order: Vec<usize> = (0..train.len()).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut feats = Vec::with_capacity(80);
        let mut scores = Vec::new();
        let mut history = Vec::new();
        let mut best: Option<(f64, Parser)> = None;
        for epoch in 1..=epochs {
            let t0 = Instant::now();
            order.shuffle(&mut rng);
            for &si in &order {
                let s = &train[si];
                let n = s.words.len();
                let forms: Vec<&str> = s.words.iter().map(|w| w.form.as_str()).collect();
                let tags: Vec<&str> = s.words.iter().map(|w| w.xpos.as_str()).collect();
                let cx = Ctx::new(&forms, &tags, clusters);
                let (gh, gl) = &golds[si];
                let mut st = State::new(n);
                while !st.done() {
                    features(&st, &cx, &mut feats);
                    trainer.scores(&feats, &mut scores);
                    let guess = argmax(&scores, valid_pred(&st)).expect("valid transition");
                    let ok = zero_cost(&st, gh, gl);
                    let best_ok = argmax(&scores, &ok);
                    trainer.tick();
                    if let Some(b) = best_ok {
                        trainer.update(b, guess, &feats);
                    }
                    // explore from the second epoch on: follow the model
                    let next = if epoch == 1 {
                        best_ok.unwrap_or(guess)
                    } else {
                        guess
                    };
                    st.apply(next);
                }
            }
            let parser = Parser {
                labels: labels.clone(),
                model: trainer.finish(prune),
                clusters: clusters.clone(),
            };
            let (uas, las) =
                parser.evaluate(dev, |s| s.words.iter().map(|w| w.xpos.clone()).collect());
            let sc = EpochScore {
                epoch,
                dev_uas: uas,
                dev_las: las,
            };
            on_epoch(&sc, t0.elapsed().as_secs_f64());
            if best.as_ref().is_none_or(|(b, _)| uas + las > *b) {
                best = Some((uas + las, parser));
            }
            history.push(sc);
        }
        Ok((best.expect("at least one epoch").1, history))
    }

    /// (UAS, LAS) with punctuation, tags given by `tags_of`. LAS compares
    /// the universal part of the label (before `:`), as CoNLL 2018 does.
    pub fn evaluate(
        &self,
        sents: &[Sentence],
        tags_of: impl Fn(&Sentence) -> Vec<String> + Sync,
    ) -> (f64, f64) {
        use rayon::prelude::*;
        let (n, u, l) = sents
            .par_iter()
            .map(|s| {
                let words: Vec<&str> = s.words.iter().map(|w| w.form.as_str()).collect();
                let tags = tags_of(s);
                let tr: Vec<&str> = tags.iter().map(String::as_str).collect();
                let p = self.parse(&words, &tr);
                let gold = s.head_indices();
                let (mut u, mut l) = (0, 0);
                for (i, &g) in gold.iter().enumerate() {
                    if p.heads[i] == g {
                        u += 1;
                        let pl = self.labels[p.labels[i] as usize]
                            .split(':')
                            .next()
                            .unwrap_or("");
                        let gl = s.words[i].deprel.split(':').next().unwrap_or("");
                        l += (pl == gl) as usize;
                    }
                }
                (words.len(), u, l)
            })
            .reduce(|| (0, 0, 0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2));
        (
            100.0 * u as f64 / n.max(1) as f64,
            100.0 * l as f64 / n.max(1) as f64,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIFT: usize = 0;
    fn left(l: usize) -> usize {
        1 + 2 * l
    }
    fn right(l: usize) -> usize {
        2 + 2 * l
    }

    #[test]
    fn word_hashes_are_those_of_the_normal_form() {
        let long = "Supercalifragilisticexpialidocious-ly";
        for w in [
            "The", "ROBOT", "pick-up", "3rd", "Café", "naïve", "", long, "x",
        ] {
            assert_eq!(hash_norm_word(w), hash_str(&norm_word(w)), "{w}");
        }
    }

    #[test]
    fn moves_round_trip() {
        assert_eq!(move_of(SHIFT), (0, 0));
        assert_eq!(move_of(left(3)), (1, 3));
        assert_eq!(move_of(right(3)), (2, 3));
    }

    #[test]
    fn lifting_makes_projective() {
        // word 2 is the root (n = 4 is ROOT); the arc 3 -> 0 spans the root
        let mut h = vec![3, 2, 4, 2];
        projectivize(&mut h);
        assert_eq!(h, vec![2, 2, 4, 2]);
    }
}
