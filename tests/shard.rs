//! Shards and merge: `analyze --shard I/N --profile-out` over every shard,
//! merged in any order and grouping (`Profile::merge`, `corplex merge`),
//! gives what one run over the whole corpus gives, for every metric; the
//! Slurm array script run by hand; the errors.

mod common;
use common::{corplex, shared, write};

use std::path::{Path, PathBuf};
use std::process::Command;

use corplex::analyze::shard::Shard;
use corplex::analyze::{analyze_spec, Settings};
use corplex::corpus::{CorpusSpec, ReadOptions};
use corplex::report::profile::Profile;
use corplex::report::shards::{corpus_result, profile_spec, profile_texts};

/// The fields of `metrics.json` that merge exactly: every one `analyze`
/// writes today (metric groups added later are not in profiles).
const EXACT: &[&str] = &[
    "corpus",
    "items",
    "sentences",
    "words",
    "syllables",
    "kincaid",
    "types",
    "types_raw",
    "words_per_sentence",
    "words_per_sentence_var",
    "doc_sentences",
    "tokens",
    "depth_mean",
    "depth_var",
    "entropy_nn",
    "entropy_vb",
    "entropy_ad",
    "depth_hist",
    "skipped",
    "skipped_at",
];

fn data() -> PathBuf {
    std::env::var_os("CORPLEX_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| shared().join("corpora"))
}

/// `name=paths#field` under the data root.
fn spec(name: &str, rel: &str) -> String {
    let d = data();
    let (paths, field) = match rel.split_once('#') {
        Some((p, f)) => (p, Some(f)),
        None => (rel, None),
    };
    let paths: Vec<String> = paths
        .split(',')
        .map(|p| d.join(p).display().to_string())
        .collect();
    let mut s = format!("{name}={}", paths.join(","));
    if let Some(f) = field {
        s = format!("{s}#{f}");
    }
    s
}

/// A seeded permutation of `0..n` (xorshift, Fisher–Yates).
fn shuffled(n: usize, seed: u64) -> Vec<usize> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut v: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        v.swap(i, (x % (i as u64 + 1)) as usize);
    }
    v
}

fn merge_in_order(parts: &[Profile], order: &[usize]) -> Profile {
    let mut m = parts[order[0]].clone();
    for &i in &order[1..] {
        m.merge(&parts[i]).unwrap();
    }
    m
}

/// Merge pairwise, as a tree: ((a b) (c d)) ...
fn merge_as_tree(mut level: Vec<Profile>) -> Profile {
    while level.len() > 1 {
        let mut next = Vec::new();
        let mut it = level.into_iter();
        while let Some(mut a) = it.next() {
            if let Some(b) = it.next() {
                a.merge(&b).unwrap();
            }
            next.push(a);
        }
        level = next;
    }
    level.pop().unwrap()
}

/// The exactly-merging fields of one corpus's JSON object.
fn exact(v: &serde_json::Value) -> Vec<(String, serde_json::Value)> {
    EXACT
        .iter()
        .map(|k| (k.to_string(), v.get(*k).cloned().unwrap_or_default()))
        .collect()
}

