//! Seeded mutation fuzzing of every reader: corpus formats (lines, JSONL,
//! JSON, CSV, TSV, Parquet, TFRecord, CoNLL-U, LIMA, COST) and the domain
//! and registry TOML loaders.
//!
//! Valid files are mutated (byte flips, truncations, huge fields, invalid
//! UTF-8, deep nesting, inserted NULs, quotes and line breaks, spliced
//! tokens) and read in-process: no mutant may panic, every item must be
//! trimmed and non-empty, and every error must be an input error (exit
//! status 2) in one line that names the file and, where the format has
//! one, a location. A smaller sample of rejected mutants goes through the
//! binary, which must exit with status 2 and one line naming the file.
//! The RNG is seeded, so a failure repeats; `CORPLEX_FUZZ_SCALE` (default
//! 1) multiplies the mutation counts.
//!
//! It runs in the full build: the analysis-only build reads the same code
//! minus the CSV, TSV, Parquet and domain readers.
#![cfg(all(feature = "tables", feature = "planning"))]

mod common;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use corplex::corpus::{self, CorpusSpec, Item, ReadOptions};
use corplex::error::Error;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What one reader is fed.
struct Case {
    /// Reader name (messages).
    name: &'static str,
    /// File name of the mutants (the extension picks the format).
    file: &'static str,
    /// `#FIELD` of the spec, if any.
    field: Option<&'static str>,
    /// Valid seed files.
    seeds: Vec<Vec<u8>>,
    /// In-process mutations.
    n: usize,
    /// Whether errors may lack a line/record/field (Parquet: polars reports
    /// none for a corrupt file).
    file_level_errors_ok: bool,
}

/// Tokens spliced into mutants: structure of the formats and hard values.
const TOKENS: &[&[u8]] = &[
    b"\"",
    b"\"\"",
    b"\n",
    b"\r\n",
    b"\0",
    b",",
    b"\t",
    b"{",
    b"}",
    b"[",
    b"]",
    b":",
    b"null",
    b"true",
    b"-1",
    b"1e999",
    b"18446744073709551616",
    b"\"text\":",
    b"\"conversations\":",
    b"\"high_instructions\":",
    b"\"steps\":",
    b"\"instruction\":",
    b"\"output\":",
    b"# text = ",
    b"[[corpus]]\n",
    b"id = ",
    b"=",
    b"\\u0000",
    b"\\ud800",
    b"\xEF\xBB\xBF",
    b"\xff",
    b"\xc3",
    b"\xe2\x82",
    b"\xed\xa0\x80",
    b"\xf4\x90\x80\x80",
    b"\xc0\xaf",
];

/// Mutate `seed` with 1 to 4 random operations.
fn mutate(seed: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut v = seed.to_vec();
    let ops = rng.random_range(1..=4);
    for _ in 0..ops {
        let len = v.len();
        let at = if len == 0 {
            0
        } else {
            rng.random_range(0..=len)
        };
        match rng.random_range(0..11) {
            // flip a bit
            0 if len > 0 => {
                let i = rng.random_range(0..len);
                v[i] ^= 1 << rng.random_range(0..8);
            }
            // a random byte
            1 if len > 0 => {
                let i = rng.random_range(0..len);
                v[i] = rng.random();
            }
            // truncate
            2 => v.truncate(at),
            // delete a span
            3 if len > 0 => {
                let end = (at + rng.random_range(1..=16)).min(len);
                v.drain(at..end);
            }
            // a huge field (longer than the small record limit of some runs)
            4 => {
                let n = rng.random_range(200..3000);
                let c = [b'a', b' ', b'"', b'x'][rng.random_range(0..4)];
                v.splice(at..at, std::iter::repeat_n(c, n));
            }
            // deep nesting
            5 => {
                let depth = rng.random_range(50..3000);
                let (open, close): (&[u8], &[u8]) = match rng.random_range(0..3) {
                    0 => (b"[", b"]"),
                    1 => (b"{\"a\":", b"}"),
                    _ => (b"[{\"k\":[", b"]}]"),
                };
                let mut ins = open.repeat(depth);
                if rng.random() {
                    ins.extend(close.repeat(depth));
                }
                v.splice(at..at, ins);
            }
            // duplicate a span
            6 if len > 0 => {
                let s = rng.random_range(0..len);
                let e = (s + rng.random_range(1..=64)).min(len);
                let chunk = v[s..e].to_vec();
                v.splice(at..at, chunk);
            }
            // random bytes
            7 => {
                let n = rng.random_range(1..8);
                let bytes: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                v.splice(at..at, bytes);
            }
            // a token
            _ => {
                let t = TOKENS[rng.random_range(0..TOKENS.len())];
                v.splice(at..at, t.iter().copied());
            }
        }
    }
    v
}

