//! The `diversity` group: parity with the `diversity` package 0.3.1 on
//! every shared corpus (`../shared/peers/results-diversity/*.json`: values
//! within ±0.001, compression ratios within ±0.02, homogenization where
//! the peer computed it, our distinct-n definition exactly), the
//! near-duplicate share against exact Jaccard, sampling, undefined
//! values, the report's table and compare's intervals.

mod common;
#[cfg(feature = "tables")]
use std::collections::BTreeSet;
use std::collections::HashMap;

use common::{
    analyze_csv_row, analyze_json, compare_json, corplex, peer_corpora, peer_result, report_of,
    shared, write,
};

/// Our column → the package's key in `diversity.values` and the tolerance.
const PEER_KEYS: &[(&str, f64)] = &[
    ("compression_ratio_gzip", 0.02),
    ("compression_ratio_xz", 0.02),
    ("ngram_diversity_score", 0.001),
    ("self_repetition_score", 0.001),
    ("homogenization_score_rougel", 0.001),
];

/// Largest |ours − peer| seen per column over the shared corpora.
fn check_corpus(n: &str, o: &serde_json::Value, worst: &mut HashMap<&'static str, f64>) {
    let peer = peer_result(n);
    assert_eq!(o["corpus"], n);
    assert_eq!(o["items"], peer["items"], "{n}: items");
    let dv = &peer["diversity"];
    assert_eq!(dv["version"], "0.3.1");
    let items = peer["items"].as_u64().unwrap();
    for &(col, tol) in PEER_KEYS {
        let ours = o[col].as_f64();
        match dv["values"][col].as_f64() {
            Some(p) => {
                let a = ours.unwrap_or_else(|| panic!("{n}: {col} undefined: {}", o["undefined"]));
                let d = (a - p).abs();
                assert!(d <= tol + 1e-9, "{n}: {col} {a} vs diversity {p}");
                let w = worst.entry(col).or_default();
                *w = w.max(d);
            }
            None => {
                // only homogenization is ever skipped by the peer (above 500 items)
                assert_eq!(col, "homogenization_score_rougel", "{n}: peer lacks {col}");
                assert!(
                    dv["skipped"][col].is_string(),
                    "{n}: {col} neither value nor skip"
                );
                assert!(items > 500, "{n}: peer skipped {col} at {items} items");
                assert!(ours.is_some(), "{n}: {col} undefined on {items} items");
                assert_eq!(o["homogenization_items"], 500, "{n}: sample size");
            }
        }
    }
    if items <= 500 {
        assert_eq!(
            o["homogenization_items"], items,
            "{n}: homogenization on all items"
        );
    }
    // our distinct-n: the peer script's definition, exactly the same counts
    let dn = &dv["distinct_n_whitespace_lower"];
    for k in 1..=4 {
        let col = format!("distinct_{k}");
        match (o[&col].as_f64(), dn[&col].as_f64()) {
            (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-12, "{n}: {col} {a} vs {b}"),
            (None, None) => assert!(o["undefined"][&col].is_string(), "{n}: {col} reason"),
            (a, b) => panic!("{n}: {col} ours {a:?} vs peer {b:?}"),
        }
    }
    // every repeated copy of an item has a near-duplicate (itself)
    let distinct = peer["distinct_items"].as_u64().unwrap();
    let share = o["near_duplicate_share"].as_f64().unwrap();
    assert!(
        share + 1e-12 >= (items - distinct) as f64 / items as f64,
        "{n}: near-duplicate share {share} below the exact repeats ({distinct} distinct of {items})"
    );
    assert!(share <= 1.0);
    let miss = o["near_duplicate_miss_probability"].as_f64().unwrap();
    assert!((4.6e-8..4.8e-8).contains(&miss), "{n}: {miss}");
}

#[test]
fn every_shared_corpus_matches_the_diversity_package() {
    let tmp = tempfile::tempdir().unwrap();
    let corpora = peer_corpora("diversity", tmp.path());
    let mut args = vec!["--metrics".to_string(), "diversity".to_string()];
    args.extend(corpora.iter().map(|(n, spec)| format!("{n}={spec}")));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let ours = analyze_json(&args);
    assert_eq!(ours.len(), corpora.len());
    let mut worst = HashMap::new();
    for (o, (n, _)) in ours.iter().zip(&corpora) {
        check_corpus(n, o, &mut worst);
    }
    // every column was compared somewhere; homogenization on the small corpora
    for &(col, _) in PEER_KEYS {
        assert!(worst.contains_key(col), "{col} never compared");
    }
    eprintln!("largest differences: {worst:?}");
}

