//! The `lexdiv` group: parity with lexicalrichness 0.5.1 on every shared
//! corpus (`../shared/peers/results-diversity/*.json`, each value within
//! 1e-6 relative, an undefined value where the package raised), and
//! `types_at_n`'s rarefaction and undefined values end to end.

mod common;
use common::{
    analyze_csv_row, analyze_json, compare_json, peer_corpora, peer_result, report_of, shared,
    write,
};

/// Our column → the package's key in `lexdiv.values`.
const PEER_KEYS: &[(&str, &str)] = &[
    ("ttr", "ttr"),
    ("rttr", "rttr"),
    ("cttr", "cttr"),
    ("herdan", "Herdan"),
    ("summer", "Summer"),
    ("dugast", "Dugast"),
    ("maas", "Maas"),
    ("msttr", "msttr"),
    ("mattr", "mattr"),
    ("mtld", "mtld"),
    ("hdd", "hdd"),
];

#[test]
fn every_shared_corpus_matches_lexicalrichness() {
    let tmp = tempfile::tempdir().unwrap();
    let corpora = peer_corpora("lexdiv", tmp.path());
    let mut args = vec!["--metrics".to_string(), "lexdiv".to_string()];
    args.extend(corpora.iter().map(|(n, spec)| format!("{n}={spec}")));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let ours = analyze_json(&args);
    let names: Vec<&String> = corpora.iter().map(|(n, _)| n).collect();
    assert_eq!(ours.len(), names.len());
    let mut checked = 0;
    let mut worst = (0.0f64, String::new());
    for (o, n) in ours.iter().zip(&names) {
        assert_eq!(o["corpus"], n.as_str());
        let peer = peer_result(n);
        assert_eq!(o["items"], peer["items"], "{n}: items");
        let lx = &peer["lexdiv"];
        assert_eq!(lx["version"], "0.5.1");
        for (col, key) in PEER_KEYS {
            let (a, b) = (&o[*col], &lx["values"][*key]);
            match (a.as_f64(), b.as_f64()) {
                (Some(a), Some(b)) => {
                    assert!(
                        (a - b).abs() <= 1e-6 * b.abs(),
                        "{n}: {col} {a} vs lexicalrichness {b}"
                    );
                    let rel = if b == 0.0 {
                        a.abs()
                    } else {
                        (a - b).abs() / b.abs()
                    };
                    if rel > worst.0 {
                        worst = (rel, format!("{n} {col}"));
                    }
                    checked += 1;
                }
                (None, None) => {
                    assert!(
                        o["undefined"][*col].is_string(),
                        "{n}: {col} without reason"
                    );
                }
                _ => panic!("{n}: {col} ours {a} vs lexicalrichness {b}"),
            }
        }
        // types_at_n: the expected types of 1,000 tokens, at most the
        // corpus's types and at least those of 42 (hdd × 42); undefined
        // in a corpus of fewer tokens
        let words = lx["values"]["words"].as_f64().unwrap();
        let terms = lx["values"]["terms"].as_f64().unwrap();
        match o["types_at_n"].as_f64() {
            Some(t) => assert!(
                words >= 1000.0 && t <= terms + 1e-9 && t >= 42.0 * o["hdd"].as_f64().unwrap(),
                "{n}: types_at_n {t}"
            ),
            None => assert!(
                words < 1000.0 && o["undefined"]["types_at_n"].is_string(),
                "{n}: types_at_n undefined with {words} tokens"
            ),
        }
    }
    assert_eq!(checked, names.len() * PEER_KEYS.len());
    eprintln!("largest relative difference: {:e} ({})", worst.0, worst.1);
}

#[test]
fn types_at_n_follows_the_sample_size_and_is_undefined_below_it() {
    let sh = shared();
    let rt1 = format!(
        "rt1={}",
        sh.join("corpora/rt1/fractal20220817_instructions_multinet.txt")
            .display()
    );
    let peer: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(sh.join("peers/results-diversity/rt1.json")).unwrap(),
    )
    .unwrap();
    let words = peer["lexdiv"]["values"]["words"].as_u64().unwrap();
    let terms = peer["lexdiv"]["values"]["terms"].as_f64().unwrap();
    let at = |n: u64| {
        let o = &analyze_json(&["--metrics", "lexdiv", "--types-at", &n.to_string(), &rt1])[0];
        o["types_at_n"].as_f64()
    };
    // all the corpus's tokens: its types; one token: one type; 42: hdd × 42
    assert_eq!(at(words), Some(terms));
    assert!((at(1).unwrap() - 1.0).abs() < 1e-12);
    let hdd = peer["lexdiv"]["values"]["hdd"].as_f64().unwrap();
    assert!((at(42).unwrap() / 42.0 - hdd).abs() <= 1e-6 * hdd);
    let (a, b) = (at(100).unwrap(), at(500).unwrap());
    assert!(1.0 < a && a < b && b < terms, "{a} {b}");
    // more than the corpus holds: null with the reason
    let o = &analyze_json(&[
        "--metrics",
        "lexdiv",
        "--types-at",
        &(words + 1).to_string(),
        &rt1,
    ])[0];
    assert!(o["types_at_n"].is_null());
    let why = o["undefined"]["types_at_n"].as_str().unwrap();
    assert!(why.contains(&words.to_string()), "{why}");
}

