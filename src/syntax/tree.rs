//! Tree depth and tree styles.
//!
//! Depth is the number of nodes on the longest root-to-leaf path (a root
//! alone is 1). Three styles:
//!
//! - `ud`: the tree as parsed (Universal Dependencies, content heads);
//! - `spacy` (the default): adpositions head their objects (`prep` →
//!   `pobj`), possessive `'s` excepted ([`to_spacy`]). This one rule was
//!   chosen by measuring the fast models' parses against spaCy 3.8
//!   `en_core_web_sm` on the reference corpora (`../shared/peers/results`):
//!   flipping `case` alone gave the closest mean depths (sum of |Δ| over
//!   11 corpora 1.60; adding copula heads 2.50, chained conjuncts 2.05).
//! - `clearnlp`: the ClearNLP scheme that spaCy's English models are
//!   trained on, in four steps ([`to_clearnlp`]):
//!   1. copulas head their clause (`attr`/`acomp`): the predicate attaches
//!      to the copula, which takes the predicate's subject, auxiliaries,
//!      markers, punctuation, clausal modifiers, clausal conjuncts and the
//!      adverbs not right before an adjectival predicate;
//!   2. adpositions head their objects, as in `spacy`;
//!   3. a preposition marking a subjectless gerund heads it (`prep` →
//!      `pcomp`: "before leaving");
//!   4. conjuncts chain (each attaches to the one before it), and a
//!      coordinator or comma before a conjunct attaches to the conjunct
//!      before it.
//!
//!   Chosen on gold trees rather than on a parser's output: spaCy run on
//!   the gold tokens of EWT dev, then checked on EWT test and Atis dev.
//!   The share of gold UD trees whose converted depth equals spaCy's is
//!   66.0 / 70.2 / 61.4 % (`spacy`: 61.2 / 64.4 / 57.5 %), and each step
//!   raises it on EWT dev (`tests/tree_style.rs`; README, "Tree styles").

/// How trees are shaped before depth is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TreeStyle {
    /// As parsed (Universal Dependencies, content heads).
    Ud,
    /// Adpositions head their objects (spaCy's `prep` → `pobj`).
    #[default]
    Spacy,
    /// The ClearNLP scheme of spaCy's English models: copulas,
    /// adpositions, gerund prepositions, chained conjuncts.
    Clearnlp,
}

crate::named::command_names!(TreeStyle, "tree style", {
    Ud => "ud", "As parsed (Universal Dependencies, content heads)",
    Spacy => "spacy", "Adpositions head their objects, toward spaCy's English style",
    Clearnlp => "clearnlp", "The ClearNLP scheme of spaCy's English models: copulas, adpositions, gerund prepositions and chained conjuncts",
});

/// Depth (in nodes) of every token; `heads[i] == i` marks a root.
/// Cycles (which a malformed input could hold) are cut.
pub fn token_depths(heads: &[usize]) -> Vec<u32> {
    let n = heads.len();
    let mut depth = vec![0u32; n];
    let mut path = Vec::new();
    for i in 0..n {
        if depth[i] != 0 {
            continue;
        }
        path.clear();
        let mut j = i;
        let base = loop {
            if depth[j] != 0 {
                break depth[j];
            }
            if heads[j] == j || heads[j] >= n || path.len() > n {
                depth[j] = 1;
                break 1;
            }
            path.push(j);
            j = heads[j];
        };
        let mut d = base;
        for &k in path.iter().rev() {
            if depth[k] == 0 {
                d += 1;
                depth[k] = d;
            } else {
                d = depth[k];
            }
        }
    }
    depth
}

/// Depth of a tree: the maximum token depth (0 for an empty sentence).
pub fn tree_depth(heads: &[usize]) -> u32 {
    token_depths(heads).into_iter().max().unwrap_or(0)
}

/// Base relation of a UD label (`nsubj:pass` → `nsubj`).
fn base(label: &str) -> &str {
    label.split(':').next().unwrap_or(label)
}

