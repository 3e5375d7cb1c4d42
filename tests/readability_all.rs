//! The `readability_all` group: parity with textstat 0.7.13 on every
//! shared corpus, and its undefined values end to end.
//!
//! Each `../shared/peers/results-diversity/NAME.json` is checked against
//! `corplex analyze` on the same corpus (the spec list of
//! `run_diversity.sh`, which made those files): every formula within
//! ±0.01, `text_standard` and `difficult_words` exact, and the counts they
//! are built from (words, sentences, syllables) exact. `ptb_sample` is a
//! folder of Penn Treebank `.mrg` files, which corplex has no reader for:
//! the test extracts the items as the peers' `reference.py` does (the
//! leaves of each tree without `-NONE-` traces, joined by spaces), writes
//! them one per line and analyses that file. A missing file fails the test.

mod common;
use common::{analyze_json, compare_json, corplex, peer_corpora, shared, write};

/// The group's columns, as issue 19 names them.
const COLUMNS: &[&str] = &[
    "flesch_reading_ease",
    "smog_index",
    "coleman_liau_index",
    "automated_readability_index",
    "dale_chall_readability_score",
    "difficult_words",
    "linsear_write_formula",
    "gunning_fog",
    "text_standard",
    "spache_readability",
    "mcalpine_eflaw",
    "reading_time",
    "lix",
    "rix",
];

/// Our value against textstat's: ±0.01, exact for the integer-valued
/// `text_standard` and `difficult_words`; both undefined only with a
/// reason (textstat raised, see the JSON's `errors`).
fn close(name: &str, col: &str, o: &serde_json::Value, peer: &serde_json::Value) -> bool {
    let (ours, theirs) = (&o[col], &peer[col]);
    match (ours.as_f64(), theirs.as_f64()) {
        (Some(a), Some(b)) => {
            let tol = match col {
                "text_standard" | "difficult_words" => 0.0,
                _ => 0.01,
            };
            assert!(
                (a - b).abs() <= tol,
                "{name}: {col} {a} vs textstat {b} (tolerance {tol})"
            );
            true
        }
        (None, None) => {
            assert!(o["undefined"][col].is_string(), "{name}: {col} no reason");
            false
        }
        _ => panic!("{name}: {col} ours {ours} vs textstat {theirs}"),
    }
}