/// Check an error: an input error in one line naming the file and a
/// location. Returns a description of the violation, if any.
fn check_error(e: &Error, path: &Path, file_level_ok: bool) -> Option<String> {
    let msg = e.to_string();
    if msg.contains('\n') {
        return Some(format!("more than one line: {msg:?}"));
    }
    if e.exit_code() != 2 {
        return Some(format!("exit status {} for {msg:?}", e.exit_code()));
    }
    let file = path.display().to_string();
    if !msg.contains(&file) {
        return Some(format!("the file is not named: {msg:?}"));
    }
    match e {
        Error::Input { loc, msg: m } => {
            // a document read whole is one record: errors about all of it
            // (no field named for an object, longer than the limit) need
            // no place inside it
            let whole = m.contains("name a field as PATH#FIELD") || m.contains("the document (");
            let located = loc.line.is_some()
                || loc.record.is_some()
                || loc.field.is_some()
                || m.contains("byte")
                || whole;
            if !located && !file_level_ok {
                return Some(format!("no location: {msg:?}"));
            }
            None
        }
        // a field path or regex that the spec itself got wrong
        Error::Usage(_) => None,
        other => Some(format!("not an input error: {other:?}")),
    }
}

/// Read one mutant through the corpus readers, as `analyze` does.
fn read_corpus(spec: &str, opts: &ReadOptions) -> std::thread::Result<corplex::error::Result<()>> {
    catch_unwind(AssertUnwindSafe(|| {
        let spec: CorpusSpec = spec.parse()?;
        let mut sink = |it: Item<'_>| {
            assert!(!it.text.is_empty(), "empty item");
            assert_eq!(
                it.text,
                it.text.trim_matches(corplex::text::chars::is_space),
                "untrimmed item"
            );
            Ok(())
        };
        corpus::read_spec(&spec, opts, None, &mut sink).map(|_| ())
    }))
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

/// Whether a case runs: all, or those `CORPLEX_FUZZ_ONLY` (a comma list
/// of case names) names.
fn selected(name: &str) -> bool {
    match std::env::var("CORPLEX_FUZZ_ONLY") {
        Ok(only) => only.split(',').any(|n| n == name),
        Err(_) => true,
    }
}

