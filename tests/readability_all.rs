//! Parity of the `readability_all` group with textstat 0.7.13 on every
//! shared corpus: each `../shared/peers/results-diversity/NAME.json` is
//! checked against `corplex analyze` on the same spec (the spec list of
//! `run_diversity.sh`, which made those files). Formulas within ±0.01,
//! `text_standard` and `difficult_words` exact, and the counts they are
//! built from (words, sentences, syllables) exact.

mod common;
use common::{analyze_json, shared};

/// The corpora corplex cannot read with the peers' spec: `ptb_sample` is
/// a directory of PTB trees (`nlp/ptb_sample_nltk/combined`).
const NOT_READABLE: &[&str] = &["ptb_sample"];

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

/// `NAME=SPEC` of `run_diversity.sh`, with `$S`/`$N` resolved.
fn peer_specs() -> Vec<(String, String)> {
    let sh = shared();
    let script = std::fs::read_to_string(sh.join("peers/run_diversity.sh")).unwrap();
    let (s, n) = (
        sh.join("corpora").display().to_string(),
        sh.join("nlp").display().to_string(),
    );
    let mut out = Vec::new();
    let mut inside = false;
    for line in script.lines() {
        let line = line.trim();
        if line.starts_with("specs=(") {
            inside = true;
            continue;
        }
        if inside && line == ")" {
            break;
        }
        if inside {
            let spec = line
                .trim_matches('"')
                .replace("\\\\", "\\")
                .replace("$S", &s)
                .replace("$N", &n);
            let (name, rest) = spec.split_once('=').expect("NAME=SPEC");
            out.push((name.to_string(), rest.to_string()));
        }
    }
    assert!(out.len() >= 10, "specs of run_diversity.sh not found");
    out
}

fn close(name: &str, col: &str, ours: &serde_json::Value, peer: &serde_json::Value) {
    let (a, b) = (ours.as_f64(), peer.as_f64());
    let (Some(a), Some(b)) = (a, b) else {
        panic!("{name}: {col} ours {ours} vs textstat {peer}");
    };
    let tol = match col {
        "text_standard" | "difficult_words" => 0.0,
        _ => 0.01,
    };
    assert!(
        (a - b).abs() <= tol,
        "{name}: {col} {a} vs textstat {b} (tolerance {tol})"
    );
}

#[test]
fn every_formula_equals_textstat_on_every_shared_corpus() {
    let sh = shared();
    let specs = peer_specs();
    let dir = sh.join("peers/results-diversity");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "json").then(|| p.file_stem().unwrap().to_string_lossy().into())
        })
        .filter(|n: &String| !NOT_READABLE.contains(&n.as_str()))
        .collect();
    names.sort();
    if !cfg!(feature = "tables") {
        // TSV corpora need the `tables` feature
        names.retain(|n| !specs.iter().any(|(s, p)| s == n && p.contains(".tsv")));
    }
    assert!(names.len() >= 11, "peer results: {names:?}");
    let mut args = vec![
        "--metrics".to_string(),
        "readability,readability_all".into(),
    ];
    for n in &names {
        let (_, spec) = specs
            .iter()
            .find(|(s, _)| s == n)
            .unwrap_or_else(|| panic!("{n}.json has no spec in run_diversity.sh"));
        args.push(format!("{n}={spec}"));
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let ours = analyze_json(&args);
    assert_eq!(ours.len(), names.len());
    for (name, o) in names.iter().zip(&ours) {
        assert_eq!(o["corpus"], name.as_str());
        let peer: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(format!("{name}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(o["items"], peer["items"], "{name}: items");
        let ts = &peer["readability"];
        assert_eq!(ts["version"], "0.7.13");
        for (ours_key, peer_key) in [
            ("words", "lexicon_count"),
            ("sentences", "sentence_count"),
            ("syllables", "syllable_count"),
        ] {
            assert_eq!(o[ours_key], ts["counts"][peer_key], "{name}: {ours_key}");
        }
        for col in COLUMNS {
            close(name, col, &o[*col], &ts["values"][*col]);
        }
        assert!(o.get("undefined").is_none(), "{name}: {}", o["undefined"]);
    }
}

#[test]
fn columns_in_csv_and_json_in_order() {
    let sh = shared();
    let rt1 = sh.join("corpora/rt1/fractal20220817_instructions_multinet.txt");
    let out = tempfile::tempdir().unwrap();
    let res = common::corplex(&[
        "analyze",
        "-q",
        "--metrics",
        "readability_all",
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
    let row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    assert!(row[row.len() - COLUMNS.len()..]
        .iter()
        .all(|v| !v.is_empty()));
}
