//! `report`, `compare` and the TFRecord reader end to end.

mod common;
use common::{analyze_json, corplex, shared, write};

const FIX: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/tfrecord");

#[test]
fn tfrecord_episodes_steps_globs_and_crc() {
    let rt1 = format!("{FIX}/rt1_like.tfrecord");
    let c = analyze_json(&["--metrics", "types", &rt1]);
    assert_eq!(c[0]["items"], 3, "one item per episode");
    let c = analyze_json(&["--metrics", "types", "--per", "step", &rt1]);
    assert_eq!(c[0]["items"], 9, "4 + 3 + 2 steps");
    let c = analyze_json(&[
        "--metrics",
        "types",
        &format!("{rt1}#steps/observation/natural_language_instruction"),
    ]);
    assert_eq!(c[0]["items"], 3);
    // shards as a glob, in order
    let c = analyze_json(&[
        "--metrics",
        "types",
        &format!("bridge={FIX}/bridge_like.tfrecord-*"),
    ]);
    assert_eq!(c[0]["items"], 3);
    // a corrupted shard: a clear CRC error, exit 2, no panic
    let out = corplex(&["analyze", "-q", &format!("{FIX}/corrupt.tfrecord")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("corrupt.tfrecord: record 2") && err.contains("CRC mismatch"),
        "{err}"
    );
    // an unknown feature lists the string features there are
    let out = corplex(&["analyze", "-q", &format!("{rt1}#steps/nope")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        err.contains("steps/observation/natural_language_instruction"),
        "{err}"
    );
    // a glob that matches nothing
    let out = corplex(&["analyze", "-q", &format!("{FIX}/none-*.tfrecord")]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn report_writes_everything_deterministically_and_lists_absent_corpora() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data");
    std::fs::create_dir_all(data.join("cmds")).unwrap();
    write(
        &data.join("cmds"),
        "a.txt",
        b"pick the red block\nput it in the blue bowl\nmove the cube to the left corner\n",
    );
    write(&data.join("cmds"), "b.jsonl", b"{\"t\": \"Open the drawer. Then take out the spoon.\"}\n{\"t\": \"Wipe the table with a cloth.\"}\n");
    let reg = write(
        d.path(),
        "registry.toml",
        br#"
[[corpus]]
id = "cmds"
label = "Commands"
group = "robotics"
spec = "cmds/a.txt"
source = "test"
license = "test"
citation = "test"

[[corpus]]
id = "prose"
label = "Prose, JSONL"
group = "LLM"
spec = "cmds/b.jsonl#t"
source = "test"
license = "test"
citation = "test"

[[corpus]]
id = "gone"
label = "Gone"
group = "COST"
spec = "nowhere/Dataset.json#steps"
source = "test"
license = "test"
citation = "test"
"#,
    );
    let (o1, o2) = (d.path().join("r1"), d.path().join("r2"));
    for o in [&o1, &o2] {
        let out = corplex(&[
            "report",
            "-q",
            "--data",
            data.to_str().unwrap(),
            "--registry",
            reg.to_str().unwrap(),
            "--out",
            o.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("Gone (gone) is registered but absent"),
            "{err}"
        );
    }
    for f in [
        "complexity.csv",
        "pos_entropy.csv",
        "tables.md",
        "tables.tex",
        "metrics.json",
        "profiles/cmds.json",
        "profiles/prose.json",
        "kincaid.png",
        "depth.png",
        "depth_distribution.png",
        "types.png",
        "pos_entropy.png",
    ] {
        let a = std::fs::read(o1.join(f)).unwrap_or_else(|_| panic!("{f} missing"));
        assert!(!a.is_empty());
        assert_eq!(
            a,
            std::fs::read(o2.join(f)).unwrap(),
            "{f} differs between runs"
        );
    }
    let png = std::fs::read(o1.join("depth.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let md = std::fs::read_to_string(o1.join("tables.md")).unwrap();
    assert!(
        md.contains("| Commands | robotics |") && md.contains("Gone (`gone`): not found"),
        "{md}"
    );
    let tex = std::fs::read_to_string(o1.join("tables.tex")).unwrap();
    assert!(
        tex.contains("\\toprule") && tex.contains("Commands &") && tex.contains(" ("),
        "{tex}"
    );
    let csv = std::fs::read_to_string(o1.join("complexity.csv")).unwrap();
    assert_eq!(
        csv.lines().next().unwrap(),
        "id,label,group,kincaid,depth_mean,depth_var,types"
    );
    assert!(csv.contains("\"Prose, JSONL\""));
    // the profile recomputes the metrics of the analysis
    let p = corplex::report::profile::Profile::load(&o1.join("profiles/cmds.json")).unwrap();
    let s = p.summary(Default::default(), Default::default());
    let direct = &analyze_json(&[data.join("cmds/a.txt").to_str().unwrap()])[0];
    let close = |a: Option<f64>, key: &str| {
        let b = direct[key].as_f64().unwrap();
        assert!(
            (a.unwrap() - b).abs() < 1e-12,
            "{key}: profile {a:?} vs analyze {b}"
        );
    };
    close(s.kincaid, "kincaid");
    close(s.depth_mean, "depth_mean");
    close(s.depth_var, "depth_var");
    close(s.entropy_nn, "entropy_nn");
    close(s.entropy_ad, "entropy_ad");
    assert_eq!(serde_json::json!(s.types), direct["types"]);
}

#[test]
fn compare_against_raw_and_profile_references() {
    let sh = shared();
    let d = tempfile::tempdir().unwrap();
    let new = write(d.path(), "new.txt", b"pick up the red block\nplace the red block in the green bowl\nstack the blue cube on the yellow cube\nmove the star to the top left corner\n");
    let out_dir = d.path().join("cmp");
    // rt1 from the raw data; lima from its committed profile (data root absent)
    let profiles = concat!(env!("CARGO_MANIFEST_DIR"), "/reports/profiles");
    let out = corplex(&[
        "compare",
        new.to_str().unwrap(),
        "--against",
        "rt1",
        "--data",
        sh.join("corpora").to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
        "--bootstrap",
        "50",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("kincaid") && table.contains("MWU") && table.contains("unseen"),
        "{table}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("compare.json")).unwrap())
            .unwrap();
    let rt1 = &v["corpora"][1];
    assert_eq!(rt1["source"], "raw");
    let (k, ci) = (
        rt1["metrics"]["kincaid"][0].as_f64().unwrap(),
        &rt1["metrics"]["kincaid"][1],
    );
    assert!(ci[0].as_f64().unwrap() <= k && k <= ci[1].as_f64().unwrap());
    // a two-sided p-value and a rank-biserial effect, both defined
    let (p, r) = (
        rt1["depth_test"]["p"].as_f64().unwrap(),
        rt1["depth_test"]["effect_r"].as_f64().unwrap(),
    );
    assert!(p > 0.0 && p <= 1.0, "p = {p}");
    assert!((-1.0..=1.0).contains(&r), "r = {r}");
    let unseen = rt1["unseen_token_share"].as_f64().unwrap();
    assert!(unseen > 0.0 && unseen < 1.0);
    assert!(out_dir.join("compare.csv").is_file() && out_dir.join("depth.png").is_file());
    let out = corplex(&[
        "compare",
        new.to_str().unwrap(),
        "--against",
        "lima",
        "--data",
        "/nonexistent",
        "--profiles",
        profiles,
        "--bootstrap",
        "20",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("compare.json")).unwrap())
            .unwrap();
    assert_eq!(v["corpora"][1]["source"], "profile");
    assert!(v["corpora"][1]["metrics"]["kincaid"][0].as_f64().unwrap() > 7.0);
    // same seed, same intervals
    let again = corplex(&[
        "compare",
        new.to_str().unwrap(),
        "--against",
        "lima",
        "--data",
        "/nonexistent",
        "--profiles",
        profiles,
        "--bootstrap",
        "20",
    ]);
    assert_eq!(
        String::from_utf8_lossy(&again.stdout),
        String::from_utf8_lossy(&out.stdout)
    );
}

/// A metric of `compare`: name, value, 95% interval.
type Estimate = (String, f64, Option<(f64, f64)>);

/// The metrics of `compare.json` and `compare.csv` for corpus `id`.
fn compare_metrics(dir: &std::path::Path, id: &str) -> Vec<Estimate> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("compare.json")).unwrap()).unwrap();
    let c = v["corpora"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["id"] == id)
        .unwrap_or_else(|| panic!("{id} not in compare.json"));
    let csv = std::fs::read_to_string(dir.join("compare.csv")).unwrap();
    let mut out = Vec::new();
    for (m, val) in c["metrics"].as_object().unwrap() {
        let v = val[0].as_f64().unwrap_or(f64::NAN);
        let ci = val[1]
            .as_array()
            .map(|a| (a[0].as_f64().unwrap(), a[1].as_f64().unwrap()));
        // the CSV row says the same, at full precision
        let row = csv
            .lines()
            .find(|l| l.starts_with(&format!("{id},")) && l.split(',').nth(2) == Some(m))
            .unwrap_or_else(|| panic!("{id} {m} not in compare.csv"));
        let f: Vec<&str> = row.split(',').collect();
        // serde_json's reader (no float_roundtrip) may be one ulp off
        // Rust's exact parse of the same digits
        let same = |text: &str, json: f64| {
            let x: f64 = text.parse().unwrap();
            assert!(
                (x - json).abs() <= 2.0 * f64::EPSILON * x.abs(),
                "{row}: {x} vs {json}"
            );
        };
        if v.is_nan() {
            assert_eq!(f[3], "", "{row}");
        } else {
            same(f[3], v);
        }
        if let Some((lo, hi)) = ci {
            same(f[4], lo);
            same(f[5], hi);
        }
        out.push((m.clone(), v, ci));
    }
    // the study's eight, then the readability_all columns, the lexdiv
    // columns (its types_at_n is the one among the eight) and the
    // diversity columns
    assert_eq!(
        out.len(),
        8 + corplex::metrics::readability_all::COLUMNS.len()
            + corplex::metrics::lexdiv::COLUMNS.len()
            - 1
            + corplex::metrics::diversity::COLUMNS.len()
    );
    out
}

/// Checks of one raw corpus's `compare` metrics: the type counts have no
/// interval and `types_at_n` ≤ `types`; every other interval contains its
/// estimate (a dropped one is allowed); kincaid and depth have one.
/// Returns (types, types_at_n).
fn check_intervals(id: &str, metrics: &[Estimate]) -> (f64, f64) {
    let get = |name: &str| metrics.iter().find(|(m, _, _)| m == name).unwrap();
    for (m, v, ci) in metrics {
        assert!(v.is_finite(), "{id} {m}: {v}");
        match (m.as_str(), ci) {
            ("types" | "types_at_n", ci) => assert!(ci.is_none(), "{id} {m}: {ci:?}"),
            (_, Some((lo, hi))) => {
                assert!(lo <= v && v <= hi, "{id} {m}: {v} not in [{lo}, {hi}]")
            }
            ("kincaid" | "depth_mean" | "depth_var", None) => panic!("{id} {m}: no interval"),
            _ => {}
        }
    }
    let (types, at_n) = (get("types").1, get("types_at_n").1);
    assert!(
        at_n > 0.0 && at_n <= types,
        "{id}: types_at_n {at_n} > types {types}"
    );
    (types, at_n)
}

#[test]
#[cfg(feature = "tables")] // Language-Table play is TSV
fn compare_intervals_contain_their_estimates_and_types_are_compared_at_equal_size() {
    let sh = shared();
    let corpora = sh.join("corpora");
    let d = tempfile::tempdir().unwrap();
    let out_dir = d.path().join("cmp");
    let refs = ["rt1", "robovqa", "bridge", "cost_samples_steps"];
    let run = |types_at: &str| {
        let spec = format!(
            "{}#instruction",
            corpora
                .join("language_table/play_instructions.tsv")
                .display()
        );
        let out = corplex(&[
            "compare",
            &spec,
            "--against",
            &refs.join(","),
            "--data",
            corpora.to_str().unwrap(),
            "--bootstrap",
            "100",
            "--seed",
            "9",
            "--types-at",
            types_at,
            "--out",
            out_dir.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out_dir.join("compare.json")).unwrap())
                .unwrap();
        (v, String::from_utf8_lossy(&out.stdout).into_owned())
    };
    let (v, table) = run("300");
    assert_eq!(v["types_at_n_tokens"], 300);
    assert!(table.contains("types_at_n (N = 300)"), "{table}");
    // no interval in the table excludes its value
    let cells = regex::Regex::new(r"(-?[0-9.]+) \[(-?[0-9.]+), (-?[0-9.]+)\]").unwrap();
    let mut printed = 0;
    for c in cells.captures_iter(&table) {
        let x: Vec<f64> = (1..=3).map(|i| c[i].parse().unwrap()).collect();
        assert!(x[1] <= x[0] && x[0] <= x[2], "{}", &c[0]);
        printed += 1;
    }
    assert!(printed >= 15, "{table}");
    let ids: Vec<String> = v["corpora"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(ids.len(), 5);
    for id in &ids {
        check_intervals(id, &compare_metrics(&out_dir, id));
    }
    // N above every corpus: lowered to the smallest corpus's word tokens,
    // where that corpus's types_at_n is its type count exactly
    let (v, _) = run("100000000");
    let n = v["types_at_n_tokens"].as_u64().unwrap();
    assert!(n > 300 && n < 100_000_000, "{n}");
    let mut equal = 0;
    for id in &ids {
        let (types, at_n) = check_intervals(id, &compare_metrics(&out_dir, id));
        if types == at_n {
            equal += 1;
        }
    }
    assert!(equal >= 1, "no corpus has N = its token count");
}

#[test]
fn compare_estimates_are_analyzes_and_its_depth_test_tells_corpora_apart() {
    let sh = shared();
    let corpora = sh.join("corpora");
    let profiles = concat!(env!("CARGO_MANIFEST_DIR"), "/reports/profiles");
    let d = tempfile::tempdir().unwrap();
    // the new corpus: RT-1's instructions (the same texts as the registered
    // rt1 list) as JSONL, with a malformed record on line 101
    let src =
        std::fs::read_to_string(corpora.join("rt1/fractal20220817_instructions_multinet.jsonl"))
            .unwrap();
    let mut lines: Vec<&str> = src.lines().collect();
    assert_eq!(lines.len(), 193);
    lines.insert(100, "{\"instruction\": \"move the can");
    let new = write(d.path(), "new.jsonl", (lines.join("\n") + "\n").as_bytes());
    let spec = format!("{}#instruction", new.display());
    // references: rt1 from its raw data, lima from its committed profile
    let reg = write(
        d.path(),
        "registry.toml",
        br#"
[[corpus]]
id = "rt1"
label = "RT1"
group = "robotics"
spec = "rt1/fractal20220817_instructions_multinet.txt"
source = "test"
license = "test"
citation = "test"

[[corpus]]
id = "lima"
label = "Lima"
group = "LLM"
spec = "absent/lima.json#*"
source = "test"
license = "test"
citation = "test"
"#,
    );
    let out_dir = d.path().join("cmp");
    let compare = |extra: &[&str]| {
        let mut args = vec![
            "compare",
            spec.as_str(),
            "--registry",
            reg.to_str().unwrap(),
            "--data",
            corpora.to_str().unwrap(),
            "--profiles",
            profiles,
            "--bootstrap",
            "60",
            "--seed",
            "3",
            "--out",
            out_dir.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        corplex(&args)
    };
    // the read options apply: without --skip-bad the record stops it, named
    let out = compare(&[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("new.jsonl:101") && !err.contains("panicked"),
        "{err}"
    );
    let out = compare(&["--skip-bad"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("skipped 1 malformed record") && err.contains("new.jsonl:101"),
        "{err}"
    );
    // point estimates are analyze's, for the new corpus (same options) and a reference
    let new_name = "new";
    for (id, direct) in [
        (
            new_name,
            analyze_json(&["--skip-bad", "--metrics", "all,extended", spec.as_str()]).remove(0),
        ),
        (
            "rt1",
            analyze_json(&[
                "--metrics",
                "all,extended",
                corpora
                    .join("rt1/fractal20220817_instructions_multinet.txt")
                    .to_str()
                    .unwrap(),
            ])
            .remove(0),
        ),
    ] {
        assert_eq!(direct["items"], 193);
        for (m, v, ci) in compare_metrics(&out_dir, id) {
            if m == "types_at_n" {
                continue;
            }
            assert_eq!(
                v,
                direct[&m].as_f64().unwrap(),
                "{id} {m}: compare vs analyze"
            );
            if m == "kincaid" || m.starts_with("depth") {
                let (lo, hi) = ci.expect("kincaid and depth have intervals");
                assert!(lo < hi, "{id} {m}: a degenerate interval");
            }
        }
        check_intervals(id, &compare_metrics(&out_dir, id));
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("compare.json")).unwrap())
            .unwrap();
    assert_eq!(v["new"], "new");
    let by_id = |id: &str| {
        v["corpora"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["id"] == id)
            .unwrap()
            .clone()
    };
    // the same texts: the same intervals (same seed), p = 1, r = 0, nothing unseen
    let (a, b) = (by_id("new"), by_id("rt1"));
    assert_eq!(a["metrics"], b["metrics"]);
    let t = &b["depth_test"];
    assert!(t["p"].as_f64().unwrap() > 0.99, "{t}");
    assert!(t["effect_r"].as_f64().unwrap().abs() < 1e-9, "{t}");
    assert_eq!(b["unseen_token_share"].as_f64().unwrap(), 0.0);
    // robot commands against LIMA's prose: shallower trees, p tiny but positive
    let lima = by_id("lima");
    assert_eq!(lima["source"], "profile");
    let t = &lima["depth_test"];
    let p = t["p"].as_f64().unwrap();
    assert!(p > 0.0 && p < 1e-6, "{t}");
    assert!(t["effect_r"].as_f64().unwrap() < -0.3, "{t}");
    let unseen = lima["unseen_token_share"].as_f64().unwrap();
    assert!(unseen > 0.0 && unseen < 0.5, "{unseen}");
    // seeded: a second run writes the same files
    let first = std::fs::read(out_dir.join("compare.json")).unwrap();
    assert!(compare(&["--skip-bad"]).status.success());
    assert_eq!(std::fs::read(out_dir.join("compare.json")).unwrap(), first);
}

#[test]
fn report_without_any_corpus_is_an_error() {
    let d = tempfile::tempdir().unwrap();
    let out = corplex(&[
        "report",
        "-q",
        "--data",
        d.path().to_str().unwrap(),
        "--out",
        d.path().join("r").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("none of the") && err.contains("registered corpora is present"),
        "{err}"
    );
    assert!(
        err.contains("Lima (lima) is registered but absent"),
        "{err}"
    );
}

#[test]
fn depth_box_whiskers_are_observed_depths_within_the_fences() {
    use corplex::report::plots::depth_boxes;
    use corplex::report::profile::Profile;
    let profiles = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/reports/profiles"));
    // every committed profile, in id order
    let mut profiles: Vec<Profile> = std::fs::read_dir(profiles)
        .unwrap()
        .map(|e| Profile::load(&e.unwrap().path()).unwrap())
        .collect();
    profiles.sort_by(|a, b| a.id.cmp(&b.id));
    let labels: Vec<String> = profiles.iter().map(|p| p.id.clone()).collect();
    let hists: Vec<_> = profiles.iter().map(|p| p.depth_hist.clone()).collect();
    for id in ["lima", "robovqa", "cost_samples_steps"] {
        assert!(labels.iter().any(|l| l == id), "{id} profile missing");
    }
    let d = tempfile::tempdir().unwrap();
    let png = d.path().join("depth_distribution.png");
    // the numbers the plot was drawn from
    let drawn = depth_boxes(&png, "depth", &labels, &hists).unwrap();
    assert!(png.is_file());
    assert_eq!(drawn.len(), labels.len());
    for ((id, h), b) in labels.iter().zip(&hists).zip(&drawn) {
        let b = b.unwrap_or_else(|| panic!("{id}: no box"));
        let (lo, hi) = b.fences();
        for w in [b.lo_whisker, b.hi_whisker] {
            assert!(
                w.fract() == 0.0 && h.get(&(w as u32)).is_some_and(|&c| c > 0),
                "{id}: whisker {w} is not an observed depth"
            );
            assert!(lo <= w && w <= hi, "{id}: whisker {w} outside [{lo}, {hi}]");
        }
        // the most extreme observations inside the fences
        assert!(
            h.keys()
                .all(|&k| (k as f64) < lo || k as f64 >= b.lo_whisker),
            "{id}"
        );
        assert!(
            h.keys()
                .all(|&k| (k as f64) > hi || k as f64 <= b.hi_whisker),
            "{id}"
        );
        assert!(
            b.lo_whisker <= b.q1 && b.q1 <= b.median && b.median <= b.q3 && b.q3 <= b.hi_whisker
        );
        // no sentence has depth below 1, and neither has a whisker
        assert!(*h.keys().next().unwrap() >= 1, "{id}");
        assert!(b.lo_whisker >= 1.0, "{id}: lower whisker {}", b.lo_whisker);
    }
    let lima = labels.iter().position(|l| l == "lima").unwrap();
    let b = drawn[lima].unwrap();
    // LIMA's fence lies below 1 (the old plot drew the whisker there)
    assert!(b.fences().0 < 1.0, "{b:?}");
    assert!(b.lo_whisker >= 1.0);
}
