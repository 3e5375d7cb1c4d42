//! The tree decoders of the `accurate` parser, which turn a dense matrix
//! of arc scores into a well-formed dependency tree with exactly one child
//! of the root (the model's `decoder` picks one):
//!
//! - [`decode`]: the maximum spanning arborescence (Chu–Liu/Edmonds), the
//!   best tree of any shape;
//! - [`decode_projective`]: the best projective tree (Eisner 1996), no arc
//!   crossing another.
//!
//! Node 0 is the artificial root; `scores[d][h]` is the score of the arc
//! from head `h` to dependent `d` (row = dependent, as the biaffine scorer
//! writes them). For Chu–Liu/Edmonds the single-root constraint is the
//! usual reduction: every root arc loses the same large constant, so the
//! best arborescence uses as few root arcs as possible (one), and among
//! single-root trees the constant does not change the order. Eisner's
//! charts leave the root out and give it one child at the end.

/// Heads of the best tree: `heads[d]` for `d` in `1..n` (`heads[0]` is 0),
/// with exactly one `d` whose head is 0. `scores` is square, `n ≥ 2`;
/// non-finite scores count as forbidden arcs (a tree always exists, since
/// the root arcs are taken as finite).
pub fn decode(scores: &[Vec<f64>]) -> Vec<usize> {
    let n = scores.len();
    if n <= 1 {
        return vec![0; n];
    }
    let finite = |v: f64| if v.is_finite() { v } else { -1e30 };
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for row in scores.iter().skip(1) {
        for &v in row {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    // more than any difference between two trees' scores
    let penalty = if hi >= lo {
        (hi - lo + 1.0) * n as f64
    } else {
        1.0
    };
    let s: Vec<Vec<f64>> = (0..n)
        .map(|d| {
            (0..n)
                .map(|h| {
                    if d == 0 || h == d {
                        f64::NEG_INFINITY
                    } else if h == 0 {
                        if scores[d][0].is_finite() {
                            scores[d][0] - penalty
                        } else {
                            -1e30 - penalty
                        }
                    } else if scores[d][h].is_finite() {
                        finite(scores[d][h])
                    } else {
                        f64::NEG_INFINITY
                    }
                })
                .collect()
        })
        .collect();
    let mut heads = chu_liu_edmonds(&s);
    heads[0] = 0;
    heads
}

/// Heads of the best *projective* tree (Eisner 1996), in the form of
/// [`decode`]: exactly one word takes the root, and no arc crosses
/// another. `scores` is as for [`decode`]; non-finite scores count as the
/// worst arcs. O(n³) time, O(n²) memory; ties go to the first split.
pub fn decode_projective(scores: &[Vec<f64>]) -> Vec<usize> {
    let n = scores.len();
    if n <= 1 {
        return vec![0; n];
    }
    let arc = |h: usize, d: usize| {
        let v = scores[d][h];
        if v.is_finite() {
            v
        } else {
            -1e30
        }
    };
    // charts over the words 1..n (the root is added at the end, with one
    // child); index i * n + j for the span i..=j
    // cr: complete, head i; cl: complete, head j;
    // ir: incomplete, arc i → j; il: incomplete, arc j → i
    let idx = |i: usize, j: usize| i * n + j;
    let neg = f64::NEG_INFINITY;
    let (mut cr, mut cl) = (vec![neg; n * n], vec![neg; n * n]);
    let (mut ir, mut il) = (vec![neg; n * n], vec![neg; n * n]);
    // split points, for reading the tree back (both incomplete spans of
    // i..=j split at the same point)
    let (mut bcr, mut bcl, mut bi) = (
        vec![0usize; n * n],
        vec![0usize; n * n],
        vec![0usize; n * n],
    );
    for i in 1..n {
        cr[idx(i, i)] = 0.0;
        cl[idx(i, i)] = 0.0;
    }
    for w in 1..n - 1 {
        for i in 1..n - w {
            let (j, x) = (i + w, idx(i, i + w));
            let (best, k) = best_of(i..j, |k| cr[idx(i, k)] + cl[idx(k + 1, j)]);
            ir[x] = best + arc(i, j);
            il[x] = best + arc(j, i);
            bi[x] = k;
            (cr[x], bcr[x]) = best_of(i + 1..=j, |k| ir[idx(i, k)] + cr[idx(k, j)]);
            (cl[x], bcl[x]) = best_of(i..j, |k| cl[idx(i, k)] + il[idx(k, j)]);
        }
    }
    // the root's one child r: its left span 1..=r and right span r..n-1
    let (_, root) = best_of(1..n, |r| cl[idx(1, r)] + cr[idx(r, n - 1)] + arc(0, r));
    let mut heads = vec![0usize; n];
    // (kind, i, j): 0 cr, 1 cl, 2 ir, 3 il
    let mut todo = vec![(1u8, 1, root), (0u8, root, n - 1)];
    while let Some((kind, i, j)) = todo.pop() {
        if i == j {
            continue;
        }
        let x = idx(i, j);
        match kind {
            0 => {
                let k = bcr[x];
                todo.push((2, i, k));
                todo.push((0, k, j));
            }
            1 => {
                let k = bcl[x];
                todo.push((1, i, k));
                todo.push((3, k, j));
            }
            _ => {
                if kind == 2 {
                    heads[j] = i;
                } else {
                    heads[i] = j;
                }
                let k = bi[x];
                todo.push((0, i, k));
                todo.push((1, k + 1, j));
            }
        }
    }
    heads[0] = 0;
    heads
}

/// The highest `f(k)` for `k` in `ks` (not empty) and the first `k` that
/// gives it.
fn best_of(ks: impl Iterator<Item = usize>, f: impl Fn(usize) -> f64) -> (f64, usize) {
    let mut best = (f64::NEG_INFINITY, usize::MAX);
    for k in ks {
        let v = f(k);
        if best.1 == usize::MAX || v > best.0 {
            best = (v, k);
        }
    }
    best
}

/// The best arborescence rooted at 0 of the dense graph `s[d][h]`
/// (`-inf` = no arc), by recursive cycle contraction (O(n³)).
fn chu_liu_edmonds(s: &[Vec<f64>]) -> Vec<usize> {
    let n = s.len();
    // best incoming arc of every node but the root
    let mut best: Vec<usize> = vec![0; n];
    for d in 1..n {
        let mut b = usize::MAX;
        for h in 0..n {
            if h != d && s[d][h] > f64::NEG_INFINITY && (b == usize::MAX || s[d][h] > s[d][b]) {
                b = h;
            }
        }
        best[d] = if b == usize::MAX { 0 } else { b };
    }
    let Some(cycle) = find_cycle(&best) else {
        return best;
    };
    let in_cycle: Vec<bool> = (0..n).map(|v| cycle.contains(&v)).collect();
    // contracted graph: the nodes outside the cycle, then the cycle as one
    let outside: Vec<usize> = (0..n).filter(|&v| !in_cycle[v]).collect();
    let m = outside.len() + 1;
    let c = m - 1;
    let mut t = vec![vec![f64::NEG_INFINITY; m]; m];
    // which original node of the cycle heads an outside dependent
    let mut from_cycle = vec![0usize; m];
    // which cycle node an outside head enters, per outside head
    let mut into_cycle = vec![0usize; m];
    for (i, &d) in outside.iter().enumerate() {
        for (j, &h) in outside.iter().enumerate() {
            t[i][j] = s[d][h];
        }
        let mut bv = f64::NEG_INFINITY;
        for &h in &cycle {
            if s[d][h] > bv {
                bv = s[d][h];
                from_cycle[i] = h;
            }
        }
        t[i][c] = bv;
    }
    for (j, &h) in outside.iter().enumerate() {
        let mut bv = f64::NEG_INFINITY;
        for &d in &cycle {
            if s[d][h] > f64::NEG_INFINITY {
                let v = s[d][h] - s[d][best[d]];
                if v > bv {
                    bv = v;
                    into_cycle[j] = d;
                }
            }
        }
        t[c][j] = bv;
    }
    let sub = chu_liu_edmonds(&t);
    let mut heads = best;
    for (i, &d) in outside.iter().enumerate() {
        if d == 0 {
            continue;
        }
        heads[d] = if sub[i] == c {
            from_cycle[i]
        } else {
            outside[sub[i]]
        };
    }
    let j = sub[c];
    heads[into_cycle[j]] = outside[j];
    heads
}

/// A cycle of the head function (node 0 is the root and has no head).
fn find_cycle(heads: &[usize]) -> Option<Vec<usize>> {
    let n = heads.len();
    // 0 unvisited, 1 on the current path, 2 done
    let mut state = vec![0u8; n];
    state[0] = 2;
    for start in 1..n {
        let mut path = Vec::new();
        let mut v = start;
        while state[v] == 0 {
            state[v] = 1;
            path.push(v);
            v = heads[v];
        }
        if state[v] == 1 {
            let at = path.iter().position(|&p| p == v).expect("on the path");
            return Some(path[at..].to_vec());
        }
        for p in path {
            state[p] = 2;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn is_tree(heads: &[usize]) -> bool {
        heads[0] == 0
            && heads.iter().skip(1).filter(|&&h| h == 0).count() == 1
            && (1..heads.len()).all(|d| heads[d] != d && heads[d] < heads.len())
            && find_cycle(heads).is_none()
    }

    fn score(s: &[Vec<f64>], heads: &[usize]) -> f64 {
        (1..heads.len()).map(|d| s[d][heads[d]]).sum()
    }

    /// No arc crosses another (the root, node 0, at the left end).
    fn is_projective(heads: &[usize]) -> bool {
        let arcs: Vec<(usize, usize)> = (1..heads.len())
            .map(|d| (heads[d].min(d), heads[d].max(d)))
            .collect();
        arcs.iter()
            .all(|&(a, b)| arcs.iter().all(|&(c, d)| !(a < c && c < b && b < d)))
    }

    /// The best single-root tree by enumerating every head assignment
    /// (projective trees only with `projective`).
    fn brute_of(s: &[Vec<f64>], projective: bool) -> f64 {
        let n = s.len();
        let mut heads = vec![0usize; n];
        let mut best = f64::NEG_INFINITY;
        let total = n.pow((n - 1) as u32);
        for code in 0..total {
            let mut c = code;
            for h in heads.iter_mut().skip(1) {
                *h = c % n;
                c /= n;
            }
            if is_tree(&heads) && (!projective || is_projective(&heads)) {
                best = best.max(score(s, &heads));
            }
        }
        best
    }

    fn brute(s: &[Vec<f64>]) -> f64 {
        brute_of(s, false)
    }

    fn random(n: usize, rng: &mut rand_chacha::ChaCha8Rng) -> Vec<Vec<f64>> {
        (0..n)
            .map(|_| (0..n).map(|_| rng.random_range(-5.0..5.0)).collect())
            .collect()
    }

    #[test]
    fn optimal_against_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for n in 2..=6 {
            for _ in 0..60 {
                let s = random(n, &mut rng);
                let h = decode(&s);
                assert!(is_tree(&h), "{h:?}");
                let (got, want) = (score(&s, &h), brute(&s));
                assert!((got - want).abs() < 1e-9, "n={n}: {got} vs {want}");
            }
        }
    }

    #[test]
    fn projective_optimal_against_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut crossing = 0;
        for n in 2..=7 {
            for _ in 0..40 {
                let s = random(n, &mut rng);
                let h = decode_projective(&s);
                assert!(is_tree(&h) && is_projective(&h), "{h:?}");
                let (got, want) = (score(&s, &h), brute_of(&s, true));
                assert!((got - want).abs() < 1e-9, "n={n}: {got} vs {want}");
                crossing += usize::from(!is_projective(&decode(&s)));
            }
        }
        // the unconstrained decoder found crossing trees, so the
        // constraint was exercised
        assert!(crossing > 10, "{crossing}");
    }

    /// Scores where the chain 0 → 1 → 2 → 3 is the best tree.
    fn chain() -> Vec<Vec<f64>> {
        let mut s = vec![vec![0.0; 4]; 4];
        s[1][0] = 5.0;
        s[2][1] = 5.0;
        s[3][2] = 5.0;
        s
    }

    #[test]
    fn projective_keeps_a_projective_best_tree_and_one_root() {
        assert_eq!(decode_projective(&chain()), vec![0, 0, 1, 2]);
        let s: Vec<Vec<f64>> = (0..6)
            .map(|_| (0..6).map(|h| if h == 0 { 10.0 } else { 0.0 }).collect())
            .collect();
        let h = decode_projective(&s);
        assert!(is_tree(&h), "{h:?}");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        for n in [10, 40, 120] {
            let h = decode_projective(&random(n, &mut rng));
            assert!(is_tree(&h) && is_projective(&h), "{h:?}");
        }
    }

    #[test]
    fn well_formed_on_large_random_matrices() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for n in [10, 40, 120] {
            for _ in 0..5 {
                let h = decode(&random(n, &mut rng));
                assert!(is_tree(&h), "{h:?}");
            }
        }
    }

    #[test]
    fn one_root_even_when_every_word_prefers_it() {
        // every word scores the root highest: only one may take it
        let n = 6;
        let s: Vec<Vec<f64>> = (0..n)
            .map(|d| {
                (0..n)
                    .map(|h| if h == 0 { 10.0 } else { (d + h) as f64 * 0.1 })
                    .collect()
            })
            .collect();
        let h = decode(&s);
        assert!(is_tree(&h));
        assert!((score(&s, &h) - brute(&s)).abs() < 1e-9);
    }

    #[test]
    fn keeps_a_tree_that_is_already_best() {
        assert_eq!(decode(&chain()), vec![0, 0, 1, 2]);
    }
}