#[cfg(feature = "tables")]
fn shingles(item: &str) -> BTreeSet<String> {
    let l = item.to_lowercase();
    let t: Vec<&str> = l.split_whitespace().collect();
    t.windows(5.min(t.len()).max(1))
        .map(|w| w.join(" "))
        .collect()
}

#[test]
#[cfg(feature = "tables")] // Language-Table play is TSV
fn near_duplicates_equal_exact_jaccard() {
    let sh = shared();
    let lines = |file: &str| std::fs::read_to_string(sh.join(file)).unwrap();
    let rt1 = lines("corpora/rt1/fractal20220817_instructions_multinet.txt");
    let bridge = lines("corpora/bridge/bridge_oxe_instructions_multinet.txt");
    let play = lines("corpora/language_table/play_instructions.tsv");
    let corpora: [(&str, String, Vec<&str>); 3] = [
        (
            "rt1",
            "corpora/rt1/fractal20220817_instructions_multinet.txt".into(),
            rt1.lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect(),
        ),
        (
            "bridge",
            "corpora/bridge/bridge_oxe_instructions_multinet.txt".into(),
            bridge
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect(),
        ),
        (
            "language_table_play",
            "corpora/language_table/play_instructions.tsv#instruction".into(),
            play.lines()
                .skip(1)
                .map(|l| l.split('\t').nth(1).unwrap().trim())
                .filter(|l| !l.is_empty())
                .collect(),
        ),
    ];
    let mut seen_dups = false;
    for (name, spec, items) in &corpora {
        let sets: Vec<BTreeSet<String>> = items.iter().map(|s| shingles(s)).collect();
        // each item's most similar other item, by exact Jaccard
        let mut best = vec![0f64; items.len()];
        for i in 0..items.len() {
            for j in i + 1..items.len() {
                let inter = sets[i].intersection(&sets[j]).count() as f64;
                let union = (sets[i].len() + sets[j].len()) as f64 - inter;
                let jac = if union == 0.0 { 1.0 } else { inter / union };
                best[i] = best[i].max(jac);
                best[j] = best[j].max(jac);
            }
        }
        let spec = format!("{name}={}", sh.join(spec).display());
        let o = &analyze_json(&["--metrics", "diversity", &spec])[0];
        assert_eq!(
            o["items"],
            items.len() as u64,
            "{name}: same items as the reader"
        );
        let est = o["near_duplicate_share"].as_f64().unwrap();
        let n = items.len() as f64;
        let share = |t: f64| best.iter().filter(|&&b| b >= t).count() as f64 / n;
        // LSH candidates decided on exact Jaccard: only a missed pair
        // (probability below 5e-8 each) could make them differ
        assert_eq!(est, share(0.8), "{name}");
        seen_dups |= share(0.8) > 0.0 && share(0.7) > share(0.8);
    }
    assert!(seen_dups, "the check needs near-duplicates");
}

#[test]
fn homogenization_samples_pairs_max_items_with_the_seed() {
    let sh = shared();
    let rt1 = format!(
        "rt1={}",
        sh.join("corpora/rt1/fractal20220817_instructions_multinet.txt")
            .display()
    );
    let run = |max: &str, seed: &str| {
        let o = &analyze_json(&[
            "--metrics",
            "diversity",
            "--pairs-max",
            max,
            "--sample-seed",
            seed,
            &rt1,
        ])[0];
        (
            o["homogenization_score_rougel"].as_f64().unwrap(),
            o["homogenization_items"].as_u64().unwrap(),
        )
    };
    let full = run("500", "42");
    assert_eq!(full.1, 193);
    assert_eq!(full.0, run("500", "7").0, "exact: the seed does not matter");
    let (a, b) = (run("60", "1"), run("60", "2"));
    assert_eq!((a.1, b.1), (60, 60));
    assert_eq!(a, run("60", "1"), "same seed, same sample");
    assert_ne!(a.0, b.0, "another seed, another sample");
    for v in [a.0, b.0] {
        assert!(
            (v - full.0).abs() < 0.05,
            "sample {v} vs all items {}",
            full.0
        );
    }
    // too many pairs to hold: a usage error
    let r = corplex(&[
        "analyze",
        "-q",
        "--metrics",
        "diversity",
        "--pairs-max",
        "5001",
        &rt1,
    ]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("--pairs-max 5001") && err.lines().count() == 1,
        "{err}"
    );
}

