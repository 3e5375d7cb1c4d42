//! Tree depth and tree styles.
//!
//! Depth is the number of nodes on the longest root-to-leaf path (a root
//! alone is 1). Two styles: `ud`, the tree as parsed (content heads), and
//! `spacy`, a deterministic conversion toward the function-head style of
//! spaCy's English parser (ClearNLP dependencies):
//! - adpositions head their objects: `case` dependents become the head of
//!   their nominal (`prep` → `pobj`), possessive `'s` excepted;
//! - copulas head their predicates: the `cop` verb takes the predicate's
//!   place and its subject, auxiliaries, marker and punctuation (`attr` /
//!   `acomp`);
//! - coordination chains: each conjunct attaches to the previous one.

use clap::ValueEnum;

/// How trees are shaped before depth is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
pub enum TreeStyle {
    /// As parsed (Universal Dependencies, content heads).
    Ud,
    /// Converted toward spaCy's English style.
    #[default]
    Spacy,
}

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

fn base(label: &str) -> &str {
    label.split(':').next().unwrap_or(label)
}

/// Convert UD heads toward spaCy's style. `labels` are UD relations,
/// `xpos` the PTB tags (to keep possessive `'s` as in spaCy).
pub fn to_spacy(heads: &[usize], labels: &[&str], xpos: &[&str]) -> Vec<usize> {
    let n = heads.len();
    let mut h = heads.to_vec();
    let is_root = |h: &[usize], i: usize| h[i] == i;
    // 1. coordination chains: conj k attaches to the previous conjunct
    for head in 0..n {
        let conjs: Vec<usize> = (0..n)
            .filter(|&d| d != head && heads[d] == head && base(labels[d]) == "conj")
            .collect();
        let mut prev = head;
        for d in conjs {
            h[d] = prev;
            prev = d;
        }
    }
    // 2. adpositions head their objects
    for a in 0..n {
        if base(labels[a]) != "case" || xpos[a] == "POS" || is_root(&h, a) {
            continue;
        }
        let obj = h[a];
        // only the first case marker of the nominal takes over
        if (0..a).any(|k| h[k] == obj && base(labels[k]) == "case" && xpos[k] != "POS") {
            continue;
        }
        let up = h[obj];
        h[a] = if up == obj { a } else { up };
        h[obj] = a;
    }
    // 3. copulas head their predicates
    for c in 0..n {
        if base(labels[c]) != "cop" {
            continue;
        }
        let pred = heads[c];
        if pred == c || h[c] != pred {
            continue;
        }
        let up = h[pred];
        h[c] = if up == pred { c } else { up };
        h[pred] = c;
        for d in 0..n {
            if d != c
                && h[d] == pred
                && matches!(
                    base(labels[d]),
                    "nsubj" | "csubj" | "expl" | "aux" | "mark" | "punct"
                )
            {
                h[d] = c;
            }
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

    #[test]
    fn spacy_style() {
        // "sat on the mat": sat(root) <- obl mat; on case-> mat; the det-> mat
        let heads = [0, 3, 3, 0];
        let labels = ["root", "case", "det", "obl"];
        let xpos = ["VBD", "IN", "DT", "NN"];
        let s = to_spacy(&heads, &labels, &xpos);
        assert_eq!(s, vec![0, 0, 3, 1]); // on heads mat, sat heads on
        assert_eq!(tree_depth(&heads), 3);
        assert_eq!(tree_depth(&s), 4); // prep -> pobj -> det
                                       // "it is red": red(root) <- nsubj it, cop is
        let s = to_spacy(&[2, 2, 2], &["nsubj", "cop", "root"], &["PRP", "VBZ", "JJ"]);
        assert_eq!(s, vec![1, 1, 1]);
        // "a , b and c": conj chain
        let s = to_spacy(&[0, 0, 0, 0], &["root", "conj", "conj", "conj"], &["NN"; 4]);
        assert_eq!(s, vec![0, 0, 1, 2]);
    }
}