/// `heads` (a UD tree; `heads[i] == i` marks a root) in `style`: the one
/// place that maps a style to its conversion. `labels`, `upos` and `xpos`
/// are the words' relations (`root` for a root) and tags.
pub fn convert(
    style: TreeStyle,
    heads: &[usize],
    labels: &[&str],
    upos: &[&str],
    xpos: &[&str],
) -> Vec<usize> {
    match style {
        TreeStyle::Ud => heads.to_vec(),
        TreeStyle::Spacy => to_spacy(heads, labels, xpos),
        TreeStyle::Clearnlp => to_clearnlp(heads, labels, upos, xpos),
    }
}

/// Convert UD heads toward spaCy's style: adpositions head their objects
/// (the `spacy` tree style). `labels` are UD relations, `xpos` the PTB
/// tags (to keep possessive `'s` as in spaCy).
pub fn to_spacy(heads: &[usize], labels: &[&str], xpos: &[&str]) -> Vec<usize> {
    adposition_heads(heads, labels, xpos)
}

/// Convert a UD tree to the ClearNLP scheme (the `clearnlp` tree style;
/// module doc: the four steps). `heads[i] == i` marks a root; `labels` are
/// UD relations (`root` for a root), `upos` and `xpos` the words' tags.
/// The result is a head vector of the same length.
pub fn to_clearnlp(heads: &[usize], labels: &[&str], upos: &[&str], xpos: &[&str]) -> Vec<usize> {
    let h = copula_heads(heads, labels, upos);
    let h = adposition_heads(&h, labels, xpos);
    let h = gerund_prepositions(&h, labels, xpos);
    chain_conjuncts(&h, labels)
}

/// `dep` takes the place of its head `head` (whose head was `up`; a root
/// when `up == head`), and `head` attaches to `dep`: the move of every
/// function-head step.
fn take_place(h: &mut [usize], dep: usize, head: usize, up: usize) {
    h[dep] = if up == head { dep } else { up };
    h[head] = dep;
}

/// Children of every word (in order); words whose head is out of range or
/// themselves have none.
fn children(heads: &[usize]) -> Vec<Vec<usize>> {
    let mut kids = vec![Vec::new(); heads.len()];
    for (d, &h) in heads.iter().enumerate() {
        if h != d && h < heads.len() {
            kids[h].push(d);
        }
    }
    kids
}

/// Step 1: copulas head their clause.
fn copula_heads(heads: &[usize], labels: &[&str], upos: &[&str]) -> Vec<usize> {
    const CLAUSE: [&str; 10] = [
        "nsubj",
        "csubj",
        "aux",
        "mark",
        "punct",
        "expl",
        "advcl",
        "parataxis",
        "discourse",
        "vocative",
    ];
    let n = heads.len();
    let kids = children(heads);
    let mut h = heads.to_vec();
    // only a predicate's first copula takes over ("is whether it can be X")
    let mut taken = vec![false; n];
    for c in 0..n {
        let p = heads[c];
        if base(labels[c]) != "cop" || p == c || p >= n || taken[p] {
            continue;
        }
        taken[p] = true;
        take_place(&mut h, c, p, heads[p]);
        for &d in &kids[p] {
            if d == c {
                continue;
            }
            let moves = match base(labels[d]) {
                r if CLAUSE.contains(&r) => true,
                // a conjunct with a clause of its own: "X is fine and Y left"
                "conj" => {
                    matches!(upos[d], "VERB" | "AUX")
                        || kids[d]
                            .iter()
                            .any(|&e| matches!(base(labels[e]), "nsubj" | "cop" | "expl"))
                }
                // "really good" keeps its adverb; "is still available" does not
                "advmod" => !(d + 1 == p && matches!(upos[p], "ADJ" | "ADV")),
                _ => false,
            };
            if moves {
                h[d] = c;
            }
        }
    }
    h
}