fn scale() -> usize {
    std::env::var("CORPLEX_FUZZ_SCALE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
}

/// Fuzz a set of cases with `read(path, mutant_index) -> Result`; returns
/// the mutants the reader rejected (path copies for the binary sample).
fn fuzz(
    case: &Case,
    seed: u64,
    dir: &Path,
    read: &dyn Fn(&Path, &ReadOptions) -> std::thread::Result<corplex::error::Result<()>>,
) -> (usize, Vec<PathBuf>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let path = dir.join(case.file);
    let keep_dir = dir.join("rejected");
    std::fs::create_dir_all(&keep_dir).unwrap();
    let mut failures = Vec::new();
    let mut rejected = Vec::new();
    let mut errors = 0usize;
    let n = case.n * scale();
    for i in 0..n {
        let seed_file = &case.seeds[rng.random_range(0..case.seeds.len())];
        let bytes = mutate(seed_file, &mut rng);
        std::fs::write(&path, &bytes).unwrap();
        let opts = ReadOptions {
            skip_bad: rng.random_range(0..4) == 0,
            // a small limit on half the runs, so huge fields exceed it
            max_record_bytes: if rng.random() { 512 } else { 16 << 20 },
            ..ReadOptions::default()
        };
        let rejected_now = match read(&path, &opts) {
            Err(p) => {
                failures.push(format!(
                    "{} mutant {i}: PANIC {} (bytes {:?})",
                    case.name,
                    panic_message(&*p),
                    String::from_utf8_lossy(&bytes[..bytes.len().min(300)])
                ));
                continue;
            }
            Ok(Ok(())) => false,
            Ok(Err(e)) => {
                if let Some(v) = check_error(&e, &path, case.file_level_errors_ok) {
                    failures.push(format!("{} mutant {i}: {v}", case.name));
                }
                true
            }
        };
        if rejected_now {
            errors += 1;
            // keep a few rejected mutants (with the default options) for the binary
            if rejected.len() < 20 && !opts.skip_bad && opts.max_record_bytes == 16 << 20 {
                let sub = keep_dir.join(format!("{}-{i}", case.name));
                std::fs::create_dir_all(&sub).unwrap();
                let p = sub.join(case.file);
                std::fs::write(&p, &bytes).unwrap();
                rejected.push(p);
            }
        }
        if failures.len() >= 10 {
            break;
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {n} {} mutants failed:\n{}",
        failures.len(),
        case.name,
        failures.join("\n")
    );
    // the mutations are strong enough to be rejected sometimes, and mild
    // enough to pass sometimes
    assert!(errors > 0, "{}: no mutant was rejected", case.name);
    assert!(errors < n, "{}: every mutant was rejected", case.name);
    (n, rejected)
}

fn corpus_reader(
    field: Option<&'static str>,
) -> impl Fn(&Path, &ReadOptions) -> std::thread::Result<corplex::error::Result<()>> {
    move |p: &Path, opts: &ReadOptions| {
        let spec = match field {
            Some(f) => format!("{}#{f}", p.display()),
            None => p.display().to_string(),
        };
        read_corpus(&spec, opts)
    }
}

fn tfrecord(records: &[&[u8]]) -> Vec<u8> {
    let mut out = Vec::new();
    for r in records {
        let len = (r.len() as u64).to_le_bytes();
        out.extend_from_slice(&len);
        out.extend_from_slice(&corpus::tfrecord::masked_crc(&len).to_le_bytes());
        out.extend_from_slice(r);
        out.extend_from_slice(&corpus::tfrecord::masked_crc(r).to_le_bytes());
    }
    out
}

fn example(key: &str, values: &[&str]) -> Vec<u8> {
    use corplex::corpus::tfrecord::{BytesList, Example, Feature, Features, Kind};
    let mut feature = std::collections::HashMap::new();
    feature.insert(
        key.to_string(),
        Feature {
            kind: Some(Kind::BytesList(BytesList {
                value: values.iter().map(|v| v.as_bytes().to_vec()).collect(),
            })),
        },
    );
    prost::Message::encode_to_vec(&Example {
        features: Some(Features { feature }),
    })
}

fn parquet_seed() -> Vec<u8> {
    use polars::prelude::*;
    let mut df = df!(
        "text" => ["pick the apple", "open the drawer", "close it", "put the cup down"],
        "n" => [1i64, 2, 3, 4]
    )
    .unwrap();
    let mut buf = Vec::new();
    ParquetWriter::new(&mut buf).finish(&mut df).unwrap();
    buf
}

fn corpus_cases() -> Vec<Case> {
    let c = |name, file, field, seeds: Vec<&[u8]>, n| Case {
        name,
        file,
        field,
        seeds: seeds.into_iter().map(<[u8]>::to_vec).collect(),
        n,
        file_level_errors_ok: false,
    };
    let rt1 = tfrecord(&[
        &example(
            "steps/language_instruction",
            &["pick the can", "pick the can"],
        ),
        &example("steps/language_instruction", &["", "open the top drawer"]),
    ]);
    let other = tfrecord(&[&example("instruction", &["move the block left"])]);
    let mut cases = vec![
        c(
            "lines",
            "items.txt",
            None,
            vec![b"pick up the red block\nput it on the blue one\n\n  wash the cup  \r\nthe end"],
            10000,
        ),
        c(
            "lines-regex",
            "OUT.md",
            Some("Command= (.*)"),
            vec![b"# out\nCommand= pick the cup\nnoise\nCommand= put it down\n"],
            3000,
        ),
        c(
            "jsonl",
            "items.jsonl",
            Some("text"),
            vec![b"{\"text\": \"pick the cup\", \"n\": 1}\n{\"text\": [\"a b\", \"c\"]}\n\n{\"text\": null}\n"],
            10000,
        ),
        c(
            "json",
            "items.json",
            Some("output"),
            vec![
                b"[{\"output\": \"yes it is\"}, {\"output\": [\"one\", \"two\"]}, {\"output\": 3}]",
                b"{\"output\": {\"a\": \"nested text\"}, \"b\": 1}",
            ],
            6000,
        ),
        c(
            "json-path",
            "paths.json",
            Some("history.*.1"),
            vec![b"[{\"history\": [[\"u\", \"v w\"], [\"x\", \"y\"]]}, {\"history\": []}]"],
            3000,
        ),
        c(
            "csv",
            "items.csv",
            None,
            vec![b"id,text\n1,\"hello, world\"\n2,\"say \"\"hi\"\" now\"\n3,plain text\n"],
            5000,
        ),
        c(
            "tsv",
            "items.tsv",
            Some("instruction"),
            vec![b"family\tinstruction\nb2b\tpush the red moon\nshape\tmake a \"square\"\" shape\n"],
            10000,
        ),
        c(
            "tfrecord",
            "rt1.tfrecord",
            None,
            vec![&rt1[..], &other[..]],
            10000,
        ),
        c(
            "conllu",
            "ud.conllu",
            None,
            vec![b"# sent_id = 1\n# text = The cat sat.\n1\tThe\tthe\tDET\tDT\t_\t2\tdet\t_\t_\n2\tcat\tcat\tNOUN\tNN\t_\t3\tnsubj\t_\t_\n3\tsat\tsit\tVERB\tVBD\t_\t0\troot\t_\t_\n\n# text = Hi.\n1\tHi\thi\tINTJ\tUH\t_\t0\troot\t_\t_\n\n"],
            10000,
        ),
        c(
            "lima",
            "lima.json",
            None,
            vec![
                b"[{\"instruction\": \"Say hi\", \"input\": \"\", \"output\": \"Hi there\", \"history\": [[\"a\", \"b\"]]}, {\"instruction\": \"Go\", \"output\": \"Gone\"}]",
            ],
            7000,
        ),
        c(
            "lima-jsonl",
            "lima.jsonl",
            None,
            vec![b"{\"conversations\": [\"hello\", \"hi there\", \"bye\"]}\n{\"conversations\": [\"q\", \"a\"]}\n"],
            5000,
        ),
        c(
            "cost",
            "Dataset.json",
            None,
            vec![b"{\"high_instructions\": [\"stack the blocks\", \"clear the table\"], \"steps\": [[\"Step 1. Pick up the red block (ACTION: PICK | TARGET: red block)\"], \"Step 1. wipe\\nStep 2. dry\"]}"],
            5000,
        ),
        c(
            "cost-steps",
            "Dataset.json",
            Some("steps"),
            vec![b"{\"high_instructions\": [\"stack\"], \"steps\": [[\"Step 1. Pick up the red block (ACTION: PICK | TARGET: red block)\", \"Step 2. put it\"]]}"],
            3000,
        ),
    ];
    cases.push(Case {
        name: "parquet",
        file: "items.parquet",
        field: None,
        seeds: vec![parquet_seed()],
        n: 4000,
        file_level_errors_ok: true,
    });
    cases
}

/// A TOML loader under test.
type Loader = fn(&Path) -> corplex::error::Result<()>;

fn read_domain(p: &Path) -> corplex::error::Result<()> {
    corplex::generate::domain::Domain::read(p).map(|_| ())
}

fn read_registry(p: &Path) -> corplex::error::Result<()> {
    corplex::report::registry::Registry::load(p).map(|_| ())
}

fn toml_cases() -> Vec<(Case, Loader)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let domain = std::fs::read(root.join("corpora/domains/kitchen.toml")).unwrap();
    let tabletop = std::fs::read(root.join("corpora/domains/tabletop.toml")).unwrap();
    let registry = std::fs::read(root.join("corpora/registry.toml")).unwrap();
    // a small registry seed keeps the mutants small
    let small_registry = registry
        .split(|&b| b == b'\n')
        .take(40)
        .collect::<Vec<_>>()
        .join(&b'\n');
    vec![
        (
            Case {
                name: "domain",
                file: "domain.toml",
                field: None,
                seeds: vec![domain, tabletop],
                n: 5000,
                file_level_errors_ok: false,
            },
            read_domain as Loader,
        ),
        (
            Case {
                name: "registry",
                file: "registry.toml",
                field: None,
                seeds: vec![small_registry],
                n: 5000,
                file_level_errors_ok: false,
            },
            read_registry as Loader,
        ),
    ]
}

/// Run the binary on rejected mutants: exit status 2, one line on stderr
/// naming the file, no panic.
fn through_binary(args_of: &dyn Fn(&Path) -> Vec<String>, rejected: &[PathBuf], name: &str) {
    for p in rejected {
        let args = args_of(p);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = common::corplex(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(
            out.status.code(),
            Some(2),
            "{name}: corplex {args:?}: status {:?}, stderr {err}",
            out.status
        );
        assert_eq!(lines.len(), 1, "{name}: corplex {args:?}: stderr {err}");
        assert!(
            lines[0].contains(&p.display().to_string()),
            "{name}: the file is not named: {}",
            lines[0]
        );
    }
}

#[test]
fn every_reader_survives_mutated_files() {
    let t0 = std::time::Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let mut total = 0;
    let mut counts = Vec::new();
    let mut samples: Vec<(String, Option<&'static str>, Vec<PathBuf>)> = Vec::new();
    for (k, case) in corpus_cases().into_iter().enumerate() {
        if !selected(case.name) {
            continue;
        }
        let sub = dir.path().join(case.name);
        std::fs::create_dir_all(&sub).unwrap();
        let read = corpus_reader(case.field);
        let t = std::time::Instant::now();
        let (n, rejected) = fuzz(&case, 0x5eed + k as u64, &sub, &read);
        total += n;
        counts.push(format!(
            "{} {n} {:.1}s",
            case.name,
            t.elapsed().as_secs_f64()
        ));
        eprintln!("fuzz: {}", counts.last().unwrap());
        samples.push((case.name.to_string(), case.field, rejected));
    }
    let mut toml_samples = Vec::new();
    for (k, (case, load)) in toml_cases().into_iter().enumerate() {
        if !selected(case.name) {
            continue;
        }
        let sub = dir.path().join(case.name);
        std::fs::create_dir_all(&sub).unwrap();
        let read = |p: &Path, _: &ReadOptions| catch_unwind(AssertUnwindSafe(|| load(p)));
        let t = std::time::Instant::now();
        let (n, rejected) = fuzz(&case, 0x70_6d6c + k as u64, &sub, &read);
        total += n;
        counts.push(format!(
            "{} {n} {:.1}s",
            case.name,
            t.elapsed().as_secs_f64()
        ));
        eprintln!("fuzz: {}", counts.last().unwrap());
        toml_samples.push((case.name, rejected));
    }
    let fuzz_secs = t0.elapsed().as_secs_f64();
    // the binary, on a sample of the rejected mutants of each reader
    let mut through = 0;
    for (name, field, rejected) in &samples {
        let spec_of = |p: &Path| {
            let spec = match field {
                Some(f) => format!("{}#{f}", p.display()),
                None => p.display().to_string(),
            };
            vec!["analyze".to_string(), "-q".to_string(), spec]
        };
        through_binary(&spec_of, rejected, name);
        through += rejected.len();
    }
    for (name, rejected) in &toml_samples {
        let out = dir.path().join("out");
        let args_of = |p: &Path| -> Vec<String> {
            let o = out.display().to_string();
            let p = p.display().to_string();
            match *name {
                "domain" => ["generate", "objects", "--domain", &p, "--out", &o]
                    .map(String::from)
                    .to_vec(),
                _ => [
                    "report",
                    "-q",
                    "--registry",
                    &p,
                    "--out",
                    &o,
                    "--data",
                    "/nonexistent",
                ]
                .map(String::from)
                .to_vec(),
            }
        };
        through_binary(&args_of, rejected, name);
        through += rejected.len();
    }
    eprintln!(
        "fuzz: {total} mutations in {fuzz_secs:.1}s ({}), {through} through the binary, {:.1}s in all",
        counts.join(", "),
        t0.elapsed().as_secs_f64()
    );
    if std::env::var_os("CORPLEX_FUZZ_ONLY").is_none() {
        assert!(total >= 100_000, "{total} mutations");
    }
}
