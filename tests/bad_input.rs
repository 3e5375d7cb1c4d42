//! Bad input: a one-line error naming file, line and field; exit status 2;
//! never a panic. `--skip-bad` skips and reports.

mod common;
use common::{corplex, write};

/// Run analyze on one spec; return (status, stderr).
fn fails(spec: &str, extra: &[&str]) -> (i32, String) {
    let mut args = vec!["analyze", "-q", spec];
    args.extend_from_slice(extra);
    let out = corplex(&args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!err.contains("panicked"), "panic: {err}");
    (out.status.code().unwrap_or(-1), err)
}

fn one_line(err: &str) -> &str {
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "expected one line, got: {err}");
    lines[0]
}

#[test]
#[cfg(feature = "tables")] // TSV/CSV
fn tsv_bad_lines_are_named() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "bad.tsv",
        b"family\tinstruction\nx\tpush it\ny\tbad \xff line\nz\n",
    );
    let (code, err) = fails(p.to_str().unwrap(), &[]);
    assert_eq!(code, 2);
    let l = one_line(&err);
    assert!(
        l.contains("bad.tsv:3") && l.contains("invalid UTF-8"),
        "{l}"
    );
    // --skip-bad skips the bad line and the row without the column, and says where
    let out = corplex(&["analyze", "--json", "--skip-bad", p.to_str().unwrap()]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("skipped 2") && err.contains("bad.tsv:3"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["corpora"][0]["items"], 1);
}

#[test]
fn invalid_utf8_names_the_line() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "bad.txt", b"good line\nbad \xff\xfe line\n");
    let (code, err) = fails(p.to_str().unwrap(), &[]);
    assert_eq!(code, 2);
    let l = one_line(&err);
    assert!(
        l.contains("bad.txt:2") && l.contains("invalid UTF-8"),
        "{l}"
    );
}

#[test]
fn malformed_json_line() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "x.jsonl",
        b"{\"text\": \"ok\"}\n{\"text\": \"oops\"\n{\"text\": \"fine\"}\n",
    );
    let spec = format!("{}#text", p.display());
    let (code, err) = fails(&spec, &[]);
    assert_eq!(code, 2);
    let l = one_line(&err);
    assert!(
        l.contains("x.jsonl:2") && l.contains("field `text`") && l.contains("malformed JSON"),
        "{l}"
    );
    // --skip-bad goes on and says how many and where
    let out = corplex(&["analyze", "--json", "--skip-bad", &spec]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["corpora"][0]["items"], 2);
    assert_eq!(v["corpora"][0]["skipped"], 1);
    assert!(v["corpora"][0]["skipped_at"][0]
        .as_str()
        .unwrap()
        .contains("x.jsonl:2"));
    assert!(String::from_utf8_lossy(&out.stderr).contains("skipped 1 malformed record"));
}

#[test]
#[cfg(feature = "tables")] // TSV/CSV
fn missing_field_lists_keys() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "x.jsonl",
        b"{\"instruction\": \"a\", \"output\": \"b\"}\n",
    );
    let (code, err) = fails(&format!("{}#outptu", p.display()), &[]);
    assert_eq!(code, 2);
    let l = one_line(&err);
    assert!(
        l.contains("x.jsonl:1")
            && l.contains("`outptu`")
            && l.contains("keys: instruction, output"),
        "{l}"
    );
    // a table column likewise
    let t = write(
        d.path(),
        "t.tsv",
        b"family\tinstruction\nx\tpush the block\n",
    );
    let (code, err) = fails(&format!("{}#text", t.display()), &[]);
    assert_eq!(code, 2);
    assert!(
        one_line(&err).contains("columns: family, instruction"),
        "{err}"
    );
}

#[test]
fn empty_corpus() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "empty.txt", b"\n  \n\n");
    let (code, err) = fails(p.to_str().unwrap(), &[]);
    assert_eq!(code, 2);
    assert!(
        one_line(&err).contains("empty.txt") && err.contains("no items"),
        "{err}"
    );
}

#[test]
fn directory_instead_of_file() {
    let d = tempfile::tempdir().unwrap();
    let (code, err) = fails(d.path().to_str().unwrap(), &[]);
    assert_eq!(code, 2);
    assert!(one_line(&err).contains("is a directory"), "{err}");
}