#[test]
fn shard_profiles_merge_to_the_whole_corpus_in_any_order_and_grouping() {
    let all = Settings::default();
    let counts = Settings {
        groups: "readability,types,lengths".parse().unwrap(),
        ..Settings::default()
    };
    let corpora = [
        (spec("rt1", "rt1/fractal20220817_instructions_multinet.txt"), &all),
        (spec("robovqa", "robovqa/robovqa_gt_answers_400.jsonl#gt_answer"), &all),
        (spec("bridge", "bridge/bridge_oxe_instructions_multinet.txt"), &all),
        (spec("lima_test", "lima/lima_test.jsonl"), &all),
        // the large corpora (three TSV files as one; LIMA's JSON array) with
        // the groups that need no parser (fast)
        (
            spec(
                "lt_sim",
                "language_table/sim_instructions_block4.tsv,language_table/sim_instructions_block8.tsv,language_table/sim_instructions_nchoosek.tsv#instruction",
            ),
            &counts,
        ),
        (spec("lima", "lima/lima.json#*"), &counts),
    ];
    let opts = ReadOptions::default();
    for (text, settings) in corpora {
        if cfg!(not(feature = "tables")) && text.contains(".tsv") {
            continue; // TSV needs the `tables` feature (the default build checks it)
        }
        let sp: CorpusSpec = text.parse().unwrap();
        let whole = profile_spec(&sp, &opts, settings, None, true).unwrap();
        assert!(whole.is_complete());
        let analyzed = analyze_spec(&sp, &opts, settings, true).unwrap();
        let from_profile = corpus_result(&whole, settings.entropy_base, settings.entropy_norm);
        assert_eq!(from_profile.summary, analyzed.summary, "{text}");
        if settings.groups.types {
            assert_eq!(whole.types.raw, whole.vocabulary_raw.len() as u64);
            assert_eq!(Some(whole.types.raw), analyzed.summary.types_raw);
        }
        for n in [1u32, 2, 3, 7] {
            let parts: Vec<Profile> = (0..n)
                .map(|i| {
                    let s = Shard::new(i, n).unwrap();
                    profile_spec(&sp, &opts, settings, Some(s), true).unwrap()
                })
                .collect();
            let items: u64 = parts.iter().map(|p| p.items).sum();
            assert_eq!(items, whole.items, "{text} {n}");
            if n > 1 {
                // a shard is a part, not the whole
                assert!(!parts[0].is_complete());
                assert!(parts[0].items < whole.items);
            }
            let orders = [
                (0..n as usize).collect::<Vec<_>>(),
                (0..n as usize).rev().collect(),
                shuffled(n as usize, 1),
                shuffled(n as usize, u64::from(n) + 7),
            ];
            let mut merged: Vec<Profile> =
                orders.iter().map(|o| merge_in_order(&parts, o)).collect();
            let tree: Vec<Profile> = shuffled(n as usize, 3)
                .into_iter()
                .map(|i| parts[i].clone())
                .collect();
            merged.push(merge_as_tree(tree));
            for m in &merged {
                assert!(m.is_complete(), "{text} {n}: {:?}", m.shards);
                assert_eq!(m, &whole, "{text} {n}");
                assert_eq!(m.to_json(), whole.to_json(), "{text} {n}");
                let r = corpus_result(m, settings.entropy_base, settings.entropy_norm);
                assert_eq!(r.summary, analyzed.summary, "{text} {n}");
            }
        }
    }
}

#[test]
fn more_shards_than_items_and_texts_in_memory() {
    let d = tempfile::tempdir().unwrap();
    let lines = "Pick up the red block.\n\n  \nPut it in the Blue bowl.\nMove the cube left\n";
    let f = write(d.path(), "three.txt", lines.as_bytes());
    let sp: CorpusSpec = format!("three={}", f.display()).parse().unwrap();
    let settings = Settings::default();
    let opts = ReadOptions::default();
    let whole = profile_spec(&sp, &opts, &settings, None, true).unwrap();
    assert_eq!(whole.items, 3, "empty lines are no items");
    let parts: Vec<Profile> = (0..7)
        .map(|i| {
            profile_spec(&sp, &opts, &settings, Some(Shard::new(i, 7).unwrap()), true).unwrap()
        })
        .collect();
    assert_eq!(
        parts[5].items, 0,
        "an empty shard is a profile, not an error"
    );
    let m = merge_in_order(&parts, &shuffled(7, 5));
    assert_eq!(m, whole);
    assert_eq!(Profile::from_json(&m.to_json()).unwrap(), whole);
    let e = Profile::from_json("{\n  \"id\": 1\n}").unwrap_err();
    assert!(e.to_string().starts_with("<profile>:2:"), "{e}");
    // texts in memory are dealt as the reader deals them (empty texts take
    // no position), so they give the file's profile
    for n in [1u32, 2, 3] {
        let parts: Vec<Profile> = (0..n)
            .map(|i| {
                profile_texts(
                    lines.lines(),
                    "three",
                    &settings,
                    Some(Shard::new(i, n).unwrap()),
                )
                .unwrap()
            })
            .collect();
        let mut m = merge_in_order(&parts, &shuffled(n as usize, 2));
        assert_eq!(m.reader, "texts");
        m.spec.clone_from(&whole.spec);
        m.reader.clone_from(&whole.reader);
        assert_eq!(m, whole, "{n}");
    }
    let e = profile_texts(["", "  "], "none", &settings, None).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    // an empty corpus is still an error, sharded or not
    let empty = write(d.path(), "empty.txt", b"\n\n");
    let sp: CorpusSpec = empty.display().to_string().parse().unwrap();
    let e = profile_spec(&sp, &opts, &settings, Some(Shard::new(0, 2).unwrap()), true).unwrap_err();
    assert_eq!(e.exit_code(), 2);
}

