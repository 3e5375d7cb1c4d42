//! Start-up paths: a corpus of one chunk (analysed on the calling thread,
//! the pool never started) gives the same numbers as the same items in
//! many chunks; words outside the compiled CMU table reach the lazily
//! loaded hyphenation patterns; `bench --whole-process` runs end to end.
//! No timings are asserted (figures are in benchmarks/README).

mod common;
use common::{analyze_json, corplex, write};

/// The metrics of a corpus, without its name.
fn metrics(v: &serde_json::Value) -> serde_json::Value {
    let mut v = v.clone();
    v.as_object_mut().expect("a corpus object").remove("corpus");
    v
}

#[test]
fn one_chunk_equals_many_chunks() {
    let d = tempfile::tempdir().unwrap();
    // unknown words (hyphenation), dictionary words, several sentences
    let line = "The zorblaxian quantifications were extraordinarily unflappable. Cats sat.";
    let one = write(d.path(), "one.txt", format!("{line}\n").as_bytes());
    // 5000 items: more than one chunk (4096 items), so the pool runs
    let many_text: String = (0..5000).map(|_| format!("{line}\n")).collect();
    let many = write(d.path(), "many.txt", many_text.as_bytes());
    let metrics_arg = ["--metrics", "readability,types,lengths"];
    let a = analyze_json(&[one.to_str().unwrap(), metrics_arg[0], metrics_arg[1]]);
    let b = analyze_json(&[many.to_str().unwrap(), metrics_arg[0], metrics_arg[1]]);
    let (a, b) = (metrics(&a[0]), metrics(&b[0]));
    assert_eq!(a["items"], 1);
    assert_eq!(b["items"], 5000);
    for k in ["kincaid", "types", "types_raw", "words_per_sentence"] {
        assert_eq!(a[k], b[k], "{k}");
    }
    assert_eq!(
        a["syllables"].as_u64().unwrap() * 5000,
        b["syllables"].as_u64().unwrap()
    );
    assert_eq!(
        a["words"].as_u64().unwrap() * 5000,
        b["words"].as_u64().unwrap()
    );
}

#[test]
fn bench_whole_process_runs() {
    let d = tempfile::tempdir().unwrap();
    let one = write(d.path(), "one.txt", b"The cat sat on the mat.\n");
    let json = d.path().join("bench.json");
    let spec = format!("one={}", one.display());
    let out = corplex(&[
        "bench",
        "--whole-process",
        "--repeat",
        "2",
        &spec,
        "--out",
        json.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("whole process"), "{stdout}");
    let rows: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(rows[0]["corpus"], "one");
    assert_eq!(rows[0]["words"], 6);
    assert!(rows[0]["corplex_s"].as_f64().unwrap() > 0.0);
    // the cores the machine gave, measured: more than none, at most the
    // threads the run printed
    let threads: f64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("threads: "))
        .and_then(|n| n.trim().parse().ok())
        .expect("a `threads: N` line");
    let cores = rows[0]["effective_cores"].as_f64().unwrap();
    assert!(cores > 0.0 && cores <= threads, "{cores} of {threads}");
    // no --python: the peer is not timed
    assert!(rows[0]["peer_s"].is_null());
    // only the textstat peer has a whole-process mode
    let out = corplex(&["bench", "--whole-process", "--peer", "spacy", &spec]);
    assert_eq!(out.status.code(), Some(2));
}
