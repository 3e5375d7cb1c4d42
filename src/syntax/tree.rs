//! Tree depth and tree styles.
//!
//! Depth is the number of nodes on the longest root-to-leaf path (a root
//! alone is 1). Two styles: `ud`, the tree as parsed (content heads), and
//! `spacy`, a deterministic conversion toward the function-head style of
//! spaCy's English parser: adpositions head their objects (`prep` → `pobj`).
//!
//! The rule set was chosen by measuring against spaCy 3.8 `en_core_web_sm`
//! on the reference corpora (`../shared/peers/results`): flipping `case`
//! alone gives the closest mean depths (sum of |Δ| over 11 corpora 1.60);
//! adding copula heads (2.50) or chained conjuncts (2.05) moves every LLM
//! corpus further from spaCy, whose statistical parser attaches such
//! material flatter than the UD conversion would suggest.

/// How trees are shaped before depth is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TreeStyle {
    /// As parsed (Universal Dependencies, content heads).
    Ud,
    /// Converted toward spaCy's English style.
    #[default]
    Spacy,
}

crate::named::command_names!(TreeStyle, "tree style", {
    Ud => "ud", "As parsed (Universal Dependencies, content heads)",
    Spacy => "spacy", "Converted toward spaCy's English style",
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

fn base(label: &str) -> &str {
    label.split(':').next().unwrap_or(label)
}

/// Convert UD heads toward spaCy's style. `labels` are UD relations,
/// `xpos` the PTB tags (to keep possessive `'s` as in spaCy).
///
/// Adpositions head their objects: the first `case` dependent of a nominal
/// takes the nominal's place and the nominal attaches to it (`prep` →
/// `pobj`), possessive `'s` excepted.
pub fn to_spacy(heads: &[usize], labels: &[&str], xpos: &[&str]) -> Vec<usize> {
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
        h[a] = if up == obj { a } else { up };
        h[obj] = a;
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
                                       // possessive 's stays a dependent: "John 's car"
        let s = to_spacy(
            &[2, 0, 2],
            &["nmod:poss", "case", "root"],
            &["NNP", "POS", "NN"],
        );
        assert_eq!(s, vec![2, 0, 2]);
        // "out of the box": only the first case marker takes over
        let s = to_spacy(
            &[3, 3, 3, 3],
            &["case", "case", "det", "root"],
            &["IN", "IN", "DT", "NN"],
        );
        assert_eq!(s, vec![0, 3, 3, 0]);
    }
}