#[test]
fn short_corpora_give_null_with_reasons_in_json_and_empty_csv_cells() {
    let dir = tempfile::tempdir().unwrap();
    let f = write(
        dir.path(),
        "tiny.txt",
        b"Pick up the red block.\nPut the block down\n",
    );
    let spec = format!("tiny={}", f.display());
    let o = &analyze_json(&["--metrics", "lexdiv", &spec])[0];
    // 9 tokens, 7 types: ttr and mtld defined, windows and draws not
    assert_eq!(o["ttr"].as_f64(), Some(7.0 / 9.0));
    for col in ["msttr", "mattr", "hdd", "types_at_n"] {
        assert!(o[col].is_null(), "{col}");
        assert!(
            o["undefined"][col].as_str().unwrap().contains("9 tokens"),
            "{col}"
        );
    }
    let row = analyze_csv_row(dir.path(), "lexdiv", &spec);
    assert_eq!(row["ttr"], (7.0f64 / 9.0).to_string());
    assert_eq!(row["mattr"], "");
    let out = dir.path().join("out");
    let json = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    assert!(json.contains("\"hdd\": null"), "{json}");
}

#[test]
fn same_values_whatever_the_thread_count() {
    let sh = shared();
    let spec = format!(
        "lima_instruction={}#instruction",
        sh.join("corpora/lima/lima.json").display()
    );
    let one = analyze_json(&["--metrics", "lexdiv", "--threads", "1", &spec]);
    let two = analyze_json(&["--metrics", "lexdiv", "--threads", "2", &spec]);
    assert_eq!(one, two);
}

#[test]
fn report_has_the_lexical_diversity_table_at_a_common_size() {
    // 9 tokens, 7 types; and 12 tokens
    let d = tempfile::tempdir().unwrap();
    let out = report_of(
        d.path(),
        &[
            ("a", b"Pick up the red block.\nPut the block down\n"),
            (
                "b",
                b"open the drawer\ntake out the spoon\nwipe the table with a cloth\n",
            ),
        ],
    );
    let md = std::fs::read_to_string(out.join("tables.md")).unwrap();
    assert!(
        md.contains("## Lexical diversity") && md.contains("N = 9 tokens"),
        "{md}"
    );
    // at N = the smallest corpus's tokens, that corpus keeps all its types
    assert!(md.contains("| A | 7.0 | "), "{md}");
    let csv = std::fs::read_to_string(out.join("lexical_diversity.csv")).unwrap();
    assert_eq!(
        csv.lines().next().unwrap(),
        "id,label,group,types_at_n_tokens,types_at_n,mtld,hdd,mattr"
    );
    assert!(csv.contains("a,A,robotics,9,7,"), "{csv}");
    let png = std::fs::read(out.join("lexical_diversity.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let tex = std::fs::read_to_string(out.join("tables.tex")).unwrap();
    assert!(tex.contains("{lrrrr}") && tex.contains("B & "), "{tex}");
}

#[test]
fn compare_gives_lexdiv_values_and_intervals_where_resampling_is_meaningful() {
    let sh = shared();
    let d = tempfile::tempdir().unwrap();
    let (v, csv) = compare_json(
        d.path(),
        b"pick up the red block\nplace the red block in the green bowl\n",
        "lima",
        50,
    );
    let lima = &v["corpora"][1]["metrics"];
    // the point values are analyze's (lexicalrichness's, see the parity test)
    let peer: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(sh.join("peers/results-diversity/lima_all.json")).unwrap(),
    )
    .unwrap();
    for (col, key) in [
        ("mtld", "mtld"),
        ("hdd", "hdd"),
        ("ttr", "ttr"),
        ("herdan", "Herdan"),
    ] {
        let (a, b) = (
            lima[col][0].as_f64().unwrap(),
            peer["lexdiv"]["values"][key].as_f64().unwrap(),
        );
        assert!((a - b).abs() <= 1e-6 * b, "{col}: {a} vs {b}");
    }
    // hdd on LIMA's long items: an interval around the value; ratios of
    // type counts: none
    let hdd = lima["hdd"][0].as_f64().unwrap();
    let ci = lima["hdd"][1].as_array().expect("hdd interval");
    let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    assert!(lo <= hdd && hdd <= hi && lo < hi, "{lo} {hdd} {hi}");
    for col in ["ttr", "herdan", "dugast", "maas"] {
        assert!(lima[col][1].is_null(), "{col}");
    }
    // compare's own types_at_n (corplex tokens, common N) is kept
    assert!(v["types_at_n_tokens"].as_u64().unwrap() <= 13);
    assert!(csv.lines().any(|l| l.starts_with("lima,raw,hdd,")), "{csv}");
    assert_eq!(
        csv.lines().filter(|l| l.contains(",types_at_n,")).count(),
        2
    );
}