/// Step 2: the first `case` dependent of a nominal takes the nominal's
/// place and the nominal attaches to it, possessive `'s` excepted.
fn adposition_heads(heads: &[usize], labels: &[&str], xpos: &[&str]) -> Vec<usize> {
    let n = heads.len();
    let is_case = |a: usize| base(labels[a]) == "case" && xpos[a] != "POS" && heads[a] != a;
    // the first case marker of each nominal takes over (linear, not per pair)
    let mut first = vec![usize::MAX; n];
    for a in (0..n).rev() {
        if is_case(a) && heads[a] < n {
            first[heads[a]] = a;
        }
    }
    let mut h = heads.to_vec();
    for a in 0..n {
        if !is_case(a) || heads[a] >= n || first[heads[a]] != a || h[a] == a {
            continue;
        }
        let obj = h[a];
        let up = h[obj];
        take_place(&mut h, a, obj, up);
    }
    h
}

/// Step 3: an `IN` marker of a gerund (`VBG`) without a subject, the
/// first marker or case word of that gerund, heads it.
fn gerund_prepositions(heads: &[usize], labels: &[&str], xpos: &[&str]) -> Vec<usize> {
    let n = heads.len();
    let kids = children(heads);
    let mut h = heads.to_vec();
    for a in 0..n {
        let v = heads[a];
        if base(labels[a]) != "mark" || xpos[a] != "IN" || v == a || v >= n || xpos[v] != "VBG" {
            continue;
        }
        let k = &kids[v];
        if k.iter()
            .any(|&e| matches!(base(labels[e]), "nsubj" | "csubj"))
        {
            continue;
        }
        let first = k
            .iter()
            .copied()
            .filter(|&e| matches!(base(labels[e]), "mark" | "case"))
            .min();
        if first != Some(a) {
            continue;
        }
        let up = h[v];
        take_place(&mut h, a, v, up);
    }
    h
}

