//! Every reader on small files written here, and the output files.

mod common;
use common::{analyze_json, corplex, write};

fn items(spec: &str, extra: &[&str]) -> u64 {
    let mut a = extra.to_vec();
    a.push(spec);
    analyze_json(&a)[0]["items"].as_u64().unwrap()
}

fn words(spec: &str, extra: &[&str]) -> u64 {
    let mut a = extra.to_vec();
    a.push(spec);
    analyze_json(&a)[0]["words"].as_u64().unwrap()
}

#[test]
fn plain_lines_and_regex() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "a.txt", b"pick the can\n\n  move the block  \n");
    assert_eq!(items(p.to_str().unwrap(), &[]), 2);
    let md = write(
        d.path(),
        "s.md",
        b"Command= Pick it up.\nStep 1. Pick (ACTION: PICK | TARGET: a)\nCommand= Put it down.\n",
    );
    assert_eq!(items(&format!("{}#Command= (.*)", md.display()), &[]), 2);
    // comma-joined paths form one corpus, named by NAME=
    let spec = format!("both={},{}", p.display(), p.display());
    let c = analyze_json(&[&spec]);
    assert_eq!(
        (
            c[0]["corpus"].as_str().unwrap(),
            c[0]["items"].as_u64().unwrap()
        ),
        ("both", 4)
    );
}

#[test]
fn json_lines_and_arrays() {
    let d = tempfile::tempdir().unwrap();
    let jl = write(d.path(), "a.jsonl", b"{\"conversations\": [\"q one\", \"a one\"], \"n\": 1}\n{\"conversations\": [\"q two\"]}\n");
    assert_eq!(items(&format!("{}#conversations.0", jl.display()), &[]), 2);
    assert_eq!(items(&format!("{}#conversations.1", jl.display()), &[]), 1);
    assert_eq!(items(&format!("{}#conversations", jl.display()), &[]), 3);
    let ja = write(d.path(), "a.json", b"[{\"instruction\": \"do x\", \"input\": \"\", \"output\": \"done x\"}, {\"instruction\": \"do y\", \"input\": \"\", \"output\": \"done y\"}]");
    assert_eq!(items(&format!("{}#output", ja.display()), &[]), 2);
    // * = every string value (the empty input is no item)
    assert_eq!(items(&format!("{}#*", ja.display()), &[]), 4);
    let obj = write(
        d.path(),
        "o.json",
        b"{\"gt_labels\": [\"yes\", \"no\", \"put the cup down\"]}",
    );
    assert_eq!(items(&format!("{}#gt_labels", obj.display()), &[]), 3);
}

#[test]
#[cfg(feature = "tables")]
fn csv_tsv_and_parquet() {
    use polars::prelude::*;
    let d = tempfile::tempdir().unwrap();
    let csv = write(
        d.path(),
        "a.csv",
        b"id,text\n1,\"hello, world\"\n2,\"say \"\"hi\"\" now\"\n",
    );
    assert_eq!(items(csv.to_str().unwrap(), &[]), 2);
    assert_eq!(words(csv.to_str().unwrap(), &[]), 5);
    let tsv = write(
        d.path(),
        "a.tsv",
        b"family\tinstruction\nb2b\tpush the red moon\nshape\tmake a \"square\"\" shape\n",
    );
    assert_eq!(items(tsv.to_str().unwrap(), &[]), 2);
    assert_eq!(items(&format!("{}#family", tsv.display()), &[]), 2);
    assert_eq!(items(&format!("{}#0", tsv.display()), &[]), 2);
    // TSV is streamed: CRLF line ends, blank lines, ragged rows (extra cells
    // ignored, a missing cell is no item), a BOM before the header
    let tsv2 = write(
        d.path(),
        "b.tsv",
        b"\xEF\xBB\xBFfamily\tinstruction\r\nb2b\tpush the red moon\textra\r\n\r\nshort\r\nx\tmove it left\r\n",
    );
    assert_eq!(items(tsv2.to_str().unwrap(), &[]), 2);
    assert_eq!(words(tsv2.to_str().unwrap(), &[]), 7);
    assert_eq!(items(&format!("{}#family", tsv2.display()), &[]), 3);
    // a real Parquet file written by polars
    let mut df =
        df!("text" => ["pick the apple", "open the drawer", "close it"], "n" => [1i64, 2, 3])
            .unwrap();
    let pq = d.path().join("a.parquet");
    ParquetWriter::new(std::fs::File::create(&pq).unwrap())
        .finish(&mut df)
        .unwrap();
    assert_eq!(items(pq.to_str().unwrap(), &[]), 3);
    assert_eq!(words(&format!("{}#text", pq.display()), &[]), 8);
    // --format overrides the extension
    let odd = write(d.path(), "data.dat", b"text\nfirst row\nsecond row\n");
    assert_eq!(items(odd.to_str().unwrap(), &["--format", "csv"]), 2);
    assert_eq!(items(odd.to_str().unwrap(), &[]), 3);
}