#[test]
fn too_few_items_or_tokens_give_null_with_reasons_and_empty_csv_cells() {
    let dir = tempfile::tempdir().unwrap();
    let f = write(dir.path(), "one.txt", b"put it\n");
    let spec = format!("one={}", f.display());
    let o = &analyze_json(&["--metrics", "diversity", &spec])[0];
    for (col, why) in [
        ("homogenization_score_rougel", "1 item"),
        ("homogenization_items", "1 item"),
        ("ngram_diversity_score", "2 tokens"),
        ("distinct_3", "3 tokens"),
    ] {
        assert!(o[col].is_null(), "{col}: {}", o[col]);
        let reason = o["undefined"][col].as_str().unwrap();
        assert!(reason.contains(why), "{col}: {reason}");
    }
    assert_eq!(o["distinct_2"].as_f64(), Some(1.0));
    assert_eq!(o["self_repetition_score"].as_f64(), Some(0.0));
    assert_eq!(o["near_duplicate_share"].as_f64(), Some(0.0));
    // 6 bytes over a double gzip: below 1, as the package gives
    assert!(o["compression_ratio_gzip"].as_f64().unwrap() < 1.0);
    let row = analyze_csv_row(dir.path(), "diversity", &spec);
    assert_eq!(row["homogenization_score_rougel"], "");
    assert_eq!(row["distinct_2"], "1");
    let out = dir.path().join("out");
    let json = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    assert!(json.contains("\"ngram_diversity_score\": null"), "{json}");
}

#[test]
fn same_values_whatever_the_thread_count() {
    let sh = shared();
    let spec = format!(
        "lima_instruction={}#instruction",
        sh.join("corpora/lima/lima.json").display()
    );
    let one = analyze_json(&["--metrics", "diversity", "--threads", "1", &spec]);
    let two = analyze_json(&["--metrics", "diversity", "--threads", "2", &spec]);
    assert_eq!(one, two);
}

#[test]
fn report_has_the_dataset_diversity_table_csv_and_plot() {
    let d = tempfile::tempdir().unwrap();
    let out = report_of(
        d.path(),
        &[
            (
                "a",
                b"pick up the red block\npick up the red block\nput the block down\n",
            ),
            (
                "b",
                b"open the drawer\ntake out the spoon\nwipe the table with a cloth\n",
            ),
        ],
    );
    let md = std::fs::read_to_string(out.join("tables.md")).unwrap();
    assert!(md.contains("## Dataset diversity"), "{md}");
    // A: two of its three items are copies (near-duplicates), B: none
    let a = md
        .lines()
        .find(|l| l.starts_with("| A | ") && l.ends_with("| 0.667 |"));
    assert!(a.is_some(), "{md}");
    assert!(
        md.lines()
            .any(|l| l.starts_with("| B | ") && l.ends_with("| 1.000 | 0.000 |")),
        "{md}"
    );
    let csv = std::fs::read_to_string(out.join("dataset_diversity.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.starts_with(
            "id,label,group,compression_ratio_gzip,compression_ratio_xz,ngram_diversity_score,"
        ),
        "{header}"
    );
    assert!(
        csv.lines().nth(2).unwrap().starts_with("b,B,robotics,"),
        "{csv}"
    );
    let png = std::fs::read(out.join("dataset_diversity.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let tex = std::fs::read_to_string(out.join("tables.tex")).unwrap();
    assert!(
        tex.contains("Dataset diversity") && tex.contains("{lrrrrrrr}"),
        "{tex}"
    );
}

#[test]
fn compare_gives_an_interval_for_homogenization_only() {
    let d = tempfile::tempdir().unwrap();
    let (v, csv) = compare_json(
        d.path(),
        b"pick up the red block\nplace the red block in the green bowl\npick up the green block\nput the bowl on the table\n",
        "rt1",
        200,
    );
    let rt1 = &v["corpora"][1]["metrics"];
    // the point values are analyze's (the package's, see the parity test)
    let peer = peer_result("rt1");
    for (col, tol) in [
        ("homogenization_score_rougel", 1e-3),
        ("compression_ratio_gzip", 0.02),
    ] {
        let (a, b) = (
            rt1[col][0].as_f64().unwrap(),
            peer["diversity"]["values"][col].as_f64().unwrap(),
        );
        assert!((a - b).abs() <= tol, "{col}: {a} vs {b}");
    }
    let h = rt1["homogenization_score_rougel"][0].as_f64().unwrap();
    let ci = rt1["homogenization_score_rougel"][1]
        .as_array()
        .expect("homogenization interval");
    let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    assert!(
        lo <= h && h <= hi && lo < hi && hi - lo < 0.1,
        "{lo} {h} {hi}"
    );
    for col in [
        "compression_ratio_gzip",
        "ngram_diversity_score",
        "self_repetition_score",
        "distinct_2",
        "near_duplicate_share",
    ] {
        assert!(rt1[col][0].is_number(), "{col}");
        assert!(rt1[col][1].is_null(), "{col}");
    }
    assert!(
        csv.lines()
            .any(|l| l.starts_with("rt1,raw,homogenization_score_rougel,")),
        "{csv}"
    );
}