#[test]
fn every_formula_equals_textstat_on_every_shared_corpus() {
    let sh = shared();
    let dir = sh.join("peers/results-diversity");
    let tmp = tempfile::tempdir().unwrap();
    let corpora = peer_corpora("readability_all", tmp.path());
    let names: Vec<&String> = corpora.iter().map(|(n, _)| n).collect();
    let mut args = vec![
        "--metrics".to_string(),
        "readability,readability_all".into(),
    ];
    args.extend(corpora.iter().map(|(n, spec)| format!("{n}={spec}")));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let ours = analyze_json(&args);
    assert_eq!(ours.len(), names.len());
    let mut checked = 0;
    for (name, o) in names.iter().zip(&ours) {
        assert_eq!(o["corpus"], name.as_str());
        let peer: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(format!("{name}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(o["items"], peer["items"], "{name}: items");
        let ts = &peer["readability"];
        assert_eq!(ts["version"], "0.7.13", "{name}");
        assert_eq!(ts["lang"], "en_US", "{name}");
        for (ours_key, peer_key) in [
            ("words", "lexicon_count"),
            ("sentences", "sentence_count"),
            ("syllables", "syllable_count"),
        ] {
            assert_eq!(o[ours_key], ts["counts"][peer_key], "{name}: {ours_key}");
        }
        // kincaid is the group's Flesch–Kincaid, on the same counts
        let (k, pk) = (
            o["kincaid"].as_f64().unwrap(),
            ts["values"]["flesch_kincaid_grade"].as_f64().unwrap(),
        );
        assert!((k - pk).abs() <= 1e-9, "{name}: kincaid {k} vs {pk}");
        for col in COLUMNS {
            checked += close(name, col, o, &ts["values"]) as usize;
        }
        assert!(o["text_standard"].is_f64(), "{name}: text_standard float");
        assert!(o["difficult_words"].is_u64(), "{name}: difficult_words int");
    }
    // every shared corpus has every value
    assert_eq!(checked, names.len() * COLUMNS.len());
}

#[test]
fn columns_follow_the_fixed_ones_in_csv_and_json() {
    let sh = shared();
    let rt1 = sh.join("corpora/rt1/fractal20220817_instructions_multinet.txt");
    let out = tempfile::tempdir().unwrap();
    let res = corplex(&[
        "analyze",
        "-q",
        "--metrics",
        "readability,readability_all",
        "--out",
        out.path().to_str().unwrap(),
        &format!("rt1={}", rt1.display()),
    ]);
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let csv = std::fs::read_to_string(out.path().join("metrics.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let tail = &header[header.len() - COLUMNS.len()..];
    assert_eq!(tail, COLUMNS);
    assert_eq!(
        header[..6],
        [
            "corpus",
            "items",
            "sentences",
            "words",
            "syllables",
            "kincaid"
        ]
    );
    let row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    assert!(row[row.len() - COLUMNS.len()..]
        .iter()
        .all(|v| !v.is_empty()));
    // metrics.json: the same columns, in the same order, after the fixed ones
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("metrics.json")).unwrap())
            .unwrap();
    let c = &json["corpora"][0];
    let keys: Vec<&str> = c.as_object().unwrap().keys().map(String::as_str).collect();
    let at = keys.iter().position(|k| *k == COLUMNS[0]).unwrap();
    assert_eq!(&keys[at..at + COLUMNS.len()], COLUMNS);
    assert!(at > keys.iter().position(|k| *k == "kincaid").unwrap());
    assert_eq!(c["text_standard"], serde_json::json!(3.0));
}

#[test]
fn undefined_values_are_null_with_reasons_and_empty_csv_cells() {
    let d = tempfile::tempdir().unwrap();
    // punctuation only: no words, so every formula is undefined; textstat's
    // difficult_words (0) and reading_time (14.69 ms per non-space
    // character of "-- ...\n!!!": 8) are defined
    let f = write(d.path(), "punct.txt", b"-- ...\n!!!\n");
    // one item: shard 2 of 2 holds none, an empty corpus
    let g = write(d.path(), "one.txt", b"Pick up the red block.\n");
    let o = &analyze_json(&[
        "--metrics",
        "readability_all",
        &format!("punct={}", f.display()),
    ])[0];
    assert_eq!(o["difficult_words"], serde_json::json!(0));
    let rt = o["reading_time"].as_f64().unwrap();
    assert!((rt - 14.69 * 8.0 / 1000.0).abs() < 1e-12, "{rt}");
    for col in COLUMNS {
        if !matches!(*col, "difficult_words" | "reading_time") {
            assert!(o[*col].is_null(), "{col}: {}", o[*col]);
            assert_eq!(o["undefined"][*col], "no words", "{col}");
        }
    }
    let e = &analyze_json(&[
        "--metrics",
        "readability_all",
        "--shard",
        "1/2",
        &format!("one={}", g.display()),
    ])[0];
    assert_eq!(e["items"], serde_json::json!(0));
    for col in COLUMNS {
        assert!(e[*col].is_null(), "{col}");
        assert_eq!(e["undefined"][*col], "empty corpus", "{col}");
    }
    // CSV: empty cells, never NaN
    let out = d.path().join("out");
    let r = corplex(&[
        "analyze",
        "-q",
        "--metrics",
        "readability_all",
        "--out",
        out.to_str().unwrap(),
        &format!("punct={}", f.display()),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    let cell = |c: &str| row[header.iter().position(|h| *h == c).unwrap()];
    assert_eq!(cell("lix"), "");
    assert_eq!(cell("text_standard"), "");
    assert_eq!(cell("difficult_words"), "0");
    assert!(!csv.contains("NaN") && !csv.contains("inf"));
    let json = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    assert!(json.contains("\"smog_index\": null"), "{json}");
    assert!(json.contains("\"smog_index\": \"no words\""), "{json}");
}

#[test]
fn same_values_whatever_the_thread_count() {
    let sh = shared();
    let spec = format!("lima_all={}#*", sh.join("corpora/lima/lima.json").display());
    let one = analyze_json(&["--metrics", "readability_all", "--threads", "1", &spec]);
    let two = analyze_json(&["--metrics", "readability_all", "--threads", "2", &spec]);
    assert_eq!(one, two);
}

#[test]
fn compare_gives_intervals_to_the_formulas_of_additive_counts_only() {
    let sh = shared();
    let d = tempfile::tempdir().unwrap();
    let (v, csv) = compare_json(
        d.path(),
        b"pick up the red block\nplace the red block in the green bowl\nmove the extraordinary sponge to the left\n",
        "lima",
        60,
    );
    let lima = &v["corpora"][1]["metrics"];
    // the point values are analyze's, so textstat's (see the parity test)
    let peer: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(sh.join("peers/results-diversity/lima_all.json")).unwrap(),
    )
    .unwrap();
    let ts = &peer["readability"]["values"];
    for col in COLUMNS {
        let (a, b) = (lima[col][0].as_f64().unwrap(), ts[col].as_f64().unwrap());
        assert!((a - b).abs() <= 0.01, "{col}: {a} vs textstat {b}");
    }
    // the ten formulas of additive counts: an interval around the value
    // (LIMA's items differ, so it is not a point)
    for col in corplex::metrics::readability_all::BOOTSTRAPPED {
        let x = lima[col][0].as_f64().unwrap();
        let ci = lima[col][1]
            .as_array()
            .unwrap_or_else(|| panic!("{col}: no interval"));
        let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
        assert!(lo <= x && x <= hi && lo < hi, "{col}: {lo} {x} {hi}");
    }
    // distinct words, the first 100 words, a mode, a total: point values
    for col in [
        "difficult_words",
        "linsear_write_formula",
        "text_standard",
        "reading_time",
    ] {
        assert!(lima[col][1].is_null(), "{col} has an interval");
    }
    // the new corpus: intervals too (its three items differ)
    let new_fre = &v["corpora"][0]["metrics"]["flesch_reading_ease"];
    assert!(new_fre[0].is_f64(), "{new_fre}");
    assert!(
        csv.lines().any(|l| l.starts_with("lima,raw,smog_index,")),
        "{csv}"
    );
}