/// Step 4: conjuncts chain, and a coordinator or comma before a conjunct
/// attaches to the conjunct before it.
fn chain_conjuncts(heads: &[usize], labels: &[&str]) -> Vec<usize> {
    let kids = children(heads);
    let mut h = heads.to_vec();
    for (first, ks) in kids.iter().enumerate() {
        let mut prev = first;
        for &c in ks.iter().filter(|&&c| base(labels[c]) == "conj") {
            h[c] = prev;
            for &d in &kids[c] {
                if d < c && matches!(base(labels[d]), "cc" | "punct") {
                    h[d] = prev;
                }
            }
            prev = c;
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depths() {
        assert_eq!(tree_depth(&[0]), 1);
        // 0 <- 1 (root) -> 2 -> 3
        assert_eq!(token_depths(&[1, 1, 1, 2]), vec![2, 1, 2, 3]);
        // a cycle is cut, never loops
        assert!(tree_depth(&[1, 0]) >= 1);
    }

    fn tags(t: &[&'static str]) -> (Vec<&'static str>, Vec<&'static str>) {
        // (UPOS, XPOS) from PTB tags, enough for the tests
        let upos = t
            .iter()
            .map(|x| match *x {
                "IN" => "ADP",
                "DT" => "DET",
                "NN" | "NNS" => "NOUN",
                "NNP" => "PROPN",
                "JJ" => "ADJ",
                "RB" => "ADV",
                "CC" => "CCONJ",
                "," | "." => "PUNCT",
                "VBZ" => "AUX",
                "PRP" => "PRON",
                "POS" => "PART",
                _ => "VERB",
            })
            .collect();
        (upos, t.to_vec())
    }

    #[test]
    fn adpositions_head_their_objects() {
        // "sat on the mat": sat(root) <- obl mat; on case-> mat; the det-> mat
        let heads = [0, 3, 3, 0];
        let labels = ["root", "case", "det", "obl"];
        let (u, x) = tags(&["VBD", "IN", "DT", "NN"]);
        let s = to_spacy(&heads, &labels, &x);
        assert_eq!(s, vec![0, 0, 3, 1]); // on heads mat, sat heads on
        assert_eq!(to_clearnlp(&heads, &labels, &u, &x), s);
        assert_eq!(tree_depth(&heads), 3);
        assert_eq!(tree_depth(&s), 4); // prep -> pobj -> det
                                       // possessive 's stays a dependent: "John 's car"
        let (u, x) = tags(&["NNP", "POS", "NN"]);
        let labels = ["nmod:poss", "case", "root"];
        let s = to_spacy(&[2, 0, 2], &labels, &x);
        assert_eq!(s, vec![2, 0, 2]);
        assert_eq!(to_clearnlp(&[2, 0, 2], &labels, &u, &x), s);
        // "out of the box": only the first case marker takes over
        let (_, x) = tags(&["IN", "IN", "DT", "NN"]);
        let s = to_spacy(&[3, 3, 3, 3], &["case", "case", "det", "root"], &x);
        assert_eq!(s, vec![0, 3, 3, 0]);
    }

    #[test]
    fn copulas_head_their_clause() {
        // "Deco is still with Caoimhe ." (UD: Caoimhe heads all)
        let heads = [4, 4, 4, 4, 4, 4];
        let labels = ["nsubj", "cop", "advmod", "case", "root", "punct"];
        let (u, x) = tags(&["NNP", "VBZ", "RB", "IN", "NNP", "."]);
        // spaCy: is(root) <- Deco, still, with, . ; with <- Caoimhe
        let s = to_clearnlp(&heads, &labels, &u, &x);
        assert_eq!(s, vec![1, 1, 1, 1, 3, 1]);
        // "it is really good": the adverb right before the adjective stays
        let (u, x) = tags(&["PRP", "VBZ", "RB", "JJ"]);
        let s = to_clearnlp(&[3, 3, 3, 3], &["nsubj", "cop", "advmod", "root"], &u, &x);
        assert_eq!(s, vec![1, 1, 3, 1]);
        // two copulas of one predicate: the first takes over, one root stays
        // ("it is to be done": UD done heads both)
        let (u, x) = tags(&["PRP", "VBZ", "TO", "VB", "VBN"]);
        let labels = ["nsubj", "cop", "mark", "cop", "root"];
        let s = to_clearnlp(&[4, 4, 4, 4, 4], &labels, &u, &x);
        assert_eq!(s, vec![1, 1, 1, 4, 1]);
    }

    #[test]
    fn gerund_prepositions_head_the_gerund() {
        // "left before eating": UD eating -advcl-> left, before -mark-> eating
        let (u, x) = tags(&["VBD", "IN", "VBG"]);
        let s = to_clearnlp(&[0, 2, 0], &["root", "mark", "advcl"], &u, &x);
        assert_eq!(s, vec![0, 0, 1]); // before -> left, eating -> before
                                      // a gerund with a subject keeps its marker: "left before he eating"
        let (u, x) = tags(&["VBD", "IN", "PRP", "VBG"]);
        let s = to_clearnlp(&[0, 3, 3, 0], &["root", "mark", "nsubj", "advcl"], &u, &x);
        assert_eq!(s, vec![0, 3, 3, 0]);
    }

    #[test]
    fn conjuncts_chain() {
        // "apples , pears and plums": UD pears, plums -> apples; , -> pears; and -> plums
        let heads = [0, 2, 0, 4, 0];
        let labels = ["root", "punct", "conj", "cc", "conj"];
        let (u, x) = tags(&["NNS", ",", "NNS", "CC", "NNS"]);
        let s = to_clearnlp(&heads, &labels, &u, &x);
        // spaCy: pears -> apples, plums -> pears, "," -> apples, "and" -> pears
        assert_eq!(s, vec![0, 0, 0, 2, 2]);
        assert_eq!(tree_depth(&heads), 3);
        assert_eq!(tree_depth(&s), 3);
    }
}
