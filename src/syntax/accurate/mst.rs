//! Maximum spanning arborescence (Chu–Liu/Edmonds) with exactly one child
//! of the root: the decoder of the `accurate` parser, which turns a dense
//! matrix of arc scores into a well-formed dependency tree.
//!
//! Node 0 is the artificial root; `scores[d][h]` is the score of the arc
//! from head `h` to dependent `d` (row = dependent, as the biaffine scorer
//! writes them). The single-root constraint is the usual reduction: every
//! root arc loses the same large constant, so the best arborescence uses as
//! few root arcs as possible (one), and among single-root trees the
//! constant does not change the order.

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

    /// The best single-root tree by enumerating every head assignment.
    fn brute(s: &[Vec<f64>]) -> f64 {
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
            if is_tree(&heads) {
                best = best.max(score(s, &heads));
            }
        }
        best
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
        // a chain 0 → 1 → 2 → 3 scored highest
        let mut s = vec![vec![0.0; 4]; 4];
        s[1][0] = 5.0;
        s[2][1] = 5.0;
        s[3][2] = 5.0;
        assert_eq!(decode(&s), vec![0, 0, 1, 2]);
    }
}