#[test]
fn binary_file() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "blob.txt",
        b"\x7fELF\x02\x01\x01\x00\x00\x00binary\n",
    );
    let (code, err) = fails(p.to_str().unwrap(), &[]);
    assert_eq!(code, 2);
    assert!(
        one_line(&err).contains("blob.txt:1") && err.contains("binary"),
        "{err}"
    );
    let j = write(d.path(), "blob.json", b"[\"a\", \x00]");
    let (code, err) = fails(j.to_str().unwrap(), &[]);
    assert_eq!(code, 2);
    assert!(one_line(&err).contains("binary"), "{err}");
}

#[test]
fn nonexistent_path() {
    let (code, err) = fails("/no/such/corpus.txt", &[]);
    assert_eq!(code, 2);
    assert!(
        one_line(&err).contains("/no/such/corpus.txt") && err.contains("no such file"),
        "{err}"
    );
}

#[test]
fn huge_single_line_is_rejected_with_the_limit() {
    let d = tempfile::tempdir().unwrap();
    let mut big = vec![b'a'; 100 << 20];
    big.extend_from_slice(b"\nsmall line\n");
    let p = write(d.path(), "huge.txt", &big);
    drop(big);
    let (code, err) = fails(p.to_str().unwrap(), &[]);
    assert_eq!(code, 2);
    assert!(
        one_line(&err).contains("huge.txt:1") && err.contains("limit of 16777216 bytes"),
        "{err}"
    );
    // with --skip-bad the rest of the file is read
    let out = corplex(&["analyze", "--json", "-q", "--skip-bad", p.to_str().unwrap()]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["corpora"][0]["items"], 1);
}

#[test]
fn malformed_json_document() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "x.json",
        b"[{\"output\": \"a\"},\n {\"output\": }]",
    );
    let (code, err) = fails(&format!("{}#output", p.display()), &[]);
    assert_eq!(code, 2);
    assert!(
        one_line(&err).contains("x.json:2") && err.contains("malformed JSON"),
        "{err}"
    );
}

#[test]
fn usage_errors_exit_2() {
    let (code, err) = fails("x.txt", &["--metrics", "nonsense"]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown metric group"), "{err}");
    let (code, _) = fails("x.txt", &["--format", "docx"]);
    assert_eq!(code, 2);
}

#[test]
#[cfg(feature = "tables")] // TSV/CSV
fn locations_survive_leading_blank_lines_and_crlf() {
    let d = tempfile::tempdir().unwrap();
    // leading blank lines do not shift the reported line
    let p = write(d.path(), "j.json", b"\n\n[\n{\"t\" 1}]");
    let (code, err) = fails(&format!("{}#t", p.display()), &[]);
    assert_eq!(code, 2);
    assert!(one_line(&err).contains("j.json:4"), "{err}");
    // the limit counts the line, not its CRLF ending
    let c = write(d.path(), "crlf.txt", b"12345678\r\nabc\r\n");
    let out = corplex(&[
        "analyze",
        "-q",
        "--json",
        "--metrics",
        "types",
        "--max-record-bytes",
        "8",
        c.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // invalid UTF-8 in a CSV names the line
    let csv = write(d.path(), "bad8.csv", b"id,text\n1,ok\n2,bad \xff here\n");
    let (code, err) = fails(csv.to_str().unwrap(), &[]);
    assert_eq!(code, 2);
    assert!(
        one_line(&err).contains("bad8.csv:3") && err.contains("invalid UTF-8"),
        "{err}"
    );
}

#[test]
fn oversized_tfrecord_records_are_skippable_and_never_panic() {
    let rt1 = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/tfrecord/rt1_like.tfrecord"
    );
    // every record is over a 100-byte limit: an error, or skipped with --skip-bad
    let (code, err) = fails(rt1, &["--max-record-bytes", "100"]);
    assert_eq!(code, 2);
    assert!(err.contains("longer than the limit"), "{err}");
    let out = corplex(&[
        "analyze",
        "-q",
        "--skip-bad",
        "--max-record-bytes",
        "100",
        rt1,
    ]);
    assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
    assert_eq!(out.status.code(), Some(2), "all records skipped: no items");
    // a header announcing 2^64-4 bytes with a valid CRC
    let d = tempfile::tempdir().unwrap();
    let len = (u64::MAX - 3).to_le_bytes();
    let mut rec = len.to_vec();
    rec.extend_from_slice(&corplex::corpus::tfrecord::masked_crc(&len).to_le_bytes());
    let p = write(d.path(), "huge.tfrecord", &rec);
    let (code, err) = fails(
        p.to_str().unwrap(),
        &["--max-record-bytes", "18446744073709551615"],
    );
    assert_eq!(code, 2, "{err}");
}
