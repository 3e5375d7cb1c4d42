//! The tree styles scored on gold trees: each gold UD tree of EWT dev, EWT
//! test and Atis dev is converted, and its depth compared with the depth of
//! spaCy's own tree over the same gold tokens
//! (`tests/fixtures/tree_style/`, made by `benches/tree_style_spacy.py`).
//! The `clearnlp` rules were chosen on EWT dev; EWT test and Atis dev are
//! the held-out check.

mod common;

use std::collections::HashMap;

use corplex::syntax::conllu;
use corplex::syntax::tree::{convert, tree_depth, TreeStyle};

/// Per style (ud, spacy, clearnlp): (share of sentences whose depth equals
/// spaCy's, mean converted depth minus spaCy's).
fn score(treebank: &str, fixture: &str) -> [(f64, f64); 3] {
    let gold = conllu::read_file(&common::shared().join("nlp").join(treebank)).unwrap();
    let path = format!(
        "{}/tests/fixtures/tree_style/{fixture}",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(&path).unwrap();
    let spacy: HashMap<&str, (usize, u32)> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("sent_id\t"))
        .map(|l| {
            let c: Vec<&str> = l.split('\t').collect();
            (c[0], (c[1].parse().unwrap(), c[2].parse().unwrap()))
        })
        .collect();
    assert_eq!(spacy.len(), gold.len(), "{fixture}: one row per sentence");
    let mut equal = [0usize; 3];
    let mut diff = [0f64; 3];
    for s in &gold {
        let id = s
            .comments
            .iter()
            .find_map(|c| c.trim().strip_prefix("sent_id = "))
            .unwrap();
        let (words, want) = spacy[id];
        assert_eq!(words, s.words.len(), "{id}: the fixture's word count");
        let heads = s.head_indices();
        let labels: Vec<&str> = s.words.iter().map(|w| w.deprel.as_str()).collect();
        let upos: Vec<&str> = s.words.iter().map(|w| w.upos.as_str()).collect();
        let xpos: Vec<&str> = s.words.iter().map(|w| w.xpos.as_str()).collect();
        for (k, style) in [TreeStyle::Ud, TreeStyle::Spacy, TreeStyle::Clearnlp]
            .into_iter()
            .enumerate()
        {
            let h = convert(style, &heads, &labels, &upos, &xpos);
            assert_is_tree(&h, id);
            let d = tree_depth(&h);
            equal[k] += (d == want) as usize;
            diff[k] += d as f64 - want as f64;
        }
    }
    let n = gold.len() as f64;
    let out = [0, 1, 2].map(|k| (equal[k] as f64 / n, diff[k] / n));
    eprintln!("{treebank}: (equal share, mean Δ) ud / spacy / clearnlp {out:?}");
    out
}

/// One root, and every word reaches it (no cycle).
fn assert_is_tree(h: &[usize], id: &str) {
    let roots: Vec<usize> = (0..h.len()).filter(|&i| h[i] == i).collect();
    assert_eq!(roots.len(), 1, "{id}: one root, got {roots:?} in {h:?}");
    for i in 0..h.len() {
        let (mut j, mut steps) = (i, 0);
        while h[j] != j {
            j = h[j];
            steps += 1;
            assert!(steps <= h.len(), "{id}: a cycle through word {i} in {h:?}");
        }
    }
}

#[test]
fn clearnlp_style_matches_spacy_trees_more_often_than_the_spacy_style() {
    // measured: EWT dev 66.0 % / +0.093 (spacy style 61.2 % / −0.047),
    // EWT test 70.2 % / +0.078 (64.4 % / −0.053), Atis dev 61.4 % / +0.059
    // (57.5 % / +0.077); UD as parsed 40–54 % and 0.48–0.68 too shallow
    for (treebank, fixture, floor) in [
        (
            "ud_english_ewt/en_ewt-ud-dev.conllu",
            "en_ewt-ud-dev.tsv",
            0.655,
        ),
        (
            "ud_english_ewt/en_ewt-ud-test.conllu",
            "en_ewt-ud-test.tsv",
            0.695,
        ),
        (
            "ud_english_atis/en_atis-ud-dev.conllu",
            "en_atis-ud-dev.tsv",
            0.61,
        ),
    ] {
        let [ud, spacy, clear] = score(treebank, fixture);
        assert!(
            clear.0 >= floor,
            "{treebank}: clearnlp equal share {}",
            clear.0
        );
        assert!(
            clear.0 >= spacy.0 + 0.03,
            "{treebank}: {clear:?} vs spacy {spacy:?}"
        );
        assert!(spacy.0 > ud.0, "{treebank}: {spacy:?} vs ud {ud:?}");
        assert!(
            clear.1.abs() <= 0.12,
            "{treebank}: clearnlp mean Δ {}",
            clear.1
        );
        assert!(
            spacy.1.abs() <= 0.10,
            "{treebank}: spacy mean Δ {}",
            spacy.1
        );
    }
}