#[test]
fn lima_both_layouts_and_roles() {
    let d = tempfile::tempdir().unwrap();
    let alpaca = write(
        d.path(),
        "lima.json",
        br#"[{"instruction": "Q2", "input": "", "output": "A2", "history": [["Q1", "A1"]]},
             {"instruction": "Q3", "input": "", "output": "A3", "history": []}]"#,
    );
    let orig = write(d.path(), "lima.jsonl", b"{\"conversations\": [\"Q1\", \"A1\", \"Q2\", \"A2\"], \"source\": \"x\"}\n{\"conversations\": [\"Q3\"], \"source\": \"\"}\n");
    for (p, all, user, asst) in [(&alpaca, 6, 3, 3), (&orig, 5, 3, 2)] {
        let s = p.to_str().unwrap();
        assert_eq!(items(s, &["--format", "lima"]), all);
        assert_eq!(items(s, &["--format", "lima", "--role", "user"]), user);
        assert_eq!(items(s, &["--format", "lima", "--role", "assistant"]), asst);
    }
    // detected without --format when no field is given
    assert_eq!(items(alpaca.to_str().unwrap(), &["--role", "user"]), 3);
    assert_eq!(items(orig.to_str().unwrap(), &["--role", "assistant"]), 2);
}

#[test]
fn cost_views() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "Dataset.json",
        br#"{"place": "tabletop", "objects": ["Red block", "Blue bowl"],
             "high_instructions": ["Put the red block in the blue bowl."],
             "steps": [["Step 1. Pick up the red block (ACTION: PICK | TARGET: Red block)",
                        "Step 2. Place it in the blue bowl (ACTION: PLACE | TARGET: Red block, Blue bowl)"]],
             "used_objects": [["Red block", "Blue bowl"]], "objects_on_table": [["Red block", "Blue bowl", "Green cube"]]}"#,
    );
    let s = p.to_str().unwrap();
    assert_eq!(items(s, &[]), 1);
    assert_eq!(words(&format!("{s}#steps"), &[]), 11);
    assert!(words(&format!("{s}#steps"), &["--steps-text", "full"]) > 11);
}

#[test]
fn conllu_text_lines() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "a.conllu", b"# sent_id = 1\n# text = Hello there.\n1\tHello\thello\tINTJ\tUH\t_\t0\troot\t_\t_\n2\tthere\tthere\tADV\tRB\t_\t1\tadvmod\t_\t_\n3\t.\t.\tPUNCT\t.\t_\t1\tpunct\t_\t_\n\n");
    assert_eq!(items(p.to_str().unwrap(), &[]), 1);
}

#[test]
fn outputs_are_written_and_deterministic() {
    let d = tempfile::tempdir().unwrap();
    let mut text = String::new();
    for i in 0..20_000 {
        text.push_str(&format!(
            "Move the block number {i} to the left. Then stop!\n"
        ));
    }
    let p = write(d.path(), "big.txt", text.as_bytes());
    let (o1, o2) = (d.path().join("o1"), d.path().join("o2"));
    for (o, t) in [(&o1, "1"), (&o2, "2")] {
        let out = corplex(&[
            "analyze",
            "-q",
            "--threads",
            t,
            "--out",
            o.to_str().unwrap(),
            p.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let table = String::from_utf8_lossy(&out.stdout);
        assert!(table.contains("kincaid") && table.contains("words_per_sentence"));
    }
    for f in ["metrics.csv", "metrics.json", "metrics.md"] {
        let a = std::fs::read(o1.join(f)).unwrap();
        assert_eq!(
            a,
            std::fs::read(o2.join(f)).unwrap(),
            "{f} differs between 1 and 2 threads"
        );
    }
    let csv = std::fs::read_to_string(o1.join("metrics.csv")).unwrap();
    assert_eq!(
        csv.lines().next().unwrap(),
        "corpus,items,sentences,words,syllables,kincaid,types,types_raw,words_per_sentence,depth_mean,depth_var,entropy_nn,entropy_vb,entropy_ad"
    );
    assert!(csv.lines().nth(1).unwrap().starts_with("big,20000,"));
    // --metrics picks groups
    let c = analyze_json(&["--metrics", "types", p.to_str().unwrap()]);
    assert!(c[0]["kincaid"].is_null() && c[0]["types"].as_u64().unwrap() > 20_000);
}