fn run_ok(args: &[&str]) -> String {
    let out = corplex(args);
    assert!(
        out.status.success(),
        "corplex {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn fails(args: &[&str]) -> String {
    let out = corplex(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "corplex {args:?}: {err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    err
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

/// The exactly-merging fields of every corpus in a metrics.json.
fn exact_corpora(v: &serde_json::Value) -> Vec<Vec<(String, serde_json::Value)>> {
    v["corpora"].as_array().unwrap().iter().map(exact).collect()
}

#[test]
fn cli_shards_and_merge_equal_one_analyze() {
    let d = tempfile::tempdir().unwrap();
    // a JSONL with a malformed line: every shard skips it, as one run does
    let bad = write(
        d.path(),
        "cmds.jsonl",
        b"{\"t\": \"Open the drawer. Then take out the Spoon.\"}\n{\"t\": \"Wipe the table.\"}\n{oops\n{\"t\": \"Put the cup on the shelf, then close the door.\"}\n{\"t\": \"pick the red block\"}\n",
    );
    let cases = [
        (
            spec("rt1", "rt1/fractal20220817_instructions_multinet.txt"),
            vec![],
        ),
        (format!("cmds={}#t", bad.display()), vec!["--skip-bad"]),
        (
            spec("bridge", "bridge/bridge_oxe_instructions_multinet.txt"),
            vec!["--tree-style", "ud", "--entropy-base", "e"],
        ),
    ];
    for (k, (sp, flags)) in cases.iter().enumerate() {
        let whole = d.path().join(format!("whole{k}"));
        let mut args = vec!["analyze", "-q", sp.as_str(), "--out", s(&whole)];
        args.extend(flags);
        let table = run_ok(&args);
        let n = 3;
        let mut profiles = Vec::new();
        for i in 0..n {
            let p = d.path().join(format!("c{k}-{i}.json"));
            let shard = format!("{i}/{n}");
            let mut args = vec![
                "analyze",
                "-q",
                sp.as_str(),
                "--shard",
                &shard,
                "--profile-out",
                s(&p),
            ];
            args.extend(flags);
            run_ok(&args);
            profiles.push(p);
        }
        let merged = d.path().join(format!("merged{k}"));
        let mut args = vec!["merge", "-q", "--out", s(&merged)];
        for i in [2, 0, 1] {
            args.push(s(&profiles[i]));
        }
        // the entropy flags apply when the metrics are recomputed
        args.extend(
            flags
                .iter()
                .filter(|f| !f.starts_with("--tree") && **f != "ud" && **f != "--skip-bad"),
        );
        let merged_table = run_ok(&args);
        assert_eq!(merged_table, table, "{sp}");
        let (w, m) = (
            read_json(&whole.join("metrics.json")),
            read_json(&merged.join("metrics.json")),
        );
        assert_eq!(exact_corpora(&m), exact_corpora(&w), "{sp}");
        assert_eq!(m["version"], w["version"]);
        assert_eq!(
            std::fs::read_to_string(merged.join("metrics.md")).unwrap(),
            std::fs::read_to_string(whole.join("metrics.md")).unwrap()
        );
        if k == 1 {
            assert_eq!(w["corpora"][0]["skipped"], 1);
            assert_eq!(m["corpora"][0]["skipped"], 1);
        }
        // --json prints the same corpora
        args.retain(|a| *a != "--out" && *a != s(&merged));
        args.push("--json");
        let printed: serde_json::Value = serde_json::from_str(&run_ok(&args)).unwrap();
        assert_eq!(exact_corpora(&printed), exact_corpora(&w));
    }
}

fn slurm_task(
    script: &Path,
    sp: &str,
    out: &Path,
    id: u32,
    min: u32,
    count: u32,
) -> std::process::Output {
    Command::new("bash")
        .arg(script)
        .args([sp, s(out), "--metrics", "readability,types,lengths,syntax"])
        .env("CORPLEX", env!("CARGO_BIN_EXE_corplex"))
        .env("SLURM_JOB_ID", "4242")
        .env("SLURM_ARRAY_JOB_ID", "4242")
        .env("SLURM_ARRAY_TASK_ID", (min + id).to_string())
        .env("SLURM_ARRAY_TASK_COUNT", count.to_string())
        .env("SLURM_ARRAY_TASK_MIN", min.to_string())
        .env("SLURM_ARRAY_TASK_MAX", (min + count - 1).to_string())
        .env("SLURM_CPUS_PER_TASK", "1")
        .output()
        .unwrap()
}

fn slurm_merge(script: &Path, out: &Path) -> std::process::Output {
    Command::new("bash")
        .arg(script)
        .args(["--merge", s(out)])
        .env("CORPLEX", env!("CARGO_BIN_EXE_corplex"))
        .env_remove("SLURM_ARRAY_TASK_ID")
        .output()
        .unwrap()
}

#[test]
fn slurm_array_script_run_by_hand_equals_one_run() {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/slurm_array.sh");
    let text = std::fs::read_to_string(&script).unwrap();
    assert!(
        text.lines().any(|l| l.starts_with("#SBATCH --array=")),
        "an sbatch script"
    );
    let d = tempfile::tempdir().unwrap();
    let sp = spec("robovqa", "robovqa/robovqa_gt_answers_400.jsonl#gt_answer");
    let whole = d.path().join("whole");
    run_ok(&[
        "analyze",
        "-q",
        &sp,
        "--metrics",
        "readability,types,lengths,syntax",
        "--out",
        s(&whole),
    ]);
    // array 0-4 and array 1-5 (SLURM_ARRAY_TASK_MIN = 1)
    for (min, count) in [(0u32, 5u32), (1, 5)] {
        let out = d.path().join(format!("run{min}"));
        for id in 0..count {
            let o = slurm_task(&script, &sp, &out, id, min, count);
            assert!(
                o.status.success(),
                "task {id}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            assert!(out.join(format!("shards/{id}.json")).is_file());
            if id == count - 2 {
                // the merge refuses while a shard is missing
                let o = slurm_merge(&script, &out);
                let err = String::from_utf8_lossy(&o.stderr);
                assert_eq!(o.status.code(), Some(2), "{err}");
                assert!(
                    err.contains(&format!("shard(s) {} of {count} missing", count - 1)),
                    "{err}"
                );
            }
        }
        let o = slurm_merge(&script, &out);
        assert!(
            o.status.success(),
            "merge: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let (w, m) = (
            read_json(&whole.join("metrics.json")),
            read_json(&out.join("metrics.json")),
        );
        assert_eq!(exact_corpora(&m), exact_corpora(&w));
        assert!(m["corpora"][0]["depth_mean"].is_number());
        assert!(out.join("metrics.csv").is_file() && out.join("metrics.md").is_file());
        let p = Profile::load(&out.join("profile.json")).unwrap();
        assert!(p.is_complete());
    }
    // not an array task: a clear error
    let o = Command::new("bash")
        .arg(&script)
        .args([sp.as_str(), s(&d.path().join("x"))])
        .env_remove("SLURM_ARRAY_TASK_ID")
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("SLURM_ARRAY_TASK_ID"));
}

/// A shard profile's JSON with `edit` applied, written to `name`.
fn edited(
    dir: &Path,
    base: &Path,
    name: &str,
    edit: impl FnOnce(&mut serde_json::Value),
) -> PathBuf {
    let mut v = read_json(base);
    edit(&mut v);
    write(
        dir,
        name,
        serde_json::to_string_pretty(&v).unwrap().as_bytes(),
    )
}

#[test]
fn bad_shards_and_profiles_are_one_line_errors_naming_the_file() {
    let d = tempfile::tempdir().unwrap();
    let sp = spec("rt1", "rt1/fractal20220817_instructions_multinet.txt");
    let p = |name: &str| d.path().join(name);
    for i in 0..3 {
        let shard = format!("{i}/3");
        run_ok(&[
            "analyze",
            "-q",
            &sp,
            "--shard",
            &shard,
            "--profile-out",
            s(&p(&format!("{i}.json"))),
        ]);
    }
    run_ok(&[
        "analyze",
        "-q",
        &sp,
        "--shard",
        "0/2",
        "--profile-out",
        s(&p("half.json")),
    ]);
    run_ok(&["analyze", "-q", &sp, "--profile-out", s(&p("whole.json"))]);
    run_ok(&[
        "analyze",
        "-q",
        &sp,
        "--shard",
        "1/3",
        "--tree-style",
        "ud",
        "--profile-out",
        s(&p("ud.json")),
    ]);
    run_ok(&[
        "analyze",
        "-q",
        &sp,
        "--shard",
        "1/3",
        "--metrics",
        "types",
        "--profile-out",
        s(&p("types.json")),
    ]);
    // the appended groups do not merge: refused, with the reason
    let e = fails(&[
        "analyze",
        "-q",
        &sp,
        "--metrics",
        "lexdiv",
        "--profile-out",
        s(&p("lexdiv.json")),
    ]);
    assert!(e.contains("do not merge across shards"), "{e}");
    assert!(!p("lexdiv.json").exists());
    // --shard: junk, N = 0, I >= N
    for bad in ["x", "1", "0/0", "3/3", "-1/3", "1/2/3"] {
        let flag = format!("--shard={bad}");
        let out = corplex(&["analyze", "-q", &sp, &flag]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("--shard"),
            "{bad}"
        );
    }
    let e = fails(&[
        "analyze",
        "-q",
        &sp,
        &sp,
        "--profile-out",
        s(&p("two.json")),
    ]);
    assert!(e.contains("one SPEC"), "{e}");
    // a missing file, broken JSON (with its line), a profile of another shape
    let e = fails(&["merge", "-q", s(&p("0.json")), s(&p("nope.json"))]);
    assert!(e.contains("nope.json"), "{e}");
    let broken = write(
        d.path(),
        "broken.json",
        b"{\n  \"id\": \"rt1\",\n  \"items\": \"many\"\n}\n",
    );
    let e = fails(&["merge", "-q", s(&broken)]);
    assert!(e.contains("broken.json:3"), "{e}");
    let unsorted = edited(d.path(), &p("1.json"), "unsorted.json", |v| {
        v["vocabulary"].as_array_mut().unwrap().reverse();
    });
    let e = fails(&["merge", "-q", s(&unsorted)]);
    assert!(
        e.contains("unsorted.json") && e.contains("field `vocabulary`"),
        "{e}"
    );
    let bad_shard = edited(d.path(), &p("1.json"), "badshard.json", |v| {
        v["shards"]["indices"] = serde_json::json!([5]);
    });
    let e = fails(&["merge", "-q", s(&bad_shard)]);
    assert!(e.contains("field `shards`"), "{e}");
    // profiles that do not merge: the file and the field are named
    for (other, field) in [
        ("ud.json", "tree_style"),
        ("types.json", "metrics"),
        ("half.json", "shards"),
        ("0.json", "shards"),
        ("whole.json", "shards"),
    ] {
        let e = fails(&["merge", "-q", s(&p("0.json")), s(&p(other))]);
        assert!(
            e.contains(other) && e.contains(&format!("field `{field}`")),
            "{other}: {e}"
        );
    }
    let e = fails(&["merge", "-q", s(&p("whole.json")), s(&p("0.json"))]);
    assert!(e.contains("whole corpus"), "{e}");
    let spec2 = edited(d.path(), &p("1.json"), "spec2.json", |v| {
        v["spec"] = "rt1=elsewhere.txt".into();
    });
    let e = fails(&["merge", "-q", s(&p("0.json")), s(&spec2)]);
    assert!(e.contains("field `spec`"), "{e}");
    // a format-1 profile (no `format`, the fields before it) loads but does not merge
    let old = edited(d.path(), &p("1.json"), "old.json", |v| {
        let o = v.as_object_mut().unwrap();
        for k in [
            "format",
            "metrics",
            "tagger",
            "reader",
            "shards",
            "vocabulary_raw",
        ] {
            o.remove(k);
        }
    });
    let loaded = Profile::load(&old).unwrap();
    assert_eq!(loaded.format, 1);
    assert!(loaded
        .summary(Default::default(), Default::default())
        .depth_mean
        .is_some());
    let e = fails(&["merge", "-q", s(&p("0.json")), s(&old)]);
    assert!(
        e.contains("old.json") && e.contains("field `format`"),
        "{e}"
    );
    // a missing shard: an error unless --partial
    let e = fails(&["merge", "-q", s(&p("2.json")), s(&p("0.json"))]);
    assert!(e.contains("shard(s) 1 of 3 missing"), "{e}");
    let part = run_ok(&[
        "merge",
        "-q",
        "--partial",
        "--json",
        s(&p("2.json")),
        s(&p("0.json")),
    ]);
    let v: serde_json::Value = serde_json::from_str(&part).unwrap();
    let (a, b) = (
        Profile::load(&p("0.json")).unwrap(),
        Profile::load(&p("2.json")).unwrap(),
    );
    assert_eq!(v["corpora"][0]["items"], a.items + b.items);
    // a failed merge leaves the profile as it was
    let mut m = a.clone();
    let ud = Profile::load(&p("ud.json")).unwrap();
    assert!(m.merge(&ud).is_err());
    assert!(m.merge(&a).is_err());
    assert_eq!(m, a);
    m.merge(&b).unwrap();
    assert_eq!(m.shards.as_ref().unwrap().indices, [0, 2]);
    assert_eq!(m.shards.as_ref().unwrap().missing(), [1]);
    // a merged profile can be written and merged again (hierarchical merges)
    let merged02 = p("merged02.json");
    run_ok(&[
        "merge",
        "-q",
        "--partial",
        "--profile-out",
        s(&merged02),
        s(&p("0.json")),
        s(&p("2.json")),
    ]);
    let out = run_ok(&["merge", "-q", "--json", s(&p("1.json")), s(&merged02)]);
    let whole = run_ok(&["analyze", "-q", "--json", &sp]);
    let (x, y): (serde_json::Value, serde_json::Value) = (
        serde_json::from_str(&out).unwrap(),
        serde_json::from_str(&whole).unwrap(),
    );
    assert_eq!(exact_corpora(&x), exact_corpora(&y));
}
