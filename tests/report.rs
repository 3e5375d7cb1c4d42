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
    assert!(rt1["depth_test"]["p"].as_f64().unwrap() >= 0.0);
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
