//! Settings and model files that used to panic (or fail silently): each is
//! now exit status 2 with one line that names the flag, or the file and
//! field.

mod common;
use common::{corplex, write};

use std::path::Path;

/// Run corplex; expect exit status 2 and one stderr line; return it.
fn fails(args: &[&str]) -> String {
    let out = corplex(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        !err.contains("panicked"),
        "corplex {args:?} panicked: {err}"
    );
    assert_eq!(
        out.status.code(),
        Some(2),
        "corplex {args:?}: {:?}, stderr {err}",
        out.status
    );
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "corplex {args:?}: expected one line: {err}");
    lines[0].to_string()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[cfg(feature = "transformer")]
fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/lm")
        .join(name)
}

/// A copy of a fixture model folder with one config field replaced.
#[cfg(feature = "transformer")]
fn model_with(dir: &Path, fixture_name: &str, key: &str, value: serde_json::Value) -> String {
    let to = dir.join(fixture_name);
    std::fs::create_dir_all(&to).unwrap();
    for e in std::fs::read_dir(fixture(fixture_name)).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
    let cp = to.join("config.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&cp).unwrap()).unwrap();
    v[key] = value;
    std::fs::write(&cp, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    to.to_str().unwrap().to_string()
}

const CONLLU: &[u8] = b"# text = The cat sat.\n1\tThe\tthe\tDET\tDT\t_\t2\tdet\t_\t_\n2\tcat\tcat\tNOUN\tNN\t_\t3\tnsubj\t_\t_\n3\tsat\tsit\tVERB\tVBD\t_\t0\troot\t_\t_\n\n";

#[test]
fn syntax_train_needs_an_epoch() {
    let d = tempfile::tempdir().unwrap();
    let c = write(d.path(), "t.conllu", CONLLU);
    let out = d.path().join("m.bin");
    for which in ["tagger", "parser"] {
        let l = fails(&[
            "syntax",
            "train",
            which,
            "--train",
            s(&c),
            "--dev",
            s(&c),
            "--out",
            s(&out),
            "--epochs",
            "0",
        ]);
        assert!(l.contains("--epochs must be at least 1"), "{l}");
    }
    let l = fails(&[
        "syntax",
        "train",
        "parser",
        "--train",
        s(&c),
        "--dev",
        s(&c),
        "--out",
        s(&out),
        "--epochs",
        "1",
        "--folds",
        "2",
        "--fold-epochs",
        "0",
    ]);
    assert!(l.contains("--fold-epochs must be at least 1"), "{l}");
    assert!(!out.exists());
    // the library says so too (the tagger trains on a tiny set otherwise)
    let sents = corplex::syntax::conllu::read_file(&c).unwrap();
    let clusters = corplex::syntax::clusters::Clusters::default();
    let e = corplex::syntax::Tagger::train(&sents, &[], &clusters, 0, 1, 0.01, |_, _| {})
        .err()
        .unwrap();
    assert_eq!(e.exit_code(), 2);
    let e = corplex::syntax::Parser::train(&sents, &[], &clusters, 0, 1, 0.01, |_, _| {})
        .err()
        .unwrap();
    assert_eq!(e.to_string(), "--epochs must be at least 1");
    let (_, hist) =
        corplex::syntax::Tagger::train(&sents, &[], &clusters, 1, 1, 0.01, |_, _| {}).unwrap();
    assert_eq!(hist.len(), 1);
}

#[test]
#[cfg(feature = "planning")]
fn train_rejects_impossible_model_shapes() {
    let d = tempfile::tempdir().unwrap();
    let data = write(d.path(), "data.jsonl", b"{}\n");
    let out = d.path().join("run");
    let base = ["train", "--data", s(&data), "--out", s(&out), "-q"];
    let run = |extra: &[&str]| {
        let mut a = base.to_vec();
        a.extend_from_slice(extra);
        fails(&a)
    };
    assert_eq!(
        run(&["--n-head", "0"]),
        "corplex: error: --n-head must be at least 1"
    );
    for flag in ["--n-embd", "--n-layer", "--n-positions"] {
        let l = run(&[flag, "0"]);
        assert!(l.ends_with(&format!("{flag} must be at least 1")), "{l}");
    }
    let l = run(&["--n-embd", "100", "--n-head", "7"]);
    assert!(
        l.contains("--n-head 7 heads do not divide n_embd 100"),
        "{l}"
    );
    // nothing was written
    assert!(!out.exists());
}

#[test]
#[cfg(feature = "planning")]
fn gpt2_config_with_zero_heads_names_file_and_field() {
    let d = tempfile::tempdir().unwrap();
    let m = model_with(d.path(), "gpt2", "n_head", serde_json::json!(0));
    let cfg = format!("{m}/config.json");
    let l = fails(&[
        "plan",
        "--model",
        &m,
        "--objects",
        "cup",
        "--command",
        "wash it",
    ]);
    assert!(l.contains(&cfg) && l.contains("field `n_head`"), "{l}");
    let data = write(d.path(), "data.jsonl", b"{}\n");
    let out = d.path().join("run");
    let l = fails(&[
        "train",
        "--init",
        &m,
        "--data",
        s(&data),
        "--out",
        s(&out),
        "-q",
    ]);
    assert!(l.contains(&cfg) && l.contains("field `n_head`"), "{l}");
    // heads that do not divide the width
    let m = model_with(d.path(), "gpt2", "n_head", serde_json::json!(5));
    let l = fails(&[
        "plan",
        "--model",
        &m,
        "--objects",
        "cup",
        "--command",
        "wash it",
    ]);
    assert!(
        l.contains("field `n_head`") && l.contains("5 heads do not divide n_embd 32"),
        "{l}"
    );
    // the library: load_config
    let e = corplex::lm::model_dir::load_config(Path::new(&m)).unwrap_err();
    assert!(matches!(e, corplex::error::Error::Input { .. }), "{e:?}");
}

#[test]
#[cfg(feature = "transformer")]
fn bert_config_with_too_few_positions_names_file_and_field() {
    let d = tempfile::tempdir().unwrap();
    let text = write(d.path(), "t.txt", b"The robot picks up the block.\n");
    for (key, value) in [
        ("max_position_embeddings", 1),
        ("num_attention_heads", 0),
        ("num_attention_heads", 3),
    ] {
        let m = model_with(d.path(), "bert", key, serde_json::json!(value));
        let l = fails(&["analyze", "-q", s(&text), "--tagger", &format!("bert:{m}")]);
        assert!(
            l.contains(&format!("{m}/config.json")) && l.contains(&format!("field `{key}`")),
            "{l}"
        );
    }
}

#[test]
#[cfg(feature = "planning")]
fn world_generate_bounds_n() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("w");
    let l = fails(&[
        "world",
        "generate",
        "--n",
        "18446744073709551615",
        "--out",
        s(&out),
    ]);
    assert!(l.contains("--n must be at most"), "{l}");
    let l = fails(&[
        "world",
        "generate",
        "--n",
        "100",
        "--dev",
        "18446744073709551615",
        "--out",
        s(&out),
    ]);
    assert!(l.contains("--n plus --dev must be at most"), "{l}");
    assert!(!out.exists());
}

/// `--max-record-bytes` bounds a record in every format, naming where.
#[test]
fn max_record_bytes_bounds_every_format() {
    let d = tempfile::tempdir().unwrap();
    let long = "word ".repeat(40); // 200 bytes
    let lim = ["--max-record-bytes", "100"];
    let check = |spec: &str, want: &[&str]| {
        let mut a = vec!["analyze", "-q", spec];
        a.extend_from_slice(&lim);
        let l = fails(&a);
        for w in want {
            assert!(l.contains(w), "{spec}: `{w}` not in {l}");
        }
        assert!(l.contains("--max-record-bytes"), "{l}");
        // and within the limit the same file is read
        let ok = corplex(&["analyze", "-q", "--json", spec]);
        assert!(
            ok.status.success(),
            "{spec}: {}",
            String::from_utf8_lossy(&ok.stderr)
        );
    };
    // a JSON array: the element, by number
    let arr = write(
        d.path(),
        "a.json",
        format!("[{{\"text\": \"short one\"}}, {{\"text\": \"{long}\"}}, {{\"text\": \"end\"}}]")
            .as_bytes(),
    );
    check(&format!("{}#text", arr.display()), &[s(&arr), "record 2"]);
    // a LIMA array
    let lima = write(
        d.path(),
        "lima.json",
        format!("[{{\"instruction\": \"hi\", \"output\": \"{long}\"}}]").as_bytes(),
    );
    check(s(&lima), &[s(&lima), "record 1"]);
    // a JSON document read whole, and a COST dataset
    let doc = write(
        d.path(),
        "doc.json",
        format!("{{\"text\": [\"{long}\"]}}").as_bytes(),
    );
    check(&format!("{}#text", doc.display()), &[s(&doc), "document"]);
    let cost = write(
        d.path(),
        "Dataset.json",
        format!("{{\"high_instructions\": [\"{long}\"], \"steps\": []}}").as_bytes(),
    );
    check(s(&cost), &[s(&cost), "document"]);
    // the columnar readers exist with the `tables` feature
    #[cfg(feature = "tables")]
    {
        // CSV: the record (a quoted line break inside) by line and number
        let csv = write(
            d.path(),
            "t.csv",
            format!("id,text\n1,\"first\nrow\"\n2,\"{long}\"\n").as_bytes(),
        );
        check(s(&csv), &[&format!("{}:4: record 2", csv.display())]);
        // Parquet: the cell, by row
        use polars::prelude::*;
        let mut df = df!("text" => ["short", long.as_str()]).unwrap();
        let pq = d.path().join("t.parquet");
        ParquetWriter::new(std::fs::File::create(&pq).unwrap())
            .finish(&mut df)
            .unwrap();
        check(s(&pq), &[s(&pq), "record 2", "field `text`"]);
        // with --skip-bad the Parquet cell is skipped and reported
        let out = corplex(&[
            "analyze",
            "--json",
            "--skip-bad",
            s(&pq),
            "--max-record-bytes",
            "100",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["corpora"][0]["items"], 1);
        assert_eq!(v["corpora"][0]["skipped"], 1);
    }
}
